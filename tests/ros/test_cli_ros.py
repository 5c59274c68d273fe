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
        (["--scenario", "paper-testbed"], "scenario = 'paper-testbed': has a sensor suite"),  # the rig has none
    ],
)
def test_bad_options_exit_2(args, field, capsys):
    assert main(["ros", "testbed", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {field}") and "Traceback" not in err and len(err.strip().splitlines()) == 1
