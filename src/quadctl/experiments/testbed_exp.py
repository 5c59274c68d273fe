"""Experiment 3, the paper's 3-DOF testbed (Figs 10–12): the vehicle on a gimbal with ±35° roll/pitch stops,
a pendulum torque and joint friction, controlled at 100 Hz from two IMUs fused by an MEKF,
scored on the encoders; roll ±20° and yaw ±45° pulses and three "stick impacts" (controller-spec §5.3,
scenario ``paper-testbed``).

ADSC flies with its testbed gains (:meth:`ADSCGains.testbed`); the fair baselines ``lee``, ``pid``, ``indi`` and
``l1-lee`` are matched to *those* gains (:meth:`LeeGains.matched`, :meth:`PIDGains.matched`,
:meth:`INDIGains.matched`, :meth:`L1LeeGains.matched`); the paper-style baselines keep their registry gains.

Metrics per controller: IAE per Euler axis of the encoder reading against the command,
∫|wrap(Θ_c,i − Θ_enc,i)| dt [deg s], their sum, the geodesic IAE of the true attitude against the command
[deg s], the largest encoder |roll| and |pitch| [deg] (the stops are at ±35°) and the fraction of control
periods with a rotor command at a limit (chatter shows as a large fraction).

The paper's "estimation comparison" (its encoders are "used for the purpose of estimation comparisons"), per
controller: the attitude estimate the controller read, x̂.R as ZYX Euler angles Θ̂, against the encoder reading,
e_i = wrap(Θ̂_i − Θ_enc,i) [deg]: its RMS √(∫e_i² dt / T) and max |e_i| per axis (:class:`EstimationErrors`).
The estimate is whatever the scenario's ``[estimator]`` produces: on ``paper-testbed`` the MEKF fusing the two
IMUs, on ``paper-testbed-noisy-truth`` the white-noise state measurement.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadctl.angles import wrap_deg
from quadctl.controllers.adsc import ADSCGains
from quadctl.controllers.gains import as_overrides
from quadctl.controllers.gains_file import GainsFile
from quadctl.controllers.indi import INDIGains
from quadctl.controllers.l1_lee import L1LeeGains
from quadctl.controllers.lee import LeeGains
from quadctl.controllers.pid import PIDGains
from quadctl.experiments.common import (
    Entry,
    RunBar,
    Trace,
    apply_gains,
    run_entry,
)
from quadctl.scenarios import Scenario, load_scenario
from quadctl.sensors.encoders import encoder_reading

__all__ = [
    "AXES",
    "QUICK_DURATION",
    "STOP_LIMIT_DEG",
    "TESTBED_SCENARIO",
    "EstimationErrors",
    "TestbedExperiment",
    "TestbedMetrics",
    "default_entries",
    "estimation_errors",
    "run_testbed",
]

#: The shipped scenario of the testbed.
TESTBED_SCENARIO = "paper-testbed"
#: Simulated time [s] of a ``--quick`` run: the first two impacts (7 s roll, 16 s pitch) and their recovery.
QUICK_DURATION = 17.5
#: The gimbal's roll/pitch stops [deg] (the scenario's ``[gimbal] limit_deg``).
STOP_LIMIT_DEG = 35.0


def default_entries(sc: Scenario) -> tuple[Entry, ...]:
    """ADSC with the testbed gains, the baselines matched to them (Lee, PID, INDI, L1-Lee), and the paper-style
    baselines."""
    gains = ADSCGains.testbed()
    return (
        Entry("adsc", "adsc", "proposed", as_overrides(gains)),
        Entry("lee", "lee", "fair", as_overrides(LeeGains.matched(gains, sc.nominal))),
        Entry("pid", "pid", "fair", as_overrides(PIDGains.matched(gains, sc.nominal))),
        Entry("pid-euler-paper", "pid-euler-paper", "paper-style"),
        Entry("lee-published", "lee-published", "paper-style"),
        Entry("indi", "indi", "fair", as_overrides(INDIGains.matched(gains, sc.nominal))),
        Entry("l1-lee", "l1-lee", "fair", as_overrides(L1LeeGains.matched(gains, sc.nominal))),
    )


@dataclass(frozen=True)
class TestbedMetrics:
    """Testbed scores of one run (see the module docstring); angles in deg, IAE in deg s."""

    iae_roll: float
    iae_pitch: float
    iae_yaw: float
    iae_geo: float
    max_roll: float
    max_pitch: float
    sat_frac: float
    status: str

    @property
    def iae_sum(self) -> float:
        return self.iae_roll + self.iae_pitch + self.iae_yaw


#: The Euler axes of the estimation comparison, in the order of its arrays.
AXES = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class EstimationErrors:
    """The attitude estimate against the encoders over one run (module docstring), per axis (roll, pitch, yaw)."""

    rms: tuple[float, float, float]  # deg  √(∫ wrap(Θ̂_i − Θ_enc,i)² dt / T)
    max: tuple[float, float, float]  # deg  max |wrap(Θ̂_i − Θ_enc,i)|

    def columns(self) -> dict[str, float]:
        """The CSV columns ``RMS_<axis>_deg`` then ``max_abs_<axis>_deg`` (axes of :data:`AXES`)."""
        return {f"RMS_{ax}_deg": self.rms[i] for i, ax in enumerate(AXES)} | {
            f"max_abs_{ax}_deg": self.max[i] for i, ax in enumerate(AXES)
        }


def estimation_errors(euler_hat: np.ndarray, encoders: np.ndarray, weights: np.ndarray) -> EstimationErrors:
    """:class:`EstimationErrors` of the estimate's Euler angles (N, 3) [deg] against the encoder readings (N, 3)
    [deg], each sample standing for ``weights`` (N,) [s] (:meth:`SimResult.weights`)."""
    e = wrap_deg(np.asarray(euler_hat, float) - np.asarray(encoders, float))
    w = np.asarray(weights, float)
    rms = np.sqrt((w[:, None] * e**2).sum(axis=0) / w.sum())
    peak = np.abs(e).max(axis=0)
    return EstimationErrors(
        rms=(float(rms[0]), float(rms[1]), float(rms[2])), max=(float(peak[0]), float(peak[1]), float(peak[2]))
    )


@dataclass(frozen=True)
class TestbedExperiment:
    """The testbed run of each entry: metrics, 100 Hz traces, encoder readings [deg] (N, 3) and the estimation
    comparison."""

    scenario: Scenario
    entries: tuple[Entry, ...]
    metrics: dict[str, TestbedMetrics]
    traces: dict[str, Trace]
    encoders: dict[str, np.ndarray]
    estimation: dict[str, EstimationErrors]

    @property
    def estimator(self) -> str:
        """The name of the estimator the controllers read (the scenario's ``[estimator] kind``)."""
        return str(self.scenario.plant.estimator.name)

    @property
    def completed(self) -> bool:
        return all(m.status == "COMPLETED" for m in self.metrics.values())

    def rows(self) -> list[dict[str, Any]]:
        """One row per controller."""
        return [
            {
                "controller": e.key,
                "setting": e.setting,
                "IAE_roll_deg_s": m.iae_roll,
                "IAE_pitch_deg_s": m.iae_pitch,
                "IAE_yaw_deg_s": m.iae_yaw,
                "IAE_sum_deg_s": m.iae_sum,
                "IAE_geo_deg_s": m.iae_geo,
                "max_abs_roll_deg": m.max_roll,
                "max_abs_pitch_deg": m.max_pitch,
                "rotor_limit_fraction": m.sat_frac,
                "status": m.status,
            }
            for e in self.entries
            for m in [self.metrics[e.key]]
        ]

    def estimation_rows(self) -> list[dict[str, Any]]:
        """One row per controller: the estimation comparison (``testbed_estimation.csv``)."""
        rows = []
        for e in self.entries:
            row = {"controller": e.key, "estimator": self.estimator, **self.estimation[e.key].columns()}
            rows.append(row | {"status": self.metrics[e.key].status})
        return rows


def run_testbed(
    seed: int = 0,
    quick: bool = False,
    bar: RunBar | None = None,
    entries: Sequence[Entry] | None = None,
    gains: Mapping[str, GainsFile] | None = None,
    scenario: str = TESTBED_SCENARIO,
) -> TestbedExperiment:
    """Fly the testbed with each entry (default :func:`default_entries`; ``quick``: :data:`QUICK_DURATION`);
    ``gains``: gains files by controller name, laid over the entries of that controller (:func:`apply_gains`);
    ``scenario``: a testbed scenario (default :data:`TESTBED_SCENARIO`, the two IMUs → MEKF loop;
    ``paper-testbed-noisy-truth`` flies the white-noise state model instead)."""
    sc = load_scenario(scenario).with_options(duration=QUICK_DURATION if quick else None, seed=seed)
    entries = apply_gains(tuple(entries) if entries is not None else default_entries(sc), gains)
    metrics: dict[str, TestbedMetrics] = {}
    traces: dict[str, Trace] = {}
    encoders: dict[str, np.ndarray] = {}
    estimation: dict[str, EstimationErrors] = {}
    for e in entries:
        if bar is not None:
            bar.start(f"testbed / {e.key}")
        result = run_entry(sc, e)
        enc = encoder_reading(np.radians(result.euler))
        cmd = Trace.from_result(result, sc.nominal)
        w = result.weights()
        err = np.abs(wrap_deg(cmd.euler_ref - enc))
        iae = (w[:, None] * err).sum(axis=0)
        lo, hi = float(sc.nominal.omega_min), float(sc.nominal.omega_max)
        at_limit = np.any((result.omega_cmd <= lo + 1e-9) | (result.omega_cmd >= hi - 1e-9), axis=1)
        metrics[e.key] = TestbedMetrics(
            iae_roll=float(iae[0]),
            iae_pitch=float(iae[1]),
            iae_yaw=float(iae[2]),
            iae_geo=float(np.sum(w * cmd.att_ref)),
            max_roll=float(np.max(np.abs(enc[:, 0]))),
            max_pitch=float(np.max(np.abs(enc[:, 1]))),
            sat_frac=float(np.mean(at_limit)),
            status=result.status.name,
        )
        traces[e.key] = cmd
        encoders[e.key] = enc
        estimation[e.key] = estimation_errors(result.euler_hat, enc, w)
        if bar is not None:
            bar.done()
    return TestbedExperiment(
        scenario=sc, entries=entries, metrics=metrics, traces=traces, encoders=encoders, estimation=estimation
    )
