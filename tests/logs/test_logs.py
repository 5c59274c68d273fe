"""Flight logs: written by quadctl, read back with the official readers (mcap + mcap_ros2, rosbags), equal to the
result to 1e-12; schemas that validate; atomic writes; ``--log`` errors before any work."""

from __future__ import annotations

import dataclasses
import json
import os
import warnings
from pathlib import Path

import jax
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag1 import Reader as BagReader
from rosbags.typesys import Stores, get_typestore

from quadctl import logs, results
from quadctl.cli import EXIT_ERROR, main
from quadctl.errors import ConfigError
from quadctl.logs import _wire
from quadctl.logs.flight import IDEAL_IMU, imu_channel, scenario_toml
from quadctl.logs.topics import META_TOPIC, READING_TOPICS, SCENARIO_TOPIC, TOPICS
from quadctl.results import ARRAY_FIELDS, SimResult
from quadctl.scenarios import load_scenario

pytestmark = pytest.mark.filterwarnings("ignore:.*triangle inequality:UserWarning")

SUFFIXES = (".mcap", ".bag", ".parquet", ".csv")


def assert_same_run(a: SimResult, b: SimResult, atol: float = 1e-12) -> None:
    """Every time series, internal and sensor reading of ``a`` equals ``b``'s to ``atol`` (same shapes and dtypes;
    NaN where the other has NaN), and the metadata is equal."""
    for k in ARRAY_FIELDS:
        x, y = getattr(a, k), getattr(b, k)
        assert x.shape == y.shape, k
        np.testing.assert_allclose(x, y, atol=atol, rtol=0, err_msg=k)
    assert a.internals.keys() == b.internals.keys()
    for k in a.internals:
        assert a.internals[k].dtype == b.internals[k].dtype, k
        np.testing.assert_allclose(a.internals[k], b.internals[k], atol=atol, rtol=0, err_msg=k)
    for k in ("scenario", "controller", "seed", "status", "t_end", "message", "phases", "attitude_only"):
        assert getattr(a, k) == getattr(b, k), k
    assert (a.readings is None) == (b.readings is None)
    if a.readings is not None:
        ra, rb = a.readings.arrays(), b.readings.arrays()
        assert ra.keys() == rb.keys()
        for k in ra:
            assert ra[k].shape == rb[k].shape and ra[k].dtype == rb[k].dtype, k
            np.testing.assert_allclose(ra[k], rb[k], atol=atol, rtol=0, err_msg=f"readings.{k}")


@pytest.fixture(scope="module")
def written(synthetic, mission, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("logs")
    return {
        s: logs.write(d / f"run{s}", synthetic, mission, label="adsc-x", overrides={"K_R": [1.0, 2.0, 3.0]})
        for s in SUFFIXES
    }


@pytest.mark.slow
@pytest.mark.parametrize("suffix", SUFFIXES)
def test_every_format_reads_back_as_the_result(written, synthetic, suffix: str) -> None:
    back = results.load(written[suffix])
    assert_same_run(back, synthetic)
    assert back.status.name == "CRASHED" and back.phases == synthetic.phases


def test_a_perturbed_log_is_not_equal(written, synthetic) -> None:
    """The comparison can fail: a result read back and then changed is caught."""
    back = results.load(written[".mcap"])
    back.R[3] = back.R[3] @ np.array([[1.0, 0, 0], [0, np.cos(1e-9), -np.sin(1e-9)], [0, np.sin(1e-9), np.cos(1e-9)]])
    with pytest.raises(AssertionError):
        assert_same_run(back, synthetic, atol=1e-12)


def _mcap_messages(path: Path) -> tuple[list, dict[str, dict[str, str]]]:
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        decoded = list(reader.iter_decoded_messages())
    assert summary is not None
    return [summary, decoded], meta


def test_mcap_schemas_validate_and_decode(written, synthetic, mission) -> None:
    (summary, decoded), meta = _mcap_messages(written[".mcap"])
    assert summary.channels and all(c.schema_id in summary.schemas for c in summary.channels.values())
    for schema in summary.schemas.values():
        assert schema.encoding == "ros2msg" and schema.data
    topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    for topic, (msgtype, _what) in TOPICS.items():
        if "<" not in msgtype:
            assert topics[topic] == msgtype  # the standard names Foxglove and PlotJuggler know
    assert topics["/controller/internals"] == "quadctl_msgs/msg/AdscInternals"
    schema = {s.name: s.data.decode() for s in summary.schemas.values()}
    assert "geometry_msgs/Vector3 velocity         # m/s, v_d" in schema["quadctl_msgs/msg/Reference"]  # units kept
    assert "float64[9] r_d  # R_d, shape (3, 3)" in schema["quadctl_msgs/msg/AdscInternals"]
    # every message of every channel decodes with mcap_ros2's decoder
    counts: dict[str, int] = {}
    for _schema, channel, _msg, obj in decoded:
        assert obj is not None
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts == {t: (1 if t in (META_TOPIC, SCENARIO_TOPIC) else synthetic.n) for t in topics}
    imu = [o for _, c, _, o in decoded if c.topic == "/imu/ideal"]
    np.testing.assert_allclose(
        [[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z] for m in imu], synthetic.omega, atol=1e-15
    )
    tf = next(o for _, c, _, o in decoded if c.topic == "/tf")
    assert [t.child_frame_id for t in tf.transforms] == ["base_link", "base_link_ref", "base_link_cmd"]
    assert tf.transforms[0].header.frame_id == "world"
    # metadata: enough to know what the run was
    info = json.loads(meta["quadctl"]["json"])
    assert info["quadctl_version"] == meta["quadctl"]["quadctl_version"] != ""
    assert (info["controller"], info["label"], info["seed"]) == ("adsc", "adsc-x", 7)
    assert info["overrides"] == {"K_R": [1.0, 2.0, 3.0]}
    assert info["imu"] == imu_channel(mission.plant) and info["imu"].startswith(IDEAL_IMU)
    assert info["scenario_spec"]["duration"] == 1.0
    assert info["sensors"]["sigma_p"] == float(mission.plant.sensors.sigma_p)
    assert meta["scenario"]["toml"] == scenario_toml(mission) and "[[disturbances.gusts]]" in meta["scenario"]["toml"]


def test_bag_definitions_are_rosbags_own(written, synthetic) -> None:
    """The bag's standard types carry Noetic's definitions and digests, and decode with an untouched Noetic type
    store; the custom ones decode with the definitions stored in the bag."""
    noetic = get_typestore(Stores.ROS1_NOETIC)
    with BagReader(written[".bag"]) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert set(conns) == {*TOPICS, META_TOPIC, SCENARIO_TOPIC}
        pose = conns["/pose"]
        assert (pose.msgtype, pose.digest) == ("geometry_msgs/msg/PoseStamped", noetic.generate_msgdef(pose.msgtype)[1])
        msgs = [noetic.deserialize_ros1(raw, c.msgtype) for c, _, raw in reader.messages(connections=[pose])]
        assert conns[META_TOPIC].ext.latching == 1
        assert "# rad/s, rotor speed commands" in conns["/command"].msgdef.data
    np.testing.assert_allclose(
        [[m.pose.position.x, m.pose.position.y, m.pose.position.z] for m in msgs], synthetic.p, atol=0
    )
    assert [m.header.seq for m in msgs] == list(range(synthetic.n))


def test_table_columns_have_units(written) -> None:
    import pandas as pd

    df = pd.read_csv(written[".csv"], comment="#")
    pq = pd.read_parquet(written[".parquet"])
    assert list(df.columns) == list(pq.columns)
    for c in (
        "t_s",
        "p_x_m",
        "v_z_m_s",
        "a_d_y_m_s2",
        "omega_x_rad_s",
        "Omega_4_rad_s",
        "q_w",
        "roll_deg",
        "wind_x_m_s",
        "d_torque_z_Nm",
        "ctrl_adapt_theta_1",
    ):
        assert c in df.columns
    assert np.array_equal(df.to_numpy(), pq.to_numpy())


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_a_failed_write_leaves_no_file(
    tmp_path: Path, synthetic, mission, monkeypatch: pytest.MonkeyPatch, suffix: str
) -> None:
    """Atomic: the previous file stays as it was and no temporary is left when a writer fails half-way."""
    from quadctl.logs import table

    target = tmp_path / f"run{suffix}"
    target.write_bytes(b"previous")

    def boom(*args: object, **kwargs: object) -> None:
        raise RuntimeError("disk full")

    monkeypatch.setattr(_wire, "serialize", boom)
    monkeypatch.setattr(np, "savetxt", boom)
    import pyarrow.parquet

    monkeypatch.setattr(pyarrow.parquet, "write_table", boom)
    assert table is not None
    with pytest.raises(RuntimeError, match="disk full"):
        logs.write(target, synthetic, mission)
    assert target.read_bytes() == b"previous"
    assert os.listdir(tmp_path) == [target.name]


def test_not_a_log(tmp_path: Path) -> None:
    for suffix in SUFFIXES:
        p = tmp_path / f"junk{suffix}"
        p.write_bytes(b"junk, not a log\n1,2\n")
        with pytest.raises(ConfigError, match="log file"):
            results.load(p)
    with pytest.raises(ConfigError, match="file not found"):
        results.load(tmp_path / "absent.mcap")


def test_recording_names_one_log_per_run(tmp_path: Path, synthetic, mission) -> None:
    with logs.recording(directory=tmp_path, suffix=".csv") as rec:
        logs.record_run(synthetic, mission)
        logs.record_run(synthetic, mission)
        with logs.labelled("adsc-tuned"):
            logs.record_run(synthetic, mission)
    assert logs.record_run(synthetic, mission) is None  # outside a recording nothing is written
    names = [p.name for p in rec.written]
    assert names == ["paper-mission-adsc.csv", "paper-mission-adsc-2.csv", "paper-mission-adsc-tuned.csv"]
    assert sorted(os.listdir(tmp_path)) == sorted(names)
    with logs.recording(file=tmp_path / "one.csv"), pytest.raises(ConfigError, match="takes one run"):
        logs.record_run(synthetic, mission)
        logs.record_run(synthetic, mission)


# ------------------------------------------------------------------------------------------------------------
# the CLI's --log
# ------------------------------------------------------------------------------------------------------------


def _no_work(*args: object, **kwargs: object) -> None:
    raise AssertionError("a simulation started before --log was checked")


@pytest.mark.parametrize(
    ("target", "message"),
    [
        ("run.txt", "must end in one of .mcap, .bag, .parquet, .csv"),
        ("file/run.mcap", "cannot be written: "),  # 'file' is a regular file
        ("", "is a directory"),
    ],
)
def test_simulate_bad_log_exits_2_before_any_work(
    tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch, target: str, message: str
) -> None:
    from quadctl import experiments

    monkeypatch.setattr(experiments, "simulate", _no_work)
    (tmp_path / "file").write_text("x")
    path = str(tmp_path / target) if target else str(tmp_path)
    assert main(["simulate", "hover", "--log", path]) == EXIT_ERROR
    err = capsys.readouterr().err
    assert err.startswith(f"error: --log = {path!r}: ") and message in err and "Traceback" not in err


def test_reproduce_bad_log_exits_2_before_any_work(tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch) -> None:
    from quadctl.experiments import report

    monkeypatch.setattr(report, "reproduce", _no_work)
    (tmp_path / "file").write_text("x")
    assert main(["reproduce", "--log", str(tmp_path / "file")]) == EXIT_ERROR
    assert "--log = " in capsys.readouterr().err
    assert main(["reproduce", "--log", str(tmp_path / "file" / "sub")]) == EXIT_ERROR
    assert "cannot be written" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------------------------
# a real flight through the CLI
# ------------------------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_flown_logs_equal_the_npz(flown, tmp_path: Path) -> None:
    """MCAP (written by ``simulate --log``) and bag files read back with the official readers equal the NPZ."""
    assert flown["code"] == 0
    npz = results.load(flown["npz"])
    sc = flown["scenario"]
    assert npz.n == round(sc.duration / sc.timing.control_dt)
    assert npz.readings is not None and npz.readings.n_imu == 2  # the readings come back too (assert_same_run)
    assert_same_run(results.load(flown["mcap"]), npz)
    bag = logs.write(tmp_path / "run.bag", npz, sc)
    assert_same_run(results.load(bag), npz)


@pytest.mark.slow
def test_flown_log_holds_the_physics(flown) -> None:
    """The logged IMU specific force is R^T(v̇ + g e3) of the logged velocity (finite differences), the wind is
    the scenario's gust plus turbulence, and the drag shows in /disturbance."""
    with open(flown["mcap"], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        msgs: dict[str, list] = {}
        for _s, c, _m, o in reader.iter_decoded_messages(topics=["/imu/ideal", "/disturbance"]):
            msgs.setdefault(c.topic, []).append(o)
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    assert "logs-windy-hover" in meta["scenario"]["toml"]
    r = results.load(flown["npz"])
    sc = flown["scenario"]
    a = np.gradient(r.v, sc.timing.control_dt, axis=0)[5:-5]
    sf = np.einsum("nji,nj->ni", r.R[5:-5], a + np.array([0.0, 0.0, 9.81]))
    imu = np.array(
        [[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z] for m in msgs["/imu/ideal"]]
    )
    assert np.abs(sf - [0, 0, 9.81]).max() > 0.1  # the vehicle does accelerate
    np.testing.assert_allclose(imu[5:-5], sf, atol=5e-3)
    wind = np.array([[m.wind.x, m.wind.y, m.wind.z] for m in msgs["/disturbance"]])
    np.testing.assert_allclose(wind, np.asarray(jax.vmap(sc.plant.dist.wind)(r.t)), atol=1e-12)
    assert np.abs(wind[r.t > 0.4, 0]).max() > 1.0  # the gust
    force = np.array([[m.force.x, m.force.y, m.force.z] for m in msgs["/disturbance"]])
    v_rel = wind - r.v
    np.testing.assert_allclose(force, 0.5 * 1.225 * np.array([0.08, 0.08, 0.12]) * np.abs(v_rel) * v_rel, atol=1e-12)


def test_docs_list_every_topic() -> None:
    text = (Path(__file__).parents[2] / "docs" / "logs.md").read_text(encoding="utf-8")
    for topic, (msgtype, _) in {**TOPICS, **READING_TOPICS}.items():
        assert f"| `{topic}` | `{msgtype}` |" in text, topic


@pytest.mark.slow
def test_experiment_runs_write_one_log_each(flown, tmp_path: Path) -> None:
    """Inside a recording, run_entry (what reproduce's experiments call) logs each run under its entry key."""
    from quadctl.experiments.common import Entry, run_entry

    sc = flown["scenario"]
    with logs.recording(directory=tmp_path, suffix=".mcap") as rec:
        result = run_entry(sc, Entry("hover-test", "hover", "test"))
    assert [p.name for p in rec.written] == ["logs-windy-hover-hover-test.mcap"]
    back = results.load(rec.written[0])
    assert_same_run(back, dataclasses.replace(result, controller="hover"))  # the log keeps the registered name
    with open(rec.written[0], "rb") as f:
        info = json.loads({m.name: m for m in make_reader(f).iter_metadata()}["quadctl"].metadata["json"])
    assert info["label"] == "hover-test"


@pytest.mark.parametrize(
    ("name", "says"),
    [
        ("paper-mission", "no sensor model"),
        ("paper-testbed-noisy-truth", "white-noise state model"),
        ("paper-mission-estimated", "the readings the estimator was given: /imu_<i>/data and /imu_<i>/mag, i = 0..1"),
    ],
)
def test_meta_says_what_the_imu_channel_is(name: str, says: str) -> None:
    """Every log has the ideal IMU; the metadata says where the readings the estimator was given are, or what it
    read instead."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the paper's inertia (errata E22)
        text = imu_channel(load_scenario(name).plant)
    assert text.startswith(IDEAL_IMU) and says in text
