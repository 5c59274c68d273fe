"""L1-adaptive augmentation of the geometric controller: Z. Wu, S. Cheng, P. Zhao, A. Gahlawat, K. A. Ackerman,
A. Lakshmanan, C. Yang, J. Yu, N. Hovakimyan, "L1Quad: L1 Adaptive Augmentation of Geometric Control for Agile
Quadrotors with Performance Guarantees", 2023 (arXiv 2302.07208) ([L1Quad]).

The baseline u_b is Lee's law (:meth:`quadctl.controllers.lee.Lee.requested`, unchanged). With z = [v; ω] and the
wrench u = [F; τ] (z up: thrust along +R e3), the uncertain dynamics are written [L1Quad, §II]::

    ż = f(R, ω) + B(R)(u + σ_m) + B⊥(R) σ_um,   f = [−g e3; −J0⁻¹ ω×J0ω],
    B = [[R e3/m0, 0], [0, J0⁻¹]],  B⊥ = [[R e1/m0, R e2/m0], [0, 0]]

and the L1 layer adds u_ad to u_b [L1Quad, §III]::

    state predictor      dẑ/dt = f(R, ω) + B(u_b + u_ad + σ̂_m) + B⊥ σ̂_um + A_s z̃,  z̃ = ẑ − z
    adaptation law       [σ̂_m; σ̂_um](iT_s) = −[B B⊥]⁻¹ Φ⁻¹ μ(iT_s),  Φ = A_s⁻¹(e^{A_s T_s} − I),
                         μ = e^{A_s T_s} z̃(iT_s), held constant on [iT_s, (i+1)T_s)     (piecewise constant)
    control law          u_ad = −C(s) σ̂_m: a first-order low-pass on F, two in cascade on τ

A_s = diag(a_v I3, a_ω I3) is diagonal, so Φ⁻¹μ = a e^{aT_s}/(e^{aT_s} − 1) z̃ per block, and [B B⊥] is inverted in
closed form (R orthonormal). The predictor is advanced by forward Euler over one control period, T_s = dt, with the
*applied* input (after the mixer, spec §1.5) rather than the requested one. In attitude-only mode (the gimbal holds
p and v) the thrust compensation is off and the collective is the nominal hover, as for every controller (spec §5.2).
Choices: docs/controllers.md.
"""

from __future__ import annotations

from typing import Any, ClassVar

import jax.numpy as jnp
import numpy as np
from jax import Array

from quadctl import model
from quadctl._jax import pytree_dataclass, static, strong
from quadctl.controllers.base import Command, finish, guard_inputs
from quadctl.controllers.gains import NEGATIVE, gain
from quadctl.controllers.lee import Lee, LeeGains, LeeState
from quadctl.model import QuadrotorParams, State
from quadctl.trajectory import Reference

__all__ = ["L1Lee", "L1LeeGains", "L1LeeState", "l1_adaptation", "l1_predictor_rate"]

_E3 = np.array([0.0, 0.0, 1.0])  # a host constant: a module-level jnp array compiles a program at import
#: Lee fields of :class:`L1LeeGains` (the baseline's gains, same names and units as :class:`LeeGains`).
_LEE_FIELDS = ("k_x", "k_v", "k_R", "k_Omega", "tau_Omega_d")


@pytree_dataclass
class L1LeeGains:
    """Gains of Lee's baseline plus the L1 layer (flat, so gain overrides and tuning reach every one).

    Attributes
    ----------
    k_x, k_v, k_R, k_Omega, tau_Omega_d : the baseline's :class:`~quadctl.controllers.lee.LeeGains`
    a_v : state-predictor pole of the velocity block, A_s,v = a_v I3 [1/s], scalar; range < 0
    a_omega : state-predictor pole of the body-rate block, A_s,ω = a_ω I3 [1/s], scalar; range < 0
    omega_c_F : cut-off of the thrust channel's first-order low-pass C_F(s) [rad/s], scalar; range > 0
    omega_c_M1, omega_c_M2 : cut-offs of the moment channels' two first-order low-passes in cascade [rad/s]
    """

    k_x: Array = gain("1/s²", tunable=True)  # (3,)
    k_v: Array = gain("1/s", tunable=True)  # (3,)
    k_R: Array = gain("N m/rad", tunable=True)  # (3,)
    k_Omega: Array = gain("N m s/rad", tunable=True)  # (3,)
    tau_Omega_d: Array = gain("s", tunable=True)  # ()
    a_v: Array = gain("1/s", NEGATIVE, tunable=True)  # ()
    a_omega: Array = gain("1/s", NEGATIVE, tunable=True)  # ()
    omega_c_F: Array = gain("rad/s", tunable=True)  # ()
    omega_c_M1: Array = gain("rad/s", tunable=True)  # ()
    omega_c_M2: Array = gain("rad/s", tunable=True)  # ()

    def lee(self) -> LeeGains:
        """The baseline's gains."""
        return LeeGains(**{n: getattr(self, n) for n in _LEE_FIELDS})

    @staticmethod
    def with_lee(
        lee: LeeGains, a_v: float, a_omega: float, omega_c_F: float, omega_c_M1: float, omega_c_M2: float
    ) -> L1LeeGains:
        """L1 gains [1/s, rad/s] on top of the baseline ``lee``."""
        l1 = {"a_v": a_v, "a_omega": a_omega, "omega_c_F": omega_c_F, "omega_c_M1": omega_c_M1}
        g = L1LeeGains(**{n: getattr(lee, n) for n in _LEE_FIELDS}, **l1, omega_c_M2=omega_c_M2)
        return strong(g, float)

    @classmethod
    def matched(cls, adsc_gains: Any, nominal: QuadrotorParams) -> L1LeeGains:
        """The matched baseline (Lee with the linearised bandwidth of ``adsc_gains``) and the L1 layer of
        docs/controllers.md: a_v = −5, a_ω = −10 1/s; C(s) at 10 rad/s (thrust), 10 and 30 rad/s (moments)."""
        return L1LeeGains.with_lee(LeeGains.matched(adsc_gains, nominal), -5.0, -10.0, 10.0, 10.0, 30.0)

    @staticmethod
    def default(nominal: QuadrotorParams) -> L1LeeGains:
        """:meth:`matched` to :meth:`quadctl.controllers.adsc.ADSCGains.default` (the registry's ``l1-lee``)."""
        from quadctl.controllers.adsc import ADSCGains

        return L1LeeGains.matched(ADSCGains.default(), nominal)

    @staticmethod
    def paper_style(nominal: QuadrotorParams) -> L1LeeGains:
        """The L1 parameters of the authors' released flight code (ArduPilot mode, 400 Hz): a_v = −5, a_ω = −10 1/s,
        cut-offs 10 rad/s (thrust), 10 and 2 rad/s (moments), on the matched Lee baseline (the published
        geometric gains are for a 0.63 kg vehicle; docs/controllers.md)."""
        m = L1LeeGains.default(nominal)
        return L1LeeGains.with_lee(m.lee(), -5.0, -10.0, 10.0, 10.0, 2.0)


@pytree_dataclass
class L1LeeState:
    """Controller state: the baseline's, the predictor ẑ = (v̂ [m/s], ω̂ [rad/s]), the estimates σ̂_m = (F [N],
    τ [N m]) (4,) and σ̂_um [N] (2,) of this period, and the low-pass states: thrust [N] (), moments [N m] (3,)
    after the first and the second stage."""

    lee: LeeState
    v_hat: Array
    omega_hat: Array
    sigma_m: Array
    sigma_um: Array
    lpf_F: Array
    lpf_M1: Array
    lpf_M2: Array


def l1_predictor_rate(
    x: State, F: Array, tau: Array, sigma_m: Array, sigma_um: Array, z_err: Array, a: Array, nominal: QuadrotorParams
) -> tuple[Array, Array]:
    """dẑ/dt = f + B(u + σ̂_m) + B⊥σ̂_um + A_s z̃ [L1Quad, state predictor], z up; u = (F [N], τ [N m]) the applied
    wrench under the nominal model, z̃ = ẑ − z (6,), a = (a_v, a_ω) the poles of A_s [1/s]."""
    m0, J0, R = nominal.m, nominal.J, x.R
    v_dot = (
        -nominal.g * _E3
        + (F + sigma_m[0]) / m0 * R[:, 2]
        + (sigma_um[0] * R[:, 0] + sigma_um[1] * R[:, 1]) / m0
        + a[0] * z_err[:3]
    )
    w_dot = model.inv3(J0) @ (-jnp.cross(x.omega, J0 @ x.omega) + tau + sigma_m[1:]) + a[1] * z_err[3:]
    return v_dot, w_dot


def l1_adaptation(z_err: Array, R: Array, a: Array, T_s: float, nominal: QuadrotorParams) -> tuple[Array, Array]:
    """(σ̂_m (4,) [N, N m], σ̂_um (2,) [N]) = −[B B⊥]⁻¹Φ⁻¹μ [L1Quad, piecewise-constant adaptation law].

    Per block Φ⁻¹μ = a e^{aT_s}/(e^{aT_s} − 1) z̃ (A_s = a I3). [B B⊥]⁻¹ in closed form: the velocity block
    is (R[e3 e1 e2]/m0)⁻¹ = m0 [e3 e1 e2]ᵀRᵀ, the rate block J0.
    """
    ea = jnp.exp(a * T_s)
    k = a * ea / (ea - 1.0)  # Φ⁻¹ e^{A_s T_s}, per block [1/s]
    y_v, y_w = k[0] * z_err[:3], k[1] * z_err[3:]
    s_v = -nominal.m * (R.T @ y_v)  # components along b1, b2, b3 [N]
    s_w = -nominal.J @ y_w
    return jnp.concatenate([s_v[2:], s_w]), s_v[:2]


def _lowpass(y: Array, x: Array, w: Array, T_s: float) -> Array:
    """First-order low-pass ω/(s + ω), exact for x held over T_s: y⁺ = e^{−ωT_s} y + (1 − e^{−ωT_s}) x."""
    e = jnp.exp(-w * T_s)
    return e * y + (1.0 - e) * x


@pytree_dataclass
class L1Lee:
    """Lee's geometric controller with the L1 adaptive augmentation of L1Quad (module docstring).

    ``gains`` is an :class:`L1LeeGains`; ``nominal`` the model both layers believe in; ``mixer`` a mode of
    :data:`quadctl.model.MIXER_MODES`.
    """

    gains: L1LeeGains
    nominal: QuadrotorParams
    mixer: str = static(model.DEFAULT_MIXER)
    name: ClassVar[str] = "l1-lee"

    def _lee(self) -> Lee:
        return Lee(gains=self.gains.lee(), nominal=self.nominal, mixer=self.mixer)

    def init(self, x: State, ref: Reference) -> L1LeeState:
        z3 = jnp.zeros(3)
        return L1LeeState(
            lee=self._lee().init(x, ref),
            v_hat=x.v,
            omega_hat=x.omega,
            sigma_m=jnp.zeros(4),
            sigma_um=jnp.zeros(2),
            lpf_F=jnp.zeros(()),
            lpf_M1=z3,
            lpf_M2=z3,
        )

    @guard_inputs
    def update(self, x: State, ref: Reference, cstate: L1LeeState, dt: float) -> tuple[Command, L1LeeState]:
        g, nom = self.gains, self.nominal
        a = jnp.stack([g.a_v, g.a_omega])
        z_err = jnp.concatenate([cstate.v_hat - x.v, cstate.omega_hat - x.omega])  # z̃ at t = iT_s
        sigma_m, sigma_um = l1_adaptation(z_err, x.R, a, dt, nom)  # [L1Quad, adaptation law]
        lpf_F = _lowpass(cstate.lpf_F, sigma_m[0], g.omega_c_F, dt)  # [L1Quad, u_ad = −C(s)σ̂_m]
        lpf_M1 = _lowpass(cstate.lpf_M1, sigma_m[1:], g.omega_c_M1, dt)
        lpf_M2 = _lowpass(cstate.lpf_M2, lpf_M1, g.omega_c_M2, dt)
        # attitude-only mode (gimbal: p, v frozen): the collective is the nominal hover, as for every controller
        F_ad = jnp.zeros(()) if ref.attitude_only else -lpf_F
        u_ad = model.wrench_to_u(F_ad, -lpf_M2, nom)
        u_b, R_d, internals, lee_state = self._lee().requested(x, ref, cstate.lee, dt)
        cmd = finish(u_b + u_ad, R_d, nom, {**internals, "sigma_m": sigma_m, "u_ad": u_ad}, self.mixer)
        F, tau = model.u_to_wrench(cmd.u, nom)  # the applied wrench (spec §1.5)
        v_dot, w_dot = l1_predictor_rate(x, F, tau, sigma_m, sigma_um, z_err, a, nom)  # [L1Quad, predictor]
        new = L1LeeState(
            lee=lee_state,
            v_hat=cstate.v_hat + dt * v_dot,
            omega_hat=cstate.omega_hat + dt * w_dot,
            sigma_m=sigma_m,
            sigma_um=sigma_um,
            lpf_F=lpf_F,
            lpf_M1=lpf_M1,
            lpf_M2=lpf_M2,
        )
        return cmd, new
