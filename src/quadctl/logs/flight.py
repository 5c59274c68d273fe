"""What a flight log holds, whatever its format: the run's time series, what the true plant did (disturbances,
rotor wrench), and enough metadata to know what the run was.

:class:`Flight` is built once from a :class:`~quadctl.results.SimResult` and its
:class:`~quadctl.scenarios.Scenario`; the MCAP, bag and table writers only lay it out. Quantities the result
does not store are computed from the true plant at each sample (t_k, x_k), as :func:`quadctl.sim.dynamics` does
at the start of control period k:

* ``wind`` [m/s] (world), ``d_force`` d_v [N] (world) and ``d_torque`` d_ω [N m] (body): the disturbances of
  eqs (7) and (9) (:meth:`quadctl.disturbances.Disturbances.wrench`; payload changes and rotor faults applied);
* ``thrust`` F [N] and ``torque`` τ [N m] (body): what the true rotors produce at Ω_k (eqs 3–5);
* ``specific_force`` [m/s²] (body): R_kᵀ(v̇_k + g e3) = (F e3 + R_kᵀ d_v)/m, what an ideal accelerometer at the
  CoM reads (R_kᵀ g e3 where the CoM is held still: attitude-only runs, and on the ground while the thrust is
  below the weight, the simulator's contact rule);
* ``thrust_cmd`` [N] and ``torque_cmd`` [N m] (body): the controller's applied input u under the *nominal*
  model (:func:`quadctl.model.u_to_wrench`).

A log has two kinds of IMU channel. The *ideal* IMU (``/imu/ideal``; true attitude, true body rate and true
specific force at the CoM, in ``base_link``) is derived from the true state and is in every log. The *readings*
(``/imu_<i>/data``, ``/imu_<i>/mag``) are what the run's sensor suite reported and its estimator was given
(:class:`~quadctl.results.Readings`), each IMU in its own frame (:class:`ImuMount`): only in runs whose plant
has a sensor suite. ``meta["imu"]`` says which a log has (:func:`imu_channel`); ``meta["sensors"]`` holds the
white-noise state model as flown (whose state measurement is not an IMU reading and is not logged).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from importlib import resources
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import quadctl
from quadctl import model
from quadctl.model import State

__all__ = ["IDEAL_IMU", "Flight", "ImuMount", "imu_channel", "imu_mounts", "scenario_toml"]

#: What the ideal IMU channel (``/imu/ideal``) holds: derived from the true state.
IDEAL_IMU = "/imu/ideal: ideal IMU of the true state (true attitude, body rate and specific force at the CoM)"


def imu_channel(plant: Any, recorded: bool = True) -> str:
    """``meta["imu"]``: what the log's IMU channels are: :data:`IDEAL_IMU` always, and the sensor suite's readings
    per IMU where the plant (a :class:`quadctl.sim.Plant`) has one and the result ``recorded`` them; else what the
    estimator read instead."""
    if plant.suite is not None and not recorded:
        return f"{IDEAL_IMU}; no IMU readings: the run had a sensor suite but its result does not hold the readings"
    if plant.suite is not None:
        n = plant.suite.imus.n
        return (
            f"{IDEAL_IMU}; the readings the estimator was given: /imu_<i>/data and /imu_<i>/mag, i = 0..{n - 1} "
            "(sensor suite, each IMU in its frame imu_<i>)"
        )
    if plant.sensors.noisy:
        return (
            f"{IDEAL_IMU}; no IMU readings: the estimator read the white-noise state model (meta 'sensors'), "
            "which is not recorded"
        )
    return f"{IDEAL_IMU}; no IMU readings (no sensor model in this run)"


@dataclass(frozen=True, eq=False)
class ImuMount:
    """One IMU of the suite as a log shows it: its frame, mounting and the white noise of one sample.

    σ = N·√f_s (noise density N, sample rate f_s; :mod:`quadctl.sensors.triad`) per axis: the diagonal of the
    covariances of the IMU messages (biases, scale factors and quantisation not included).
    """

    frame: str  # frame_id of the IMU, imu_<i>
    part: str  # the scenario's part name ("" if unknown)
    R_mount: np.ndarray  # (3, 3) IMU → body (v_body = R_mount v_imu)
    r_mount: np.ndarray  # (3,) m, lever arm in the body frame
    sigma_accel: np.ndarray  # (3,) m/s²
    sigma_gyro: np.ndarray  # (3,) rad/s
    sigma_mag: np.ndarray  # (3,) µT
    has_mag: bool


def imu_mounts(sc: Any) -> tuple[ImuMount, ...]:
    """The :class:`ImuMount` of every IMU of a scenario's sensor suite (none without one)."""
    suite = sc.plant.suite
    if suite is None:
        return ()
    imus = suite.imus
    spec = sc.spec.sensors.imu
    parts = [e.part for e in spec] if len(spec) == imus.n else [""] * imus.n

    def sigma(tr: Any) -> np.ndarray:
        return np.asarray(tr.density) * np.sqrt(np.asarray(tr.rate))[:, None]

    sa, sg, sm = sigma(imus.accel), sigma(imus.gyro), sigma(imus.mag)
    return tuple(
        ImuMount(
            frame=f"imu_{i}",
            part=parts[i],
            R_mount=np.asarray(imus.R_mount[i], dtype=float),
            r_mount=np.asarray(imus.r_mount[i], dtype=float),
            sigma_accel=sa[i],
            sigma_gyro=sg[i],
            sigma_mag=sm[i],
            has_mag=bool(imus.has_mag[i]),
        )
        for i in range(imus.n)
    )


@dataclass(frozen=True, eq=False)
class Flight:
    """One run as every log format writes it (N samples; see the module docstring for the derived series)."""

    result: Any  # the quadctl.results.SimResult (not imported: results reads logs)
    meta: dict[str, Any]  # JSON-serialisable: SimResult.meta() plus what the log adds (see Flight.of)
    scenario_toml: str  # the scenario file as flown ("" if it was built in Python)
    wind: np.ndarray  # (N, 3) m/s, world
    d_force: np.ndarray  # (N, 3) N, world
    d_torque: np.ndarray  # (N, 3) N m, body
    thrust: np.ndarray  # (N,) N
    torque: np.ndarray  # (N, 3) N m, body
    specific_force: np.ndarray  # (N, 3) m/s², body
    thrust_cmd: np.ndarray  # (N,) N, nominal model
    torque_cmd: np.ndarray  # (N, 3) N m, body, nominal model
    internals: dict[str, np.ndarray] = field(default_factory=dict)  # result.internals, each (N, ...)
    imus: tuple[ImuMount, ...] = ()  # the IMUs of result.readings (none without readings)

    @staticmethod
    def of(
        result: Any,
        scenario: Any,
        *,
        label: str | None = None,
        overrides: dict[str, Any] | None = None,
    ) -> Flight:
        """The log content of ``result``, flown on ``scenario`` (a :class:`~quadctl.scenarios.Scenario`).

        ``label`` names the run where it differs from the controller (an experiment's entry key);
        ``overrides`` are the gain overrides it was flown with. Both go into :attr:`meta` with the scenario's
        validated contents (``scenario_spec``: what was flown, after ``--duration``/``--seed``), the control
        period, the quadctl version and what the IMU channel is.
        """
        sc = scenario
        readings = getattr(result, "readings", None)
        imus = imu_mounts(sc) if readings is not None else ()
        if readings is not None and len(imus) != readings.n_imu:
            raise ValueError(
                f"the result has readings of {readings.n_imu} IMU(s) but scenario {sc.name!r} has {len(imus)}: "
                "log it with the scenario it was flown on"
            )
        fix = sc.plant.suite.fix if readings is not None and readings.p_fix is not None else None
        if readings is not None and readings.p_fix is not None and fix is None:
            raise ValueError(f"the result has position-fix readings but scenario {sc.name!r} has no [sensors.fix]")
        derived = _plant_series(result, sc)
        meta = {
            **result.meta(),
            "quadctl_version": quadctl.__version__,
            "label": label or result.controller,
            "control_dt": float(sc.timing.control_dt),
            "overrides": _jsonable(overrides or {}),
            "scenario_spec": sc.spec.model_dump(mode="json"),
            "sensors": _fields(sc.plant.sensors),  # as flown (an experiment may swap the scenario's sensors)
            "imu": imu_channel(sc.plant, recorded=readings is not None),
            "readings": _readings_meta(imus, readings, fix),
            "frames": "world ENU (x east, y north, z up), body FLU, IMU i imu_<i>; REP-103, REP-145 (conventions.md)",
        }
        return Flight(
            result=result,
            meta=meta,
            scenario_toml=scenario_toml(sc),
            internals=result.internals,
            imus=imus,
            **derived,
        )

    @property
    def n(self) -> int:
        return self.result.n


def _readings_meta(imus: tuple[ImuMount, ...], readings: Any, fix: Any) -> dict[str, Any] | None:
    """``meta["readings"]``: which sensor readings the log holds (None: none), whatever the format."""
    if readings is None:
        return None
    return {
        "imus": [
            {
                "frame": m.frame,
                "part": m.part,
                "magnetometer": m.has_mag,
                "R_mount": m.R_mount.tolist(),
                "lever_arm_m": m.r_mount.tolist(),
            }
            for m in imus
        ],
        "fix": {"age_s": float(fix.age)} if fix is not None else None,
        "encoders": readings.encoders is not None,
    }


def scenario_toml(sc: Any) -> str:
    """The TOML text of a scenario: its file, or the shipped file of that name; "" if built in Python."""
    if sc.source is not None and sc.source.is_file():
        return sc.source.read_text(encoding="utf-8")
    shipped = resources.files("quadctl.scenarios").joinpath(f"{sc.name}.toml")
    return shipped.read_text(encoding="utf-8") if shipped.is_file() else ""


def _fields(obj: Any) -> dict[str, Any]:
    """The fields of a dataclass (e.g. the plant's sensor model) as JSON values."""
    return {f.name: _jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)} if obj is not None else {}


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    a = np.asarray(x)
    if a.dtype.kind in "biuf":
        return a.tolist()
    return json.loads(json.dumps(x, default=str))


def _sample_terms(t: Any, x: State, u: Any, plant: Any, nominal: Any) -> dict[str, Any]:
    """The derived quantities of one sample (see the module docstring); mirrors the head of sim.dynamics."""
    p, d, faults = plant.params, plant.dist, plant.faults
    if faults.payload_on:
        p, d = faults.payload.apply(t, p, d)
    F, tau = faults.rotors.wrench(t, x.Omega, p) if faults.rotors_on else model.body_wrench(x.Omega, p)
    fc = d.forcing(t)
    f_ext, tau_ext = d.wrench(fc, x.v, x.R, F)
    e3 = jnp.array([0.0, 0.0, 1.0])
    a = -p.g * e3 + (F * (x.R @ e3) + f_ext) / p.m  # v̇ of eq (7)
    on_ground = (x.p[2] <= 0.0) & (a[2] <= 0.0)  # the ground holds the vehicle (sim.physics_step's contact rule)
    a = jnp.where(on_ground | plant.attitude_only, 0.0 * a, a)
    sf = x.R.T @ (a + p.g * e3)
    F_cmd, tau_cmd = model.u_to_wrench(u, nominal)
    return {
        "wind": fc.wind,
        "d_force": f_ext,
        "d_torque": tau_ext,
        "thrust": F,
        "torque": tau,
        "specific_force": sf,
        "thrust_cmd": F_cmd,
        "torque_cmd": tau_cmd,
    }


_series = jax.jit(jax.vmap(_sample_terms, in_axes=(0, 0, 0, None, None)))


def _plant_series(r: Any, sc: Any) -> dict[str, np.ndarray]:
    """:func:`_sample_terms` of every sample of ``r`` under the scenario's true plant and nominal model."""
    if r.n == 0:
        return {
            k: np.zeros((0,) if k in ("thrust", "thrust_cmd") else (0, 3))
            for k in ("wind", "d_force", "d_torque", "thrust", "torque", "specific_force", "thrust_cmd", "torque_cmd")
        }
    x = State(p=r.p, v=r.v, R=r.R, omega=r.omega, Omega=r.Omega)
    out = _series(jnp.asarray(r.t), jax.tree_util.tree_map(jnp.asarray, x), jnp.asarray(r.u), sc.plant, sc.nominal)
    return {k: np.asarray(v, dtype=float) for k, v in out.items()}
