"""Geometric tracking control on SE(3): T. Lee, M. Leok, N. H. McClamroch, "Geometric tracking control of a
quadrotor UAV on SE(3)", CDC 2010 (baseline of controller-spec §6).

Written in the z-up form of the spec (the paper uses z down, so its −g e3 and −f R e3 flip sign here)::

    F_d = m0(−k_x e_p − k_v e_v + g e3 + a_d)     safeguarded: q_z ≥ 0.2 g, tilt ≤ 60°   [Lee, thrust]
    b3d = F_d/‖F_d‖, b1d as in ADSC eq (24), f = F_dᵀ R e3                            [Lee, b3d, f]
    e_R = ½(R_dᵀR − RᵀR_d)∨,  e_Ω = ω − RᵀR_d Ω_d                                      [Lee, errors]
    M = −k_R e_R − k_Ω e_Ω + ω×J0ω − J0(ω^ RᵀR_d Ω_d − RᵀR_d Ω̇_d)                     [Lee, moment]
    u_ω = B⁻¹M,  u_v = f/K_b                                                          [spec §1.4]

Position mode: Ω_d is a dirty derivative of R_d with time constant τ (20 ms): the body rate of R_d over
one control period, log(R_d,prevᵀ R_d)∨/dt, passed through τ Ω̇_d + Ω_d = raw (backward Euler).
Ω̇_d = 0 (spec §6; the paper differentiates R_d analytically, which needs the jerk and snap of the
reference). Attitude-only mode: R_d = ref.R, Ω_d = ref.omega, Ω̇_d = 0, collective at nominal hover.
There is no integral action, so a mass or K_b mismatch leaves a steady-state position error.
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp
import numpy as np
from jax import Array

from quadctl import model, so3
from quadctl._jax import pytree_dataclass, small_norm, static, strong
from quadctl.controllers.adsc import ADSCGains
from quadctl.controllers.base import (
    Command,
    attitude_from_thrust,
    finish,
    guard_inputs,
    hover_collective,
    safeguard_thrust_vector,
)
from quadctl.controllers.gains import gain
from quadctl.model import QuadrotorParams, State
from quadctl.trajectory import Reference

__all__ = ["PUBLISHED_INERTIA", "PUBLISHED_MASS", "Lee", "LeeGains", "LeeState", "lee_attitude_errors", "lee_moment"]

#: Mass [kg] of the vehicle the published gains were tuned for (Lee et al. 2010, numerical example).
PUBLISHED_MASS = 4.34
#: Inertia diagonal [kg m²] of that vehicle (Lee et al. 2010, numerical example).
PUBLISHED_INERTIA = (0.0820, 0.0845, 0.1377)

_E3 = np.array([0.0, 0.0, 1.0])  # a host constant: a module-level jnp array compiles a program at import


@pytree_dataclass
class LeeGains:
    """Gains of the geometric SE(3) controller (per axis, element-wise).

    Attributes
    ----------
    k_x : position gain as an acceleration gain, F_d = m0(−k_x e_p …) [1/s²], shape (3,)
    k_v : velocity gain as an acceleration gain [1/s], shape (3,)
    k_R : attitude gain [N m/rad] (a torque, as in the paper), shape (3,)
    k_Omega : angular-rate gain [N m s/rad], shape (3,)
    tau_Omega_d : time constant of the dirty derivative that gives Ω_d from R_d [s], scalar

    Each field declares its unit, allowed range and whether the tuner searches it (:func:`~quadctl.controllers.
    gains.gain`).
    """

    k_x: Array = gain("1/s²", tunable=True)  # (3,)
    k_v: Array = gain("1/s", tunable=True)  # (3,)
    k_R: Array = gain("N m/rad", tunable=True)  # (3,)
    k_Omega: Array = gain("N m s/rad", tunable=True)  # (3,)
    tau_Omega_d: Array = gain("s", tunable=True)  # ()

    @staticmethod
    def matched(adsc: ADSCGains, nominal: QuadrotorParams) -> LeeGains:
        """The "matched" setting of spec §6: the linearised closed loop of an ADSC with gains ``adsc``.

        Position: ADSC's poles are at −Λ_p and −K_p, so k_x = K_pΛ_p and k_v = Λ_p + K_p (acceleration gains).
        Attitude: ADSC's linearised loop is ë = −K_ωK_R e − K_ω ė, so k_R = J0,ii K_ω,i K_R,i and
        k_Ω = J0,ii K_ω,i (torque gains), per axis. τ = 20 ms.
        """
        J0 = jnp.diag(nominal.J)
        Lambda_p, K_p, K_R, K_w = adsc.Lambda_p, adsc.K_p, adsc.K_R, adsc.K_omega
        return strong(
            LeeGains(k_x=K_p * Lambda_p, k_v=Lambda_p + K_p, k_R=J0 * K_w * K_R, k_Omega=J0 * K_w, tau_Omega_d=0.02)
        )

    @staticmethod
    def default(nominal: QuadrotorParams) -> LeeGains:
        """:meth:`matched` to :meth:`ADSCGains.default`: k_x = (3, 3, 6) 1/s², k_v = (3.5, 3.5, 5) 1/s,
        k_R = J0 (240, 240, 60) N m/rad, k_Ω = J0 (30, 30, 15) N m s/rad (ω_n² = 240 s⁻², ζ ≈ 1 on roll/pitch)."""
        return LeeGains.matched(ADSCGains.default(), nominal)

    @staticmethod
    def published() -> LeeGains:
        """Lee et al. 2010 (numerical example) gains as printed ("Lee_pub", the paper-style setting, §6).

        The paper gives k_x = 16 m, k_v = 5.6 m, k_R = 8.81, k_Ω = 2.54 for m = 4.34 kg and
        J = diag(0.0820, 0.0845, 0.1377) kg m². "16 m" is 16 times the mass, so in the m0-factored form
        used here k_x = 16 1/s² and k_v = 5.6 1/s for any vehicle (the same position poles).
        k_R = 8.81 N m/rad and k_Ω = 2.54 N m s/rad are used as printed, on all axes (the spec's
        sensitivity case). On the Table-2 vehicle, J0 = diag(0.01, 0.01, 0.1), that is a heavily
        over-damped attitude loop (roll: ζ ≈ 4.3, slow pole near −3.5 1/s when Ω_d = 0).
        """
        return strong(
            LeeGains(
                k_x=jnp.full(3, 16.0),
                k_v=jnp.full(3, 5.6),
                k_R=jnp.full(3, 8.81),
                k_Omega=jnp.full(3, 2.54),
                tau_Omega_d=0.02,
            ),
            float,
        )

    @staticmethod
    def published_inertia_scaled(nominal: QuadrotorParams) -> LeeGains:
        """:meth:`published` with k_R, k_Ω scaled per axis by J0,ii/J_pub,ii.

        This keeps the published *closed-loop* attitude dynamics (k_R/J, k_Ω/J) on the nominal vehicle:
        on the Table-2 vehicle k_R = (1.07, 1.04, 6.40) N m/rad, k_Ω = (0.31, 0.30, 1.84) N m s/rad.
        """
        pub = LeeGains.published()
        scale = jnp.diag(nominal.J) / jnp.asarray(PUBLISHED_INERTIA)
        return strong(
            LeeGains(
                k_x=pub.k_x, k_v=pub.k_v, k_R=pub.k_R * scale, k_Omega=pub.k_Omega * scale, tau_Omega_d=pub.tau_Omega_d
            ),
            float,
        )


@pytree_dataclass
class LeeState:
    """Controller state: previous desired attitude R_d (3, 3), filtered desired body rate Ω_d (3,) [rad/s]."""

    R_d_prev: Array
    Omega_d: Array


def lee_attitude_errors(R: Array, omega: Array, R_d: Array, Omega_d: Array) -> tuple[Array, Array]:
    """e_R = ½(R_dᵀR − RᵀR_d)∨ [-] (= sin θ·n) and e_Ω = ω − RᵀR_d Ω_d [rad/s] [Lee, errors]."""
    e_R = 0.5 * so3.vee(R_d.T @ R - R.T @ R_d)
    e_W = omega - R.T @ R_d @ Omega_d
    return e_R, e_W


def lee_moment(
    R: Array, omega: Array, R_d: Array, Omega_d: Array, dOmega_d: Array, k_R: Array, k_Omega: Array, J0: Array
) -> tuple[Array, Array, Array]:
    """The control moment of Lee et al. [Lee, moment] in body axes [N m], with e_R and e_Ω.

    M = −k_R e_R − k_Ω e_Ω + ω×J0ω − J0(ω^ RᵀR_d Ω_d − RᵀR_d Ω̇_d); gains element-wise (shape (3,) or scalar).

    Parameters
    ----------
    R, R_d : attitude and desired attitude (body → inertial), (3, 3)
    omega, Omega_d : body rate and desired body rate (in the desired frame) [rad/s], (3,)
    dOmega_d : desired body angular acceleration [rad/s²], (3,)
    k_R [N m/rad], k_Omega [N m s/rad] : gains
    J0 : nominal inertia [kg m²], (3, 3)
    """
    e_R, e_W = lee_attitude_errors(R, omega, R_d, Omega_d)
    RtRd = R.T @ R_d
    M = (
        -k_R * e_R
        - k_Omega * e_W
        + jnp.cross(omega, J0 @ omega)
        - J0 @ (jnp.cross(omega, RtRd @ Omega_d) - RtRd @ dOmega_d)
    )  # [Lee, moment]
    return M, e_R, e_W


@pytree_dataclass
class Lee:
    """Geometric SE(3) tracking controller of Lee, Leok & McClamroch 2010 (see the module docstring).

    ``gains`` is a :class:`LeeGains`; ``nominal`` the model the controller believes in; ``mixer`` a mode of
    :data:`quadctl.model.MIXER_MODES`.
    """

    gains: LeeGains
    nominal: QuadrotorParams
    mixer: str = static(model.DEFAULT_MIXER)
    name: ClassVar[str] = "lee"

    def _desired(self, x: State, ref: Reference) -> tuple[Array, Array]:
        """(R_d, u_v): desired attitude and collective [rad²/s²]; attitude-only mode: (ref.R, hover)."""
        g, nom = self.gains, self.nominal
        if ref.attitude_only:
            return ref.R, hover_collective(nom)
        q = -g.k_x * (x.p - ref.p) - g.k_v * (x.v - ref.v) + nom.g * _E3 + ref.a  # F_d/m0 [Lee, thrust]
        q = safeguard_thrust_vector(q, nom.g)
        R_d = attitude_from_thrust(q / small_norm(q), ref.psi)  # b3d, b1d (ADSC eq 24), b2d = b3d × b1d
        f = nom.m * jnp.dot(q, x.R @ _E3)  # f = F_dᵀ R e3 [Lee, f]
        return R_d, f / nom.K_b

    def init(self, x: State, ref: Reference) -> LeeState:
        R_d, _ = self._desired(x, ref)
        return LeeState(R_d_prev=R_d, Omega_d=jnp.zeros(3))

    @guard_inputs
    def update(self, x: State, ref: Reference, cstate: LeeState, dt: float) -> tuple[Command, LeeState]:
        u, R_d, internals, new = self.requested(x, ref, cstate, dt)
        return finish(u, R_d, self.nominal, internals, self.mixer), new

    def requested(
        self, x: State, ref: Reference, cstate: LeeState, dt: float
    ) -> tuple[Array, Array, dict[str, Array], LeeState]:
        """The law before the mixer: (u [rad²/s²] (4,), R_d, internals, next state); no input guard."""
        g, nom = self.gains, self.nominal
        R_d, u_v = self._desired(x, ref)
        if ref.attitude_only:
            Omega_d = ref.omega
        else:
            raw = so3.log(cstate.R_d_prev.T @ R_d) / dt  # body rate of R_d over one period
            Omega_d = (g.tau_Omega_d * cstate.Omega_d + dt * raw) / (g.tau_Omega_d + dt)  # dirty derivative
        M, e_R, e_W = lee_moment(x.R, x.omega, R_d, Omega_d, jnp.zeros(3), g.k_R, g.k_Omega, nom.J)
        u = jnp.concatenate([jnp.atleast_1d(u_v), M / model.input_gains(nom)])  # u_ω = B⁻¹M
        internals = {"e_R": e_R, "e_Omega": e_W, "Omega_d": Omega_d}
        return u, R_d, internals, LeeState(R_d_prev=R_d, Omega_d=Omega_d)
