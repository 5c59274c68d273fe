"""Loop-timing statistics of a real-time run (middleware-free): period jitter, deadline misses, latency."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["PERCENTILES", "describe", "percentiles", "period_stats"]

#: Percentiles reported for every timing series.
PERCENTILES = (50, 90, 99)


def percentiles(x_s: np.ndarray) -> dict[str, float]:
    """p50, p90, p99 and max [ms] of a series in seconds (NaN entries, i.e. never observed, left out)."""
    x = np.asarray(x_s, dtype=float)
    x = x[np.isfinite(x)] * 1e3
    if x.size == 0:
        return {**{f"p{p}": float("nan") for p in PERCENTILES}, "max": float("nan"), "n": 0}
    out = {f"p{p}": float(np.percentile(x, p)) for p in PERCENTILES}
    return {**out, "max": float(np.max(x)), "n": int(x.size)}


def period_stats(times_s: np.ndarray, period_s: float) -> dict[str, float]:
    """Jitter of event times against the nominal period: std and max |Δt − T| [ms] of successive intervals."""
    t = np.sort(np.asarray(times_s, dtype=float)[np.isfinite(times_s)])
    if t.size < 3:
        return {"jitter_std": float("nan"), "jitter_max": float("nan"), "n": int(t.size)}
    d = np.diff(t) - period_s
    return {"jitter_std": float(np.std(d) * 1e3), "jitter_max": float(np.max(np.abs(d)) * 1e3), "n": int(d.size)}


def describe(testbed: dict[str, Any], controller: dict[str, Any] | None) -> list[str]:
    """Lines of the timing summary of a real-time run (the testbed's and the controller's ``timing`` dicts)."""
    tm = testbed["timing"]
    lines = [
        f"deadline misses: {tm['misses']} of {tm['samples']} samples ({100.0 * tm['miss_fraction']:.2f} %; "
        f"a miss is a command that was not at the testbed before the next sample)",
        "end-to-end latency IMU message → motor command at the testbed [ms]: " + _fmt(tm["latency"]),
        "command period jitter at the testbed [ms]: "
        f"std {tm['command_period']['jitter_std']:.3f}, max {tm['command_period']['jitter_max']:.3f}",
        "testbed tick lateness [ms]: " + _fmt(tm["tick_lateness"]),
    ]
    cpu = [f"testbed {tm['cpu_per_period_ms']:.2f}"] if "cpu_per_period_ms" in tm else []
    if controller and "timing" in controller:
        ct = controller["timing"]
        if "cpu_per_period_ms" in ct:
            cpu.append(f"controller {ct['cpu_per_period_ms']:.2f}")
        if "skipped_samples" in controller:
            lines.append(f"samples the controller skipped (a newer one had arrived): {controller['skipped_samples']}")
        lines.append("controller step compute time [ms]: " + _fmt(ct["compute"]))
        lines.append(
            "controller output period jitter [ms]: "
            f"std {ct['output_period']['jitter_std']:.3f}, max {ct['output_period']['jitter_max']:.3f}"
        )
    if cpu:
        lines.append("CPU time per control period, all of the node's threads (ROS included) [ms]: " + ", ".join(cpu))
    return lines


def _fmt(p: dict[str, float]) -> str:
    return ", ".join(f"{k} {p[k]:.3f}" for k in (*(f"p{q}" for q in PERCENTILES), "max"))
