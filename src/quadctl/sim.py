"""The closed-loop simulator: true plant + disturbances + sensors + a controller, under JAX.

* Physics: fixed-step RK4 on (p, v, R ∈ R³ˣ³, ω, Ω) at ``dt`` (1 ms default); after each step R is pulled back
  onto SO(3) by one Newton–Schulz polar step (``so3.orthonormalize``), which keeps ‖RᵀR − I‖ at round-off.
* Control: every ``n_sub`` physics steps (``control_dt = n_sub·dt``), zero-order hold of the rotor command.
  Each control period is sensors → estimator → controller: the sensor suite (:mod:`quadctl.sensors`) reports
  :class:`~quadctl.estimation.base.Measurements` of the true state, the plant's estimator turns them into the
  estimate x̂ the controller reads; the records keep the true state (``"x"``) beside the estimate (``"x_hat"``)
  and, with a sensor suite, the measurements the estimator was given (``"meas"``, :func:`measurement_record`).
* Ground (position mode): if z < 0 then z = 0, v_z = max(v_z, 0), v_xy = 0 (spec §1.7); a plant with
  ``ground_contact=False`` flies through z = 0 (free flight everywhere, e.g. a start below the origin).
* Exit status: the run never raises inside the loop. Each control period checks the new state; on NaN/inf,
  leaving SO(3), divergence or a crash the state is frozen, the status and time are recorded, and the data up to
  that moment are kept.

The rollout is one ``lax.scan`` over control periods (an inner ``fori_loop`` over physics steps), so it can be
``jit``-ed, ``vmap``-ed over vehicles and differentiated. :func:`run` drives it from Python in chunks of one
simulated second to show progress; :func:`rollout` is the pure function for batches and gradients. The streaming
per-phase metrics that batches keep instead of time series are :mod:`quadctl.metrics`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from enum import IntEnum
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from quadctl import model, so3
from quadctl._jax import all_finite, host_array, once, pytree_dataclass, small_norm, static, strong
from quadctl.controllers.base import Controller
from quadctl.disturbances import Disturbances, Forcing
from quadctl.errors import ConfigError
from quadctl.estimation.base import Measurements
from quadctl.estimation.truth import NoisyTruth
from quadctl.faults import Faults
from quadctl.model import QuadrotorParams, State
from quadctl.sensors import Draws, NoiseSource, Sensors, SensorSuite, state_measurements

#: ‖RᵀR − I‖_max above which the state is declared off SO(3).
SO3_TOLERANCE = 1e-6
#: Distance from the origin [m] above which a run is declared diverged.
MAX_DISTANCE = 1e3
#: Speed [m/s] above which a run is declared diverged.
MAX_SPEED = 100.0
#: Body rate [rad/s] above which a run is declared diverged.
MAX_RATE = 200.0
#: Vertical speed at ground contact [m/s] above which the vehicle has crashed.
CRASH_SPEED = 2.0
#: Control periods per iteration of the compiled time loop (loop overhead vs compile time; measured best at 1–2).
SCAN_UNROLL = 1
#: Most control periods whose sensor noise is drawn in one vectorised call (:func:`scan_periods`).
NOISE_BLOCK = 128
#: Smallest block :func:`noise_block_size` accepts before it falls back to blocks of NOISE_BLOCK and a remainder.
NOISE_BLOCK_MIN = 32
#: Tilt [rad] at ground contact above which the vehicle has crashed.
CRASH_TILT = math.radians(60.0)


class ExitStatus(IntEnum):
    """How a run ended. ``RUNNING`` becomes ``COMPLETED`` when the last step is reached."""

    RUNNING = 0
    DIVERGED = 1
    NAN = 2
    LEFT_SO3 = 3
    CRASHED = 4
    COMPLETED = 5

    def describe(self) -> str:
        return {
            ExitStatus.RUNNING: "running",
            ExitStatus.COMPLETED: "completed",
            ExitStatus.DIVERGED: f"diverged (|p| > {MAX_DISTANCE:g} m, |v| > {MAX_SPEED:g} m/s or "
            f"|ω| > {MAX_RATE:g} rad/s)",
            ExitStatus.NAN: "NaN or inf in the state",
            ExitStatus.LEFT_SO3: f"attitude left SO(3) (|RᵀR − I| > {SO3_TOLERANCE:g})",
            ExitStatus.CRASHED: f"crashed (ground contact faster than {CRASH_SPEED:g} m/s or tilted more than "
            f"{math.degrees(CRASH_TILT):g}°)",
        }[self]


@pytree_dataclass
class Plant:
    """The true vehicle: parameters, disturbances, sensors and an optional gimbal (the 3-DOF testbed).

    ``gimbal`` is any pytree with ``torque(x: State) -> Array`` (extra body torque [N m]); ``attitude_only``
    freezes p and v (a gimbal at the CoM). ``faults`` are rotor, sensor and payload faults (none by default).
    ``ground_contact`` (static, default True) applies the ground of :func:`physics_step` at z = 0; False: none.
    ``sensors`` is the white-noise state model; ``suite`` the hardware sensors (:class:`SensorSuite`; None: none);
    ``estimator`` an :class:`quadctl.estimation.base.Estimator` (default ``noisy-truth``: the controller reads the
    white-noise state measurement, quadctl's original loop). Sensor faults act on the estimate the controller reads.
    """

    params: QuadrotorParams
    dist: Disturbances
    sensors: Sensors
    gimbal: Any = None
    faults: Faults = field(default_factory=Faults.none)
    attitude_only: bool = static(False)
    ground_contact: bool = static(True)
    suite: SensorSuite | None = None
    estimator: Any = field(default_factory=NoisyTruth)

    @staticmethod
    def ideal(params: QuadrotorParams, attitude_only: bool = False, ground_contact: bool = True) -> Plant:
        """The true vehicle equal to ``params``: no disturbances, no sensor noise, no faults."""
        return Plant(
            params=params,
            dist=Disturbances.none(),
            sensors=Sensors.none(),
            attitude_only=attitude_only,
            ground_contact=ground_contact,
        )


def rotor_speed(x: State, Omega_cmd: Array, plant: Plant) -> Array:
    """The rotor speeds that make thrust [rad/s]: the state's with a motor lag (τ_m > 0, Ω̇ = (Ω_cmd − Ω)/τ_m),
    else the command itself (rotors that follow it instantly)."""
    return jnp.where(plant.dist.tau_m > 0, x.Omega, Omega_cmd)


def dynamics(t: Array, x: State, Omega_cmd: Array, plant: Plant, forcing: Forcing | None = None) -> State:
    """Time derivative of the full state under a held rotor command Ω_cmd [rad/s] (``forcing``:
    ``plant.dist.forcing(t)`` if the caller already has it). The thrust comes from :func:`rotor_speed`."""
    p, d, faults = plant.params, plant.dist, plant.faults
    if faults.payload_on:
        p, d = faults.payload.apply(t, p, d)
    Omega = rotor_speed(x, Omega_cmd, plant)
    F, tau = faults.rotors.wrench(t, Omega, p) if faults.rotors_on else model.body_wrench(Omega, p)
    f_ext, tau_ext = d.wrench(plant.dist.forcing(t) if forcing is None else forcing, x.v, x.R, F)
    if plant.gimbal is not None:
        tau_ext = tau_ext + plant.gimbal.torque(x)
    p_dot, v_dot, R_dot, w_dot = model.rigid_body_derivative(x, F, tau, f_ext, tau_ext, p)
    lag = d.tau_m > 0
    Omega_dot = jnp.where(lag, (Omega_cmd - x.Omega) / jnp.where(lag, d.tau_m, 1.0), 0.0)
    if plant.attitude_only:
        p_dot, v_dot = jnp.zeros(3), jnp.zeros(3)
    return State(p=p_dot, v=v_dot, R=R_dot, omega=w_dot, Omega=Omega_dot)


def _axpy(a: float | Array, dx: State, x: State) -> State:
    return jax.tree_util.tree_map(lambda xi, di: xi + a * di, x, dx)


def rk4_step(t: Array, x: State, Omega_cmd: Array, plant: Plant, dt: float) -> State:
    """One classical RK4 step of :func:`dynamics` under the held command Ω_cmd [rad/s], then the SO(3) pull-back
    of R. Without a motor lag the rotors turn at Ω_cmd over the step (and the new state's Ω is Ω_cmd); with one,
    Ω follows Ω_cmd through the lag from the state's Ω."""
    x = State(p=x.p, v=x.v, R=x.R, omega=x.omega, Omega=rotor_speed(x, Omega_cmd, plant))
    f0, f_half, f1 = (plant.dist.forcing(tt) for tt in (t, t + 0.5 * dt, t + dt))  # stages 2 and 3 share t + dt/2
    k1 = dynamics(t, x, Omega_cmd, plant, f0)
    k2 = dynamics(t + 0.5 * dt, _axpy(0.5 * dt, k1, x), Omega_cmd, plant, f_half)
    k3 = dynamics(t + 0.5 * dt, _axpy(0.5 * dt, k2, x), Omega_cmd, plant, f_half)
    k4 = dynamics(t + dt, _axpy(dt, k3, x), Omega_cmd, plant, f1)
    y = jax.tree_util.tree_map(lambda xi, a, b, c, d_: xi + dt / 6.0 * (a + 2 * b + 2 * c + d_), x, k1, k2, k3, k4)
    return State(p=y.p, v=y.v, R=so3.orthonormalize(y.R), omega=y.omega, Omega=y.Omega)


def physics_step(t: Array, x: State, Omega_cmd: Array, plant: Plant, dt: float) -> tuple[State, Array]:
    """RK4 step plus ground contact (unless ``plant.ground_contact`` is False or the plant is attitude-only).
    Returns the new state and whether this step was a crash.

    Rotor faults act here: the motors follow :meth:`quadctl.faults.RotorFaults.command` instead of ``Omega_cmd``.
    """
    if plant.faults.rotors_on:
        Omega_cmd = plant.faults.rotors.command(t, Omega_cmd, x.Omega)
    y = rk4_step(t, x, Omega_cmd, plant, dt)
    if plant.attitude_only or not plant.ground_contact:
        return y, jnp.asarray(False)
    touch = y.p[2] < 0.0
    crash = touch & ((y.v[2] < -CRASH_SPEED) | (y.R[2, 2] < math.cos(CRASH_TILT)))
    p = jnp.where(touch, y.p.at[2].set(0.0), y.p)
    v = jnp.where(touch, jnp.stack([0.0, 0.0, jnp.maximum(y.v[2], 0.0)]), y.v)
    return State(p=p, v=v, R=y.R, omega=y.omega, Omega=y.Omega), crash


def check_state(x: State, crashed: Array) -> Array:
    """Exit status code of a new state (``ExitStatus.RUNNING`` if it is healthy)."""
    finite = all_finite(x)
    off = so3.orthogonality_error(x.R) > SO3_TOLERANCE
    big = (small_norm(x.p) > MAX_DISTANCE) | (small_norm(x.v) > MAX_SPEED) | (small_norm(x.omega) > MAX_RATE)
    return jnp.select(
        [~finite, off, big, crashed],
        [ExitStatus.NAN, ExitStatus.LEFT_SO3, ExitStatus.DIVERGED, ExitStatus.CRASHED],
        ExitStatus.RUNNING,
    ).astype(jnp.int32)


@pytree_dataclass
class Carry:
    """Loop state of a rollout: step index k, true state, controller state, status, event time, RNG key and the
    state of the sensor faults (:class:`quadctl.faults.SensorState`; None when the plant has none), of the sensor
    suite (:class:`quadctl.sensors.SuiteState`; None without one) and of the estimator (None if it keeps none)."""

    k: Array
    x: State
    cstate: Any
    status: Array
    t_event: Array
    key: Array
    sensor: Any = None
    sensing: Any = None
    est: Any = None


@dataclass(frozen=True)
class Timing:
    """Physics step ``dt`` [s], physics steps per control period ``n_sub`` and control periods ``n_steps``."""

    dt: float
    n_sub: int
    n_steps: int

    @property
    def control_dt(self) -> float:
        return self.dt * self.n_sub

    @staticmethod
    def make(duration: float, dt: float = 1e-3, control_dt: float = 1e-3) -> Timing:
        """Validate the rates: ``control_dt`` must be a whole multiple of ``dt``."""
        if not (dt > 0 and math.isfinite(dt)):
            raise ConfigError("sim.dt", dt, "must be > 0 s")
        if not (control_dt > 0 and math.isfinite(control_dt)):
            raise ConfigError("sim.control_dt", control_dt, "must be > 0 s")
        ratio = control_dt / dt
        n_sub = round(ratio)
        if n_sub < 1 or abs(ratio - n_sub) > 1e-9 * ratio:
            raise ConfigError(
                "sim.dt",
                dt,
                f"must be ≤ sim.control_dt = {control_dt} s and divide it into a whole number of physics steps",
            )
        if not (duration > 0 and math.isfinite(duration)):
            raise ConfigError("duration", duration, "must be > 0 s")
        return Timing(dt=dt, n_sub=n_sub, n_steps=max(1, round(duration / control_dt)))


def noise_source(plant: Plant) -> NoiseSource:
    """What :func:`scan_periods` draws a plant's sensor noise from (white-noise state model and sensor suite)."""
    return NoiseSource(state_model=plant.sensors, suite=plant.suite)


def _period_draws(plant: Plant, key: Array, k: Array, noise: Array | Draws | None) -> Draws:
    """This period's draws: ``noise`` as :func:`scan_periods` gave it (a :class:`Draws`, or only the white-noise
    model's (4, 3) from a caller scanning over ``plant.sensors``); whatever is missing is drawn here."""
    d = noise if isinstance(noise, Draws) else Draws(state=noise, suite=None)
    state = plant.sensors.noise(key, k) if d.state is None and plant.sensors.noisy else d.state
    suite = plant.suite.noise(key, k) if d.suite is None and plant.suite is not None else d.suite
    return Draws(state=state, suite=suite)


def sense(
    plant: Plant, x: State, k: Array, key: Array, dt_c: float, sensing: Any, noise: Array | Draws | None = None
) -> tuple[Any, Any]:
    """The measurements of control period k (true state x) and the new sensor-suite state."""
    d = _period_draws(plant, key, k, noise)
    x_meas = plant.sensors.measure_with(x, d.state)
    if plant.suite is None:
        return state_measurements(x, x_meas), sensing
    if sensing is None:
        raise ValueError("the plant has a sensor suite: build the carry with init_carry(..., plant=plant)")
    return plant.suite.sample(sensing, x, k, dt_c, plant.params.g, d.suite, x_meas)


def measurement_record(meas: Measurements, suite: SensorSuite) -> dict[str, Array]:
    """What a run whose plant has a sensor suite records of one period's measurements (``record["meas"]``): the
    numbers its estimator was given (:class:`~quadctl.estimation.base.Measurements`), the fix only if the suite
    has one. A plant without a suite records none (its compiled loop is unchanged)."""
    rec = {
        "accel": meas.accel,  # (n_imu, 3) m/s², each IMU's frame, held between its samples
        "gyro": meas.gyro,  # (n_imu, 3) rad/s, each IMU's frame
        "mag": meas.mag,  # (n_imu, 3) µT, each IMU's frame
        "imu_valid": meas.imu_valid,  # (n_imu,) bool, a new accelerometer/gyro sample this period
        "mag_valid": meas.mag_valid,  # (n_imu,) bool, a new magnetometer sample (False: none, or no magnetometer)
    }
    if suite.fix is not None:
        rec["p_fix"] = meas.p_fix  # (3,) m, world
        rec["v_fix"] = meas.v_fix  # (3,) m/s, world
        rec["fix_valid"] = meas.fix_valid  # () bool, a new fix arrived this period
    return rec


def init_carry(controller: Controller, trajectory: Any, x0: State, key: Array, plant: Plant | None = None) -> Carry:
    """Initial loop state at t = 0. ``plant`` is needed when it keeps a state: sensor faults, a sensor suite or a
    stateful estimator (whose ``init`` reads the measurements of period 0)."""
    cstate = controller.init(x0, trajectory(jnp.asarray(0.0)))
    sensor = plant.faults.sensors.init(x0) if plant is not None and plant.faults.sensors_on else None
    sensing, est = None, None
    if plant is not None:
        sensing = plant.suite.init(x0, plant.params.g) if plant.suite is not None else None
        meas0, _ = sense(plant, x0, jnp.asarray(0, dtype=jnp.int32), key, 1.0, sensing)  # Δt unused at k = 0
        est = plant.estimator.init(x0, meas0)
    carry = Carry(
        k=jnp.asarray(0, dtype=jnp.int32),
        x=x0,
        cstate=cstate,
        status=jnp.asarray(ExitStatus.RUNNING, dtype=jnp.int32),
        t_event=jnp.asarray(jnp.nan),
        key=key,
        sensor=sensor,
        sensing=sensing,
        est=est,
    )
    # strong dtypes, so that a carry coming back from `advance` has the same type and nothing is recompiled
    return strong(carry)


def control_period(
    carry: Carry,
    controller: Controller,
    plant: Plant,
    trajectory: Any,
    timing: Timing,
    n_total: Array,
    noise: Array | None = None,
) -> tuple[Carry, dict[str, Any]]:
    """One control period: sense, estimate, control, integrate ``n_sub`` physics steps, check. Returns the record.

    ``noise``: this period's sensor draws if the caller drew them ahead (:func:`scan_periods` over
    :func:`noise_source`: a :class:`~quadctl.sensors.Draws`; over ``plant.sensors``: the white-noise model's
    (4, 3)); what is missing is drawn here.
    """
    dt_c = timing.control_dt
    t = carry.k * dt_c
    ref = trajectory(t)
    meas, sensing = sense(plant, carry.x, carry.k, carry.key, dt_c, carry.sensing, noise)
    x_hat, est = plant.estimator.update(carry.est, meas, dt_c)
    x_meas, sensor = x_hat, carry.sensor
    if plant.faults.sensors_on:
        x_meas, sensor = plant.faults.sensors.apply(carry.k, t, x_meas, carry.sensor)
    cmd, cstate = controller.update(x_meas, ref, carry.cstate, dt_c)

    def body(j: Array, xc: tuple[State, Array]) -> tuple[State, Array]:
        x, crashed = xc
        y, c = physics_step(t + j * timing.dt, x, cmd.omega_cmd, plant, timing.dt)
        return y, crashed | c

    if timing.n_sub == 1:  # the common 1 kHz / 1 kHz case: no inner loop
        x_new, crashed = body(jnp.asarray(0), (carry.x, jnp.asarray(False)))
    else:
        x_new, crashed = jax.lax.fori_loop(0, timing.n_sub, body, (carry.x, jnp.asarray(False)))
    running = (carry.status == ExitStatus.RUNNING) & (carry.k < n_total)
    status_new = check_state(x_new, crashed)
    ok = once(running & (status_new == ExitStatus.RUNNING))
    keep = lambda new, old: jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), new, old)  # noqa: E731
    status = jnp.where(running & (status_new != ExitStatus.RUNNING), status_new, carry.status)
    t_event = jnp.where(running & (status_new != ExitStatus.RUNNING), t + dt_c, carry.t_event)
    record = {"t": t, "x": carry.x, "x_hat": x_hat, "ref": ref, "cmd": cmd, "status": status}
    if sensing is not None and sensing.encoders is not None:
        record["encoders"] = sensing.encoders  # (3,) deg, the testbed's truth
    if plant.suite is not None:
        record["meas"] = measurement_record(meas, plant.suite)
    new = Carry(
        k=carry.k + 1,
        x=keep(x_new, carry.x),
        cstate=keep(cstate, carry.cstate),
        status=status,
        t_event=t_event,
        key=carry.key,
        sensor=keep(sensor, carry.sensor),
        sensing=keep(sensing, carry.sensing),
        est=keep(est, carry.est),
    )
    return new, record


def finished(carry: Carry) -> Carry:
    """Mark a run that reached its last step without an exit event as ``COMPLETED``."""
    status = jnp.where(carry.status == ExitStatus.RUNNING, ExitStatus.COMPLETED, carry.status).astype(jnp.int32)
    return replace(carry, status=status)


def advance(
    carry: Carry,
    controller: Controller,
    plant: Plant,
    trajectory: Any,
    timing: Timing,
    n: int,
    record: bool = True,
    n_total: Array | int | None = None,
) -> tuple[Carry, dict[str, Any] | None]:
    """Run ``n`` control periods with ``lax.scan`` (pure; jit/vmap/grad friendly).

    ``n_total``: the run's length in control periods, after which the carry stops changing (default
    ``timing.n_steps``). :func:`run` passes it as data, so one compiled chunk serves every duration.
    """
    n_total = jnp.asarray(timing.n_steps if n_total is None else n_total)

    def step(c: Carry, noise: Array | None) -> tuple[Carry, dict[str, Any] | None]:
        c2, rec = control_period(c, controller, plant, trajectory, timing, n_total, noise)
        return c2, (rec if record else None)

    return scan_periods(step, carry, n, noise_source(plant))


def noise_block_size(n: int) -> int:
    """Periods per noise block for a scan of ``n`` periods: the largest divisor of ``n`` up to :data:`NOISE_BLOCK`
    when it is at least :data:`NOISE_BLOCK_MIN` (one scan, one copy of the step in the program: 1,000 periods are
    8 blocks of 125), else :data:`NOISE_BLOCK` (then the remainder is a second scan, which compiles the step twice:
    a noisy mission's chunk compiled in 10 s instead of 5 s that way, bench/README)."""
    if n <= NOISE_BLOCK:
        return n
    best = max(d for d in range(1, NOISE_BLOCK + 1) if n % d == 0)
    return best if best >= NOISE_BLOCK_MIN else NOISE_BLOCK


def scan_periods(
    step: Callable[[Any, Array | None], tuple[Any, Any]],
    init: Any,
    n: int,
    sensors: Sensors | NoiseSource,
    carry_of: Callable[[Any], Carry] = lambda c: c,
) -> tuple[Any, Any]:
    """``lax.scan`` of ``step(c, noise) -> (c, y)`` over n control periods (``carry_of(c)`` is the sim Carry).

    With noisy sensors the draws of a block of periods (:func:`noise_block_size`) are made at once
    (``sensors.noise_block``: the white-noise model's :meth:`Sensors.noise_block`, or :func:`noise_source`'s, which
    adds the sensor suite's; the same numbers as one draw per period) and scanned over; otherwise ``noise`` is None.
    """
    if not sensors.noisy:
        return jax.lax.scan(lambda c, _: step(c, None), init, None, length=n, unroll=SCAN_UNROLL)

    def block(m: int) -> Callable[[Any, None], tuple[Any, Any]]:
        def run(c: Any, _: None) -> tuple[Any, Any]:
            sc = carry_of(c)
            return jax.lax.scan(step, c, sensors.noise_block(sc.key, sc.k, m), unroll=SCAN_UNROLL)

        return run

    m = noise_block_size(n)
    n_blocks, rest = divmod(n, m)
    c, parts = init, []
    if n_blocks:
        c, ys = jax.lax.scan(block(m), c, None, length=n_blocks)
        parts.append(jax.tree_util.tree_map(lambda a: a.reshape(n_blocks * m, *a.shape[2:]), ys))
    if rest:
        c, ys = block(rest)(c, None)
        parts.append(ys)
    return c, jax.tree_util.tree_map(lambda *a: jnp.concatenate(a), *parts)


def rollout(
    controller: Controller,
    plant: Plant,
    trajectory: Any,
    x0: State,
    key: Array,
    timing: Timing,
    record: bool = True,
) -> tuple[Carry, dict[str, Any] | None]:
    """The whole run as one pure function: ``(final carry, records)``. Batch it with ``jax.vmap``."""
    carry, records = advance(
        init_carry(controller, trajectory, x0, key, plant),
        controller,
        plant,
        trajectory,
        timing,
        timing.n_steps,
        record,
    )
    return finished(carry), records


_advance_jit = jax.jit(advance, static_argnames=("timing", "n", "record"))


def chunk_timing(timing: Timing, n: int) -> Timing:
    """The static timing of a chunk of ``n`` periods: the rates of ``timing``, and ``n`` in place of the run's
    length (which :func:`run` passes to :func:`advance` as data), so runs of any duration share one program."""
    return replace(timing, n_steps=n)


_init_jit = jax.jit(init_carry)


def host_key(seed: int) -> Array:
    """``jax.random.PRNGKey(seed)`` made on the host: the default threefry2x32 key is the seed's high and low 32 bits
    (``PRNGKey`` compiles a small seeding program in every new process, bench/README); any other PRNG set-up gets
    ``PRNGKey`` itself."""
    if jax.config.jax_default_prng_impl != "threefry2x32" or jax.config.jax_enable_custom_prng:
        return jax.random.PRNGKey(seed)
    return host_array([(seed >> 32) & 0xFFFFFFFF, seed & 0xFFFFFFFF], dtype=jnp.uint32)


def run(
    controller: Controller,
    plant: Plant,
    trajectory: Any,
    x0: State,
    timing: Timing,
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
    chunk_seconds: float = 1.0,
) -> tuple[Carry, dict]:
    """Run a simulation from Python in chunks of ``chunk_seconds`` (for progress and early exit).

    Returns the final carry and the records as NumPy arrays (pytrees of arrays with a leading time axis),
    truncated to the periods actually simulated (up to and including the one where the run ended).
    """
    carry = _init_jit(controller, trajectory, x0, host_key(seed), plant)
    # every chunk is chunk_seconds long, also the only one of a shorter run (its periods past the end change
    # nothing and are dropped): one compiled chunk per structure and rate, whatever the duration
    chunk = max(1, round(chunk_seconds / timing.control_dt))
    static, n_total = chunk_timing(timing, chunk), np.asarray(timing.n_steps, dtype=carry.k.dtype)
    records = []
    done = 0
    while done < timing.n_steps:
        carry, rec = _advance_jit(carry, controller, plant, trajectory, static, chunk, n_total=n_total)
        records.append(jax.tree_util.tree_map(np.asarray, rec))
        done += chunk
        if progress is not None:
            progress(min(done, timing.n_steps), timing.n_steps)
        if int(carry.status) != ExitStatus.RUNNING:
            break
    recs = jax.tree_util.tree_map(lambda *a: np.concatenate(a, axis=0), *records)
    status = np.asarray(recs["status"])
    n_keep = min(timing.n_steps, status.shape[0])
    bad = np.nonzero(status[:n_keep] != ExitStatus.RUNNING)[0]
    if bad.size:
        n_keep = int(bad[0]) + 1
    recs = jax.tree_util.tree_map(lambda a: a[:n_keep], recs)
    status = int(carry.status)  # finished(carry), decided on the host (no program to compile for it)
    return replace(
        carry, status=host_array(ExitStatus.COMPLETED if status == ExitStatus.RUNNING else status, jnp.int32)
    ), recs
