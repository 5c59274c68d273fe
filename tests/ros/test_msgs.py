"""The testbed's IMU messages carry a sensor suite's readings to the controller unchanged: per IMU, in its own frame,
with held samples and a missing attitude solution marked by ROS's covariance −1 (needs rospy's message classes)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from quadctl.node import GimbalRig
from quadctl.ros.setup import GraphSettings, build_scenario, esc_for

pytestmark = pytest.mark.ros


@pytest.mark.parametrize("scenario", ["paper-testbed", "paper-testbed-noisy-truth"])
def test_imu_messages_round_trip_a_reading(ros, scenario):
    from quadctl.ros import msgs

    sc = build_scenario(GraphSettings(scenario=scenario, duration=0.1))
    r = GimbalRig(sc, esc_for(sc)).reading()
    names = msgs.imu_names(sc.plant.suite)
    assert len(names) == r.n_imu and names == (("imu",) if sc.plant.suite is None else ("imu0", "imu1"))
    if r.n_imu == 2:  # a held accelerometer/gyro sample on IMU 0, a held magnetometer sample on IMU 1
        r = dataclasses.replace(r, imu_valid=np.array([False, True]), mag_valid=np.array([True, False]))
    stamp = msgs.rospy.Time.from_sec(1.25)
    imus = [msgs.imu_msg(r, i, n, stamp) for i, n in enumerate(names)]
    mags = [msgs.mag_msg(r, i, n, stamp) for i, n in enumerate(names)]
    back = msgs.sample_of(imus, mags, msgs.joints_msg(r, stamp))
    want = r.sample()
    assert back.t == 1.25
    for name in ("gyro", "accel", "Omega", "imu_valid", "mag_valid"):
        np.testing.assert_array_equal(getattr(back, name), getattr(want, name), err_msg=name)
    np.testing.assert_allclose(back.mag, want.mag, rtol=1e-15, atol=0)  # µT → T → µT
    if sc.plant.suite is None:
        np.testing.assert_array_equal(back.q, want.q)
        assert imus[0].header.frame_id == msgs.BODY_FRAME
    else:
        assert np.all(np.isnan(back.q)) and imus[0].orientation_covariance[0] == msgs.NO_DATA
        assert [m.header.frame_id for m in imus] == list(names)


def test_real_time_ground_station_sends_each_change_and_its_hold_is_the_schedule(ros):
    from quadctl.node import schedule
    from quadctl.ros.ground_station_node import changes

    sc = build_scenario(GraphSettings(duration=30.0))
    q = schedule(sc, sc.timing.n_steps)
    sent = changes(q)
    assert sent[0] == 0 and len(sent) < len(q) // 100  # the paper's schedule is piecewise constant
    held = np.array([q[sent[np.searchsorted(sent, k, side="right") - 1]] for k in range(len(q))])
    np.testing.assert_array_equal(held, q)  # the newest command sent is the one in effect, at every sample
    smooth = np.random.default_rng(0).normal(size=(50, 4))
    assert changes(smooth) == list(range(50))
    assert changes(np.ones((5, 4))) == [0]
