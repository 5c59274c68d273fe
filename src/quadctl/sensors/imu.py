"""Inertial measurement units: accelerometer (specific force, with the lever arm), gyroscope and magnetometer.

Ideal readings of IMU i, mounted with R_m,i (IMU → body) at lever arm r_i [m, body frame, from the centre of
rotation: the CoM of a flying vehicle, the gimbal's pivot on the testbed]::

    f   = Rᵀ(v̇ + g e3) + a_vib                         specific force at the origin [m/s²] (+g e3 at rest)
    a_i = R_m,iᵀ (f + ω̇ × r_i + ω × (ω × r_i))          accelerometer [m/s²]
    ω_i = R_m,iᵀ ω                                       gyroscope [rad/s]
    m_i = R_m,iᵀ Rᵀ m_w                                  magnetometer [µT], m_w the world field

v̇ and ω̇ are the mean accelerations over the last control period ((v_k − v_{k−1})/Δt_c), what a sensor whose
anti-aliasing filter averages over its sample interval reports; on the ground the clamp makes v̇ = 0, so the
accelerometer reads the contact force, not free fall. Each reading then goes through its :class:`Triad` errors.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np
from jax import Array

from quadctl import frames
from quadctl._jax import host_array, pytree_dataclass, static
from quadctl.errors import ConfigError, require
from quadctl.sensors.presets import PARTS, TriadSpec
from quadctl.sensors.triad import Triad, TriadState

__all__ = ["MAX_DELAY_PERIODS", "IMUArray", "IMUSpec", "IMUState", "magnetic_field", "make_imus"]

#: Longest group delay [control periods] a sensor may have (the history each IMU keeps).
MAX_DELAY_PERIODS = 50


def magnetic_field(strength: float = 50.0, inclination_deg: float = 60.0, declination_deg: float = 0.0) -> Array:
    """World magnetic field [µT]: horizontal part at ``declination_deg`` from the world x axis (counter-clockwise
    about z, as yaw), dipping ``inclination_deg`` below the horizon: B (cos I cos D, cos I sin D, −sin I)."""
    i, d = math.radians(inclination_deg), math.radians(declination_deg)
    return host_array(np.array([math.cos(i) * math.cos(d), math.cos(i) * math.sin(d), -math.sin(i)]) * strength)


@dataclass(frozen=True)
class IMUSpec:
    """One IMU as a scenario describes it (Python numbers, checked by :func:`make_imus`).

    ``part`` names a preset of :data:`quadctl.sensors.presets.PARTS`; the other fields are this unit's own errors
    and mounting (zero: a calibrated part mounted at the origin, axes along the body's).
    """

    part: str = "bmi088"
    magnetometer: bool | None = None  # None: if the part has one
    rotation_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)  # ZYX Euler (roll, pitch, yaw) of IMU → body
    lever_arm: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, body frame
    accel_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m/s²
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)  # rad/s
    accel_scale: tuple[float, float, float] = (0.0, 0.0, 0.0)  # scale-factor error (0.01 = +1 %)
    gyro_scale: tuple[float, float, float] = (0.0, 0.0, 0.0)
    accel_misalignment_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)  # small rotation of the sensor axes
    gyro_misalignment_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    hard_iron: tuple[float, float, float] = (0.0, 0.0, 0.0)  # µT
    soft_iron: tuple[tuple[float, float, float], ...] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    rate: float | None = None  # Hz, accelerometer and gyroscope (None: the part's)
    accel_density: float | None = None  # (m/s²)/√Hz (None: the part's)
    gyro_density: float | None = None  # (rad/s)/√Hz (None: the part's)


@pytree_dataclass
class IMUState:
    """Sample state of every IMU."""

    accel: TriadState
    gyro: TriadState
    mag: TriadState


@pytree_dataclass
class IMUArray:
    """n IMUs on one vehicle (leading axis n on every leaf)."""

    accel: Triad
    gyro: Triad
    mag: Triad
    has_mag: Array  # (n,) bool
    R_mount: Array  # (n, 3, 3) IMU → body
    r_mount: Array  # (n, 3) m lever arm in the body frame
    field: Array  # (3,) µT world magnetic field
    buffer: int = static(0)  # longest group delay [control periods]

    @property
    def n(self) -> int:
        return int(self.R_mount.shape[-3])

    def ideal(self, R: Array, omega: Array, f: Array, omega_dot: Array) -> tuple[Array, Array, Array]:
        """Error-free (accel, gyro, mag) of every IMU (n, 3) from the attitude R, body rate ω [rad/s], specific
        force at the origin f [m/s², body] and angular acceleration ω̇ [rad/s², body] (module docstring)."""
        r = self.r_mount
        a_body = f + jnp.cross(omega_dot, r) + jnp.cross(omega, jnp.cross(omega, r))
        to_imu = lambda v: jnp.einsum("nji,nj->ni", self.R_mount, v)  # noqa: E731  R_mᵀ v
        w = jnp.broadcast_to(omega, r.shape)
        m = jnp.broadcast_to(R.T @ self.field, r.shape)
        return to_imu(a_body), to_imu(w), to_imu(m)

    def init(self, R: Array, omega: Array, f: Array) -> IMUState:
        a, w, m = self.ideal(R, omega, f, jnp.zeros(3))
        L = self.buffer + 1
        return IMUState(accel=self.accel.init(a, L), gyro=self.gyro.init(w, L), mag=self.mag.init(m, L))

    def sample(
        self, st: IMUState, ideal: tuple[Array, Array, Array], k: Array, dt_c: float, n: Array
    ) -> tuple[tuple[Array, Array, Array], tuple[Array, Array], IMUState]:
        """((accel, gyro, mag) held outputs, (imu_valid, mag_valid), state); ``n`` (5, n_imu, 3) normal draws."""
        a, w, m = ideal
        accel, tick_a, sa = self.accel.sample(st.accel, a, k, dt_c, n[0], n[1])
        gyro, tick_g, sg = self.gyro.sample(st.gyro, w, k, dt_c, n[2], n[3])
        tick = tick_a | tick_g
        mag, tick_m, sm = self.mag.sample(st.mag, m, k, dt_c, n[4], jnp.zeros_like(n[4]))
        return (accel, gyro, mag), (tick, tick_m & self.has_mag), IMUState(accel=sa, gyro=sg, mag=sm)


def _vec(v: object, field: str, unit: str) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        a = np.full(0, np.nan)
    require(a.shape == (3,) and bool(np.all(np.isfinite(a))), field, v, f"must be 3 finite numbers [{unit}]")
    return a


def _triad_arrays(specs: list[TriadSpec], control_dt: float, field: str) -> dict[str, np.ndarray]:
    delays = []
    for i, s in enumerate(specs):
        require(s.rate > 0 and math.isfinite(s.rate), f"{field}[{i}].rate", s.rate, "must be a finite rate > 0 Hz")
        require(s.density >= 0 and math.isfinite(s.density), f"{field}[{i}].density", s.density, "must be ≥ 0")
        d = round(s.delay / control_dt)
        require(
            0 <= d <= MAX_DELAY_PERIODS,
            f"{field}[{i}].delay",
            s.delay,
            f"must be in [0, {MAX_DELAY_PERIODS}] control periods of {control_dt:g} s",
        )
        delays.append(d)
    return {
        "density": np.array([[s.density] * 3 for s in specs]),
        "bias_rw": np.array([[s.bias_rw] * 3 for s in specs]),
        "full_scale": np.array([s.full_scale for s in specs]),
        "lsb": np.array([s.lsb for s in specs]),
        "rate": np.array([s.rate for s in specs]),
        "delay": np.array(delays, dtype=np.int32),
    }


def _misaligned(scale: np.ndarray, mis_deg: np.ndarray) -> np.ndarray:
    """M = (I + diag(s)) R_misᵀ: the sensor's axes rotated by the small rotation vector ``mis_deg``."""
    return (np.eye(3) + np.diag(scale)) @ frames.matrix_from_rotvec(np.radians(mis_deg)).T


def _triad(arrs: dict[str, np.ndarray], bias: np.ndarray, M: np.ndarray) -> Triad:
    f = host_array
    return Triad(
        density=f(arrs["density"]),
        bias=f(bias),
        bias_rw=f(arrs["bias_rw"]),
        M=f(M),
        full_scale=f(arrs["full_scale"]),
        lsb=f(arrs["lsb"]),
        rate=f(arrs["rate"]),
        delay=jnp.asarray(arrs["delay"]),
    )


def make_imus(specs: Sequence[IMUSpec], control_dt: float, field: Array | None = None) -> IMUArray:
    """The :class:`IMUArray` of ``specs`` (at least one) for a loop of period ``control_dt`` [s]; ``field`` is the
    world magnetic field [µT] (default :func:`magnetic_field`). Raises :class:`ConfigError` naming
    ``sensors.imu[i].FIELD``."""
    require(len(specs) >= 1, "sensors.imu", list(specs), "must list at least one IMU")
    accel, gyro, mag, has_mag = [], [], [], []
    Rm, rm, biases, Ms = [], [], {"a": [], "g": [], "m": []}, {"a": [], "g": [], "m": []}
    for i, s in enumerate(specs):
        name = f"sensors.imu[{i}]"
        if s.part not in PARTS:
            raise ConfigError(f"{name}.part", s.part, f"unknown part; available: {', '.join(sorted(PARTS))}")
        part = PARTS[s.part]
        want_mag = part.mag is not None if s.magnetometer is None else bool(s.magnetometer)
        require(
            not want_mag or part.mag is not None,
            f"{name}.magnetometer",
            s.magnetometer,
            f"part {s.part!r} has no magnetometer",
        )
        a, g = part.accel, part.gyro
        rate = a.rate if s.rate is None else s.rate
        require(
            isinstance(rate, int | float) and rate > 0 and math.isfinite(rate), f"{name}.rate", s.rate, "must be > 0 Hz"
        )
        for key, val in (("accel_density", s.accel_density), ("gyro_density", s.gyro_density)):
            require(val is None or (val >= 0 and math.isfinite(val)), f"{name}.{key}", val, "must be a number ≥ 0")
        a_density = a.density if s.accel_density is None else s.accel_density
        accel.append(TriadSpec(a_density, a.bias_rw, a.full_scale, a.lsb, rate, a.delay))
        gyro.append(
            TriadSpec(
                g.density if s.gyro_density is None else s.gyro_density,
                g.bias_rw,
                g.full_scale,
                g.lsb,
                rate if s.rate is not None else g.rate,
                g.delay,
            )
        )
        mag.append(part.mag if part.mag is not None else PARTS["ideal"].mag)
        has_mag.append(want_mag)
        Rm.append(frames.matrix_from_euler_zyx(*np.radians(_vec(s.rotation_deg, f"{name}.rotation_deg", "deg"))))
        rm.append(_vec(s.lever_arm, f"{name}.lever_arm", "m"))
        biases["a"].append(_vec(s.accel_bias, f"{name}.accel_bias", "m/s²"))
        biases["g"].append(_vec(s.gyro_bias, f"{name}.gyro_bias", "rad/s"))
        biases["m"].append(_vec(s.hard_iron, f"{name}.hard_iron", "µT"))
        Ms["a"].append(
            _misaligned(
                _vec(s.accel_scale, f"{name}.accel_scale", ""),
                _vec(s.accel_misalignment_deg, f"{name}.accel_misalignment_deg", "deg"),
            )
        )
        Ms["g"].append(
            _misaligned(
                _vec(s.gyro_scale, f"{name}.gyro_scale", ""),
                _vec(s.gyro_misalignment_deg, f"{name}.gyro_misalignment_deg", "deg"),
            )
        )
        soft = np.asarray(s.soft_iron, dtype=float)
        require(
            soft.shape == (3, 3) and bool(np.all(np.isfinite(soft))) and abs(np.linalg.det(soft)) > 1e-9,
            f"{name}.soft_iron",
            s.soft_iron,
            "must be an invertible 3×3 matrix of finite numbers",
        )
        Ms["m"].append(soft)
    ta = _triad_arrays(accel, control_dt, "sensors.imu.accel")
    tg = _triad_arrays(gyro, control_dt, "sensors.imu.gyro")
    tm = _triad_arrays(mag, control_dt, "sensors.imu.mag")
    buffer = int(max(ta["delay"].max(), tg["delay"].max(), tm["delay"].max()))
    return IMUArray(
        accel=_triad(ta, np.array(biases["a"]), np.array(Ms["a"])),
        gyro=_triad(tg, np.array(biases["g"]), np.array(Ms["g"])),
        mag=_triad(tm, np.array(biases["m"]), np.array(Ms["m"])),
        has_mag=jnp.asarray(has_mag),
        R_mount=jnp.asarray(np.array(Rm)),
        r_mount=jnp.asarray(np.array(rm)),
        field=magnetic_field() if field is None else jnp.asarray(field, dtype=float),
        buffer=buffer,
    )
