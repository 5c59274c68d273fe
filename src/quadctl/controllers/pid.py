"""Cascaded PID in the structure of PX4's multicopter stack (baseline of controller-spec §6).

Loops, outer to inner (PX4 module in brackets)::

    v_sp = v_d − K_pos e_p                                                 [PositionControl, position P]
    a_sp = a_d + K_vel(v_sp − v) + I_v − K_Dv a_meas,  İ_v = K_Iv(v_sp − v)  [PositionControl, velocity PID]
    F_d  = m0 · safeguard(a_sp + g e3),  R_d from b3d and ψ_d (eq 24),  f = F_dᵀ R e3
    ω_sp = K_att ⊙ e_att (+ RᵀR_d ω_d)                                     [AttitudeControl, attitude P]
    τ    = J0(K_r e_ω + I_ω − K_dr ω̇_meas) + ω × J0ω,  İ_ω = K_Ir e_ω,  e_ω = ω_sp − ω   [RateControl, PID]

Attitude error ``e_att`` (static option ``attitude``):

* ``"quaternion"`` (PX4's AttitudeControl): tilt-prioritised. The reduced attitude turns the body z axis onto
  the desired one by the shortest arc; the yaw part of the remaining rotation is scaled by the yaw weight w
  (and the yaw gain by 1/w, so the small-angle yaw gain is still K_att,z); then
  e_att = 2 sin(θ_e/2) n_e from q_e = q⁻¹ ⊗ q_d with the sign chosen so that q_e,w ≥ 0 (shortest way).
* ``"euler"``: ZYX Euler-angle error, raw for roll and pitch (*not* wrapped) and wrapped for yaw, mapped to
  body rates by W(Θ) (ω = W(Θ) Θ̇). From roll +120° to −120° it turns 240° the long way (spec §5.2).

The integrators hold the integral *times its gain* (PX4's convention), so their clamps are in output units:
|I_v| ≤ 5 m/s² (spec §6 "anti-windup ±5") and |I_ω| ≤ I_ω,max [rad/s²]. Anti-windup: an axis stops integrating
while its output is saturated in the direction the error would push it (conditional integration): the
safeguard of the thrust vector for I_v (and the mixer's collective for z), the mixer's applied u versus the
requested u for I_ω. The mixer flags come from the *same* control period (the integrators are updated after
mixing), so there is no one-period delay. Derivative terms act on measurements (dirty derivatives with time
constant τ_D) and are off by default. Attitude-only mode: R_d = ref.R, ω_d = ref.omega, collective at nominal
hover, position loop and I_v frozen.
"""

from __future__ import annotations

from dataclasses import replace

import jax.numpy as jnp
import numpy as np
from jax import Array

from quadctl import model, so3
from quadctl._jax import pytree_dataclass, small_norm, small_sum, static, strong
from quadctl.controllers.adsc import ADSCGains
from quadctl.controllers.base import (
    Command,
    attitude_from_thrust,
    finish,
    guard_inputs,
    hover_collective,
    safeguard_thrust_vector,
)
from quadctl.controllers.gains import FRACTION, NONNEGATIVE, gain
from quadctl.errors import ConfigError
from quadctl.model import QuadrotorParams, State
from quadctl.trajectory import Reference

__all__ = [
    "ATTITUDE_VARIANTS",
    "PID",
    "RATE_INT_LIMIT_FRACTION",
    "VEL_INT_LIMIT",
    "PIDGains",
    "PIDState",
    "euler_attitude_error",
    "euler_rates_to_body",
    "quat_attitude_error",
    "rate_integrator_limit",
]

#: Attitude-error variants of :class:`PID`.
ATTITUDE_VARIANTS = ("quaternion", "euler")
#: Clamp of the velocity integrator I_v [m/s²] (spec §6 "anti-windup ±5").
VEL_INT_LIMIT = 5.0
#: Rate integrator clamp as a fraction of the torque authority at hover collective (PX4 MC_RR_INT_LIM = 0.3).
RATE_INT_LIMIT_FRACTION = 0.3
#: Excess [m/s²] below which the thrust vector counts as unsaturated by the safeguard.
_SAT_TOL = 1e-9
#: Relative excess below which a mixer input counts as unsaturated (|u_req − u_applied| ≤ tol·(1 + |u_req|)).
_MIX_RTOL = 1e-6

_E3 = np.array([0.0, 0.0, 1.0])  # a host constant: a module-level jnp array compiles a program at import


@pytree_dataclass
class PIDGains:
    """Gains of the cascaded PID (per axis, element-wise; (3,) arrays unless noted).

    Attributes
    ----------
    K_pos : position P, v_sp = v_d − K_pos e_p [1/s]
    K_vel : velocity P [1/s]
    K_Iv : velocity I [1/s²]
    K_Dv : velocity D on the measured acceleration [-] (m/s² per m/s²; 0 by default)
    I_v_max : velocity-integrator clamp [m/s²]
    K_att : attitude P, ω_sp = K_att e_att [1/s]
    yaw_weight : PX4 yaw weight w ∈ (0, 1] of the quaternion variant [-], scalar
    K_r : rate P [1/s]
    K_Ir : rate I [1/s²]
    K_dr : rate D on the measured angular acceleration [-] (0 by default)
    I_w_max : rate-integrator clamp [rad/s²] (times J0: a torque)
    tau_D : time constant of both dirty derivatives (acceleration, angular acceleration) [s], scalar

    Each field declares its unit, allowed range and whether the tuner searches it (:func:`~quadctl.controllers.
    gains.gain`).
    """

    K_pos: Array = gain("1/s", tunable=True)  # (3,)
    K_vel: Array = gain("1/s", tunable=True)  # (3,)
    K_Iv: Array = gain("1/s²", NONNEGATIVE, tunable=True)  # (3,)
    K_Dv: Array = gain("-", NONNEGATIVE)  # (3,)
    I_v_max: Array = gain("m/s²", NONNEGATIVE)  # (3,)
    K_att: Array = gain("1/s", tunable=True)  # (3,)
    yaw_weight: Array = gain("-", FRACTION)  # ()
    K_r: Array = gain("1/s", tunable=True)  # (3,)
    K_Ir: Array = gain("1/s²", NONNEGATIVE, tunable=True)  # (3,)
    K_dr: Array = gain("-", NONNEGATIVE)  # (3,)
    I_w_max: Array = gain("rad/s²", NONNEGATIVE)  # (3,)
    tau_D: Array = gain("s")  # ()

    @staticmethod
    def matched(adsc: ADSCGains, nominal: QuadrotorParams) -> PIDGains:
        """The "matched" setting of spec §6: the linearised closed loop of an ADSC with gains ``adsc``.

        K_pos = K_pΛ_p/(Λ_p + K_p) and K_vel = Λ_p + K_p give ë = −K_vel ė − K_vel K_pos e (poles at −Λ_p, −K_p,
        the same characteristic polynomial); K_att = K_R, K_r = K_ω (ADSC's linearised ë = −K_ωK_R e − K_ω ė),
        K_Ir = K_ω/2; per axis. Not from ADSC: K_Iv = (1, 1, 2) 1/s², I_v clamp ±5 m/s², the rate-integrator
        clamp 0.3 of the torque authority at hover collective divided by J0,ii (PX4's MC_RR_INT_LIM = 0.3 of the
        normalised torque; :func:`rate_integrator_limit`), yaw weight 0.4 (PX4 MC_YAW_WEIGHT), D terms off,
        τ_D = 10 ms.
        """
        Lambda_p, K_p, K_w = adsc.Lambda_p, adsc.K_p, adsc.K_omega
        return strong(
            PIDGains(
                K_pos=K_p * Lambda_p / (Lambda_p + K_p),
                K_vel=Lambda_p + K_p,
                K_Iv=[1.0, 1.0, 2.0],
                K_Dv=jnp.zeros(3),
                I_v_max=jnp.full(3, VEL_INT_LIMIT),
                K_att=adsc.K_R,
                yaw_weight=0.4,
                K_r=K_w,
                K_Ir=K_w / 2.0,
                K_dr=jnp.zeros(3),
                I_w_max=rate_integrator_limit(nominal),
                tau_D=0.01,
            ),
            float,
        )

    @staticmethod
    def default(nominal: QuadrotorParams) -> PIDGains:
        """:meth:`matched` to :meth:`ADSCGains.default`: K_pos = (0.857, 0.857, 1.2) 1/s, K_vel = (3.5, 3.5, 5)
        1/s, K_att = (8, 8, 4) 1/s, K_r = (30, 30, 15) 1/s, K_Ir = (15, 15, 7.5) 1/s²; the rate-integrator clamp is
        (72, 72, 2.9) rad/s² on the Table-2 vehicle, i.e. (0.72, 0.72, 0.29) N m."""
        return PIDGains.matched(ADSCGains.default(), nominal)

    @staticmethod
    def paper_style(nominal: QuadrotorParams) -> PIDGains:
        """A plausible "off-the-shelf" tuning like the paper's PID baseline (not bandwidth-matched).

        Position and velocity gains are PX4's defaults in acceleration units (MPC_XY_P = 0.95,
        MPC_Z_P = 1.0, MPC_XY_VEL_P_ACC = 1.8, MPC_Z_VEL_P_ACC = 4.0, MPC_XY_VEL_I_ACC = 0.4,
        MPC_Z_VEL_I_ACC = 2.0, MPC_XY_VEL_D_ACC = 0.2). Attitude K_att = (4, 4, 2) 1/s and rate
        K_r = (15, 15, 8) 1/s: about half the matched attitude bandwidth, still ζ ≈ 1 (K_r ≈ 4 K_att);
        K_Ir = K_r/2. Clamps, yaw weight and τ_D as in :meth:`default`.
        """
        d = PIDGains.default(nominal)
        K_r = jnp.array([15.0, 15.0, 8.0])
        return strong(
            PIDGains(
                K_pos=[0.95, 0.95, 1.0],
                K_vel=[1.8, 1.8, 4.0],
                K_Iv=[0.4, 0.4, 2.0],
                K_Dv=[0.2, 0.2, 0.0],
                I_v_max=d.I_v_max,
                K_att=[4.0, 4.0, 2.0],
                yaw_weight=d.yaw_weight,
                K_r=K_r,
                K_Ir=K_r / 2.0,
                K_dr=jnp.zeros(3),
                I_w_max=d.I_w_max,
                tau_D=d.tau_D,
            ),
            float,
        )


def rate_integrator_limit(nominal: QuadrotorParams) -> Array:
    """RATE_INT_LIMIT_FRACTION × (torque authority at hover collective) / J0,ii [rad/s²], shape (3,).

    Authority: roll/pitch K_b·2l·δ and yaw K_b K_d·4δ with δ = min(Ω²max − Ω²h, Ω²h − Ω²min) (spec §1.6).
    """
    w2h = nominal.m * nominal.g / (4.0 * nominal.K_b)
    delta = jnp.minimum(nominal.omega_max**2 - w2h, w2h - nominal.omega_min**2)
    tau_max = jnp.stack(
        [
            nominal.K_b * 2.0 * nominal.l * delta,
            nominal.K_b * 2.0 * nominal.l * delta,
            nominal.K_b * nominal.K_d * 4.0 * delta,
        ]
    )
    return RATE_INT_LIMIT_FRACTION * tau_max / jnp.diag(nominal.J)


@pytree_dataclass
class PIDState:
    """Controller state.

    Attributes
    ----------
    I_v : velocity integrator [m/s²], (3,)
    I_w : rate integrator [rad/s²], (3,)
    v_prev : previous velocity [m/s], (3,);  a_f : filtered acceleration [m/s²], (3,)
    w_prev : previous body rate [rad/s], (3,);  wdot_f : filtered angular acceleration [rad/s²], (3,)
    """

    I_v: Array
    I_w: Array
    v_prev: Array
    a_f: Array
    w_prev: Array
    wdot_f: Array


# ---------------------------------------------------------------------------------------------------------
# Attitude errors
# ---------------------------------------------------------------------------------------------------------


def _qmul(a: Array, b: Array) -> Array:
    """Hamilton product a ⊗ b of quaternions (w, x, y, z)."""
    aw, av = a[0], a[1:]
    bw, bv = b[0], b[1:]
    return jnp.concatenate([jnp.atleast_1d(aw * bw - jnp.dot(av, bv)), aw * bv + bw * av + jnp.cross(av, bv)])


def _qinv(q: Array) -> Array:
    """Inverse (conjugate) of a unit quaternion."""
    return q * jnp.array([1.0, -1.0, -1.0, -1.0])


def _canonical(q: Array) -> Array:
    """q or −q, whichever has w ≥ 0."""
    return jnp.where(q[0] < 0.0, -q, q)


def _safe_normalize(q: Array) -> Array:
    n2 = small_sum(q * q)
    return q / jnp.sqrt(jnp.where(n2 > 0.0, n2, 1.0))


def _quat_between(src: Array, dst: Array) -> Array:
    """Shortest-arc rotation taking unit vector src onto dst (PX4 ``Quatf(src, dst)``), (w, x, y, z)."""
    cr = jnp.cross(src, dst)
    dt = jnp.dot(src, dst)
    opposite = (small_sum(cr * cr) < 1e-10) & (dt < 0.0)
    # antiparallel: 180° about an axis ⟂ src (src × the basis vector least aligned with src)
    a = jnp.abs(src)
    basis = jnp.eye(3)[jnp.argmin(a)]
    q_opp = jnp.concatenate([jnp.zeros(1), jnp.cross(src, basis)])
    q_reg = jnp.concatenate([jnp.atleast_1d(dt + 1.0), cr])  # half-way quaternion for unit src, dst
    return _safe_normalize(jnp.where(opposite, q_opp, q_reg))


def _z_axis(q: Array) -> Array:
    """Body z axis in the inertial frame, R(q) e3, of a (not necessarily unit) quaternion."""
    w, x, y, z = q / small_norm(q)
    return jnp.stack([2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)])


def quat_attitude_error(q: Array, q_d: Array, yaw_weight: Array | float = 1.0) -> Array:
    """PX4 AttitudeControl attitude error e = 2 sin(θ_e/2) n_e [rad-like] in body axes, shape (3,).

    ``q`` is the attitude, ``q_d`` the desired one: unit quaternions (w, x, y, z), body → inertial, of
    either sign. With ``yaw_weight`` = 1 this is 2·imag(q_e) for q_e = q⁻¹ ⊗ q_d with q_e,w ≥ 0. With
    w < 1 the yaw part of the error left after the shortest tilt correction is scaled down (PX4:
    cos(w acos q_mix,w), sin(w asin q_mix,z); written here with the equivalent half angle
    atan2(q_mix,z, q_mix,w), whose derivative stays finite). Invariant under q → −q and q_d → −q_d.
    """
    e_z, e_z_d = _z_axis(q), _z_axis(q_d)
    q_tilt = _quat_between(e_z, e_z_d)
    singular = (jnp.abs(q_tilt[1]) > 1.0 - 1e-5) | (jnp.abs(q_tilt[2]) > 1.0 - 1e-5)
    qd_red = jnp.where(singular, q_d, _qmul(q_tilt, q))  # reduced desired attitude (tilt only)
    q_mix = _canonical(_qmul(_qinv(qd_red), q_d))  # the remaining rotation, about e3
    half = yaw_weight * jnp.arctan2(q_mix[3], q_mix[0])
    z = 0.0 * half
    qd = _qmul(qd_red, jnp.stack([jnp.cos(half), z, z, jnp.sin(half)]))
    q_e = _canonical(_qmul(_qinv(q), qd))
    return 2.0 * q_e[1:]


def euler_attitude_error(R: Array, R_d: Array) -> Array:
    """ZYX Euler error Θ_d − Θ [rad]: roll and pitch raw (not wrapped), yaw wrapped to (−π, π]."""
    e = so3.euler_zyx(R_d) - so3.euler_zyx(R)
    return e.at[2].set(so3.wrap_angle(e[2]))


def euler_rates_to_body(theta: Array) -> Array:
    """W(Θ) with ω = W(Θ) Θ̇ for ZYX Euler angles Θ = (φ, θ, ψ) [rad] (body rates from Euler rates)."""
    phi, th = theta[0], theta[1]
    s, c, st, ct = jnp.sin(phi), jnp.cos(phi), jnp.sin(th), jnp.cos(th)
    z, o = 0.0 * phi, 1.0 + 0.0 * phi
    return jnp.stack([jnp.stack([o, z, -st]), jnp.stack([z, c, s * ct]), jnp.stack([z, -s, c * ct])])


# ---------------------------------------------------------------------------------------------------------
# Controller
# ---------------------------------------------------------------------------------------------------------


def _hold(excess: Array, error: Array, tol: Array | float) -> Array:
    """Conditional integration: hold where the output is saturated and the error pushes further into it."""
    return (jnp.abs(excess) > tol) & (excess * error > 0.0)


@pytree_dataclass
class PID:
    """Cascaded PID, PX4 structure (see the module docstring).

    ``gains`` is a :class:`PIDGains`; ``nominal`` the model the controller believes in; ``attitude`` the
    attitude-error variant, ``"quaternion"`` (name ``"pid"``) or ``"euler"`` (name ``"pid-euler"``).
    """

    gains: PIDGains
    nominal: QuadrotorParams
    attitude: str = static("quaternion")
    mixer: str = static(model.DEFAULT_MIXER)

    def __post_init__(self) -> None:
        if self.attitude not in ATTITUDE_VARIANTS:
            raise ConfigError("controller.attitude", self.attitude, f"must be one of {ATTITUDE_VARIANTS}")

    @property
    def name(self) -> str:
        """``"pid"`` (quaternion variant) or ``"pid-euler"``."""
        return "pid" if self.attitude == "quaternion" else "pid-euler"

    def init(self, x: State, ref: Reference) -> PIDState:
        z = jnp.zeros(3)
        return PIDState(I_v=z, I_w=z, v_prev=x.v, a_f=z, w_prev=x.omega, wdot_f=z)

    def _rate_setpoint(self, R: Array, R_d: Array) -> tuple[Array, Array]:
        """(ω_sp [rad/s], e_att) of the attitude P loop."""
        g = self.gains
        if self.attitude == "quaternion":
            e_att = quat_attitude_error(so3.quat_from_matrix(R), so3.quat_from_matrix(R_d), g.yaw_weight)
            w = g.yaw_weight
            # PX4 divides the yaw gain by the yaw weight, so the small-angle yaw gain stays K_att,z
            k_z = jnp.where(w > 1e-4, g.K_att[2] / jnp.where(w > 1e-4, w, 1.0), g.K_att[2])
            return g.K_att.at[2].set(k_z) * e_att, e_att
        e_att = euler_attitude_error(R, R_d)
        return euler_rates_to_body(so3.euler_zyx(R)) @ (g.K_att * e_att), e_att

    @guard_inputs
    def update(self, x: State, ref: Reference, cstate: PIDState, dt: float) -> tuple[Command, PIDState]:
        g, nom, cs = self.gains, self.nominal, cstate
        a_f = (g.tau_D * cs.a_f + (x.v - cs.v_prev)) / (g.tau_D + dt)  # dirty derivative of v
        wdot_f = (g.tau_D * cs.wdot_f + (x.omega - cs.w_prev)) / (g.tau_D + dt)  # dirty derivative of ω
        if ref.attitude_only:
            R_d, u_v, w_ff = ref.R, hover_collective(nom), ref.omega
            e_vel, q_excess = jnp.zeros(3), jnp.zeros(3)
        else:
            v_sp = ref.v - g.K_pos * (x.p - ref.p)  # position P
            e_vel = v_sp - x.v
            a_sp = ref.a + g.K_vel * e_vel + cs.I_v - g.K_Dv * a_f  # velocity PID
            q_raw = a_sp + nom.g * _E3
            q = safeguard_thrust_vector(q_raw, nom.g)
            q_excess = q_raw - q
            R_d = attitude_from_thrust(q / small_norm(q), ref.psi)
            u_v = nom.m * jnp.dot(q, x.R @ _E3) / nom.K_b  # f = F_dᵀ R e3
            w_ff = jnp.zeros(3)
        rate_sp, e_att = self._rate_setpoint(x.R, R_d)
        rate_sp = rate_sp + x.R.T @ R_d @ w_ff
        e_w = rate_sp - x.omega
        alpha = g.K_r * e_w + cs.I_w - g.K_dr * wdot_f  # rate PID [rad/s²]
        tau = nom.J @ alpha + jnp.cross(x.omega, nom.J @ x.omega)
        u = jnp.concatenate([jnp.atleast_1d(u_v), tau / model.input_gains(nom)])
        cmd = finish(u, R_d, nom, {}, self.mixer)
        u_excess = u - cmd.u  # requested − applied by the mixer
        tol_u = _MIX_RTOL * (1.0 + jnp.abs(u))
        hold_w = _hold(u_excess[1:], e_w, tol_u[1:])
        I_w = jnp.clip(jnp.where(hold_w, cs.I_w, cs.I_w + dt * g.K_Ir * e_w), -g.I_w_max, g.I_w_max)
        hold_v = _hold(q_excess, e_vel, _SAT_TOL)
        hold_v = hold_v.at[2].set(hold_v[2] | _hold(u_excess[0], e_vel[2], tol_u[0]))
        if ref.attitude_only:
            I_v = cs.I_v
        else:
            I_v = jnp.clip(jnp.where(hold_v, cs.I_v, cs.I_v + dt * g.K_Iv * e_vel), -g.I_v_max, g.I_v_max)
        internals = {
            "e_att": e_att,
            "rate_sp": rate_sp,
            "e_omega": e_w,
            "I_v": I_v,
            "I_w": I_w,
            "hold_v": hold_v.astype(u.dtype),
            "hold_w": hold_w.astype(u.dtype),
        }
        new = PIDState(I_v=I_v, I_w=I_w, v_prev=x.v, a_f=a_f, w_prev=x.omega, wdot_f=wdot_f)
        return replace(cmd, internals=internals), new
