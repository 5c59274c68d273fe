"""The quadctl command line: simulate, scenarios, reproduce, help, and errors without tracebacks."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from quadctl.cli import EXIT_ERROR, main
from quadctl.controllers.registry import CONTROLLERS
from quadctl.results import load
from quadctl.scenarios import list_scenarios
from quadctl.sim import ExitStatus

pytestmark = pytest.mark.filterwarnings("ignore:.*triangle inequality:UserWarning")

SRC = str(Path(__file__).resolve().parents[1] / "src")


def test_simulate_hover_writes_npz(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "hover", "--controller", "hover", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "status: completed at t = 10.000 s" in out
    assert "e_p RMS [m]" in out and "\nhover  " in out
    path = tmp_path / "hover-hover.npz"
    assert f"saved {path}" in out
    assert sorted(os.listdir(tmp_path)) == ["hover-hover.npz"]
    r = load(path)
    assert (r.scenario, r.controller, r.status, r.n) == ("hover", "hover", ExitStatus.COMPLETED, 10000)


def test_simulate_options(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert (
        main(
            [
                "simulate",
                "paper-table4",
                "-c",
                "hover",
                "--duration",
                "0.5",
                "--seed",
                "3",
                "-o",
                str(tmp_path / "new"),
                "--no-progress",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "seed 3" in out and "completed at t = 0.500 s" in out
    r = load(tmp_path / "new" / "paper-table4-hover.npz")
    assert r.seed == 3 and r.attitude_only and r.t_end == pytest.approx(0.5)


def test_simulate_not_completed_exit_code(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    toml = tmp_path / "drop.toml"
    toml.write_text(
        'name = "drop"\nkind = "hover"\nduration = 0.5\n[initial]\nposition = [0.0, 0.0, 0.3]\n'
        "velocity = [0.0, 0.0, -10.0]\n"
    )
    assert main(["simulate", str(toml), "-c", "hover"]) == 1
    assert "status: stopped at t = " in capsys.readouterr().out


def test_bad_scenario_path(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", str(tmp_path / "nope.toml")]) == EXIT_ERROR
    err = capsys.readouterr().err
    assert err.startswith("error: scenario = ") and "file not found" in err and "Traceback" not in err


def test_invalid_scenario_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    toml = tmp_path / "bad.toml"
    toml.write_text('name = "bad"\nkind = "hover"\nduration = 1.0\n[plant.nominal]\nmass = -1\n')
    assert main(["simulate", str(toml)]) == EXIT_ERROR
    err = capsys.readouterr().err
    assert err.strip() == "error: scenario bad: plant.nominal.mass = -1: must be > 0 kg"


def test_unknown_scenario_and_controller(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "no-such-scenario"]) == EXIT_ERROR
    err = capsys.readouterr().err
    assert "unknown scenario" in err and "paper-mission" in err
    assert main(["simulate", "hover", "--controller", "nope"]) == EXIT_ERROR
    err = capsys.readouterr().err
    assert "unknown controller" in err and all(name in err for name in CONTROLLERS)


def test_usage_error_exit_code(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "hover", "--seed", "x"]) == EXIT_ERROR
    assert "invalid int value" in capsys.readouterr().err
    assert main([]) == EXIT_ERROR


def test_help(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for word in ("simulate", "scenarios", "reproduce", "examples:"):
        assert word in out
    assert main(["simulate", "--help"]) == 0
    out = capsys.readouterr().out
    assert "--controller" in out and "--out" in out and "--duration" in out and "--seed" in out


def test_scenarios_lists_shipped(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    listed = [line.split()[0] for line in out.splitlines() if line and not line.startswith(" ")]
    assert listed == list_scenarios()
    assert "gimbal" in out  # the testbed's description is shown


def test_python_dash_m() -> None:
    env = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.run(
        [sys.executable, "-m", "quadctl", "--version"],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0 and proc.stdout.startswith("quadctl ")
