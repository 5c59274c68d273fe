"""Rotor vibration: a band-limited acceleration at the blade-pass frequency, added to every accelerometer.

Per body axis i, with θ the blade-pass phase (θ̇ = 2π f_bp, f_bp = n_blades · mean(Ω)/2π [Hz]) and c_i, s_i two
unit-variance first-order Gauss–Markov processes of bandwidth B [Hz] (c ← φ c + √(1 − φ²) n, φ = e^{−2π B Δt_c})::

    a_vib,i = A_i (c_i cos θ + s_i sin θ)          RMS A_i [m/s²], spectrum a band of width ≈ B around f_bp

(a narrow-band Gaussian process; sampled at the loop rate it aliases, as real vibration does). c and s start at
zero, so the vibration builds up over ≈ 1/(2π B) s.
"""

from __future__ import annotations

import math
from typing import Any

import jax.numpy as jnp
import numpy as np
from jax import Array

from quadctl._jax import host_array, pytree_dataclass
from quadctl.errors import require

__all__ = ["Vibration", "VibrationState"]


@pytree_dataclass
class VibrationState:
    theta: Array  # () rad     blade-pass phase
    cs: Array  # (3, 2)        Gauss–Markov in-phase and quadrature amplitudes


@pytree_dataclass
class Vibration:
    amplitude: Array  # (3,) m/s² RMS per body axis
    bandwidth: Array  # () Hz
    blades: Array  # ()  blades per rotor

    @staticmethod
    def make(amplitude: Any, bandwidth: float = 5.0, blades: int = 2) -> Vibration:
        a = np.broadcast_to(np.asarray(amplitude, dtype=float), (3,))
        require(
            bool(np.all(np.isfinite(a)) and np.all(a >= 0)),
            "sensors.vibration.amplitude",
            amplitude,
            "must be a number ≥ 0 m/s² or 3 of them",
        )
        require(math.isfinite(bandwidth) and bandwidth > 0, "sensors.vibration.bandwidth", bandwidth, "must be > 0 Hz")
        require(isinstance(blades, int) and blades >= 1, "sensors.vibration.blades", blades, "must be an integer ≥ 1")
        f = host_array
        return Vibration(amplitude=f(a), bandwidth=f(bandwidth), blades=f(blades))

    def init(self) -> VibrationState:
        return VibrationState(theta=jnp.asarray(0.0), cs=jnp.zeros((3, 2)))

    def sample(self, st: VibrationState, Omega: Array, dt_c: float, n: Array) -> tuple[Array, VibrationState]:
        """(a_vib (3,) [m/s², body], state); ``n`` (3, 2) standard-normal draws."""
        f_bp = self.blades * jnp.mean(Omega) / (2.0 * jnp.pi)
        phi = jnp.exp(-2.0 * jnp.pi * self.bandwidth * dt_c)
        cs = phi * st.cs + jnp.sqrt(1.0 - phi * phi) * n
        theta = jnp.mod(st.theta + 2.0 * jnp.pi * f_bp * dt_c, 2.0 * jnp.pi)
        a = self.amplitude * (cs[:, 0] * jnp.cos(theta) + cs[:, 1] * jnp.sin(theta))
        return a, VibrationState(theta=theta, cs=cs)
