"""The topics of a flight log (MCAP and bag alike; ``docs/logs.md``), built from a :class:`Flight`, and the way
back from decoded messages to a result's parts (what :func:`quadctl.results.load` builds a ``SimResult`` of).

Every frame conversion goes through :mod:`quadctl.frames` (world ENU, body FLU, REP-103 quaternions x y z w).
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadctl import frames
from quadctl.errors import ConfigError
from quadctl.logs.flight import Flight

__all__ = [
    "META_TOPIC",
    "READING_TOPICS",
    "READ_TOPICS",
    "SCENARIO_TOPIC",
    "TOPICS",
    "Topic",
    "build_topics",
    "imu_topics",
    "interleaved",
    "parts_from_messages",
    "read_topics",
]

#: Topic with the run's metadata as one JSON ``std_msgs/String`` (latched).
META_TOPIC = "/quadctl/meta"
#: Topic with the scenario TOML as one ``std_msgs/String`` (latched).
SCENARIO_TOPIC = "/quadctl/scenario"
#: Topic of the controller's internals (one field per internal, a type generated per controller).
INTERNALS_TOPIC = "/controller/internals"

#: Every time-series topic, its message type and what it holds (the table of docs/logs.md).
TOPICS: dict[str, tuple[str, str]] = {
    "/tf": ("tf2_msgs/msg/TFMessage", "world → base_link (true), base_link_ref (p_d, R_ref), base_link_cmd (p, R_c)"),
    "/pose": ("geometry_msgs/msg/PoseStamped", "true pose p [m], R, frame world"),
    "/twist": ("geometry_msgs/msg/TwistStamped", "true velocity v [m/s] and angular velocity R ω [rad/s], world"),
    "/euler": ("geometry_msgs/msg/Vector3Stamped", "ZYX Euler angles of R: x roll, y pitch, z yaw [deg]"),
    "/imu/ideal": (
        "sensor_msgs/msg/Imu",
        "ideal IMU of the true state at the CoM, base_link (not what the estimator read: that is /imu_<i>/data)",
    ),
    "/rotors": ("sensor_msgs/msg/JointState", "true rotor speeds Ω [rad/s] (velocity), rotor_1..rotor_4"),
    "/wrench": ("geometry_msgs/msg/WrenchStamped", "thrust F e3 [N] and torque τ [N m] of the true rotors, body"),
    "/reference": ("quadctl_msgs/msg/Reference", "t, p_d, v_d, a_d, ψ_d, R_ref"),
    "/command": ("quadctl_msgs/msg/Command", "R_c, its Euler angles, thrust, torque, rotor speed commands, u"),
    "/disturbance": ("quadctl_msgs/msg/Disturbance", "wind [m/s], force d_v [N] (world), torque d_ω [N m] (body)"),
    INTERNALS_TOPIC: ("quadctl_msgs/msg/<Controller>Internals", "the controller's internals, one field each"),
}

#: Static transforms (latched): where each IMU sits on the body.
TF_STATIC_TOPIC = "/tf_static"
#: Position and velocity fix topics.
FIX_TOPICS = ("/fix/position", "/fix/velocity")
#: Gimbal encoder topic.
ENCODERS_TOPIC = "/encoders"

#: The sensor readings' topics (runs whose plant has a sensor suite; ``<i>`` numbers the IMUs from 0): what the
#: estimator was given (IMUs, fix) and the encoders, one message per new sample, at its sample time.
READING_TOPICS: dict[str, tuple[str, str]] = {
    TF_STATIC_TOPIC: ("tf2_msgs/msg/TFMessage", "base_link → imu_<i>: each IMU's lever arm and mounting (latched)"),
    "/imu_<i>/data": ("sensor_msgs/msg/Imu", "IMU i's accelerometer [m/s²] and gyroscope [rad/s] readings, imu_<i>"),
    "/imu_<i>/mag": ("sensor_msgs/msg/MagneticField", "IMU i's magnetometer reading [T], imu_<i> (if it has one)"),
    FIX_TOPICS[0]: ("geometry_msgs/msg/PointStamped", "position fix [m], world, stamped on arrival"),
    FIX_TOPICS[1]: ("geometry_msgs/msg/Vector3Stamped", "velocity fix [m/s], world, stamped on arrival"),
    ENCODERS_TOPIC: ("sensor_msgs/msg/JointState", "gimbal encoders gimbal_roll/pitch/yaw [rad] (position)"),
}

#: The topics a SimResult is read back from (the others are derived from it or from the plant).
READ_TOPICS = ("/pose", "/twist", "/euler", "/rotors", "/reference", "/command", INTERNALS_TOPIC)

_ROTOR_NAMES = [f"rotor_{i}" for i in range(1, 5)]
#: The gimbal's joints (the ROS testbed graph's names, quadctl.ros.msgs.GIMBAL_JOINTS).
_GIMBAL_JOINTS = ["gimbal_roll", "gimbal_pitch", "gimbal_yaw"]
#: sensor_msgs/MagneticField is in tesla (quadctl: µT).
_TESLA_PER_UT = 1e-6
#: sensor_msgs/Imu: orientation_covariance[0] = −1 says the message has no orientation (REP-145).
_NO_ORIENTATION = np.array([-1.0, 0, 0, 0, 0, 0, 0, 0, 0])


def imu_topics(i: int) -> tuple[str, str]:
    """(readings, magnetometer) topics of IMU ``i``."""
    return f"/imu_{i}/data", f"/imu_{i}/mag"


def read_topics(meta: dict[str, Any]) -> list[str]:
    """The topics a result is read back from: :data:`READ_TOPICS` and the readings' topics ``meta`` lists."""
    spec = meta.get("readings")
    if not spec:
        return list(READ_TOPICS)
    names = [t for i, imu in enumerate(spec["imus"]) for t in imu_topics(i)[: 2 if imu["magnetometer"] else 1]]
    names += list(FIX_TOPICS) if spec["fix"] else []
    names += [ENCODERS_TOPIC] if spec["encoders"] else []
    return [*READ_TOPICS, *names]


@dataclass(frozen=True)
class Topic:
    """One topic's messages as columns: ``value`` (see :mod:`quadctl.logs._wire`) for ``times`` [ns]."""

    name: str
    msgtype: str
    value: dict[str, Any]
    times: np.ndarray  # (n,) int64 ns
    latched: bool = False

    @property
    def n(self) -> int:
        return int(self.times.shape[0])


def stamp_ns(t: np.ndarray) -> np.ndarray:
    """Sample times [s] → integer nanoseconds (the MCAP/bag log time and header stamps)."""
    return np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64)


def _header(ns: np.ndarray, frame: str, ros_version: int) -> dict[str, Any]:
    h: dict[str, Any] = {"stamp": {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}, "frame_id": frame}
    if ros_version == 1:
        h["seq"] = np.arange(ns.shape[0], dtype=np.uint32)
    return h


def _vec(a: np.ndarray) -> dict[str, np.ndarray]:
    return {"x": a[:, 0], "y": a[:, 1], "z": a[:, 2]}


def _quat(R: np.ndarray) -> dict[str, np.ndarray]:
    q = frames.to_ros_quaternion(R) if R.shape[0] else np.zeros((0, 4))
    return {"x": q[:, 0], "y": q[:, 1], "z": q[:, 2], "w": q[:, 3]}


def _field_name(key: str) -> str:
    """A ROS field name (lower case, [a-z][a-z0-9_]*, no double or trailing underscore) for an internal's key."""
    s = re.sub(r"[^a-z0-9]+", "_", key.lower()).strip("_")
    s = re.sub(r"_+", "_", s) or "value"
    return s if s[0].isalpha() else f"v_{s}"


def internals_type(controller: str, internals: Mapping[str, np.ndarray]) -> tuple[str, str, list[dict[str, Any]]]:
    """(type name, ``.msg`` text, field table) of a controller's internals message.

    Each internal becomes one float64 field (a scalar) or float64[k] (its values flattened in row-major order);
    the field table ([{key, field, shape, dtype}]) goes into the log's metadata so the exact arrays come back.
    """
    name = "".join(part.capitalize() for part in re.split(r"[^A-Za-z0-9]+", controller) if part) + "Internals"
    lines = [
        "# The controller's internals at one control period (quadctl: SimResult.internals).",
        "std_msgs/Header header",
    ]
    table: list[dict[str, Any]] = []
    used: set[str] = {"header"}
    for key, a in internals.items():
        f, k = _field_name(key), 2
        while f in used:
            f, k = f"{_field_name(key)}_{k}", k + 1
        used.add(f)
        shape = list(np.shape(a)[1:])
        size = int(np.prod(shape)) if shape else 0
        lines.append(f"float64{f'[{size}]' if shape else ''} {f}  # {key}, shape {tuple(shape)}")
        table.append({"key": key, "field": f, "shape": shape, "dtype": np.asarray(a).dtype.str})
    return name, "\n".join(lines) + "\n", table


def build_topics(fl: Flight, ros_version: int) -> tuple[list[Topic], dict[str, str], dict[str, Any]]:
    """The log's topics, the extra message definitions they need (name → ``.msg``) and the metadata (JSON)."""
    r = fl.result
    ns = stamp_ns(r.t)
    W, B = frames.WORLD_FRAME, frames.BODY_FRAME
    hw, hb = _header(ns, W, ros_version), _header(ns, B, ros_version)
    pose = {"position": _vec(r.p), "orientation": _quat(r.R)}
    omega_w = np.einsum("nij,nj->ni", r.R, r.omega)
    itype, imsg, itable = internals_type(r.controller, fl.internals)
    meta = {**fl.meta, "internals": {"type": f"quadctl_msgs/msg/{itype}", "fields": itable}}

    def tf(child: str, p: np.ndarray, R: np.ndarray) -> dict[str, Any]:
        return {"header": hw, "child_frame_id": child, "transform": {"translation": _vec(p), "rotation": _quat(R)}}

    internals = {"header": hb}
    for row in itable:
        a = np.asarray(fl.internals[row["key"]], dtype=float)
        internals[row["field"]] = a.reshape(a.shape[0], -1) if row["shape"] else a
    series = [
        ("/tf", {"transforms": [tf(B, r.p, r.R), tf(f"{B}_ref", r.p_d, r.R_ref), tf(f"{B}_cmd", r.p, r.R_c)]}),
        ("/pose", {"header": hw, "pose": pose}),
        ("/twist", {"header": hw, "twist": {"linear": _vec(r.v), "angular": _vec(omega_w)}}),
        ("/euler", {"header": hb, "vector": _vec(r.euler)}),
        (
            "/imu/ideal",
            {
                "header": hb,
                "orientation": _quat(r.R),
                "angular_velocity": _vec(r.omega),
                "linear_acceleration": _vec(fl.specific_force),
            },
        ),
        ("/rotors", {"header": hb, "name": _ROTOR_NAMES, "velocity": r.Omega}),
        (
            "/wrench",
            {
                "header": hb,
                "wrench": {
                    "force": _vec(np.stack([0 * fl.thrust, 0 * fl.thrust, fl.thrust], 1)),
                    "torque": _vec(fl.torque),
                },
            },
        ),
        (
            "/reference",
            {
                "header": hw,
                "t": r.t,
                "position": _vec(r.p_d),
                "velocity": _vec(r.v_d),
                "acceleration": _vec(r.a_d),
                "heading": r.psi_d,
                "orientation": _quat(r.R_ref),
            },
        ),
        (
            "/command",
            {
                "header": hw,
                "attitude": _quat(r.R_c),
                "attitude_euler": _vec(r.euler_c),
                "thrust": fl.thrust_cmd,
                "torque": _vec(fl.torque_cmd),
                "rotor_speed": r.omega_cmd,
                "u": r.u,
            },
        ),
        (
            "/disturbance",
            {"header": hw, "wind": _vec(fl.wind), "force": _vec(fl.d_force), "torque": _vec(fl.d_torque)},
        ),
        (INTERNALS_TOPIC, internals),
    ]
    topics = [
        Topic(name, f"quadctl_msgs/msg/{itype}" if name == INTERNALS_TOPIC else TOPICS[name][0], value, ns)
        for name, value in series
    ]
    t0 = np.zeros(1, dtype=np.int64)
    topics += [
        Topic(META_TOPIC, "std_msgs/msg/String", {"data": json.dumps(meta, ensure_ascii=False)}, t0, latched=True),
        Topic(SCENARIO_TOPIC, "std_msgs/msg/String", {"data": fl.scenario_toml}, t0, latched=True),
    ]
    return topics + reading_topics(fl, ros_version), {itype: imsg}, meta


def _diag(sigma: np.ndarray) -> np.ndarray:
    """(9,) row-major covariance diag(σ²) of a ROS message."""
    return np.diag(np.asarray(sigma, dtype=float) ** 2).ravel()


def _reading(name: str, value: dict[str, Any], times: np.ndarray, latched: bool = False) -> Topic:
    return Topic(name, READING_TOPICS[name][0], value, times, latched)


def reading_topics(fl: Flight, ros_version: int) -> list[Topic]:
    """The topics of the sensor readings (:data:`READING_TOPICS`; none when the result has none).

    Each IMU's readings are in its own frame ``imu_<i>`` (``/tf_static``: base_link → imu_i is the lever arm r_i
    and the rotation R_m,i, IMU → body), one message per new sample, stamped at the sample time t_k of the control
    period whose estimator read it (the sensor's group delay is not taken off, as a driver's stamp does not).
    """
    rd = fl.result.readings
    if rd is None:
        return []
    ns = stamp_ns(fl.result.t)
    t0 = np.zeros(1, dtype=np.int64)
    B, W = frames.BODY_FRAME, frames.WORLD_FRAME
    mounts = [
        {
            "header": _header(t0, B, ros_version),
            "child_frame_id": m.frame,
            "transform": {"translation": _vec(m.r_mount[None]), "rotation": _quat(m.R_mount[None])},
        }
        for m in fl.imus
    ]
    out = [_reading(TF_STATIC_TOPIC, {"transforms": mounts}, t0, latched=True)]
    for i, m in enumerate(fl.imus):
        data, mag = imu_topics(i)
        k = np.flatnonzero(rd.imu_valid[:, i])
        imu = {
            "header": _header(ns[k], m.frame, ros_version),
            "orientation": {"w": 1.0},
            "orientation_covariance": _NO_ORIENTATION,
            "angular_velocity": _vec(rd.gyro[k, i]),
            "angular_velocity_covariance": _diag(m.sigma_gyro),
            "linear_acceleration": _vec(rd.accel[k, i]),
            "linear_acceleration_covariance": _diag(m.sigma_accel),
        }
        out.append(Topic(data, READING_TOPICS["/imu_<i>/data"][0], imu, ns[k]))
        if m.has_mag:
            k = np.flatnonzero(rd.mag_valid[:, i])
            field = {
                "header": _header(ns[k], m.frame, ros_version),
                "magnetic_field": _vec(rd.mag[k, i] * _TESLA_PER_UT),
                "magnetic_field_covariance": _diag(m.sigma_mag * _TESLA_PER_UT),
            }
            out.append(Topic(mag, READING_TOPICS["/imu_<i>/mag"][0], field, ns[k]))
    if rd.p_fix is not None:
        k = np.flatnonzero(rd.fix_valid)
        hw = _header(ns[k], W, ros_version)
        out.append(_reading(FIX_TOPICS[0], {"header": hw, "point": _vec(rd.p_fix[k])}, ns[k]))
        out.append(_reading(FIX_TOPICS[1], {"header": hw, "vector": _vec(rd.v_fix[k])}, ns[k]))
    if rd.encoders is not None:
        enc = {"header": _header(ns, "", ros_version), "name": _GIMBAL_JOINTS, "position": np.radians(rd.encoders)}
        out.append(_reading(ENCODERS_TOPIC, enc, ns))
    return out


def interleaved(topics: Sequence[Topic]) -> list[tuple[int, int]]:
    """(topic index, message index) of every message of the non-latched ``topics`` in time order (ties: in topic
    order), the order the writers add them in."""
    series = [(i, t) for i, t in enumerate(topics) if not t.latched]
    if not series:
        return []
    times = np.concatenate([t.times for _, t in series])
    which = np.concatenate([np.full(t.n, i) for i, t in series])
    k = np.concatenate([np.arange(t.n) for _, t in series])
    order = np.lexsort((k, which, times))
    return list(zip(which[order].tolist(), k[order].tolist(), strict=True))


# --------------------------------------------------------------------------------------------------------------
# Reading back
# --------------------------------------------------------------------------------------------------------------


def _v(msgs: Sequence[Any], path: str) -> np.ndarray:
    """(n, 3) array of the Vector3/Point at attribute path ``path`` of each message."""
    out = np.empty((len(msgs), 3))
    for i, m in enumerate(msgs):
        for part in path.split("."):
            m = getattr(m, part)
        out[i] = (m.x, m.y, m.z)
    return out


def _R(msgs: Sequence[Any], path: str) -> np.ndarray:
    """(n, 3, 3) rotation matrices of the Quaternion at attribute path ``path`` of each message."""
    q = np.empty((len(msgs), 4))
    for i, m in enumerate(msgs):
        for part in path.split("."):
            m = getattr(m, part)
        q[i] = (m.x, m.y, m.z, m.w)
    return frames.from_ros_quaternion(q) if len(msgs) else np.zeros((0, 3, 3))


def _a(msgs: Sequence[Any], attr: str, width: int | None = None) -> np.ndarray:
    vals = [np.asarray(getattr(m, attr), dtype=float) for m in msgs]
    if not vals:
        return np.zeros((0,) if width is None else (0, width))
    return np.stack(vals)


def _stamps(msgs: Sequence[Any]) -> np.ndarray:
    """(n,) int64 ns header stamps of the messages."""
    return np.array([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in msgs], dtype=np.int64)


def _held(source: str, grid: np.ndarray, topic: str, msgs: Sequence[Any], path: str) -> tuple[np.ndarray, np.ndarray]:
    """The Vector3 at ``path`` of a sensor's messages on the sample grid (ns): the value of its last message at or
    before each sample (NaN before the first, as :class:`~quadctl.results.Readings` has it), and whether a message
    is stamped at that sample."""
    ns = _stamps(msgs)
    at = np.searchsorted(grid, ns)
    if ns.size and (at[-1] >= grid.size or not np.array_equal(grid[at], ns)):
        raise ConfigError("log file", source, f"{topic} has messages stamped off the control periods' times")
    valid = np.zeros(grid.size, dtype=bool)
    valid[at] = True
    last = np.maximum.accumulate(np.where(valid, np.cumsum(valid) - 1, -1))  # its last message; -1: none yet
    values = np.concatenate([_v(msgs, path), np.full((1, 3), np.nan)])  # row -1: NaN
    return values[last], valid


def readings_from_messages(
    source: str, spec: dict[str, Any] | None, msgs: Mapping[str, Sequence[Any]], t: np.ndarray
) -> dict[str, np.ndarray]:
    """The :class:`~quadctl.results.Readings` series (by name; empty: none) of a log's decoded messages, on the
    sample times ``t`` [s]; ``spec`` is ``meta["readings"]``."""
    if not spec:
        return {}
    missing = [x for x in read_topics({"readings": spec}) if x not in READ_TOPICS and x not in msgs]
    if missing:
        raise ConfigError("log file", source, f"lists sensor readings but has no topic(s) {', '.join(missing)}")
    grid, n = stamp_ns(t), t.shape[0]
    held = lambda topic, path: _held(source, grid, topic, msgs[topic], path)  # noqa: E731
    acc, gyr, mag, ok, mag_ok = [], [], [], [], []
    for i, imu in enumerate(spec["imus"]):
        data, mag_topic = imu_topics(i)
        (a, valid), (w, _) = held(data, "linear_acceleration"), held(data, "angular_velocity")
        acc.append(a)
        gyr.append(w)
        ok.append(valid)
        no_mag = (np.full((n, 3), np.nan), np.zeros(n, dtype=bool))
        m, valid = held(mag_topic, "magnetic_field") if imu["magnetometer"] else no_mag
        mag.append(m / _TESLA_PER_UT)
        mag_ok.append(valid)
    out = {
        "accel": np.stack(acc, 1),
        "gyro": np.stack(gyr, 1),
        "mag": np.stack(mag, 1),
        "imu_valid": np.stack(ok, 1),
        "mag_valid": np.stack(mag_ok, 1),
    }
    if spec["fix"]:
        (out["p_fix"], out["fix_valid"]), (out["v_fix"], _) = (
            held(FIX_TOPICS[0], "point"),
            held(FIX_TOPICS[1], "vector"),
        )
    if spec["encoders"]:
        out["encoders"] = np.degrees(_a(msgs[ENCODERS_TOPIC], "position", 3))
    return out


def parts_from_messages(
    source: str, meta: dict[str, Any], msgs: Mapping[str, Sequence[Any]]
) -> tuple[dict[str, Any], dict[str, np.ndarray], dict[str, np.ndarray], dict[str, np.ndarray]]:
    """(metadata, time series, internals, sensor readings) of a result, from a log's decoded messages (by topic,
    in time order)."""
    missing = [t for t in READ_TOPICS if t not in msgs]
    if missing:
        raise ConfigError("log file", source, f"is not a quadctl flight log: no topic(s) {', '.join(missing)}")
    ref, pose, twist, cmd = msgs["/reference"], msgs["/pose"], msgs["/twist"], msgs["/command"]
    R = _R(pose, "pose.orientation")
    internals: dict[str, np.ndarray] = {}
    for row in meta["internals"]["fields"]:
        shape = (len(msgs[INTERNALS_TOPIC]), *row["shape"])
        a = _a(msgs[INTERNALS_TOPIC], row["field"], int(np.prod(row["shape"])) if row["shape"] else None)
        internals[row["key"]] = a.reshape(shape).astype(np.dtype(row["dtype"]))
    omega_w = _v(twist, "twist.angular")
    arrays = dict(
        t=_a(ref, "t"),
        p=_v(pose, "pose.position"),
        v=_v(twist, "twist.linear"),
        R=R,
        omega=np.einsum("nji,nj->ni", R, omega_w),
        Omega=_a(msgs["/rotors"], "velocity", 4),
        p_d=_v(ref, "position"),
        v_d=_v(ref, "velocity"),
        a_d=_v(ref, "acceleration"),
        psi_d=_a(ref, "heading"),
        R_ref=_R(ref, "orientation"),
        R_c=_R(cmd, "attitude"),
        omega_cmd=_a(cmd, "rotor_speed", 4),
        u=_a(cmd, "u", 4),
        euler=_v(msgs["/euler"], "vector"),
        euler_c=_v(cmd, "attitude_euler"),
    )
    return meta, arrays, internals, readings_from_messages(source, meta.get("readings"), msgs, arrays["t"])
