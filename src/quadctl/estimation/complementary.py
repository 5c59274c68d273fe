"""Explicit complementary filter on SO(3) with gyro-bias estimation: R. Mahony, T. Hamel, J.-M. Pflimlin,
"Nonlinear complementary filters on the special orthogonal group", IEEE TAC 53(5), 2008, §V (explicit
complementary filter with bias correction, Theorem 5.1)::

    dR̂/dt = R̂ (Ω_y − b̂ + k_P ω_mes)^        (32a)
    db̂/dt = −k_I ω_mes                        (32b)
    ω_mes = Σ_i k_i v_i × v̂_i,  v̂_i = R̂ᵀ v_0i   (32c)

with the vectorial measurements v_i: the gravity direction a/‖a‖ (v_0 = e3, z up: an accelerometer at rest reads
+g Rᵀe3) and the magnetic field direction m/‖m‖ (v_0 = the world field ``mag_ref``), from every valid IMU, each
rotated to the body by its ``R_mount``. Weights: k_a for each accelerometer and k_m for each magnetometer, divided by
the number of IMUs that reported this period (so the loop gain does not grow with the IMU count); Ω_y is the mean of
the IMUs' gyros.

Discretisation, one step per control period: the gyro prediction R̂⁻ = R̂ exp((Ω_y − b̂) dt), then ω_mes of
(32c) from R̂⁻ and the new sample (both at the same time), b̂⁺ = b̂ − k_I ω_mes dt, R̂⁺ = R̂⁻ exp(k_P ω_mes dt).
``lagged=True`` is the order of the ``ahrs`` package's Mahony instead: ω_mes from the *prior* R̂ against the new
sample, b̂⁺ first, then R̂⁺ = R̂ exp((Ω_y − b̂⁺ + k_P ω_mes) dt); its estimate lags by one period's rotation
(‖ω‖ dt: 0.3° at 0.5 rad/s and 100 Hz). quadctl uses the exact exponential where ``ahrs`` takes one Euler step of
the quaternion (the same to O(‖ω dt‖³)).

Accelerometer gate (deviation): a sample enters (32c) only while | ‖a‖ − g | ≤ ``accel_gate`` (default 1 m/s²):
in free fall, a shove or a saturated reading the specific force is not the gravity direction (without the gate a
2 s free fall tilts the estimate by 7.5°, a saturated 30 m/s² shove by 27°; tests/estimation/test_robustness.py).

Bias integrator (deviation, for start-up from a large error): (32b) runs only while ‖ω_mes‖ ≤ ``bias_gate``
(default 0.1, an error of ≈ 6°), and b̂ is bounded to |b̂_i| ≤ ``bias_max`` (Theorem 5.1 assumes a bounded bias;
PX4's attitude_estimator_q bounds it the same way). Without them a 90° initial error winds the integrator up and
the estimate takes ≈ 10 s, not 3 s, to come within 1°.

Magnetometer (``mag_mode``): ``"vector"`` is (32c) as published (the full field direction corrects yaw *and* tilt);
``"yaw"`` (default) keeps the heading information only: the measured field, rotated to the world by R̂, and
``mag_ref`` are both projected on the horizontal plane, ω_m = R̂ᵀ(h_meas × h_ref), which lies along the world
vertical, so a disturbed magnetometer cannot tilt the estimate (the deviation is documented in
docs/estimation-filters.md).
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp
from jax import Array

from quadctl import model, so3
from quadctl._jax import pytree_dataclass, static
from quadctl.controllers.gains import gain
from quadctl.errors import ConfigError
from quadctl.estimation._common import (
    DEFAULT_MAG_REF,
    E3,
    Held,
    ImuSamples,
    body_samples,
    closed,
    gain_arrays,
    guard_finite,
    hold,
    make_gains,
    mean_over,
    unit,
)
from quadctl.estimation.base import Measurements
from quadctl.model import State

__all__ = ["MAG_MODES", "Complementary", "ComplementaryGains", "ComplementaryState", "mahony_innovation"]

MAG_MODES = ("yaw", "vector")


@pytree_dataclass
class ComplementaryGains:
    """Gains of the explicit complementary filter: unit and allowed range on each field (:func:`gain`), defaults
    in :meth:`default`."""

    k_P: Array = gain("rad/s", closed(0.0, 100.0), tunable=True)  # () proportional gain on ω_mes (32a)
    k_I: Array = gain("rad/s²", closed(0.0, 100.0), tunable=True)  # () bias gain (32b)
    k_a: Array = gain("-", closed(0.0, 100.0))  # () weight k_i of each accelerometer direction (32c)
    k_m: Array = gain("-", closed(0.0, 100.0))  # () weight k_i of each magnetometer direction (32c)
    mag_ref: Array = gain("µT", closed(1e-3, 1e4), norm=True)  # (3,) world magnetic field (its direction is used)
    accel_gate: Array = gain("m/s²", closed(0.0, 1e3))  # () (32c) takes an accelerometer while | ‖a‖ − g | ≤ this
    bias_max: Array = gain("rad/s", closed(0.0, 10.0))  # () bound on each component of b̂ (projection of (32b))
    bias_gate: Array = gain("-", closed(0.0, 10.0))  # () (32b) runs only while ‖ω_mes‖ ≤ bias_gate (no wind-up)

    @staticmethod
    def default() -> ComplementaryGains:
        """k_P = 2 rad/s brings a 90° error below 1° in ≈ 2.5 s; k_I = 0.3 rad/s² gives a bias time constant
        ≈ k_P/k_I ≈ 7 s (both loops overdamped, ζ = k_P/(2√k_I) ≈ 1.8)."""
        return ComplementaryGains(
            **gain_arrays(k_P=2.0, k_I=0.3, k_a=1.0, k_m=1.0, mag_ref=DEFAULT_MAG_REF),
            **gain_arrays(accel_gate=1.0, bias_max=0.05, bias_gate=0.1),
        )


@pytree_dataclass
class ComplementaryState:
    """Filter state: attitude estimate, gyro-bias estimate, held outputs and the rejected-sample count."""

    R: Array  # (3, 3)  R̂, body → world
    b: Array  # (3,) rad/s  b̂, gyro bias in the body frame
    held: Held
    rejected: Array  # () int  non-finite samples skipped (and updates dropped for a non-finite result)


def mahony_innovation(R: Array, imu: ImuSamples, gains: ComplementaryGains, mag_mode: str) -> Array:
    """ω_mes of (32c) [-] from the prior R̂ and this period's body-frame samples (see the module docstring)."""
    v_hat_a = R.T @ E3
    v_a, a_norm = unit(imu.accel)
    gravity_like = jnp.abs(a_norm - model.G) <= gains.accel_gate
    w_a, n_a = mean_over(jnp.cross(v_a, v_hat_a), imu.imu_ok & gravity_like)
    if mag_mode == "vector":
        v_hat_m = R.T @ unit(gains.mag_ref)[0]
        terms = jnp.cross(unit(imu.mag)[0], v_hat_m)
    else:
        h_ref = unit(gains.mag_ref * jnp.array([1.0, 1.0, 0.0]))[0]
        h_meas = unit((imu.mag @ R.T) * jnp.array([1.0, 1.0, 0.0]))[0]  # R̂ m_i, horizontal part
        terms = jnp.cross(h_meas, h_ref) @ R  # R̂ᵀ(h_meas × h_ref), row-wise
    w_m, n_m = mean_over(terms, imu.mag_ok)
    return gains.k_a * w_a * (n_a > 0) + gains.k_m * w_m * (n_m > 0)


@pytree_dataclass
class Complementary:
    """Mahony's explicit complementary filter with bias estimation (module docstring); implements
    :class:`quadctl.estimation.base.Estimator`. p and v are the last valid fix (held), ω = Ω_y − b̂."""

    gains: ComplementaryGains
    mag_mode: str = static("yaw")
    lagged: bool = static(False)
    name: ClassVar[str] = "complementary"

    @staticmethod
    def make(mag_mode: str = "yaw", lagged: bool = False, **gains: object) -> Complementary:
        """Validated filter: gains by name (:class:`ComplementaryGains`), ``mag_mode`` in :data:`MAG_MODES`,
        ``lagged`` a bool."""
        if mag_mode not in MAG_MODES:
            raise ConfigError("complementary.mag_mode", mag_mode, f"must be one of {MAG_MODES}")
        if not isinstance(lagged, bool):
            raise ConfigError("complementary.lagged", lagged, "must be true or false")
        gains_ = make_gains(ComplementaryGains, "complementary", gains)
        return Complementary(gains=gains_, mag_mode=mag_mode, lagged=lagged)

    def init(self, x0: State, meas: Measurements) -> ComplementaryState:
        """Start at the initial guess x0.R with zero bias."""
        return ComplementaryState(
            R=jnp.asarray(x0.R, float), b=jnp.zeros(3), held=Held.start(x0), rejected=jnp.zeros((), int)
        )

    def _bias(self, b: Array, w_mes: Array, dt: float) -> Array:
        """(32b) integrated while ‖ω_mes‖ ≤ bias_gate, then bounded to |b̂_i| ≤ bias_max."""
        g = self.gains
        integrate = jnp.sqrt(jnp.sum(w_mes * w_mes) + 1e-300) <= g.bias_gate
        return jnp.clip(b - g.k_I * w_mes * dt * integrate, -g.bias_max, g.bias_max)

    def update(self, est: ComplementaryState, meas: Measurements, dt: float) -> tuple[State, ComplementaryState]:
        g = self.gains
        imu = body_samples(meas)
        held, Omega_y, rejected = hold(est.held, meas, imu)
        if self.lagged:  # ahrs's order: ω_mes from the prior estimate, one period behind the sample
            w_mes = mahony_innovation(est.R, imu, g, self.mag_mode)  # (32c)
            b = self._bias(est.b, w_mes, dt)  # (32b)
            R = est.R @ so3.exp((Omega_y - b + g.k_P * w_mes) * dt)  # (32a)
        else:  # predict with the gyro, then correct with ω_mes of the predicted estimate (same time as the sample)
            R_pred = est.R @ so3.exp((Omega_y - est.b) * dt)  # (32a), gyro part
            w_mes = mahony_innovation(R_pred, imu, g, self.mag_mode)  # (32c)
            b = self._bias(est.b, w_mes, dt)  # (32b)
            R = R_pred @ so3.exp(g.k_P * w_mes * dt)  # (32a), innovation part
        R = so3.orthonormalize(R)
        new = ComplementaryState(R=R, b=b, held=held, rejected=est.rejected + imu.rejected + rejected)
        new, dropped = guard_finite(new, est)
        new = ComplementaryState(R=new.R, b=new.b, held=new.held, rejected=new.rejected + dropped)
        x_hat = State(p=new.held.p, v=new.held.v, R=new.R, omega=new.held.gyro - new.b, Omega=new.held.Omega)
        return x_hat, new
