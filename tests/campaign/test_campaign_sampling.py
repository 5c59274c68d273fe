"""Per-sample seeds and sampled vehicles: a sample depends only on (seed, index, its distributions)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadctl import so3
from quadctl.campaign import build_chunk, build_vehicle, noise_seed, sample_parameters


def test_a_sample_drawn_alone_equals_the_same_sample_in_a_chunk(tiny) -> None:
    chunk = build_chunk(tiny, [5, 2, 9, 5])
    assert chunk.params[0] == sample_parameters(tiny.spec, 5) == chunk.params[3]
    assert chunk.params[1] == sample_parameters(tiny.spec, 2)
    assert chunk.seeds.tolist() == [noise_seed(7, i) for i in (5, 2, 9, 5)]
    # a repeated sample is the same vehicle, bit for bit, in every leaf
    for leaf in (chunk.plants.params.m, chunk.plants.params.J, chunk.plants.dist.gusts.V_m, chunk.x0s.R):
        a = np.asarray(leaf)
        assert a[0].tobytes() == a[3].tobytes()
        assert a[0].tobytes() != a[1].tobytes()


def test_samples_differ_and_depend_on_the_campaign_seed(tiny, tiny_data, build_campaign) -> None:
    a = [sample_parameters(tiny.spec, i)["mass_scale"] for i in range(10)]
    assert len(set(a)) == 10
    tiny_data["seed"] = 8
    other = build_campaign(tiny_data)
    assert sample_parameters(other.spec, 0)["mass_scale"] != a[0]
    assert len({noise_seed(7, i) for i in range(100)} | {noise_seed(8, i) for i in range(100)}) == 200


def test_adding_a_parameter_leaves_the_others_unchanged(tiny, tiny_data, build_campaign) -> None:
    tiny_data["uncertainty"]["K_d_scale"] = {"dist": "uniform", "low": 0.8, "high": 1.2}
    more = build_campaign(tiny_data)
    for i in range(5):
        old, new = sample_parameters(tiny.spec, i), sample_parameters(more.spec, i)
        assert set(new) - set(old) == {"K_d_scale"}
        assert all(new[k] == v for k, v in old.items())


def test_draws_stay_in_their_support(tiny) -> None:
    from scipy import stats  # imported here: 1.6 s of every pytest-xdist worker's collection

    draws = [sample_parameters(tiny.spec, i) for i in range(300)]
    mass = np.array([d["mass_scale"] for d in draws])
    jxy = np.array([d["J_xy"] for d in draws])
    lag = np.array([d["motor_lag"] for d in draws])
    assert mass.min() >= 0.8 and mass.max() < 1.3
    assert jxy.min() >= -1e-3 and jxy.max() <= 1e-3 and abs(np.mean(jxy)) < 1e-4
    assert lag.min() >= 0.005 and lag.max() < 0.05
    # log-uniform: log(lag) is uniform
    assert stats.kstest((np.log(lag) - math.log(0.005)) / math.log(10.0), "uniform").pvalue > 1e-3
    ang = np.array([d["att0_angle_deg"] for d in draws])
    assert ang.min() >= 0.0 and ang.max() < 40.0


@pytest.mark.slow
def test_uniform_so3_has_the_haar_angle_distribution(tiny_data, build_campaign) -> None:
    from scipy import stats  # imported here: 1.6 s of every pytest-xdist worker's collection

    tiny_data["initial_attitude"] = {"kind": "uniform_so3"}
    tiny_data["scenario"] = "hover"
    for k in ("gust_scale", "gust_azimuth_deg"):
        del tiny_data["uncertainty"][k]
    c = build_campaign(tiny_data)
    theta = np.radians([sample_parameters(c.spec, i)["att0_angle_deg"] for i in range(2000)])
    # Haar measure on SO(3): P(angle ≤ θ) = (θ − sin θ)/π
    assert stats.kstest(theta, lambda t: (t - np.sin(t)) / np.pi).pvalue > 1e-3


def test_the_vehicle_carries_the_sampled_values(tiny) -> None:
    p = sample_parameters(tiny.spec, 3)
    plant, x0 = build_vehicle(tiny, p, 3)
    sc = tiny.scenario
    assert float(plant.params.m) == pytest.approx(float(sc.nominal.m) * p["mass_scale"], rel=1e-15)
    assert float(plant.params.J[0, 1]) == pytest.approx(p["J_xy"], abs=1e-18)
    assert float(plant.dist.tau_m) == p["motor_lag"]
    V0, V = np.asarray(sc.plant.dist.gusts.V_m)[0], np.asarray(plant.dist.gusts.V_m)[0]
    assert np.linalg.norm(V) == pytest.approx(np.linalg.norm(V0) * p["gust_scale"])
    assert math.degrees(math.atan2(V[1], V[0])) == pytest.approx(p["gust_azimuth_deg"])
    assert float(plant.sensors.sigma_p) == p["sigma_p"] and plant.sensors.noisy
    assert float(so3.geodesic_angle(sc.x0.R, x0.R)) == pytest.approx(math.radians(p["att0_angle_deg"]), abs=1e-12)
    assert float(x0.omega[0]) == p["omega0_x"]
    # everything else stays as in the scenario
    assert np.array_equal(np.asarray(plant.dist.C_DA), np.asarray(sc.plant.dist.C_DA))
    assert float(plant.params.K_b) == float(sc.plant.params.K_b)  # [plant.true] K_b_scale = 0.9 kept
