"""The one gains-file reader and writer (quadctl.controllers.gains_file): round trip, what a bad file is told."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from quadctl.controllers.gains_file import check_gains, read_gains, read_gains_files, write_gains
from quadctl.controllers.registry import CONTROLLERS, make_controller
from quadctl.errors import ConfigError


def test_round_trip_is_accepted_by_make_controller(paper_params, tmp_path: Path) -> None:
    gains = {"k_x": [1.0, 2.0, 3.0], "tau_Omega_d": 0.03}
    path = write_gains(tmp_path / "g.toml", "lee", gains, {"cost": 0.5, "note": "hand", "skipped": None})
    gf = read_gains(path, "lee")
    assert gf.controller == "lee" and gf.gains == gains and gf.meta == {"cost": 0.5, "note": "hand"}
    assert gf.text == path.read_text() and len(gf.sha256) == 64
    ctrl = make_controller("lee", paper_params, overrides=gf.gains)
    assert np.asarray(ctrl.gains.k_x).tolist() == [1.0, 2.0, 3.0] and float(ctrl.gains.tau_Omega_d) == 0.03
    assert read_gains(path).controller == "lee" and read_gains(path, ["adsc", "lee"]).gains == gains


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("controller = 'lee'\n", r"\[gains\] table"),
        ("controller = 'lee'\n[gains]\nk_x = 'fast'\n", r"g\.toml: gains\.k_x = 'fast': must be a number or a list"),
        ("controller = 'lee'\n[gains]\nk_x = [1.0, true]\n", r"gains\.k_x"),
        ("controller = 'lee'\n[gains]\nk_x = nan\n", r"gains\.k_x = nan: must be finite"),
        ("[gains\n", "invalid TOML"),
        ("[gains]\nk_x = 1.0\n", r"g\.toml: controller = None: missing: the file must say which controller"),
        ("controller = 'nope'\n[gains]\nk_x = 1.0\n", r"controller = 'nope': unknown controller; available: adsc"),
        ("controller = 3\n[gains]\nk_x = 1.0\n", r"controller = 3: unknown controller"),
        ("controller = 'lee'\n[gains]\nk_Rx = 1.0\n", r"gains\.k_Rx = 1\.0: unknown gain of lee; LeeGains has: k_x"),
        ("controller = 'lee'\n[gains]\nk_R = [1.0, 2.0]\n", r"must have shape \(3,\) \(or be a scalar\) for lee"),
        (
            "controller = 'lee'\n[gains]\nk_R = [1.0, -2.0, 1.0]\n",
            r"gains\.k_R = \[1\.0, -2\.0, 1\.0\]: must be in \(0, ∞\) for lee \(LeeGains\.k_R, N m/rad\)",
        ),
        ("controller = 'pid'\n[gains]\nyaw_weight = 1.5\n", r"yaw_weight = 1\.5: must be in \(0, 1\] for pid"),
        ("controller = 'pid'\n[gains]\nK_Iv = -1.0\n", r"K_Iv = -1\.0: must be in \[0, ∞\) for pid"),
    ],
)
def test_bad_gains_files_name_the_file_and_the_field(tmp_path: Path, text: str, match: str) -> None:
    (tmp_path / "g.toml").write_text(text)
    with pytest.raises(ConfigError, match=match):
        read_gains(tmp_path / "g.toml")
    with pytest.raises(ConfigError, match="file not found"):
        read_gains(tmp_path / "missing.toml")


def test_a_file_for_another_controller_is_refused(tmp_path: Path) -> None:
    path = write_gains(tmp_path / "lee.toml", "lee", {"k_R": 0.5})
    with pytest.raises(ConfigError, match=r"lee\.toml: controller = 'lee': this gains file was written for contr"):
        read_gains(path, "adsc")
    with pytest.raises(ConfigError, match=r"not for any of 'adsc', 'pid'$"):
        read_gains(path, ["adsc", "pid"])


def test_several_files_at_most_one_per_controller(tmp_path: Path) -> None:
    a = write_gains(tmp_path / "a.toml", "lee", {"k_R": 0.5})
    b = write_gains(tmp_path / "b.toml", "adsc", {"K_R": 9.0})
    c = write_gains(tmp_path / "c.toml", "lee", {"k_v": 4.0})
    files = read_gains_files([a, b], ["adsc", "lee"])
    assert list(files) == ["lee", "adsc"] and files["adsc"].gains == {"K_R": 9.0}
    with pytest.raises(ConfigError, match=r"c\.toml: controller = 'lee': a second gains file for it \(the first: "):
        read_gains_files([a, c], ["lee"])
    with pytest.raises(ConfigError, match="not for 'lee'"):
        read_gains_files([files["adsc"]], ["lee"])  # a file read before is checked for the controllers too


def test_every_registered_controllers_own_gains_pass_the_check(paper_params, tmp_path: Path) -> None:
    for name in CONTROLLERS:
        g = make_controller(name, paper_params).gains
        table = {f.name: np.asarray(getattr(g, f.name)).tolist() for f in dataclasses.fields(g)}
        check_gains(name, table, "g.toml")
        assert read_gains(write_gains(tmp_path / f"{name}.toml", name, table), name).gains == table


def test_the_writer_never_writes_a_file_the_reader_refuses(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"bad\.toml: gains\.k_R = \[-1\.0, 1\.0, 1\.0\]: must be in \(0, ∞\)"):
        write_gains(tmp_path / "bad.toml", "lee", {"k_R": [-1.0, 1.0, 1.0]})
    with pytest.raises(ConfigError, match="unknown gain of lee"):
        write_gains(tmp_path / "bad.toml", "lee", {"K_R": 1.0})
    with pytest.raises(ConfigError, match="reserved keys"):
        write_gains(tmp_path / "bad.toml", "lee", {"k_R": 1.0}, {"controller": "adsc"})
    assert not (tmp_path / "bad.toml").exists()


def test_the_shipped_tuned_files_load_with_their_numbers() -> None:
    """Every shipped gains file reads through the one reader, for the controller it is named after, and gives the
    numbers its [gains] table holds."""
    import tomllib
    from importlib import resources

    root = Path(str(resources.files("quadctl.experiments.tuned")))
    paths = sorted(root.rglob("*.toml"))
    from quadctl.experiments.tuned import FOLDERS, TUNED_CONTROLLERS

    assert len(paths) == len(FOLDERS) * len(TUNED_CONTROLLERS)  # one per controller and tuning scenario
    for p in paths:
        gf = read_gains(p, p.stem)
        raw = tomllib.loads(p.read_text())
        assert gf.gains == raw["gains"] and gf.meta == {
            k: v for k, v in raw.items() if k not in ("gains", "controller")
        }
