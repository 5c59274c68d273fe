"""Pieces shared by the attitude and position filters: gain validation (against the gain facts of
:mod:`quadctl.controllers.gains`), the IMU samples rotated to the body frame with their validity masks, the outputs
an attitude-only filter holds (p, v from the fix, Ω from the ESCs), and the finite-state guard.

Convention of every filter here: an IMU sample enters only when its ``*_valid`` flag is set *and* every number of it
(and of its mounting rotation) is finite; a flagged sample with a NaN/inf is *rejected* (skipped and counted). A
sample whose flag is False has simply not arrived (slower sensor, dropout) and is not counted.
"""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from quadctl import model
from quadctl._jax import all_finite_once, pytree_dataclass, small_sum
from quadctl.controllers.gains import GainRange, gain_facts
from quadctl.errors import ConfigError
from quadctl.estimation.base import Measurements

__all__ = [
    "DEFAULT_MAG_REF",
    "E3",
    "FixAccel",
    "Held",
    "ImuSamples",
    "body_samples",
    "closed",
    "gain_arrays",
    "guard_finite",
    "hold",
    "make_gains",
    "mean_over",
    "track_fix_accel",
    "unit",
]

E3 = np.array([0.0, 0.0, 1.0])  # a host constant: a module-level jnp array compiles a program at import

#: Default world magnetic field [µT] (world x east, y north, z up): 50 µT at 60° inclination, pointing north and
#: down (mid-latitude northern hemisphere): the ``mag_ref`` of a filter built outside a scenario. A scenario's
#: estimator takes the scenario's own field instead (:func:`quadctl.estimation.registry.make_estimator`).
DEFAULT_MAG_REF = (0.0, 50.0 * math.cos(math.radians(60.0)), -50.0 * math.sin(math.radians(60.0)))


def make_gains(cls: type, owner: str, overrides: dict[str, Any]) -> Any:
    """``cls(**gains)``: each gain from ``overrides`` or ``cls.default()``, every leaf a float array.

    The unit and allowed range of each gain are its field's facts (:func:`quadctl.controllers.gains.gain`, the
    same facts the controllers' gains declare). Raises :class:`ConfigError` naming ``{owner}.gains.{name}`` for an
    unknown name, a wrong shape (a scalar is broadcast to a vector gain), a non-finite value or one outside the
    allowed range (of each entry, or of the norm for a field declared with ``norm=True``).
    """
    facts = gain_facts(cls)
    unknown = sorted(set(overrides) - set(facts))
    if unknown:
        k = unknown[0]
        raise ConfigError(f"{owner}.gains.{k}", overrides[k], f"unknown gain; {owner} has: {', '.join(facts)}")
    default = cls.default()
    values = {}
    for name, f in facts.items():
        field_name = f"{owner}.gains.{name}"
        raw = overrides.get(name, getattr(default, name))
        shape = np.shape(getattr(default, name))
        try:
            if isinstance(raw, bool | str):
                raise TypeError
            a = np.asarray(raw, dtype=float)
        except (TypeError, ValueError):
            raise ConfigError(field_name, raw, "must be a number or a list of numbers") from None
        if a.shape != shape:
            if a.shape != ():
                raise ConfigError(field_name, raw, f"must have shape {shape} (or be a scalar)")
            a = np.full(shape, float(a))
        if not f.holds(a):
            raise ConfigError(field_name, raw, f"must be in {f.allowed} {f.unit}" + (" (norm)" if f.norm else ""))
        values[name] = jnp.asarray(a, dtype=float)
    return cls(**values)


def closed(lo: float, hi: float) -> GainRange:
    """The closed range [lo, hi] of an estimator gain."""
    return GainRange(lo, hi, low_open=False)


def gain_arrays(**values: float | tuple[float, ...]) -> dict[str, Array]:
    """The keyword arguments of a gains class from Python numbers (each a float array)."""
    return {k: jnp.asarray(v, dtype=float) for k, v in values.items()}


def unit(v: Array) -> tuple[Array, Array]:
    """(v/‖v‖, ‖v‖) over the last axis, finite (and with a finite gradient) at v = 0, where it gives (0, 0)."""
    n2 = small_sum(v * v, axis=-1)
    pos = n2 > 1e-300
    n = jnp.sqrt(jnp.where(pos, n2, 1.0))
    return jnp.where(pos[..., None], v / n[..., None], 0.0), jnp.where(pos, n, 0.0)


def _row_finite(x: Array) -> Array:
    """Per leading index: every entry of the row finite (``x · 0`` is NaN exactly for NaN/inf)."""
    z = (x * 0.0).reshape(x.shape[0], -1)
    return jnp.isfinite(small_sum(z, axis=-1))


@pytree_dataclass
class ImuSamples:
    """One period's IMU samples in the body frame (``v_body = R_mount v_imu``); entries not ``ok`` are zeros."""

    accel: Array  # (n_imu, 3) m/s²  specific force, body frame
    gyro: Array  # (n_imu, 3) rad/s  body rate, body frame
    mag: Array  # (n_imu, 3) µT  magnetic field, body frame
    imu_ok: Array  # (n_imu,) bool  new, finite accelerometer + gyro sample
    mag_ok: Array  # (n_imu,) bool  new, finite, non-zero magnetometer sample
    rejected: Array  # () int  samples flagged new but non-finite (IMU and magnetometer counted separately)


def body_samples(meas: Measurements) -> ImuSamples:
    """The IMU samples rotated to the body frame, with validity masks and the count of rejected samples."""
    Rm = meas.R_mount
    mount_ok = _row_finite(Rm)
    finite_imu = mount_ok & _row_finite(meas.accel) & _row_finite(meas.gyro)
    finite_mag = mount_ok & _row_finite(meas.mag)
    imu_new = jnp.asarray(meas.imu_valid, bool)
    mag_new = jnp.asarray(meas.mag_valid, bool)
    Rm = jnp.where(mount_ok[:, None, None], Rm, jnp.eye(3))
    rot = lambda v, ok: jnp.where(ok[:, None], (Rm @ jnp.where(ok[:, None], v, 0.0)[..., None])[..., 0], 0.0)  # noqa: E731
    imu_ok = imu_new & finite_imu
    mag_b = rot(meas.mag, mag_new & finite_mag)
    mag_ok = mag_new & finite_mag & (unit(mag_b)[1] > 0.0)
    rejected = jnp.sum(imu_new & ~finite_imu) + jnp.sum(mag_new & ~finite_mag)
    return ImuSamples(
        accel=rot(meas.accel, imu_ok),
        gyro=rot(meas.gyro, imu_ok),
        mag=mag_b,
        imu_ok=imu_ok,
        mag_ok=mag_ok,
        rejected=rejected,
    )


def mean_over(x: Array, ok: Array) -> tuple[Array, Array]:
    """(mean of the rows of x where ``ok``, number of such rows); the mean is 0 when there are none."""
    w = ok.astype(x.dtype)
    n = small_sum(w)
    return small_sum(w[:, None] * x) / jnp.maximum(n, 1.0), n


@pytree_dataclass
class Held:
    """What an estimator reports beside its own estimate, held from the last good sample."""

    p: Array  # (3,) m  last finite position fix (attitude-only filters report it as p)
    v: Array  # (3,) m/s  last finite velocity fix
    gyro: Array  # (3,) rad/s  last fused gyro sample (body frame, bias not removed), used when no IMU sample arrives
    Omega: Array  # (n_rotors,) rad/s  last finite rotor-speed telemetry

    @staticmethod
    def start(x0: model.State) -> Held:
        return Held(
            p=jnp.asarray(x0.p, float),
            v=jnp.asarray(x0.v, float),
            gyro=jnp.asarray(x0.omega, float) * 0.0,
            Omega=jnp.asarray(x0.Omega, float),
        )


def hold(held: Held, meas: Measurements, imu: ImuSamples) -> tuple[Held, Array, Array]:
    """(new held values, fused body gyro ω̄ of this period [rad/s], number of rejected non-finite fix/Ω samples).

    ω̄ is the mean of the valid IMUs' gyros (each rotated to the body), or the held one when none arrived.
    """
    gyro, n = mean_over(imu.gyro, imu.imu_ok)
    gyro = jnp.where(n > 0, gyro, held.gyro)
    fix_new = jnp.asarray(meas.fix_valid, bool)
    p_ok = fix_new & jnp.all(jnp.isfinite(meas.p_fix))
    v_ok = fix_new & jnp.all(jnp.isfinite(meas.v_fix))
    W_ok = jnp.all(jnp.isfinite(meas.Omega))
    rejected = (fix_new & ~p_ok).astype(int) + (fix_new & ~v_ok).astype(int) + (~W_ok).astype(int)
    new = Held(
        p=jnp.where(p_ok, meas.p_fix, held.p),
        v=jnp.where(v_ok, meas.v_fix, held.v),
        gyro=gyro,
        Omega=jnp.where(W_ok, meas.Omega, held.Omega),
    )
    return new, gyro, rejected


@pytree_dataclass
class FixAccel:
    """The world acceleration â [m/s²] seen by the velocity fix: the difference of successive fixes, low-passed."""

    a: Array  # (3,) m/s²  â, world frame (0 until two fixes have arrived)
    v_last: Array  # (3,) m/s  the last finite velocity fix
    t_since: Array  # () s  time since that fix
    seen: Array  # () bool  a fix has arrived

    @staticmethod
    def start() -> FixAccel:
        return FixAccel(a=jnp.zeros(3), v_last=jnp.zeros(3), t_since=jnp.zeros(()), seen=jnp.zeros((), bool))


def track_fix_accel(s: FixAccel, v_fix: Array, v_ok: Array, dt: float, tau: Array) -> FixAccel:
    """One period of :class:`FixAccel`: on a new finite fix v_k after Δt since the last one v_{k−1},
    â ← â + α ((v_k − v_{k−1})/Δt − â) with α = Δt/(τ + Δt) (a first-order low-pass of time constant τ, which
    also averages the fix's white velocity noise: σ_â ≈ √2 σ_v/Δt · √(α/(2 − α))); â = 0 with τ = 0 or no fix."""
    t = s.t_since + dt
    raw = (v_fix - s.v_last) / t
    alpha = t / (tau + t)
    step = v_ok & s.seen & (tau > 0.0)
    a = jnp.where(step, s.a + alpha * (raw - s.a), s.a)
    return FixAccel(
        a=a,
        v_last=jnp.where(v_ok, v_fix, s.v_last),
        t_since=jnp.where(v_ok, 0.0, t),
        seen=s.seen | v_ok,
    )


def guard_finite(new: Any, old: Any) -> tuple[Any, Array]:
    """``new`` if every leaf is finite, else ``old`` (the update is dropped), and whether it was dropped."""
    ok = all_finite_once(new)
    return jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), new, old), ~ok
