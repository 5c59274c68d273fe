"""The white-noise state model: the true state plus Gaussian noise and constant biases (quadctl's original
sensor model, moved here from :mod:`quadctl.sim`).

It measures the *state* directly (p, v, R, ω), not what hardware reports; the ``noisy-truth`` estimator
(:mod:`quadctl.estimation.truth`) hands this measurement to the controller, which reproduces quadctl's numbers from
before the estimator was in the loop. The hardware models are in :mod:`quadctl.sensors.imu` and its neighbours.
"""

from __future__ import annotations

import math
from dataclasses import field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from quadctl import frames, so3
from quadctl._jax import host_array, pytree_dataclass, static
from quadctl.errors import require
from quadctl.model import State

__all__ = ["Sensors"]


@pytree_dataclass
class Sensors:
    """Measurement model: white noise on position [m], velocity [m/s], attitude (R ⊕ exp(N(0, σ_R²)), [rad]) and
    gyro [rad/s], plus constant biases: gyro [rad/s], position [m], velocity [m/s] and attitude (R ⊕ R_bias, with
    R_bias = exp(bias_R) from the rotation vector ``bias_R`` [rad] of :meth:`make`). All zero: the controller sees
    the true state. Sensor *failures* (delay, low rate, dropout, stuck) are :class:`quadctl.faults.SensorFaults`.

    ``noisy`` (static) says whether noise is drawn at all; :meth:`none` and :meth:`make` set it False when every σ
    is zero, which saves the random-number generation in every control period (the costliest single operation of
    a noiseless closed-loop step). ``biased`` (static) likewise says whether the position, velocity and attitude
    biases are applied (:func:`quadctl.batch.align` harmonises both flags for a batch).
    """

    sigma_p: Array
    sigma_v: Array
    sigma_R: Array
    sigma_gyro: Array
    gyro_bias: Array
    bias_p: Array = field(default_factory=lambda: jnp.zeros(3))
    bias_v: Array = field(default_factory=lambda: jnp.zeros(3))
    R_bias: Array = field(default_factory=lambda: jnp.eye(3))
    noisy: bool = static(True)
    biased: bool = static(False)

    @staticmethod
    def none() -> Sensors:
        return Sensors.make()

    @staticmethod
    def make(
        sigma_p: float = 0.0,
        sigma_v: float = 0.0,
        sigma_R: float = 0.0,
        sigma_gyro: float = 0.0,
        gyro_bias: Any = (0.0, 0.0, 0.0),
        bias_p: Any = (0.0, 0.0, 0.0),
        bias_v: Any = (0.0, 0.0, 0.0),
        bias_R: Any = (0.0, 0.0, 0.0),
    ) -> Sensors:
        """Validated sensors: σ ≥ 0 [m, m/s, rad, rad/s]; biases 3 finite numbers [rad/s, m, m/s], ``bias_R`` a
        rotation vector [rad] with ‖·‖ ≤ π. ``noisy`` is set from whether any σ is non-zero."""
        for name, v, unit in (
            ("sigma_p", sigma_p, "m"),
            ("sigma_v", sigma_v, "m/s"),
            ("sigma_R", sigma_R, "rad"),
            ("sigma_gyro", sigma_gyro, "rad/s"),
        ):
            ok = not isinstance(v, bool | str) and np.ndim(v) == 0 and math.isfinite(float(v)) and float(v) >= 0
            require(ok, f"sensors.{name}", v, f"must be a finite number ≥ 0 {unit}")
        vecs = {}
        for name, v, unit in (
            ("gyro_bias", gyro_bias, "rad/s"),
            ("bias_p", bias_p, "m"),
            ("bias_v", bias_v, "m/s"),
            ("bias_R", bias_R, "rad"),
        ):
            try:
                a = np.asarray(v, dtype=float)
            except (TypeError, ValueError):
                a = np.full(0, np.nan)
            require(
                a.shape == (3,) and bool(np.all(np.isfinite(a))),
                f"sensors.{name}",
                v,
                f"must be 3 finite numbers [{unit}]",
            )
            vecs[name] = a
        require(
            float(np.linalg.norm(vecs["bias_R"])) <= math.pi,
            "sensors.bias_R",
            bias_R,
            "must be a rotation vector with norm ≤ π rad",
        )
        f = host_array
        noisy = any(float(v) != 0.0 for v in (sigma_p, sigma_v, sigma_R, sigma_gyro))
        biased = any(bool(np.any(vecs[k] != 0.0)) for k in ("bias_p", "bias_v", "bias_R"))
        return Sensors(
            sigma_p=f(sigma_p),
            sigma_v=f(sigma_v),
            sigma_R=f(sigma_R),
            sigma_gyro=f(sigma_gyro),
            gyro_bias=f(vecs["gyro_bias"]),
            bias_p=f(vecs["bias_p"]),
            bias_v=f(vecs["bias_v"]),
            R_bias=f(frames.matrix_from_rotvec(vecs["bias_R"])),  # NumPy: no eager JAX compiles
            noisy=noisy,
            biased=biased,
        )

    def noise(self, key: Array, k: Array) -> Array:
        """Standard-normal draws (4, 3) of control period k: position, velocity, attitude and gyro rows."""
        return jax.random.normal(jax.random.fold_in(key, k), (4, 3), dtype=jnp.result_type(float))

    def noise_block(self, key: Array, k0: Array, n: int) -> Array:
        """:meth:`noise` of periods k0 … k0 + n − 1 in one vectorised draw (n, 4, 3): the same numbers, but the
        RNG's loop runs once per block instead of once per period (4× faster noisy batches, bench/)."""
        return jax.vmap(lambda i: self.noise(key, k0 + i))(jnp.arange(n, dtype=jnp.asarray(k0).dtype))

    def measure(self, x: State, key: Array) -> State:
        """The measurement of x with the noise drawn from ``key``."""
        return self.measure_with(x, jax.random.normal(key, (4, 3), dtype=x.p.dtype) if self.noisy else None)

    def measure_with(self, x: State, n: Array | None) -> State:
        """The measurement of x with given standard-normal draws ``n`` (4, 3) (ignored when not :attr:`noisy`)."""
        if self.biased:
            R = x.R @ self.R_bias
            x = State(p=x.p + self.bias_p, v=x.v + self.bias_v, R=R, omega=x.omega, Omega=x.Omega)
        if not self.noisy:
            return State(p=x.p, v=x.v, R=x.R, omega=x.omega + self.gyro_bias, Omega=x.Omega)
        return State(
            p=x.p + self.sigma_p * n[0],
            v=x.v + self.sigma_v * n[1],
            R=x.R @ so3.exp(self.sigma_R * n[2]),
            omega=x.omega + self.gyro_bias + self.sigma_gyro * n[3],
            Omega=x.Omega,
        )
