"""The mixer's priority modes: PX4's attitude-first (roll/pitch, then collective, yaw last; the default) beside
air-mode (roll/pitch, then yaw, the collective moved to make room; the old default); see quadctl.model.mix."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from support import random_mixer_inputs

from quadctl import model
from quadctl.controllers.registry import make_controller
from quadctl.errors import ConfigError
from quadctl.model import QuadrotorParams

#: Relative round-off tolerance for maps with entries of order 1e4 (Ω² [rad²/s²]).
REL_TOL = 1e-12
N_MIX = 2000


def mixer(mode: str):
    return jax.jit(jax.vmap(lambda u, p: model.mix(u, p, mode), in_axes=(0, None)))


def hover_u(p: QuadrotorParams) -> float:
    return float(p.m * p.g / p.K_b)


@pytest.mark.slow
def test_saturating_yaw_keeps_the_collective_and_reduces_yaw(paper_params: QuadrotorParams) -> None:
    """Hover collective, a little roll and a yaw torque of 1.1 N m (u_r = 22000 rad²/s²): it fits the rotor range
    (span 11600 < 12000 rad²/s²) but not around the hover collective, whose lightest rotor would go below Ω_min."""
    p = paper_params
    u = np.array([[hover_u(p), 300.0, 0.0, 22000.0]])
    _, ua_a = (np.asarray(a)[0] for a in mixer("airmode")(jnp.asarray(u), p))
    Om_p, ua_p = (np.asarray(a)[0] for a in mixer("attitude-first")(jnp.asarray(u), p))
    # attitude-first: collective (thrust) within 1 % of the request, roll exact, yaw reduced but same sign
    assert abs(ua_p[0] - u[0, 0]) <= 0.01 * u[0, 0]
    np.testing.assert_allclose(ua_p[1:3], u[0, 1:3], rtol=1e-12)
    assert 0.0 < ua_p[3] < 0.9 * u[0, 3]
    assert float(p.omega_min) <= Om_p.min() and Om_p.max() <= float(p.omega_max) + 1e-9
    # air-mode (the default): full yaw, collective raised by more than 1 %
    np.testing.assert_allclose(ua_a[1:], u[0, 1:], rtol=1e-12)
    assert ua_a[0] > 1.01 * u[0, 0]


@pytest.mark.slow
def test_attitude_first_on_random_inputs(paper_params: QuadrotorParams, rng: np.random.Generator) -> None:
    """Within limits; exact when feasible; roll/pitch as air-mode's; the collective moves only as far as roll/pitch
    need; yaw keeps its sign and never grows."""
    p = paper_params
    lo, hi = float(p.omega_min) ** 2, float(p.omega_max) ** 2
    u = random_mixer_inputs(rng, N_MIX)
    Om, ua = (np.asarray(a) for a in mixer("attitude-first")(jnp.asarray(u), p))
    _, ua_air = (np.asarray(a) for a in mixer("airmode")(jnp.asarray(u), p))
    tol = REL_TOL * np.abs(u).max()
    assert np.all(np.isfinite(Om)) and Om.min() >= float(p.omega_min) and Om.max() <= float(p.omega_max)
    np.testing.assert_allclose(ua, Om**2 @ np.asarray(model.input_matrix(p.l)).T, atol=tol)
    w2 = np.asarray(jax.vmap(model.u_to_omega2, in_axes=(0, None))(jnp.asarray(u), p.l))
    feasible = np.all((w2 >= lo) & (w2 <= hi), axis=1)
    assert 50 < feasible.sum() < N_MIX
    np.testing.assert_allclose(ua[feasible], u[feasible], atol=tol)
    np.testing.assert_allclose(ua[:, 1:3], ua_air[:, 1:3], atol=tol)
    # the collective: kept if some yaw scale k ∈ [0, 1] fits it (checked on a fine grid of k), else moved only as
    # far as roll/pitch need
    b = 1.0 / (2.0 * float(p.l))
    d_rp = np.stack([-ua[:, 2] * b, ua[:, 1] * b, ua[:, 2] * b, -ua[:, 1] * b], axis=1)
    d_y = u[:, 3:4] / 4.0 * np.array([1.0, -1.0, 1.0, -1.0])
    c = u[:, 0] / 4.0
    ks = np.linspace(0.0, 1.0, 1001)
    w2_k = c[:, None, None] + d_rp[:, None, :] + ks[None, :, None] * d_y[:, None, :]
    keepable = np.any(np.all((w2_k >= lo - tol) & (w2_k <= hi + tol), axis=2), axis=1)
    c_rp = np.clip(c, lo - d_rp.min(axis=1), hi - d_rp.max(axis=1))
    assert (keepable & ~feasible).sum() > 50 and (~keepable).sum() > 50  # both branches are exercised
    np.testing.assert_allclose(ua[keepable, 0] / 4.0, c[keepable], atol=tol)
    np.testing.assert_allclose(ua[~keepable, 0] / 4.0, c_rp[~keepable], atol=tol)
    assert np.all(ua[:, 3] * u[:, 3] >= -tol) and np.all(np.abs(ua[:, 3]) <= np.abs(u[:, 3]) + tol)


@pytest.mark.parametrize("u_r", [0.0, 22000.0])
def test_attitude_first_gradients_are_finite(paper_params: QuadrotorParams, u_r: float) -> None:
    u = jnp.array([hover_u(paper_params), 0.0, 0.0, u_r])
    g = jax.jit(jax.grad(lambda uu: jnp.sum(model.mix(uu, paper_params, "attitude-first")[1])))(u)
    assert np.all(np.isfinite(np.asarray(g)))
    assert float(g[0]) > 0.0


def test_unknown_mode_is_refused_and_the_default_is_attitude_first(paper_params: QuadrotorParams) -> None:
    assert model.DEFAULT_MIXER == "attitude-first"
    u = jnp.array([hover_u(paper_params), 300.0, 0.0, 22000.0])
    for a, b in zip(model.mix(u, paper_params), model.mix(u, paper_params, "attitude-first"), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    with pytest.raises(ConfigError, match=r"controller\.mixer"):
        model.mix(u, paper_params, "yaw-first")


@pytest.mark.parametrize("name", ["adsc", "lee", "pid", "indi", "l1-lee"])
def test_every_controller_takes_the_mixer_option(name: str, paper_params: QuadrotorParams) -> None:
    assert make_controller(name, paper_params).mixer == model.DEFAULT_MIXER
    assert make_controller(name, paper_params, mixer="attitude-first").mixer == "attitude-first"
