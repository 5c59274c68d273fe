"""The controller interface every quadctl controller implements.

A controller is a small piece of pure math, in the manner of PX4's AttitudeControl:

* a frozen gains object (a pytree of arrays, so gains can be batched with ``vmap`` and differentiated);
* the *nominal* model it believes in (:class:`~quadctl.model.QuadrotorParams`), distinct from the true plant;
* static options (variants) fixed at construction;
* an explicit controller state (filters, integrators, adaptive estimates, network weights) created by
  :meth:`Controller.init` and threaded through :meth:`Controller.update`.

``update(x, ref, cstate, dt) -> (Command, cstate)`` has no I/O and no hidden globals: it is traced once by JAX and
runs for one vehicle or, under ``vmap``, for a batch. Every controller ends with the shared mixer
(:func:`quadctl.model.mix`) so that all of them meet the same rotor limits, and reports the applied input.
"""

from __future__ import annotations

from typing import Any, ClassVar, Protocol, runtime_checkable

import jax.numpy as jnp
from jax import Array

from quadctl import model, so3
from quadctl._jax import pytree_dataclass
from quadctl.model import QuadrotorParams, State
from quadctl.trajectory import Reference

#: Lower bound on the commanded vertical specific force, as a fraction of g (spec §3.1 safeguard).
MIN_VERTICAL_ACCEL_G = 0.2
#: Largest tilt of the commanded thrust direction [rad] (spec §3.1 safeguard, applied to all controllers).
MAX_TILT = jnp.deg2rad(60.0)


@pytree_dataclass
class Command:
    """What a controller hands to the plant for one control period (held by a zero-order hold).

    Attributes
    ----------
    omega_cmd : rotor speed commands after the mixer [rad/s], shape (4,)
    u : applied input u = M_u Ω² (eq 15, corrected), shape (4,)
    R_c : attitude the controller commands (R_c of eq 25 or the reference attitude), shape (3, 3)
    internals : controller internals to log (fixed structure per controller)
    """

    omega_cmd: Array
    u: Array
    R_c: Array
    internals: dict[str, Array]


@runtime_checkable
class Controller(Protocol):
    """Protocol of a quadctl controller (see the module docstring)."""

    name: ClassVar[str]
    nominal: QuadrotorParams

    def init(self, x: State, ref: Reference) -> Any:
        """Controller state for a run starting at state ``x`` with reference ``ref``."""
        ...

    def update(self, x: State, ref: Reference, cstate: Any, dt: float) -> tuple[Command, Any]:
        """One control period of length ``dt`` [s]: the command and the next controller state."""
        ...


def safeguard_thrust_vector(q: Array, g: Array) -> Array:
    """Limit a commanded specific-force vector: q_z ≥ 0.2 g and tilt ≤ 60° (spec §3.1, applied to all)."""
    qz = jnp.maximum(q[2], MIN_VERTICAL_ACCEL_G * g)
    qxy = q[:2]
    n = jnp.sqrt(jnp.sum(qxy * qxy) + 1e-300)
    lim = qz * jnp.tan(MAX_TILT)
    qxy = qxy * jnp.minimum(1.0, lim / n)
    return jnp.concatenate([qxy, qz[None]])


def attitude_from_thrust(b3c: Array, psi: Array) -> Array:
    """R_c = [b1c, b3c × b1c, b3c] (eqs 23–25, with the normalisation of erratum E9).

    b1c is b1i = (cos ψ, sin ψ, 0) projected onto the plane ⟂ b3c and normalised. If b3c ∥ b1i the projection
    vanishes; then b1c ∝ (−sin ψ, cos ψ, 0) × b3c, which is ⟂ b3c and well defined.
    """
    b1i = jnp.stack([jnp.cos(psi), jnp.sin(psi), 0.0 * psi])  # (23)
    b1c = b1i - jnp.dot(b1i, b3c) * b3c  # (24)
    n = jnp.linalg.norm(b1c)
    b2i = jnp.stack([-jnp.sin(psi), jnp.cos(psi), 0.0 * psi])
    alt = jnp.cross(b2i, b3c)
    singular = n < 1e-6
    b1c = jnp.where(singular, alt / jnp.linalg.norm(alt), b1c / jnp.where(singular, 1.0, n))
    return jnp.stack([b1c, jnp.cross(b3c, b1c), b3c], axis=1)  # (25)


def hover_collective(nominal: QuadrotorParams) -> Array:
    """u_v = m0 g / K_b0: the collective that holds the nominal vehicle's weight."""
    return nominal.m * nominal.g / nominal.K_b


def finish(u: Array, R_c: Array, nominal: QuadrotorParams, internals: dict[str, Array]) -> Command:
    """Mix u through the shared mixer and pack the :class:`Command`."""
    omega_cmd, u_applied = model.mix(u, nominal)
    return Command(omega_cmd=omega_cmd, u=u_applied, R_c=R_c, internals=internals)


def attitude_error_angle(R: Array, R_c: Array) -> Array:
    """Geodesic attitude error angle [rad] between R and R_c."""
    return so3.geodesic_angle(R_c, R)
