"""The experiments with an estimator in the loop, beside their truth-fed numbers, and the testbed's estimators
compared on the encoders.

* **Mission** (``paper-mission-estimated``: two BMI088-class IMUs off the CoM, a motion-capture fix, rotor
  vibration, the MEKF with the fix's acceleration) against ``paper-mission`` (the controller reads the true
  state): whole-flight RMS ‖e_p‖ [m] of each controller of :data:`ESTIMATED_KEYS` in both, and what it loses.
* **Table 4** (``paper-table4-estimated``: one BMI088-class IMU, the MEKF, no magnetometer) against
  ``paper-table4``: IAE_geo [deg s] of the same controllers.
* **Testbed estimators**: ADSC (testbed gains) on ``paper-testbed`` with each attitude estimator of
  :data:`TESTBED_ESTIMATORS` in the loop, the estimate Θ̂ (ZYX Euler) against the encoders Θ_enc: the error
  e_i = wrap(Θ̂_i − Θ_enc,i) [deg] over time, its RMS and max per axis (the paper's "estimation comparison" done
  for each estimator, not only for the one the testbed flies).

The estimated twin of a scenario is the same vehicle, disturbances and reference (the ``*-estimated`` files differ
only in ``[sensors]`` and ``[estimator]``), so the difference is what the estimate costs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadctl.angles import wrap_deg
from quadctl.experiments.common import Entry, RunBar, run_entry
from quadctl.experiments.mission import QUICK_DURATION as MISSION_QUICK
from quadctl.experiments.mission import MissionExperiment
from quadctl.experiments.reading import _name
from quadctl.experiments.table4 import QUICK_DURATION as TABLE4_QUICK
from quadctl.experiments.table4 import RunMetrics, Table4Experiment
from quadctl.experiments.testbed_exp import EstimationErrors, TestbedExperiment, estimation_errors
from quadctl.results import SimResult
from quadctl.scenarios import Scenario, load_scenario
from quadctl.sensors.encoders import encoder_reading

__all__ = [
    "ESTIMATED_KEYS",
    "ESTIMATED_SCENARIOS",
    "TESTBED_ESTIMATORS",
    "EstimatedExperiment",
    "EstimatedRow",
    "EstimatorRun",
    "run_estimated",
]

#: The controllers flown with the estimator in the loop: ADSC and the bandwidth-matched baselines.
ESTIMATED_KEYS = ("adsc", "lee", "pid", "indi", "l1-lee")
#: Truth-fed scenario → its estimated twin, per experiment.
ESTIMATED_SCENARIOS = {
    "mission": ("paper-mission", "paper-mission-estimated"),
    "table4": ("paper-table4", "paper-table4-estimated"),
}
#: The attitude estimators compared on the testbed (each flown in the loop with ADSC).
TESTBED_ESTIMATORS = ("complementary", "madgwick", "mekf")


@dataclass(frozen=True)
class EstimatedRow:
    """One controller on one experiment, truth-fed and with the estimator in the loop."""

    experiment: str  # "mission" or "table4"
    controller: str
    estimator: str
    metric: str  # what the numbers are
    truth_fed: float
    estimated: float
    status: str  # of the estimated run

    @property
    def loss(self) -> float:
        """Relative growth of the metric from the truth-fed to the estimated run (0.1 = 10 % worse)."""
        return self.estimated / self.truth_fed - 1.0


@dataclass(frozen=True)
class EstimatorRun:
    """ADSC on the testbed with one estimator: its estimate's error against the encoders over time."""

    estimator: str
    errors: EstimationErrors
    t: np.ndarray  # (N,) s
    error: np.ndarray  # (N, 3) deg  wrap(Θ̂ − Θ_enc) per axis
    status: str


@dataclass(frozen=True)
class EstimatedExperiment:
    """The estimated twins of the mission and Table 4 and the testbed's estimators (module docstring)."""

    rows: tuple[EstimatedRow, ...]
    testbed: tuple[EstimatorRun, ...]

    def merged(self, other: EstimatedExperiment) -> EstimatedExperiment:
        """These rows and runs, then ``other``'s (the twins flown by another group of runs)."""
        return EstimatedExperiment(rows=self.rows + other.rows, testbed=self.testbed + other.testbed)

    @property
    def completed(self) -> bool:
        return all(r.status == "COMPLETED" for r in self.rows) and all(r.status == "COMPLETED" for r in self.testbed)

    def table_rows(self) -> list[dict[str, Any]]:
        """``estimated_loop.csv``: one row per experiment and controller."""
        return [
            {
                "experiment": r.experiment,
                "controller": r.controller,
                "estimator": r.estimator,
                "metric": r.metric,
                "truth_fed": r.truth_fed,
                "estimated": r.estimated,
                "loss_percent": 100.0 * r.loss,
                "status": r.status,
            }
            for r in self.rows
        ]

    def estimator_rows(self) -> list[dict[str, Any]]:
        """``testbed_estimators.csv``: one row per estimator, RMS and max error per axis [deg]."""
        return [{"estimator": r.estimator, **r.errors.columns(), "status": r.status} for r in self.testbed]

    def reading(self) -> list[str]:
        """Sentences from the numbers: how much each controller loses with the estimate, and which estimator is
        closest to the encoders."""
        s = []
        for exp, what in (("mission", "mission RMS ‖e_p‖"), ("table4", "Table-4 IAE_geo (±π/3)")):
            rows = [r for r in self.rows if r.experiment == exp]
            if not rows:
                continue
            done = [r for r in rows if r.status == "COMPLETED"]
            failed = [r for r in rows if r.status != "COMPLETED"]
            head = f"With the {_ESTIMATOR_PROSE.get(rows[0].estimator, rows[0].estimator)} estimate in the loop"
            if done:
                parts = ", ".join(f"{_name(r.controller)} {_percent(100 * r.loss)}" for r in done)
                best = min(done, key=lambda r: r.estimated)
                s.append(
                    f"{head} the {what} changes by: {parts}; lowest with the estimate: {_name(best.controller)} "
                    f"({best.estimated:.3g})."
                )
            if failed:
                s.append(
                    f"{head} the {what.split(' ')[0]} run of "
                    + ", ".join(f"{_name(r.controller)} ({r.status.lower()})" for r in failed)
                    + " did not complete."
                )
        if self.testbed:
            rms = {r.estimator: r.errors.rms for r in self.testbed}
            best = min(rms, key=lambda k: max(rms[k]))
            s.append(
                "On the testbed (ADSC) the attitude estimate's RMS error against the encoders is "
                + "; ".join(f"{k} {'/'.join(f'{x:.2f}' for x in v)}°" for k, v in rms.items())
                + f" (roll/pitch/yaw): {best} has the smallest worst axis."
            )
        return s


#: How the reading names each estimator.
_ESTIMATOR_PROSE = {"mekf": "MEKF", "complementary": "complementary-filter", "madgwick": "Madgwick"}


def _percent(x: float) -> str:
    """A signed change in percent: whole numbers from 10 % on, one decimal below."""
    return f"{x:+.0f} %" if abs(x) >= 10.0 else f"{x:+.1f} %"


def _fly(sc: Scenario, entry: Entry, bar: RunBar | None, label: str) -> SimResult:
    """``entry`` on ``sc``, with the progress bar's start and done around it."""
    if bar is not None:
        bar.start(f"{label} / {entry.key}")
    result = run_entry(sc, entry)
    if bar is not None:
        bar.done()
    return result


def _twin_rows(
    experiment: str,
    entries: Sequence[Entry],
    quick_duration: float,
    quick: bool,
    seed: int,
    bar: RunBar | None,
    metric: str,
    truth_fed: Callable[[str], float],
    estimated: Callable[[SimResult], float],
) -> list[EstimatedRow]:
    """The controllers of :data:`ESTIMATED_KEYS` among ``entries`` on ``experiment``'s estimated twin, one row each:
    ``truth_fed(key)`` from the experiment that ran, ``estimated(result)`` from the twin's run."""
    sc = load_scenario(ESTIMATED_SCENARIOS[experiment][1])
    sc = sc.with_options(duration=quick_duration if quick else None, seed=seed)
    rows = []
    for e in entries:
        if e.key in ESTIMATED_KEYS:
            res = _fly(sc, e, bar, f"estimated {experiment}")
            rows.append(
                EstimatedRow(
                    experiment,
                    e.key,
                    str(sc.plant.estimator.name),
                    metric,
                    truth_fed(e.key),
                    estimated(res),
                    res.status.name,
                )
            )
    return rows


def run_estimated(
    mission: MissionExperiment | None,
    table: Table4Experiment | None,
    testbed: TestbedExperiment | None,
    seed: int = 0,
    quick: bool = False,
    bar: RunBar | None = None,
) -> EstimatedExperiment:
    """Fly the estimated twins of the experiments that ran (the controllers of :data:`ESTIMATED_KEYS` with the
    same entries, gains included) and the testbed estimators; ``quick`` shortens them as the experiments."""
    rows: list[EstimatedRow] = []
    if mission is not None:
        rows += _twin_rows(
            "mission",
            mission.entries,
            MISSION_QUICK,
            quick,
            seed,
            bar,
            "RMS ‖e_p‖ [m]",
            lambda key: float(mission.metrics[key]["total"]["pos.norm.rms"]),
            lambda res: float(res.metrics()["total"]["pos.norm.rms"]),
        )
    if table is not None:
        base = ESTIMATED_SCENARIOS["table4"][0]
        rows += _twin_rows(
            "table4",
            table.entries,
            TABLE4_QUICK,
            quick,
            seed,
            bar,
            "IAE_geo [deg s]",
            lambda key: table.runs[(base, key)].iae_geo,
            lambda res: RunMetrics.from_result(res).iae_geo,
        )
    runs: list[EstimatorRun] = []
    if testbed is not None:
        adsc = next(e for e in testbed.entries if e.key == "adsc")
        for kind in TESTBED_ESTIMATORS:
            res = _fly(testbed.scenario.with_options(estimator=kind), adsc, bar, f"testbed estimators / {kind}")
            enc = encoder_reading(np.radians(res.euler))
            err = wrap_deg(np.asarray(res.euler_hat, float) - enc)
            runs.append(
                EstimatorRun(kind, estimation_errors(res.euler_hat, enc, res.weights()), res.t, err, res.status.name)
            )
    return EstimatedExperiment(rows=tuple(rows), testbed=tuple(runs))
