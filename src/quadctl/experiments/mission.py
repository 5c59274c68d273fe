"""Experiment 1, the paper's mission (Figs 3–7): take-off, hover, two figure-8 loops, hover, landing on the
uncertain, gusty plant of controller-spec §2 and §5.1 (scenario ``paper-mission``).

Flown by ADSC, the two bandwidth-matched baselines (``lee``, ``pid``: the fair comparison), the two
paper-style baselines (``pid-euler-paper``, ``lee-published``) and ADSC with its adaptation frozen
(``adsc-noadapt``: what the adaptive terms contribute). The table is the RMS and max of ‖e_p‖ = ‖p − p_d‖
per phase; the figures are made by :mod:`quadctl.experiments.plots`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from quadctl import model
from quadctl.controllers.gains_file import GainsFile
from quadctl.controllers.registry import CONTROLLERS
from quadctl.experiments.common import (
    Entry,
    RunBar,
    Trace,
    apply_gains,
    result_path,
    run_entry,
    simulate,
)
from quadctl.model import QuadrotorParams
from quadctl.results import SimResult
from quadctl.scenarios import Scenario, load_scenario
from quadctl.sensors import Sensors

__all__ = [
    "ADAPTIVE_KEY",
    "MISSION_ENTRIES",
    "MISSION_SCENARIO",
    "PLOT_EVERY",
    "QUICK_DURATION",
    "AdaptiveTrace",
    "MissionExperiment",
    "lumped_disturbances",
    "run_mission",
    "run_mission_comparison",
]

#: The shipped scenario of the mission.
MISSION_SCENARIO = "paper-mission"
#: Simulated time [s] of a ``--quick`` mission: take-off, the hover with its three gusts, the start of the path.
QUICK_DURATION = 20.0
#: Figures keep every PLOT_EVERY-th sample (1 kHz → 100 Hz).
PLOT_EVERY = 10

#: The controllers of the mission, in table order.
MISSION_ENTRIES: tuple[Entry, ...] = (
    Entry("adsc", "adsc", "proposed"),
    Entry("lee", "lee", "fair"),
    Entry("pid", "pid", "fair"),
    Entry("pid-euler-paper", "pid-euler-paper", "paper-style"),
    Entry("lee-published", "lee-published", "paper-style"),
    Entry("adsc-noadapt", "adsc-noadapt", "ablation"),
    Entry("indi", "indi", "fair"),
    Entry("l1-lee", "l1-lee", "fair"),
    Entry("l1-lee-paper", "l1-lee-paper", "paper-style"),
)
#: The entry whose adaptive estimates the mission keeps (:class:`AdaptiveTrace`).
ADAPTIVE_KEY = "adsc"

_E3 = np.array([0.0, 0.0, 1.0])


def lumped_disturbances(
    result: SimResult, theta_v: float | np.ndarray, theta_omega: np.ndarray, nominal: QuadrotorParams
) -> tuple[np.ndarray, np.ndarray]:
    """The disturbances D_v [m/s²] (N, 3) and D_ω [rad/s²] (N, 3) of ADSC's model (12), (14) with the input gains
    θ_v [m/rad²] (scalar or (N,)) and diag(θ_ω) [1/(kg m)] ((3,) or (N, 3)), from the recorded motion: what the RBF
    estimates D̂_v, D̂_ω would have to be for the model to hold exactly with those gains.

    D_v = v̇ + g e3 − θ_v u_v R e3 (12);  D_ω = ω̇ − F_ω − diag(θ_ω) u_ω, F_ω = −J0⁻¹(ω × J0ω) (14), with v̇ and ω̇
    the mean rates over each control period ((v_{k+1} − v_k)/Δt, under the held command) and u the applied input.
    With the true plant's gains (:meth:`AdaptiveTrace.true_thetas`) they are the true disturbances: drag and wind,
    the CoM offset, the motor lag, and the off-diagonal part of θ_ω (controller-spec §1.4). NaN for the last
    sample and on the ground (z ≤ 0 at either end of the period: the ground's reaction is not a disturbance).
    """
    n = result.n - 1
    dt = np.diff(result.t)[:, None]
    v_dot = np.diff(result.v, axis=0) / dt
    w_dot = np.diff(result.omega, axis=0) / dt
    w, R, u = result.omega[:-1], result.R[:-1], result.u[:-1]
    th_v = np.broadcast_to(np.asarray(theta_v, dtype=float), (result.n,))[:n, None]
    th_w = np.broadcast_to(np.asarray(theta_omega, dtype=float), (result.n, 3))[:n]
    D_v = v_dot + float(nominal.g) * _E3 - th_v * u[:, :1] * R[:, :, 2]  # (12)
    J0 = np.asarray(nominal.J)
    F_w = -np.cross(w, w @ J0.T) @ np.linalg.inv(J0).T  # (14): −J0⁻¹(ω × J0ω)
    D_w = w_dot - F_w - th_w * u[:, 1:]  # (14)
    on_ground = (result.p[:-1, 2] <= 0.0) | (result.p[1:, 2] <= 0.0)  # and the touchdown step: v is clipped
    D_v[on_ground] = np.nan
    D_w[on_ground] = np.nan
    nan = np.full((1, 3), np.nan)
    return np.vstack([D_v, nan]), np.vstack([D_w, nan])


@dataclass(frozen=True)
class AdaptiveTrace:
    """ADSC's adaptive estimates over the mission and what they estimate (every array has a leading time axis,
    N samples): θ̂_v, θ̂_ω (the diagonal) against the true plant's θ_v = K_b/m and diag(J⁻¹B), and the RBF
    estimates D̂_v, D̂_ω against the true disturbances D_v, D_ω and against what they must carry with ADSC's own
    θ̂ (``*_given_hat``), both from :func:`lumped_disturbances`, averaged over the samples each one stands for."""

    t: np.ndarray  # (N,) s
    theta_v_hat: np.ndarray  # (N,) m/rad²
    theta_omega_hat: np.ndarray  # (N, 3) 1/(kg m)
    theta_v0: float  # m/rad², nominal
    theta_omega0: np.ndarray  # (3,) 1/(kg m), nominal
    theta_v: float  # m/rad², true plant
    theta_omega: np.ndarray  # (3,) 1/(kg m), true plant
    D_v_hat: np.ndarray  # (N, 3) m/s²
    D_omega_hat: np.ndarray  # (N, 3) rad/s²
    D_v: np.ndarray  # (N, 3) m/s², with the true θ
    D_omega: np.ndarray  # (N, 3) rad/s², with the true θ
    D_v_given_hat: np.ndarray  # (N, 3) m/s², with θ̂_v
    D_omega_given_hat: np.ndarray  # (N, 3) rad/s², with θ̂_ω

    @staticmethod
    def true_thetas(p: QuadrotorParams) -> tuple[float, np.ndarray]:
        """θ_v = K_b/m (12) and the diagonal of θ_ω = J⁻¹B, B = diag(K_b, K_b, K_b K_d) (14) of ``p``."""
        B = np.asarray(model.input_gains(p))
        return float(p.K_b / p.m), np.diagonal(np.linalg.inv(np.asarray(p.J))) * B

    @staticmethod
    def from_result(result: SimResult, sc: Scenario, every: int = 1) -> AdaptiveTrace:
        """Keep every ``every``-th estimate of an ADSC run on ``sc``; the true disturbances are averaged over the
        ``every`` periods each kept sample stands for (NaN where none of them is defined)."""
        every = max(1, int(every))
        s = slice(None, None, every)
        theta_v0, theta_w0 = AdaptiveTrace.true_thetas(sc.nominal)
        theta_v, theta_w = AdaptiveTrace.true_thetas(sc.plant.params)
        i = result.internals
        D_v, D_w = lumped_disturbances(result, theta_v, theta_w, sc.nominal)
        D_v_hat_needed, D_w_hat_needed = lumped_disturbances(result, i["theta_v_hat"], i["theta_omega_hat"], sc.nominal)
        return AdaptiveTrace(
            t=result.t[s],
            theta_v_hat=i["theta_v_hat"][s],
            theta_omega_hat=i["theta_omega_hat"][s],
            theta_v0=theta_v0,
            theta_omega0=theta_w0,
            theta_v=theta_v,
            theta_omega=theta_w,
            D_v_hat=i["D_v_hat"][s],
            D_omega_hat=i["D_omega_hat"][s],
            D_v=_block_mean(D_v, every),
            D_omega=_block_mean(D_w, every),
            D_v_given_hat=_block_mean(D_v_hat_needed, every),
            D_omega_given_hat=_block_mean(D_w_hat_needed, every),
        )


def _block_mean(x: np.ndarray, k: int) -> np.ndarray:
    """Mean of each run of ``k`` samples of ``x`` (N, ...) ignoring NaN (the last run may be shorter); NaN where a
    run holds none."""
    n = x.shape[0]
    pad = (-n) % k
    xp = np.concatenate([x, np.full((pad, *x.shape[1:]), np.nan)]).reshape(-1, k, *x.shape[1:])
    ok = np.isfinite(xp)
    count = ok.sum(axis=1)
    total = np.where(ok, xp, 0.0).sum(axis=1)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


@dataclass(frozen=True)
class MissionExperiment:
    """The mission flown by each entry.

    Attributes
    ----------
    scenario : the scenario flown (with the reproduction's seed and duration)
    entries : the controllers, in table order
    metrics : ``metrics[key][phase]`` = :meth:`SimResult.metrics` of that run (``"total"`` = whole flight)
    traces : 100 Hz time series for the figures, by entry key
    adaptive : ADSC's adaptive estimates (entry :data:`ADAPTIVE_KEY`, 100 Hz; None if it did not fly)
    """

    scenario: Scenario
    entries: tuple[Entry, ...]
    metrics: dict[str, dict[str, dict[str, float]]]
    traces: dict[str, Trace]
    adaptive: AdaptiveTrace | None = None

    @property
    def completed(self) -> bool:
        """Whether every run reached the end of the mission."""
        return all(tr.status == "COMPLETED" for tr in self.traces.values())

    def phases(self) -> list[str]:
        """Phase names in time order, then ``"total"``."""
        first = self.metrics[self.entries[0].key]
        return [p for p in first if p != "total"] + (["total"] if "total" in first else [])

    def rows(self) -> list[dict[str, Any]]:
        """One row per phase and controller: time covered [s], RMS and max ‖e_p‖ [m], max attitude error to
        the controller's own command R_c [deg], and how the run ended."""
        rows = []
        for phase in self.phases():
            for e in self.entries:
                q = self.metrics[e.key].get(phase)
                if q is None:
                    continue
                rows.append(
                    {
                        "phase": phase,
                        "controller": e.key,
                        "setting": e.setting,
                        "T_s": q["T"],
                        "ep_rms_m": q["pos.norm.rms"],
                        "ep_max_m": q["pos.norm.max"],
                        "att_c_max_deg": q["att_c.max"],
                        "status": self.traces[e.key].status,
                    }
                )
        return rows


def run_mission(
    seed: int = 0,
    quick: bool = False,
    bar: RunBar | None = None,
    entries: Sequence[Entry] = MISSION_ENTRIES,
    gains: Mapping[str, GainsFile] | None = None,
    sensors: Sensors | None = None,
) -> MissionExperiment:
    """Fly the mission with each entry (``quick``: the first :data:`QUICK_DURATION` seconds only); ``gains``:
    gains files by controller name, laid over the entries of that controller (:func:`apply_gains`); ``sensors``:
    the sensors of the true plant instead of the scenario's (noise-free)."""
    entries = apply_gains(entries, gains)
    sc = load_scenario(MISSION_SCENARIO).with_options(duration=QUICK_DURATION if quick else None, seed=seed)
    if sensors is not None:
        sc = dataclasses.replace(sc, plant=dataclasses.replace(sc.plant, sensors=sensors))
    metrics: dict[str, dict[str, dict[str, float]]] = {}
    traces: dict[str, Trace] = {}
    adaptive = None
    for e in entries:
        if bar is not None:
            bar.start(f"mission / {e.key}")
        result = run_entry(sc, e)
        metrics[e.key] = result.metrics()
        traces[e.key] = Trace.from_result(result, sc.nominal, every=PLOT_EVERY)
        if e.key == ADAPTIVE_KEY and e.controller == "adsc":
            adaptive = AdaptiveTrace.from_result(result, sc, every=PLOT_EVERY)
        del result
        if bar is not None:
            bar.done()
    return MissionExperiment(scenario=sc, entries=tuple(entries), metrics=metrics, traces=traces, adaptive=adaptive)


def run_mission_comparison(
    out: str | Path | None = None,
    seed: int = 0,
    controllers: Sequence[str] | None = None,
    scenario: str | Path = MISSION_SCENARIO,
    duration: float | None = None,
    progress: bool = False,
) -> list[SimResult]:
    """Run ``scenario`` (the paper's mission) with each controller (default: every registered one).

    With ``out``, each result is saved to :func:`result_path` ``(out, scenario, controller)``. Returns the
    full results in controller order.
    """
    sc = load_scenario(scenario).with_options(duration=duration, seed=seed)
    results = []
    for name in controllers if controllers is not None else list(CONTROLLERS):
        result = simulate(sc, name, progress=progress)
        if out is not None:
            result.save(result_path(out, result.scenario, result.controller))
        results.append(result)
    return results
