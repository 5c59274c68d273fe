"""``[sensing]``: per-sample categorical choices of the sensor grade (IMU part) and the estimator, validated against
the scenario before anything runs, drawn per sample like every parameter, and flown one batch per choice."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from quadctl.campaign import CampaignError, build_chunk, build_vehicle, run_chunk, sample_parameters
from quadctl.campaign.runner import compare_rows, rerun_sample
from quadctl.campaign.sampling import sensing_key
from quadctl.errors import ConfigError
from quadctl.sensors.presets import PARTS

#: The testbed with its two IMUs (magnetometers optional: the part decides) and the MEKF.
TESTBED = "paper-testbed"


def sensing_data(**sensing: Any) -> dict[str, Any]:
    return {
        "name": "sensing",
        "scenario": TESTBED,
        "duration": 0.05,
        "controllers": ["lee"],
        "samples": 6,
        "seed": 3,
        "chunk_size": 6,
        "sensing": sensing,
    }


CHOICES = {
    "imu_part": {"dist": "choice", "values": ["mpu9250", "bmi088"], "weights": [1.0, 1.0]},
    "estimator": {"dist": "choice", "values": ["mekf", "complementary"]},
}


@pytest.mark.parametrize(
    ("sensing", "field", "why"),
    [
        (
            {"imu_part": {"dist": "choice", "values": ["mpu6000"]}},
            "sensing.imu_part.values[0]",
            "must be 'mpu9250', 'bmi088'",
        ),
        ({"estimator": "ukf"}, "sensing.estimator.values[0]", "must be 'truth', 'noisy-truth'"),
        (
            {"estimator": {"dist": "choice", "values": ["mekf", "position-ekf"]}},
            "sensing.estimator.values[1]",
            "needs a [sensors.fix]",
        ),
        ({"estimator": {"dist": "choice", "values": ["mekf", "mekf"]}}, "sensing.estimator", "values must differ"),
        (
            {"imu_part": {"dist": "choice", "values": ["bmi088"], "weights": [1.0, 2.0]}},
            "sensing.imu_part",
            "one per value",
        ),
        (
            {"imu_part": {"dist": "choice", "values": ["bmi088"], "weights": [0.0]}},
            "sensing.imu_part.weights[0]",
            "must be > 0",
        ),
        ({"grade": "bmi088"}, "sensing.grade", "unknown key 'grade'"),
    ],
)
def test_bad_choices_are_named(build_campaign, sensing: dict[str, Any], field: str, why: str) -> None:
    with pytest.raises(CampaignError) as err:
        build_campaign(sensing_data(**sensing))
    msg = str(err.value)
    assert msg.startswith(f"campaign sensing: {field}"), msg
    assert why in msg, msg
    assert isinstance(err.value, ConfigError)


def test_a_part_needs_the_scenarios_imus(build_campaign) -> None:
    data = sensing_data(imu_part="bmi088") | {"scenario": "paper-testbed-noisy-truth"}
    with pytest.raises(
        CampaignError, match=r"sensing\.imu_part = \['bmi088'\]: scenario paper-testbed-noisy-truth has no"
    ):
        build_campaign(data)


def test_choices_are_drawn_per_sample_and_build_the_chosen_vehicle(build_campaign) -> None:
    camp = build_campaign(sensing_data(**CHOICES))
    assert camp.spec.columns()[-2:] == ["imu_part", "estimator"]
    assert set(camp.variants) == {(p, e) for p in ("mpu9250", "bmi088") for e in ("mekf", "complementary")}
    draws = [sample_parameters(camp.spec, i) for i in range(40)]
    assert {d["imu_part"] for d in draws} == {"mpu9250", "bmi088"}
    assert {d["estimator"] for d in draws} == {"mekf", "complementary"}
    assert [sensing_key(camp.spec, i) for i in range(40)] == [(d["imu_part"], d["estimator"]) for d in draws]
    for i in range(6):
        p = draws[i]
        plant, _ = build_vehicle(camp, p, i)
        assert plant.estimator.name == p["estimator"]
        part = PARTS[p["imu_part"]]
        np.testing.assert_allclose(np.asarray(plant.suite.imus.has_mag), [part.mag is not None] * 2)
        # the scenario's field still reaches the chosen estimator's mag_ref
        np.testing.assert_allclose(np.asarray(plant.estimator.gains.mag_ref), np.asarray(plant.suite.imus.field))
    # a batch holds one choice
    one = [i for i in range(40) if sensing_key(camp.spec, i) == sensing_key(camp.spec, 0)][:3]
    assert build_chunk(camp, one).plants.estimator.name == draws[0]["estimator"]
    other = next(i for i in range(40) if sensing_key(camp.spec, i) != sensing_key(camp.spec, 0))
    with pytest.raises(ValueError, match=r"different \[sensing\] choices"):
        build_chunk(camp, [0, other])


def test_a_plain_string_is_always_that_value(build_campaign) -> None:
    camp = build_campaign(sensing_data(estimator="complementary"))
    assert {sample_parameters(camp.spec, i)["estimator"] for i in range(10)} == {"complementary"}


@pytest.mark.slow
def test_a_mixed_chunk_flies_each_choice_and_a_sample_reruns_bit_for_bit(build_campaign) -> None:
    """A chunk with both estimators: each row flew its own estimator (one batch per choice), and a sample re-run
    alone (a chunk of its copies) gives its row bit for bit."""
    camp = build_campaign(sensing_data(estimator=CHOICES["estimator"]))
    keys = [sensing_key(camp.spec, i) for i in range(6)]
    assert len(set(keys)) == 2, keys
    rows = run_chunk(camp, "lee", np.arange(6))
    assert rows["estimator"] == [k[0] for k in keys]
    assert all(s == "completed" for s in rows["status_name"])
    i = next(j for j in range(1, 6) if keys[j] != keys[0])
    again = rerun_sample(camp, "lee", i)
    assert compare_rows({k: v[i] for k, v in rows.items()}, again) == []
