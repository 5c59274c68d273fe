"""The scenario's world magnetic field reaches the estimators' ``mag_ref`` (one rule, in
:func:`quadctl.estimation.registry.make_estimator`): the field of ``[sensors.magnetic_field]`` unless
``[estimator] mag_ref`` is set, and the yaw estimate converges on the heading that field defines."""

from __future__ import annotations

import tomllib
from importlib import resources
from typing import Any

import numpy as np
import pytest
from estimation_streams import initial_state, make_stream, run_jit, tilt_yaw_error
from scipy.spatial.transform import Rotation

from quadctl.estimation import _common
from quadctl.estimation.registry import make_estimator, takes_gain
from quadctl.scenarios import compile_scenario
from quadctl.scenarios.schema import validate
from quadctl.sensors import magnetic_field

pytestmark = pytest.mark.filterwarnings("ignore:.*triangle inequality:UserWarning")

#: A field unlike the estimators' default (50 µT, 60°, pointing +y): weaker, 45° inclination, 30° declination.
FIELD = {"strength": 45.0, "inclination_deg": 45.0, "declination_deg": 30.0}
#: Estimators that read a magnetometer.
MAGNETIC = ("complementary", "madgwick", "mekf", "position-ekf")
DT = 0.01


def scenario_data(kind: str, **estimator: Any) -> dict[str, Any]:
    text = (resources.files("quadctl.scenarios") / "paper-testbed.toml").read_text(encoding="utf-8")
    data = tomllib.loads(text)
    data["sensors"]["magnetic_field"] = dict(FIELD)
    data["estimator"] = {"kind": kind, **estimator}
    if kind == "position-ekf":
        data["sensors"]["fix"] = {"preset": "mocap"}
    return data


def mag_ref(est: Any) -> np.ndarray:
    """The mag_ref an estimator uses (the position filter's is its attitude filter's)."""
    return np.asarray((est.attitude if hasattr(est, "attitude") else est).gains.mag_ref)


@pytest.mark.parametrize("kind", MAGNETIC)
def test_the_scenario_field_becomes_mag_ref(kind: str) -> None:
    sc = compile_scenario(validate(scenario_data(kind), "t"))
    field = np.asarray(magnetic_field(**FIELD))
    np.testing.assert_allclose(np.asarray(sc.plant.suite.imus.field), field, rtol=0, atol=1e-12)
    np.testing.assert_allclose(mag_ref(sc.plant.estimator), field, rtol=0, atol=1e-12)
    assert np.linalg.norm(field - np.asarray(_common.DEFAULT_MAG_REF)) > 10.0  # the test field is not the default


@pytest.mark.parametrize("kind", MAGNETIC)
def test_an_explicit_mag_ref_wins(kind: str) -> None:
    own = [10.0, 20.0, -30.0]
    sc = compile_scenario(validate(scenario_data(kind, mag_ref=own), "t"))
    np.testing.assert_allclose(mag_ref(sc.plant.estimator), own, rtol=0, atol=0)


def test_only_estimators_with_the_gain_take_it() -> None:
    from quadctl.estimation.registry import estimator_class

    assert [k for k in ("truth", "noisy-truth", *MAGNETIC) if takes_gain(estimator_class(k), "mag_ref")] == list(
        MAGNETIC
    )
    assert make_estimator("truth", mag_field=[1.0, 2.0, 3.0]) is not None  # no gain to give it: ignored


@pytest.mark.parametrize("kind", ["mekf", "complementary"])
def test_yaw_converges_on_the_scenario_field(kind: str) -> None:
    """Static vehicle at 40° yaw, estimator started at 0° yaw, magnetometers measuring the scenario's field: the
    scenario-built estimator's yaw error ends below 1°; the same estimator with the default mag_ref ends near the
    60° between the two fields' headings (what the scenario got before its field reached mag_ref)."""
    sc = compile_scenario(validate(scenario_data(kind), "t"))
    field = np.asarray(magnetic_field(**FIELD))
    R_true = Rotation.from_euler("ZYX", [40.0, 3.0, -2.0], degrees=True).as_matrix()
    R_guess = Rotation.from_euler("ZYX", [0.0, 3.0, -2.0], degrees=True).as_matrix()
    st = make_stream(1000, DT, seed=5, R0=R_true, mag_ref=field)
    x0 = initial_state(R_guess)
    yaw_end = {}
    for name, est in (("scenario", sc.plant.estimator), ("default", make_estimator(kind))):
        xs, _ = run_jit(est, x0, st.meas, DT)
        _, yaw = tilt_yaw_error(np.asarray(xs.R), st.R[1:])
        yaw_end[name] = float(np.degrees(yaw[-100:].max()))
    assert yaw_end["scenario"] < 1.0, yaw_end
    assert abs(yaw_end["default"] - 60.0) < 5.0, yaw_end
