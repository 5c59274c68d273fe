"""One shortened (``--quick``) reproduction shared by the experiment tests: the ``quick_report`` fixture (a plugin
that ``tests/conftest.py`` loads; not a conftest itself, since ``tests/conftest.py`` is imported by name elsewhere).

Compilation dominates the cost of a quick reproduction (each controller × scenario structure compiles once),
so every test that needs experiment numbers reads them from this one run, made on first use in the session.
``tests/conftest.py`` puts the tests that use ``quick_report`` on one pytest-xdist worker; a test that needs a
second, independent reproduction to compare with (determinism) runs it on another worker at the same time and then
reads this one's files with :func:`quick_report_dir`, which waits for them under a file lock.
"""

from __future__ import annotations

import fcntl
import os
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from quadctl.experiments.report import Reproduction

#: Seed of the shared quick reproduction.
QUICK_SEED = 0
#: Written beside the shared reproduction's folder once every file of it is there.
DONE = "quick-report.done"

_CACHE: dict[str, Reproduction] = {}


def _shared_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder every worker of this session sees: the parent of the worker's own base temp under pytest-xdist."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


@contextmanager
def _locked(root: Path) -> Iterator[Path]:
    """Hold the session's lock on the shared reproduction; yields its folder."""
    with open(root / "quick-report.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield root / "quick-report"
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def _run(out: Path) -> Reproduction:
    from quadctl.errors import NonPhysicalInertiaWarning
    from quadctl.experiments.report import reproduce  # imported on first use: a plugin of every test session

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=NonPhysicalInertiaWarning)
        # the two groups of runs side by side on any machine: the command-line test flies Table 4 in turn
        # (--workers 1) and compares its files with these
        return reproduce(out, seed=QUICK_SEED, quick=True, progress=False, workers=2)


def quick_reproduction(tmp_path_factory: pytest.TempPathFactory) -> Reproduction:
    """``reproduce(--quick)`` of all three experiments, run once per worker; the first one made in the session
    is also the shared one that :func:`quick_report_dir` returns."""
    if "rep" not in _CACHE:
        with _locked(_shared_root(tmp_path_factory)) as shared:
            if (shared.parent / DONE).exists():  # another worker's: make this worker's own
                _CACHE["rep"] = _run(tmp_path_factory.mktemp("quick-report"))
            else:
                _CACHE["rep"] = _run(shared)
                (shared.parent / DONE).write_text("")
    return _CACHE["rep"]


def quick_report_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The folder of the session's shared quick reproduction, waiting while another worker writes it (and making
    it here when no worker has)."""
    with _locked(_shared_root(tmp_path_factory)) as shared:
        if (shared.parent / DONE).exists():
            return shared
    return quick_reproduction(tmp_path_factory).out


@pytest.fixture(scope="session")
def quick_report(tmp_path_factory: pytest.TempPathFactory) -> Reproduction:
    """The session's quick reproduction (see the module docstring)."""
    return quick_reproduction(tmp_path_factory)
