"""Region of attraction: does each controller bring the attitude back from any initial error and rate?

The paper claims a global region of attraction for its attitude loop. This sweep checks it as measured: on the
attitude-only plant of an attitude scenario (default ``paper-table4``: the uncertain true plant with motor lag,
p and v frozen), the reference is held at the scenario's level attitude and every run starts from

    R0 = exp(θ a),  ω0 = r a   (body frame)

for each initial error angle θ [deg] (0–180), each axis a (x, y, z, the three face diagonals, the body
diagonal and seeded random axes) and each initial rate r [rad/s] *about the same axis, away from the goal* (the
hardest direction). All runs of a controller are one batch of :func:`quadctl.batch.run_batch`.

A run has *converged* if it completed and its attitude error stayed below ``threshold_deg`` over the last
``hold`` seconds. Its *time to converge* is the earliest t_k (on a grid of ``resolution`` seconds) after which the
error stays below the threshold until the end; it comes from the streaming per-phase maxima over the windows
[t_k, T), so nothing is stored per time step.
"""

from __future__ import annotations

import csv
import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np

from quadctl import batch, so3
from quadctl.errors import ConfigError, catching_warnings
from quadctl.model import State
from quadctl.sim import ExitStatus

__all__ = ["DEFAULT_ANGLES_DEG", "DEFAULT_RATES", "RoaResult", "roa_axes", "run_roa"]

#: Initial error angles of the default sweep [deg].
DEFAULT_ANGLES_DEG: tuple[float, ...] = tuple(float(a) for a in range(0, 181, 15))
#: Initial rates of the default sweep [rad/s], about the error axis, away from the goal.
DEFAULT_RATES: tuple[float, ...] = (0.0, 2.0, 5.0, 10.0)
#: Seeded random axes added to the seven fixed ones.
N_RANDOM_AXES = 5
#: Attitude error [deg] below which a run counts as converged.
CONVERGED_DEG = 2.0
#: Length [s] of the final window in which the error must stay below the threshold.
HOLD_S = 1.0
#: Grid [s] of the time-to-converge.
RESOLUTION_S = 0.1
#: Default simulated time per run [s].
DURATION_S = 10.0


def roa_axes(n_random: int = N_RANDOM_AXES, seed: int = 0) -> np.ndarray:
    """Unit axes (A, 3): x, y, z, (1,1,0), (1,0,1), (0,1,1), (1,1,1) normalised, then ``n_random`` axes uniform on
    the sphere from ``seed``."""
    fixed = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [1, 0, 1], [0, 1, 1], [1, 1, 1]], dtype=float)
    rnd = np.random.default_rng(seed).standard_normal((n_random, 3))
    axes = np.concatenate([fixed, rnd])
    return axes / np.linalg.norm(axes, axis=1, keepdims=True)


@dataclass(frozen=True)
class RoaResult:
    """Outcome of a sweep. Arrays are (controller, angle, axis, rate): ``status`` (ExitStatus codes),
    ``converged``, ``t_converge`` [s] (NaN if not converged) and ``final_error_deg`` (max error over the final
    ``hold`` window)."""

    controllers: list[str]
    scenario: str
    angles_deg: np.ndarray
    axes: np.ndarray
    rates: np.ndarray
    duration: float
    threshold_deg: float
    hold: float
    status: np.ndarray
    converged: np.ndarray
    t_converge: np.ndarray
    final_error_deg: np.ndarray

    def fraction(self) -> np.ndarray:
        """Converged fraction over the axes, (controller, angle, rate)."""
        return self.converged.mean(axis=2)

    def median_time(self) -> np.ndarray:
        """Median time to converge [s] over the converged axes, (controller, angle, rate) (NaN: none)."""
        t = np.where(self.converged, self.t_converge, np.nan)
        with catching_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return np.nanmedian(t, axis=2)

    def summary(self) -> dict[str, dict[str, Any]]:
        """Per controller: overall converged fraction, the largest angle up to which every axis converged at
        each rate (``all_converged_up_to_deg``), the fraction converged at the largest angle per rate, the
        failures by exit status and the worst time to converge [s]."""
        out = {}
        frac = self.fraction()
        for c, name in enumerate(self.controllers):
            up_to = {}
            for r, rate in enumerate(self.rates):
                ok = frac[c, :, r] >= 1.0
                bad = np.nonzero(~ok)[0]
                k = bad[0] if bad.size else len(self.angles_deg)
                up_to[f"{rate:g}"] = float(self.angles_deg[k - 1]) if k > 0 else None
            statuses: dict[str, int] = {}
            for s in self.status[c].ravel():
                key = ExitStatus(int(s)).name.lower()
                statuses[key] = statuses.get(key, 0) + 1
            t = self.t_converge[c][self.converged[c]]
            out[name] = {
                "runs": int(self.converged[c].size),
                "converged_fraction": float(self.converged[c].mean()),
                "all_converged_up_to_deg": up_to,
                "fraction_at_max_angle": {f"{rate:g}": float(frac[c, -1, r]) for r, rate in enumerate(self.rates)},
                "statuses": statuses,
                "max_time_to_converge_s": float(t.max()) if t.size else None,
                "median_time_to_converge_s": float(np.median(t)) if t.size else None,
            }
        return out

    def text(self) -> str:
        """A table: per controller and rate, the largest angle with every axis converged and the fraction at the
        largest angle."""
        s = self.summary()
        amax = float(self.angles_deg[-1])
        lines = [
            f"## Region of attraction on {self.scenario} ({len(self.angles_deg)} angles 0–{amax:g}° × "
            f"{len(self.axes)} axes × rates {', '.join(f'{r:g}' for r in self.rates)} rad/s; converged: error < "
            f"{self.threshold_deg:g}° over the last {self.hold:g} s of {self.duration:g} s)",
            "",
            "| controller | converged | "
            + " | ".join(f"all axes up to [deg] @ {r:g} rad/s" for r in self.rates)
            + f" | fraction at {amax:g}° (by rate) | median t [s] |",
            "|---" * (4 + len(self.rates)) + "|",
        ]
        for name, d in s.items():
            ups = " | ".join("none" if v is None else f"{v:g}" for v in d["all_converged_up_to_deg"].values())
            at_max = ", ".join(f"{v:.2f}" for v in d["fraction_at_max_angle"].values())
            med = d["median_time_to_converge_s"]
            lines.append(
                f"| {name} | {d['converged_fraction']:.3f} | {ups} | {at_max} | "
                f"{'—' if med is None else f'{med:.2f}'} |"
            )
        return "\n".join(lines)

    def save(self, out: str | Path) -> list[Path]:
        """Write ``roa.csv`` (one row per run), ``roa.json`` (:meth:`summary`), ``roa.md`` and ``roa.png``."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        rows = out / "roa.csv"
        with rows.open("w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(
                [
                    "controller",
                    "angle_deg",
                    "axis_x",
                    "axis_y",
                    "axis_z",
                    "rate",
                    "status",
                    "converged",
                    "t_converge",
                    "final_error_deg",
                ]
            )
            for c, name in enumerate(self.controllers):
                for i, a in enumerate(self.angles_deg):
                    for j, ax in enumerate(self.axes):
                        for k, r in enumerate(self.rates):
                            w.writerow(
                                [
                                    name,
                                    f"{a:g}",
                                    *(f"{v:.6f}" for v in ax),
                                    f"{r:g}",
                                    ExitStatus(int(self.status[c, i, j, k])).name.lower(),
                                    int(self.converged[c, i, j, k]),
                                    f"{self.t_converge[c, i, j, k]:.3f}",
                                    f"{self.final_error_deg[c, i, j, k]:.4f}",
                                ]
                            )
        js = out / "roa.json"
        js.write_text(
            json.dumps(
                {
                    "scenario": self.scenario,
                    "duration": self.duration,
                    "threshold_deg": self.threshold_deg,
                    "hold": self.hold,
                    "angles_deg": self.angles_deg.tolist(),
                    "axes": self.axes.tolist(),
                    "rates": self.rates.tolist(),
                    "controllers": self.summary(),
                },
                indent=1,
            ),
            encoding="utf-8",
        )
        md = out / "roa.md"
        md.write_text(self.text() + "\n", encoding="utf-8")
        return [rows, js, md, self.plot(out / "roa.png")]

    def plot(self, path: str | Path) -> Path:
        """Converged fraction and median time-to-converge maps (angle × rate), one row per controller."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        frac, tmed = self.fraction(), self.median_time()
        n = len(self.controllers)
        fig, axes = plt.subplots(n, 2, figsize=(10, 2.6 * n + 0.6), squeeze=False)
        ext = dict(aspect="auto", origin="lower")
        for c, name in enumerate(self.controllers):
            im0 = axes[c, 0].imshow(frac[c].T, vmin=0, vmax=1, cmap="RdYlGn", **ext)
            im1 = axes[c, 1].imshow(tmed[c].T, vmin=0, vmax=self.duration, cmap="viridis", **ext)
            for ax, title in zip(axes[c], ("converged fraction over axes", "median time to converge [s]"), strict=True):
                ax.set_title(f"{name}: {title}", fontsize=9)
                ax.set_xticks(range(len(self.angles_deg)), [f"{a:g}" for a in self.angles_deg], fontsize=7)
                ax.set_yticks(range(len(self.rates)), [f"{r:g}" for r in self.rates], fontsize=7)
                ax.set_xlabel("initial error angle [deg]", fontsize=8)
                ax.set_ylabel("initial rate [rad/s]", fontsize=8)
            for i in range(len(self.angles_deg)):
                for k in range(len(self.rates)):
                    axes[c, 0].text(i, k, f"{frac[c, i, k]:.2f}", ha="center", va="center", fontsize=6)
            fig.colorbar(im0, ax=axes[c, 0])
            fig.colorbar(im1, ax=axes[c, 1])
        fig.suptitle(
            f"Region of attraction on {self.scenario} (error < {self.threshold_deg:g}° over the last "
            f"{self.hold:g} s of {self.duration:g} s)",
            fontsize=10,
        )
        fig.tight_layout()
        path = Path(path)
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return path


def _hold_scenario(scenario: str | Path, duration: float) -> Any:
    """The attitude scenario with its reference held level (amplitudes 0) for ``duration`` seconds."""
    from quadctl.scenarios import compile_scenario, load_scenario
    from quadctl.scenarios.schema import validate

    sc = load_scenario(scenario)
    if sc.kind != "attitude":
        raise ConfigError(
            "--scenario", str(scenario), f'must be an attitude scenario (kind = "attitude"), got {sc.kind!r}'
        )
    data = sc.spec.model_dump()
    data["duration"] = float(duration)
    data["trajectory"]["amplitude_deg"] = (0.0, 0.0, 0.0)
    with catching_warnings():
        warnings.simplefilter("ignore")
        return compile_scenario(validate(data, sc.name), sc.source)


def run_roa(
    controllers: list[str],
    scenario: str | Path = "paper-table4",
    angles_deg: Any = DEFAULT_ANGLES_DEG,
    rates: Any = DEFAULT_RATES,
    axes: np.ndarray | None = None,
    duration: float = DURATION_S,
    threshold_deg: float = CONVERGED_DEG,
    hold: float = HOLD_S,
    resolution: float = RESOLUTION_S,
    overrides: dict[str, dict[str, Any]] | None = None,
    devices: list[Any] | None = None,
    progress: bool = False,
) -> RoaResult:
    """Sweep angle × axis × rate for each controller (registered names) on the attitude-only ``scenario``.

    ``overrides``: gain overrides per controller name. ``devices``: where the batches run (default: all).
    """
    from tqdm import tqdm

    from quadctl.controllers.registry import make_controller

    angles = np.asarray(angles_deg, dtype=float).reshape(-1)
    rates_ = np.asarray(rates, dtype=float).reshape(-1)
    axes_ = roa_axes() if axes is None else np.asarray(axes, dtype=float).reshape(-1, 3)
    if angles.size == 0 or np.any((angles < 0) | (angles > 180)):
        raise ConfigError("--angles", angles.tolist(), "must be angles within [0, 180] deg")
    if not (0 < hold <= duration) or not (0 < resolution <= hold):
        raise ConfigError("hold", hold, f"must satisfy 0 < resolution ({resolution}) ≤ hold ≤ duration ({duration})")
    if np.any(np.linalg.norm(axes_, axis=1) == 0):
        raise ConfigError("axes", axes_.tolist(), "must be non-zero vectors")
    axes_ = axes_ / np.linalg.norm(axes_, axis=1, keepdims=True)
    sc = _hold_scenario(scenario, duration)
    T = float(sc.duration)
    t_k = np.arange(0.0, T - 1e-9, resolution)
    k_hold = int(np.argmin(np.abs(t_k - (T - hold))))
    phases = [(float(t), T) for t in t_k]
    grid = [(i, j, k) for i in range(angles.size) for j in range(len(axes_)) for k in range(rates_.size)]
    x0s = []
    for i, j, k in grid:
        a = axes_[j]
        R0 = np.asarray(sc.x0.R) @ np.asarray(so3.exp(jnp.asarray(math.radians(angles[i]) * a)))
        x0s.append(State(p=sc.x0.p, v=sc.x0.v, R=jnp.asarray(R0), omega=jnp.asarray(rates_[k] * a), Omega=sc.x0.Omega))
    n = len(grid)
    x0 = batch.stack(x0s)
    plants = batch.broadcast(sc.plant, n)
    shape = (len(controllers), angles.size, len(axes_), rates_.size)
    status = np.zeros(shape, dtype=np.int32)
    conv = np.zeros(shape, dtype=bool)
    tconv = np.full(shape, np.nan)
    final = np.full(shape, np.nan)
    for c, name in enumerate(tqdm(controllers, desc="roa", unit="controller", disable=not progress)):
        ctrl = make_controller(name, sc.nominal, (overrides or {}).get(name))
        res = batch.run_batch(
            batch.broadcast(ctrl, n),
            plants,
            sc.trajectory,
            x0,
            np.zeros(n, dtype=np.uint32),
            sc.timing,
            phases,
            devices=devices,
        )
        mx = res.metrics["max_att_deg"]  # (n, P): max error over [t_k, T)
        done = res.status == ExitStatus.COMPLETED
        below = mx < threshold_deg
        ok = done & below[:, k_hold]
        # earliest t_k with the error below the threshold from t_k to the end
        suffix_ok = np.flip(np.logical_and.accumulate(np.flip(below, axis=1), axis=1), axis=1)
        first = np.where(suffix_ok.any(axis=1), suffix_ok.argmax(axis=1), -1)
        for g, (i, j, k) in enumerate(grid):
            status[c, i, j, k] = res.status[g]
            conv[c, i, j, k] = ok[g]
            final[c, i, j, k] = mx[g, k_hold]
            if ok[g] and first[g] >= 0:
                tconv[c, i, j, k] = t_k[first[g]]
    return RoaResult(
        controllers=list(controllers),
        scenario=sc.name,
        angles_deg=angles,
        axes=axes_,
        rates=rates_,
        duration=T,
        threshold_deg=threshold_deg,
        hold=hold,
        status=status,
        converged=conv,
        t_converge=tconv,
        final_error_deg=final,
    )
