"""Experiment 2, the paper's Table 4: attitude-only pulse trains of ±π/3 and ±2π/3 in roll and yaw, with and
without a torque disturbance (controller-spec §5.2; scenarios ``paper-table4``, ``paper-table4-dist``,
``paper-table4-120``, ``paper-table4-120-dist``).

Metrics of one run (the raw command R_ref = Rz(ψ_c)Rx(φ_c) is the target, not a filtered R_d):

* ``IAE_geo`` = ∫ angle(R_refᵀ R) dt [deg s] over the whole run: ``SimResult.metrics()["total"]["att_ref.iae"]``,
  the time-weighted sum of the geodesic angle at the control rate (1 kHz);
* ``IAE_eul`` = Σ_axes ∫ |wrap(Θ_ref,i − Θ_i)| dt [deg s] of ZYX Euler angles (``eul_ref.sum.iae``);
* ``steady`` = mean geodesic error [deg] over the last :data:`STEADY_WINDOW_S` before each command switch
  (every switch after the first, which leaves rest), see :func:`steady_error_deg`;
* ``max`` = largest geodesic error [deg]: above 150° means a turn the long way round.

Two tables: *paper-style* (``pid-euler-paper``, ``lee-published``, ``adsc``: the baselines as the paper most
likely ran them) and *fair* (``pid``, ``lee``, ``adsc``: matched linearised bandwidth); ``pid-euler`` (the
Euler PID with matched gains) separates the Euler structure from the tuning and ``adsc-noadapt`` the
adaptation from the rest of ADSC.

Compile time dominates these runs, so the no-disturbance scenarios are given the disturbed scenarios' impact
array with zero torque (:func:`share_structure`): the same numbers, one compiled program for all four cases.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import jax.numpy as jnp
import numpy as np

from quadctl.angles import geodesic_deg
from quadctl.controllers.gains_file import GainsFile
from quadctl.experiments.common import Entry, RunBar, Trace, apply_gains, run_entry
from quadctl.results import SimResult
from quadctl.scenarios import Scenario, load_scenario

__all__ = [
    "FAIR_KEYS",
    "PAPER_STYLE_KEYS",
    "PAPER_TABLE4",
    "PLOT_EVERY",
    "QUICK_DURATION",
    "STEADY_WINDOW_S",
    "TABLE4_CASES",
    "TABLE4_ENTRIES",
    "Case",
    "RunMetrics",
    "Table4Experiment",
    "run_table4",
    "share_structure",
    "steady_error_deg",
]

#: Seconds before each command switch over which the steady error is averaged.
STEADY_WINDOW_S = 0.3
#: Simulated time [s] of a ``--quick`` run: roll switches at 0.5, 2.5 (the first ±A jump), 4.5 s, yaw at 1.5,
#: 5.5 s, and the first torque hit at 3.3 s.
QUICK_DURATION = 6.5
#: Figures keep every PLOT_EVERY-th sample (1 kHz → 100 Hz).
PLOT_EVERY = 10


@dataclass(frozen=True)
class Case:
    """One column of the paper's Table 4: a scenario, its pulse amplitude and whether it is disturbed, and the
    paper's IAE values (PID, Lee, proposed; units not stated in the paper)."""

    scenario: str
    amplitude: str
    disturbed: bool
    paper: tuple[float, float, float]

    @property
    def label(self) -> str:
        return f"{self.amplitude}, {'dist.' if self.disturbed else 'no dist.'}"


#: The paper's Table 4 (PID / Lee / proposed), controller-spec §8.
PAPER_TABLE4: dict[str, tuple[float, float, float]] = {
    "paper-table4": (5400.0, 2320.0, 482.0),
    "paper-table4-dist": (6900.0, 2711.0, 650.0),
    "paper-table4-120": (12323.0, 2497.0, 645.0),
    "paper-table4-120-dist": (18230.0, 2912.0, 946.0),
}

#: The four cases in the paper's order.
TABLE4_CASES: tuple[Case, ...] = (
    Case("paper-table4", "±π/3", False, PAPER_TABLE4["paper-table4"]),
    Case("paper-table4-dist", "±π/3", True, PAPER_TABLE4["paper-table4-dist"]),
    Case("paper-table4-120", "±2π/3", False, PAPER_TABLE4["paper-table4-120"]),
    Case("paper-table4-120-dist", "±2π/3", True, PAPER_TABLE4["paper-table4-120-dist"]),
)

#: Every controller flown on the four cases.
TABLE4_ENTRIES: tuple[Entry, ...] = (
    Entry("adsc", "adsc", "proposed"),
    Entry("pid", "pid", "fair"),
    Entry("lee", "lee", "fair"),
    Entry("pid-euler-paper", "pid-euler-paper", "paper-style"),
    Entry("lee-published", "lee-published", "paper-style"),
    Entry("pid-euler", "pid-euler", "fair (Euler)"),
    Entry("adsc-noadapt", "adsc-noadapt", "ablation"),
    Entry("indi", "indi", "fair"),
    Entry("l1-lee", "l1-lee", "fair"),
    Entry("l1-lee-paper", "l1-lee-paper", "paper-style"),
)
#: (PID, Lee, proposed) of the paper-style table.
PAPER_STYLE_KEYS = ("pid-euler-paper", "lee-published", "adsc")
#: (PID, Lee, proposed) of the fair table.
FAIR_KEYS = ("pid", "lee", "adsc")


@dataclass(frozen=True)
class RunMetrics:
    """Table-4 metrics of one run (see the module docstring): IAE_geo, IAE_eul [deg s], steady and max
    geodesic error [deg], how the run ended."""

    iae_geo: float
    iae_eul: float
    steady: float
    max_err: float
    status: str

    @staticmethod
    def from_result(result: SimResult) -> RunMetrics:
        q = result.metrics()["total"]
        return RunMetrics(
            iae_geo=q["att_ref.iae"],
            iae_eul=q["eul_ref.sum.iae"],
            steady=steady_error_deg(result),
            max_err=q["att_ref.max"],
            status=result.status.name,
        )


def switch_times(t: np.ndarray, R_ref: np.ndarray) -> np.ndarray:
    """Sample times [s] at which the command R_ref jumps (differs from the previous sample)."""
    jump = np.max(np.abs(np.diff(R_ref, axis=0)), axis=(1, 2)) > 1e-9
    return t[1:][jump]


def steady_error_deg(result: SimResult, window: float = STEADY_WINDOW_S) -> float:
    """Mean geodesic error [deg] to R_ref over the samples in [t_s − window, t_s) for every switch t_s of the
    command after the first (which leaves rest); NaN if there is none."""
    t = result.t
    switches = switch_times(t, result.R_ref)[1:]
    if switches.size == 0:
        return float("nan")
    err = geodesic_deg(result.R_ref, result.R)
    eps = 1e-9
    mask = np.zeros(t.shape, dtype=bool)
    for ts in switches:
        mask |= (t >= ts - window - eps) & (t < ts - eps)
    return float(np.mean(err[mask]))


def share_structure(sc: Scenario, like: Scenario) -> Scenario:
    """``sc`` with ``like``'s impact times but zero torque and force when ``sc`` has no impacts.

    Adds exact zeros to the disturbance torque, so the physics is unchanged, and gives the undisturbed and
    the disturbed scenario the same array shapes: one compiled program serves both.
    """
    imp, ref = sc.plant.dist.impacts, like.plant.dist.impacts
    if imp.t0.shape == ref.t0.shape:
        return sc
    if imp.t0.shape[0] != 0:
        raise ValueError(f"scenario {sc.name} has impacts of its own; only an empty impact list is padded")
    zeros = dataclasses.replace(ref, torque=jnp.zeros_like(ref.torque), force=jnp.zeros_like(ref.force))
    plant = dataclasses.replace(sc.plant, dist=dataclasses.replace(sc.plant.dist, impacts=zeros))
    return dataclasses.replace(sc, plant=plant)


@dataclass(frozen=True)
class Table4Experiment:
    """The four cases flown by each entry.

    Attributes
    ----------
    scenarios : the scenarios flown, by name (with the reproduction's seed and duration)
    cases, entries : columns and controllers
    runs : ``runs[(scenario, key)]`` = :class:`RunMetrics`
    traces : 100 Hz time series of every run, by ``(scenario, key)``
    """

    scenarios: dict[str, Scenario]
    cases: tuple[Case, ...]
    entries: tuple[Entry, ...]
    runs: dict[tuple[str, str], RunMetrics]
    traces: dict[tuple[str, str], Trace]

    @property
    def completed(self) -> bool:
        """Whether every run reached its end."""
        return all(m.status == "COMPLETED" for m in self.runs.values())

    def rows(self) -> list[dict[str, Any]]:
        """Every run: case, controller, setting and the metrics."""
        rows = []
        for c in self.cases:
            for e in self.entries:
                m = self.runs[(c.scenario, e.key)]
                rows.append(
                    {
                        "scenario": c.scenario,
                        "amplitude": c.amplitude,
                        "disturbance": "yes" if c.disturbed else "no",
                        "controller": e.key,
                        "setting": e.setting,
                        "IAE_geo_deg_s": m.iae_geo,
                        "IAE_eul_deg_s": m.iae_eul,
                        "steady_err_deg": m.steady,
                        "max_err_deg": m.max_err,
                        "status": m.status,
                    }
                )
        return rows

    def comparison(self, keys: Sequence[str]) -> list[dict[str, Any]]:
        """The paper's layout for (PID, Lee, proposed) = ``keys``: per case our IAE_geo [deg s], IAE_eul
        [deg s] and steady error [deg], the paper's IAE (units unknown) and the ratios PID/ADSC and Lee/ADSC,
        ours (IAE_geo) and the paper's."""
        pid, lee, adsc = keys
        rows = []
        for c in self.cases:
            m = {k: self.runs[(c.scenario, k)] for k in keys}
            pp, pl, pa = c.paper
            rows.append(
                {
                    "case": c.label,
                    "scenario": c.scenario,
                    "PID": m[pid].iae_geo,
                    "Lee": m[lee].iae_geo,
                    "ADSC": m[adsc].iae_geo,
                    "PID_eul": m[pid].iae_eul,
                    "Lee_eul": m[lee].iae_eul,
                    "ADSC_eul": m[adsc].iae_eul,
                    "PID_steady": m[pid].steady,
                    "Lee_steady": m[lee].steady,
                    "ADSC_steady": m[adsc].steady,
                    "paper_PID": pp,
                    "paper_Lee": pl,
                    "paper_Proposed": pa,
                    "PID/ADSC": m[pid].iae_geo / m[adsc].iae_geo,
                    "Lee/ADSC": m[lee].iae_geo / m[adsc].iae_geo,
                    "paper_PID/Proposed": pp / pa,
                    "paper_Lee/Proposed": pl / pa,
                }
            )
        return rows


def run_table4(
    seed: int = 0,
    quick: bool = False,
    bar: RunBar | None = None,
    entries: Sequence[Entry] = TABLE4_ENTRIES,
    cases: Sequence[Case] = TABLE4_CASES,
    gains: Mapping[str, GainsFile] | None = None,
) -> Table4Experiment:
    """Fly every case with every entry (``quick``: the first :data:`QUICK_DURATION` seconds); ``gains``: gains
    files by controller name, laid over the entries of that controller (:func:`apply_gains`)."""
    entries = apply_gains(entries, gains)
    duration = QUICK_DURATION if quick else None
    loaded = {c.scenario: load_scenario(c.scenario).with_options(duration=duration, seed=seed) for c in cases}
    like = next((sc for sc in loaded.values() if sc.plant.dist.impacts.t0.shape[0] > 0), None)
    flown = {k: share_structure(sc, like) if like is not None else sc for k, sc in loaded.items()}
    runs: dict[tuple[str, str], RunMetrics] = {}
    traces: dict[tuple[str, str], Trace] = {}
    for e in entries:  # controller-major: each controller's program is compiled once and reused at once
        for c in cases:
            sc = flown[c.scenario]
            if bar is not None:
                bar.start(f"table4 / {c.scenario} / {e.key}")
            result = run_entry(sc, e)
            result = dataclasses.replace(result, scenario=c.scenario)
            runs[(c.scenario, e.key)] = RunMetrics.from_result(result)
            traces[(c.scenario, e.key)] = Trace.from_result(result, sc.nominal, every=PLOT_EVERY)
            del result
            if bar is not None:
                bar.done()
    return Table4Experiment(scenarios=loaded, cases=tuple(cases), entries=tuple(entries), runs=runs, traces=traces)
