"""``quadctl ros testbed`` refuses bad options with exit code 2 and a one-line message, before any process starts
(no ROS needed)."""

from __future__ import annotations

import pytest

from quadctl.cli import main


@pytest.mark.parametrize(
    ("args", "field"),
    [
        (["--rate", "0"], "--rate"),
        (["--rate", "300"], "--rate"),  # 3.33 ms: not a whole number of 1 ms physics steps
        (["--duration", "-1"], "--duration"),
        (["--controller", "nope"], "--controller"),
        (["--scenario", "paper-mission"], "scenario"),
    ],
)
def test_bad_options_exit_2(args, field, capsys):
    assert main(["ros", "testbed", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {field}") and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_a_scenario_with_sensor_faults_is_refused(tmp_path, capsys, monkeypatch):
    """The rig publishes what the sensors report; it injects no sensor faults, so a scenario asking for them is
    refused by name (exit 2) rather than flown without them."""
    from importlib import resources

    text = resources.files("quadctl.scenarios").joinpath("paper-testbed.toml").read_text()
    monkeypatch.chdir(tmp_path)  # were it flown after all, its bag lands here
    path = tmp_path / "faulty.toml"
    path.write_text(text + "\n[faults.sensors]\ndelay_periods = 2\n")
    assert main(["ros", "testbed", "--scenario", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: scenario") and "sensor faults" in err and len(err.strip().splitlines()) == 1
