"""The "Equal-budget tuned" section of the report: the shipped tuned gains files (one per Table-4 controller, the
same budget for each), the section's numbers are those of runs with those gains, and its sentence follows them."""

from __future__ import annotations

import csv
import html
import io
import math
import tomllib
from pathlib import Path

import pytest
from experiments_quick import quick_reproduction

from quadctl.experiments.common import Entry, run_entry
from quadctl.experiments.report import Reproduction
from quadctl.experiments.table4 import QUICK_DURATION, TABLE4_CASES, share_structure
from quadctl.experiments.tuned import (
    _NAMES,
    TUNED_CONTROLLERS,
    TUNING_SCENARIO,
    load_tuned,
    tuned_dir,
)
from quadctl.scenarios import load_scenario

pytestmark = pytest.mark.filterwarnings("ignore:.*triangle inequality:UserWarning")

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def quick_report(tmp_path_factory: pytest.TempPathFactory) -> Reproduction:
    """The shared quick reproduction (see ``experiments_quick``)."""
    return quick_reproduction(tmp_path_factory)


def test_every_table4_controller_ships_gains_tuned_on_the_same_budget() -> None:
    files = load_tuned()  # checked for their controller: names, shapes, ranges
    assert list(files) == list(TUNED_CONTROLLERS) == ["adsc", "pid", "pid-euler", "lee"]
    keys = ("scenario", "method", "budget", "plants", "seed", "simulated_steps", "held_out_plants")
    budgets = {tuple(f.meta[k] for k in keys) for f in files.values()}
    assert len(budgets) == 1  # equal budget, plants, seed, method, held-out set
    ((scenario, method, budget, plants, _, steps, _),) = budgets
    assert scenario == TUNING_SCENARIO and method == "optuna-tpe"
    assert steps == budget * plants * load_scenario(TUNING_SCENARIO).timing.n_steps
    for f in files.values():
        for key in ("cost", "default_cost", "held_out_cost", "held_out_default_cost"):
            assert math.isfinite(f.meta[key]), key
        assert f.meta["cost"] <= f.meta["default_cost"]  # trial 0 is the defaults: the best is no worse
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert "experiments/tuned/*.toml" in pyproject["tool"]["setuptools"]["package-data"]["quadctl"]
    assert sorted(p.name for p in tuned_dir().glob("*.toml")) == sorted(f"{c}.toml" for c in TUNED_CONTROLLERS)


def test_the_section_reports_runs_with_the_tuned_gains(quick_report: Reproduction) -> None:
    tt = quick_report.tuned
    assert tt is not None and tt.completed
    rows = list(csv.DictReader(io.StringIO((quick_report.out / "table4_tuned.csv").read_text(encoding="utf-8"))))
    assert [(r["scenario"], r["controller"]) for r in rows] == [
        (c.scenario, k) for c in TABLE4_CASES for k in TUNED_CONTROLLERS
    ]
    for r in rows:  # the tuned gains differ from the Table-4 gains, and so do the numbers
        assert float(r["IAE_geo_tuned"]) != float(r["IAE_geo_table4_gains"])
    # an independent run with the shipped file's gains gives the section's number exactly
    case, key = TABLE4_CASES[2], "lee"
    like = load_scenario("paper-table4-dist").with_options(duration=QUICK_DURATION, seed=quick_report.seed)
    sc = share_structure(load_scenario(case.scenario).with_options(duration=QUICK_DURATION, seed=0), like)
    result = run_entry(sc, Entry("x", key, "x", dict(load_tuned([key])[key].gains)))
    assert result.metrics()["all"]["att_ref.iae"] == tt.iae(case.scenario, key, tuned=True)
    default = run_entry(sc, Entry("x", key, "x"))
    assert default.metrics()["all"]["att_ref.iae"] == tt.iae(case.scenario, key, tuned=False)


def test_the_section_and_its_sentence_follow_the_numbers(quick_report: Reproduction) -> None:
    tt = quick_report.tuned
    text = quick_report.report.read_text(encoding="utf-8")
    assert "<h2>Equal-budget tuned</h2>" in text
    b = tt.budget()
    assert b["equal"] and f"{b['budget']} trials of {b['plants']} sampled plants each" in text
    assert f"({b['simulated_steps']} simulated vehicle-steps per controller)" in text
    reading = tt.reading()
    assert f'<p class="reading">{html.escape(reading, quote=False)}</p>' in text
    winners = [min(TUNED_CONTROLLERS, key=lambda k: tt.iae(c.scenario, k, True)) for c in TABLE4_CASES]
    if len(set(winners)) == 1:
        assert f"{_NAMES[winners[0]]} has the lowest IAE_geo in all 4 Table-4 cases" in reading
    else:
        for w in set(winners):
            assert f"{_NAMES[w]} in {winners.count(w)}" in reading
    for k in TUNED_CONTROLLERS:  # the mean change of each controller, as printed
        mean = sum(tt.iae(c.scenario, k, True) / tt.iae(c.scenario, k, False) for c in TABLE4_CASES) / 4 - 1
        assert f"{100 * mean:+.1f} % ({_NAMES[k]})" in reading
