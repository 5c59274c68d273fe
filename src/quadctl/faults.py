"""Faults of the true plant: rotors, sensors and payload. Everything is off by default, pure JAX and batchable.

A fault is numbers, not code: an onset time and parameters in arrays of fixed shape, so a campaign can
``vmap`` over fault parameters without recompiling (a fault that never happens has onset ``t0 = inf``).

* **Rotors** (:class:`RotorFaults`, per rotor, each kind with its own onset time):

  - loss of effectiveness: from ``t_loss`` rotor i produces (1 − ``loss_i``) of its thrust and drag torque
    (0 = healthy, 1 = the rotor is gone);
  - speed limit: from ``t_limit`` the true rotor cannot spin faster than ``omega_max_i`` [rad/s] (the
    controller's mixer still believes the nominal limit);
  - stuck: from ``t_stuck`` the rotor keeps the speed it had at onset (``stuck_hold``) or turns at
    ``stuck_speed_i`` [rad/s], whatever is commanded.

* **Sensors** (:class:`SensorFaults`; noise and biases are the sensor model of :class:`quadctl.sensors.Sensors`):
  delay of N control periods (a ring buffer in the loop state), a lower rate (a new sample every k periods,
  held in between), dropouts (the last value held over time windows) and stuck channels (the last value held
  from ``stuck_t0`` on). The channels are the measured position, velocity, attitude and body rate
  (:data:`CHANNELS`); the rotor speeds are not a sensor channel and pass through, undelayed. Before the first
  delayed sample arrives the controller sees the true initial state.

* **Payload** (:class:`PayloadChange`): at ``t0`` the true mass, inertia and centre-of-mass offset jump to new
  values, e.g. a point mass picked up or a package released (:meth:`PayloadChange.point_mass`).

Two modelling choices, both deliberate:

* **Onset inside a step.** Rotor and payload faults are functions of the time at which the dynamics are
  evaluated (``t >= t0``), so a fault acts from the first RK4 stage at or after its onset: the physics step
  that *ends* at ``t0`` already carries it in its last stage (weight 1/6), and a step containing ``t0`` in
  its half carries it in the later stages. The error is at most one physics step (1 ms by default) in the
  onset time, the price of keeping faults as numbers that batch without recompiling.
* **Payload without momentum exchange.** A payload change switches the mass, inertia and centre of mass while
  the state (p, v, R, ω) is unchanged: the velocity and body rate are continuous, so linear and angular
  momentum jump with the mass (an object picked up at the vehicle's own velocity, or released without a push),
  not an inelastic capture of an object at rest.

Step wind is a disturbance (:class:`quadctl.disturbances.StepWind`); gusts and impacts already were. Scenario
files set all of these in their ``[faults]`` section (see :mod:`quadctl.scenarios`).

:class:`Faults` bundles the three groups with static flags that say which groups are simulated at all, so
a plant without faults compiles to exactly the program it compiled to before faults existed. Plants that are
batched together must have the same flags and shapes: :func:`quadctl.batch.align` makes them so, from the
fields' metadata (the flags merge with ``any``, the sensor buffer with ``max``, dropout windows pad with windows
that never open).

The fault-matrix experiment that flies these faults is :mod:`quadctl.experiments.fault_matrix`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from quadctl import model
from quadctl._jax import host_array, merged, pytree_dataclass, ragged
from quadctl.disturbances import Disturbances
from quadctl.errors import ConfigError, require
from quadctl.model import QuadrotorParams, State

__all__ = [
    "CHANNELS",
    "MAX_DELAY",
    "MAX_RATE_DIVIDER",
    "Faults",
    "PayloadChange",
    "RotorFaults",
    "SensorFaults",
    "SensorState",
]

#: Measured channels that sensor faults act on, in mask order.
CHANNELS = ("p", "v", "R", "omega")
#: Longest sensor delay [control periods] a fault may have (bounds the ring buffer).
MAX_DELAY = 1000
#: Largest sample-rate divider.
MAX_RATE_DIVIDER = 1000

_INF = float("inf")


def _per_rotor(value: Any, name: str, lo: float, hi: float, unit: str, allow_inf: bool = False) -> np.ndarray:
    """A scalar (every rotor) or 4 numbers, each in [lo, hi] (inf allowed if ``allow_inf``) → (4,) array."""
    try:
        a = np.broadcast_to(np.asarray(value, dtype=float), (4,)).copy()
    except (TypeError, ValueError):
        raise ConfigError(name, value, "must be a number or a list of 4 numbers (one per rotor)") from None
    ok = np.isfinite(a) | (allow_inf & np.isposinf(a))
    require(
        bool(np.all(ok & (a >= lo) & (a <= hi))),
        name,
        value,
        f"must be in [{lo:g}, {hi:g}]{' or inf' if allow_inf else ''} {unit}".rstrip(),
    )
    return a


def _time(value: Any, name: str) -> np.ndarray:
    """Onset times [s]: a scalar or 4 numbers ≥ 0 (inf: never)."""
    return _per_rotor(value, name, 0.0, _INF, "s", allow_inf=True)


def _channel_mask(channels: Sequence[str], name: str) -> np.ndarray:
    if isinstance(channels, str):
        channels = (channels,)
    bad = [c for c in channels if c not in CHANNELS]
    require(not bad and len(channels) > 0, name, list(channels), f"must be a non-empty list of {CHANNELS}")
    return np.array([c in channels for c in CHANNELS])


# --------------------------------------------------------------------------------------------------------------
# Rotors
# --------------------------------------------------------------------------------------------------------------


@pytree_dataclass
class RotorFaults:
    """Per-rotor actuator faults (rotor i = index i − 1; see the module docstring).

    Attributes
    ----------
    loss : fraction of thrust and drag torque lost [-], (4,) in [0, 1]
    t_loss : onset of the loss [s], (4,)
    omega_max : true rotor speed limit [rad/s], (4,) (inf: none)
    t_limit : onset of the limit [s], (4,)
    stuck : the rotor is stuck from ``t_stuck`` on, (4,) bool
    stuck_hold : stuck at the speed it has at onset (else at ``stuck_speed``), (4,) bool
    stuck_speed : speed of a stuck rotor [rad/s], (4,)
    t_stuck : onset of the stuck rotor [s], (4,)
    """

    loss: Array
    t_loss: Array
    omega_max: Array
    t_limit: Array
    stuck: Array
    stuck_hold: Array
    stuck_speed: Array
    t_stuck: Array

    @staticmethod
    def none() -> RotorFaults:
        """Healthy rotors."""
        return RotorFaults.make()

    @staticmethod
    def make(
        loss: Any = 0.0,
        t_loss: Any = 0.0,
        omega_max: Any = _INF,
        t_limit: Any = 0.0,
        stuck: Any = False,
        stuck_speed: Any = None,
        t_stuck: Any = 0.0,
    ) -> RotorFaults:
        """Validated rotor faults; each argument is one value for every rotor or a list of 4.

        ``loss`` ∈ [0, 1] [-]; ``omega_max`` > 0 [rad/s] (inf: no limit); ``stuck`` bools; ``stuck_speed`` ≥ 0
        [rad/s] or None (None, or NaN in a list: stuck at the speed the rotor has at onset); onset times ≥ 0 [s].
        """
        loss_a = _per_rotor(loss, "faults.rotors.loss", 0.0, 1.0, "")
        wmax = _per_rotor(omega_max, "faults.rotors.omega_max", 0.0, _INF, "rad/s", allow_inf=True)
        require(bool(np.all(wmax > 0)), "faults.rotors.omega_max", omega_max, "must be > 0 rad/s (or inf)")
        try:
            stuck_a = np.broadcast_to(np.asarray(stuck, dtype=bool), (4,)).copy()
        except (TypeError, ValueError):
            raise ConfigError("faults.rotors.stuck", stuck, "must be a bool or a list of 4 bools") from None
        if stuck_speed is None:
            hold, speed = np.ones(4, dtype=bool), np.zeros(4)
        else:
            raw = [math.nan if s is None else s for s in np.broadcast_to(np.asarray(stuck_speed, dtype=object), (4,))]
            try:
                speed = np.asarray(raw, dtype=float)
            except (TypeError, ValueError):
                raise ConfigError("faults.rotors.stuck_speed", stuck_speed, "must be ≥ 0 rad/s or None") from None
            hold = np.isnan(speed)
            speed = np.where(hold, 0.0, speed)
            require(
                bool(np.all(np.isfinite(speed) & (speed >= 0))),
                "faults.rotors.stuck_speed",
                stuck_speed,
                "must be a finite speed ≥ 0 rad/s (or None: hold the speed at onset)",
            )
        f = host_array
        return RotorFaults(
            loss=f(loss_a),
            t_loss=f(_time(t_loss, "faults.rotors.t_loss")),
            omega_max=f(wmax),
            t_limit=f(_time(t_limit, "faults.rotors.t_limit")),
            stuck=f(stuck_a, dtype=bool),
            stuck_hold=f(hold, dtype=bool),
            stuck_speed=f(speed),
            t_stuck=f(_time(t_stuck, "faults.rotors.t_stuck")),
        )

    def effectiveness(self, t: Array) -> Array:
        """Thrust factor of each rotor at time t [-], (4,): 1 − loss after ``t_loss``, else 1."""
        return jnp.where(t >= self.t_loss, 1.0 - self.loss, 1.0)

    def command(self, t: Array, Omega_cmd: Array, Omega: Array) -> Array:
        """The rotor speed command the motors actually follow [rad/s]: limited, and overridden where stuck.

        ``Omega`` is the present rotor speed (a rotor stuck with ``stuck_hold`` is commanded to stay there).
        """
        limit = jnp.where(t >= self.t_limit, self.omega_max, jnp.inf)
        cmd = jnp.minimum(Omega_cmd, limit)
        frozen = self.stuck & (t >= self.t_stuck)
        return jnp.where(frozen, jnp.where(self.stuck_hold, Omega, self.stuck_speed), cmd)

    def wrench(self, t: Array, Omega: Array, p: QuadrotorParams) -> tuple[Array, Array]:
        """Thrust F [N] and body torque τ [N m] of rotor speeds Ω with the loss of effectiveness at t."""
        w = model.allocation_matrix(p) @ (self.effectiveness(t) * model.rotor_thrusts(Omega, p))
        return w[0], w[1:]


# --------------------------------------------------------------------------------------------------------------
# Payload
# --------------------------------------------------------------------------------------------------------------


@pytree_dataclass
class PayloadChange:
    """At ``t0`` [s] the true mass becomes ``m`` [kg], the inertia about the new CoM ``J`` [kg m²] (3, 3) and the
    CoM offset from the geometric centre ``r_cm`` [m] (body axes). ``t0 = inf``: never."""

    t0: Array
    m: Array
    J: Array
    r_cm: Array

    @staticmethod
    def none() -> PayloadChange:
        """No change (onset never)."""
        return PayloadChange(
            t0=host_array(math.inf), m=host_array(1.0), J=host_array(np.eye(3)), r_cm=host_array(np.zeros(3))
        )

    @staticmethod
    def point_mass(
        params: QuadrotorParams, mass: float, position: Any, t0: float, r_cm: Any = (0.0, 0.0, 0.0)
    ) -> PayloadChange:
        """A point mass ``mass`` [kg] attached at ``position`` [m] (body axes, from the geometric centre) at ``t0``.

        A negative ``mass`` releases a point mass that was there (a delivered package). ``params`` and ``r_cm``
        [m] are the true vehicle before the change (inertia J about the CoM c = ``r_cm``). The new CoM is
        c' = (m c + m_p r_p)/(m + m_p) and, by the parallel-axis theorem,
        J' = J + m (‖d₁‖²I − d₁d₁ᵀ) + m_p (‖d₂‖²I − d₂d₂ᵀ) with d₁ = c − c', d₂ = r_p − c'.
        """
        pos = np.asarray(position, dtype=float)
        c = np.asarray(r_cm, dtype=float)
        require(
            pos.shape == (3,) and bool(np.all(np.isfinite(pos))),
            "faults.payload.position",
            position,
            "must be 3 finite numbers [m]",
        )
        require(
            c.shape == (3,) and bool(np.all(np.isfinite(c))),
            "faults.payload.r_cm",
            r_cm,
            "must be 3 finite numbers [m]",
        )
        require(bool(np.isfinite(t0)) and t0 >= 0, "faults.payload.t0", t0, "must be a finite time ≥ 0 s")
        m0 = float(params.m)
        require(
            bool(np.isfinite(mass)) and m0 + mass > 0,
            "faults.payload.mass",
            mass,
            f"must be finite and > −{m0:g} kg (the vehicle's mass)",
        )
        m1 = m0 + mass
        c1 = (m0 * c + mass * pos) / m1

        def shift(d: np.ndarray) -> np.ndarray:
            return float(d @ d) * np.eye(3) - np.outer(d, d)

        J1 = np.asarray(params.J) + m0 * shift(c - c1) + mass * shift(pos - c1)
        require(
            bool(np.linalg.eigvalsh(J1).min() > 0),
            "faults.payload.mass",
            mass,
            "leaves an inertia that is not positive definite (release less mass, or from another point)",
        )
        f = host_array
        return PayloadChange(t0=f(t0), m=f(m1), J=f(J1), r_cm=f(c1))

    def apply(self, t: Array, p: QuadrotorParams, d: Disturbances) -> tuple[QuadrotorParams, Disturbances]:
        """The true parameters and disturbances at time t."""
        on = t >= self.t0
        p = replace(p, m=jnp.where(on, self.m, p.m), J=jnp.where(on, self.J, p.J))
        return p, replace(d, r_cm=jnp.where(on, self.r_cm, d.r_cm))


# --------------------------------------------------------------------------------------------------------------
# Sensors
# --------------------------------------------------------------------------------------------------------------


@pytree_dataclass
class SensorState:
    """Loop state of the sensor faults: ring buffer of the last ``buffer + 1`` raw measurements (leading axis;
    None without a delay) and the last measurement handed to the controller."""

    buf: Any
    held: State


@pytree_dataclass
class SensorFaults:
    """Sensor degradations (see the module docstring).

    Attributes
    ----------
    delay : delay [control periods], int, 0 ≤ delay ≤ ``buffer``
    rate_divider : a new sample every ``rate_divider`` control periods (held in between), int ≥ 1
    dropout_t0, dropout_t1 : dropout windows [t0, t1) [s], (W,)
    dropout_mask : channels each window affects, (W, 4) bool (order :data:`CHANNELS`)
    stuck_t0 : per channel, the time from which it is stuck at its last value [s], (4,) (inf: never)
    buffer : ring-buffer length − 1 (static: the longest delay the compiled program supports)
    """

    delay: Array
    rate_divider: Array
    dropout_t0: Array = ragged(_INF)
    dropout_t1: Array = ragged(_INF)
    dropout_mask: Array = ragged(False)
    stuck_t0: Array
    buffer: int = merged(0, max)

    @staticmethod
    def none() -> SensorFaults:
        """Healthy sensors."""
        return SensorFaults.make()

    @staticmethod
    def make(
        delay: int = 0,
        rate_divider: int = 1,
        dropouts: Sequence[tuple[Any, ...]] = (),
        stuck_t0: float = _INF,
        stuck_channels: Sequence[str] = CHANNELS,
        buffer: int | None = None,
    ) -> SensorFaults:
        """Validated sensor faults.

        Parameters
        ----------
        delay : measurement delay [control periods], 0 … :data:`MAX_DELAY`
        rate_divider : sample every k-th control period, 1 … :data:`MAX_RATE_DIVIDER`
        dropouts : windows ``(t0 [s], duration [s])`` or ``(t0, duration, channels)``; all channels by default
        stuck_t0 : time [s] from which ``stuck_channels`` hold their last value (inf: never)
        buffer : ring-buffer size (default ``delay``; give the largest delay of a batch to batch delays)
        """
        require(
            isinstance(delay, int | np.integer) and not isinstance(delay, bool) and 0 <= delay <= MAX_DELAY,
            "faults.sensors.delay_periods",
            delay,
            f"must be an integer in [0, {MAX_DELAY}] control periods",
        )
        buffer = int(delay) if buffer is None else buffer
        require(
            isinstance(buffer, int | np.integer) and delay <= buffer <= MAX_DELAY,
            "faults.sensors.buffer",
            buffer,
            f"must be an integer in [delay = {delay}, {MAX_DELAY}]",
        )
        require(
            isinstance(rate_divider, int | np.integer)
            and not isinstance(rate_divider, bool)
            and 1 <= rate_divider <= MAX_RATE_DIVIDER,
            "faults.sensors.rate_divider",
            rate_divider,
            f"must be an integer in [1, {MAX_RATE_DIVIDER}]",
        )
        t0s, t1s, masks = [], [], []
        for i, w in enumerate(dropouts):
            name = f"faults.sensors.dropouts[{i}]"
            require(
                isinstance(w, tuple | list) and len(w) in (2, 3),
                name,
                w,
                "must be (t0 [s], duration [s]) or (t0, duration, channels)",
            )
            t0, dur = float(w[0]), float(w[1])
            require(math.isfinite(t0) and t0 >= 0, f"{name}.t0", w[0], "must be a finite time ≥ 0 s")
            require(math.isfinite(dur) and dur > 0, f"{name}.duration", w[1], "must be a finite duration > 0 s")
            t0s.append(t0)
            t1s.append(t0 + dur)
            masks.append(_channel_mask(w[2] if len(w) == 3 else CHANNELS, f"{name}.channels"))
        st = float(stuck_t0)
        require(st >= 0 and not math.isnan(st), "faults.sensors.stuck_t0", stuck_t0, "must be a time ≥ 0 s (or inf)")
        stuck = np.where(_channel_mask(stuck_channels, "faults.sensors.stuck_channels"), st, _INF)
        return SensorFaults(
            delay=host_array(int(delay), dtype=jnp.int32),
            rate_divider=host_array(int(rate_divider), dtype=jnp.int32),
            dropout_t0=host_array(np.asarray(t0s, dtype=float).reshape(-1)),
            dropout_t1=host_array(np.asarray(t1s, dtype=float).reshape(-1)),
            dropout_mask=host_array(np.asarray(masks, dtype=bool).reshape(-1, 4), dtype=bool),
            stuck_t0=host_array(stuck),
            buffer=int(buffer),
        )

    def init(self, x0: State) -> SensorState:
        """Sensor state at t = 0: the buffer and the held value are the true initial state."""
        buf = None
        if self.buffer > 0:
            buf = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (self.buffer + 1, *jnp.shape(a))), x0)
        return SensorState(buf=buf, held=x0)

    def apply(self, k: Array, t: Array, z: State, st: SensorState) -> tuple[State, SensorState]:
        """The measurement the controller gets in control period k (time t [s]) from the raw one ``z``."""
        buf, Omega = st.buf, z.Omega
        if self.buffer > 0:
            n = self.buffer + 1
            buf = jax.tree_util.tree_map(lambda b, a: b.at[k % n].set(a), buf, z)
            idx = (k - self.delay) % n
            z = jax.tree_util.tree_map(lambda b: jax.lax.dynamic_index_in_dim(b, idx, keepdims=False), buf)
        fresh = (k % self.rate_divider) == 0
        in_window = (t >= self.dropout_t0) & (t < self.dropout_t1)
        dropped = jnp.any(in_window[:, None] & self.dropout_mask, axis=0)
        hold = (~fresh) | dropped | (t >= self.stuck_t0)
        h = st.held
        out = State(
            p=jnp.where(hold[0], h.p, z.p),
            v=jnp.where(hold[1], h.v, z.v),
            R=jnp.where(hold[2], h.R, z.R),
            omega=jnp.where(hold[3], h.omega, z.omega),
            Omega=Omega,
        )
        return out, SensorState(buf=buf, held=out)


# --------------------------------------------------------------------------------------------------------------
# All faults of one plant
# --------------------------------------------------------------------------------------------------------------


@pytree_dataclass
class Faults:
    """The faults of one true plant. The static ``*_on`` flags say which groups the simulator evaluates at all."""

    rotors: RotorFaults
    payload: PayloadChange
    sensors: SensorFaults
    rotors_on: bool = merged(False, any)
    payload_on: bool = merged(False, any)
    sensors_on: bool = merged(False, any)

    @staticmethod
    def none() -> Faults:
        """No faults (and no cost: nothing is evaluated)."""
        return Faults(rotors=RotorFaults.none(), payload=PayloadChange.none(), sensors=SensorFaults.none())

    @staticmethod
    def make(
        rotors: RotorFaults | None = None,
        payload: PayloadChange | None = None,
        sensors: SensorFaults | None = None,
    ) -> Faults:
        """Faults with the given groups switched on (the others off)."""
        for name, value, cls in (
            ("rotors", rotors, RotorFaults),
            ("payload", payload, PayloadChange),
            ("sensors", sensors, SensorFaults),
        ):
            require(
                value is None or isinstance(value, cls),
                f"faults.{name}",
                type(value).__name__,
                f"must be a {cls.__name__} or None",
            )
        return Faults(
            rotors=RotorFaults.none() if rotors is None else rotors,
            payload=PayloadChange.none() if payload is None else payload,
            sensors=SensorFaults.none() if sensors is None else sensors,
            rotors_on=rotors is not None,
            payload_on=payload is not None,
            sensors_on=sensors is not None,
        )

    @property
    def any(self) -> bool:
        """Whether any group is simulated."""
        return self.rotors_on or self.payload_on or self.sensors_on
