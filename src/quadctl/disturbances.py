"""Unmodelled dynamics and disturbances acting on the true plant (controller-spec §2).

Everything here is off by default (:meth:`Disturbances.none`) and switched on by a scenario:

* first-order motor lag Ω̇ = (Ω_cmd − Ω)/τ_m (τ_m = 0: rotors follow the command instantly);
* centre-of-mass offset r_cm: thrust acts at −r_cm from the CoM and produces the torque −r_cm × F e3;
* quadratic drag against the air-relative velocity, d_v = ½ρ C_DA ⊙ |w − v| ⊙ (w − v), with moment
  r_cp × (Rᵀ d_v) about the CoM;
* wind w(t): a sum of discrete "1-cosine" gusts (MIL-F-8785C) plus turbulence, a per-axis sum of sines, active in a
  time window. The paper-mission turbulence is the deterministic three-sine model of the spec; a seeded Dryden
  turbulence is the same representation with amplitudes from the Dryden spectrum and random phases;
* body torque disturbance: constant bias plus one sine per axis;
* impacts: short 1-cosine pulses of body torque and/or inertial force;
* step wind: the wind jumps by a constant vector at given times (a fault case, :mod:`quadctl.faults`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import field
from typing import Any

import jax.numpy as jnp
import numpy as np
from jax import Array

from quadctl._jax import host_array, pytree_dataclass, ragged, small_sum
from quadctl.errors import require


def one_minus_cosine(t: Array, t0: Array, T: Array) -> Array:
    """Discrete gust shape ½(1 − cos(2π(t − t0)/T)) on [t0, t0 + T], 0 elsewhere; peak 1 at t0 + T/2."""
    active = (t >= t0) & (t <= t0 + T)
    return jnp.where(active, 0.5 * (1.0 - jnp.cos(2.0 * jnp.pi * (t - t0) / T)), 0.0)


@pytree_dataclass
class Gusts:
    """Discrete 1-cosine gusts: start t0 (G,) [s], length T (G,) [s], peak wind V_m (G, 3) [m/s]."""

    t0: Array = ragged()
    T: Array = ragged(1.0)
    V_m: Array = ragged()

    @staticmethod
    def none() -> Gusts:
        return Gusts(t0=jnp.zeros(0), T=jnp.ones(0), V_m=jnp.zeros((0, 3)))

    def __call__(self, t: Array) -> Array:
        shape = one_minus_cosine(t, self.t0, self.T)
        # a dot, not a sum: XLA's CPU backend would fuse the shapes into each wind component and evaluate every
        # gust's cosine three times; the dot makes it compute them once (≈ 3× cheaper under vmap)
        return shape @ self.V_m


@pytree_dataclass
class StepWind:
    """Step changes of the wind: from t0 (S,) [s] on, the wind V (S, 3) [m/s] is added (the steps sum)."""

    t0: Array = ragged()
    V: Array = ragged()

    @staticmethod
    def none() -> StepWind:
        return StepWind(t0=host_array(np.zeros(0)), V=host_array(np.zeros((0, 3))))

    @staticmethod
    def make(steps: Sequence[tuple[float, Any]]) -> StepWind:
        """Validated steps ``[(t0 [s], (V_x, V_y, V_z) [m/s]), ...]``."""
        t0s, vs = [], []
        for i, step in enumerate(steps):
            name = f"faults.step_wind[{i}]"
            require(isinstance(step, tuple | list) and len(step) == 2, name, step, "must be (t0 [s], velocity [m/s])")
            t0, v = float(step[0]), np.asarray(step[1], dtype=float)
            require(math.isfinite(t0) and t0 >= 0, f"{name}.t0", step[0], "must be a finite time ≥ 0 s")
            require(
                v.shape == (3,) and bool(np.all(np.isfinite(v))),
                f"{name}.velocity",
                step[1],
                "must be 3 finite numbers [m/s]",
            )
            t0s.append(t0)
            vs.append(v)
        return StepWind(t0=jnp.asarray(np.asarray(t0s, dtype=float)), V=jnp.asarray(np.asarray(vs).reshape(-1, 3)))

    def __call__(self, t: Array) -> Array:
        return jnp.sum(jnp.where(t >= self.t0, 1.0, 0.0)[:, None] * self.V, axis=0)


@pytree_dataclass
class Turbulence:
    """Per-axis sum of sines, Σ_k a_ik sin(2π f_ik t + φ_ik) [m/s], active for t_on ≤ t ≤ t_off."""

    a: Array = ragged(axis=1)  # (3, K) [m/s]
    f: Array = ragged(axis=1)  # (3, K) [Hz]
    phi: Array = ragged(axis=1)  # (3, K) [rad]
    t_on: Array
    t_off: Array

    @staticmethod
    def none() -> Turbulence:
        return Turbulence(
            a=jnp.zeros((3, 1)),
            f=jnp.zeros((3, 1)),
            phi=jnp.zeros((3, 1)),
            t_on=jnp.asarray(0.0),
            t_off=jnp.asarray(0.0),
        )

    @staticmethod
    def sines(
        a: list[float], f: list[float], phi: list[float], axis_phase: float, t_on: float, t_off: float
    ) -> Turbulence:
        """The same sines on every axis i, shifted by ``axis_phase · i`` (spec §2: 1.7 rad)."""
        a_, f_, p_ = (np.asarray(x, dtype=float).reshape(-1) for x in (a, f, phi))
        require(
            a_.size == f_.size == p_.size > 0,
            "disturbances.turbulence",
            (a_.size, f_.size, p_.size),
            "a, f and phi must have the same, non-zero length",
        )
        require(bool(np.all(np.isfinite(a_)) and np.all(a_ >= 0)), "disturbances.turbulence.a", a, "must be ≥ 0 m/s")
        require(bool(np.all(np.isfinite(f_)) and np.all(f_ > 0)), "disturbances.turbulence.f", f, "must be > 0 Hz")
        require(bool(np.all(np.isfinite(p_))), "disturbances.turbulence.phi", phi, "must be finite [rad]")
        require(math.isfinite(axis_phase), "disturbances.turbulence.axis_phase", axis_phase, "must be finite [rad]")
        phase = p_[None, :] + axis_phase * np.arange(3)[:, None]
        return Turbulence(
            a=host_array(np.tile(a_, (3, 1))),
            f=host_array(np.tile(f_, (3, 1))),
            phi=host_array(phase),
            t_on=host_array(float(t_on)),
            t_off=host_array(float(t_off)),
        )

    @staticmethod
    def dryden(
        seed: int,
        sigma: tuple[float, float, float],
        length: tuple[float, float, float],
        airspeed: float,
        t_on: float,
        t_off: float,
        n_modes: int = 32,
        f_min: float = 0.01,
        f_max: float = 5.0,
    ) -> Turbulence:
        """Seeded Dryden turbulence by spectral representation.

        Each axis is Σ_k √(2 Φ(ω_k) Δω_k) sin(ω_k t + φ_k) with φ_k uniform on [0, 2π) from ``seed``, ω_k log-spaced
        in [2π f_min, 2π f_max], and the Dryden longitudinal spectrum Φ(ω) = σ² (2L/πV) / (1 + (Lω/V)²), so the
        variance approaches σ² (the part of the spectrum inside the band).
        """
        name = "disturbances.turbulence"
        require(
            all(math.isfinite(s) and s >= 0 for s in sigma) and len(sigma) == 3,
            f"{name}.sigma",
            sigma,
            "must be 3 numbers ≥ 0 m/s",
        )
        require(
            all(math.isfinite(x) and x > 0 for x in length) and len(length) == 3,
            f"{name}.length",
            length,
            "must be 3 numbers > 0 m",
        )
        require(math.isfinite(airspeed) and airspeed > 0, f"{name}.airspeed", airspeed, "must be > 0 m/s")
        require(isinstance(n_modes, int) and n_modes >= 1, f"{name}.n_modes", n_modes, "must be an integer ≥ 1")
        require(
            0 < f_min < f_max and math.isfinite(f_max),
            f"{name}.f_min",
            (f_min, f_max),
            "must satisfy 0 < f_min < f_max < inf Hz",
        )
        rng = np.random.default_rng(seed)
        w = 2 * np.pi * np.geomspace(f_min, f_max, n_modes + 1)
        wc, dw = 0.5 * (w[1:] + w[:-1]), np.diff(w)
        a = np.empty((3, n_modes))
        for i in range(3):
            L, s = length[i], sigma[i]
            psd = s**2 * (2 * L / (np.pi * airspeed)) / (1 + (L * wc / airspeed) ** 2)
            a[i] = np.sqrt(2 * psd * dw)
        phi = rng.uniform(0, 2 * np.pi, size=(3, n_modes))
        return Turbulence(
            a=jnp.asarray(a),
            f=jnp.asarray(np.tile(wc / (2 * np.pi), (3, 1))),
            phi=jnp.asarray(phi),
            t_on=jnp.asarray(float(t_on)),
            t_off=jnp.asarray(float(t_off)),
        )

    def __call__(self, t: Array) -> Array:
        on = (t >= self.t_on) & (t <= self.t_off)
        w = small_sum(self.a * jnp.sin(2.0 * jnp.pi * self.f * t + self.phi), axis=1)
        return jnp.where(on, w, 0.0)


@pytree_dataclass
class Impacts:
    """Short 1-cosine pulses: start t0 (I,) [s], length T (I,) [s], peak body torque (I, 3) [N m] and peak
    inertial force (I, 3) [N]."""

    t0: Array = ragged()
    T: Array = ragged(1.0)
    torque: Array = ragged()
    force: Array = ragged()

    @staticmethod
    def none() -> Impacts:
        return Impacts(
            t0=host_array(np.zeros(0)),
            T=host_array(np.ones(0)),
            torque=host_array(np.zeros((0, 3))),
            force=host_array(np.zeros((0, 3))),
        )

    def __call__(self, t: Array) -> tuple[Array, Array]:
        shape = one_minus_cosine(t, self.t0, self.T)[:, None]
        return small_sum(shape * self.torque), small_sum(shape * self.force)


@pytree_dataclass
class TorqueDisturbance:
    """Body torque d(t) = bias + amp ⊙ sin(2π freq t + phase) [N m]."""

    bias: Array
    amp: Array
    freq: Array
    phase: Array

    @staticmethod
    def none() -> TorqueDisturbance:
        z = jnp.zeros(3)
        return TorqueDisturbance(bias=z, amp=z, freq=z, phase=z)

    def __call__(self, t: Array) -> Array:
        return self.bias + self.amp * jnp.sin(2.0 * jnp.pi * self.freq * t + self.phase)


@pytree_dataclass
class Forcing:
    """The disturbances that depend on time only, at one instant: wind velocity (inertial) [m/s], impact force
    (inertial) [N] and body torque [N m]. :func:`quadctl.sim.rk4_step` evaluates it once per distinct stage time
    (three times per step instead of four)."""

    wind: Array
    force: Array
    torque: Array


@pytree_dataclass
class Disturbances:
    """Everything the true plant has that the nominal model does not (all zero = off).

    Attributes
    ----------
    tau_m : motor time constant [s] (0: no lag)
    r_cm : CoM offset from the geometric centre, body axes [m]
    r_cp : centre of pressure relative to the CoM, body axes [m]
    C_DA : drag coefficient × area per inertial axis [m²]
    rho : air density [kg/m³]
    gusts, turbulence, step_wind : wind model [m/s]
    torque : body torque disturbance [N m]
    impacts : torque/force pulses
    """

    tau_m: Array
    r_cm: Array
    r_cp: Array
    C_DA: Array
    rho: Array
    gusts: Gusts
    turbulence: Turbulence
    torque: TorqueDisturbance
    impacts: Impacts
    step_wind: StepWind = field(default_factory=StepWind.none)

    @staticmethod
    def none() -> Disturbances:
        z = jnp.zeros(3)
        return Disturbances(
            tau_m=jnp.asarray(0.0),
            r_cm=z,
            r_cp=z,
            C_DA=z,
            rho=jnp.asarray(1.225),
            gusts=Gusts.none(),
            turbulence=Turbulence.none(),
            torque=TorqueDisturbance.none(),
            impacts=Impacts.none(),
        )

    def wind(self, t: Array) -> Array:
        """Wind velocity w(t) in the inertial frame [m/s]."""
        return self.gusts(t) + self.turbulence(t) + self.step_wind(t)

    def forcing(self, t: Array) -> Forcing:
        """The time-only part at t: wind, impact force and body torque (the same for every RK4 stage at t)."""
        tau_imp, f_imp = self.impacts(t)
        return Forcing(wind=self.wind(t), force=f_imp, torque=self.torque(t) + tau_imp)

    def wrench(self, fc: Forcing, v: Array, R: Array, F: Array) -> tuple[Array, Array]:
        """Inertial force d_v [N] and body torque d_ω [N m] for forcing ``fc``, velocity v, attitude R, thrust F."""
        v_rel = fc.wind - v
        d_drag = 0.5 * self.rho * self.C_DA * jnp.abs(v_rel) * v_rel
        e3 = jnp.array([0.0, 0.0, 1.0])
        tau_cm = jnp.cross(-self.r_cm, F * e3)
        tau_aero = jnp.cross(self.r_cp, R.T @ d_drag)
        return d_drag + fc.force, tau_cm + tau_aero + fc.torque

    def external(self, t: Array, v: Array, R: Array, F: Array) -> tuple[Array, Array]:
        """Inertial force d_v [N] and body torque d_ω [N m] at time t for velocity v, attitude R, thrust F."""
        return self.wrench(self.forcing(t), v, R, F)
