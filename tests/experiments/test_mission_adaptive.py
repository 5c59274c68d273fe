"""ADSC's adaptive estimates in the mission report: the true disturbances of the model (12), (14) against hand
computations, and the figure of θ̂, D̂ against their true values in the quick reproduction."""

from __future__ import annotations

import html

import numpy as np
import pytest

from quadctl.experiments.mission import AdaptiveTrace, lumped_disturbances
from quadctl.experiments.report import Reproduction
from quadctl.results import ARRAY_FIELDS, SimResult
from quadctl.sim import ExitStatus

pytestmark = pytest.mark.filterwarnings("ignore::quadctl.errors.NonPhysicalInertiaWarning")

DT = 1e-3


def motion(v: np.ndarray, omega: np.ndarray, u: np.ndarray, z: np.ndarray) -> SimResult:
    """A result with the given velocity, body rate, applied input and height; level attitude, the rest zero."""
    n = v.shape[0]
    arrays = {k: np.zeros((n, 3)) for k in ARRAY_FIELDS}
    arrays.update(t=np.arange(n) * DT, v=v, omega=omega, u=u, R=np.tile(np.eye(3), (n, 1, 1)))
    arrays["p"] = np.stack([np.zeros(n), np.zeros(n), z], axis=1)
    return SimResult(
        scenario="s",
        controller="adsc",
        seed=0,
        status=ExitStatus.COMPLETED,
        t_end=n * DT,
        message="",
        phases=(),
        attitude_only=False,
        internals={},
        **arrays,
    )


def test_lumped_disturbances_against_hand_computations(paper_params) -> None:
    n = 6
    t = np.arange(n) * DT
    a = np.array([0.3, -0.2, 0.5])  # m/s², constant
    u = np.tile([2.0e4, 10.0, -20.0, 30.0], (n, 1))  # rad²/s²
    omega = np.tile([1.0, 0.0, 2.0], (n, 1)) + np.outer(t, [4.0, 0.0, 0.0])  # rad/s, ω̇ = (4, 0, 0)
    z = np.array([0.0, 0.0, 0.1, 0.2, 0.3, 0.0])  # on the ground for two samples, touching down at the last
    theta_v, theta_w = 4e-4, np.array([0.04, 0.05, 6e-4])
    D_v, D_w = lumped_disturbances(motion(np.outer(t, a), omega, u, z), theta_v, theta_w, paper_params)
    g = float(paper_params.g)
    # D_v = v̇ + g e3 − θ_v u_v R e3 (R = I)
    assert np.allclose(D_v[2:-2], a + np.array([0.0, 0.0, g - theta_v * 2.0e4]))
    # D_ω = ω̇ + J0⁻¹(ω × J0ω) − θ_ω u_ω; with J0 = diag(0.01, 0.01, 0.1) and ω = (ω_x, 0, 2):
    # ω × J0ω = (0, 2·0.01 ω_x − 0.2 ω_x, 0) = (0, −0.18 ω_x, 0), so J0⁻¹(ω × J0ω) = (0, −18 ω_x, 0)
    expect = np.array([4.0, 0.0, 0.0]) + np.stack([0 * t, -18.0 * omega[:, 0], 0 * t], 1) - theta_w * u[:, 1:]
    assert np.allclose(D_w[2:-2], expect[2:-2])
    assert np.isnan(D_v[:2]).all() and np.isnan(D_w[-2:]).all()  # on the ground, touching down, the last sample


def test_true_input_gains_are_the_uncertain_plants(quick_report: Reproduction, paper_params) -> None:
    """controller-spec §2: θ_v,true = 0.75 θ_v0 and θ_ω,true ≈ diag(0.72, 0.72, 0.86) θ_ω0."""
    a = quick_report.mission.adaptive
    assert a is not None
    assert a.theta_v / a.theta_v0 == pytest.approx(0.75)
    assert np.allclose(a.theta_omega / a.theta_omega0, [0.72, 0.72, 0.86], atol=0.01)
    assert AdaptiveTrace.true_thetas(paper_params)[0] == pytest.approx(a.theta_v0)


def test_the_report_shows_the_adaptive_estimates_against_their_true_values(quick_report: Reproduction) -> None:
    a = quick_report.mission.adaptive
    assert np.array_equal(a.t, quick_report.mission.traces["adsc"].t)  # the samples of the other mission figures
    assert a.theta_v_hat[0] == pytest.approx(a.theta_v0)  # ρ̂(0) = 1
    assert abs(a.theta_v_hat[-1] - a.theta_v) < 0.5 * abs(a.theta_v_hat[0] - a.theta_v)  # θ̂_v moved towards θ_v
    airborne = np.isfinite(a.D_v).all(axis=1)
    assert 0.5 < airborne.mean() < 1.0  # NaN on the ground only
    # the roll/pitch network learns the CoM-offset torque (≈ 4.8 rad/s² at hover, spec §2)
    err = np.abs(a.D_omega_hat - a.D_omega)[airborne, :2].mean()
    assert err < 0.25 * np.abs(a.D_omega[airborne, :2]).mean()
    text = quick_report.report.read_text(encoding="utf-8")
    assert (quick_report.out / "mission_adaptive.png").read_bytes().startswith(b"\x89PNG")
    alt = html.unescape(text[text.index('<img alt="ADSC&#x27;s adaptive estimates') :].split('"')[1])
    for symbol in ("θ̂_v", "θ̂_ω", "D̂_v", "D̂_ω", "true"):
        assert symbol in alt, symbol
