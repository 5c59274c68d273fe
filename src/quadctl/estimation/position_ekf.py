"""Position/velocity EKF with latency compensation, cascaded after an attitude filter: the full-state estimator.

``PositionEKF`` runs an attitude filter (default :class:`quadctl.estimation.mekf.MEKF`) and then a Kalman filter on
x = (p, v) ∈ R⁶ (world frame) that propagates with the accelerometer and corrects with the position fix, in the
spirit of PX4's EKF2 (the delayed fix is fused against the state at the time it was measured, and the correction
carried forward to now). The estimate it returns is the full :class:`quadctl.model.State`: p, v from this filter,
R̂ and ω = ω̃ − b̂ from the attitude filter, Ω from the rotor telemetry.

Propagation (strapdown, constant-acceleration over the period), with ā the mean body-frame specific force of the
valid IMUs (the held one when none arrived) and R̂ the attitude estimate::

    f = R̂ ā − g e3                                   world acceleration
    x⁺ = F x + B f,  F = [[I, dt I], [0, I]],  B = [dt²/2 I, dt I]
    P⁺ = F P Fᵀ + q [[dt³/3 I, dt²/2 I], [dt²/2 I, dt I]],   q = N_acc² (velocity random walk)

N_acc is an *effective* acceleration noise density: far above the accelerometer's own (BMI088: 1.2e-3 m/s²/√Hz),
because a tilt error δ of the attitude estimate puts g·δ into f (1° → 0.17 m/s²), and the lever arm, vibration
and accelerometer bias are not modelled. The accelerometer bias is not a state (PX4 estimates it); the fix removes
the drift it causes.

Fix update with latency: the last ``buffer_len`` propagated (x, P) are kept, newest first. A fix that arrives with
age τ (``meas.fix_age``) was measured d = round(τ/dt) periods ago; it is fused against the buffered state x_d::

    K = P_d Hᵀ (H P_d Hᵀ + R_fix)⁻¹,   δ = K (z − H x_d),   ΔP = P_d − P_d⁺ (Joseph form)

and the correction carried forward, exactly for this linear model: buffered entry j ≤ d gets x_j += F^(d−j) δ and
P_j −= F^(d−j) ΔP F^(d−j)ᵀ, with F^m = [[I, m dt I], [0, I]]. This equals fusing the fix at its own time and
re-propagating the stored accelerations as long as fixes arrive in the order they were measured (any fix measured
between then and now would already have been fused). H = [I 0] for the position; with ``fuse_velocity`` the
velocity fix is fused too (H = I₆). A fix older than the buffer, (buffer_len − 1) periods, is skipped and counted
as gated. Default buffer: 16 periods (150 ms of history at a 100 Hz loop): covers motion capture (5–20 ms) and a
GNSS-like receiver (≈100 ms); raise it for slower fixes.
"""

from __future__ import annotations

from typing import Any, ClassVar

import jax.numpy as jnp
from jax import Array

from quadctl import model
from quadctl._jax import pytree_dataclass, static
from quadctl.controllers.gains import gain
from quadctl.errors import ConfigError
from quadctl.estimation._common import E3, body_samples, closed, gain_arrays, guard_finite, make_gains, mean_over
from quadctl.estimation.base import Measurements
from quadctl.estimation.mekf import MEKF, joseph_update
from quadctl.model import State

__all__ = ["BUFFER_RANGE", "PositionEKF", "PositionEKFGains", "PositionEKFState"]

#: Allowed state-buffer length [control periods].
BUFFER_RANGE = (1, 256)


@pytree_dataclass
class PositionEKFGains:
    """Noise model and initial uncertainty of the position/velocity filter: unit and allowed range on each field
    (:func:`gain`), defaults in :meth:`default`."""

    accel_noise: Array = gain("m/s²/√Hz", closed(1e-6, 100.0), tunable=True)  # () N_acc, effective (module doc)
    sigma_p_fix: Array = gain("m", closed(1e-9, 100.0))  # () position-fix noise per axis
    sigma_v_fix: Array = gain("m/s", closed(1e-9, 100.0))  # () velocity-fix noise per axis (with fuse_velocity)
    sigma_p0: Array = gain("m", closed(1e-9, 1e4))  # () initial position standard deviation
    sigma_v0: Array = gain("m/s", closed(1e-9, 1e3))  # () initial velocity standard deviation
    g: Array = gain("m/s²", closed(0.1, 100.0))  # () gravity

    @staticmethod
    def default() -> PositionEKFGains:
        """The fix noise defaults are motion-capture class."""
        return PositionEKFGains(
            **gain_arrays(accel_noise=0.5, sigma_p_fix=0.005, sigma_v_fix=0.05, sigma_p0=1.0, sigma_v0=1.0, g=model.G)
        )


@pytree_dataclass
class PositionEKFState:
    """The attitude filter's state, the (p, v) filter's buffered history and the counters."""

    att: Any  # the attitude filter's state
    x: Array  # (buffer_len, 6)  (p [m], v [m/s]) of the last periods, newest first
    P: Array  # (buffer_len, 6, 6)  their covariances
    f_held: Array  # (3,) m/s²  last body-frame specific force, used when no IMU sample arrives
    rejected: Array  # () int  non-finite fixes skipped (and updates dropped for a non-finite result)
    gated: Array  # () int  fixes older than the buffer


def _F_power(m: Array, dt: float) -> Array:
    """F^m = [[I, m dt I], [0, I]] of the constant-velocity model, for an integer (or array) m ≥ 0."""
    I3, Z3 = jnp.eye(3), jnp.zeros((3, 3))
    m = jnp.asarray(m, float)[..., None, None]
    return jnp.block([[I3 + 0 * m, m * dt * I3], [Z3 + 0 * m, I3 + 0 * m]])


@pytree_dataclass
class PositionEKF:
    """Attitude filter + latency-compensated position/velocity EKF (module docstring); implements
    :class:`quadctl.estimation.base.Estimator` and returns the full state estimate."""

    gains: PositionEKFGains
    attitude: Any  # an attitude estimator of this package (MEKF by default)
    buffer_len: int = static(16)
    fuse_velocity: bool = static(False)
    name: ClassVar[str] = "position-ekf"

    @staticmethod
    def make(
        attitude: Any = None,
        buffer_len: int = 16,
        fuse_velocity: bool = False,
        mag_ref: object = None,
        **gains: object,
    ) -> PositionEKF:
        """Validated filter: gains by name (:class:`PositionEKFGains`), ``buffer_len`` in :data:`BUFFER_RANGE`
        periods, ``attitude`` an estimator (default ``MEKF.make(mag_ref=mag_ref)``; ``mag_ref`` [µT], the world
        field of that default MEKF, is only for the default)."""
        lo, hi = BUFFER_RANGE
        if isinstance(buffer_len, bool) or not isinstance(buffer_len, int) or not lo <= buffer_len <= hi:
            raise ConfigError("position-ekf.buffer_len", buffer_len, f"must be an integer in [{lo}, {hi}] periods")
        if not isinstance(fuse_velocity, bool):
            raise ConfigError("position-ekf.fuse_velocity", fuse_velocity, "must be true or false")
        if attitude is not None and not (hasattr(attitude, "init") and hasattr(attitude, "update")):
            raise ConfigError("position-ekf.attitude", attitude, "must be an estimator (init/update)")
        if attitude is not None and mag_ref is not None:
            raise ConfigError(
                "position-ekf.mag_ref", mag_ref, "only for the default attitude filter (set the given one's)"
            )
        if attitude is None:
            attitude = MEKF.make() if mag_ref is None else MEKF.make(mag_ref=mag_ref)
        return PositionEKF(
            gains=make_gains(PositionEKFGains, "position-ekf", gains),
            attitude=attitude,
            buffer_len=buffer_len,
            fuse_velocity=fuse_velocity,
        )

    def init(self, x0: State, meas: Measurements) -> PositionEKFState:
        """The attitude filter's init, and (p, v) = (x0.p, x0.v) with P = diag(σ_p0² I, σ_v0² I) in every slot."""
        g, n = self.gains, self.buffer_len
        x = jnp.concatenate([jnp.asarray(x0.p, float), jnp.asarray(x0.v, float)])
        P = jnp.diag(jnp.concatenate([jnp.full(3, g.sigma_p0**2), jnp.full(3, g.sigma_v0**2)]))
        zero = jnp.zeros((), int)
        return PositionEKFState(
            att=self.attitude.init(x0, meas),
            x=jnp.broadcast_to(x, (n, 6)),
            P=jnp.broadcast_to(P, (n, 6, 6)),
            f_held=g.g * E3,
            rejected=zero,
            gated=zero,
        )

    def _propagate(self, x: Array, P: Array, f: Array, dt: float) -> tuple[Array, Array]:
        q = self.gains.accel_noise**2
        I3 = jnp.eye(3)
        F = _F_power(1, dt)
        Q = q * jnp.block([[dt**3 / 3 * I3, dt**2 / 2 * I3], [dt**2 / 2 * I3, dt * I3]])
        x = F @ x + jnp.concatenate([0.5 * dt**2 * f, dt * f])
        P = F @ P @ F.T + Q
        return x, 0.5 * (P + P.T)

    def _fix(self, xs: Array, Ps: Array, meas: Measurements, dt: float) -> tuple[Array, Array, Array, Array]:
        """Fuse the (delayed) fix into the buffer; returns (xs, Ps, rejected, gated)."""
        g, n = self.gains, self.buffer_len
        if self.fuse_velocity:
            z, H = jnp.concatenate([meas.p_fix, meas.v_fix]), jnp.eye(6)
            Rn = jnp.diag(jnp.concatenate([jnp.full(3, g.sigma_p_fix**2), jnp.full(3, g.sigma_v_fix**2)]))
        else:
            z, H = meas.p_fix, jnp.eye(3, 6)
            Rn = g.sigma_p_fix**2 * jnp.eye(3)
        new = jnp.asarray(meas.fix_valid, bool)
        finite = jnp.all(jnp.isfinite(z)) & jnp.isfinite(meas.fix_age)
        age = jnp.where(finite, meas.fix_age, 0.0)
        d = jnp.round(jnp.maximum(age, 0.0) / dt).astype(int)
        fits = d <= n - 1
        use = new & finite & fits
        d = jnp.clip(d, 0, n - 1)
        z = jnp.where(finite, z, 0.0)
        x_d, P_d = xs[d], Ps[d]
        S = H @ P_d @ H.T + Rn
        K = jnp.linalg.solve(S, H @ P_d).T
        delta = K @ (z - H @ x_d)
        dP = P_d - joseph_update(P_d, K, H, Rn)
        m = d - jnp.arange(n)  # periods from the fix's time to each buffered entry
        Fm = _F_power(jnp.maximum(m, 0), dt)  # (n, 6, 6)
        carry = use & (m >= 0)
        xs = xs + jnp.where(carry[:, None], Fm @ delta, 0.0)
        Ps = Ps - jnp.where(carry[:, None, None], Fm @ dP @ jnp.swapaxes(Fm, -1, -2), 0.0)
        Ps = 0.5 * (Ps + jnp.swapaxes(Ps, -1, -2))
        return xs, Ps, (new & ~finite).astype(int), (new & finite & ~fits).astype(int)

    def update(self, est: PositionEKFState, meas: Measurements, dt: float) -> tuple[State, PositionEKFState]:
        att_hat, att = self.attitude.update(est.att, meas, dt)
        imu = body_samples(meas)
        f_b, n = mean_over(imu.accel, imu.imu_ok)
        f_b = jnp.where(n > 0, f_b, est.f_held)
        x, P = self._propagate(est.x[0], est.P[0], att_hat.R @ f_b - self.gains.g * E3, dt)
        xs = jnp.concatenate([x[None], est.x[:-1]])
        Ps = jnp.concatenate([P[None], est.P[:-1]])
        xs, Ps, rejected, gated = self._fix(xs, Ps, meas, dt)
        new = PositionEKFState(
            att=att, x=xs, P=Ps, f_held=f_b, rejected=est.rejected + rejected, gated=est.gated + gated
        )
        new, dropped = guard_finite(new, est)
        new = PositionEKFState(
            att=new.att, x=new.x, P=new.P, f_held=new.f_held, rejected=new.rejected + dropped, gated=new.gated
        )
        x_hat = State(p=new.x[0, :3], v=new.x[0, 3:], R=att_hat.R, omega=att_hat.omega, Omega=att_hat.Omega)
        return x_hat, new
