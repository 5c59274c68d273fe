"""The testbed's estimation comparison (the paper's: the estimate against the encoders): how it is computed, and
the issue's target on the default testbed, read from the shared quick reproduction (the ``quick_report`` fixture of
tests/experiments_quick.py; no runs of its own)."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from quadctl.experiments.report import Reproduction
from quadctl.experiments.testbed_exp import AXES, STOP_LIMIT_DEG, estimation_errors

#: The issue's target: RMS error of the attitude estimate against the encoders [deg] per axis.
RMS_TARGET_DEG = {"roll": 1.0, "pitch": 1.0, "yaw": 3.0}


def test_errors_are_wrapped_and_time_weighted() -> None:
    """Yaw 179.5° read as −179.5° is a 1° error, not 359°; a sample standing for three times as long weighs
    three times as much in the RMS; the max is over samples."""
    enc = np.array([[0.0, 0.0, 179.5], [0.0, 0.0, 179.5]])
    hat = np.array([[2.0, -1.0, -179.5], [0.0, 1.0, 179.5]])
    q = estimation_errors(hat, enc, np.array([0.03, 0.01]))
    np.testing.assert_allclose(q.rms, [np.sqrt(0.75 * 4.0), 1.0, np.sqrt(0.75 * 1.0)], rtol=1e-12)
    np.testing.assert_allclose(q.max, [2.0, 1.0, 1.0], rtol=1e-12)


#: Controllers whose testbed flight stays off the ±35° stops (the estimate of a gimbal banging into its stops at
#: the rotor limits is not what the target is about; the report says which ones do).
OFF_THE_STOPS = ("adsc", "lee", "pid", "pid-euler-paper", "indi", "l1-lee")


def test_testbed_estimate_meets_the_rms_target(quick_report: Reproduction) -> None:
    """Every controller that keeps the gimbal off its stops, on the default testbed (two MPU-9250 → MEKF): RMS < 1°
    in roll and pitch and < 3° in yaw, estimate against the encoders, and the estimate is not the truth itself (its
    error is measured, not zero). The others are the ones that hit the stops."""
    tb = quick_report.testbed
    assert tb.completed and tb.estimator == "mekf"
    off = [k for k, m in tb.metrics.items() if max(m.max_roll, m.max_pitch) < STOP_LIMIT_DEG]
    assert set(OFF_THE_STOPS) <= set(off), off
    for key in off:
        q = tb.estimation[key]
        for i, ax in enumerate(AXES):
            assert q.rms[i] < RMS_TARGET_DEG[ax], (key, ax, q.rms)
        assert min(q.rms) > 0.0, (key, q.rms)


def test_the_csv_and_the_report_carry_the_comparison(quick_report: Reproduction) -> None:
    tb = quick_report.testbed
    rows = list(csv.DictReader(io.StringIO((quick_report.out / "testbed_estimation.csv").read_text("utf-8"))))
    assert [r["controller"] for r in rows] == [e.key for e in tb.entries]
    for r, want in zip(rows, tb.estimation_rows(), strict=True):
        assert r["estimator"] == tb.estimator
        for ax in AXES:
            assert float(r[f"RMS_{ax}_deg"]) == pytest.approx(want[f"RMS_{ax}_deg"], rel=1e-5)
            assert float(r[f"max_abs_{ax}_deg"]) == pytest.approx(want[f"max_abs_{ax}_deg"], rel=1e-5)
    html = quick_report.report.read_text(encoding="utf-8")
    assert "Estimation comparison" in html and "testbed_estimation.csv" in html
