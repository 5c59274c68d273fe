"""Madgwick's gradient-descent orientation filter: S. O. H. Madgwick, A. J. L. Harrison, R. Vaidyanathan,
"Estimation of IMU and MARG orientation using a gradient descent algorithm", IEEE ICORR 2011.

The orientation is a unit quaternion q = (w, x, y, z), body → world (the paper's ˢₑq̂ conjugated: the paper
writes the earth frame relative to the sensor frame). Per period, with the paper's symbols (§ "Orientation from
vector observations", § "Filter fusion algorithm", § "Magnetic distortion compensation", § "Gyroscope bias
drift compensation")::

    f(q, d, s) = q* ⊗ d ⊗ q − s  (= R(q)ᵀd − s)        objective: reference d seen in the body vs measurement s
    ∇f = Jᵀ(q, d) f(q, d, s)                            J = ∂f/∂q, the paper's Jacobian (same polynomial form)
    h = q ⊗ m ⊗ q*,  b = (‖h_xy‖ ê_ref, h_z)            magnetic distortion compensation
    ω_ε = 2 q* ⊗ ∇f/‖∇f‖,  ω_b += ζ ω_ε Δt,  ω_c = ω − ω_b   gyro bias drift compensation
    q̇ = ½ q ⊗ (0, ω_c) − β ∇f/‖∇f‖,  q ← (q + q̇ Δt)/‖·‖  fusion

with the gravity reference d = e3 against a/‖a‖ and the compensated field b against m/‖m‖ (the objective
functions of every valid IMU stacked, each rotated to the body by its ``R_mount``; ω is the mean of their gyros).
The paper puts magnetic north on the earth x axis, b = (b_x, 0, b_z); here the horizontal direction ê_ref is that
of the world field ``mag_ref`` (x east, y north, z up), which is the paper's b when ``mag_ref`` points along +x.
With ζ = 0 this is the ``ahrs`` package's ``Madgwick.updateIMU`` / ``updateMARG`` step for step.
"""

from __future__ import annotations

from typing import ClassVar

import jax
import jax.numpy as jnp
from jax import Array

from quadctl import so3
from quadctl._jax import pytree_dataclass, small_sum
from quadctl.controllers.gains import gain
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
    unit,
)
from quadctl.estimation.base import Measurements
from quadctl.model import State

__all__ = ["Madgwick", "MadgwickGains", "MadgwickState", "madgwick_gradient"]


@pytree_dataclass
class MadgwickGains:
    """Gains of Madgwick's filter: unit and allowed range on each field (:func:`gain`), defaults in
    :meth:`default`."""

    beta: Array = gain("rad/s", closed(0.0, 100.0), tunable=True)  # () gradient step, the paper's β
    zeta: Array = gain("rad/s²", closed(0.0, 10.0), tunable=True)  # () bias drift gain, the paper's ζ
    mag_ref: Array = gain("µT", closed(1e-3, 1e4), norm=True)  # (3,) world field; its horizontal direction is ê_ref

    @staticmethod
    def default() -> MadgwickGains:
        """β = 0.1 rad/s turns the estimate at up to 2β = 0.2 rad/s toward the measurements (a 90° error in ≈ 8 s;
        the paper's β = √(3/4) ω̃_β for a 5°/s gyro error is 0.076); ζ = 0.005 rad/s² moves the bias estimate by at
        most 2ζ = 0.01 rad/s per second."""
        return MadgwickGains(**gain_arrays(beta=0.1, zeta=0.005, mag_ref=DEFAULT_MAG_REF))


@pytree_dataclass
class MadgwickState:
    """Filter state: orientation quaternion, gyro-bias estimate ω_b, held outputs and the rejected count."""

    q: Array  # (4,)  (w, x, y, z), body → world
    w_b: Array  # (3,) rad/s  ω_b, gyro bias (body frame)
    held: Held
    rejected: Array  # () int  non-finite samples skipped (and updates dropped for a non-finite result)


def _seen_from_body(q: Array, d: Array) -> Array:
    """R(q)ᵀ d in the paper's polynomial form (``ahrs``'s too): the Jacobian of this in q is the paper's J."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    Rt = jnp.stack(
        [
            jnp.stack([2 * (0.5 - y * y - z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)]),
            jnp.stack([2 * (x * y - w * z), 2 * (0.5 - x * x - z * z), 2 * (w * x + y * z)]),
            jnp.stack([2 * (w * y + x * z), 2 * (y * z - w * x), 2 * (0.5 - x * x - y * y)]),
        ]
    )
    return Rt @ d


def madgwick_gradient(q: Array, imu: ImuSamples, mag_ref: Array) -> Array:
    """∇f = Σ Jᵀf over every valid IMU's gravity and (compensated) magnetic objective functions, shape (4,)."""
    e_ref = unit(mag_ref * jnp.array([1.0, 1.0, 0.0]))[0]
    q_conj = q * jnp.array([1.0, -1.0, -1.0, -1.0])

    def one(a: Array, m: Array, imu_ok: Array, mag_ok: Array) -> Array:
        a_hat, m_hat = unit(a)[0], unit(m)[0]
        h = so3.quat_mul(so3.quat_mul(q, jnp.concatenate([jnp.zeros(1), m_hat])), q_conj)
        b = unit(h[1:3])[1] * e_ref + h[3] * E3  # magnetic distortion compensation
        use_m = imu_ok & mag_ok  # as in the paper (and ahrs), the MARG objective needs both

        def f(qq: Array) -> Array:
            f_g = _seen_from_body(qq, E3) - a_hat
            f_b = jnp.where(use_m, _seen_from_body(qq, b) - m_hat, 0.0)
            return jnp.concatenate([f_g, f_b])

        return jnp.where(imu_ok, jax.jacfwd(f)(q).T @ f(q), 0.0)

    return small_sum(jax.vmap(one)(imu.accel, imu.mag, imu.imu_ok, imu.mag_ok))


@pytree_dataclass
class Madgwick:
    """Madgwick's gradient-descent AHRS (module docstring); implements :class:`quadctl.estimation.base.Estimator`.
    p and v are the last valid fix (held), ω = ω_gyro − ω_b."""

    gains: MadgwickGains
    name: ClassVar[str] = "madgwick"

    @staticmethod
    def make(**gains: object) -> Madgwick:
        """Validated filter: gains by name (:class:`MadgwickGains`)."""
        return Madgwick(gains=make_gains(MadgwickGains, "madgwick", gains))

    def init(self, x0: State, meas: Measurements) -> MadgwickState:
        """Start at the initial guess x0.R with zero bias."""
        return MadgwickState(
            q=so3.quat_from_matrix(jnp.asarray(x0.R, float)),
            w_b=jnp.zeros(3),
            held=Held.start(x0),
            rejected=jnp.zeros((), int),
        )

    def update(self, est: MadgwickState, meas: Measurements, dt: float) -> tuple[State, MadgwickState]:
        g = self.gains
        imu = body_samples(meas)
        held, omega, rejected = hold(est.held, meas, imu)
        q = est.q
        grad = madgwick_gradient(q, imu, g.mag_ref)
        step, _ = unit(grad)  # ∇f/‖∇f‖ (0 when ∇f = 0)
        w_eps = 2.0 * so3.quat_mul(q * jnp.array([1.0, -1.0, -1.0, -1.0]), step)[1:]
        w_b = est.w_b + g.zeta * w_eps * dt
        w_c = omega - w_b
        q_dot = 0.5 * so3.quat_mul(q, jnp.concatenate([jnp.zeros(1), w_c])) - g.beta * step
        q_new = q + q_dot * dt
        q_new = q_new / jnp.sqrt(small_sum(q_new * q_new))
        new = MadgwickState(q=q_new, w_b=w_b, held=held, rejected=est.rejected + imu.rejected + rejected)
        new, dropped = guard_finite(new, est)
        new = MadgwickState(q=new.q, w_b=new.w_b, held=new.held, rejected=new.rejected + dropped)
        R = so3.matrix_from_quat(new.q)
        x_hat = State(p=new.held.p, v=new.held.v, R=R, omega=new.held.gyro - new.w_b, Omega=new.held.Omega)
        return x_hat, new
