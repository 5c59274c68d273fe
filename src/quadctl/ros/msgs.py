"""The testbed graph's topics and the conversions between ROS 1 messages and the node cores' NumPy values.

Frames: world ``world`` (ENU, z up), body ``base_link`` (FLU); quaternions are (w, x, y, z) in quadctl and
(x, y, z, w) in ROS messages (REP 103). Units are SI on the wire (the magnetometer in tesla, REP 145); the cores
use µT. Only standard message packages are used (std_msgs, sensor_msgs, geometry_msgs, rosgraph_msgs), so every
ROS tool (rostopic, rosbag, rqt_plot, PlotJuggler, Foxglove) reads every topic without quadctl installed.

Importing this module makes ROS importable first (:func:`quadctl.ros.require_ros`).
"""

from __future__ import annotations

import functools
import json
import math
from typing import Any

import numpy as np

from quadctl import frames
from quadctl.node import MotorOutput, RigReading, Sample
from quadctl.ros import require_ros

rospy = require_ros()
from geometry_msgs.msg import Quaternion, QuaternionStamped, Vector3  # noqa: E402
from sensor_msgs.msg import Imu, JointState, MagneticField  # noqa: E402
from std_msgs.msg import Header, String  # noqa: E402

#: Topics of the graph (publisher → subscribers), see docs/ros.md. Each IMU ``name`` (:func:`imu_names`) has
#: ``/name/data`` (sensor_msgs/Imu: gyro, specific force and, white-noise rig only, the attitude solution) and
#: ``/name/mag`` (sensor_msgs/MagneticField), testbed → controller.
CLOCK = "/clock"  # testbed → all (lock-step only)
JOINTS = "/joint_states"  # testbed → controller: gimbal encoders, rotor speeds (ESC telemetry)
TRUTH = "/testbed/truth"  # testbed → recorder: true attitude and rate (simulation only)
TESTBED_INFO = "/testbed/info"  # testbed, latched JSON: scenario, timing, start time; at the end, the outcome
MOTORS = "/motor_command"  # controller → testbed: PWM counts (effort) and rotor speeds (velocity)
SETPOINT = "/controller/attitude_setpoint"  # controller → recorder: R_c
INTERNALS = "/controller/internals"  # controller → recorder: u and the controller's internals by name
CONTROLLER_INFO = "/controller/info"  # controller, latched JSON: controller, rate, estimator (= ready)
COMMAND = "/ground_station/attitude_command"  # ground station → controller: the commanded orientation schedule
GROUND_INFO = "/ground_station/info"  # ground station, latched JSON: scenario, number of commands (= ready)

#: Topics the graph's bag records besides the IMUs' (:func:`recorded`).
RECORDED = (JOINTS, TRUTH, TESTBED_INFO, MOTORS, SETPOINT, INTERNALS, CONTROLLER_INFO, COMMAND, GROUND_INFO)

WORLD_FRAME = frames.WORLD_FRAME  # ENU
BODY_FRAME = frames.BODY_FRAME  # FLU
GIMBAL_JOINTS = ("gimbal_roll", "gimbal_pitch", "gimbal_yaw")
ROTOR_JOINTS = ("rotor_1", "rotor_2", "rotor_3", "rotor_4")
#: ROS's "no estimate of this element" marker (sensor_msgs/Imu: covariance[0] = -1). quadctl sends it in
#: ``orientation_covariance`` when the IMU reports raw readings only, in the rate and acceleration covariances for a
#: held reading (no new sample this period) and, by analogy, in ``magnetic_field_covariance`` for a held or missing
#: magnetometer sample.
NO_DATA = -1.0
#: The white-noise rig's one IMU (an attitude solution in the body frame).
SOLUTION_IMU = "imu"


def imu_names(suite: Any) -> tuple[str, ...]:
    """Names (topic prefixes and frames) of the IMUs of a scenario's sensor suite: ``imu0``, ``imu1``, … (each in
    its own frame), or :data:`SOLUTION_IMU` alone without a suite."""
    return (SOLUTION_IMU,) if suite is None else tuple(f"imu{i}" for i in range(suite.imus.n))


def imu_topic(name: str) -> str:
    return f"/{name}/data"


def mag_topic(name: str) -> str:
    return f"/{name}/mag"


def recorded(suite: Any) -> tuple[str, ...]:
    """Every topic the bag of a graph flying a scenario with this sensor suite records, named up front (a
    recorder started with a pattern only looks for new topics on a ROS-time timer, which a lock-step graph holds
    still until every node is ready)."""
    return (*(t for n in imu_names(suite) for t in (imu_topic(n), mag_topic(n))), *RECORDED)


def to_xyzw(q: np.ndarray) -> Quaternion:
    """quadctl (w, x, y, z) → geometry_msgs/Quaternion (REP 103's order, :func:`quadctl.frames.wxyz_to_xyzw`)."""
    x, y, z, w = map(float, frames.wxyz_to_xyzw(q))
    return Quaternion(x=x, y=y, z=z, w=w)


def from_xyzw(m: Any) -> np.ndarray:
    """geometry_msgs/Quaternion → quadctl (w, x, y, z) (:func:`quadctl.frames.xyzw_to_wxyz`)."""
    return frames.xyzw_to_wxyz([m.x, m.y, m.z, m.w])


def vec(v: np.ndarray) -> Vector3:
    return Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def unvec(m: Any) -> np.ndarray:
    return np.array([m.x, m.y, m.z], dtype=float)


def header(stamp: rospy.Time, frame: str = BODY_FRAME) -> Header:
    return Header(stamp=stamp, frame_id=frame)


# testbed → -----------------------------------------------------------------------------------------------------


def _covariance(no_data: bool) -> list[float]:
    return [NO_DATA if no_data else 0.0, *[0.0] * 8]


def imu_msg(r: RigReading, i: int, name: str, stamp: rospy.Time, corrupt: bool = False) -> Imu:
    """IMU i's gyro and specific force (in its own frame ``name``) and, for the white-noise rig's one IMU, its
    attitude solution (in ``base_link``); ``corrupt`` fills them with NaN (fault injection)."""
    solution = name == SOLUTION_IMU
    q = r.q_imu if solution else np.array([1.0, 0.0, 0.0, 0.0])
    q, gyro, accel = (np.full_like(a, np.nan) if corrupt else a for a in (q, r.gyro[i], r.accel[i]))
    held = not bool(r.imu_valid[i])
    return Imu(
        header=header(stamp, BODY_FRAME if solution else name),
        orientation=to_xyzw(q),
        orientation_covariance=_covariance(not solution),
        angular_velocity=vec(gyro),
        angular_velocity_covariance=_covariance(held),
        linear_acceleration=vec(accel),
        linear_acceleration_covariance=_covariance(held),
    )


def mag_msg(r: RigReading, i: int, name: str, stamp: rospy.Time) -> MagneticField:
    frame = BODY_FRAME if name == SOLUTION_IMU else name
    return MagneticField(
        header=header(stamp, frame),
        magnetic_field=vec(r.mag[i] * 1e-6),
        magnetic_field_covariance=_covariance(not bool(r.mag_valid[i])),
    )


def joints_msg(r: RigReading, stamp: rospy.Time) -> JointState:
    """Gimbal encoder angles [rad] (position) and rotor speeds [rad/s] (velocity; ESC telemetry)."""
    nan3 = [float("nan")] * 3
    return JointState(
        header=header(stamp),
        name=[*GIMBAL_JOINTS, *ROTOR_JOINTS],
        position=[*map(float, r.encoders), 0.0, 0.0, 0.0, 0.0],
        velocity=[*nan3, *map(float, r.Omega)],
        effort=[],
    )


def truth_msg(r: RigReading, stamp: rospy.Time) -> Imu:
    return Imu(
        header=header(stamp),
        orientation=to_xyzw(r.q_true),
        angular_velocity=vec(r.omega_true),
        linear_acceleration=vec(r.f_true),
    )


def sample_of(imus: list[Any], mags: list[Any], joints: Any) -> Sample:
    """The controller-side :class:`Sample` of one period's synchronised IMU and magnetometer messages (in IMU
    order) and joint state."""
    q = from_xyzw(imus[0].orientation)
    if imus[0].orientation_covariance[0] == NO_DATA:
        q = np.full(4, np.nan)
    names = list(joints.name)
    try:
        Omega = np.array([joints.velocity[names.index(n)] for n in ROTOR_JOINTS], dtype=float)
    except (ValueError, IndexError):
        Omega = np.full(4, np.nan)
    imu_valid = [
        m.angular_velocity_covariance[0] != NO_DATA and m.linear_acceleration_covariance[0] != NO_DATA for m in imus
    ]
    return Sample(
        t=imus[0].header.stamp.to_sec(),
        q=q,
        gyro=np.array([unvec(m.angular_velocity) for m in imus]),
        accel=np.array([unvec(m.linear_acceleration) for m in imus]),
        mag=np.array([unvec(m.magnetic_field) for m in mags]) * 1e6,
        Omega=Omega,
        imu_valid=np.array(imu_valid, dtype=bool),
        mag_valid=np.array([m.magnetic_field_covariance[0] != NO_DATA for m in mags], dtype=bool),
    )


# controller → ---------------------------------------------------------------------------------------------------


def motor_msg(out: MotorOutput, stamp: rospy.Time) -> JointState:
    """The motor command: 12-bit PWM counts in ``effort`` (what the testbed's ESCs read), the controller's rotor
    speeds [rad/s] in ``velocity`` (for logs); stamped with the sample it answers."""
    return JointState(
        header=header(stamp),
        name=list(ROTOR_JOINTS),
        position=[],
        velocity=[float(w) for w in out.omega_cmd],
        effort=[float(c) for c in out.pwm],
    )


def pwm_of(msg: Any) -> np.ndarray | None:
    """PWM counts of a motor command, in rotor order (None when malformed)."""
    names = list(msg.name)
    try:
        counts = np.array([msg.effort[names.index(n)] for n in ROTOR_JOINTS], dtype=float)
    except (ValueError, IndexError):
        return None
    if not np.all(np.isfinite(counts)):
        return None
    return np.clip(np.round(counts), 0, 65535).astype(np.uint16)


def setpoint_msg(out: MotorOutput, stamp: rospy.Time, q_c: np.ndarray) -> QuaternionStamped:
    return QuaternionStamped(header=header(stamp, WORLD_FRAME), quaternion=to_xyzw(q_c))


def internals_msg(out: MotorOutput, stamp: rospy.Time) -> JointState:
    """u and the controller's internals, flattened by name (``key`` or ``key[i]``), plus ``held`` (1: refused
    input, last safe output); a stamped named array that PlotJuggler plots by name."""
    layout = tuple((key, np.shape(arr)) for key, arr in out.internals.items())
    flat = [np.ravel(out.u), *(np.ravel(arr) for arr in out.internals.values()), [out.held]]
    values = np.concatenate(flat).astype(float).tolist()
    return JointState(header=header(stamp), name=list(_internal_names(layout)), position=values, velocity=[], effort=[])


@functools.lru_cache(maxsize=16)
def _internal_names(layout: tuple[tuple[str, tuple[int, ...]], ...]) -> tuple[str, ...]:
    """The names of :func:`internals_msg`'s values for internals of this (key, shape) layout (fixed per
    controller: built once, not every period)."""
    names = [f"u[{i}]" for i in range(4)]
    for key, shape in layout:
        names += [key] if not shape else [f"{key}[{i}]" for i in range(math.prod(shape))]
    return (*names, "held")


def json_msg(data: dict[str, Any]) -> String:
    return String(data=json.dumps(data))
