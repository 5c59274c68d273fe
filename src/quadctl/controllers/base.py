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

Bad input (:func:`guard_inputs`, applied to the ``update`` of every quadctl controller): a NaN or inf in the
state, or in a reference field the mode uses (position mode: p, v, a, ψ; attitude mode: R, ω), never reaches
the rotors. PX4 treats a NaN setpoint as "not set" and falls back to a failsafe setpoint when a needed one is
missing; here a missing needed input gives the *safe command*: the nominal hover collective with zero torque and a
level commanded attitude, the controller state is returned unchanged, and ``internals["input_valid"]`` is 0.
Reference fields the mode does not use are ignored (not set). The same fallback catches a non-finite rotor command
from finite inputs (``internals["fallback"]`` is 1 whenever the safe command was sent).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from typing import Any, ClassVar, Protocol, TypeVar, runtime_checkable

import jax
import jax.numpy as jnp
from jax import Array

from quadctl import model, so3
from quadctl._jax import all_finite_once, pytree_dataclass, small_norm, small_sum
from quadctl.model import QuadrotorParams, State
from quadctl.trajectory import Reference

#: Lower bound on the commanded vertical specific force, as a fraction of g (spec §3.1 safeguard).
MIN_VERTICAL_ACCEL_G = 0.2
#: Largest tilt of the commanded thrust direction [rad] (spec §3.1 safeguard, applied to all controllers).
MAX_TILT = math.radians(60.0)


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
    n = jnp.sqrt(small_sum(qxy * qxy) + 1e-300)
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
    n = small_norm(b1c)
    b2i = jnp.stack([-jnp.sin(psi), jnp.cos(psi), 0.0 * psi])
    alt = jnp.cross(b2i, b3c)
    singular = n < 1e-6
    b1c = jnp.where(singular, alt / small_norm(alt), b1c / jnp.where(singular, 1.0, n))
    return jnp.stack([b1c, jnp.cross(b3c, b1c), b3c], axis=1)  # (25)


def hover_collective(nominal: QuadrotorParams) -> Array:
    """u_v = m0 g / K_b0: the collective that holds the nominal vehicle's weight."""
    return nominal.m * nominal.g / nominal.K_b


def finish(
    u: Array, R_c: Array, nominal: QuadrotorParams, internals: dict[str, Array], mixer: str | None = None
) -> Command:
    """Mix u through the shared mixer (``mixer``: a mode of :data:`quadctl.model.MIXER_MODES`, None for the
    default) and pack the :class:`Command`."""
    omega_cmd, u_applied = model.mix(u, nominal, mixer)
    return Command(omega_cmd=omega_cmd, u=u_applied, R_c=R_c, internals=internals)


def attitude_error_angle(R: Array, R_c: Array) -> Array:
    """Geodesic attitude error angle [rad] between R and R_c."""
    return so3.geodesic_angle(R_c, R)


# --------------------------------------------------------------------------------------------------------------
# Input guard
# --------------------------------------------------------------------------------------------------------------

_Update = TypeVar("_Update", bound=Callable[..., tuple[Command, Any]])


#: Reference fields a controller reads, by mode (``Reference.attitude_only``); the others are ignored.
REFERENCE_FIELDS_USED = {False: ("p", "v", "a", "psi"), True: ("R", "omega")}


def reference_used(ref: Reference) -> tuple[Array, ...]:
    """The reference fields a controller reads in the reference's mode (:data:`REFERENCE_FIELDS_USED`)."""
    return tuple(getattr(ref, name) for name in REFERENCE_FIELDS_USED[ref.attitude_only])


def inputs_valid(x: State, ref: Reference) -> Array:
    """True when every state entry and every used reference field (:func:`reference_used`) is finite (computed once:
    it gates every input and output of the law, :func:`quadctl._jax.all_finite_once`)."""
    return all_finite_once(x, reference_used(ref))


def safe_command(nominal: QuadrotorParams, internals: dict[str, Array]) -> Command:
    """Nominal hover collective u_v = m0 g / K_b0 with zero torque, level R_c = I, internals zeroed (same structure).

    This is what the shared mixer makes of (u_v, 0, 0, 0), in closed form: every rotor at Ω_h = √(m0 g / 4K_b0),
    clipped to the nominal limits.
    """
    w2 = jnp.clip(hover_collective(nominal) / 4.0, nominal.omega_min**2, nominal.omega_max**2)
    u = jnp.stack([4.0 * w2, 0.0 * w2, 0.0 * w2, 0.0 * w2])
    zeros = jax.tree_util.tree_map(jnp.zeros_like, internals)
    return Command(omega_cmd=jnp.full(4, jnp.sqrt(w2)), u=u, R_c=jnp.eye(3), internals=zeros)


def guard_inputs(update: _Update) -> _Update:
    """Decorate a controller's ``update`` so that non-finite inputs give the safe command (module docstring).

    Invalid inputs are replaced by a benign hover state and reference before the wrapped law runs, so it never
    computes with a non-finite state or used reference field (and gradients stay finite); reference fields the mode
    does not use are passed on untouched, as the law never reads them. The rotor command is then checked too, and
    the command and next state are replaced by :func:`safe_command` and the unchanged state unless both inputs and
    command are finite. Adds ``internals["input_valid"]`` and ``internals["fallback"]`` (1.0 / 0.0).

    Cost: 5–7 % of the flops of a closed-loop control period (ADSC, Lee, PID). The two validity flags are computed
    once (:func:`quadctl._jax.all_finite_once`): as fused sums XLA recomputed them inside every select they gate,
    and the guard made Lee's and the PID's batched closed loops 1.3× slower (ADSC's 1.1×). Only the rotor command
    is checked on the way out; checking the logged internals or the next state as well would keep XLA from dropping
    unused internals and fusing the state update (≈ 20–40 % more work per period).
    """

    @functools.wraps(update)
    def guarded(self: Any, x: State, ref: Reference, cstate: Any, dt: float) -> tuple[Command, Any]:
        nominal = self.nominal
        valid = inputs_valid(x, ref)
        benign_x = State(
            p=jnp.zeros(3),
            v=jnp.zeros(3),
            R=jnp.eye(3),
            omega=jnp.zeros(3),
            Omega=jnp.full(4, model.hover_speed(nominal)),
        )
        benign_ref = {
            "p": jnp.zeros(3),
            "v": jnp.zeros(3),
            "a": jnp.zeros(3),
            "psi": jnp.zeros(()),
            "R": jnp.eye(3),
            "omega": jnp.zeros(3),
        }
        x_in = jax.tree_util.tree_map(lambda a, b: jnp.where(valid, a, b), x, benign_x)
        used = REFERENCE_FIELDS_USED[ref.attitude_only]
        ref_in = dataclasses.replace(ref, **{n: jnp.where(valid, getattr(ref, n), benign_ref[n]) for n in used})
        cmd, new = update(self, x_in, ref_in, cstate, dt)
        ok = valid & all_finite_once(cmd.omega_cmd)
        safe = safe_command(nominal, cmd.internals)
        pick = lambda a, b: jnp.where(ok, a, b)  # noqa: E731
        cmd = jax.tree_util.tree_map(pick, cmd, safe)
        new = jax.tree_util.tree_map(pick, new, cstate)
        dtype = cmd.u.dtype
        internals = {**cmd.internals, "input_valid": valid.astype(dtype), "fallback": (~ok).astype(dtype)}
        return Command(omega_cmd=cmd.omega_cmd, u=cmd.u, R_c=cmd.R_c, internals=internals), new

    guarded.unguarded = update  # type: ignore[attr-defined]
    return guarded  # type: ignore[return-value]
