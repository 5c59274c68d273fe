"""Campaign files: the shipped example loads, and every invalid input is rejected naming its field."""

from __future__ import annotations

import warnings
from importlib import resources
from typing import Any

import pytest

from quadctl.campaign import PARAMETERS, CampaignError, load_campaign
from quadctl.errors import ConfigError, NonPhysicalInertiaWarning


def test_shipped_example_loads() -> None:
    path = resources.files("quadctl.campaign") / "examples" / "paper-mission-robustness.toml"
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=NonPhysicalInertiaWarning)
        c = load_campaign(str(path))
    assert c.name == "paper-mission-robustness"
    assert c.labels == ["adsc", "lee", "pid", "indi", "l1-lee"]
    assert c.scenario.name == "paper-mission" and c.noisy
    cols = c.spec.columns()
    assert cols[: len(cols) - 4] == [k for k in PARAMETERS if k in cols]  # canonical order
    assert cols[-4:] == ["att0_angle_deg", "att0_rotvec_x", "att0_rotvec_y", "att0_rotvec_z"]
    assert c.n_chunks() == 20 and c.chunk_indices(19).tolist() == list(range(950, 1000))


def _set(data: dict[str, Any], path: str, value: Any) -> None:
    keys = path.split(".")
    for k in keys[:-1]:
        data = data.setdefault(k, {})
    if value is None:
        data.pop(keys[-1], None)
    else:
        data[keys[-1]] = value


@pytest.mark.parametrize(
    ("path", "value", "field", "why"),
    [
        (
            "uncertainty.mass_scale",
            {"dist": "uniform", "low": 1.2, "high": 0.8},
            "uncertainty.mass_scale",
            "must be > low",
        ),
        ("uncertainty.mass", 1.0, "uncertainty.mass", "unknown key 'mass' (allowed here: mass_scale"),
        ("uncertainty.mass_scale", {"dist": "beta", "a": 1.0}, "uncertainty.mass_scale.dist", "must be one of"),
        (
            "uncertainty.mass_scale",
            {"dist": "normal", "mean": 1.0, "std": 0.1},
            "uncertainty.mass_scale",
            "support starts at -inf",
        ),
        (
            "uncertainty.motor_lag",
            {"dist": "uniform", "low": -0.01, "high": 0.02},
            "uncertainty.motor_lag",
            "must be ≥ 0",
        ),
        (
            "uncertainty.mass_scale",
            {"dist": "uniform", "low": 1.0, "high": 5.0},
            "uncertainty.mass_scale",
            "cannot lift itself",
        ),
        ("uncertainty.J_xz", {"dist": "normal", "mean": 0.0, "std": 0.0}, "uncertainty.J_xz.std", "must be > 0"),
        ("uncertainty.sigma_p", "0.01", "uncertainty.sigma_p", ""),
        ("samples", 0, "samples", "must be ≥ 1"),
        ("chunk_size", 2.5, "chunk_size", ""),
        ("seed", -1, "seed", "must be ≥ 0"),
        ("controllers", ["nope"], "controllers[0]", "unknown controller"),
        ("controllers", ["lee", "lee"], "controllers", "unique"),
        ("controllers", [{"name": "lee", "colour": "red"}], "controllers[0].colour", "unknown key 'colour'"),
        ("controllers", [{"name": "lee", "mixer": "yaw-first"}], "controllers[0].mixer", "'attitude-first'"),
        ("scenario", None, "scenario", "is required"),
        ("scenario", "no-such-scenario", "scenario", "unknown scenario"),
        ("initial_attitude", {"kind": "angle"}, "initial_attitude", "needs angle_deg"),
        ("initial_attitude", {"kind": "angle", "angle_deg": 200.0}, "initial_attitude", "within [0, 180]"),
        ("success.max_position_error", -1.0, "success.max_position_error", "must be > 0"),
        ("colour", "red", "colour", "unknown key 'colour'"),
        ("devices_per_task", 999, "devices_per_task", "must be ≤"),
    ],
)
def test_invalid_fields_are_named(tiny_data, build_campaign, path: str, value: Any, field: str, why: str) -> None:
    _set(tiny_data, path, value)
    with pytest.raises(CampaignError) as err:
        build_campaign(tiny_data)
    msg = str(err.value)
    assert msg.startswith("campaign tiny: ")
    assert f" {field} " in f" {msg.removeprefix('campaign tiny: ').split(' = ')[0].split(':')[0]} ", msg
    assert why in msg
    assert isinstance(err.value, ConfigError)  # the CLI reports it and exits 2


def test_gains_files_are_checked_by_the_one_reader(tiny_data, build_campaign, tmp_path) -> None:
    """A controller's ``gains`` file gets the checks and the message of every ``--gains FILE``
    (:func:`quadctl.controllers.gains_file.read_gains`): it must exist and be written for that controller."""
    from quadctl.controllers.gains_file import write_gains

    tiny_data["controllers"] = [{"name": "lee", "gains": str(tmp_path / "missing.toml")}]
    with pytest.raises(ConfigError, match=r"missing\.toml'?: file not found"):
        build_campaign(tiny_data)
    path = write_gains(tmp_path / "adsc.toml", "adsc", {"K_R": 9.0})
    tiny_data["controllers"] = [{"name": "lee", "gains": str(path)}]
    with pytest.raises(ConfigError, match=r"adsc\.toml: controller = 'adsc': this gains file was written for contr"):
        build_campaign(tiny_data)
    lee = write_gains(tmp_path / "lee.toml", "lee", {"k_R": [0.5, 0.5, 0.8]})
    tiny_data["controllers"] = [{"name": "lee", "label": "lee-stiff", "gains": str(lee)}]
    assert build_campaign(tiny_data).overrides == {"lee-stiff": {"k_R": [0.5, 0.5, 0.8]}}


def test_gust_parameters_need_gusts(tiny_data, build_campaign) -> None:
    tiny_data["scenario"] = "hover"  # the shipped hover has no gusts and no turbulence
    with pytest.raises(CampaignError, match=r"uncertainty\.gust_scale = .*hover has no gusts"):
        build_campaign(tiny_data)
    del tiny_data["uncertainty"]["gust_scale"], tiny_data["uncertainty"]["gust_azimuth_deg"]
    tiny_data["uncertainty"]["turbulence_scale"] = 2.0
    with pytest.raises(CampaignError, match=r"uncertainty\.turbulence_scale = .*no turbulence"):
        build_campaign(tiny_data)


def test_fingerprint_tracks_what_changes_the_rows(tiny_data, build_campaign, tiny) -> None:
    assert build_campaign(dict(tiny_data)).fingerprint == tiny.fingerprint
    tiny_data["seed"] = 8
    assert build_campaign(tiny_data).fingerprint != tiny.fingerprint


def test_a_controller_entry_picks_the_mixer(tiny_data, build_campaign) -> None:
    """``mixer`` reaches the controller the campaign flies; without it the controller keeps the default."""
    from quadctl import model

    tiny_data["controllers"] = [{"name": "lee"}, {"name": "lee", "label": "lee-air", "mixer": "airmode"}]
    camp = build_campaign(tiny_data)
    assert model.DEFAULT_MIXER != "airmode"
    assert camp.controller("lee").mixer == model.DEFAULT_MIXER and camp.controller("lee-air").mixer == "airmode"
