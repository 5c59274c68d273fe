"""Plant model: allocation (eq 5), input definition (eq 15), the rotor mixer and parameter validation."""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from support import random_mixer_inputs

from quadctl import model
from quadctl.errors import ConfigError, NonPhysicalInertiaWarning
from quadctl.model import QuadrotorParams

#: Relative round-off tolerance for linear maps with entries of order 1e4 (Ω² [rad²/s²]).
REL_TOL = 1e-12
#: Number of random mixer inputs.
N_MIX = 2000

#: The air-mode mixer (quadctl's default until errata E29): these tests are its own; tests/test_mixer.py has the
#: attitude-first default's.
_mix = jax.jit(jax.vmap(lambda u, p: model.mix(u, p, "airmode"), in_axes=(0, None)))
_u_to_omega2 = jax.jit(jax.vmap(model.u_to_omega2, in_axes=(0, None)))


def mix1(u: np.ndarray, p: QuadrotorParams) -> tuple[np.ndarray, np.ndarray]:
    Om, ua = _mix(jnp.asarray(u, dtype=float)[None], p)
    return np.asarray(Om[0]), np.asarray(ua[0])


def rotor_positions(l: float) -> np.ndarray:
    """Rotor 1 at +x, 2 at +y, 3 at −x, 4 at −y (FLU body frame) [m]."""
    return l * np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


# ------------------------------------------------------------------------------------------ allocation


def test_allocation_matrix_is_rotor_geometry(paper_params: QuadrotorParams) -> None:
    """Rows 2–3 of A equal Σ r_i × f_i e3; row 4: rotors 1, 3 give +K_d f (clockwise, erratum E2)."""
    p = paper_params
    A = np.asarray(model.allocation_matrix(p))
    r = rotor_positions(float(p.l))
    torque_per_newton = np.cross(r, np.array([0.0, 0.0, 1.0]))  # (4, 3)
    np.testing.assert_allclose(A[1:3], torque_per_newton.T[:2], atol=0.0)
    np.testing.assert_allclose(A[0], np.ones(4), atol=0.0)
    np.testing.assert_allclose(A[3], float(p.K_d) * np.array([1.0, -1.0, 1.0, -1.0]), atol=0.0)


def test_allocation_inverse_round_trip(paper_params: QuadrotorParams, rng: np.random.Generator) -> None:
    A = np.asarray(model.allocation_matrix(paper_params))
    for _ in range(20):
        F, tau = rng.uniform(0.0, 20.0), rng.normal(0.0, 2.0, 3)
        f = np.asarray(model.allocation_inverse(F, jnp.asarray(tau), paper_params))
        np.testing.assert_allclose(A @ f, np.concatenate([[F], tau]), atol=1e-12)
        np.testing.assert_allclose(f, np.linalg.solve(A, np.concatenate([[F], tau])), atol=1e-12)


def test_u_to_omega2_inverts_input_matrix(paper_params: QuadrotorParams, rng: np.random.Generator) -> None:
    M = np.asarray(model.input_matrix(paper_params.l))
    u = random_mixer_inputs(rng, 100)
    w2 = np.asarray(_u_to_omega2(u, paper_params.l))
    np.testing.assert_allclose(w2, np.linalg.solve(M, u.T).T, rtol=0.0, atol=REL_TOL * np.abs(u).max())
    np.testing.assert_allclose(w2 @ M.T, u, rtol=0.0, atol=REL_TOL * np.abs(u).max())


def test_wrench_u_round_trip(paper_params: QuadrotorParams, rng: np.random.Generator) -> None:
    for _ in range(20):
        F, tau = rng.uniform(0.0, 20.0), rng.normal(0.0, 2.0, 3)
        u = model.wrench_to_u(F, jnp.asarray(tau), paper_params)
        F2, tau2 = model.u_to_wrench(u, paper_params)
        np.testing.assert_allclose(F2, F, rtol=1e-14)
        np.testing.assert_allclose(tau2, tau, rtol=1e-14)


def test_controller_input_model_matches_plant(paper_params: QuadrotorParams, rng: np.random.Generator) -> None:
    """u = M_u Ω² maps through u_to_wrench to exactly the plant's body_wrench(Ω) (eq 15 corrected, E4)."""
    M = np.asarray(model.input_matrix(paper_params.l))
    for Om in rng.uniform(10.0, 110.0, size=(20, 4)):
        F, tau = model.body_wrench(jnp.asarray(Om), paper_params)
        F2, tau2 = model.u_to_wrench(jnp.asarray(M @ Om**2), paper_params)
        np.testing.assert_allclose(F2, F, rtol=1e-13)
        np.testing.assert_allclose(tau2, tau, rtol=1e-12, atol=1e-13)


def test_body_wrench_at_hover_speed_is_weight(paper_params: QuadrotorParams) -> None:
    p = paper_params
    Om_h = float(model.hover_speed(p))
    np.testing.assert_allclose(Om_h, np.sqrt(1.0 * 9.81 / (4 * 5e-4)), rtol=1e-15)
    F, tau = model.body_wrench(jnp.full(4, Om_h), p)
    np.testing.assert_allclose(F, float(p.m * p.g), rtol=1e-14)
    np.testing.assert_array_equal(tau, np.zeros(3))


def test_single_rotor_torque_signs(paper_params: QuadrotorParams) -> None:
    """Speeding up rotor 2 (+y) rolls +x, rotor 1 (+x) pitches −y, rotor 1 (clockwise) yaws +z."""
    base = float(model.hover_speed(paper_params))
    _, tau0 = model.body_wrench(jnp.full(4, base), paper_params)
    _, tau1 = model.body_wrench(jnp.array([base + 5, base, base, base]), paper_params)
    _, tau2 = model.body_wrench(jnp.array([base, base + 5, base, base]), paper_params)
    np.testing.assert_array_equal(tau0, np.zeros(3))
    assert tau2[0] > 0 and tau2[1] == 0 and tau2[2] < 0
    assert tau1[0] == 0 and tau1[1] < 0 and tau1[2] > 0


def test_rigid_body_derivative_hover_and_gyroscopic(paper_params: QuadrotorParams) -> None:
    p = paper_params
    x = model.State.hover(p)
    pd, vd, Rd, wd = model.rigid_body_derivative(x, p.m * p.g, jnp.zeros(3), jnp.zeros(3), jnp.zeros(3), p)
    for d in (pd, vd, Rd, wd):
        np.testing.assert_allclose(d, 0.0, atol=1e-15)
    w = jnp.array([1.0, 2.0, 0.5])
    x2 = model.State(p=x.p, v=x.v, R=x.R, omega=w, Omega=x.Omega)
    _, _, Rd, wd = model.rigid_body_derivative(x2, 0.0, jnp.zeros(3), jnp.zeros(3), jnp.zeros(3), p)
    J = np.asarray(p.J)
    np.testing.assert_allclose(wd, np.linalg.solve(J, -np.cross(w, J @ w)), rtol=1e-14)
    np.testing.assert_allclose(Rd, [[0.0, -0.5, 2.0], [0.5, 0.0, -1.0], [-2.0, 1.0, 0.0]], atol=1e-15)


# ----------------------------------------------------------------------------------------------- mixer


def test_mixer_output_within_rotor_limits(paper_params: QuadrotorParams, rng: np.random.Generator) -> None:
    p = paper_params
    u = random_mixer_inputs(rng, N_MIX)
    Om, ua = (np.asarray(a) for a in _mix(jnp.asarray(u), p))
    assert np.all(np.isfinite(Om))
    assert Om.min() >= float(p.omega_min) and Om.max() <= float(p.omega_max)
    # the reported applied input is what those rotor speeds produce
    M = np.asarray(model.input_matrix(p.l))
    np.testing.assert_allclose(ua, Om**2 @ M.T, rtol=0.0, atol=REL_TOL * np.abs(u).max())


def test_mixer_is_exact_when_feasible(paper_params: QuadrotorParams, rng: np.random.Generator) -> None:
    p = paper_params
    u = random_mixer_inputs(rng, N_MIX)
    w2 = np.asarray(_u_to_omega2(u, p.l))
    feasible = np.all((w2 >= float(p.omega_min) ** 2) & (w2 <= float(p.omega_max) ** 2), axis=1)
    assert 50 < feasible.sum() < N_MIX  # the draw covers both cases
    Om, ua = (np.asarray(a) for a in _mix(jnp.asarray(u[feasible]), p))
    np.testing.assert_allclose(ua, u[feasible], rtol=0.0, atol=REL_TOL * np.abs(u).max())
    np.testing.assert_allclose(Om**2, w2[feasible], rtol=0.0, atol=REL_TOL * np.abs(u).max())


def test_mixer_priorities_on_random_inputs(paper_params: QuadrotorParams, rng: np.random.Generator) -> None:
    """Roll/pitch keep their direction (and value when they fit); yaw keeps its sign and never grows."""
    p = paper_params
    S = float(p.omega_max) ** 2 - float(p.omega_min) ** 2
    u = random_mixer_inputs(rng, N_MIX)
    _, ua = (np.asarray(a) for a in _mix(jnp.asarray(u), p))
    tol = REL_TOL * np.abs(u).max()
    # roll/pitch direction preserved: 2D cross product zero, scale in (0, 1]
    cross = u[:, 1] * ua[:, 2] - u[:, 2] * ua[:, 1]
    np.testing.assert_allclose(cross, 0.0, atol=tol * np.abs(u[:, 1:3]).max())
    scale = np.linalg.norm(ua[:, 1:3], axis=1) / np.linalg.norm(u[:, 1:3], axis=1)
    assert np.all(scale <= 1.0 + 1e-12) and np.all(scale > 0.0)
    span_rp = 2.0 * np.maximum(np.abs(u[:, 1]), np.abs(u[:, 2])) / (2.0 * float(p.l))
    fits = span_rp <= S
    np.testing.assert_allclose(ua[fits, 1:3], u[fits, 1:3], rtol=0.0, atol=tol)
    assert np.all(ua[:, 3] * u[:, 3] >= -tol)
    assert np.all(np.abs(ua[:, 3]) <= np.abs(u[:, 3]) + tol)
    np.testing.assert_allclose(ua[~fits, 3], 0.0, atol=tol)


def _hover_u(p: QuadrotorParams) -> float:
    return float(p.m * p.g / p.K_b)


def test_mixer_reduces_yaw_before_roll_pitch(paper_params: QuadrotorParams) -> None:
    """Roll/pitch fit but roll/pitch + yaw does not: roll/pitch exact, yaw cut to the largest that fits."""
    p = paper_params
    lo, hi = float(p.omega_min) ** 2, float(p.omega_max) ** 2
    u = np.array([_hover_u(p), 3000.0, 1500.0, 40000.0])  # δ_rp span 6000, with full yaw 24500 > 12000
    Om, ua = mix1(u, p)
    np.testing.assert_allclose(ua[1:3], u[1:3], rtol=1e-13)
    assert 0.0 < ua[3] < u[3]
    # span(δ_rp + k δ_y) = 4500 + 20000 k must equal S = 12000 ⇒ k = 0.375: yaw cut no more than necessary
    np.testing.assert_allclose(ua[3], 0.375 * u[3], rtol=1e-12)
    np.testing.assert_allclose([Om.min() ** 2, Om.max() ** 2], [lo, hi], rtol=1e-12)
    # negative yaw is symmetric
    _, ua_neg = mix1(u * np.array([1.0, 1.0, 1.0, -1.0]), p)
    np.testing.assert_allclose(ua_neg[3], -ua[3], rtol=1e-12)


def test_mixer_scales_roll_pitch_and_drops_yaw_when_infeasible(paper_params: QuadrotorParams) -> None:
    p = paper_params
    S = float(p.omega_max) ** 2 - float(p.omega_min) ** 2
    u = np.array([_hover_u(p), 8000.0, -4000.0, 5000.0])  # span(δ_rp) = 16000 > S = 12000
    Om, ua = mix1(u, p)
    np.testing.assert_allclose(ua[1:3], u[1:3] * S / 16000.0, rtol=1e-12)
    np.testing.assert_allclose(ua[1] / ua[2], u[1] / u[2], rtol=1e-12)
    np.testing.assert_allclose(ua[3], 0.0, atol=1e-9)
    np.testing.assert_allclose([Om.min(), Om.max()], [float(p.omega_min), float(p.omega_max)], rtol=1e-12)


def test_mixer_air_mode_raises_collective(paper_params: QuadrotorParams) -> None:
    """Low collective with a roll demand: the collective is raised to keep the full roll torque (step 4)."""
    p = paper_params
    lo = float(p.omega_min) ** 2
    u = np.array([4 * 1000.0, 3000.0, 0.0, 0.0])  # c = 1000, δ = (0, 3000, 0, −3000): rotor 4 would be < 0
    Om, ua = mix1(u, p)
    np.testing.assert_allclose(ua[0], 4 * (lo + 3000.0), rtol=1e-13)
    assert ua[0] > u[0]
    np.testing.assert_allclose(ua[1:], u[1:], atol=1e-9)
    np.testing.assert_allclose(Om.min(), float(p.omega_min), rtol=1e-13)


def test_mixer_air_mode_lowers_collective(paper_params: QuadrotorParams) -> None:
    p = paper_params
    hi = float(p.omega_max) ** 2
    u = np.array([4 * 11000.0, 0.0, -3000.0, 0.0])  # c = 11000, rotor 1 would need 14000 > 12100
    Om, ua = mix1(u, p)
    np.testing.assert_allclose(ua[0], 4 * (hi - 3000.0), rtol=1e-13)
    assert ua[0] < u[0]
    np.testing.assert_allclose(ua[1:], u[1:], atol=1e-9)
    np.testing.assert_allclose(Om.max(), float(p.omega_max), rtol=1e-13)


@pytest.mark.parametrize("c", [-500.0, 0.0, 20000.0])
def test_mixer_clips_pure_collective(paper_params: QuadrotorParams, c: float) -> None:
    p = paper_params
    Om, ua = mix1(np.array([4 * c, 0.0, 0.0, 0.0]), p)
    expect = float(p.omega_min) if c < 100.0 else float(p.omega_max)
    np.testing.assert_allclose(Om, np.full(4, expect), rtol=1e-13)
    np.testing.assert_allclose(ua[1:], 0.0, atol=1e-9)


def test_mixer_hover_demand_gives_hover_speed(paper_params: QuadrotorParams) -> None:
    Om, _ = mix1(np.array([_hover_u(paper_params), 0.0, 0.0, 0.0]), paper_params)
    np.testing.assert_allclose(Om, np.full(4, float(model.hover_speed(paper_params))), rtol=1e-14)


# ------------------------------------------------------------------------------------------ parameters


GOOD = {
    "m": 1.0,
    "J": np.diag([0.01, 0.01, 0.02]),
    "K_b": 5e-4,
    "K_d": 0.1,
    "l": 0.5,
    "omega_min": 10.0,
    "omega_max": 110.0,
}


def test_make_params_accepts_physical_params_without_warning() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        p = model.make_params(**GOOD)
    np.testing.assert_array_equal(p.J, GOOD["J"])
    assert float(p.g) == model.G


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"m": 0.0}, r"plant\.mass"),
        ({"m": -1.0}, r"plant\.mass"),
        ({"m": float("nan")}, r"plant\.mass"),
        ({"J": np.diag([0.01, -0.01, 0.02])}, r"plant\.inertia.*positive definite"),
        ({"J": np.diag([0.01, 0.0, 0.02])}, r"plant\.inertia.*positive definite"),
        ({"J": np.diag([0.01, 0.01, 0.02]) + np.triu(np.full((3, 3), 2e-3), 1)}, r"plant\.inertia.*symm"),
        ({"J": np.eye(2)}, r"plant\.inertia.*3×3"),
        ({"K_b": 0.0}, r"plant\.K_b"),
        ({"K_d": -0.1}, r"plant\.K_d"),
        ({"l": 0.0}, r"plant\.arm_length"),
        ({"omega_min": -1.0}, r"plant\.omega_min"),
        ({"omega_max": 5.0}, r"plant\.omega_max.*omega_min"),
        ({"omega_max": 60.0}, r"plant\.omega_max.*cannot lift"),
        ({"m": 3.0}, r"plant\.omega_max.*cannot lift"),
    ],
)
def test_make_params_rejects(change: dict[str, object], field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        model.make_params(**{**GOOD, **change})


def test_make_params_lift_message_names_needed_speed() -> None:
    with pytest.raises(ConfigError, match=r"need omega_max > 70\.04 rad/s") as info:
        model.make_params(**{**GOOD, "omega_max": 70.0})
    assert info.value.field == "plant.omega_max"
    assert info.value.value == 70.0


def test_make_params_prefix_names_the_model() -> None:
    with pytest.raises(ConfigError, match=r"^nominal\.mass = -2\.0"):
        model.make_params(**{**GOOD, "m": -2.0}, prefix="nominal")


def test_paper_params_warn_triangle_inequality() -> None:
    with pytest.warns(NonPhysicalInertiaWarning, match=r"plant\.inertia: .* violate the triangle inequality"):
        p = QuadrotorParams.paper()
    assert issubclass(NonPhysicalInertiaWarning, UserWarning)  # seen by every filter of UserWarnings
    np.testing.assert_array_equal(np.diag(p.J), [0.01, 0.01, 0.1])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        QuadrotorParams.paper(I_zz=0.02)


def test_perturbed_plant_matches_spec(paper_params: QuadrotorParams) -> None:
    """Spec §2 true plant: m +20 %, J ×1.25 plus off-diagonal terms, K_b −10 %, K_d +20 %."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=NonPhysicalInertiaWarning)
        t = paper_params.perturbed(
            mass_scale=1.2, inertia_scale=1.25, J_offdiag=(5e-4, 3e-4, 0.0), K_b_scale=0.9, K_d_scale=1.2
        )
    np.testing.assert_allclose(float(t.m), 1.2, rtol=1e-15)
    np.testing.assert_allclose(
        t.J, np.array([[0.0125, 5e-4, 3e-4], [5e-4, 0.0125, 0.0], [3e-4, 0.0, 0.125]]), rtol=1e-15
    )
    np.testing.assert_allclose([float(t.K_b), float(t.K_d)], [4.5e-4, 0.12], rtol=1e-15)
    theta_v0 = float(paper_params.K_b / paper_params.m)
    np.testing.assert_allclose(float(t.K_b / t.m), 0.75 * theta_v0, rtol=1e-14)
    assert float(t.omega_max) == float(paper_params.omega_max)


def test_with_replaces_fields(paper_params: QuadrotorParams) -> None:
    q = paper_params.with_(omega_min=0.0, g=1.0)
    assert float(q.omega_min) == 0.0 and float(q.g) == 1.0
    assert float(paper_params.omega_min) == 10.0  # the original is unchanged (frozen)


@pytest.mark.slow
@pytest.mark.parametrize("mode", model.MIXER_MODES)
def test_mixer_reverse_mode_gradient_is_finite_at_zero_torque(paper_params: QuadrotorParams, mode: str) -> None:
    """At rest the roll/pitch demand is exactly zero; the unused branch of the scaling must not poison grad."""
    u = jnp.array([4 * float(model.hover_speed(paper_params)) ** 2, 0.0, 0.0, 0.0])  # hover collective
    g = jax.grad(lambda uu: jnp.sum(model.mix(uu, paper_params, mode)[0]))(u)
    assert np.all(np.isfinite(np.asarray(g)))
    assert float(g[0]) > 0.0  # more collective, faster rotors


@pytest.mark.slow
def test_non_physical_inertia_warning_is_shown_once_per_process() -> None:
    """Without any filter of the caller's, building the same vehicle again does not repeat the warning."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    src = Path(__file__).resolve().parents[1] / "src"
    code = "from quadctl.model import QuadrotorParams as Q\nfor _ in range(3): Q.paper()\nQ.paper(I_zz=0.03)\n"
    env = {**os.environ, "PYTHONPATH": str(src)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300, check=True)
    lines = [ln for ln in out.stderr.splitlines() if "NonPhysicalInertiaWarning" in ln]
    assert len(lines) == 2, out.stderr  # the paper vehicle once, the other vehicle once
