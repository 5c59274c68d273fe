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
        assert line.endswith(" elapsed, about 00:03 left]") and "2/3 runs" in line, line  # none in progress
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


class _Thread:
    """A thread that runs what it is given, one call at a time, while the test waits (so the order is the
    test's, and each call runs on this thread)."""

    def __init__(self) -> None:
        import queue
        import threading

        self._todo: queue.Queue = queue.Queue()
        self._done: queue.Queue = queue.Queue()
        threading.Thread(target=self._loop, daemon=True).start()

    def _loop(self) -> None:
        while True:
            fn = self._todo.get()
            try:
                self._done.put((fn(), None))
            except BaseException as exc:  # handed to the test
                self._done.put((None, exc))

    def __call__(self, fn):  # type: ignore[no-untyped-def]
        self._todo.put(fn)
        value, exc = self._done.get(timeout=30)
        if exc is not None:
            raise exc
        return value


def test_reproduce_bar_keeps_the_threads_runs_and_compiles_apart(monkeypatch: pytest.MonkeyPatch) -> None:
    """Two threads flying side by side: each run's compile time is what its own thread compiled, the time left is
    shared by the workers, and after ``cancel`` a thread's next run raises."""
    import jax.monitoring

    from quadctl.experiments import common

    now = [0.0]
    monkeypatch.setattr(common.time, "perf_counter", lambda: now[0])
    a, b = _Thread(), _Thread()
    bar = common.RunBar(4, enabled=True, compiles=2, workers=2)

    def compile_s(seconds: float):  # type: ignore[no-untyped-def]
        return lambda: jax.monitoring.record_event_duration_secs("/jax/core/compile/backend_compile_duration", seconds)

    try:
        a(lambda: bar.start("mission / adsc"))
        b(lambda: bar.start("table4 / lee"))
        assert "mission / adsc, table4 / lee" in str(bar._bar)
        a(compile_s(20.0))
        now[0] = 5.0
        b(bar.done)  # 5 s, none of it compiling: a's compile is a's
        assert bar.times == common.RunTimes(runs=1, compiles=0, compile_s=0.0, run_s=5.0)
        now[0] = 30.0
        a(bar.done)
        assert bar.times == common.RunTimes(runs=2, compiles=1, compile_s=20.0, run_s=15.0)
        # 2 runs left at 7.5 s and 1 compile at 20 s, on 2 workers
        assert str(bar._bar).endswith(" elapsed, about 00:17 left]"), str(bar._bar)
        bar.cancel()
        with pytest.raises(common.CancelledError):
            b(lambda: bar.start("testbed / adsc"))
    finally:
        bar.close()


def test_side_by_side_runs_jobs_on_threads_in_the_caller_s_context() -> None:
    import contextvars
    import threading

    from quadctl.experiments.common import side_by_side

    var: contextvars.ContextVar[str] = contextvars.ContextVar("var", default="unset")
    var.set("caller's")
    both = threading.Barrier(2, timeout=30)  # passes only when the two jobs run at the same time

    def job(k: int):  # type: ignore[no-untyped-def]
        both.wait()
        return k, var.get(), threading.current_thread() is not threading.main_thread()

    assert side_by_side([lambda: job(1), lambda: job(2)], workers=2) == [(1, "caller's", True), (2, "caller's", True)]
    # one worker: in turn, on the caller's thread
    assert side_by_side([lambda: (1, threading.current_thread() is threading.main_thread())], workers=1) == [(1, True)]


def test_side_by_side_raises_a_job_s_error_after_stopping_the_others() -> None:
    """A failed job calls ``on_error`` (the bar's cancel), the others stop at their next run, and the error
    raised is the failure, not another job's :class:`CancelledError`."""
    import threading

    from quadctl.experiments.common import CancelledError, side_by_side

    stop = threading.Event()
    flown: list[int] = []

    def fails() -> None:
        raise ValueError("plant.mass = -1: must be > 0 kg")

    def flies() -> None:
        for k in range(1000):
            if stop.wait(0.01):
                raise CancelledError(f"run {k}")
            flown.append(k)

    with pytest.raises(ValueError, match=r"plant\.mass"):
        side_by_side([flies, fails], workers=2, on_error=stop.set)
    assert len(flown) < 1000


def test_catching_warnings_lets_one_thread_in_at_a_time() -> None:
    """``warnings.catch_warnings`` swaps process-wide state: two threads inside at once would restore each other's
    filters. ``errors.catching_warnings`` makes the second wait until the first has restored them."""
    import threading
    import warnings

    from quadctl.errors import catching_warnings

    inside, release, second_in = threading.Event(), threading.Event(), threading.Event()
    before = list(warnings.filters)

    def first() -> None:
        with catching_warnings():
            warnings.simplefilter("ignore")
            inside.set()
            release.wait(30)

    def second() -> None:
        inside.wait(30)
        with catching_warnings():
            second_in.set()

    threads = [threading.Thread(target=first), threading.Thread(target=second)]
    for t in threads:
        t.start()
    assert inside.wait(30)
    assert not second_in.wait(0.3)  # held while the first thread's filters are in place
    release.set()
    for t in threads:
        t.join(30)
    assert second_in.is_set() and warnings.filters == before
