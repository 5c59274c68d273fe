"""Middleware-free node cores: the flight computer's control step and the testbed hardware it drives.

Long but one concept: what runs on each side of the ROS graph without ROS (controller core, ESC path, gimbal rig
with its watchdog, and the one-process loop that the graph is tested against).

A node core holds state and numbers only; an adapter (:mod:`quadctl.ros` for ROS 1; a ROS 2 adapter can follow)
turns messages into the inputs below and the outputs back into messages. Nothing here imports a middleware.

* :class:`ControllerCore`: "given the latest measurements and command, produce the motor command". It holds the
  estimator and controller state and calls one compiled JAX step (``jax.jit`` once, warmed up at construction so
  the first real sample meets its deadline). Inputs are checked first: a NaN/inf or a quaternion off the unit
  sphere (|‖q‖ − 1| > :data:`QUAT_NORM_TOLERANCE`) is refused with a logged error and the last safe output is held
  (before the first good sample: :func:`quadctl.controllers.base.safe_command`); the next good sample recovers.
* :class:`Esc`: the real ESC path, rotor speed → 12-bit PWM counts → rotor speed (PCA9685-style 400 Hz PWM,
  1000–2000 µs pulses, linear speed map).
* :class:`GimbalRig`: the simulated 3-DOF gimbal standing in for the hardware: the scenario's plant and sensor
  model, the IMU/encoder readings of each control period, and one control period of physics under the motor
  commands that arrived in it, with a watchdog that cuts the motors when the newest command is older than
  :data:`COMMAND_TIMEOUT` (re-armed by the next command).
* :func:`fly`: the rig and the controller core in one process, no middleware (the reference for lock-step runs).

Sensing: the rig publishes what the scenario's sensors report. With a ``[sensors]`` suite (``paper-testbed``: two
IMUs) that is each IMU's raw readings in its own frame (gyro, specific force, magnetometer, with the suite's noise,
biases, rates and mounting) and no attitude, and the core runs the scenario's estimator on them (the MEKF of
``paper-testbed``), exactly as :func:`quadctl.sim.control_period` does in process. Without a suite it is one IMU's
attitude solution (the white-noise state model applied to the truth) with its gyro, and the core's estimator is
``noisy-truth`` (:class:`quadctl.estimation.truth.NoisyTruth`), which reads that solution.
"""

from __future__ import annotations

import bisect
import dataclasses
import functools
import itertools
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from quadctl import sim, so3
from quadctl.controllers.base import Command, Controller, safe_command
from quadctl.errors import ConfigError, require
from quadctl.estimation.base import Estimator, Measurements
from quadctl.estimation.truth import NoisyTruth
from quadctl.model import State
from quadctl.results import flatten_tree
from quadctl.scenarios import Scenario
from quadctl.sensors.encoders import encoder_reading
from quadctl.trajectory import Reference

__all__ = [
    "ATTITUDE_READERS",
    "COMMAND_TIMEOUT",
    "EARTH_FIELD_UT",
    "QUAT_NORM_TOLERANCE",
    "CommandSchedule",
    "ControllerCore",
    "Esc",
    "GimbalRig",
    "MotorOutput",
    "Packing",
    "RigReading",
    "Sample",
    "check_quaternion",
    "check_sample",
    "esc_for",
    "fly",
]

#: Largest |‖q‖ − 1| of an input quaternion that is accepted (float32 drivers round to ~1e-7).
QUAT_NORM_TOLERANCE = 1e-6
#: A motor command older than this [s] makes the rig cut the motors.
COMMAND_TIMEOUT = 0.05
#: Slack [s] of time comparisons in plant time (sums of control and physics steps).
_EPS = 1e-9
#: World magnetic field [µT], ENU (x east, y north, z up): ~48 µT, 60° inclination, no declination.
EARTH_FIELD_UT = (0.0, 24.0, -41.6)


# --------------------------------------------------------------------------------------------------------------
# The ESC path
# --------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Esc:
    """Rotor speed ↔ 12-bit PWM counts of a 400 Hz servo-PWM driver (e.g. a PCA9685 on the testbed's computer).

    A pulse of ``pulse_min_us`` is motor stop, ``pulse_max_us`` full speed ``omega_full``; speed is linear in the
    pulse width in between (the paper gives no ESC curve). One count is 1/4096 of the PWM period:
    2500 µs / 4096 = 0.61 µs, i.e. ``omega_full``·0.61e-3 rad/s (0.067 rad/s at 110 rad/s).
    """

    omega_full: float  # rad/s  rotor speed at pulse_max_us
    pwm_hz: float = 400.0  # Hz     PWM frequency
    pulse_min_us: float = 1000.0  # µs     motor stop
    pulse_max_us: float = 2000.0  # µs     full speed
    bits: int = 12  # counts per period = 2**bits

    @staticmethod
    def for_params(omega_max: float) -> Esc:
        """The ESC whose full speed is the vehicle's ``omega_max`` [rad/s]."""
        require(math.isfinite(omega_max) and omega_max > 0, "esc.omega_full", omega_max, "must be > 0 rad/s")
        return Esc(omega_full=float(omega_max))

    @property
    def counts(self) -> int:
        return 2**self.bits

    @property
    def us_per_count(self) -> float:
        return 1e6 / self.pwm_hz / self.counts

    @property
    def stop(self) -> np.ndarray:
        """Counts of the motor-stop pulse for 4 rotors."""
        return self.encode(np.zeros(4))

    def encode(self, omega: np.ndarray) -> np.ndarray:
        """Rotor speeds [rad/s] → PWM counts (uint16, rounded; speeds clipped to [0, omega_full])."""
        throttle = np.clip(np.asarray(omega, dtype=float) / self.omega_full, 0.0, 1.0)
        pulse = self.pulse_min_us + throttle * (self.pulse_max_us - self.pulse_min_us)
        return np.round(pulse / self.us_per_count).astype(np.uint16)

    def decode(self, counts: np.ndarray) -> np.ndarray:
        """PWM counts → rotor speeds [rad/s] (what the ESC spins the motor to)."""
        pulse = np.asarray(counts, dtype=float) * self.us_per_count
        throttle = np.clip((pulse - self.pulse_min_us) / (self.pulse_max_us - self.pulse_min_us), 0.0, 1.0)
        return throttle * self.omega_full


def esc_for(sc: Scenario) -> Esc:
    """The testbed's ESCs: full speed at the scenario's nominal rotor limit."""
    return Esc.for_params(float(sc.nominal.omega_max))


def _level(point: np.ndarray) -> State:
    """At rest, level, at ``point``: the initial-state guess of a core built without a scenario."""
    z = jnp.zeros(3)
    return State(p=jnp.asarray(point, dtype=float), v=z, R=jnp.eye(3), omega=z, Omega=jnp.zeros(4))


# --------------------------------------------------------------------------------------------------------------
# Inputs and their checks
# --------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Sample:
    """The latest measurements of one control period, as an adapter decodes them (NumPy, float64).

    Frames: each IMU's readings in its own frame (``R_mount`` of the core: IMU → body), world ENU; ``q``
    (w, x, y, z) maps body → world and is NaN where the IMUs report no attitude solution (raw readings).
    """

    t: float  # s        stamp of the IMU sample
    q: np.ndarray  # (4,)     IMU attitude solution (NaN: none reported)
    gyro: np.ndarray  # (n, 3)   rad/s body rate, each IMU's frame
    accel: np.ndarray  # (n, 3)   m/s² specific force, each IMU's frame
    mag: np.ndarray  # (n, 3)   µT magnetic field, each IMU's frame
    Omega: np.ndarray  # (4,)     rad/s rotor speeds (ESC telemetry)
    imu_valid: np.ndarray | None = None  # (n,) bool  a new accelerometer/gyro sample (None: all new)
    mag_valid: np.ndarray | None = None  # (n,) bool  a new magnetometer sample (None: all new)

    @property
    def n_imu(self) -> int:
        return int(np.shape(self.gyro)[0]) if np.ndim(self.gyro) == 2 else 0

    def flags(self) -> tuple[np.ndarray, np.ndarray]:
        """(imu_valid, mag_valid) as (n,) bool arrays (all True where not given)."""
        n = self.n_imu
        as_flags = lambda f: np.ones(n, dtype=bool) if f is None else np.asarray(f, dtype=bool)  # noqa: E731
        return as_flags(self.imu_valid), as_flags(self.mag_valid)


def check_quaternion(q: np.ndarray, name: str) -> str | None:
    """Why ``q`` is refused (non-finite, wrong shape or |‖q‖ − 1| > :data:`QUAT_NORM_TOLERANCE`), or None."""
    q = np.asarray(q, dtype=float)
    if q.shape != (4,):
        return f"{name} has shape {q.shape}, expected (4,)"
    if not np.all(np.isfinite(q)):
        return f"{name} = {q.tolist()} is not finite"
    err = abs(float(np.linalg.norm(q)) - 1.0)
    if err > QUAT_NORM_TOLERANCE:
        return f"{name} = {q.tolist()} is not a unit quaternion (|‖q‖ − 1| = {err:.3g} > {QUAT_NORM_TOLERANCE:g})"
    return None


def check_sample(s: Sample, n_imu: int = 1, attitude: bool = True) -> str | None:
    """Why a sample is refused, or None: a field that is non-finite or not of the shape of ``n_imu`` IMUs, or (with
    ``attitude``: the estimator reads the IMU's attitude solution) a ``q`` that is not a unit quaternion."""
    if not math.isfinite(s.t):
        return f"stamp t = {s.t} is not finite"
    for name, shape in (("gyro", (n_imu, 3)), ("accel", (n_imu, 3)), ("mag", (n_imu, 3)), ("Omega", (4,))):
        a = np.asarray(getattr(s, name), dtype=float)
        if a.shape != shape:
            return f"{name} has shape {a.shape}, expected {shape}"
        if not np.all(np.isfinite(a)):
            return f"{name} = {a.tolist()} is not finite"
    for name in ("imu_valid", "mag_valid"):
        f = getattr(s, name)
        if f is not None and np.shape(f) != (n_imu,):
            return f"{name} has shape {np.shape(f)}, expected ({n_imu},)"
    return check_quaternion(s.q, "q") if attitude else None


# --------------------------------------------------------------------------------------------------------------
# The control step
# --------------------------------------------------------------------------------------------------------------

#: Estimators that read the IMU's attitude solution (``Measurements.truth``/``x_meas``) rather than raw readings.
ATTITUDE_READERS = ("truth", "noisy-truth")


def measurements(x0: State, R_mount: Array, inputs: tuple[Array, ...]) -> Measurements:
    """The :class:`Measurements` of one sample: the IMUs as mounted (``R_mount`` (n, 3, 3): IMU → body), no position
    fix. ``truth`` and ``x_meas`` hold the attitude solution ``q`` with the first IMU's rate at the fixed point
    ``x0.p`` (the node has no other truth; only :data:`ATTITUDE_READERS` read them)."""
    q, gyro, accel, mag, imu_valid, mag_valid, Omega = inputs
    x = State(p=x0.p, v=jnp.zeros(3), R=so3.matrix_from_quat(q), omega=R_mount[0] @ gyro[0], Omega=Omega)
    return Measurements(
        accel=accel,
        gyro=gyro,
        mag=mag,
        imu_valid=imu_valid,
        mag_valid=mag_valid,
        R_mount=R_mount,
        p_fix=jnp.zeros(3),
        v_fix=jnp.zeros(3),
        fix_valid=jnp.zeros((), dtype=bool),
        fix_age=jnp.zeros(()),
        Omega=Omega,
        truth=x,
        x_meas=x,
    )


def attitude_reference(q_ref: Array, point: Array) -> Reference:
    """The attitude-only reference of a commanded orientation (ω_c = 0: the schedule is piecewise constant)."""
    R = so3.matrix_from_quat(q_ref)
    return Reference(
        p=point, v=jnp.zeros(3), a=jnp.zeros(3), psi=so3.euler_zyx(R)[2], R=R, omega=jnp.zeros(3), attitude_only=True
    )


def _control_step(
    controller: Controller,
    estimator: Estimator,
    x0: State,
    R_mount: Array,
    est: Any,
    cstate: Any,
    inputs: tuple[Array, ...],
    q_ref: Array,
    point: Array,
    dt: float,
) -> tuple[Command, Any, Any]:
    """Estimator then controller for one control period (pure; compiled once by :class:`ControllerCore`)."""
    meas = measurements(x0, R_mount, inputs)
    x_hat, est = estimator.update(est, meas, dt)
    cmd, cstate = controller.update(x_hat, attitude_reference(q_ref, point), cstate, dt)
    return cmd, cstate, est


def _packed_step(
    command: Packing,
    host_inputs: Packing,
    step: Callable[..., tuple[Command, Any, Any]],
    est: Any,
    cstate: Any,
    flat: Array,
) -> tuple[Array, Any, Any]:
    """:func:`_control_step` with its per-sample inputs (the readings, q_ref and the fixed point) arriving as one
    vector and its command leaving as one (:class:`Packing`)."""
    inputs, q_ref, point = host_inputs.unpack_device(flat)
    cmd, cstate, est = step(est, cstate, inputs, q_ref, point)
    return command.pack(cmd), cstate, est


def _init_states(
    controller: Controller, estimator: Estimator, x0: State, R_mount: Array, inputs: tuple[Array, ...], q_ref: Array
) -> tuple[Any, Any]:
    """Estimator and controller states at the first sample, from the initial-state guess ``x0`` as
    :func:`quadctl.sim.init_carry` builds them."""
    meas = measurements(x0, R_mount, inputs)
    return estimator.init(x0, meas), controller.init(x0, attitude_reference(q_ref, x0.p))


# --------------------------------------------------------------------------------------------------------------
# One transfer per call
# --------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Packing:
    """A pytree of arrays as one flat float vector, both ways: results packed on the device inside the compiled
    step (:meth:`pack`) and unpacked with NumPy on the host (:meth:`unpack`), inputs packed on the host
    (:meth:`pack_host`) and unpacked inside the step (:meth:`unpack_device`). A node's period then costs one
    transfer each way instead of one per leaf (the controller's command with its internals has ~20 leaves, its
    inputs 9; each NumPy argument of a compiled call cost ~40 µs of dispatch, bench/README.md). Integer and boolean
    leaves travel exactly (their values are far below 2^24)."""

    treedef: Any
    shapes: tuple[tuple[int, ...], ...]
    dtypes: tuple[Any, ...]
    #: (start, stop) of each leaf in the flat vector (derived from ``shapes``)
    spans: tuple[tuple[int, int], ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        ends = np.cumsum([0, *(math.prod(s) for s in self.shapes)]).tolist()
        object.__setattr__(self, "spans", tuple(itertools.pairwise(ends)))

    @staticmethod
    def of(tree: Any) -> Packing:
        """The packing of trees shaped like ``tree`` (arrays or ``jax.ShapeDtypeStruct``)."""
        leaves, treedef = jax.tree_util.tree_flatten(tree)
        return Packing(treedef, tuple(tuple(a.shape) for a in leaves), tuple(np.dtype(a.dtype) for a in leaves))

    def pack(self, tree: Any) -> Array:
        """The leaves raveled and concatenated (inside a compiled function)."""
        leaves = jax.tree_util.tree_leaves(tree)
        dtype = jnp.result_type(float)
        return jnp.concatenate([jnp.ravel(a).astype(dtype) for a in leaves])

    def pack_host(self, tree: Any) -> np.ndarray:
        """The leaves raveled and concatenated with NumPy (on the host, before the call)."""
        return np.concatenate([np.ravel(a).astype(float) for a in jax.tree_util.tree_leaves(tree)])

    def unpack_device(self, flat: Array) -> Any:
        """The tree back inside a compiled function, each leaf of its original shape and dtype."""
        leaves = [
            flat[a:b].reshape(shape).astype(dtype)
            for (a, b), shape, dtype in zip(self.spans, self.shapes, self.dtypes, strict=True)
        ]
        return jax.tree_util.tree_unflatten(self.treedef, leaves)

    def unpack(self, flat: np.ndarray) -> Any:
        """The tree back, with NumPy leaves of the original shapes and dtypes (float leaves are read-only views of
        one host copy of ``flat``: a node's period unpacks two of these, so no per-leaf copies)."""
        host = np.array(flat)  # one copy, owned
        host.flags.writeable = False
        leaves = []
        for (a, b), shape, dtype in zip(self.spans, self.shapes, self.dtypes, strict=True):
            view = host[a:b].reshape(shape)
            leaves.append(view if dtype == host.dtype else view.astype(dtype))
        return jax.tree_util.tree_unflatten(self.treedef, leaves)


def _read_packed(packing: Packing, read: Callable[..., tuple[Any, Any]], *args: Any) -> tuple[Array, Any]:
    """``read`` with its readings packed into one vector (:class:`Packing`); the sensor state stays on the device."""
    readings, sensing = read(*args)
    return packing.pack(readings), sensing


# --------------------------------------------------------------------------------------------------------------
# The controller core
# --------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MotorOutput:
    """What the core hands to the adapter for one sample (NumPy)."""

    t: float  # s      stamp of the sample it answers
    pwm: np.ndarray  # (4,)   uint16 PWM counts (the motor command on the wire)
    omega_cmd: np.ndarray  # (4,)   rad/s the controller's rotor speeds (before PWM quantisation)
    u: np.ndarray  # (4,)   applied input u = M_u Ω² [rad²/s²]
    R_c: np.ndarray  # (3, 3) commanded attitude
    internals: dict[str, np.ndarray]  # controller internals (fixed keys per controller)
    held: bool  # True: the sample was refused and this is the last safe output


class ControllerCore:
    """Estimator + controller + ESC encoding, one compiled step per sample (see the module docstring).

    ``x0`` is the initial-state guess the estimator and controller start from (default: level at rest at
    ``point``), ``R_mount`` (n, 3, 3) the IMUs' mounting (IMU → body; default one IMU along the body axes) and
    ``estimator`` any :class:`~quadctl.estimation.base.Estimator` (default ``noisy-truth``: the IMU's attitude
    solution); :meth:`for_scenario` takes all three from a scenario. ``log_error`` receives one line when a streak
    of refused samples starts, ``log_info`` one when it ends (the adapter maps them to its logger).
    """

    def __init__(
        self,
        controller: Controller,
        control_dt: float,
        esc: Esc,
        point: np.ndarray | None = None,
        estimator: Estimator | None = None,
        log_error: Callable[[str], None] = lambda msg: None,
        log_info: Callable[[str], None] = lambda msg: None,
        x0: State | None = None,
        R_mount: np.ndarray | None = None,
    ) -> None:
        require(math.isfinite(control_dt) and control_dt > 0, "controller.rate", control_dt, "period must be > 0 s")
        self.controller = controller
        self.estimator = estimator if estimator is not None else NoisyTruth()
        self.control_dt = float(control_dt)
        self.esc = esc
        self.point = np.zeros(3) if point is None else np.asarray(point, dtype=float)
        self.x0 = x0 if x0 is not None else _level(self.point)
        self.R_mount = jnp.asarray(np.eye(3)[None] if R_mount is None else R_mount, dtype=float)
        self.n_imu = int(self.R_mount.shape[0])
        #: the estimator reads the IMU's attitude solution (``Sample.q``), not only the raw readings
        self.reads_attitude = self.estimator.name in ATTITUDE_READERS
        self._log_error, self._log_info = log_error, log_info
        self.refused = 0  # samples refused so far
        self._streak = 0  # consecutive refused samples
        self._est: Any = None  # estimator state (None also for an estimator that keeps none)
        self._started = False  # states initialised from a first accepted sample
        self._cstate: Any = None
        # compiled once per core, the controller, estimator, mounting and rate baked in (fewer leaves to pass per
        # call); the command comes back as one packed vector (Packing)
        baked = (self.controller, self.estimator, self.x0, self.R_mount)
        step = functools.partial(_control_step, *baked, dt=self.control_dt)
        self._init = jax.jit(functools.partial(_init_states, *baked))
        level = np.array([1.0, 0.0, 0.0, 0.0])
        n = self.n_imu
        warm = Sample(0.0, level, np.zeros((n, 3)), np.tile([0.0, 0.0, 9.81], (n, 1)), np.zeros((n, 3)), np.zeros(4))
        states = self._states(warm, level)
        inputs = self._inputs(warm)
        shapes = jax.eval_shape(step, *states, inputs, level, self.point)
        self._command = Packing.of(shapes[0])
        self._host_inputs = Packing.of((inputs, level, self.point))
        self._step = jax.jit(functools.partial(_packed_step, self._command, self._host_inputs, step))
        cmd, _, _ = self._compiled(inputs, level, *states)
        safe = safe_command(controller.nominal, cmd.internals)
        self._last = self._output(0.0, safe, held=True)

    @staticmethod
    def for_scenario(
        sc: Scenario,
        controller: Controller,
        log_error: Callable[[str], None] = lambda msg: None,
        log_info: Callable[[str], None] = lambda msg: None,
    ) -> ControllerCore:
        """The core of a scenario: its control period, ESC (:func:`esc_for`), fixed point and initial state, its
        IMUs' mounting and its estimator."""
        suite = sc.plant.suite
        return ControllerCore(
            controller,
            sc.timing.control_dt,
            esc_for(sc),
            point=np.asarray(sc.x0.p),
            estimator=sc.plant.estimator,
            log_error=log_error,
            log_info=log_info,
            x0=sc.x0,
            R_mount=None if suite is None else np.asarray(suite.imus.R_mount),
        )

    # inputs ---------------------------------------------------------------------------------------------------

    def _inputs(self, s: Sample) -> tuple[np.ndarray, ...]:
        """The compiled step's inputs; ``q`` is level when the estimator does not read it (it may be NaN: none)."""
        q = np.asarray(s.q, dtype=float) if self.reads_attitude else np.array([1.0, 0.0, 0.0, 0.0])
        imu_valid, mag_valid = s.flags()
        arrays = (np.asarray(a, dtype=float) for a in (s.gyro, s.accel, s.mag))
        return (q, *arrays, imu_valid, mag_valid, np.asarray(s.Omega, dtype=float))

    def _states(self, s: Sample, q_ref: np.ndarray) -> tuple[Any, Any]:
        if not self._started:
            return self._init(self._inputs(s), np.asarray(q_ref, dtype=float))
        return self._est, self._cstate

    def _compiled(self, inputs: tuple[Any, ...], q_ref: Any, est: Any, cstate: Any) -> tuple[Command, Any, Any]:
        """The step: the command on the host (NumPy leaves, one transfer), the new states on the device."""
        flat, cstate, est = self._step(est, cstate, self._host_inputs.pack_host((inputs, q_ref, self.point)))
        return self._command.unpack(np.asarray(flat)), cstate, est

    def _output(self, t: float, host: Command, held: bool) -> MotorOutput:
        omega = np.asarray(host.omega_cmd, dtype=float)
        return MotorOutput(
            t=float(t),
            pwm=self.esc.encode(omega),
            omega_cmd=omega,
            u=np.asarray(host.u, dtype=float),
            R_c=np.asarray(host.R_c, dtype=float),
            internals=flatten_tree(host.internals),
            held=held,
        )

    # the step -------------------------------------------------------------------------------------------------

    def step(self, sample: Sample, q_ref: np.ndarray) -> MotorOutput:
        """The motor command for ``sample`` under the commanded orientation ``q_ref`` (w, x, y, z).

        A refused sample (:func:`check_sample`) or reference (:func:`check_quaternion`) leaves the estimator and
        controller state untouched and returns the last safe output again, with ``held=True`` and stamp ``t``.
        """
        reason = check_sample(sample, self.n_imu, self.reads_attitude) or check_quaternion(q_ref, "q_ref")
        if reason is not None:
            self.refused += 1
            self._streak += 1
            if self._streak == 1:
                self._log_error(f"refused input at t = {sample.t:.3f} s: {reason}; holding the last safe motor command")
            return dataclasses.replace(self._last, t=float(sample.t), held=True)
        if self._streak:
            self._log_info(f"input valid again at t = {sample.t:.3f} s after {self._streak} refused sample(s)")
            self._streak = 0
        est, cstate = self._states(sample, q_ref)
        q = np.asarray(q_ref, dtype=float)
        cmd, self._cstate, self._est = self._compiled(self._inputs(sample), q, est, cstate)
        self._started = True
        self._last = self._output(sample.t, cmd, held=False)
        return self._last


class CommandSchedule:
    """The commanded orientations a controller has received, ordered by stamp (thread-safe: an adapter adds from
    its subscriber thread while the control step reads).

    Stamps are any ordered values (floats, ``rospy.Time``). Commands of one ground station arrive in stamp order,
    so once one stamped at or after a sample has arrived, every command in effect up to that sample is known.
    """

    #: Commands kept; the oldest half is dropped beyond it (they cannot be in effect any more).
    KEEP = 10_000

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._stamps: list[Any] = []
        self._q: list[np.ndarray] = []  # (4,) (w, x, y, z), aligned with _stamps

    def add(self, stamp: Any, q: np.ndarray) -> None:
        """Insert the command ``q`` (w, x, y, z) that applies from ``stamp``."""
        with self._cond:
            i = bisect.bisect_right(self._stamps, stamp)
            self._stamps.insert(i, stamp)
            self._q.insert(i, np.asarray(q, dtype=float))
            if len(self._stamps) > self.KEEP:
                del self._stamps[: self.KEEP // 2], self._q[: self.KEEP // 2]
            self._cond.notify_all()

    def newest(self) -> np.ndarray | None:
        """The command with the latest stamp (real time: what a live ground station has in effect now)."""
        with self._cond:
            return self._q[-1] if self._q else None

    def in_effect(self, stamp: Any, wait: float) -> tuple[np.ndarray | None, bool]:
        """Lock-step: the newest command stamped at or before ``stamp`` (None if there is none), after waiting up
        to ``wait`` s (wall clock) until one stamped at or after it has arrived; and whether one had (False: the
        schedule up to ``stamp`` may be incomplete)."""
        with self._cond:
            known = self._cond.wait_for(lambda: bool(self._stamps) and self._stamps[-1] >= stamp, wait)
            i = bisect.bisect_right(self._stamps, stamp)
            return (self._q[i - 1] if i > 0 else None), known


# --------------------------------------------------------------------------------------------------------------
# The testbed hardware
# --------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RigReading:
    """What the rig's sensors report at control period k (NumPy; frames as in :class:`Sample`)."""

    k: int
    t: float  # s        plant time k·control_dt
    q_imu: np.ndarray  # (4,)     IMU attitude solution (white-noise rig); NaN with a suite (raw readings only)
    gyro: np.ndarray  # (n, 3)   rad/s measured rate, each IMU's frame
    accel: np.ndarray  # (n, 3)   m/s² specific force, each IMU's frame (noise-free without a suite)
    mag: np.ndarray  # (n, 3)   µT magnetic field, each IMU's frame (noise-free without a suite)
    imu_valid: np.ndarray  # (n,)     bool, a new accelerometer/gyro sample this period
    mag_valid: np.ndarray  # (n,)     bool, a new magnetometer sample (False: none, or the part has none)
    encoders: np.ndarray  # (3,)     rad gimbal roll, pitch, yaw, quantised to the encoder resolution
    Omega: np.ndarray  # (4,)     rad/s rotor speeds (ESC telemetry)
    q_true: np.ndarray  # (4,)     true attitude (simulation only)
    omega_true: np.ndarray  # (3,)     rad/s true body rate (simulation only)
    f_true: np.ndarray  # (3,)     m/s² true specific force at the body origin, body frame (simulation only)

    @property
    def n_imu(self) -> int:
        return int(self.gyro.shape[0])

    def sample(self) -> Sample:
        """The controller-side view of this reading."""
        return Sample(self.t, self.q_imu, self.gyro, self.accel, self.mag, self.Omega, self.imu_valid, self.mag_valid)


def _read(plant: sim.Plant, dt_c: float, x: State, key: Array, k: Array, sensing: Any) -> tuple[tuple[Array, ...], Any]:
    """The readings of period k (the order of :class:`RigReading`'s arrays) and the new sensor-suite state.

    With a suite: :func:`quadctl.sim.sense`, the numbers the in-process loop gives its estimator. Without one: the
    white-noise state model as one IMU's attitude solution and gyro, with its noise-free specific force and field.
    """
    g = plant.params.g
    f_true = x.R.T @ jnp.stack([0.0 * g, 0.0 * g, g])  # the gimbal's pivot does not accelerate
    if plant.suite is not None:
        meas, sensing = sim.sense(plant, x, k, key, dt_c, sensing)
        q_imu = jnp.full(4, jnp.nan)
        imus = (meas.gyro, meas.accel, meas.mag, meas.imu_valid, meas.mag_valid)
    else:
        noise = plant.sensors.noise(key, k) if plant.sensors.noisy else None
        m = plant.sensors.measure_with(x, noise)
        q_imu = so3.quat_from_matrix(m.R)
        one = jnp.ones(1, dtype=bool)
        imus = (m.omega[None], f_true[None], (x.R.T @ jnp.asarray(EARTH_FIELD_UT))[None], one, one)
    truth = (so3.euler_zyx(x.R), x.Omega, so3.quat_from_matrix(x.R), x.omega, f_true)
    return (q_imu, *imus, *truth), sensing


def _integrate(plant: sim.Plant, x: State, omega_cmds: Array, t0: Array, dt: float) -> tuple[State, Array]:
    """One control period: the physics steps of :func:`quadctl.sim.control_period` under per-step commands."""

    def body(j: Array, xc: tuple[State, Array]) -> tuple[State, Array]:
        y, c = sim.physics_step(t0 + j * dt, xc[0], omega_cmds[j], plant, dt)
        return y, xc[1] | c

    x_new, crashed = jax.lax.fori_loop(0, omega_cmds.shape[0], body, (x, jnp.asarray(False)))
    return x_new, sim.check_state(x_new, crashed)


@dataclass
class RigEvents:
    """Watchdog events of a rig run: motor cuts and re-arms (plant time [s]; age of the newest command [s])."""

    cuts: list[dict[str, float]] = field(default_factory=list)
    resumes: list[dict[str, float]] = field(default_factory=list)


class GimbalRig:
    """The simulated 3-DOF testbed: the scenario's attitude-only plant behind an ESC and a command watchdog.

    Plant time is k·control_dt. :meth:`reading` reports the sensors at the current period; :meth:`advance`
    integrates one period under the commands that arrived in it (``[(t_rx, pwm counts), ...]``, ``t_rx`` in plant
    time): each physics step flies the newest command received by its start, or motor stop once that command is
    older than ``timeout`` (or before the first command: the motors are armed by the first one).
    """

    def __init__(self, sc: Scenario, esc: Esc, timeout: float = COMMAND_TIMEOUT) -> None:
        require(
            sc.kind == "attitude",
            "scenario.kind",
            sc.kind,
            'the ROS testbed flies attitude scenarios (kind = "attitude")',
        )
        require(
            not sc.plant.faults.sensors_on, "scenario.faults.sensors", "set", "sensor faults are not supported here"
        )
        require(math.isfinite(timeout) and timeout > 0, "testbed.command_timeout", timeout, "must be > 0 s")
        self.sc = sc
        self.esc = esc
        self.timeout = float(timeout)
        self.dt = sc.timing.dt
        self.n_sub = sc.timing.n_sub
        self.control_dt = sc.timing.control_dt
        self.key = jax.random.PRNGKey(sc.seed)
        self.x: State = sc.x0
        self.k = 0
        self.status = sim.ExitStatus.RUNNING
        self.events = RigEvents()
        self._held: tuple[float, np.ndarray] | None = None  # (t_rx, Ω from the newest command)
        self._armed = False  # motors follow the commands (armed by the first one, disarmed by the watchdog)
        self.applied = np.zeros((0, 4))  # (n_sub, 4) Ω_cmd of the last period's physics steps [rad/s]
        suite = sc.plant.suite
        self.sensing: Any = suite.init(self.x, sc.plant.params.g) if suite is not None else None
        # compiled once per rig, the plant baked in; the readings come back as one packed vector
        read = functools.partial(_read, sc.plant, self.control_dt)
        self._reading = Packing.of(jax.eval_shape(read, self.x, self.key, np.int32(0), self.sensing)[0])
        self._read = jax.jit(functools.partial(_read_packed, self._reading, read))
        self._integrate = jax.jit(functools.partial(_integrate, sc.plant, dt=self.dt))

    @property
    def t(self) -> float:
        return self.k * self.control_dt

    def warm_up(self) -> None:
        """Compile the sensor and physics steps (so the first real period meets its deadline); state unchanged."""
        jax.block_until_ready(self._read(self.x, self.key, np.int32(self.k), self.sensing))
        jax.block_until_ready(self._integrate(self.x, np.zeros((self.n_sub, 4)), np.float64(self.t)))

    def reading(self) -> RigReading:
        """The sensors at the current period (once per period: a suite's state moves on with each reading)."""
        flat, self.sensing = self._read(self.x, self.key, np.int32(self.k), self.sensing)
        q_imu, gyro, accel, mag, imu_valid, mag_valid, eul, Omega, q_true, omega_true, f_true = self._reading.unpack(
            np.asarray(flat)
        )
        return RigReading(
            k=self.k,
            t=self.t,
            q_imu=q_imu,
            gyro=gyro,
            accel=accel,
            mag=mag,
            imu_valid=imu_valid,
            mag_valid=mag_valid,
            encoders=np.radians(encoder_reading(eul)),
            Omega=Omega,
            q_true=q_true,
            omega_true=omega_true,
            f_true=f_true,
        )

    def step_commands(self, arrivals: list[tuple[float, np.ndarray]]) -> np.ndarray:
        """Ω_cmd [rad/s] of each physics step of the current period (n_sub, 4), updating the watchdog.

        A command takes effect at the first physics step that starts at or after its arrival; one that arrives
        after the last step of this period has started becomes the held command of the next period.
        """
        arrivals = sorted(arrivals, key=lambda a: a[0])
        out = np.zeros((self.n_sub, 4))
        i = 0
        for j in range(self.n_sub):
            s = self.t + j * self.dt
            while i < len(arrivals) and arrivals[i][0] <= s + _EPS:
                self._held = (arrivals[i][0], self.esc.decode(arrivals[i][1]))
                i += 1
            live = self._held is not None and s - self._held[0] <= self.timeout + _EPS
            if live != self._armed and self._held is not None:
                event = {"t": s, "age": s - self._held[0], "t_command": self._held[0]}
                if not live:
                    self.events.cuts.append(event)
                elif self.events.cuts:
                    self.events.resumes.append(event)
                self._armed = live
            if live and self._held is not None:
                out[j] = self._held[1]
        if i < len(arrivals):
            self._held = (arrivals[-1][0], self.esc.decode(arrivals[-1][1]))
        return out

    def advance(self, arrivals: list[tuple[float, np.ndarray]]) -> sim.ExitStatus:
        """Integrate one control period (see the class docstring); returns the exit status after it."""
        if self.status != sim.ExitStatus.RUNNING:
            return self.status
        self.applied = self.step_commands(arrivals)
        x_new, status = self._integrate(self.x, self.applied, np.float64(self.t))
        status = sim.ExitStatus(int(status))
        if status == sim.ExitStatus.RUNNING:
            self.x = x_new
        self.status = status
        self.k += 1
        return status


# --------------------------------------------------------------------------------------------------------------
# Both in one process
# --------------------------------------------------------------------------------------------------------------


def schedule(sc: Scenario, n: int) -> np.ndarray:
    """Commanded orientations (w, x, y, z) of the scenario at t_k = k·control_dt, k < n: (n, 4)."""
    t = np.arange(n) * sc.timing.control_dt
    return np.asarray(_schedule(sc.trajectory, t))


@jax.jit
def _schedule(trajectory: Any, t: Array) -> Array:
    return so3.quat_from_matrix(jax.vmap(lambda tk: trajectory(tk).R)(t))


def fly(sc: Scenario, core: ControllerCore, esc: Esc, n: int | None = None) -> dict[str, np.ndarray]:
    """The lock-step loop without middleware: n periods (default: the scenario's), the command of each sample
    applied for its whole period. Returns the per-period series (t, q_true, omega_true, encoders, Omega, q_ref,
    omega_cmd, pwm, u, R_c, held)."""
    n = sc.timing.n_steps if n is None else int(n)
    rig = GimbalRig(sc, esc)
    q_ref = schedule(sc, n)
    rows: dict[str, list[Any]] = {k: [] for k in ("t", "q_true", "omega_true", "encoders", "Omega", "omega_cmd")}
    rows.update({k: [] for k in ("pwm", "u", "R_c", "held", "q_ref")})
    for k in range(n):
        r = rig.reading()
        out = core.step(r.sample(), q_ref[k])
        for name, v in (("t", r.t), ("q_true", r.q_true), ("omega_true", r.omega_true), ("encoders", r.encoders)):
            rows[name].append(v)
        for name, v in (("Omega", r.Omega), ("omega_cmd", out.omega_cmd), ("pwm", out.pwm), ("u", out.u)):
            rows[name].append(v)
        rows["R_c"].append(out.R_c)
        rows["held"].append(out.held)
        rows["q_ref"].append(q_ref[k])
        if rig.advance([(r.t, out.pwm)]) != sim.ExitStatus.RUNNING:
            break
    if not rows["t"]:
        raise ConfigError("duration", n, "must cover at least one control period")
    return {k: np.asarray(v) for k, v in rows.items()}
