"""The result of one simulation run: typed NumPy time series, per-phase metrics, and one file format.

:meth:`SimResult.from_run` turns what :func:`quadctl.sim.run` returns (final carry and records) into a frozen
:class:`SimResult`; :meth:`SimResult.metrics` computes the per-phase error metrics; :meth:`SimResult.save` and
:func:`load` write and read the file format below; :func:`summary_table` formats results for the terminal.

Sample k is the state at t_k = k·control_dt with the reference and command of that control period; it
stands for the interval [t_k, t_{k+1}) (zero-order hold), with t_N = ``t_end``.

File format (NPZ, ``numpy.savez_compressed``, no pickles; N samples, or every k-th with ``save(every=k)``)
--------------------------------------------------------
================  ============  =====================================================================
key               shape         meaning [unit]
================  ============  =====================================================================
``t``             (N,)          sample time [s]
``p``, ``v``      (N, 3)        true position [m] and velocity [m/s], inertial frame (z up)
``R``             (N, 3, 3)     true attitude, body → inertial
``omega``         (N, 3)        true body rate [rad/s]
``Omega``         (N, 4)        true rotor speeds [rad/s]
``p_d``           (N, 3)        reference position [m]
``v_d``, ``a_d``  (N, 3)        reference velocity [m/s] and acceleration [m/s²]
``psi_d``         (N,)          reference heading [rad]
``R_ref``         (N, 3, 3)     reference attitude (the raw command of attitude-only tests)
``R_c``           (N, 3, 3)     attitude the controller commanded
``omega_cmd``     (N, 4)        rotor speed commands after the mixer [rad/s]
``u``             (N, 4)        applied input u = M_u Ω² [rad²/s²] (eq 15, corrected)
``euler``         (N, 3)        ZYX Euler angles (roll, pitch, yaw) of ``R`` [deg]
``euler_c``       (N, 3)        ZYX Euler angles of ``R_c`` [deg]
``internals/K``   (N, ...)      controller internal ``K`` (one key per internal; nested dicts joined by ``/``)
``readings/K``    (N, ...)      sensor reading ``K`` of :class:`Readings` (runs with a sensor suite only; in a
                                decimated file a ``*_valid`` flag says a new sample came since the last kept one)
``meta``          () str        JSON: ``format`` (= :data:`FORMAT`), ``quadctl_version``, ``scenario``,
                                ``controller``, ``seed``, ``status`` (ExitStatus name), ``t_end`` [s],
                                ``message``, ``phases`` ([[name, t0, t1], ...] [s]), ``attitude_only``,
                                ``every`` (only in a decimated file: every k-th sample kept)
================  ============  =====================================================================

Files are written atomically: to a temporary file in the target directory, flushed and fsync-ed, then renamed
over the target with :func:`os.replace`, so a reader never sees a partial file. A write that fails removes its
temporary file. A process killed mid-write (SIGKILL, power loss) cannot: the target is untouched (absent, or the
previous complete file) but ``.NAME.PID.XXXXXXXX.tmp`` remains, and the next save to the same path removes such
files of writers that are no longer running (judged by process id on this machine, POSIX; elsewhere they stay
until removed by hand).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import jax
import numpy as np

import quadctl
from quadctl.angles import euler_deg, geodesic_deg, wrap_deg
from quadctl.errors import ConfigError, require
from quadctl.io import write_atomic
from quadctl.sim import Carry, ExitStatus

__all__ = ["ARRAY_FIELDS", "FORMAT", "READING_FIELDS", "TOTAL", "Readings", "SimResult", "load", "summary_table"]

#: Name of the whole-run row of :meth:`SimResult.metrics`.
TOTAL = "total"
#: Value of ``meta["format"]`` in files written by :meth:`SimResult.save`.
FORMAT = "quadctl.SimResult/1"
#: The time-series fields of :class:`SimResult`, in file order.
ARRAY_FIELDS = (
    "t",
    "p",
    "v",
    "R",
    "omega",
    "Omega",
    "p_d",
    "v_d",
    "a_d",
    "psi_d",
    "R_ref",
    "R_c",
    "omega_cmd",
    "u",
    "euler",
    "euler_c",
)
#: The series of :class:`Readings`, in file order (``readings/KEY``; the optional ones only where recorded).
READING_FIELDS = ("accel", "gyro", "mag", "imu_valid", "mag_valid", "p_fix", "v_fix", "fix_valid", "encoders")
_AXES = ("x", "y", "z")
_EULER_AXES = ("roll", "pitch", "yaw")


@dataclass(frozen=True, eq=False)
class Readings:
    """What the sensor suite reported in each control period: the IMU and fix readings the estimator was given
    (:func:`quadctl.sim.measurement_record`) and the gimbal encoders (recorded as the truth, never given to it).

    Sample k is what the estimator read in control period k (at t_k). A sensor slower than the loop holds its last
    sample in between; the ``*_valid`` flags mark the periods with a new one. The fix and the encoders are None
    where the suite has none. ``mag`` of an IMU without a magnetometer is NaN (its ``mag_valid`` is never True:
    the loop hands the estimator a placeholder it must not read).
    """

    accel: np.ndarray  # (N, n_imu, 3) m/s², specific force in each IMU's frame (≈ +g e3 at rest)
    gyro: np.ndarray  # (N, n_imu, 3) rad/s, body rate in each IMU's frame
    mag: np.ndarray  # (N, n_imu, 3) µT, magnetic field in each IMU's frame (NaN: no magnetometer)
    imu_valid: np.ndarray  # (N, n_imu) bool, a new accelerometer/gyroscope sample
    mag_valid: np.ndarray  # (N, n_imu) bool, a new magnetometer sample
    p_fix: np.ndarray | None = None  # (N, 3) m, position fix, world
    v_fix: np.ndarray | None = None  # (N, 3) m/s, velocity fix, world
    fix_valid: np.ndarray | None = None  # (N,) bool, a new fix arrived
    encoders: np.ndarray | None = None  # (N, 3) deg, joint angles (roll, pitch, yaw), held between samples

    @property
    def n_imu(self) -> int:
        return int(self.accel.shape[1])

    @property
    def has_mag(self) -> np.ndarray:
        """(n_imu,) bool: which IMUs have a magnetometer."""
        return ~np.all(np.isnan(self.mag), axis=(0, 2)) if self.mag.shape[0] else np.zeros(self.n_imu, dtype=bool)

    def arrays(self, every: int = 1) -> dict[str, np.ndarray]:
        """The recorded series by name (:data:`READING_FIELDS` order, the absent ones left out); with ``every`` > 1
        every ``every``-th sample, a ``*_valid`` flag then saying whether a new sample came since the last kept
        one (so the held values still follow from the flags)."""
        out = {}
        for k in READING_FIELDS:
            a = getattr(self, k)
            if a is None:
                continue
            if k.endswith("_valid") and every > 1:
                c = np.cumsum(a, axis=0)[::every]
                out[k] = np.diff(c, axis=0, prepend=np.zeros_like(c[:1])) > 0
            else:
                out[k] = a[::every]
        return out

    @staticmethod
    def of_record(rec: dict[str, Any], encoders: Any = None) -> Readings:
        """From a run's ``record["meas"]`` (and ``record["encoders"]``) as NumPy arrays with a time axis."""
        a = {k: np.asarray(v) for k, v in rec.items()}
        mag = np.asarray(a.pop("mag"), dtype=float)
        mag = np.where(a["mag_valid"].any(axis=0)[None, :, None], mag, np.nan)
        return Readings(mag=mag, encoders=None if encoders is None else np.asarray(encoders), **a)

    def __eq__(self, other: object) -> bool:
        """Exact equality of every series (NaNs equal)."""
        if not isinstance(other, Readings):
            return NotImplemented
        a, b = self.arrays(), other.arrays()
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True, eq=False)
class SimResult:
    """One run, as NumPy arrays with a leading time axis (N samples; see the module docstring for units).

    ``status`` is how the run ended (``COMPLETED`` if it reached the end), ``t_end`` [s] the time it ended and
    ``message`` says when and why, e.g. ``"stopped at t = 12.345 s: crashed (...)"``. ``phases`` are
    (name, t0 [s], t1 [s]) for :meth:`metrics`. ``attitude_only`` marks gimbal runs (p and v frozen).
    ``readings``: what the sensor suite reported (None: the plant had no suite).
    """

    scenario: str
    controller: str
    seed: int
    status: ExitStatus
    t_end: float
    message: str
    phases: tuple[tuple[str, float, float], ...]
    attitude_only: bool
    t: np.ndarray  # (N,) s
    p: np.ndarray  # (N, 3) m
    v: np.ndarray  # (N, 3) m/s
    R: np.ndarray  # (N, 3, 3)
    omega: np.ndarray  # (N, 3) rad/s
    Omega: np.ndarray  # (N, 4) rad/s
    p_d: np.ndarray  # (N, 3) m
    v_d: np.ndarray  # (N, 3) m/s
    a_d: np.ndarray  # (N, 3) m/s²
    psi_d: np.ndarray  # (N,) rad
    R_ref: np.ndarray  # (N, 3, 3)
    R_c: np.ndarray  # (N, 3, 3)
    omega_cmd: np.ndarray  # (N, 4) rad/s
    u: np.ndarray  # (N, 4) rad²/s²
    euler: np.ndarray  # (N, 3) deg
    euler_c: np.ndarray  # (N, 3) deg
    internals: dict[str, np.ndarray]  # each (N, ...)
    readings: Readings | None = None
    # (N, 3) deg  ZYX Euler angles of the estimate x̂.R the controller read (None: not kept, e.g. read from a file)
    euler_hat: np.ndarray | None = None

    # --------------------------------------------------------------------------------------------------------
    # construction
    # --------------------------------------------------------------------------------------------------------

    @staticmethod
    def from_run(
        carry: Carry,
        records: dict[str, Any],
        *,
        scenario: str,
        controller: str,
        seed: int,
        phases: tuple[tuple[str, float, float], ...] | list[tuple[str, float, float]],
        control_dt: float,
    ) -> SimResult:
        """Build a result from ``sim.run(...)``'s ``(carry, records)`` of a single (unbatched) run.

        ``control_dt`` [s] is the control period (``timing.control_dt``); it sets ``t_end`` of a completed
        run.
        """
        rec = jax.tree_util.tree_map(np.asarray, records)
        x, ref, cmd = rec["x"], rec["ref"], rec["cmd"]
        t = np.asarray(rec["t"], dtype=float)
        status = ExitStatus(int(carry.status))
        if status == ExitStatus.RUNNING:
            status = ExitStatus.COMPLETED
        if status == ExitStatus.COMPLETED:
            t_end = float(t[-1] + control_dt) if t.size else 0.0
            message = f"completed at t = {t_end:.3f} s"
        else:
            t_end = float(carry.t_event)
            message = f"stopped at t = {t_end:.3f} s: {status.describe()}"
        return SimResult(
            scenario=scenario,
            controller=controller,
            seed=int(seed),
            status=status,
            t_end=t_end,
            message=message,
            phases=tuple((str(n), float(a), float(b)) for n, a, b in phases),
            attitude_only=bool(getattr(ref, "attitude_only", False)),
            t=t,
            p=x.p,
            v=x.v,
            R=x.R,
            omega=x.omega,
            Omega=x.Omega,
            p_d=ref.p,
            v_d=ref.v,
            a_d=ref.a,
            psi_d=ref.psi,
            R_ref=ref.R,
            R_c=cmd.R_c,
            omega_cmd=cmd.omega_cmd,
            u=cmd.u,
            euler=euler_deg(x.R),
            euler_c=euler_deg(cmd.R_c),
            internals=flatten_tree(cmd.internals),
            readings=Readings.of_record(rec["meas"], rec.get("encoders")) if "meas" in rec else None,
            euler_hat=euler_deg(rec["x_hat"].R) if "x_hat" in rec else None,
        )

    # --------------------------------------------------------------------------------------------------------
    # metrics
    # --------------------------------------------------------------------------------------------------------

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.shape[0])

    def weights(self) -> np.ndarray:
        """Length [s] of the interval each sample stands for: t_{k+1} − t_k, with t_N = ``t_end``."""
        return np.diff(np.append(self.t, max(self.t_end, float(self.t[-1]) if self.n else 0.0)))

    def metrics(self) -> dict[str, dict[str, float]]:
        """Error metrics per phase, and over the whole run under :data:`TOTAL` (every run has that row).

        Keys of each phase's dict (NaN where the phase has no samples, e.g. after a crash):

        * ``T``: time covered by samples in the phase [s];
        * ``pos.{x,y,z,norm}.{rms,max,iae}``: position error e_p = p − p_d per axis and its norm: RMS [m],
          max |·| [m], IAE = ∫|·| dt [m s] (left out for attitude-only runs, where p is frozen);
        * ``att_c.{rms,max,iae}``: geodesic angle between R and the controller's R_c [deg, deg, deg s];
        * ``att_ref.{rms,max,iae}``: geodesic angle between R and the reference R_ref [deg, deg, deg s]
          (the primary Table-4 metric IAE_geo, spec §5.2);
        * ``eul_c.{roll,pitch,yaw,sum}.iae`` and ``eul_ref.{...}.iae``: ∫|wrap(Θ_c,i − Θ_i)| dt of ZYX Euler
          angles [deg s], against R_c and R_ref (``sum`` over the axes is IAE_eul of spec §5.2).
        """
        w = self.weights()
        e_p = self.p - self.p_d
        series: dict[str, np.ndarray] = {}
        if not self.attitude_only:
            for i, ax in enumerate(_AXES):
                series[f"pos.{ax}"] = e_p[:, i]
            series["pos.norm"] = np.linalg.norm(e_p, axis=1)
        series["att_c"] = geodesic_deg(self.R_c, self.R)
        series["att_ref"] = geodesic_deg(self.R_ref, self.R)
        euler_ref = euler_deg(self.R_ref)
        for name, target in (("eul_c", self.euler_c), ("eul_ref", euler_ref)):
            err = np.abs(wrap_deg(target - self.euler))
            for i, ax in enumerate(_EULER_AXES):
                series[f"{name}.{ax}"] = err[:, i]
            series[f"{name}.sum"] = err.sum(axis=1)
        phases = list(self.phases)
        if all(name != TOTAL for name, _, _ in phases):
            phases.append((TOTAL, 0.0, max(self.t_end, phases[-1][2] if phases else 0.0)))
        return {name: _phase_metrics(self.t, w, series, t0, t1) for name, t0, t1 in phases}

    # --------------------------------------------------------------------------------------------------------
    # file format
    # --------------------------------------------------------------------------------------------------------

    def meta(self) -> dict[str, Any]:
        """The JSON-serialisable metadata stored under ``meta``."""
        return {
            "format": FORMAT,
            "quadctl_version": quadctl.__version__,
            "scenario": self.scenario,
            "controller": self.controller,
            "seed": self.seed,
            "status": self.status.name,
            "t_end": self.t_end,
            "message": self.message,
            "phases": [list(p) for p in self.phases],
            "attitude_only": self.attitude_only,
        }

    def save(self, path: str | os.PathLike[str], every: int = 1, internals: bool | Sequence[str] = True) -> Path:
        """Write the NPZ file of the module docstring atomically (zip-compressed); returns the path written.

        ``every``: keep every ``every``-th sample (1: all; the last sample is the last kept one, and ``meta``
        records ``every``). ``internals``: all controller internals (True), none (False) or those named.
        """
        path = Path(path)
        require(isinstance(every, int) and every >= 1, "every", every, "must be an integer ≥ 1")
        keep = self.internals.keys() if internals is True else () if internals is False else list(internals)
        unknown = [k for k in keep if k not in self.internals]
        require(not unknown, "internals", unknown, f"must be among {', '.join(self.internals) or 'none'}")
        arrays = {k: np.asarray(getattr(self, k))[::every] for k in ARRAY_FIELDS}
        arrays.update({f"internals/{k}": np.asarray(self.internals[k])[::every] for k in keep})
        if self.readings is not None:
            arrays.update({f"readings/{k}": a for k, a in self.readings.arrays(every).items()})
        meta = self.meta() | ({"every": every} if every > 1 else {})
        arrays["meta"] = np.asarray(json.dumps(meta, ensure_ascii=False))
        return write_atomic(path, lambda fh: np.savez_compressed(fh, **arrays))

    def __eq__(self, other: object) -> bool:
        """Exact equality of metadata and every array (NaNs equal)."""
        if not isinstance(other, SimResult):
            return NotImplemented
        scalars = [f.name for f in fields(self) if f.name not in (*ARRAY_FIELDS, "internals", "readings", "euler_hat")]
        return (
            all(getattr(self, k) == getattr(other, k) for k in scalars)
            and all(_same(getattr(self, k), getattr(other, k)) for k in ARRAY_FIELDS)
            and self.internals.keys() == other.internals.keys()
            and all(_same(self.internals[k], other.internals[k]) for k in self.internals)
            and (self.readings is None) == (other.readings is None)
            and (self.readings is None or self.readings == other.readings)
        )

    __hash__ = None  # type: ignore[assignment]


def load(path: str | os.PathLike[str]) -> SimResult:
    """Read a file written by :meth:`SimResult.save`, or a flight log (``.mcap``, ``.bag``, ``.parquet``, ``.csv``:
    :func:`quadctl.logs.read`); raises :class:`ConfigError` if it is neither."""
    from quadctl import logs

    path = Path(path)
    if path.suffix.lower() in logs.FORMATS:
        return _from_parts(*logs.read(path))
    if not path.is_file():
        raise ConfigError("result file", str(path), "file not found")
    with np.load(path, allow_pickle=False) as z:
        if "meta" not in z.files:
            raise ConfigError("result file", str(path), f"is not a quadctl result (no 'meta'; expected {FORMAT})")
        meta = json.loads(str(z["meta"]))
        if meta.get("format") != FORMAT:
            raise ConfigError("result file", str(path), f"has format {meta.get('format')!r}, expected {FORMAT!r}")
        arrays = {k: z[k] for k in ARRAY_FIELDS}
        internals = {k.removeprefix("internals/"): z[k] for k in z.files if k.startswith("internals/")}
        readings = {k.removeprefix("readings/"): z[k] for k in z.files if k.startswith("readings/")}
    return _from_parts(meta, arrays, internals, readings)


def _from_parts(
    meta: dict[str, Any],
    arrays: dict[str, np.ndarray],
    internals: dict[str, np.ndarray],
    readings: dict[str, np.ndarray] | None = None,
) -> SimResult:
    """A result from its metadata (the keys of :meth:`SimResult.meta`), time series, internals and sensor
    readings (:data:`READING_FIELDS`; none or empty: the run had no sensor suite)."""
    return SimResult(
        scenario=meta["scenario"],
        controller=meta["controller"],
        seed=int(meta["seed"]),
        status=ExitStatus[meta["status"]],
        t_end=float(meta["t_end"]),
        message=meta["message"],
        phases=tuple((str(n), float(a), float(b)) for n, a, b in meta["phases"]),
        attitude_only=bool(meta["attitude_only"]),
        internals=internals,
        readings=Readings(**readings) if readings else None,
        **arrays,
    )


def summary_table(results: list[SimResult] | tuple[SimResult, ...]) -> str:
    """Plain-text table: one row per phase and controller with the time covered [s], RMS and max position
    error [m], and max and IAE of the attitude error [deg, deg s].

    The attitude error is the geodesic angle to the controller's R_c for position runs and to the reference
    R_ref (the raw command) for attitude-only runs.
    """
    head = ("phase", "controller", "T [s]", "e_p RMS [m]", "e_p max [m]", "e_R max [deg]", "IAE_R [deg s]")
    rows: list[tuple[str, ...]] = []
    per_result = [(r, r.metrics()) for r in results]
    phase_names: list[str] = []
    for _, m in per_result:
        phase_names += [p for p in m if p not in phase_names]
    for phase in phase_names:
        for r, m in per_result:
            if phase not in m:
                continue
            q = m[phase]
            att = "att_ref" if r.attitude_only else "att_c"
            pos = ("-", "-") if r.attitude_only else (_fmt(q["pos.norm.rms"], 3), _fmt(q["pos.norm.max"], 3))
            rows.append(
                (
                    phase,
                    r.controller,
                    _fmt(q["T"], 2),
                    *pos,
                    _fmt(q[f"{att}.max"], 2),
                    _fmt(q[f"{att}.iae"], 1),
                )
            )
    widths = [max(len(h), *(len(row[i]) for row in rows)) if rows else len(h) for i, h in enumerate(head)]
    lines = ["  ".join(h.ljust(w) if i < 2 else h.rjust(w) for i, (h, w) in enumerate(zip(head, widths, strict=True)))]
    lines.append("  ".join("-" * w for w in widths))
    lines += [
        "  ".join(c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(row, widths, strict=True)))
        for row in rows
    ]
    kinds = {r.attitude_only for r in results}
    lines.append(
        "e_R: geodesic attitude error to "
        + " / ".join(["the reference R_ref" if k else "the commanded R_c" for k in sorted(kinds)])
    )
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------------------------
# helpers
# ------------------------------------------------------------------------------------------------------------


def _fmt(x: float, digits: int) -> str:
    return "-" if not np.isfinite(x) else f"{x:.{digits}f}"


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    return bool(np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"))


def flatten_tree(tree: Any, prefix: str = "") -> dict[str, np.ndarray]:
    """Nested dicts of arrays → ``{"a/b": array}``."""
    if isinstance(tree, dict):
        out: dict[str, np.ndarray] = {}
        for k, v in tree.items():
            out.update(flatten_tree(v, f"{prefix}{k}/"))
        return out
    return {prefix.rstrip("/"): np.asarray(tree)}


def _phase_metrics(
    t: np.ndarray, w: np.ndarray, series: dict[str, np.ndarray], t0: float, t1: float
) -> dict[str, float]:
    """RMS, max |·| and IAE of each series over the samples with t0 ≤ t_k < t1 (time-weighted)."""
    eps = 1e-9 * max(1.0, abs(t1))
    mask = (t >= t0 - eps) & (t < t1 - eps)
    wk = w[mask]
    T = float(wk.sum())
    out: dict[str, float] = {"T": T}
    for name, s in series.items():
        e = np.abs(s[mask])
        if e.size == 0 or T <= 0:
            out[f"{name}.rms"] = out[f"{name}.max"] = out[f"{name}.iae"] = float("nan")
            continue
        out[f"{name}.rms"] = float(np.sqrt(np.sum(wk * e * e) / T))
        out[f"{name}.max"] = float(np.max(e))
        out[f"{name}.iae"] = float(np.sum(wk * e))
    return out
