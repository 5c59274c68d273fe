"""Incremental nonlinear dynamic inversion (INDI) of the thrust and attitude loops.

Attitude (and thrust) loop: E. J. J. Smeur, Q. Chu, G. C. H. E. de Croon, "Adaptive Incremental Nonlinear Dynamic
Inversion for Attitude Control of Micro Air Vehicles", JGCD 39(3), 2016 ([Smeur]). Position/attitude front end:
E. Tal, S. Karaman, "Accurate Tracking of Aggressive Quadrotor Trajectories Using Incremental Nonlinear Dynamic
Inversion and Differential Flatness", IEEE TCST 29(3), 2021 ([TK]). Choices the papers leave open, and the reason
for each, are in ``docs/controllers.md``; labels in brackets name the step of the paper a line implements.

INDI replaces the model of everything except the control effectiveness by a *measurement* of its effect: the
filtered angular acceleration ω̇_f and the torque τ_f that the filtered, *measured* rotor speeds produced. Both pass
through the same second-order low-pass H(s) = ω_f²/(s² + 2ζ_f ω_f s + ω_f²), so they are synchronised [Smeur, filter
synchronisation]; the commanded torque is the measured one plus the increment that turns the measured angular
acceleration into the wanted one::

    a_c = a_d − k_x e_p − k_v e_v                                    [TK, position loop]
    τ_c = τ_f + a_c − a_f,  τ_f = H[(K_b0/m0) ΣΩ² R e3], a_f = d/dt H[v]   [TK, thrust-vector increment]
    safeguard (q_z ≥ 0.2 g, tilt ≤ 60°), b3c = τ_c/‖τ_c‖, R_d as ADSC eq (24), u_v = m0 τ_cᵀRe3 / K_b0
    ω_c = RᵀR_d Ω_d + K_ξ ξ,  ξ = 2 sin(θ/2) n with θ n = log(RᵀR_d)       [TK, attitude P → rate]
    ν = K_Ω (ω_c − ω)                                                 [TK, rate P → angular acceleration]
    u_ω = u_ω,f + B0⁻¹ J0 Ŝ⁻¹(ν − ω̇_f),  u_f = H[M_u Ω²], ω̇_f = d/dt H[ω]    [Smeur, INDI law, G2 = 0]
    Ŝ ← Π[Ŝ − μ (Ŝφ − (Δω̇_G − Δc_G)) φᵀ / (ε² + φᵀφ)],  φ = G0 Δu_ω,G           [Smeur, adaptive INDI: LMS]

with Δ the change over one period of the signals through a second, slower filter H_G (ω_G) [Smeur, adaptive INDI]
and c = −J0⁻¹(ω × J0ω) the gyroscopic acceleration the nominal model knows (not in Smeur: docs/controllers.md).
Ŝ (3, 3) is the online estimate of the control effectiveness G = Ŝ G0 relative to the nominal G0 = J0⁻¹B0 (Smeur's
LMS on G, normalised: docs/controllers.md), Π the projection of its diagonal onto [1/b, b] and of the rest onto
±(1 − 1/b); with μ = 0 (the matched and default gains) Ŝ stays I and the law is the fixed-effectiveness INDI, bit for
bit.

What it measures: the body rate ω and the rotor speeds Ω of the state it is given (the loop's measurement or
estimate: gyro and ESC telemetry), and the velocity v, whose filtered derivative stands in for the accelerometer
(the State contract carries no specific force yet). In attitude-only mode R_d = ref.R, Ω_d = ref.omega and the
collective is the nominal hover (spec §5.2), as for the other controllers.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import jax.numpy as jnp
import numpy as np
from jax import Array

from quadctl import model, so3
from quadctl._jax import pytree_dataclass, small_norm, small_sum, static, strong
from quadctl.controllers.base import (
    Command,
    attitude_from_thrust,
    finish,
    guard_inputs,
    hover_collective,
    safeguard_thrust_vector,
)
from quadctl.controllers.gains import GainRange, gain
from quadctl.model import QuadrotorParams, State
from quadctl.trajectory import Reference

__all__ = [
    "INDI",
    "INDIGains",
    "INDIState",
    "LowPass2",
    "dirty_rate",
    "indi_torque_input",
    "lms_effectiveness",
    "nominal_effectiveness",
    "shortest_error",
]

_E3 = np.array([0.0, 0.0, 1.0])  # a host constant: a module-level jnp array compiles a program at import


@pytree_dataclass
class INDIGains:
    """Gains of the INDI controller (per axis, element-wise).

    Attributes
    ----------
    k_x : position gain of the acceleration command [1/s²], shape (3,); range > 0
    k_v : velocity gain of the acceleration command [1/s], shape (3,); range > 0
    K_xi : attitude gain, rate command per attitude error [1/s], shape (3,); range > 0
    K_Omega : rate gain, angular-acceleration command per rate error [1/s], shape (3,); range > 0
    omega_f : natural frequency of the second-order measurement filter H(s) [rad/s], scalar; range > 0
    zeta_f : damping ratio of H(s) [-], scalar; range > 0
    tau_Omega_d : time constant of the dirty derivative that gives Ω_d from R_d [s], scalar; range > 0
    mu_G : normalised LMS step of the effectiveness estimate per axis (row of Ŝ) [-], shape (3,); range [0, 2)
        (0: no adaptation, the default; stable below 2)
    omega_G : natural frequency of the estimation filter H_G(s) the LMS reads (its own, slower than H: less gyro
        noise in the increments) [rad/s], scalar; range > 0
    eps_G : angular-acceleration increment below which the LMS barely adapts [rad/s²], scalar; range > 0
    G_bound : b: the diagonal of Ŝ is kept in [1/b, b], the rest in ±(1 − 1/b) [-], scalar; range > 1
    """

    k_x: Array = gain("1/s²", tunable=True)  # (3,)
    k_v: Array = gain("1/s", tunable=True)  # (3,)
    K_xi: Array = gain("1/s", tunable=True)  # (3,)
    K_Omega: Array = gain("1/s", tunable=True)  # (3,)
    omega_f: Array = gain("rad/s", tunable=True)  # ()
    zeta_f: Array = gain("-")  # ()
    tau_Omega_d: Array = gain("s", tunable=True)  # ()
    mu_G: Array = gain("-", GainRange(0.0, 2.0, False, high_open=True))  # (3,)
    omega_G: Array = gain("rad/s")  # ()
    eps_G: Array = gain("rad/s²")  # ()
    G_bound: Array = gain("-", GainRange(1.0, math.inf, True))  # ()

    @classmethod
    def matched(cls, adsc_gains: Any, nominal: QuadrotorParams) -> INDIGains:
        """The linearised bandwidth of an ADSC with ``adsc_gains`` (the matched rule, ``MATCHED_RULE``).

        Position: a_c = a_d − k_x e_p − k_v e_v with k_x = K_pΛ_p, k_v = Λ_p + K_p (poles at −Λ_p, −K_p). Attitude:
        with ω̇ = ν (the inversion's ideal), ë = −K_Ω K_ξ e − K_Ω ė, so K_ξ = K_R, K_Ω = K_ω. Filter: ω_f = 50 rad/s,
        ζ_f = 1/√2 (docs/controllers.md); τ = 20 ms as Lee's; no effectiveness adaptation (μ_G = 0; ω_G = 25 rad/s,
        ε_G = 0.5 rad/s² and the bound 2 apply once μ_G is set). ``nominal`` is unused (INDI's gains are
        accelerations, independent of the vehicle) and kept for the common signature.
        """
        del nominal
        Lp, Kp = jnp.asarray(adsc_gains.Lambda_p, float), jnp.asarray(adsc_gains.K_p, float)
        return strong(
            INDIGains(
                k_x=Kp * Lp,
                k_v=Lp + Kp,
                K_xi=jnp.asarray(adsc_gains.K_R, float),
                K_Omega=jnp.asarray(adsc_gains.K_omega, float),
                omega_f=50.0,
                zeta_f=1.0 / jnp.sqrt(2.0),
                tau_Omega_d=0.02,
                mu_G=jnp.zeros(3),
                omega_G=25.0,
                eps_G=0.5,
                G_bound=2.0,
            )
        )

    @staticmethod
    def default(nominal: QuadrotorParams) -> INDIGains:
        """:meth:`matched` to :meth:`quadctl.controllers.adsc.ADSCGains.default` (the registry's ``indi``)."""
        from quadctl.controllers.adsc import ADSCGains

        return INDIGains.matched(ADSCGains.default(), nominal)


# --------------------------------------------------------------------------------------------------------------
# The measurement filter
# --------------------------------------------------------------------------------------------------------------


@pytree_dataclass
class LowPass2:
    """State of the second-order low-pass H(s) = ω_f²/(s² + 2ζω_f s + ω_f²) on a signal x: output y and ẏ.

    ``y`` is the filtered signal, ``y_dot`` its derivative (the filtered derivative of x, with no extra
    differentiation). Same shape as the signal.
    """

    y: Array
    y_dot: Array

    @staticmethod
    def at_rest(x: Array) -> LowPass2:
        """Steady state on a constant x: y = x, ẏ = 0."""
        return LowPass2(y=x, y_dot=jnp.zeros_like(x))

    def step(self, x: Array, omega_f: Array, zeta_f: Array, dt: float) -> LowPass2:
        """One backward-Euler step of ÿ = ω_f²(x − y) − 2ζω_f ẏ with the new sample x (unconditionally stable).

        (I − dt A) s⁺ = s + dt b x with A = [[0, 1], [−ω², −2ζω]], b = (0, ω²), solved in closed form.
        """
        w2h = omega_f * omega_f * dt
        det = 1.0 + 2.0 * zeta_f * omega_f * dt + w2h * dt
        r = self.y_dot + w2h * x
        y = ((1.0 + 2.0 * zeta_f * omega_f * dt) * self.y + dt * r) / det
        y_dot = (r - w2h * self.y) / det
        return LowPass2(y=y, y_dot=y_dot)


@pytree_dataclass
class INDIState:
    """Controller state: the synchronised filters and the dirty derivative of R_d.

    Attributes
    ----------
    omega : filter on the measured body rate ω [rad/s], (3,); its ẏ is ω̇_f [rad/s²]
    u : filter on the input of the measured rotor speeds, M_u Ω² [rad²/s²], (4,)
    v : filter on the velocity v [m/s], (3,); its ẏ is a_f [m/s²]
    thrust : filter on the specific thrust vector (K_b0/m0) ΣΩ² R e3 [m/s²], (3,)
    R_d_prev : previous desired attitude, (3, 3)
    Omega_d : filtered desired body rate [rad/s], (3,)
    G_scale : Ŝ, the control effectiveness relative to the nominal: G = Ŝ J0⁻¹B0 [-], (3, 3)
    est_omega : estimation filter H_G on ω [rad/s], (3,); its ẏ is the angular acceleration the LMS reads
    est_u : estimation filter H_G on u_ω = (M_u Ω²)[1:] [rad²/s²], (3,)
    est_gyro : estimation filter H_G on the nominal gyroscopic acceleration −J0⁻¹(ω × J0ω) [rad/s²], (3,)
    """

    omega: LowPass2
    u: LowPass2
    v: LowPass2
    thrust: LowPass2
    R_d_prev: Array
    Omega_d: Array
    G_scale: Array
    est_omega: LowPass2
    est_u: LowPass2
    est_gyro: LowPass2


# --------------------------------------------------------------------------------------------------------------
# Laws
# --------------------------------------------------------------------------------------------------------------


def shortest_error(R: Array, R_d: Array) -> Array:
    """ξ = 2 sin(θ/2) n with θ n = log(RᵀR_d) [-]: the attitude error in the body frame, the short way [TK]."""
    phi = so3.log(R.T @ R_d)
    theta = small_norm(phi)
    return jnp.sinc(theta / (2.0 * jnp.pi)) * phi  # sinc(θ/2π) = 2 sin(θ/2)/θ, → 1 at θ = 0 (finite gradient)


def dirty_rate(R_d_prev: Array, R_d: Array, Omega_d_prev: Array, tau: Array, dt: float) -> Array:
    """Ω_d [rad/s]: the body rate of R_d over one period, log(R_d,prevᵀR_d)∨/dt, through τΩ̇_d + Ω_d = raw
    (backward Euler), the same estimate as Lee's (lee.py) since the reference has no jerk or snap."""
    raw = so3.log(R_d_prev.T @ R_d) / dt
    return (tau * Omega_d_prev + dt * raw) / (tau + dt)


def indi_torque_input(
    u_omega_f: Array, nu: Array, omega_dot_f: Array, nominal: QuadrotorParams, G_scale: Array | None = None
) -> Array:
    """u_ω = u_ω,f + B0⁻¹J0 Ŝ⁻¹(ν − ω̇_f) [rad²/s²]: the INDI increment [Smeur, INDI law] (G1 = Ŝ J0⁻¹B0, G2 = 0;
    ``G_scale`` Ŝ (3, 3), None: I)."""
    dnu = nu - omega_dot_f
    if G_scale is not None:
        dnu = jnp.linalg.solve(G_scale, dnu)  # exact at Ŝ = I (LU of the identity)
    return u_omega_f + (nominal.J @ dnu) / model.input_gains(nominal)


def nominal_effectiveness(nominal: QuadrotorParams) -> Array:
    """G0 = J0⁻¹B0 [rad/s² per rad²/s²], (3, 3): the angular acceleration per unit of u_ω under the nominal model."""
    return jnp.linalg.solve(nominal.J, jnp.diag(model.input_gains(nominal)))


def gyroscopic_acceleration(omega: Array, nominal: QuadrotorParams) -> Array:
    """−J0⁻¹(ω × J0ω) [rad/s²]: the angular acceleration the nominal model knows besides the input's (eq 3)."""
    return -jnp.linalg.solve(nominal.J, jnp.cross(omega, nominal.J @ omega))


def lms_effectiveness(
    G_scale: Array, du_f: Array, domega_dot_f: Array, G0: Array, mu: Array, eps: Array, bound: Array
) -> Array:
    """One normalised-LMS step of Ŝ on the filtered increments [Smeur, adaptive INDI], projected.

    The incremental model Δω̇_G = Ŝ G0 Δu_G (the filters are linear, so a disturbance, slow against one period,
    drops out of the increments); with φ = G0 Δu_G the prediction error e = Ŝφ − Δω̇_G and
    Ŝ⁺ = Π[Ŝ − diag(μ) e φᵀ / (ε² + φᵀφ)], Π clipping the diagonal to [1/b, b] and the rest to ±(1 − 1/b).
    Smeur's plain LMS is μ2 e Δuᵀ μ1: normalising makes μ dimensionless (the same on every vehicle), and ε keeps
    increments below the noise from moving the estimate.
    """
    phi = G0 @ du_f
    e = G_scale @ phi - domega_dot_f
    S = G_scale - (mu * e)[:, None] * phi[None, :] / (eps * eps + small_sum(phi * phi))
    eye = jnp.eye(3, dtype=bool)
    off = 1.0 - 1.0 / bound
    return jnp.where(eye, jnp.clip(S, 1.0 / bound, bound), jnp.clip(S, -off, off))


def specific_thrust_vector(x: State, nominal: QuadrotorParams) -> Array:
    """(K_b0/m0) ΣΩ² R e3 [m/s²]: the thrust per mass the measured rotor speeds give under the nominal model."""
    return nominal.K_b / nominal.m * small_sum(x.Omega * x.Omega) * (x.R @ _E3)


@pytree_dataclass
class INDI:
    """INDI of the thrust and attitude loops with the position front end of Tal & Karaman (module docstring).

    ``gains`` is an :class:`INDIGains`; ``nominal`` the model the controller believes in (only J0, K_b0, K_d0,
    l and m0 enter: the control effectiveness); ``mixer`` a mode of :data:`quadctl.model.MIXER_MODES`.
    """

    gains: INDIGains
    nominal: QuadrotorParams
    mixer: str = static(model.DEFAULT_MIXER)
    name: ClassVar[str] = "indi"

    def _signals(self, x: State) -> tuple[Array, Array, Array, Array]:
        """The four filtered signals of this period: ω, M_u Ω², v and the specific-thrust vector."""
        nom = self.nominal
        return x.omega, model.input_matrix(nom.l) @ (x.Omega * x.Omega), x.v, specific_thrust_vector(x, nom)

    def _filters(
        self, signals: tuple[Array, ...], cs: INDIState, dt: float
    ) -> tuple[LowPass2, LowPass2, LowPass2, LowPass2]:
        """The four synchronised filters after this period's signals (:meth:`_signals`)."""
        g, olds = self.gains, (cs.omega, cs.u, cs.v, cs.thrust)
        f_w, f_u, f_v, f_t = (f.step(s, g.omega_f, g.zeta_f, dt) for f, s in zip(olds, signals, strict=True))
        return f_w, f_u, f_v, f_t

    def _desired(self, x: State, ref: Reference, a_f: Array, thrust_f: Array) -> tuple[Array, Array]:
        """(R_d, u_v [rad²/s²]) of the thrust-vector increment; attitude-only mode: (ref.R, hover)."""
        g, nom = self.gains, self.nominal
        if ref.attitude_only:
            return ref.R, hover_collective(nom)
        a_c = ref.a - g.k_x * (x.p - ref.p) - g.k_v * (x.v - ref.v)  # [TK, position loop]
        tau_c = thrust_f + a_c - a_f  # [TK, thrust-vector increment]
        tau_c = safeguard_thrust_vector(tau_c, nom.g)
        R_d = attitude_from_thrust(tau_c / small_norm(tau_c), ref.psi)
        return R_d, nom.m * jnp.dot(tau_c, x.R @ _E3) / nom.K_b

    def init(self, x: State, ref: Reference) -> INDIState:
        f_w, f_u, f_v, f_t = (LowPass2.at_rest(s) for s in self._signals(x))
        R_d, _ = self._desired(x, ref, f_v.y_dot, f_t.y)
        return INDIState(
            omega=f_w,
            u=f_u,
            v=f_v,
            thrust=f_t,
            R_d_prev=R_d,
            Omega_d=jnp.zeros(3),
            G_scale=jnp.eye(3),
            est_omega=LowPass2.at_rest(f_w.y),
            est_u=LowPass2.at_rest(f_u.y[1:]),
            est_gyro=LowPass2.at_rest(gyroscopic_acceleration(x.omega, self.nominal)),
        )

    @guard_inputs
    def update(self, x: State, ref: Reference, cstate: INDIState, dt: float) -> tuple[Command, INDIState]:
        g, nom = self.gains, self.nominal
        signals = self._signals(x)
        f_w, f_u, f_v, f_t = self._filters(signals, cstate, dt)
        R_d, u_v = self._desired(x, ref, f_v.y_dot, f_t.y)
        if ref.attitude_only:
            Omega_d = ref.omega
        else:
            Omega_d = dirty_rate(cstate.R_d_prev, R_d, cstate.Omega_d, g.tau_Omega_d, dt)
        xi = shortest_error(x.R, R_d)
        omega_c = x.R.T @ R_d @ Omega_d + g.K_xi * xi  # [TK, attitude P → rate]
        nu = g.K_Omega * (omega_c - x.omega)  # [TK, rate P → angular acceleration]
        e_w = cstate.est_omega.step(x.omega, g.omega_G, g.zeta_f, dt)  # [Smeur, adaptive INDI: H_G]
        e_u = cstate.est_u.step(signals[1][1:], g.omega_G, g.zeta_f, dt)  # M_u Ω², the torque channels
        e_c = cstate.est_gyro.step(gyroscopic_acceleration(x.omega, nom), g.omega_G, g.zeta_f, dt)
        G_scale = lms_effectiveness(  # [Smeur, adaptive INDI]
            cstate.G_scale,
            e_u.y - cstate.est_u.y,
            (e_w.y_dot - cstate.est_omega.y_dot) - (e_c.y - cstate.est_gyro.y),
            nominal_effectiveness(nom),
            g.mu_G,
            g.eps_G,
            g.G_bound,
        )
        u_omega = indi_torque_input(f_u.y[1:], nu, f_w.y_dot, nom, G_scale)  # [Smeur, INDI law]
        u = jnp.concatenate([jnp.atleast_1d(u_v), u_omega])
        internals = {"xi": xi, "nu": nu, "omega_dot_f": f_w.y_dot, "a_f": f_v.y_dot, "G_scale": G_scale}
        new = INDIState(
            omega=f_w,
            u=f_u,
            v=f_v,
            thrust=f_t,
            R_d_prev=R_d,
            Omega_d=Omega_d,
            G_scale=G_scale,
            est_omega=e_w,
            est_u=e_u,
            est_gyro=e_c,
        )
        return finish(u, R_d, nom, internals, self.mixer), new
