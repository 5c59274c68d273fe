"""ADSC: the adaptive dynamic surface controller of the paper (section 4), with its errata fixed.

Emran & Najjaran, "Global tracking control of quadrotor based on adaptive dynamic surface control".
Equation numbers refer to the paper; every deviation is recorded in ``docs/paper-errata.md`` (E-numbers below).

Structure (Fig. 2):

* position loop (16)–(25): sliding surface s_p = e_v + Λ_p e_p, RBF estimate D̂_v(s_p), q_p, b3c, b1c, R_c;
* thrust (26)–(37): u_v = q_pz / (θ̂_v R33), guarded near R33 = 0 (E10), with a projection law for θ̂_v;
* attitude (38)–(54): first command filter R_c → R_d on SO(3) (E17), error surface e_R = log(R_dᵀR)∨ and forcing
  term ω_c with ė_R = −K_R e_R exactly for every error below 180° (E18), second filter ω_c → ω_d, surface
  s_ω = ω − ω_d, q_ω with the RBF estimate D̂_ω(s_ω), u_ω = θ̂_ω⁻¹ q_ω with element-wise projection adaptation of
  θ̂_ω (E21);
* rotor command: (u_v, u_ω) through the shared mixer; every adaptation law uses the applied input.

Adaptive parameters are kept normalised: θ̂_v = θ_v0 ρ̂_v and θ̂_ω,i = θ_ω0,i ρ̂_ω,i with ρ̂ ∈ [ρ_min, ρ_max].
"""

from __future__ import annotations

from dataclasses import replace
from typing import Literal

import jax.numpy as jnp
import numpy as np
from jax import Array

from quadctl import model, so3
from quadctl._jax import host_array, pytree_dataclass, small_norm, small_sum, static
from quadctl.controllers.base import (
    Command,
    attitude_from_thrust,
    finish,
    guard_inputs,
    hover_collective,
    safeguard_thrust_vector,
)
from quadctl.controllers.gains import ANY, FRACTION, NONNEGATIVE, gain
from quadctl.model import QuadrotorParams, State
from quadctl.trajectory import Reference

AttitudeError = Literal["log", "printed"]
CommandFilter = Literal["geodesic", "linear"]

_E3 = np.array([0.0, 0.0, 1.0])  # a host constant: a module-level jnp array compiles a program at import
#: Relative difference between requested and applied input above which an axis counts as saturated.
SATURATION_TOL = 1e-6


@pytree_dataclass
class ADSCGains:
    """Gains of ADSC (Table 3 is missing from the paper; defaults from controller-spec §4, see docstrings).

    Attributes
    ----------
    Lambda_p : sliding-surface slope Λ_p per axis [1/s] (18); default (1.5, 1.5, 2.0)
    K_p : reaching gain K_p per axis [1/s] (20); default (2, 2, 3): position poles at −Λ_p and −K_p
    K_R : attitude surface gain [1/s] (42'); default (8, 8, 4): roll/pitch faster than yaw, as the paper says
    K_omega : rate surface gain [1/s] (51); default (30, 30, 15): linearised ω_n² = K_ω K_R = 240, ζ ≈ 1
    tau_R, tau_omega : command filter time constants [s] (38), (44); default 0.04, 0.01
    gamma_v, sigma_v : position RBF learning rate and σ-leakage (34); default 1.0, 0.02
    gamma_omega, sigma_omega : attitude RBF learning rate and σ-leakage (66); default 50, 0.02
    W_max_v, W_max_omega : norm bound of each axis' weight vector (projection); default 5, 30
    eta_v : learning rate of ρ̂_v (36), normalised; default 0.02
    Gamma_omega : learning rates of ρ̂_ω (68), normalised, per axis; default 2e-4
    rho_min, rho_max : bounds of ρ̂ (θ̲ = 0.3 θ0, θ̄ = 3 θ0)
    kappa : thrust guard (E10): u_v = q_pz max(R33, 0) / (θ̂_v max(R33, κ)²); default 0.3
    centres, width : RBF centres c_j and common width b (55) on the normalised input; default −3..3, 1
    s_ref_v, s_ref_omega : input normalisation of the position [m/s] and attitude [rad/s] networks; 1 and 2

    Each field declares its unit, allowed range and whether the tuner searches it (:func:`~quadctl.controllers.
    gains.gain`).
    """

    Lambda_p: Array = gain("1/s", tunable=True)  # (3,)
    K_p: Array = gain("1/s", tunable=True)  # (3,)
    K_R: Array = gain("1/s", tunable=True)  # (3,)
    K_omega: Array = gain("1/s", tunable=True)  # (3,)
    tau_R: Array = gain("s", tunable=True)  # ()
    tau_omega: Array = gain("s", tunable=True)  # ()
    gamma_v: Array = gain("1/s²", NONNEGATIVE, tunable=True)  # ()
    sigma_v: Array = gain("s", NONNEGATIVE)  # ()
    gamma_omega: Array = gain("1/s²", NONNEGATIVE, tunable=True)  # ()
    sigma_omega: Array = gain("s", NONNEGATIVE)  # ()
    W_max_v: Array = gain("m/s²")  # ()
    W_max_omega: Array = gain("rad/s²")  # ()
    eta_v: Array = gain("s³/m²", NONNEGATIVE)  # ()
    Gamma_omega: Array = gain("s³/rad²", NONNEGATIVE)  # (3,)
    rho_min: Array = gain("-")  # ()
    rho_max: Array = gain("-")  # ()
    kappa: Array = gain("-", FRACTION)  # ()
    centres: Array = gain("-", ANY)  # (N,)
    width: Array = gain("-")  # ()
    s_ref_v: Array = gain("m/s")  # ()
    s_ref_omega: Array = gain("rad/s")  # ()

    @staticmethod
    def default() -> ADSCGains:
        """The values that fly the paper's scenarios (controller-spec §4)."""
        f = host_array
        return ADSCGains(
            Lambda_p=f([1.5, 1.5, 2.0]),
            K_p=f([2.0, 2.0, 3.0]),
            K_R=f([8.0, 8.0, 4.0]),
            K_omega=f([30.0, 30.0, 15.0]),
            tau_R=f(0.04),
            tau_omega=f(0.01),
            gamma_v=f(1.0),
            sigma_v=f(0.02),
            gamma_omega=f(50.0),
            sigma_omega=f(0.02),
            W_max_v=f(5.0),
            W_max_omega=f(30.0),
            eta_v=f(0.02),
            Gamma_omega=f([2e-4, 2e-4, 2e-4]),
            rho_min=f(0.3),
            rho_max=f(3.0),
            kappa=f(0.3),
            centres=f([-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0]),
            width=f(1.0),
            s_ref_v=f(1.0),
            s_ref_omega=f(2.0),
        )

    @staticmethod
    def testbed() -> ADSCGains:
        """The 3-DOF testbed at 100 Hz (l = 0.3 m): K_R = (6, 6, 3), K_ω = (20, 20, 10), τ_R = 0.05,
        τ_ω = 0.02, γ_ω = 20 (controller-spec §4)."""
        f = host_array
        return replace(
            ADSCGains.default(),
            K_R=f([6.0, 6.0, 3.0]),
            K_omega=f([20.0, 20.0, 10.0]),
            tau_R=f(0.05),
            tau_omega=f(0.02),
            gamma_omega=f(20.0),
        )


@pytree_dataclass
class ADSCState:
    """Controller state: first filter R_d ∈ SO(3), second filter ω_d [rad/s], RBF weights and the normalised
    adaptive parameters ρ̂_v (scalar) and ρ̂_ω (3,).

    The weights are stored transposed, ``W_v = Ŵ_vᵀ`` and ``W_omega = Ŵ_ωᵀ`` of shape (3, N): row i is the weight
    vector of axis i. (Reductions over the minor axis vectorise far better under ``vmap``: 1.6× on the network.)
    """

    R_d: Array
    omega_d: Array
    W_v: Array
    W_omega: Array
    rho_v: Array
    rho_omega: Array


def rbf(x: Array, centres: Array, width: Array) -> Array:
    """Gaussian basis h_j(x_i) = exp(−(x_i − c_j)² / (2b²)) (55, minus sign restored: E19); shape (3, N):
    row i holds the N basis values of axis i."""
    d = x[:, None] - centres[None, :]
    return jnp.exp(-(d * d) / (2.0 * width * width))


def attitude_error_log(R_d: Array, R: Array) -> tuple[Array, Array]:
    """E = R_dᵀR and e_R = s_R = log(E)∨ (40', E18), ‖e_R‖ = θ ∈ [0, π]."""
    E = R_d.T @ R
    return E, so3.log(E)


def forcing_term_log(E: Array, e_R: Array, omega_f: Array, K_R: Array) -> Array:
    """ω_c = Eᵀω_f − J_r(e_R) K_R e_R (42'): with ω = ω_c, ė_R = J_r⁻¹(e_R)(ω − Eᵀω_f) = −K_R e_R (43)."""
    return E.T @ omega_f - so3.right_jacobian(e_R) @ (K_R * e_R)


def forcing_term_printed(E: Array, s_R: Array, omega_f: Array, K_R: Array) -> Array:
    """Eqs (40)–(42) as printed: s_R = (R_dᵀR − I)∨ read entry-wise, ω_c^ = Eᵀ(−Ṙ_dᵀR − (K_R s_R)^).

    With Ṙ_d = R_d ω_f^, −Ṙ_dᵀR = ω_f^ E, so ω_c = Eᵀω_f − skew(Eᵀ (K_R s_R)^)∨ (the printed right-hand side is
    not skew; we take its skew part). Its gain along the rotation axis is cos θ: errors above 90° grow toward 180°.
    """
    return E.T @ omega_f - so3.skew_part(E.T @ so3.hat(K_R * s_R))


@pytree_dataclass
class ADSC:
    """The paper's controller (see the module docstring).

    Parameters
    ----------
    gains : :class:`ADSCGains`
    nominal : the model the controller knows (Table 2); the plant may differ
    attitude_error : ``"log"`` (default, E18) or ``"printed"`` (eqs 40–42 as printed, ROA < 90°)
    command_filter : ``"geodesic"`` (default, E17) or ``"linear"`` (eq 38 as printed, leaves SO(3))
    adapt_theta : adapt θ̂_v and θ̂_ω (36), (68)
    rbf_position, rbf_attitude : use and train the position / attitude networks (22), (52)
    cancel_cross_term : add −J_r⁻ᵀ(e_R) e_R to q_ω so the Lyapunov cross term e_Rᵀ J_r⁻¹ s_ω cancels (E16)
    mixer : mixer priority, a mode of :data:`quadctl.model.MIXER_MODES`
    """

    gains: ADSCGains
    nominal: QuadrotorParams
    attitude_error: AttitudeError = static("log")
    command_filter: CommandFilter = static("geodesic")
    adapt_theta: bool = static(True)
    rbf_position: bool = static(True)
    rbf_attitude: bool = static(True)
    cancel_cross_term: bool = static(True)
    mixer: str = static(model.DEFAULT_MIXER)
    name = "adsc"

    def without_adaptation(self) -> ADSC:
        """The same controller with θ̂ frozen at the nominal values and both networks off."""
        return replace(self, adapt_theta=False, rbf_position=False, rbf_attitude=False)

    # ---------------------------------------------------------------------------------------------- helpers
    @property
    def theta_v0(self) -> Array:
        """Nominal thrust gain θ_v0 = K_b0/m0 (12)."""
        return self.nominal.K_b / self.nominal.m

    @property
    def theta_omega0(self) -> Array:
        """Diagonal of the nominal θ_ω0 = J0⁻¹ B0, B0 = diag(K_b, K_b, K_b K_d) (14, corrected: E4)."""
        return jnp.diagonal(model.inv3(self.nominal.J)) * model.input_gains(self.nominal)

    def _position_loop(self, x: State, ref: Reference, st: ADSCState) -> tuple[Array, Array, dict[str, Array]]:
        """Eqs (16)–(25), (29'): R_c, u_v and the quantities the adaptation laws need."""
        g, nom = self.gains, self.nominal
        e_p = x.p - ref.p  # (16)
        e_v = x.v - ref.v  # (17)
        s_p = e_v + g.Lambda_p * e_p  # (18)
        h_v = rbf(s_p / g.s_ref_v, g.centres, g.width)
        D_v_hat = small_sum(st.W_v * h_v, axis=1) if self.rbf_position else jnp.zeros(3)  # (22)
        q_p = ref.a + nom.g * _E3 - D_v_hat - g.Lambda_p * e_v - g.K_p * s_p  # (20), F_v = −g e3
        q_p = safeguard_thrust_vector(q_p, nom.g)
        b3c = q_p / small_norm(q_p)  # (21)
        R_c = attitude_from_thrust(b3c, ref.psi)  # (23)–(25), E9
        R33 = x.R[2, 2]
        theta_v_hat = self.theta_v0 * st.rho_v
        u_v = q_p[2] * jnp.maximum(R33, 0.0) / (theta_v_hat * jnp.maximum(R33, g.kappa) ** 2)  # (29'), E10
        return R_c, u_v, {"s_p": s_p, "h_v": h_v, "D_v_hat": D_v_hat, "q_p": q_p}

    def _outer(self, x: State, ref: Reference, st: ADSCState) -> tuple[Array, Array, dict[str, Array]]:
        if ref.attitude_only:
            return ref.R, hover_collective(self.nominal), {}
        return self._position_loop(x, ref, st)

    def _filter_rate(self, R_d: Array, R_c: Array) -> Array:
        """Body rate ω_f of the first command filter (E17): τ_R⁻¹ log(R_dᵀR_c)∨ (geodesic) or, for the
        printed linear filter τ_R Ṙ_d + R_d = R_c (38), the skew part of R_dᵀṘ_d."""
        if self.command_filter == "geodesic":
            return so3.log(R_d.T @ R_c) / self.gains.tau_R
        return so3.skew_part(R_d.T @ (R_c - R_d)) / self.gains.tau_R

    def _forcing_term(self, R_d: Array, R: Array, omega_f: Array) -> tuple[Array, Array, Array]:
        """(E, e_R, ω_c) for the selected attitude error."""
        if self.attitude_error == "log":
            E, e_R = attitude_error_log(R_d, R)
            return E, e_R, forcing_term_log(E, e_R, omega_f, self.gains.K_R)
        E = R_d.T @ R
        s_R = so3.vee(E - jnp.eye(3))  # (40) as printed
        return E, s_R, forcing_term_printed(E, s_R, omega_f, self.gains.K_R)

    # ------------------------------------------------------------------------------------------- interface
    def init(self, x: State, ref: Reference) -> ADSCState:
        """R_d(0) = R_c(0), ω_d(0) = ω_c(0), zero weights (no prior training), ρ̂ = 1 (θ̂(0) = θ0 > θ̲)."""
        n = self.gains.centres.shape[0]
        st = ADSCState(
            R_d=jnp.eye(3),
            omega_d=jnp.zeros(3),
            W_v=jnp.zeros((3, n)),
            W_omega=jnp.zeros((3, n)),
            rho_v=jnp.asarray(1.0),
            rho_omega=jnp.ones(3),
        )
        R_c, _, _ = self._outer(x, ref, st)
        _, _, omega_c = self._forcing_term(R_c, x.R, jnp.zeros(3))
        return replace(st, R_d=R_c, omega_d=omega_c)

    @guard_inputs
    def update(self, x: State, ref: Reference, cstate: ADSCState, dt: float) -> tuple[Command, ADSCState]:
        """One control period: the paper's control law, then the adaptation laws with the applied input."""
        g, nom, st = self.gains, self.nominal, cstate
        R_c, u_v, pos = self._outer(x, ref, st)

        # --- attitude DSC (38)–(51) ---
        omega_f = self._filter_rate(st.R_d, R_c)  # (38'), E17
        _, e_R, omega_c = self._forcing_term(st.R_d, x.R, omega_f)  # (40')–(42')
        omega_d_dot = (omega_c - st.omega_d) / g.tau_omega  # (44)
        s_omega = x.omega - st.omega_d  # (46)
        h_w = rbf(s_omega / g.s_ref_omega, g.centres, g.width)
        D_omega_hat = small_sum(st.W_omega * h_w, axis=1) if self.rbf_attitude else jnp.zeros(3)  # (52)
        J0 = nom.J
        F_omega = -model.inv3(J0) @ jnp.cross(x.omega, J0 @ x.omega)  # (14)
        q_omega = omega_d_dot - F_omega - D_omega_hat - g.K_omega * s_omega  # (51)
        if self.cancel_cross_term and self.attitude_error == "log":
            q_omega = q_omega - so3.right_jacobian_inv(e_R).T @ e_R  # E16
        # (50): u_ω = θ̂_ω⁻¹ q_ω with θ̂_ω = J0⁻¹B0 diag(ρ̂_ω)
        u_omega = (J0 @ q_omega) / model.input_gains(nom) / st.rho_omega
        u_req = jnp.concatenate([jnp.atleast_1d(u_v), u_omega])
        cmd = finish(u_req, R_c, nom, {}, self.mixer)
        u_app = cmd.u
        # Adaptation hold: an axis whose input the mixer cut is not adapted this period (E25), otherwise the
        # saturation deficit θ̂(u_applied − u_requested) is learnt as a disturbance or as a lower gain.
        free = jnp.abs(u_app - u_req) <= SATURATION_TOL * (jnp.abs(u_req) + 1.0)

        # --- adaptation with the applied input (36), (34), (66), (68) ---
        W_v, rho_v = st.W_v, st.rho_v
        if not ref.attitude_only:
            s_p = pos["s_p"]
            if self.rbf_position:
                W_v = _bounded(W_v + dt * g.gamma_v * (pos["h_v"] * s_p[:, None] - g.sigma_v * W_v), g.W_max_v)
            if self.adapt_theta:
                alpha_z = self.theta_v0 * x.R[2, 2] * u_app[0] * s_p[2]  # (35), E14
                rate_v = jnp.where(free[0], g.eta_v * alpha_z, 0.0)
                rho_v = _project(rho_v, rate_v, g.rho_min, g.rho_max, dt)  # (36), E15
        W_w, rho_w = st.W_omega, st.rho_omega
        if self.rbf_attitude:
            dW = g.gamma_omega * (h_w * s_omega[:, None] - g.sigma_omega * W_w)  # (66) + leakage
            W_w = _bounded(
                W_w + dt * jnp.where(free[1:, None], dW, -g.gamma_omega * g.sigma_omega * W_w), g.W_max_omega
            )
        if self.adapt_theta:
            alpha_w = self.theta_omega0 * u_app[1:] * s_omega  # (67), element-wise (E21)
            rate_w = jnp.where(free[1:], g.Gamma_omega * alpha_w, 0.0)
            rho_w = _project(rho_w, rate_w, g.rho_min, g.rho_max, dt)  # (68)

        R_d_next = self._advance_filter(st.R_d, omega_f, R_c, dt)
        a = 1.0 - jnp.exp(-dt / g.tau_omega)
        omega_d_next = st.omega_d + a * (omega_c - st.omega_d)  # (44), exact ZOH discretisation
        internals = {
            "e_R": e_R,
            "s_omega": s_omega,
            "omega_c": omega_c,
            "omega_d": st.omega_d,
            "R_d": st.R_d,
            "D_omega_hat": D_omega_hat,
            "theta_v_hat": self.theta_v0 * st.rho_v,
            "theta_omega_hat": self.theta_omega0 * st.rho_omega,
            "W_v_norm": jnp.linalg.norm(st.W_v),
            "W_omega_norm": jnp.linalg.norm(st.W_omega),
        }
        if not ref.attitude_only:
            internals.update(s_p=pos["s_p"], D_v_hat=pos["D_v_hat"])
        new = ADSCState(R_d=R_d_next, omega_d=omega_d_next, W_v=W_v, W_omega=W_w, rho_v=rho_v, rho_omega=rho_w)
        return replace(cmd, internals=internals), new

    def _advance_filter(self, R_d: Array, omega_f: Array, R_c: Array, dt: float) -> Array:
        """One step of the first filter: R_d exp(dt ω_f) on SO(3) (E17), or the printed linear update."""
        if self.command_filter == "geodesic":
            return R_d @ so3.exp(dt * omega_f)
        return R_d + dt / self.gains.tau_R * (R_c - R_d)  # (38) as printed: leaves SO(3)


def _project(rho: Array, rate: Array, lo: Array, hi: Array, dt: float) -> Array:
    """Projection adaptation (36)/(68) as corrected (E15): integrate ``rate`` unless that pushes ρ̂ past a bound."""
    frozen = ((rho <= lo) & (rate < 0.0)) | ((rho >= hi) & (rate > 0.0))
    return jnp.clip(rho + dt * jnp.where(frozen, 0.0, rate), lo, hi)


def _bounded(W: Array, W_max: Array) -> Array:
    """Norm projection of each axis' weight vector onto ‖Ŵ_i‖ ≤ W_max (bounded weights under noise)."""
    n = jnp.sqrt(small_sum(W * W, axis=1) + 1e-300)
    return W * jnp.minimum(1.0, W_max / n)[:, None]
