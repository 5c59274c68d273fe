"""Fixtures of the log tests: a synthetic result with random attitudes (cheap, no flight) and one real 1 s flight
written by the CLI (``flown``, slow: it compiles a closed loop)."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadctl.results import Readings, SimResult
from quadctl.scenarios import Scenario, load_scenario
from quadctl.sim import ExitStatus

#: The scenario both fixtures use: the paper's mission has motor lag, drag, CoM/CoP offsets, gusts and turbulence.
SCENARIO = "paper-mission"
#: Seconds of the ``mission`` fixture.
FLOWN_S = 1.0


@pytest.fixture(scope="session")
def mission() -> Scenario:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_scenario(SCENARIO).with_options(duration=FLOWN_S)


@pytest.fixture(scope="session")
def synthetic(mission: Scenario) -> SimResult:
    """40 samples of random states, references and commands (random attitudes everywhere), internals of several
    shapes and dtypes, a nested key and one that needs renaming for ROS."""
    rng = np.random.default_rng(20240611)
    n = 40
    rot = lambda: Rotation.random(n, random_state=rng).as_matrix()  # noqa: E731
    v3 = lambda s=1.0: s * rng.standard_normal((n, 3))  # noqa: E731
    R, R_c = rot(), rot()
    eul = lambda M: np.degrees(Rotation.from_matrix(M).as_euler("ZYX")[:, ::-1])  # noqa: E731
    return SimResult(
        scenario=SCENARIO,
        controller="adsc",
        seed=7,
        status=ExitStatus.CRASHED,
        t_end=0.0405,
        message="stopped at t = 0.041 s: crashed",
        phases=(("climb", 0.0, 0.02), ("cruise", 0.02, 0.04)),
        attitude_only=False,
        t=np.arange(n) / 1000.0,
        p=v3(10.0),
        v=v3(),
        R=R,
        omega=v3(),
        Omega=rng.uniform(10, 110, (n, 4)),
        p_d=v3(10.0),
        v_d=v3(),
        a_d=v3(),
        psi_d=rng.uniform(-3, 3, n),
        R_ref=rot(),
        R_c=R_c,
        omega_cmd=rng.uniform(10, 110, (n, 4)),
        u=rng.standard_normal((n, 4)) * 1e4,
        euler=eul(R),
        euler_c=eul(R_c),
        internals={
            "e_R": v3(),
            "R_d": rot(),
            "W_v_norm": rng.standard_normal(n),
            "adapt/theta": rng.standard_normal((n, 2)),
            "count": np.arange(n, dtype=np.int32),
        },
    )


#: A short hover in wind, flown by ``flown``: airborne from t = 0 with a tilted start, motor lag, drag, CoM/CoP
#: offsets, turbulence and a gust, so every derived series of the log is non-trivial. Its sensor suite (read by
#: the ``truth`` estimator: the controller flies on the true state, so the physics is that of a run without one)
#: gives the log readings of two IMUs: an MPU-9250 turned upside down and about z, with a magnetometer and a
#: gyro bias, and a BMI088 slower than the loop, without one; a fix that drops samples; encoders.
WINDY = """\
name = "logs-windy-hover"
description = "Hover at 1 m in turbulence and a gust (tests/logs)."
kind = "hover"
duration = 1.0

[plant.true]
mass_scale = 1.1
K_b_scale = 0.9

[disturbances]
motor_lag = 0.02
com_offset = [0.005, -0.005, 0.0]
cp_offset = [0.0, 0.0, 0.03]
drag_CDA = [0.08, 0.08, 0.12]

[[disturbances.gusts]]
t0 = 0.2
duration = 0.5
amplitude = [3.0, -2.0, 0.5]

[disturbances.turbulence]
kind = "sines"
a = [0.25, 0.15, 0.10]
f = [1.3, 3.7, 9.1]
phi = [0.3, 1.1, 2.0]
axis_phase = 1.7
t_on = 0.0
t_off = 10.0

[trajectory]
point = [0.0, 0.0, 1.0]

[initial]
position = [0.0, 0.0, 1.0]
euler_deg = [5.0, -3.0, 10.0]

[[sensors.imu]]
part = "mpu9250"
rotation_deg = [180.0, 0.0, 90.0]
lever_arm = [0.03, 0.0, 0.05]
gyro_bias = [0.01, -0.02, 0.005]

[[sensors.imu]]
part = "bmi088"
rate = 200.0
lever_arm = [-0.03, 0.01, 0.0]

[sensors.fix]
preset = "mocap"
rate = 50.0
dropout = 0.3

[sensors.encoders]
rate = 100.0

[estimator]
kind = "truth"
"""


@pytest.fixture(scope="session")
def flown(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """``quadctl simulate windy.toml -c hover --out DIR --log DIR/run.mcap``: exit code, paths, scenario."""
    from quadctl.cli import main

    d = tmp_path_factory.mktemp("flown")
    toml = d / "windy.toml"
    toml.write_text(WINDY, encoding="utf-8")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main(
            ["simulate", str(toml), "-c", "hover", "--no-progress", "--out", str(d), "--log", str(d / "run.mcap")]
        )
        sc = load_scenario(toml)
    return {"code": code, "npz": d / "logs-windy-hover-hover.npz", "mcap": d / "run.mcap", "scenario": sc}


@pytest.fixture(scope="session")
def windy(tmp_path_factory: pytest.TempPathFactory) -> Scenario:
    """The scenario of ``flown`` (:data:`WINDY`), compiled, not flown."""
    toml = tmp_path_factory.mktemp("windy") / "windy.toml"
    toml.write_text(WINDY, encoding="utf-8")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_scenario(Path(toml))


def held(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``values`` (N, ...) held from each valid sample to the next, NaN before the first (as the loop holds them)."""
    last = np.maximum.accumulate(np.where(valid, np.arange(valid.shape[0]), -1))
    out = values[np.maximum(last, 0)].astype(float)
    out[last < 0] = np.nan
    return out


@pytest.fixture(scope="session")
def synthetic_sensed(synthetic: SimResult) -> SimResult:
    """``synthetic`` with random sensor readings of :data:`WINDY`'s suite: IMU 0 every period with a magnetometer
    every 5th, IMU 1 every other period without one, a fix whose first sample is lost, encoders."""
    rng = np.random.default_rng(20261217)
    n = synthetic.n
    k = np.arange(n)
    imu_valid = np.stack([np.ones(n, dtype=bool), k % 2 == 0], 1)
    mag_valid = np.stack([k % 5 == 0, np.zeros(n, dtype=bool)], 1)
    fix_valid = (rng.uniform(size=n) > 0.3) & (k > 0)
    per_imu = lambda v, ok: np.stack([held(v[:, i], ok[:, i]) for i in range(2)], 1)  # noqa: E731
    readings = Readings(
        accel=per_imu(rng.standard_normal((n, 2, 3)) * 10, imu_valid),
        gyro=per_imu(rng.standard_normal((n, 2, 3)), imu_valid),
        mag=per_imu(rng.standard_normal((n, 2, 3)) * 50, mag_valid),
        imu_valid=imu_valid,
        mag_valid=mag_valid,
        p_fix=held(rng.standard_normal((n, 3)) * 10, fix_valid),
        v_fix=held(rng.standard_normal((n, 3)), fix_valid),
        fix_valid=fix_valid,
        encoders=rng.uniform(-35, 35, (n, 3)),
    )
    return dataclasses.replace(synthetic, readings=readings)
