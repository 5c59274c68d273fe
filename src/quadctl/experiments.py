"""Experiments: run a scenario with a controller, or several controllers on one scenario, and collect results.

:func:`simulate` is the one-run building block (scenario + registered controller → :class:`SimResult`);
:func:`run_mission_comparison` runs the paper's mission with every registered controller (the first piece of
``quadctl reproduce``; the full reproduction of the paper's figures and tables comes later).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from tqdm import tqdm

from quadctl import sim
from quadctl.controllers.registry import CONTROLLERS, default_controller, make_controller
from quadctl.results import SimResult
from quadctl.scenarios import Scenario, load_scenario

__all__ = ["result_path", "run_mission_comparison", "simulate"]

#: Seconds of wall time before a progress bar appears (short runs stay quiet).
PROGRESS_DELAY_S = 1.0


def result_path(out: str | Path, scenario: str, controller: str) -> Path:
    """Where a run is saved: ``out/<scenario>-<controller>.npz``."""
    return Path(out) / f"{scenario}-{controller}.npz"


@contextmanager
def _progress_bar(
    enabled: bool, desc: str, timing: sim.Timing
) -> Iterator[Callable[[int, int], None] | None]:
    """A tqdm bar in simulated seconds, shown only when the run takes longer than :data:`PROGRESS_DELAY_S`."""
    if not enabled:
        yield None
        return
    total = timing.n_steps * timing.control_dt
    with tqdm(
        total=round(total, 6),
        desc=desc,
        unit="s",
        delay=PROGRESS_DELAY_S,
        leave=False,
        bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s simulated "
        "[{elapsed}<{remaining}]",
    ) as bar:

        def update(done: int, n_steps: int) -> None:
            bar.update(round(done * timing.control_dt, 6) - bar.n)

        yield update


def simulate(
    scenario: Scenario | str | Path,
    controller: str | None = None,
    *,
    seed: int | None = None,
    duration: float | None = None,
    overrides: dict[str, Any] | None = None,
    progress: bool = False,
    **options: Any,
) -> SimResult:
    """Run one scenario with one registered controller.

    Parameters
    ----------
    scenario : a compiled :class:`Scenario`, a shipped scenario name or a TOML path
    controller : a name in :data:`quadctl.controllers.registry.CONTROLLERS`
        (default: :func:`default_controller`)
    seed : sensor-noise seed (default: the scenario's ``[sim] seed``)
    duration : simulated time [s] (default: the scenario's)
    overrides, options : gain overrides and controller options, see :func:`make_controller`
    progress : show a progress bar on stderr if the run takes more than :data:`PROGRESS_DELAY_S`
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if duration is not None or seed is not None:
        sc = sc.with_options(duration=duration, seed=seed)
    name = controller or default_controller()
    ctrl = make_controller(name, sc.nominal, overrides, **options)
    with _progress_bar(progress, f"{sc.name} / {name}", sc.timing) as update:
        carry, records = sim.run(
            ctrl, sc.plant, sc.trajectory, sc.x0, sc.timing, seed=sc.seed, progress=update
        )
    return SimResult.from_run(
        carry,
        records,
        scenario=sc.name,
        controller=name,
        seed=sc.seed,
        phases=sc.phases,
        control_dt=sc.timing.control_dt,
    )


def run_mission_comparison(
    out: str | Path | None = None,
    seed: int = 0,
    controllers: Sequence[str] | None = None,
    scenario: str | Path = "paper-mission",
    duration: float | None = None,
    progress: bool = False,
) -> list[SimResult]:
    """Run ``scenario`` (the paper's mission) with each controller (default: every registered one).

    With ``out``, each result is saved to :func:`result_path` ``(out, scenario, controller)``. Returns the
    results in controller order.
    """
    sc = load_scenario(scenario).with_options(duration=duration, seed=seed)
    results = []
    for name in controllers if controllers is not None else list(CONTROLLERS):
        result = simulate(sc, name, progress=progress)
        if out is not None:
            result.save(result_path(out, result.scenario, result.controller))
        results.append(result)
    return results
