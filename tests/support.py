"""Test helpers shared across test folders (imported as ``from support import ...``).

Kept out of ``conftest.py`` so that a sub-folder's own ``conftest.py`` cannot shadow them.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
from jax import Array

import quadctl  # noqa: F401  (enables float64 before any array is made)
from quadctl import model, sim
from quadctl._jax import pytree_dataclass
from quadctl.controllers.base import Command
from quadctl.model import QuadrotorParams, State
from quadctl.trajectory import Reference

#: Regex of the expected triangle-inequality warning for the paper inertia.
TRIANGLE_WARNING = r"violate the triangle inequality"


@pytree_dataclass
class OpenLoop:
    """A test controller (implements :class:`quadctl.controllers.base.Controller`) that ignores the state.

    Rotor command at control period k: ``where(k < k_switch, omega0, omega1) + ramp · k`` [rad/s], no mixer.
    Its controller state is the period counter k, so a test can count the calls.
    """

    omega0: Array
    omega1: Array
    k_switch: Array
    ramp: Array
    nominal: QuadrotorParams
    name = "open-loop"

    @staticmethod
    def constant(omega: Any, nominal: QuadrotorParams) -> OpenLoop:
        w = jnp.broadcast_to(jnp.asarray(omega, dtype=float), (4,))
        return OpenLoop(omega0=w, omega1=w, k_switch=jnp.asarray(0), ramp=jnp.zeros(4), nominal=nominal)

    @staticmethod
    def step(omega0: Any, omega1: Any, k_switch: int, nominal: QuadrotorParams) -> OpenLoop:
        f = lambda w: jnp.broadcast_to(jnp.asarray(w, dtype=float), (4,))  # noqa: E731
        return OpenLoop(omega0=f(omega0), omega1=f(omega1), k_switch=jnp.asarray(k_switch), ramp=jnp.zeros(4),
                        nominal=nominal)

    def init(self, x: State, ref: Reference) -> Array:
        return jnp.asarray(0, dtype=jnp.int32)

    def update(self, x: State, ref: Reference, cstate: Array, dt: float) -> tuple[Command, Array]:
        w = jnp.where(cstate < self.k_switch, self.omega0, self.omega1) + self.ramp * cstate
        u = model.input_matrix(self.nominal.l) @ (w * w)
        return Command(omega_cmd=w, u=u, R_c=jnp.eye(3), internals={}), cstate + 1


def at_rest(p: QuadrotorParams, position: Any, Omega: Any = 0.0, R: Any = None) -> State:
    """State at rest at ``position`` with rotor speeds ``Omega`` [rad/s]."""
    return State(p=jnp.asarray(position, dtype=float), v=jnp.zeros(3),
                 R=jnp.eye(3) if R is None else jnp.asarray(R, dtype=float), omega=jnp.zeros(3),
                 Omega=jnp.broadcast_to(jnp.asarray(Omega, dtype=float), (4,)))


def healthy(status: Any) -> bool:
    """A run that ended without a failure (RUNNING or COMPLETED)."""
    return int(status) in (sim.ExitStatus.RUNNING, sim.ExitStatus.COMPLETED)
