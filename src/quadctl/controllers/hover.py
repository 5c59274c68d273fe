"""A trivial geometric PD hover controller that exercises the controller interface (not a baseline)."""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array

from quadctl import model, so3
from quadctl._jax import pytree_dataclass, small_norm
from quadctl.controllers.base import (
    Command,
    attitude_from_thrust,
    finish,
    guard_inputs,
    hover_collective,
    safeguard_thrust_vector,
)
from quadctl.model import QuadrotorParams, State
from quadctl.trajectory import Reference


@pytree_dataclass
class HoverGains:
    """k_x [1/s²], k_v [1/s] (position PD per axis), k_R [1/s²], k_w [1/s] (attitude PD per axis)."""

    k_x: Array
    k_v: Array
    k_R: Array
    k_w: Array

    @staticmethod
    def default() -> HoverGains:
        return HoverGains(
            k_x=jnp.array([3.0, 3.0, 6.0]),
            k_v=jnp.array([3.5, 3.5, 5.0]),
            k_R=jnp.array([240.0, 240.0, 60.0]),
            k_w=jnp.array([30.0, 30.0, 15.0]),
        )


@pytree_dataclass
class HoverPD:
    """F = m0 ‖q‖ b3·Re3 with q = a_d + g e3 − k_x e_p − k_v e_v; τ = J0(−k_R e_R − k_w ω) + ω × J0ω.

    Stateless; e_R is the skew attitude error. Good for hover and gentle references only.
    """

    gains: HoverGains
    nominal: QuadrotorParams
    name = "hover"

    def init(self, x: State, ref: Reference) -> Array:
        return jnp.zeros(())

    @guard_inputs
    def update(self, x: State, ref: Reference, cstate: Array, dt: float) -> tuple[Command, Array]:
        g, nom = self.gains, self.nominal
        if ref.attitude_only:
            R_c = ref.R
            u_v = hover_collective(nom)
        else:
            q = ref.a + nom.g * jnp.array([0.0, 0.0, 1.0]) - g.k_x * (x.p - ref.p) - g.k_v * (x.v - ref.v)
            q = safeguard_thrust_vector(q, nom.g)
            R_c = attitude_from_thrust(q / small_norm(q), ref.psi)
            u_v = nom.m * jnp.dot(q, x.R[:, 2]) / nom.K_b
        e_R = so3.skew_part(R_c.T @ x.R)
        tau = nom.J @ (-g.k_R * e_R - g.k_w * x.omega) + jnp.cross(x.omega, nom.J @ x.omega)
        u = jnp.concatenate([jnp.atleast_1d(u_v), tau / model.input_gains(nom)])
        return finish(u, R_c, nom, {"e_R": e_R}), cstate
