"""Shared fixtures: the paper's plant, a seeded RNG, a shared jitted rollout and small controller stubs.

The paper's Table-2 inertia (I_zz = 0.1) violates the triangle inequality, so
:func:`quadctl.model.make_params` warns; the ``paper_params`` fixture builds it with exactly that warning
silenced (every other warning still shows, and tests that check the warning itself use ``pytest.warns``).
"""

from __future__ import annotations

import sys

# PYTHONDONTWRITEBYTECODE (set by some sandboxes and CI images) also stops pytest from caching the assertion-
# rewritten test modules, so every pytest-xdist worker re-parsed and rewrote all ~180 test files at each start:
# 13 s of CPU per worker, a fifth of the fast tier (bench/README.md). The test session writes its bytecode caches
# (``__pycache__/``, ignored by git) whatever the variable says; the modules imported before this line are not
# affected.
sys.dont_write_bytecode = False

import gc
import os
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest

if TYPE_CHECKING:
    from quadctl import sim
    from quadctl.model import QuadrotorParams

#: The shared quick reproduction's ``quick_report`` fixture (tests/experiments_quick.py).
pytest_plugins = ("experiments_quick",)

#: Seed of every random test input.
SEED = 20240611

#: Folders whose test files share session fixtures (a campaign, the ROS graph, the flight logs): pytest-xdist runs
#: each on one worker, so the fixture is built once. The tests that read the shared quick reproduction
#: (``quick_report``) are one group too; every other test file is a group of its own.
SHARED_FIXTURE_FOLDERS = ("campaign", "logs", "ros")


def pytest_configure(config: pytest.Config) -> None:
    """Import quadctl (which enables float64 before any array is made) in every process that collects and runs
    tests, but not in the pytest-xdist controller, which only hands them out: importing JAX there cost ~5 s of
    every run's wall time before the workers started."""
    workers = config.getoption("numprocesses", default=None)
    if os.environ.get("PYTEST_XDIST_WORKER") or not workers:
        import quadctl  # noqa: F401


def pytest_collection_finish(session: pytest.Session) -> None:
    """Freeze what collection built (JAX, quadctl, SciPy: ~300,000 objects) out of the garbage collector's reach:
    every full collection during the tests, and pytest's five at the session's end (its unraisable-exception
    check), then scans only what the tests made. Those five took 2.2–2.5 s per worker; frozen, 1.0–1.1 s. The fast
    tier, two alternating pairs: 65.2 / 65.4 → 60.9 / 59.5 s (bench/README.md)."""
    gc.collect()
    gc.freeze()


@pytest.hookimpl(tryfirst=True)  # before -m selects: the slow mark given here counts
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Group the tests for ``--dist loadgroup`` (pyproject's addopts): by file, by folder for
    :data:`SHARED_FIXTURE_FOLDERS`, and the tests that use ``quick_report`` together, so module and session fixtures
    are built once per group, on one worker. A test that reads the quick reproduction (``quick_report``, about two
    minutes of compiling and flying from a cold cache) is slow."""
    tests = Path(__file__).parent
    for item in items:
        parts = item.path.relative_to(tests).parts
        if "quick_report" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.slow)
            group = "experiments_quick"
        else:
            group = parts[0] if parts[0] in SHARED_FIXTURE_FOLDERS else "/".join(parts)
        item.add_marker(pytest.mark.xdist_group(group))


def make_paper_params(I_zz: float = 0.1) -> QuadrotorParams:
    """Table-2 parameters with the (expected) triangle-inequality warning silenced."""
    from quadctl.errors import NonPhysicalInertiaWarning
    from quadctl.model import QuadrotorParams

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=NonPhysicalInertiaWarning)
        return QuadrotorParams.paper(I_zz=I_zz)


@pytest.fixture(scope="session")
def paper_params() -> QuadrotorParams:
    """The paper's plant (Table 2, I_zz = 0.1, Ω ∈ [10, 110] rad/s)."""
    return make_paper_params()


@pytest.fixture(scope="session")
def paper_params_factory() -> Callable[..., QuadrotorParams]:
    """Paper parameters with changes, e.g. ``factory(omega_min=0.0)``; the triangle warning is silenced."""

    def build(I_zz: float = 0.1, **changes: float) -> QuadrotorParams:
        p = make_paper_params(I_zz)
        return p.with_(**changes) if changes else p

    return build


@pytest.fixture
def rng() -> np.random.Generator:
    """A fresh NumPy generator with a fixed seed for every test."""
    return np.random.default_rng(SEED)


@pytest.fixture(scope="session")
def rollout_jit() -> Callable[..., tuple[sim.Carry, dict[str, Any] | None]]:
    """``jax.jit(sim.rollout)`` shared by all tests so each distinct structure compiles once."""
    import jax

    from quadctl import sim

    return jax.jit(sim.rollout, static_argnames=("timing", "record"))
