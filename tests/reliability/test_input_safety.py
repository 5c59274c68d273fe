"""Bad input never reaches the rotors (PX4's "every NaN/finite setpoint pattern" test), zero error gives exactly
the hover command, and the quaternion PID does not depend on the sign of the quaternion.

The guard (:func:`quadctl.controllers.base.guard_inputs`) is documented in :mod:`quadctl.controllers.base`: a
non-finite state entry or used reference field gives the safe command (nominal hover collective, zero torque,
R_c = I), ``internals["input_valid"] = 0`` and the controller state unchanged; unused reference fields are ignored.
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import replace
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _reliability import (
    ALL_CONTROLLERS,
    DT,
    REF_FIELDS,
    STATE_FIELDS,
    attitude_reference,
    controller,
    hover_collective,
    hover_state,
    jitted_init,
    jitted_update,
    nominal,
    position_reference,
    rot,
)

from quadctl import model, so3
from quadctl.controllers.base import REFERENCE_FIELDS_USED, Command, safe_command
from quadctl.model import State
from quadctl.trajectory import Reference

#: Torque part of u [rad²/s²] that counts as zero (u_ω entries are O(1e3) when the vehicle is actually steered).
ZERO_TORQUE_TOL = 1e-9
#: Relative tolerance of the collective at zero error (u_v = m g / K_b computed along different paths).
COLLECTIVE_RTOL = 1e-12

MODES = ("position", "attitude")


def _state() -> State:
    """A state away from the reference, so that a valid command really differs from the safe one."""
    return State(
        p=jnp.array([0.1, -0.2, 1.05]),
        v=jnp.array([0.2, 0.0, -0.1]),
        R=rot([1.0, 2.0, 3.0], 0.2),
        omega=jnp.array([0.1, -0.2, 0.05]),
        Omega=jnp.full(4, 70.0, dtype=float),
    )


def _reference(mode: str) -> Reference:
    if mode == "attitude":
        return attitude_reference(rot([0.0, 1.0, 0.0], 0.4), omega=[0.0, 0.1, 0.0])
    ref = position_reference([0.0, 0.0, 1.0], psi=0.3)
    return replace(ref, a=jnp.array([0.1, 0.0, 0.0]))


def _spoil(a: Any, how: int) -> np.ndarray:
    """A non-finite version of ``a``: all NaN (how = 0), one entry +inf (1), one entry −inf or NaN (2). NumPy, not
    JAX: no eager JAX program per shape (each is traced and read from the cache on its first call in a process)."""
    a = np.array(a, dtype=float)  # a copy
    if how == 0:
        return np.full_like(a, np.nan)
    flat = a.reshape(-1)
    i = flat.size // 2
    flat[i] = np.inf if how == 1 else (-np.inf if i % 2 else np.nan)
    return flat.reshape(a.shape)


def _tree_equal(a: Any, b: Any) -> bool:
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    return len(la) == len(lb) and all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb, strict=True))


def _all_finite(tree: Any) -> bool:
    return all(bool(np.all(np.isfinite(np.asarray(leaf)))) for leaf in jax.tree_util.tree_leaves(tree))


@functools.cache
def _safe() -> Command:
    """The safe command of the nominal plant (built once: ~2 ms each, for every invalid pattern)."""
    return safe_command(nominal(), {})


def _check_pattern(name: str, x: State, ref: Reference, expect_valid: bool, clean: tuple[Any, Any], st: Any) -> None:
    cmd, new = jitted_update(name)(x, ref, st, DT)
    assert _all_finite(cmd) and _all_finite(new), "a non-finite value left the controller"
    assert float(cmd.internals["input_valid"]) == float(expect_valid)
    assert float(cmd.internals["fallback"]) == float(not expect_valid)
    if expect_valid:
        # a NaN in a field the mode does not use is "not set": the command is the one without it
        assert _tree_equal(cmd, clean[0]) and _tree_equal(new, clean[1])
    else:
        safe = _safe()
        np.testing.assert_array_equal(cmd.omega_cmd, safe.omega_cmd)
        np.testing.assert_array_equal(cmd.u, safe.u)
        np.testing.assert_array_equal(cmd.R_c, np.eye(3))
        assert _tree_equal(new, st), "the controller state changed on invalid input"


@pytest.mark.slow
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("name", ALL_CONTROLLERS)
def test_every_nan_pattern_of_the_reference(name: str, mode: str) -> None:
    """All 2⁶ patterns of finite / non-finite reference fields (p, v, a, ψ, R, ω)."""
    x, ref = _state(), _reference(mode)
    st = jitted_init(name)(x, ref)
    clean = jitted_update(name)(x, ref, st, DT)
    assert float(clean[0].internals["input_valid"]) == 1.0
    assert not np.allclose(clean[0].omega_cmd, safe_command(nominal(), {}).omega_cmd), "test state is trivial"
    used_names = set(REFERENCE_FIELDS_USED[ref.attitude_only])
    assert used_names == ({"R", "omega"} if mode == "attitude" else {"p", "v", "a", "psi"})
    for k, bits in enumerate(itertools.product((False, True), repeat=len(REF_FIELDS))):
        bad = {f for f, b in zip(REF_FIELDS, bits, strict=True) if b}
        spoilt = replace(ref, **{f: _spoil(getattr(ref, f), (k + j) % 3) for j, f in enumerate(REF_FIELDS) if f in bad})
        _check_pattern(name, x, spoilt, not (bad & used_names), clean, st)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("name", ALL_CONTROLLERS)
def test_every_nan_pattern_of_the_state(name: str, mode: str) -> None:
    """All 2⁵ patterns of finite / non-finite state fields (p, v, R, ω, Ω): any non-finite entry is invalid."""
    x, ref = _state(), _reference(mode)
    st = jitted_init(name)(x, ref)
    clean = jitted_update(name)(x, ref, st, DT)
    for k, bits in enumerate(itertools.product((False, True), repeat=len(STATE_FIELDS))):
        bad = [f for f, b in zip(STATE_FIELDS, bits, strict=True) if b]
        spoilt = replace(x, **{f: _spoil(getattr(x, f), (k + j) % 3) for j, f in enumerate(bad)})
        _check_pattern(name, spoilt, ref, not bad, clean, st)


@pytest.mark.slow
@pytest.mark.parametrize("name", ALL_CONTROLLERS)
def test_invalid_input_keeps_the_state_over_many_periods(name: str) -> None:
    """A controller fed NaN for a while then valid data again continues exactly where it stopped."""
    x, ref = _state(), _reference("position")
    upd = jitted_update(name)
    st = jitted_init(name)(x, ref)
    _, st1 = upd(x, ref, st, DT)
    st_nan = st1
    for _ in range(5):
        _, st_nan = upd(replace(x, v=x.v.at[0].set(jnp.nan)), ref, st_nan, DT)
    assert _tree_equal(st_nan, st1)
    cmd2, st2 = upd(x, ref, st_nan, DT)
    cmd2_ref, st2_ref = upd(x, ref, st1, DT)
    assert _tree_equal(cmd2, cmd2_ref) and _tree_equal(st2, st2_ref)


# ---------------------------------------------------------------------------------------------------- zero error


@pytest.mark.slow
@pytest.mark.parametrize("psi", [0.0, 0.7])
@pytest.mark.parametrize("name", ALL_CONTROLLERS)
def test_zero_error_gives_the_hover_command(name: str, psi: float) -> None:
    """At rest on the set point of the exact nominal plant (position mode) or on the commanded attitude
    (attitude mode): u = (m0 g / K_b0, 0, 0, 0), all rotors at the hover speed, R_c = the reference attitude."""
    R = so3.rot_z(jnp.asarray(psi))
    x = hover_state([0.3, -0.4, 2.0], R=R)
    for ref in (position_reference([0.3, -0.4, 2.0], psi=psi), attitude_reference(R)):
        st = jitted_init(name)(x, ref)
        for _ in range(3):  # and it stays there (no filter or integrator moves at zero error)
            cmd, st = jitted_update(name)(x, ref, st, DT)
            np.testing.assert_allclose(cmd.u[0], hover_collective(), rtol=COLLECTIVE_RTOL)
            np.testing.assert_allclose(cmd.u[1:], 0.0, rtol=0.0, atol=ZERO_TORQUE_TOL)
            np.testing.assert_allclose(cmd.omega_cmd, np.full(4, float(model.hover_speed(nominal()))), rtol=1e-12)
            np.testing.assert_allclose(cmd.R_c, R, rtol=0.0, atol=1e-12)
            assert float(cmd.internals["input_valid"]) == 1.0


# ------------------------------------------------------------------------------------------------- quaternion sign


@pytest.mark.slow
def test_pid_command_does_not_depend_on_the_quaternion_sign(
    monkeypatch: pytest.MonkeyPatch, rng: np.random.Generator
) -> None:
    """u(q) = u(−q): the quaternion PID gives bit-for-bit the same command when every quaternion it derives from
    a rotation matrix has the opposite sign (PX4's AttitudeControl test asserts the same)."""
    ctrl = controller("pid")
    states, refs = [], []
    for _ in range(12):
        R = so3.exp(jnp.asarray(rng.normal(size=3)) * 1.2)
        states.append(
            State(
                p=jnp.asarray(rng.normal(size=3)),
                v=jnp.asarray(rng.normal(size=3)),
                R=R,
                omega=jnp.asarray(rng.normal(size=3)),
                Omega=jnp.full(4, 70.0, dtype=float),
            )
        )
        refs.append(
            replace(
                position_reference(rng.normal(size=3), psi=float(rng.uniform(-3, 3))), a=jnp.asarray(rng.normal(size=3))
            )
        )
    refs += [attitude_reference(so3.exp(jnp.asarray(rng.normal(size=3)))) for _ in range(4)]
    states += states[:4]

    # with the true signs: the shared compiled update (traced before the patch below)
    plus = [jitted_update("pid")(x, r, jitted_init("pid")(x, r), DT) for x, r in zip(states, refs, strict=True)]
    original, calls = so3.quat_from_matrix, []

    def flipped(R: Any) -> Any:
        calls.append(1)
        return -original(R)

    monkeypatch.setattr(so3, "quat_from_matrix", flipped)
    f = jax.jit(lambda x, r: ctrl.update(x, r, ctrl.init(x, r), DT))  # traced afresh, with the patch
    minus = [f(x, r) for x, r in zip(states, refs, strict=True)]
    assert calls, "the PID did not take its quaternions from so3.quat_from_matrix"
    for (c1, s1), (c2, s2) in zip(plus, minus, strict=True):
        np.testing.assert_allclose(c1.u, c2.u, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(c1.omega_cmd, c2.omega_cmd, rtol=1e-12)
        np.testing.assert_allclose(s1.I_w, s2.I_w, rtol=1e-12, atol=1e-12)
