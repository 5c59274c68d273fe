"""The 3-DOF attitude testbed of the paper's section 5.2 (Figs 9–12), as a gimbal on the attitude-only plant.

The paper's testbed hangs the vehicle from the ceiling on a gimbal: roll and pitch are limited, yaw is free, the
pivot is not exactly at the centre of mass, and the joints have friction. The paper gives none of its numbers;
controller-spec §5.3 proposes the ones used here (each is a field of :class:`Gimbal`):

* pendulum torque r_g × Rᵀ(−m g e3) with the CoM 2 cm below the pivot (r_g = (0, 0, −0.02) m), m = 1 kg;
* joint friction −c_v ω − c_c tanh(ω/ω_s) per body axis, c_v = 0.002 N m s/rad, c_c = 0.005 N m,
  ω_s = 0.01 rad/s (smoothing of the Coulomb term);
* ±35° roll/pitch stops, a stiff spring-damper beyond the limit: −k(φ − φ_lim) − c φ̇ with k = 20 N m/rad and
  c = 0.5 N m s/rad (φ̇ approximated by the body rate about the same axis); yaw unlimited.

Sensing (the scenario's ``[sensors]``): ``paper-testbed`` has the paper's two MPU-9250 IMUs (with magnetometers,
calibrated) fused by an MEKF; ``paper-testbed-noisy-truth`` replaces them by the white-noise state model (two IMUs
averaged: σ_R = 0.3°/√2, gyro noise 0.02 rad/s, gyro bias (5, −4, 3) mrad/s). The encoders (ground truth, used only
to score) are :mod:`quadctl.sensors.encoders`.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jax import Array

from quadctl import so3
from quadctl._jax import host_array, pytree_dataclass
from quadctl.model import State


@pytree_dataclass
class Gimbal:
    """Gimbal torques on the attitude-only plant (see the module docstring for the meaning and units)."""

    r_g: Array
    mass: Array
    g: Array
    c_visc: Array
    c_coul: Array
    omega_s: Array
    limit: Array
    k_stop: Array
    c_stop: Array

    @staticmethod
    def paper() -> Gimbal:
        f = host_array
        return Gimbal(
            r_g=f([0.0, 0.0, -0.02]),
            mass=f(1.0),
            g=f(9.81),
            c_visc=f(0.002),
            c_coul=f(0.005),
            omega_s=f(0.01),
            limit=f(np.radians(35.0)),
            k_stop=f(20.0),
            c_stop=f(0.5),
        )

    def torque(self, x: State) -> Array:
        """Body torque [N m] of the pendulum, the joint friction and the roll/pitch stops."""
        weight_body = x.R.T @ jnp.array([0.0, 0.0, -self.mass * self.g])
        tau_pend = jnp.cross(self.r_g, weight_body)
        tau_fric = -self.c_visc * x.omega - self.c_coul * jnp.tanh(x.omega / self.omega_s)
        eul = so3.euler_zyx(x.R)[:2]
        over = jnp.abs(eul) - self.limit
        rate = x.omega[:2]
        stop = jnp.where(over > 0.0, -jnp.sign(eul) * self.k_stop * over - self.c_stop * rate, 0.0)
        return tau_pend + tau_fric + jnp.concatenate([stop, jnp.zeros(1)])
