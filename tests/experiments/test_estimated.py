"""The experiments with the estimator in the loop (quadctl.experiments.estimated), read from the shared quick
reproduction (the ``quick_report`` fixture of tests/experiments_quick.py; no runs of its own but the unit checks)."""

from __future__ import annotations

import csv
import io
import warnings

import pytest

from quadctl.experiments.estimated import (
    ESTIMATED_KEYS,
    TESTBED_ESTIMATORS,
    EstimatedExperiment,
    EstimatedRow,
)
from quadctl.experiments.report import Reproduction
from quadctl.experiments.testbed_exp import AXES
from quadctl.scenarios import load_scenario

#: Issue 14's target on the testbed: RMS error of the attitude estimate against the encoders [deg] per axis.
RMS_TARGET_DEG = {"roll": 1.0, "pitch": 1.0, "yaw": 3.0}


def test_loss_is_relative_growth_and_the_reading_names_failed_runs() -> None:
    ok = EstimatedRow("mission", "adsc", "mekf", "RMS ‖e_p‖ [m]", 0.05, 0.06, "COMPLETED")
    bad = EstimatedRow("mission", "lee", "mekf", "RMS ‖e_p‖ [m]", 0.5, 3.0, "CRASHED")
    assert ok.loss == pytest.approx(0.2)
    text = " ".join(EstimatedExperiment(rows=(ok, bad), testbed=()).reading())
    assert "ADSC +20 %" in text and "+20.0" not in text and "Lee (crashed) did not complete" in text
    assert EstimatedExperiment(rows=(ok,), testbed=()).completed
    assert not EstimatedExperiment(rows=(ok, bad), testbed=()).completed


def test_with_options_changes_only_the_estimator() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the paper's inertia (errata E22)
        sc = load_scenario("paper-testbed")
        other = sc.with_options(estimator="complementary")
    assert sc.plant.estimator.name == "mekf" and other.plant.estimator.name == "complementary"
    assert other.name == sc.name and other.duration == sc.duration and other.plant.suite is not None
    # the scenario's own kind keeps its gains; another kind starts from its defaults
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        twin = load_scenario("paper-mission-estimated")
    same, back = (
        twin.with_options(estimator="mekf"),
        twin.with_options(estimator="madgwick").with_options(estimator="mekf"),
    )
    assert float(twin.plant.estimator.gains.accel_dyn) == float(same.plant.estimator.gains.accel_dyn) == 3.0
    assert float(back.plant.estimator.gains.accel_dyn) == 0.1


def test_every_experiment_has_its_estimated_twin(quick_report: Reproduction) -> None:
    ex = quick_report.estimated
    assert ex is not None
    for exp in ("mission", "table4"):
        rows = [r for r in ex.rows if r.experiment == exp]
        assert sorted(r.controller for r in rows) == sorted(ESTIMATED_KEYS)  # in the experiment's order
        assert all(r.estimator == "mekf" for r in rows)  # docs/estimation.md: the MEKF in flight
        assert all(r.truth_fed > 0.0 and r.estimated > 0.0 for r in rows)
        # every controller completes with the estimator in the loop (issue 14)
        assert all(r.status == "COMPLETED" for r in rows), rows
    # the twins fly on the estimate, not on the truth-fed runs' white-noise state model: every number differs (the
    # MEKF's estimate can be better than that model: ADSC 0.054 against 0.056 m on the full mission)
    assert all(r.estimated != r.truth_fed for r in ex.rows)


def test_each_testbed_estimator_meets_the_target(quick_report: Reproduction) -> None:
    """ADSC on the default testbed with each attitude estimator in the loop: RMS < 1° roll/pitch, < 3° yaw."""
    ex = quick_report.estimated
    assert ex is not None and [r.estimator for r in ex.testbed] == list(TESTBED_ESTIMATORS)
    for r in ex.testbed:
        assert r.status == "COMPLETED"
        assert r.error.shape == (r.t.shape[0], 3)
        for i, ax in enumerate(AXES):
            assert 0.0 < r.errors.rms[i] < RMS_TARGET_DEG[ax], (r.estimator, ax, r.errors.rms)


def test_the_csvs_figure_and_report_carry_them(quick_report: Reproduction) -> None:
    ex = quick_report.estimated
    assert ex is not None
    out = quick_report.out
    rows = list(csv.DictReader(io.StringIO((out / "estimated_loop.csv").read_text("utf-8"))))
    assert [(r["experiment"], r["controller"]) for r in rows] == [(r.experiment, r.controller) for r in ex.rows]
    for r, want in zip(rows, ex.rows, strict=True):
        assert float(r["estimated"]) == pytest.approx(want.estimated, rel=1e-5)
        assert float(r["loss_percent"]) == pytest.approx(100.0 * want.loss, rel=1e-5, abs=1e-4)
    est = list(csv.DictReader(io.StringIO((out / "testbed_estimators.csv").read_text("utf-8"))))
    assert [r["estimator"] for r in est] == list(TESTBED_ESTIMATORS)
    assert (out / "testbed_estimators.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    html = quick_report.report.read_text(encoding="utf-8")
    assert "Estimator in the loop" in html and "estimated_loop.csv" in html and "testbed_estimators.png" in html
