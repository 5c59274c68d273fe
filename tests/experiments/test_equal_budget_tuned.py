"""The two "Equal-budget tuned" sections of the report (Table 4 and the mission): the shipped tuned gains files
(one per controller and tuning scenario, the same budget for each), the sections' numbers are those of runs with
those gains, and their sentences follow them."""

from __future__ import annotations

import csv
import dataclasses
import html
import io
import json
import math
import tomllib
from pathlib import Path

import pytest

from quadctl.errors import ConfigError
from quadctl.experiments.common import Entry, run_entry
from quadctl.experiments.mission import QUICK_DURATION as MISSION_QUICK
from quadctl.experiments.report import Reproduction, summary_text
from quadctl.experiments.table4 import QUICK_DURATION, TABLE4_CASES, share_structure
from quadctl.experiments.tuned import (
    _NAMES,
    FOLDERS,
    MISSION_TUNING_SCENARIO,
    TUNED_CONTROLLERS,
    TUNING_SCENARIO,
    load_tuned,
    noise_check_sensors,
    study_uncertainty,
    tuned_dir,
)
from quadctl.scenarios import load_scenario
from quadctl.tune import DEFAULT_UNCERTAINTY

pytestmark = pytest.mark.filterwarnings("ignore::quadctl.errors.NonPhysicalInertiaWarning")

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("scenario", [TUNING_SCENARIO, MISSION_TUNING_SCENARIO])
def test_every_controller_ships_gains_tuned_on_the_same_budget(scenario: str) -> None:
    files = load_tuned(scenario=scenario)  # checked for their controller and scenario: names, shapes, ranges
    assert list(files) == list(TUNED_CONTROLLERS) == ["adsc", "pid", "pid-euler", "lee", "indi", "l1-lee"]
    keys = ("scenario", "method", "budget", "plants", "seed", "simulated_steps", "held_out_plants")
    budgets = {tuple(f.meta[k] for k in keys) for f in files.values()}
    assert len(budgets) == 1  # equal budget, plants, seed, method, held-out set
    assert len({f.meta.get("trial_batch", 1) for f in files.values()}) == 1
    for f in files.values():  # the plant distributions the study says it used (the Table-4 files predate the key)
        assert json.loads(f.meta.get("uncertainty", json.dumps(DEFAULT_UNCERTAINTY))) == study_uncertainty(scenario)
    ((scen, method, budget, plants, _, steps, _),) = budgets
    assert scen == scenario and method == "optuna-tpe"
    assert steps == budget * plants * load_scenario(scenario).timing.n_steps
    for f in files.values():
        for key in ("cost", "default_cost", "held_out_cost", "held_out_default_cost"):
            assert math.isfinite(f.meta[key]), key
        assert f.meta["cost"] <= f.meta["default_cost"]  # trial 0 is the defaults: the best is no worse
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    folder = "experiments/tuned/" + (FOLDERS[scenario] + "/" if FOLDERS[scenario] else "")
    assert f"{folder}*.toml" in pyproject["tool"]["setuptools"]["package-data"]["quadctl"]
    names = sorted(p.name for p in tuned_dir(scenario).glob("*.toml"))
    assert names == sorted(f"{c}.toml" for c in TUNED_CONTROLLERS)


def test_gains_tuned_on_another_scenario_are_refused() -> None:
    with pytest.raises(ConfigError, match=r"adsc.toml: scenario = 'paper-table4': must be paper-mission"):
        load_tuned(["adsc"], folder=tuned_dir(TUNING_SCENARIO), scenario=MISSION_TUNING_SCENARIO)
    with pytest.raises(ConfigError, match="--scenario"):
        tuned_dir("hover")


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
    assert result.metrics()["total"]["att_ref.iae"] == tt.iae(case.scenario, key, tuned=True)
    default = run_entry(sc, Entry("x", key, "x"))
    assert default.metrics()["all"]["att_ref.iae"] == tt.iae(case.scenario, key, tuned=False)


def test_the_section_and_its_sentence_follow_the_numbers(quick_report: Reproduction) -> None:
    tt = quick_report.tuned
    text = quick_report.report.read_text(encoding="utf-8")
    assert "<h2>Equal-budget tuned: Table 4</h2>" in text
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


@pytest.mark.slow
def test_the_mission_section_reports_runs_with_the_mission_tuned_gains(quick_report: Reproduction) -> None:
    tm = quick_report.tuned_mission
    assert tm is not None and tm.completed and tm.budget()["scenario"] == MISSION_TUNING_SCENARIO
    rows = list(csv.DictReader(io.StringIO((quick_report.out / "mission_tuned.csv").read_text(encoding="utf-8"))))
    phases = quick_report.mission.phases()
    assert [(r["phase"], r["controller"]) for r in rows] == [(p, k) for p in phases for k in TUNED_CONTROLLERS]
    for r in rows:
        assert float(r["ep_rms_tuned_m"]) != float(r["ep_rms_default_m"])
    # the defaults are the reproduction's own mission runs; pid-euler, not in it, is flown with its registry gains
    for k in ("adsc", "lee", "pid"):
        assert tm.metrics(k, tuned=False) == quick_report.mission.metrics[k]
    sc = load_scenario("paper-mission").with_options(duration=MISSION_QUICK, seed=quick_report.seed)
    noisy = dataclasses.replace(sc, plant=dataclasses.replace(sc.plant, sensors=noise_check_sensors()))
    for k, tuned, scen in (("pid", True, sc), ("pid-euler", False, sc), ("adsc", True, noisy)):
        gains = dict(load_tuned([k], scenario=MISSION_TUNING_SCENARIO)[k].gains) if tuned else {}
        result = run_entry(scen, Entry("x", k, "x", gains))
        assert result.metrics()["total"]["pos.norm.rms"] == tm.rms(k, tuned, noisy=scen is noisy)
    for k in TUNED_CONTROLLERS:  # the noise reaches every run of the noisy check
        for tuned in (False, True):
            assert tm.rms(k, tuned, noisy=True) != tm.rms(k, tuned)


def test_the_mission_section_and_its_sentence_follow_the_numbers(quick_report: Reproduction) -> None:
    tm = quick_report.tuned_mission
    text = quick_report.report.read_text(encoding="utf-8")
    assert "<h2>Equal-budget tuned: mission</h2>" in text and "tuned/mission/*.toml" in text
    assert "pid-euler, not in the mission table, is flown" in text
    reading = tm.reading()
    assert f'<p class="reading">{html.escape(reading, quote=False)}</p>' in text
    order = sorted(TUNED_CONTROLLERS, key=lambda k: tm.rms(k, True))
    w, r = order[:2]
    margin = 100 * (1 - tm.rms(w, True) / tm.rms(r, True))  # "x % below" the runner-up: relative to its error
    assert 0.0 <= margin < 100.0
    assert f"{_NAMES[w]} has the lowest RMS ‖e_p‖ over the mission, {tm.rms(w, True):.3f} m, {margin:.1f} %" in reading
    for k in TUNED_CONTROLLERS:
        assert f"{100 * (tm.rms(k, True) / tm.rms(k, False) - 1):+.1f} % ({_NAMES[k]})" in reading
    noisy = min(TUNED_CONTROLLERS, key=lambda k: tm.rms(k, True, noisy=True))
    assert f"after tuning is {_NAMES[noisy]}'s, {tm.rms(noisy, True, noisy=True):.3f} m" in reading
    assert "<b>Noisy check:</b>" in text
    summary = summary_text(quick_report)
    assert "Mission, equal-budget tuned" in summary and f"{tm.rms(w, False):.3f} / {tm.rms(w, True):.3f}" in summary


@pytest.mark.slow
def test_gains_files_are_the_default_gains_of_the_noisy_check_too(quick_report: Reproduction, tmp_path: Path) -> None:
    """With ``--gains`` for a controller, its "default" on the noisy check flies that file, as on the mission.
    Only the PID and Lee (the control: no file) are flown again, with their shipped tuned files: 6 runs, not 19."""
    from quadctl.controllers.gains_file import read_gains, write_gains
    from quadctl.experiments.tuned import run_tuned_mission

    path = write_gains(tmp_path / "pid.toml", "pid", {"K_att": [6.0, 6.0, 3.0]})
    gains = {"pid": read_gains(path, "pid")}
    files = load_tuned(["pid", "lee"], scenario=MISSION_TUNING_SCENARIO)
    tm = run_tuned_mission(quick_report.mission, quick_report.seed, quick=True, files=files, gains=gains)
    sc = load_scenario("paper-mission").with_options(duration=MISSION_QUICK, seed=quick_report.seed)
    noisy = dataclasses.replace(sc, plant=dataclasses.replace(sc.plant, sensors=noise_check_sensors()))
    flown = run_entry(noisy, Entry("x", "pid", "x", dict(gains["pid"].gains)))
    assert flown.metrics()["total"]["pos.norm.rms"] == tm.rms("pid", False, noisy=True)
    assert tm.rms("pid", False, noisy=True) != quick_report.tuned_mission.rms("pid", False, noisy=True)
    assert tm.rms("lee", False, noisy=True) == quick_report.tuned_mission.rms("lee", False, noisy=True)


def test_a_run_that_did_not_complete_is_named_in_the_reading(quick_report: Reproduction) -> None:
    """A default-gain run of the noisy check that crashed (INDI's does on the full mission) is named, and its RMS
    is marked as over the flight until the crash."""
    tm = quick_report.tuned_mission
    tr = tm.noisy.traces["indi"]
    crashed = dataclasses.replace(
        tm.noisy, traces={**tm.noisy.traces, "indi": dataclasses.replace(tr, status="CRASHED")}
    )
    bad = dataclasses.replace(tm, noisy=crashed)
    reading = bad.reading()
    when = f"crashed at t = {tr.t[-1]:.1f} s"
    assert f"Not completed with the default gains: INDI ({when}, with noise)." in reading
    assert f"{tm.rms('indi', False, noisy=True):.3f} m (until it {when}) (INDI)" in reading
    assert not bad.completed and "until it" not in tm.reading()
