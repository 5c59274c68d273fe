"""The sensor readings the estimator was given: recorded by the loop only when the plant has a sensor suite, kept
by SimResult's NPZ, logged per IMU as sensor_msgs/Imu + MagneticField in its own frame (REP-145), and read back
from every format equal to the result."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import jax
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag1 import Reader as BagReader
from rosbags.typesys import Stores, get_typestore
from test_logs import SUFFIXES, assert_same_run  # tests/logs is on sys.path (pytest prepend import mode)

from quadctl import frames, logs, results, sim
from quadctl.controllers.registry import make_controller
from quadctl.logs.flight import imu_mounts
from quadctl.logs.topics import READING_TOPICS, imu_topics
from quadctl.scenarios import load_scenario

pytestmark = pytest.mark.filterwarnings("ignore:.*triangle inequality:UserWarning")


@pytest.fixture(scope="module")
def written_sensed(synthetic_sensed, windy, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("sensed")
    return {s: logs.write(d / f"run{s}", synthetic_sensed, windy) for s in SUFFIXES}


def _decoded(path: Path, topics: list[str] | None = None) -> tuple[dict[str, list], dict[str, str]]:
    """Messages by topic of an MCAP log, decoded with mcap_ros2, and the schema name of each topic."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        msgs: dict[str, list] = {}
        for _s, c, _m, o in reader.iter_decoded_messages(topics=topics):
            msgs.setdefault(c.topic, []).append(o)
    assert summary is not None
    return msgs, {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}


def test_only_a_plant_with_a_suite_records_measurements(windy) -> None:
    """No sensor suite: the records are what they were (no "meas"); a suite: each period's readings."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plain = load_scenario("paper-mission").with_options(duration=0.01)
    for sc, has in ((plain, False), (windy.with_options(duration=0.01), True)):
        ctrl = make_controller("hover", sc.nominal)
        _, rec = jax.eval_shape(
            lambda c, p, sc=sc: sim.rollout(c, p, sc.trajectory, sc.x0, jax.random.PRNGKey(0), sc.timing),
            ctrl,
            sc.plant,
        )
        n = sc.timing.n_steps
        if not has:
            assert sorted(rec) == ["cmd", "ref", "status", "t", "x", "x_hat"]
            continue
        shapes = {k: (v.shape, v.dtype.name) for k, v in rec["meas"].items()}
        assert shapes == {
            "accel": ((n, 2, 3), "float64"),
            "gyro": ((n, 2, 3), "float64"),
            "mag": ((n, 2, 3), "float64"),
            "imu_valid": ((n, 2), "bool"),
            "mag_valid": ((n, 2), "bool"),
            "p_fix": ((n, 3), "float64"),
            "v_fix": ((n, 3), "float64"),
            "fix_valid": ((n,), "bool"),
        }


def test_npz_keeps_the_readings(synthetic_sensed, tmp_path: Path) -> None:
    path = synthetic_sensed.save(tmp_path / "run.npz")
    back = results.load(path)
    assert back == synthetic_sensed and back.readings == synthetic_sensed.readings
    with np.load(path) as z:
        assert {k for k in z.files if k.startswith("readings/")} == {f"readings/{k}" for k in results.READING_FIELDS}
    changed = dataclasses.replace(
        synthetic_sensed,
        readings=dataclasses.replace(synthetic_sensed.readings, gyro=synthetic_sensed.readings.gyro + 1e-9),
    )
    assert changed != back  # the comparison can fail


def test_a_decimated_file_keeps_the_held_readings(synthetic_sensed, windy, tmp_path: Path) -> None:
    """Every 3rd sample: a flag says a new sample came since the last kept one, so a log of the decimated result
    (messages at the flagged samples only, held in between) reads back as it."""
    rd = synthetic_sensed.readings
    dec = results.load(synthetic_sensed.save(tmp_path / "every3.npz", every=3))
    assert dec.n == 14 and dec.readings.accel.shape == (14, 2, 3)
    np.testing.assert_array_equal(dec.readings.accel, rd.accel[::3])
    k = np.arange(1, 14) * 3
    expect = [rd.fix_valid[j - 2 : j + 1].any() for j in k]
    np.testing.assert_array_equal(dec.readings.fix_valid, [rd.fix_valid[0], *expect])
    assert dec.readings.fix_valid.sum() > rd.fix_valid[::3].sum()  # not just every 3rd flag
    assert_same_run(results.load(logs.write(tmp_path / "every3.bag", dec, windy)), dec)  # held from its messages


@pytest.mark.slow
@pytest.mark.parametrize("suffix", SUFFIXES)
def test_every_format_reads_the_readings_back(written_sensed, synthetic_sensed, suffix: str) -> None:
    """Held values, new-sample flags, NaN before a sensor's first sample and for a missing magnetometer: all come
    back from the log's messages (or columns) as they were."""
    back = results.load(written_sensed[suffix])
    assert_same_run(back, synthetic_sensed)
    rd = back.readings
    assert np.isnan(rd.mag[:, 1]).all() and not rd.mag_valid[:, 1].any() and np.isnan(rd.p_fix[0]).all()
    bad = dataclasses.replace(back, readings=dataclasses.replace(rd, imu_valid=~rd.imu_valid))
    with pytest.raises(AssertionError):
        assert_same_run(bad, synthetic_sensed)


def test_imu_messages_follow_rep145(written_sensed, synthetic_sensed, windy) -> None:
    """Per IMU: its own frame, one message per new sample at its sample time, SI units (the field in tesla), no
    orientation (covariance[0] = −1), the white noise as covariance; /tf_static holds each IMU's mounting."""
    msgs, types = _decoded(written_sensed[".mcap"])
    for topic, (msgtype, _) in READING_TOPICS.items():
        if "<i>" not in topic:
            assert types[topic] == msgtype, topic
    rd, t = synthetic_sensed.readings, synthetic_sensed.t
    mounts = imu_mounts(windy)
    assert [m.has_mag for m in mounts] == [True, False] and imu_topics(1)[1] not in types
    for i, m in enumerate(mounts):
        data, mag = imu_topics(i)
        assert types[data] == READING_TOPICS["/imu_<i>/data"][0]
        imu = msgs[data]
        k = np.flatnonzero(rd.imu_valid[:, i])
        assert len(imu) == k.size and {x.header.frame_id for x in imu} == {f"imu_{i}"}
        stamps = [x.header.stamp.sec * 10**9 + x.header.stamp.nanosec for x in imu]
        np.testing.assert_array_equal(stamps, np.round(t[k] * 1e9).astype(np.int64))  # ns, at the sample times
        np.testing.assert_array_equal(
            [[x.angular_velocity.x, x.angular_velocity.y, x.angular_velocity.z] for x in imu], rd.gyro[k, i]
        )
        assert all(x.orientation_covariance[0] == -1.0 for x in imu)
        np.testing.assert_allclose(np.diag(np.reshape(imu[0].angular_velocity_covariance, (3, 3))), m.sigma_gyro**2)
        if m.has_mag:
            k = np.flatnonzero(rd.mag_valid[:, i])
            field = np.array([[x.magnetic_field.x, x.magnetic_field.y, x.magnetic_field.z] for x in msgs[mag]])
            np.testing.assert_allclose(field, rd.mag[k, i] * 1e-6, rtol=1e-15)
    (tf,) = msgs["/tf_static"]
    assert [(x.header.frame_id, x.child_frame_id) for x in tf.transforms] == [
        ("base_link", "imu_0"),
        ("base_link", "imu_1"),
    ]
    for x, m in zip(tf.transforms, mounts, strict=True):
        q = x.transform.rotation
        np.testing.assert_allclose(frames.from_ros_quaternion(np.array([q.x, q.y, q.z, q.w])), m.R_mount, atol=1e-15)
        tr = x.transform.translation
        np.testing.assert_allclose([tr.x, tr.y, tr.z], m.r_mount, atol=0)
    fix = msgs["/fix/position"]
    assert len(fix) == rd.fix_valid.sum() and fix[0].header.frame_id == "world"
    assert list(msgs["/encoders"][0].name) == ["gimbal_roll", "gimbal_pitch", "gimbal_yaw"]


def test_bag_has_the_readings_with_noetic_definitions(written_sensed, synthetic_sensed) -> None:
    noetic = get_typestore(Stores.ROS1_NOETIC)
    with BagReader(written_sensed[".bag"]) as reader:
        conns = {c.topic: c for c in reader.connections}
        imu = conns["/imu_0/data"]
        assert (imu.msgtype, imu.digest) == ("sensor_msgs/msg/Imu", noetic.generate_msgdef(imu.msgtype)[1])
        assert conns["/tf_static"].ext.latching == 1
        msgs = [
            noetic.deserialize_ros1(raw, c.msgtype) for c, _, raw in reader.messages(connections=[conns["/imu_1/data"]])
        ]
    k = np.flatnonzero(synthetic_sensed.readings.imu_valid[:, 1])
    assert [m.header.seq for m in msgs] == list(range(k.size))
    np.testing.assert_array_equal([m.linear_acceleration.z for m in msgs], synthetic_sensed.readings.accel[k, 1, 2])


def test_a_result_needs_the_scenario_it_was_flown_on(synthetic_sensed, mission, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="readings of 2 IMU"):
        logs.write(tmp_path / "run.csv", synthetic_sensed, mission)
    assert not list(tmp_path.iterdir())


def test_table_columns_of_the_readings(written_sensed) -> None:
    import pandas as pd

    df = pd.read_csv(written_sensed[".csv"], comment="#")
    for c in (
        "imu_0_accel_x_m_s2",
        "imu_1_gyro_z_rad_s",
        "imu_0_mag_y_uT",
        "imu_1_valid",
        "fix_p_x_m",
        "fix_valid",
        "encoder_yaw_deg",
    ):
        assert c in df.columns, c
    assert df["imu_1_mag_x_uT"].isna().all() and set(df["imu_1_valid"]) == {0.0, 1.0}


@pytest.mark.slow
def test_flown_readings_are_the_sensors_in_their_frames(flown) -> None:
    """The flown log's readings are each IMU's, in its frame: IMU 0 (upside down and turned about z) reads −g on
    its z axis at hover, its gyro is R_mᵀ ω plus the scenario's bias (in the IMU's axes), its field R_mᵀ Rᵀ m_w;
    turned into the body by /tf_static's mounting the accelerometer agrees with /imu/ideal's specific force."""
    r = results.load(flown["npz"])
    sc = flown["scenario"]
    assert r.readings.imu_valid.sum(0).tolist() == [r.n, r.n // 5]  # 1 kHz and 200 Hz
    msgs, _ = _decoded(flown["mcap"], ["/tf_static", "/imu_0/data", "/imu_0/mag", "/imu/ideal"])
    (tf,) = msgs["/tf_static"]
    q = tf.transforms[0].transform.rotation
    R_m = frames.from_ros_quaternion(np.array([q.x, q.y, q.z, q.w]))
    vec = lambda ms, f: np.array([[getattr(m, f).x, getattr(m, f).y, getattr(m, f).z] for m in ms])  # noqa: E731
    accel, gyro = vec(msgs["/imu_0/data"], "linear_acceleration"), vec(msgs["/imu_0/data"], "angular_velocity")
    assert accel[:, 2].mean() < -9.0  # upside down
    ideal = vec(msgs["/imu/ideal"], "linear_acceleration")
    np.testing.assert_allclose((accel @ R_m.T).mean(0), ideal.mean(0), atol=0.05)
    lag = round(2.9e-3 / sc.timing.control_dt)  # the MPU-9250 gyro's group delay [control periods]
    np.testing.assert_allclose((gyro[lag:] - r.omega[:-lag] @ R_m).mean(0), [0.01, -0.02, 0.005], atol=1e-3)
    field = vec(msgs["/imu_0/mag"], "magnetic_field") * 1e6
    k = np.flatnonzero(r.readings.mag_valid[:, 0])
    m_body = np.einsum("nji,j->ni", r.R[k], np.asarray(sc.plant.suite.imus.field))
    np.testing.assert_allclose(field @ R_m.T, m_body, atol=3.5)  # µT: 0.6 µT noise, 0.15 µT steps, 300 values
    assert np.abs(field - m_body).max() > 20.0  # the raw field is not in the body frame
