"""Watching long work: ``quadctl tune``'s progress bar (trials done, best cost, trials/s, time left) and the
wrapped paragraphs of ``quadctl reproduce``'s printed summary."""

from __future__ import annotations

import io
import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from quadctl.cli_campaign import TuneBar
from quadctl.tune import tune

pytestmark = pytest.mark.filterwarnings("ignore:.*triangle inequality:UserWarning")

TINY = Path(__file__).parent / "campaign" / "data" / "tiny-hover.toml"


def bowl(theta: np.ndarray) -> float:
    return 1.0 + float(((np.asarray(theta) - 0.3) ** 2).sum())


@pytest.mark.slow
@pytest.mark.parametrize("method", ["optuna", "grad"])
def test_tune_reports_trials_done_and_the_best_cost_so_far(tmp_path: Path, method: str) -> None:
    seen: list[tuple[int, float]] = []
    r = tune(
        "lee",
        TINY,
        budget=6,
        method=method,
        out=tmp_path / "lee.toml",
        plants=1,
        objective=bowl if method == "optuna" else lambda t: 1.0 + ((t - 0.3) ** 2).sum(),
        progress=lambda done, best: seen.append((done, best)),
    )
    assert [d for d, _ in seen] == list(range(1, 7))
    bests = [b for _, b in seen]
    assert all(b1 <= b0 for b0, b1 in itertools.pairwise(bests))  # the best so far never rises
    assert bests[-1] == pytest.approx(r.best_cost)
    assert bests[0] == pytest.approx(r.default_cost)


def test_the_tune_bar_shows_trials_best_cost_rate_and_time_left() -> None:
    buf = io.StringIO()
    bar = TuneBar(10, "tune lee (optuna)", file=buf)
    bar(1, 3.5)
    bar(4, 1.25)
    bar.close()
    text = buf.getvalue().replace("\r", "\n").splitlines()[-1]
    assert text.startswith("tune lee (optuna): 4/10 trials |") and text.endswith(", best cost 1.25]")
    assert "trial/s" in text or "s/trial" in text
    assert "<" in text  # elapsed<remaining
    silent = io.StringIO()
    quiet = TuneBar(10, "x", enabled=False, file=silent)
    quiet(5, math.nan)
    quiet.close()
    assert silent.getvalue() == ""


def test_tune_has_no_progress_flag() -> None:
    from quadctl.cli import build_parser

    args = build_parser().parse_args(["tune", "-c", "lee", "-s", "hover", "--budget", "1", "--no-progress"])
    assert args.no_progress


# --------------------------------------------------------------------------------------------------------------
# quadctl reproduce: time left, with compilation counted apart from execution
# --------------------------------------------------------------------------------------------------------------


def test_time_left_counts_compiles_apart_from_runs() -> None:
    """4 programs, 40 runs: each program's first run compiles for 20 s, every run executes for 1 s. After the first
    run the mean wall time per run (21 s, what a plain bar extrapolates) overstates the 99 s left 8-fold."""
    from quadctl.experiments.common import RunTimes, eta_s

    walls = [(21.0, 20.0) if i % 10 == 0 else (1.0, 0.0) for i in range(40)]  # (wall, compile) [s]
    done = RunTimes()
    for i, (wall, comp) in enumerate(walls[:-1]):
        done = done.add(wall, comp)
        truth = sum(w for w, _ in walls[i + 1 :])
        left = eta_s(done, runs_left=len(walls) - i - 1, compiles_left=4 - done.compiles)
        assert left == pytest.approx(truth), i
    first = RunTimes().add(21.0, 20.0)
    assert first.compiles == 1 and first.run_s == 1.0
    assert 21.0 * 39 / eta_s(first, 39, 3) > 8  # the plain estimate
    assert eta_s(RunTimes(), 40, 4) is None


def test_time_left_with_fewer_compiles_than_expected_and_tiny_compiles() -> None:
    from quadctl.experiments.common import COMPILED_RUN_S, RunTimes, eta_s

    done = RunTimes().add(2.0, COMPILED_RUN_S / 2)  # a re-traced helper, not a program
    assert done.compiles == 0 and eta_s(done, 3, 2) == pytest.approx(3 * (2.0 - COMPILED_RUN_S / 2))
    done = RunTimes().add(1.0, 5.0)  # compile time never exceeds the run's wall time
    assert done.compile_s == 1.0 and done.run_s == 0.0
    assert eta_s(done, 0, -2) == 0.0  # more compiles than expected: none left


def test_reproduce_bar_measures_compile_time_from_jax_events(monkeypatch: pytest.MonkeyPatch) -> None:
    import jax.monitoring

    from quadctl.experiments import common

    clock = iter([0.0, 30.0, 30.0, 32.0])
    monkeypatch.setattr(common.time, "perf_counter", lambda: next(clock))
    bar = common.RunBar(3, enabled=True, compiles=1)
    try:
        bar.start("mission / adsc")
        jax.monitoring.record_event_duration_secs("/jax/core/compile/backend_compile_duration", 25.0)
        jax.monitoring.record_event_duration_secs("/jax/other", 99.0)  # not compilation
        bar.done()
        bar.start("mission / lee")
        bar.done()
        line = str(bar._bar)
        assert line.endswith(" elapsed, about 00:03 left, mission / lee]") and "2/3 runs" in line, line
    finally:
        bar.close()
    assert bar.times == common.RunTimes(runs=2, compiles=1, compile_s=25.0, run_s=7.0)
    assert common.eta_s(bar.times, 1, 0) == pytest.approx(3.5)


def test_reproduce_expects_one_compile_per_controller_structure() -> None:
    """Table 4 flies 10 registered controllers and the tuned twins; lee-published flies lee's program with other
    gains, pid-euler pid-euler-paper's, l1-lee-paper l1-lee's, so 7 programs compile; the mission's noisy check
    compiles the tuned controllers' again, and each experiment's estimated twin (another plant structure) one per
    controller it flies (experiments.estimated)."""
    from quadctl.experiments.estimated import ESTIMATED_KEYS
    from quadctl.experiments.report import programs
    from quadctl.experiments.tuned import TUNED_CONTROLLERS

    assert programs(("table4",)) == 7 + len(ESTIMATED_KEYS)
    assert programs(("mission",)) == 7 + len(TUNED_CONTROLLERS) + len(ESTIMATED_KEYS)
    assert programs(("mission", "table4")) == programs(("mission",)) + programs(("table4",))
