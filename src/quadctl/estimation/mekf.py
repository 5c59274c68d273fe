"""Multiplicative extended Kalman filter (MEKF) for attitude and gyro bias: F. L. Markley, "Attitude error
representations for Kalman filtering", JGCD 26(2), 2003; F. L. Markley, J. L. Crassidis, "Fundamentals of Spacecraft
Attitude Determination and Control", Springer 2014, §6.2 (gyro model) and §7.2 (the MEKF).

The reference attitude R̂ (body → world) and bias b̂ are the filter's state; the Kalman filter runs on the error
x = (δθ, Δb) ∈ R⁶, R = R̂ exp(δθ) (a body-frame rotation vector), b = b̂ + Δb, with covariance P (6×6).

Gyro model (Markley & Crassidis §6.2, Farrenkopf): ω̃ = ω + b + η_v, ḃ = η_u, η_v, η_u white with densities σ_v
[rad/s/√Hz] and σ_u [rad/s²/√Hz]; the fused ω̃ is the mean of the valid IMUs' gyros (variance σ_v²/n).

Propagation over dt with ω̂ = ω̃ − b̂ (error dynamics δθ̇ = −ω̂ × δθ − Δb − η_v, Δḃ = η_u)::

    R̂⁺ = R̂ exp(ω̂ dt)
    Φ = [[exp(−ω̂^ dt), −dt J_r(ω̂ dt)], [0, I]]
    Q = [[(σ_v² dt + σ_u² dt³/3) I, −σ_u² dt²/2 I], [−σ_u² dt²/2 I, σ_u² dt I]]       (M&C eq. for Q_k)
    P⁺ = Φ P Φᵀ + Q

Accelerometer update, one per valid IMU: z = a (body), h = R̂ᵀ f, H = [(R̂ᵀ f)^, 0], R_a = σ_a² I with σ_a² =
N_a²/dt + σ_dyn² (N_a the noise density, a sample read as the mean over the period), where f = â + g e3 is the world
specific force and â the vehicle's acceleration seen by the velocity fix (successive fixes differenced and
low-passed with time constant ``fix_accel_tau``, off by default, :func:`quadctl.estimation._common.track_fix_accel`;
â = 0 without a fix, which gives Markley & Crassidis' h = g R̂ᵀe3). Without â a flying vehicle's accelerometer reads
the thrust direction, not the vertical (a quadrotor's specific force is T/m along its body z plus drag): every
horizontal acceleration would read as a tilt error of |â|/g, and through the tilt-bias correlations it walks the
gyro bias and the heading (docs/estimation.md). With â the accelerometer also observes the heading whenever â is
horizontal, as in a GNSS-aided INS, but â is a low-passed difference of 100 Hz fixes whose error is neither white
nor small (σ_â ≈ 0.3 m/s² and 0.1 s late): a heading variance that no magnetometer bounds (σ_ψ ~ 1 rad) took that
noise for heading information, 19° of heading in the first 2 s of the mission. With â in use (``aided``) the gain is
therefore projected off the world vertical, K_θ ← (I − n nᵀ) K_θ, K_b ← (I − n nᵀ) K_b with n = R̂ᵀe3 (the
complement of the magnetometer's projection below): the accelerometer corrects the tilt and the bias about
horizontal axes, never the heading, as the tilt/heading-decoupled filters flown on multirotors do (PX4's attitude
estimator, Mahony et al.'s explicit filter with a magnetometer); without the bias part the heading still drifted
2–4° RMS on the mission (0.1–0.6° with it), â's error reaching the vertical gyro bias. Without â (the default) the
gain is Markley & Crassidis' whole: the accelerometer model is then exact up to white noise and the
tilt-heading-bias correlations it uses are real (a vehicle turned to 60° on the gimbal observes its body-z bias
through the tilt it causes: the Table-4 twin's heading is 0.10° RMS off with the whole gain, 1.76° with the
projected one). The Joseph form keeps P consistent with the projected gain. Skipped (and counted as *gated*)
when | ‖a‖ − ‖f‖ | > ``accel_gate``: in free fall or an aggressive manoeuvre the specific force is not what the
model predicts.

Magnetometer update, yaw only, one per valid IMU: the measured field rotated to the world by R̂ and ``mag_ref`` are
both projected on the horizontal plane; the residual is the angle z = ∠(h_meas → h_ref) about e3 [rad], with
linearised in the world-frame error φ = R̂ δθ as z = φ_z − (m0_z/‖m0_h‖²)(m0_x φ_x + m0_y φ_y) (the second term:
a tilt error moves the vertical field component into the horizontal plane), so H = [cᵀR̂, 0] with
c = e3 − (m0_z/‖m0_h‖²)(m0_x, m0_y, 0), and R_ψ = σ_m²/‖h_meas‖². The gain's attitude part is projected on the world
vertical, and so is its bias part (K_θ ← n nᵀ K_θ, K_b ← n nᵀ K_b, n = R̂ᵀe3): a heading residual corrects the
heading and the bias about the vertical only, and cannot tilt the estimate, directly or through a horizontal bias
error that the gyro would integrate into tilt (a deliberate sub-optimal gain, which the Joseph form keeps
consistent).
Skipped (gated) when | ‖m‖ − ‖mag_ref‖ | > ``mag_gate`` (a disturbed field).

Every update uses the Joseph form P ← (I − KH) P (I − KH)ᵀ + K R Kᵀ followed by P ← ½(P + Pᵀ), and is followed by
the reset (Markley 2003): R̂ ← R̂ exp(δθ̂), b̂ ← b̂ + Δb̂, x ← 0, so the next measurement is linearised about the newest
estimate, and P ← G P Gᵀ with G = blockdiag(exp(−δθ̂^), I): the error is re-expressed in the new body frame,
δθ' = exp(−δθ̂^) δθ − δθ̂ (exact for a heading error of any size, R = R̂ Rz-about-R̂ᵀe3; to first order equal to
Markley & Crassidis' I − ½δθ̂^ for small errors). Markley & Crassidis neglect this term; with an unobserved heading
(no magnetometer, σ_ψ ~ 1 rad) that left the heading's large variance behind in the old body frame at every tilt
correction, the accelerometer updates then moved the heading through the spurious correlation, and the estimate
lost 14° of heading in 2 s on a static vehicle (docs/estimation.md; the test
``test_mekf_heading_holds_without_a_magnetometer``).
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import jax
import jax.numpy as jnp
from jax import Array

from quadctl import model, so3
from quadctl._jax import pytree_dataclass
from quadctl.controllers.gains import gain
from quadctl.estimation._common import (
    DEFAULT_MAG_REF,
    E3,
    FixAccel,
    Held,
    ImuSamples,
    body_samples,
    closed,
    gain_arrays,
    guard_finite,
    hold,
    make_gains,
    track_fix_accel,
    unit,
)
from quadctl.estimation.base import Measurements
from quadctl.model import State

__all__ = ["MEKF", "MEKFGains", "MEKFState", "joseph_update", "mekf_correct", "mekf_propagate"]

#: BMI088 gyroscope noise density, 0.014 °/s/√Hz (Bosch BMI088 datasheet, BST-BMI088-DS001, Table 2) [rad/s/√Hz].
BMI088_GYRO_DENSITY = math.radians(0.014)
#: BMI088 accelerometer noise density, 120 µg/√Hz at ±3 g (same datasheet, Table 1) [m/s²/√Hz].
BMI088_ACCEL_DENSITY = 120e-6 * model.G


@pytree_dataclass
class MEKFGains:
    """Noise model, gates and initial uncertainty of the MEKF: unit and allowed range on each field (:func:`gain`),
    defaults in :meth:`default`."""

    gyro_density: Array = gain("rad/s/√Hz", closed(1e-9, 1.0))  # () σ_v, gyro white noise
    bias_walk: Array = gain("rad/s²/√Hz", closed(0.0, 1.0), tunable=True)  # () σ_u, gyro bias random walk
    accel_density: Array = gain("m/s²/√Hz", closed(1e-9, 10.0))  # () N_a, accelerometer white noise
    accel_dyn: Array = gain("m/s²", closed(0.0, 100.0), tunable=True)  # () σ_dyn, unmodelled acceleration per axis
    accel_gate: Array = gain("m/s²", closed(0.0, 100.0))  # () skip an accelerometer when | ‖a‖ − ‖f‖ | exceeds this
    fix_accel_tau: Array = gain("s", closed(0.0, 10.0), tunable=True)  # () low-pass of â from the fix; 0: â = 0
    mag_sigma: Array = gain("µT", closed(1e-6, 1e3), tunable=True)  # () σ_m, magnetometer noise per axis and sample
    mag_gate: Array = gain("µT", closed(0.0, 1e4))  # () skip a magnetometer when | ‖m‖ − ‖mag_ref‖ | exceeds this
    mag_ref: Array = gain("µT", closed(1e-3, 1e4), norm=True)  # (3,) world magnetic field (x east, y north, z up)
    sigma_att0: Array = gain("rad", closed(1e-6, math.pi))  # () initial attitude standard deviation per axis
    sigma_bias0: Array = gain("rad/s", closed(1e-9, 10.0))  # () initial bias standard deviation per axis
    g: Array = gain("m/s²", closed(0.1, 100.0))  # () gravity

    @staticmethod
    def default() -> MEKFGains:
        """Noise densities of the BMI088; σ_u = 1e-4 rad/s²/√Hz lets the bias wander ~0.006 °/s in 10 s (a margin above
        the BMI088's 2 °/h bias instability); σ_dyn = 0.1 m/s² covers vibration and the manoeuvre accelerations the gate
        lets through; the magnetometer noise is a BMM150-class 0.5 µT. The fix's acceleration is off (τ_â = 0, â = 0:
        Markley & Crassidis' model, right for a vehicle at rest or on a gimbal): â lags the vehicle by τ_â, and after a
        shove larger than the gate the late â reads as a tilt (1.9° with τ_â = 0.1 s in
        ``test_bounded_error_and_recovery[mekf-saturation]``, 0.08° without). A flying scenario turns it on
        (``paper-mission-estimated``: τ_â = 0.1 s, which averages a motion-capture fix's 1 cm/s velocity noise at
        100 Hz to σ_â ≈ 0.3 m/s², and σ_dyn = 3 m/s² for that, the rotor vibration and the lever arms)."""
        return MEKFGains(
            **gain_arrays(
                gyro_density=BMI088_GYRO_DENSITY,
                bias_walk=1e-4,
                accel_density=BMI088_ACCEL_DENSITY,
                accel_dyn=0.1,
                accel_gate=1.0,
                fix_accel_tau=0.0,
                mag_sigma=0.5,
                mag_gate=10.0,
                mag_ref=DEFAULT_MAG_REF,
                sigma_att0=1.0,
                sigma_bias0=0.02,
                g=model.G,
            )
        )


@pytree_dataclass
class MEKFState:
    """Filter state: reference attitude, bias, error covariance, held outputs and counters."""

    R: Array  # (3, 3)  R̂, body → world
    b: Array  # (3,) rad/s  b̂, gyro bias (body frame)
    P: Array  # (6, 6)  covariance of (δθ [rad], Δb [rad/s])
    held: Held
    fa: FixAccel  # the vehicle's acceleration â seen by the fix
    rejected: Array  # () int  non-finite samples skipped (and updates dropped for a non-finite result)
    gated: Array  # () int  finite samples skipped by the accelerometer or magnetometer gate


def mekf_propagate(R: Array, b: Array, P: Array, gyro: Array, n_gyro: Array, gains: MEKFGains, dt: float) -> tuple:
    """(R̂⁺, P⁺) of the propagation step (module docstring) with the fused gyro of ``n_gyro`` IMUs."""
    w = (gyro - b) * dt
    sv2 = gains.gyro_density**2 / jnp.maximum(n_gyro, 1.0)
    su2 = gains.bias_walk**2
    I3, Z3 = jnp.eye(3), jnp.zeros((3, 3))
    Phi = jnp.block([[so3.exp(-w), -dt * so3.right_jacobian(w)], [Z3, I3]])
    Q = jnp.block(
        [[(sv2 * dt + su2 * dt**3 / 3.0) * I3, -0.5 * su2 * dt**2 * I3], [-0.5 * su2 * dt**2 * I3, su2 * dt * I3]]
    )
    P = Phi @ P @ Phi.T + Q
    return so3.orthonormalize(R @ so3.exp(w)), 0.5 * (P + P.T)


def joseph_update(P: Array, K: Array, H: Array, Rn: Array) -> Array:
    """P ← (I − KH) P (I − KH)ᵀ + K Rn Kᵀ, symmetrised (valid for any gain K, optimal or not)."""
    A = jnp.eye(P.shape[0]) - K @ H
    P = A @ P @ A.T + K @ Rn @ K.T
    return 0.5 * (P + P.T)


def reset_jacobian(d: Array) -> Array:
    """G (6×6) of the reset R̂ ← R̂ exp(d): the attitude error moves to the new body frame, δθ' = exp(−d^) δθ − d,
    the bias error is unchanged (module docstring)."""
    Z3 = jnp.zeros((3, 3))
    return jnp.block([[so3.exp(-d), Z3], [Z3, jnp.eye(3)]])


def _apply(R: Array, b: Array, P: Array, dx: Array, P_new: Array, use: Array) -> tuple[Array, Array, Array]:
    """The reset R̂ ← R̂ exp(δθ), b̂ ← b̂ + Δb, P ← G P Gᵀ where ``use``; otherwise everything unchanged."""
    d = jnp.where(use, dx[:3], 0.0)
    G = reset_jacobian(d)
    P_new = G @ P_new @ G.T
    R_new = so3.orthonormalize(R @ so3.exp(d))
    return R_new, b + jnp.where(use, dx[3:], 0.0), jnp.where(use, 0.5 * (P_new + P_new.T), P)


def _vertical(R: Array) -> Array:
    """n nᵀ with n = R̂ᵀe3, the world vertical in the body frame: the projector on the heading axis."""
    n = R.T @ E3
    return jnp.outer(n, n)


def _accel_update(
    R: Array, b: Array, P: Array, a: Array, ok: Array, f: Array, aided: Array, gains: MEKFGains, dt: float
) -> tuple:
    """One accelerometer update against the world specific force ``f`` (``aided``: f includes the fix's â; module
    docstring); returns (R̂, b̂, P, gated)."""
    h = R.T @ f
    _, a_norm = unit(a)
    gated = ok & (jnp.abs(a_norm - unit(f)[1]) > gains.accel_gate)
    use = ok & ~gated
    H = jnp.concatenate([so3.hat(h), jnp.zeros((3, 3))], axis=1)
    Rn = (gains.accel_density**2 / dt + gains.accel_dyn**2) * jnp.eye(3)
    S = H @ P @ H.T + Rn
    K = P @ H.T @ model.inv3(S)  # P Hᵀ S⁻¹
    T = jnp.eye(3) - jnp.where(aided, 1.0, 0.0) * _vertical(R)
    K = jnp.concatenate([T @ K[:3], T @ K[3:]])  # aided by the fix's â: tilt only, attitude and bias
    dx = K @ (a - h)
    return (*_apply(R, b, P, dx, joseph_update(P, K, H, Rn), use), gated)


def _mag_update(R: Array, b: Array, P: Array, m: Array, ok: Array, gains: MEKFGains) -> tuple:
    """One yaw-only magnetometer update (module docstring); returns (R̂, b̂, P, gated)."""
    _, m_norm = unit(m)
    gated = ok & (jnp.abs(m_norm - unit(gains.mag_ref)[1]) > gains.mag_gate)
    flat = jnp.array([1.0, 1.0, 0.0])
    h_meas, h_norm = unit((R @ m) * flat)
    h_ref, _ = unit(gains.mag_ref * flat)
    use = ok & ~gated & (h_norm > 1e-6 * m_norm)  # a field along the vertical says nothing about yaw
    z = jnp.arctan2(jnp.cross(h_meas, h_ref)[2], jnp.dot(h_meas, h_ref))
    m0 = gains.mag_ref
    c = E3 - m0[2] / jnp.maximum(m0[0] ** 2 + m0[1] ** 2, 1e-300) * (m0 * flat)
    H = jnp.concatenate([c @ R, jnp.zeros(3)])[None, :]  # ∂z/∂δθ: heading, plus the inclination's tilt coupling
    Rn = (gains.mag_sigma / jnp.maximum(h_norm, 1e-9)) ** 2 * jnp.ones((1, 1))
    S = H @ P @ H.T + Rn
    K = (P @ H.T) / S
    N = _vertical(R)
    K = jnp.concatenate([N @ K[:3], N @ K[3:]])  # yaw only: attitude and bias corrected along the world vertical
    dx = K[:, 0] * z
    return (*_apply(R, b, P, dx, joseph_update(P, K, H, Rn), use), gated)


def mekf_correct(
    R: Array,
    b: Array,
    P: Array,
    imu: ImuSamples,
    gains: MEKFGains,
    dt: float,
    a_hat: Array | None = None,
    aided: Array | bool = False,
) -> tuple:
    """Every valid IMU's accelerometer (against f = â + g e3; â = ``a_hat``, zero when None; ``aided``: â is the
    fix's, and the gain is then tilt-only), then every valid magnetometer, each followed by its reset (a scan over
    the IMUs: one traced update, not one per IMU). Returns (R̂, b̂, P, number gated)."""
    f = gains.g * E3 + (0.0 if a_hat is None else a_hat)
    aided = jnp.asarray(aided, bool)

    def accel(c: tuple, s: tuple) -> tuple:
        R, b, P, n = c
        R, b, P, gi = _accel_update(R, b, P, s[0], s[1], f, aided, gains, dt)
        return (R, b, P, n + gi), None

    def mag(c: tuple, s: tuple) -> tuple:
        R, b, P, n = c
        R, b, P, gi = _mag_update(R, b, P, s[0], s[1], gains)
        return (R, b, P, n + gi), None

    c = (R, b, P, jnp.zeros((), int))
    c, _ = jax.lax.scan(accel, c, (imu.accel, imu.imu_ok))
    c, _ = jax.lax.scan(mag, c, (imu.mag, imu.mag_ok))
    return c


@pytree_dataclass
class MEKF:
    """Attitude + gyro-bias MEKF fusing several IMUs (module docstring); implements
    :class:`quadctl.estimation.base.Estimator`. p and v are the last valid fix (held), ω = ω̃ − b̂; for a filtered,
    latency-compensated p and v use :class:`quadctl.estimation.position_ekf.PositionEKF`, which runs this filter."""

    gains: MEKFGains
    name: ClassVar[str] = "mekf"

    @staticmethod
    def make(**gains: object) -> MEKF:
        """Validated filter: gains by name (:class:`MEKFGains`)."""
        return MEKF(gains=make_gains(MEKFGains, "mekf", gains))

    def init(self, x0: State, meas: Measurements) -> MEKFState:
        """Start at the initial guess x0.R with zero bias and P = diag(σ_att0² I, σ_bias0² I)."""
        g = self.gains
        P0 = jnp.diag(jnp.concatenate([jnp.full(3, g.sigma_att0**2), jnp.full(3, g.sigma_bias0**2)]))
        zero = jnp.zeros((), int)
        return MEKFState(
            R=jnp.asarray(x0.R, float),
            b=jnp.zeros(3),
            P=P0,
            held=Held.start(x0),
            fa=FixAccel.start(),
            rejected=zero,
            gated=zero,
        )

    def update(self, est: MEKFState, meas: Measurements, dt: float) -> tuple[State, MEKFState]:
        imu = body_samples(meas)
        held, gyro, rejected = hold(est.held, meas, imu)
        n_gyro = jnp.sum(imu.imu_ok)
        v_ok = jnp.asarray(meas.fix_valid, bool) & jnp.all(jnp.isfinite(meas.v_fix))
        fa = track_fix_accel(est.fa, meas.v_fix, v_ok, dt, self.gains.fix_accel_tau)
        R, P = mekf_propagate(est.R, est.b, est.P, gyro, n_gyro.astype(float), self.gains, dt)
        aided = fa.seen & (self.gains.fix_accel_tau > 0.0)
        R, b, P, gated = mekf_correct(R, est.b, P, imu, self.gains, dt, fa.a, aided)
        rejected = est.rejected + imu.rejected + rejected
        new = MEKFState(R=R, b=b, P=P, held=held, fa=fa, rejected=rejected, gated=est.gated + gated)
        new, dropped = guard_finite(new, est)
        new = dataclasses.replace(new, rejected=new.rejected + dropped)
        x_hat = State(p=new.held.p, v=new.held.v, R=new.R, omega=new.held.gyro - new.b, Omega=new.held.Omega)
        return x_hat, new
