"""Building the command line's parser imports no heavy library: ``quadctl --help``, ``--version`` and every
sub-command's ``--help`` run in a fresh interpreter without JAX, pydantic, Dask, SciPy or matplotlib.

A property, not a timing (the start-up time is measured by ``bench/bench_startup.py``): every fact the parser shows
(controller names and default, experiments, log formats, the ROS graph's defaults) must come from a JAX-free module,
and each command imports what it runs.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

SRC = str(Path(__file__).resolve().parents[1] / "src")
#: Top-level packages that ``--help`` must not import (each costs 0.2–3 s of start-up).
HEAVY = ("jax", "jaxlib", "pydantic", "dask", "distributed", "scipy", "matplotlib", "optuna", "pandas", "pyarrow")

#: Run in a fresh interpreter: walk the parser's sub-commands (nested ones too), run ``--help`` of each, and after
#: each call record which heavy packages had been imported so far. Prints ``{"calls": [...], "heavy": {...}}``.
PROBE = """
import argparse, contextlib, io, json, sys
HEAVY = {heavy!r}

def loaded():
    return sorted(name for name in HEAVY if name in sys.modules)

from quadctl.cli import build_parser, main

def commands(parser, prefix=()):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield (*prefix, name)
                yield from commands(sub, (*prefix, name))

calls = [["--version"], ["--help"]] + [[*c, "--help"] for c in commands(build_parser())]
heavy = {{"import quadctl.cli; build_parser()": loaded()}}
for argv in calls:
    with contextlib.redirect_stdout(io.StringIO()) as out:
        code = main(argv)
    assert code == 0 and out.getvalue().strip(), (argv, code)
    heavy[" ".join(argv)] = loaded()
print(json.dumps({{"calls": [" ".join(a) for a in calls], "heavy": heavy}}))
"""


def test_help_and_version_of_every_sub_command_import_no_heavy_library() -> None:
    env = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.run(
        [sys.executable, "-c", PROBE.format(heavy=HEAVY)], capture_output=True, text=True, env=env, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    # the walk found the sub-commands (so the property below is about them), nested ones included
    for call in ("simulate --help", "reproduce --help", "campaign --help", "tune --help", "ros testbed --help"):
        assert call in report["calls"], report["calls"]
    imported = {call: mods for call, mods in report["heavy"].items() if mods}
    assert not imported, f"heavy packages imported by the parser (after each step): {imported}"


@pytest.mark.slow
def test_a_simulation_set_up_imports_no_scipy() -> None:
    """Building the scenarios with sensor suites (mounting, misalignment, attitude bias) takes frames' NumPy
    rotations, not scipy's ``Rotation``: importing ``scipy.spatial`` cost every simulating process ~0.7 s."""
    probe = (
        "import sys, warnings; warnings.simplefilter('ignore'); import quadctl.sim; "
        "from quadctl.scenarios import list_scenarios, load_scenario; [load_scenario(n) for n in list_scenarios()]; "
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy'))"
    )
    env = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]", proc.stdout
