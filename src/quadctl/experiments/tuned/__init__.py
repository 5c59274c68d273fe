"""Equal-budget tuned gains of the Table-4 and mission controllers, shipped as package data, and the script that
makes them.

Every controller of the comparison (:data:`TUNED_CONTROLLERS`: ``adsc``, ``pid``, ``pid-euler``, ``lee``, ``indi``,
``l1-lee``) is tuned
by :func:`quadctl.tune.tune` with the same settings: one tuning scenario (:data:`TUNING_SCENARIO` for Table 4,
:data:`MISSION_TUNING_SCENARIO` for the mission), Optuna TPE, the same ``budget`` of trials on the same
:data:`PLANTS` sampled plants (so the same number of simulated vehicle-steps) and the same seed. Each result is
scored on :data:`HELD_OUT` further plants of the same distributions (samples ``PLANTS …``), and written to
``<controller>.toml`` in the scenario's folder (:data:`FOLDERS`: this one for Table 4, ``mission/`` for the
mission) with the budget and the held-out costs in its metadata. :func:`run_tuned_table4` flies the Table-4 files
on the four Table-4 cases beside the same controllers with their Table-4 gains (:class:`TunedTable4`), and
:func:`run_tuned_mission` the mission files on the mission beside the default gains (:class:`TunedMission`); they
are the two "Equal-budget tuned" sections of the reproduction report (:mod:`quadctl.experiments.report`).

Regenerate (the shipped files: ``--budget 600``, about 31 min for Table 4 and 30 min for the mission, whose 62 s
trials are flown 16 at a time as one batch, on a shared 2-core machine); ``--rescore`` only scores the existing
files again::

    python -m quadctl.experiments.tuned --budget 600
    python -m quadctl.experiments.tuned --budget 600 --scenario paper-mission
"""

from __future__ import annotations

import json
import math
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from quadctl.controllers.gains_file import GainsFile, read_gains, write_gains
from quadctl.errors import ConfigError
from quadctl.experiments.common import Entry, RunBar, Trace, apply_gains
from quadctl.experiments.mission import MissionExperiment, run_mission
from quadctl.experiments.table4 import Table4Experiment, run_table4

__all__ = [
    "FOLDERS",
    "HELD_OUT",
    "HELD_OUT_TERMS",
    "METHOD",
    "MISSION_METRIC",
    "MISSION_SENSOR_NOISE",
    "MISSION_TUNING_SCENARIO",
    "NOISE_CHECK",
    "PLANTS",
    "SAMPLER",
    "SEED",
    "TRADE_RISE",
    "TRIAL_BATCH",
    "TUNED_CONTROLLERS",
    "TUNED_SUFFIX",
    "TUNING_SCENARIO",
    "TunedMission",
    "TunedTable4",
    "held_out_terms",
    "load_tuned",
    "mission_runs",
    "noise_check_sensors",
    "regenerate",
    "rescore",
    "run_tuned_mission",
    "run_tuned_table4",
    "score",
    "study_uncertainty",
    "tuned_dir",
    "tuned_entries",
    "tuning_budget",
]

#: The controllers that get the equal budget (ADSC and the five matched baselines).
TUNED_CONTROLLERS = ("adsc", "pid", "pid-euler", "lee", "indi", "l1-lee")
#: The scenario every controller is tuned on for the Table-4 comparison (files in this folder).
TUNING_SCENARIO = "paper-table4"
#: The scenario of the mission comparison's tuning (files in the sub-folder ``mission/``).
MISSION_TUNING_SCENARIO = "paper-mission"
#: The sub-folder of the gains files tuned on each scenario.
FOLDERS = {TUNING_SCENARIO: "", MISSION_TUNING_SCENARIO: "mission"}
#: Sensor noise of the mission study's tuning and held-out plants, per sample uniform from zero to the levels of
#: the fault matrix's "sensor noise" row (as in the shipped robustness campaign, campaign/examples/): without it
#: high gain costs nothing in the tuning cost, and gains tuned on noise-free plants pushed to the edge of the box
#: and flew the mission with that noise at 1.2 m RMS error (ADSC; 0.06 m with its default gains).
MISSION_SENSOR_NOISE: dict[str, Any] = {
    "sigma_p": {"dist": "uniform", "low": 0.0, "high": 0.02},
    "sigma_v": {"dist": "uniform", "low": 0.0, "high": 0.05},
    "sigma_R_deg": {"dist": "uniform", "low": 0.0, "high": 0.5},
    "sigma_gyro": {"dist": "uniform", "low": 0.0, "high": 0.02},
}


def study_uncertainty(scenario: str) -> dict[str, Any]:
    """The plant distributions of the tuning and held-out plants of ``scenario``'s study (campaign syntax):
    :data:`quadctl.tune.DEFAULT_UNCERTAINTY`, with :data:`MISSION_SENSOR_NOISE` for the mission."""
    from quadctl.tune import DEFAULT_UNCERTAINTY

    extra = MISSION_SENSOR_NOISE if _check_scenario(scenario) == MISSION_TUNING_SCENARIO else {}
    return {**DEFAULT_UNCERTAINTY, **extra}


#: Optuna trials flown together per scenario (:meth:`quadctl.tune.TuneProblem.costs`): one at a time for the short
#: Table-4 runs (how the shipped files were made), 16 × 8 plants = 128 vehicles per batch for the 62 s mission.
TRIAL_BATCH = {TUNING_SCENARIO: 1, MISSION_TUNING_SCENARIO: 16}
#: Tuning method and Optuna sampler.
METHOD = "optuna"
SAMPLER = "tpe"
#: Sampled plants of the tuning cost (the same K plants for every controller).
PLANTS = 8
#: Held-out plants (samples PLANTS … PLANTS + HELD_OUT − 1) that score the result.
HELD_OUT = 16
#: Plant-sampling and sampler seed.
SEED = 0
#: Label suffix of a tuned controller in the report's tables (``adsc-tuned``).
TUNED_SUFFIX = "-tuned"
#: Relative rise of the held-out attitude-error term above which the reading says tuning traded attitude error
#: for fewer saturated periods.
TRADE_RISE = 0.01
#: How the sentences of :meth:`TunedTable4.reading` name each controller.
_NAMES = {
    "adsc": "ADSC",
    "pid": "the quaternion PID",
    "pid-euler": "the Euler PID",
    "lee": "Lee",
    "indi": "INDI",
    "l1-lee": "L1-Lee",
}


def _count(n: int) -> str:
    """A small count in words (the controllers compared)."""
    return ("two", "three", "four", "five", "six", "seven", "eight")[n - 2] if 2 <= n <= 8 else str(n)


def _check_scenario(scenario: str) -> str:
    if scenario not in FOLDERS:
        raise ConfigError("--scenario", scenario, f"must be one of {', '.join(FOLDERS)}")
    return scenario


def tuned_dir(scenario: str = TUNING_SCENARIO) -> Path:
    """The folder of the shipped gains files tuned on ``scenario`` (:data:`FOLDERS`)."""
    return Path(str(resources.files(__name__))) / FOLDERS[_check_scenario(scenario)]


def load_tuned(
    controllers: Sequence[str] = TUNED_CONTROLLERS,
    folder: str | Path | None = None,
    scenario: str = TUNING_SCENARIO,
) -> dict[str, GainsFile]:
    """The tuned gains files of ``controllers`` (from ``folder``, default the shipped ones of ``scenario``),
    checked: each file must say it is for its controller (``controller = NAME``), hold valid gains for it and
    have been tuned on ``scenario``."""
    base = Path(folder) if folder is not None else tuned_dir(scenario)
    files = {c: read_gains(base / f"{c}.toml", c) for c in controllers}
    for f in files.values():
        if f.meta.get("scenario") != scenario:
            raise ConfigError(f"{f.path}: scenario", f.meta.get("scenario"), f"must be {scenario} (the study read)")
    return files


#: The terms of the tuning cost recorded for the defaults and the tuned gains on the held-out plants: the cost,
#: ∫|θ_att| dt [rad s], the effort ∫ mean((Ω − Ω_h)/Ω_h)² dt [s] and the fraction of saturated periods.
HELD_OUT_TERMS = ("cost", "iae_att", "effort", "sat_fraction")


def held_out_terms(
    controller: str,
    gains: Mapping[str, Any] | None = None,
    *,
    plants: int = PLANTS,
    held_out: int = HELD_OUT,
    seed: int = SEED,
    scenario: str = TUNING_SCENARIO,
) -> dict[str, float]:
    """The tuning-cost terms (:func:`quadctl.tune.rollout_cost`, means) of ``controller`` with ``gains`` (None: its
    defaults) on the held-out plants: samples ``plants … plants + held_out − 1`` of the tuning distributions."""
    import numpy as np

    from quadctl.tune import TuneProblem

    problem = TuneProblem.make(
        controller,
        scenario,
        plants=held_out,
        seed=seed,
        first_sample=plants,
        overrides=dict(gains or {}),
        uncertainty=study_uncertainty(scenario),
    )
    return problem.terms(np.zeros(len(problem.space)))


def score(path: str | Path, controller: str, held_out: int = HELD_OUT) -> dict[str, Any]:
    """Score the gains file ``path`` (tuned on its ``plants`` plants with its ``seed``) and the defaults on
    ``held_out`` further plants, and write the result into the file's metadata (``held_out_*`` keys)."""
    gf = read_gains(path, controller)
    gains, meta = gf.gains, dict(gf.meta)
    plants, seed = int(meta.get("plants", PLANTS)), int(meta.get("seed", SEED))
    at = dict(plants=plants, held_out=held_out, seed=seed, scenario=str(meta.get("scenario", TUNING_SCENARIO)))
    default = held_out_terms(controller, None, **at)
    tuned = held_out_terms(controller, gains, **at)
    meta = {k: v for k, v in meta.items() if not k.startswith("held_out_")}
    meta.update(held_out_plants=held_out, held_out_first_sample=plants)
    for k in HELD_OUT_TERMS:
        meta[f"held_out_default_{k}"] = default[k]
        meta[f"held_out_{k}"] = tuned[k]
    meta["held_out_improvement"] = (default["cost"] - tuned["cost"]) / default["cost"]
    write_gains(path, controller, gains, meta)
    return {"controller": controller, **meta}


def regenerate(
    budget: int,
    controllers: Sequence[str] = TUNED_CONTROLLERS,
    out: str | Path | None = None,
    *,
    plants: int = PLANTS,
    held_out: int = HELD_OUT,
    seed: int = SEED,
    storage: str | Path | None = None,
    scheduler: str | None = "serial",
    workers: int | None = None,
    log: Callable[[str], None] = print,
    scenario: str = TUNING_SCENARIO,
    trial_batch: int | None = None,
) -> dict[str, dict[str, Any]]:
    """Tune every controller on ``scenario`` with the same ``budget`` of Optuna trials, write
    ``out/<controller>.toml`` and :func:`score` it on the held-out plants.

    ``storage``: folder of the Optuna SQLite studies (default a temporary one; give one to resume an interrupted
    run). ``trial_batch``: trials flown together (default :data:`TRIAL_BATCH` of the scenario). Returns, per
    controller, the metadata written (costs, simulated steps) and the wall time.
    """
    import quadctl
    from quadctl.tune import RANGE_FACTOR, tune

    dest = Path(out) if out is not None else tuned_dir(scenario)
    batch = TRIAL_BATCH[_check_scenario(scenario)] if trial_batch is None else trial_batch
    flags = ("" if scenario == TUNING_SCENARIO else f" --scenario {scenario}") + (
        "" if batch == TRIAL_BATCH[scenario] else f" --trial-batch {batch}"
    )
    summary: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        studies = Path(storage) if storage is not None else Path(tmp)
        studies.mkdir(parents=True, exist_ok=True)
        for c in controllers:
            t0 = time.perf_counter()
            path = dest / f"{c}.toml"
            log(
                f"tuning {c}: {METHOD}-{SAMPLER}, budget {budget}, {plants} plants of {scenario}, seed {seed}, "
                f"{batch} trials per batch"
            )
            result = tune(
                c,
                scenario,
                budget,
                METHOD,
                path,
                sampler=SAMPLER,
                plants=plants,
                seed=seed,
                storage=studies / f"{c}.db",
                scheduler=scheduler,
                workers=workers,
                trial_batch=batch,
                uncertainty=study_uncertainty(scenario),
            )
            gf = read_gains(path, c)
            meta = dict(gf.meta)
            meta.update(
                sampler=SAMPLER,
                range_factor=RANGE_FACTOR,
                steps_per_evaluation=result.extra["steps_per_evaluation"],
                uncertainty=json.dumps(study_uncertainty(scenario), sort_keys=True),
                quadctl=quadctl.__version__,
                regenerate=f"python -m quadctl.experiments.tuned --budget {budget}{flags}",
            )
            write_gains(path, c, gf.gains, meta)
            meta = score(path, c, held_out)
            summary[c] = {**meta, "wall_s": time.perf_counter() - t0}
            log(_scored(c, meta) + f", {summary[c]['wall_s']:.0f} s -> {path}")
    return summary


def rescore(
    controllers: Sequence[str] = TUNED_CONTROLLERS,
    folder: str | Path | None = None,
    held_out: int = HELD_OUT,
    log: Callable[[str], None] = print,
    scenario: str = TUNING_SCENARIO,
) -> dict[str, dict[str, Any]]:
    """:func:`score` the existing files again (no tuning): after a change of the simulator or of the held-out set."""
    base = Path(folder) if folder is not None else tuned_dir(scenario)
    out = {}
    for c in controllers:
        out[c] = score(base / f"{c}.toml", c, held_out)
        log(_scored(c, out[c]))
    return out


def _scored(c: str, m: Mapping[str, Any]) -> str:
    return (
        f"  {c}: training cost {m['default_cost']:.5g} -> {m['cost']:.5g}, held-out {m['held_out_default_cost']:.5g}"
        f" -> {m['held_out_cost']:.5g} ({100 * m['held_out_improvement']:.1f} %), saturated "
        f"{100 * m['held_out_default_sat_fraction']:.1f} -> {100 * m['held_out_sat_fraction']:.1f} %, "
        f"{m.get('simulated_steps')} simulated steps"
    )


# ------------------------------------------------------------------------------------------------------------
# The Table-4 comparison
# ------------------------------------------------------------------------------------------------------------


def tuned_entries(files: Mapping[str, GainsFile]) -> tuple[Entry, ...]:
    """One Table-4 entry per gains file: label ``CONTROLLER-tuned``, the file's gains as overrides."""
    return tuple(Entry(f"{c}{TUNED_SUFFIX}", c, "tuned (equal budget)", dict(f.gains)) for c, f in files.items())


def _name(c: str) -> str:
    return _NAMES.get(c, c)


def _span(vals: Sequence[float], fmt: str = "{:.1f}") -> str:
    lo, hi = fmt.format(min(vals)), fmt.format(max(vals))
    return lo if lo == hi else f"{lo}–{hi}"


def tuning_budget(files: Mapping[str, GainsFile]) -> dict[str, Any]:
    """The tuning budget as the files record it; ``equal`` says whether every file has the same one."""
    keys = ("scenario", "method", "budget", "plants", "seed", "simulated_steps")
    seen = {k: sorted({str(f.meta.get(k)) for f in files.values()}) for k in keys}
    first = next(iter(files.values())).meta
    return {**{k: first.get(k) for k in keys}, "equal": all(len(v) == 1 for v in seen.values())}


def _budget_phrase(b: Mapping[str, Any]) -> str:
    """ "With an equal tuning budget (…)" from :func:`tuning_budget`."""
    steps = b["simulated_steps"]
    if not b["equal"]:
        return "With tuning budgets that differ between the files (see the table below)"
    return (
        f"With an equal tuning budget ({b['budget']} {b['method']} trials, "
        + (f"{float(steps) / 1e6:.1f} M simulated vehicle-steps " if steps is not None else "")
        + f"per controller on {b['plants']} sampled plants of {b['scenario']})"
    )


def _held_out_best(files: Mapping[str, GainsFile]) -> list[str]:
    """The sentence naming who is lowest on the tuner's own objective, the cost on the held-out plants."""
    ctrls, held = list(files), {k: f.meta for k, f in files.items()}
    if len(ctrls) < 2 or not all("held_out_cost" in m for m in held.values()):
        return []
    best = min(ctrls, key=lambda k: float(held[k]["held_out_cost"]))
    return [
        f"On the tuner's own objective, the tuning cost on {held[best].get('held_out_plants')} held-out "
        f"plants, the lowest after tuning is {_name(best)}'s ({float(held[best]['held_out_cost']):.4f}, against "
        + ", ".join(f"{float(held[k]['held_out_cost']):.4f} for {_name(k)}" for k in ctrls if k != best)
        + ")."
    ]


def _not_lowered(files: Mapping[str, GainsFile]) -> list[str]:
    """The sentence naming the controllers whose held-out tuning cost tuning did not lower (none: no sentence)."""
    worse = [k for k, f in files.items() if not float(f.meta.get("held_out_improvement", 0.0)) > 0.0]
    return ["Tuning did not lower the held-out tuning cost of " + " or ".join(map(_name, worse)) + "."] if worse else []


@dataclass(frozen=True)
class _EqualBudget:
    """What both comparisons share: the tuned gains ``files`` by controller."""

    files: dict[str, GainsFile]

    @property
    def controllers(self) -> list[str]:
        return list(self.files)

    def budget(self) -> dict[str, Any]:
        """The tuning budget as the files record it (:func:`tuning_budget`)."""
        return tuning_budget(self.files)


@dataclass(frozen=True)
class TunedTable4(_EqualBudget):
    """Table 4 flown by the equal-budget tuned controllers (``tuned``, entries ``CONTROLLER-tuned``) beside the
    same controllers with their Table-4 gains (``base``, the reproduction's Table 4); ``files`` by controller."""

    tuned: Table4Experiment
    base: Table4Experiment

    @property
    def completed(self) -> bool:
        return self.tuned.completed

    def iae(self, scenario: str, controller: str, tuned: bool) -> float:
        """IAE_geo [deg s] of ``controller`` on ``scenario``, tuned or with its Table-4 gains."""
        if tuned:
            return self.tuned.runs[(scenario, f"{controller}{TUNED_SUFFIX}")].iae_geo
        return self.base.runs[(scenario, controller)].iae_geo

    def rows(self) -> list[dict[str, Any]]:
        """One row per case and controller: IAE_geo and IAE_eul [deg s] with the Table-4 gains and tuned, the
        change of IAE_geo [%], the tuned run's status and the file's held-out costs."""
        rows = []
        for c in self.base.cases:
            for k in self.controllers:
                b, t = self.base.runs[(c.scenario, k)], self.tuned.runs[(c.scenario, f"{k}{TUNED_SUFFIX}")]
                meta = self.files[k].meta
                rows.append(
                    {
                        "scenario": c.scenario,
                        "case": c.label,
                        "controller": k,
                        "IAE_geo_table4_gains": b.iae_geo,
                        "IAE_geo_tuned": t.iae_geo,
                        "IAE_geo_change_pct": 100.0 * (t.iae_geo / b.iae_geo - 1.0),
                        "IAE_eul_table4_gains": b.iae_eul,
                        "IAE_eul_tuned": t.iae_eul,
                        "status_tuned": t.status,
                        "held_out_default_cost": float(meta.get("held_out_default_cost", math.nan)),
                        "held_out_tuned_cost": float(meta.get("held_out_cost", math.nan)),
                    }
                )
        return rows

    def reading(self) -> str:
        """Sentences generated from the numbers: who wins after equal tuning and by how much, what tuning changed,
        and what the budget was."""
        cases, ctrls = self.base.cases, self.controllers
        b = self.budget()
        head = _budget_phrase(b)

        def ranked(c: Any, tuned: bool) -> list[str]:
            return sorted(ctrls, key=lambda k: self.iae(c.scenario, k, tuned))

        order = {c.scenario: ranked(c, True) for c in cases}
        margin = (
            {
                c.scenario: 100.0
                * (
                    1.0
                    - self.iae(c.scenario, order[c.scenario][0], True)
                    / self.iae(c.scenario, order[c.scenario][1], True)
                )
                for c in cases
            }
            if len(ctrls) > 1
            else {}
        )
        s: list[str] = []
        wins = {k: [c for c in cases if order[c.scenario][0] == k] for k in ctrls}
        if len(ctrls) > 1:
            (w, won), *_ = sorted(wins.items(), key=lambda kv: -len(kv[1]))
            if len(won) == len(cases):
                runners = sorted({order[c.scenario][1] for c in cases}, key=ctrls.index)
                s.append(
                    f"{head}, {_name(w)} has the lowest IAE_geo in all {len(cases)} Table-4 cases, "
                    f"{_span([margin[c.scenario] for c in cases])} % below the next best "
                    f"({' / '.join(_name(r) for r in runners)})."
                )
            else:
                per = "; ".join(
                    f"{c.label}: {_name(order[c.scenario][0])}, {margin[c.scenario]:.1f} % below "
                    f"{_name(order[c.scenario][1])}"
                    for c in cases
                )
                counts = ", ".join(f"{_name(k)} in {len(v)}" for k, v in wins.items() if v)
                s.append(f"{head}, the lowest IAE_geo goes to {counts} of the {len(cases)} cases ({per}).")
            before = {k: sum(ranked(c, False)[0] == k for c in cases) for k in ctrls}
            s.append(
                f"With the Table-4 gains the lowest of these {_count(len(ctrls))} was "
                + ", ".join(f"{_name(k)} in {n}" for k, n in before.items() if n)
                + f" of the {len(cases)} cases."
            )
        change = {
            k: 100.0
            * (sum(self.iae(c.scenario, k, True) / self.iae(c.scenario, k, False) for c in cases) / len(cases) - 1)
            for k in ctrls
        }
        s.append(
            "Tuning changed IAE_geo by "
            + ", ".join(f"{change[k]:+.1f} % ({_name(k)})" for k in ctrls)
            + " on average over the cases."
        )
        held = {k: self.files[k].meta for k in ctrls}
        s += _held_out_best(self.files)
        keys = [f"held_out_{d}{t}" for d in ("", "default_") for t in ("sat_fraction", "iae_att")]
        traded = [
            k
            for k in ctrls
            if change[k] > 0
            and all(x in held[k] for x in keys)
            and float(held[k]["held_out_sat_fraction"]) < float(held[k]["held_out_default_sat_fraction"])
            and float(held[k]["held_out_iae_att"]) > (1 + TRADE_RISE) * float(held[k]["held_out_default_iae_att"])
        ]
        if traded:
            s.append(
                "The tuning cost is not IAE_geo: it also charges saturated periods and effort, and for "
                + " and ".join(_name(k) for k in traded)
                + " the tuner lowered it by saturating less ("
                + "; ".join(
                    f"{_name(k)}: {100 * float(held[k]['held_out_default_sat_fraction']):.1f} → "
                    f"{100 * float(held[k]['held_out_sat_fraction']):.1f} % of periods, ∫|θ_att| dt "
                    f"{float(held[k]['held_out_default_iae_att']):.2f} → {float(held[k]['held_out_iae_att']):.2f} rad s"
                    for k in traded
                )
                + " on the held-out plants) at the price of a larger attitude error there, in line with "
                + ("its" if len(traded) == 1 else "their")
                + " higher IAE_geo here."
            )
        if "adsc" in ctrls and len(ctrls) > 1:
            others = [k for k in ctrls if k != "adsc"]

            def ratio(c: Any, tuned: bool) -> float:
                return min(self.iae(c.scenario, k, tuned) for k in others) / self.iae(c.scenario, "adsc", tuned)

            s.append(
                f"The best baseline's IAE_geo over ADSC's is {_span([ratio(c, True) for c in cases], '{:.2f}')} "
                f"after tuning, against {_span([ratio(c, False) for c in cases], '{:.2f}')} with the Table-4 gains."
            )
        s += _not_lowered(self.files)
        s.append(
            f"The tuning cost (tracking, effort and saturation, averaged over sampled plants) was measured on "
            f"{b['scenario']} only, so the ±2π/3 and disturbed cases show how the tuned gains carry over."
        )
        return " ".join(s)


def run_tuned_table4(
    base: Table4Experiment,
    seed: int = 0,
    quick: bool = False,
    bar: RunBar | None = None,
    files: Mapping[str, GainsFile] | None = None,
) -> TunedTable4:
    """Fly the cases of ``base`` with the tuned gains (default: the shipped files of :data:`TUNED_CONTROLLERS`)."""
    files = dict(files) if files is not None else load_tuned()
    tuned = run_table4(seed, quick, bar, entries=tuned_entries(files), cases=base.cases)
    return TunedTable4(files=files, tuned=tuned, base=base)


# ------------------------------------------------------------------------------------------------------------
# The mission comparison
# ------------------------------------------------------------------------------------------------------------

#: The mission's error measure the comparison ranks by: RMS of ‖e_p‖ = ‖p − p_d‖ over the whole flight.
MISSION_METRIC = "pos.norm.rms"


#: Sensor noise of the mission's noisy check: the top of :data:`MISSION_SENSOR_NOISE` (the fault matrix's "sensor
#: noise" row): σ_p [m], σ_v [m/s], σ_R [deg], σ_gyro [rad/s].
NOISE_CHECK = {k: float(v["high"]) for k, v in MISSION_SENSOR_NOISE.items()}


def noise_check_sensors() -> Any:
    """:class:`quadctl.sensors.Sensors` with the :data:`NOISE_CHECK` levels."""
    from quadctl.sensors import Sensors

    n = NOISE_CHECK
    return Sensors.make(
        sigma_p=n["sigma_p"], sigma_v=n["sigma_v"], sigma_R=math.radians(n["sigma_R_deg"]), sigma_gyro=n["sigma_gyro"]
    )


@dataclass(frozen=True)
class TunedMission(_EqualBudget):
    """The mission flown by the equal-budget mission-tuned controllers (``tuned``: entries ``CONTROLLER-tuned``,
    and ``CONTROLLER`` with its registry gains where ``base`` does not fly it) beside ``base``, the reproduction's
    mission; ``noisy``: both gains of every controller on the same mission with the :data:`NOISE_CHECK` sensor
    noise; ``files`` by controller."""

    tuned: MissionExperiment
    base: MissionExperiment
    noisy: MissionExperiment

    @property
    def completed(self) -> bool:
        return self.tuned.completed and self.noisy.completed

    def metrics(self, controller: str, tuned: bool, noisy: bool = False) -> dict[str, dict[str, float]]:
        """Per-phase metrics (:meth:`SimResult.metrics`) of ``controller``, tuned or with its default gains, on the
        mission or (``noisy``) on the noisy check."""
        key = f"{controller}{TUNED_SUFFIX}" if tuned else controller
        if noisy:
            return self.noisy.metrics[key]
        if tuned:
            return self.tuned.metrics[key]
        return self.base.metrics.get(controller) or self.tuned.metrics[controller]

    def _trace(self, controller: str, tuned: bool, noisy: bool = False) -> Trace:
        """The run of ``controller``, tuned or with its default gains, on the mission or on the noisy check (a
        default not in the base mission, pid-euler, was flown beside the tuned runs)."""
        key = f"{controller}{TUNED_SUFFIX}" if tuned else controller
        if noisy:
            return self.noisy.traces[key]
        traces = self.tuned.traces if tuned or controller not in self.base.traces else self.base.traces
        return traces[key]

    def status(self, controller: str, tuned: bool, noisy: bool = False) -> str:
        return self._trace(controller, tuned, noisy).status

    def _ended(self, controller: str, tuned: bool, noisy: bool) -> str:
        """How a run that did not complete ended, e.g. ``"crashed at t = 12.3 s"`` (its status, lower case)."""
        tr = self._trace(controller, tuned, noisy)
        return f"{tr.status.lower()} at t = {tr.t[-1]:.1f} s" if tr.t.size else tr.status.lower()

    def _until(self, controller: str, tuned: bool) -> str:
        """`` (until it crashed at t = …)`` after a noisy-check RMS whose run did not complete, else empty: that RMS
        is over the flight up to the end of the run."""
        if self.status(controller, tuned, noisy=True) == "COMPLETED":
            return ""
        return f" (until it {self._ended(controller, tuned, noisy=True)})"

    def rms(self, controller: str, tuned: bool, phase: str = "total", noisy: bool = False) -> float:
        """RMS ‖e_p‖ [m] over ``phase`` (default the whole flight), on the mission or on the noisy check."""
        return self.metrics(controller, tuned, noisy)[phase][MISSION_METRIC]

    def rows(self) -> list[dict[str, Any]]:
        """One row per phase and controller: RMS and max ‖e_p‖ [m] with the default gains and tuned, the change of
        the RMS [%], the tuned run's status and the file's held-out costs."""
        rows = []
        for phase in self.base.phases():
            for k in self.controllers:
                d, t = self.metrics(k, False).get(phase), self.metrics(k, True).get(phase)
                if d is None or t is None:
                    continue
                meta = self.files[k].meta
                rows.append(
                    {
                        "phase": phase,
                        "controller": k,
                        "ep_rms_default_m": d[MISSION_METRIC],
                        "ep_rms_tuned_m": t[MISSION_METRIC],
                        "ep_rms_change_pct": 100.0 * (t[MISSION_METRIC] / d[MISSION_METRIC] - 1.0),
                        "ep_max_default_m": d["pos.norm.max"],
                        "ep_max_tuned_m": t["pos.norm.max"],
                        "status_tuned": self.status(k, True),
                        "noisy_ep_rms_default_m": self.rms(k, False, phase, noisy=True),
                        "noisy_ep_rms_tuned_m": self.rms(k, True, phase, noisy=True),
                        "noisy_status_tuned": self.status(k, True, noisy=True),
                        "noisy_status_default": self.status(k, False, noisy=True),
                        "held_out_default_cost": float(meta.get("held_out_default_cost", math.nan)),
                        "held_out_tuned_cost": float(meta.get("held_out_cost", math.nan)),
                    }
                )
        return rows

    def reading(self) -> str:
        """Sentences generated from the numbers: who tracks the mission best after equal tuning and by how much,
        what tuning changed, the tuner's own held-out objective, and what the budget was."""
        ctrls, b = self.controllers, self.budget()
        s: list[str] = []
        tuned = sorted(ctrls, key=lambda k: self.rms(k, True))
        default = sorted(ctrls, key=lambda k: self.rms(k, False))
        if len(ctrls) > 1:
            w, r = tuned[0], tuned[1]
            s.append(
                f"{_budget_phrase(b)}, {_name(w)} has the lowest RMS ‖e_p‖ over the mission, "
                f"{self.rms(w, True):.3f} m, {100 * (1 - self.rms(w, True) / self.rms(r, True)):.1f} % below "
                f"{_name(r)} ({self.rms(r, True):.3f} m)."
            )
            s.append(
                f"With the default gains the lowest of these {_count(len(ctrls))} was {_name(default[0])}'s, "
                f"{self.rms(default[0], False):.3f} m."
            )
        s.append(
            "Tuning changed the mission's RMS ‖e_p‖ by "
            + ", ".join(f"{100 * (self.rms(k, True) / self.rms(k, False) - 1):+.1f} % ({_name(k)})" for k in ctrls)
            + "."
        )
        for t, gains in ((True, "tuned"), (False, "default")):
            failed = [
                f"{_name(k)} ({self._ended(k, t, n)}{', with noise' if n else ''})"
                for n in (False, True)
                for k in ctrls
                if self.status(k, t, n) != "COMPLETED"
            ]
            if failed:
                s.append(f"Not completed with the {gains} gains: " + ", ".join(failed) + ".")
        n = NOISE_CHECK
        noisy = sorted(ctrls, key=lambda k: self.rms(k, True, noisy=True))
        s.append(
            f"With sensor noise (σ_p = {100 * n['sigma_p']:g} cm, σ_v = {100 * n['sigma_v']:g} cm/s, "
            f"σ_R = {n['sigma_R_deg']:g}°, σ_gyro = {n['sigma_gyro']:g} rad/s, the top of the tuning plants' noise) "
            f"the lowest RMS ‖e_p‖ after tuning is {_name(noisy[0])}'s, {self.rms(noisy[0], True, noisy=True):.3f} m; "
            "tuned against default gains there: "
            + ", ".join(
                f"{self.rms(k, True, noisy=True):.3f}{self._until(k, True)} against "
                f"{self.rms(k, False, noisy=True):.3f} m{self._until(k, False)} ({_name(k)})"
                for k in ctrls
            )
            + "."
        )
        s += _held_out_best(self.files) + _not_lowered(self.files)
        s.append(
            f"The tuning plants are samples of the tuner's plant distributions around {b['scenario']}; the mission "
            "above is the scenario's own uncertain plant, one plant none of the tuned gains saw."
        )
        return " ".join(s)


def run_tuned_mission(
    base: MissionExperiment,
    seed: int = 0,
    quick: bool = False,
    bar: RunBar | None = None,
    files: Mapping[str, GainsFile] | None = None,
    gains: Mapping[str, GainsFile] | None = None,
) -> TunedMission:
    """Fly the mission with the mission-tuned gains (default: the shipped files of :data:`TUNED_CONTROLLERS`),
    and with the default gains for each of those controllers ``base`` does not fly and on the noisy check.

    ``gains``: the ``--gains`` files ``base`` was flown with; they are the default gains of their controllers here
    too (:func:`apply_gains`), so that "default" means the same on the mission and on the noisy check."""
    files = dict(files) if files is not None else load_tuned(scenario=MISSION_TUNING_SCENARIO)
    flown = {e.key for e in base.entries}
    default = apply_gains(tuple(Entry(c, c, "default") for c in files), gains)
    missing = tuple(e for e in default if e.key not in flown)
    tuned = run_mission(seed, quick, bar, entries=missing + tuned_entries(files))
    both = default + tuned_entries(files)
    noisy = run_mission(seed, quick, bar, entries=both, sensors=noise_check_sensors())
    return TunedMission(files=files, tuned=tuned, base=base, noisy=noisy)


def mission_runs(base_keys: Sequence[str], controllers: Sequence[str] = TUNED_CONTROLLERS) -> int:
    """How many runs :func:`run_tuned_mission` makes beside a base mission of entries ``base_keys``."""
    return 3 * len(controllers) + sum(c not in base_keys for c in controllers)
