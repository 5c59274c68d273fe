"""The time series as one flat table, for pandas users: Parquet (pyarrow, the ``campaign`` extra) or CSV.

One row per sample, one column per scalar, units in the names (``p_x_m``, ``v_x_m_s``, ``a_d_x_m_s2``,
``omega_x_rad_s``, ``torque_cmd_x_Nm``; quaternions ``q_w``… are (w, x, y, z), body FLU → world ENU; rotors
1–4 in quadctl's numbering). Controller internals are ``ctrl_<key>`` (scalars) or ``ctrl_<key>_<i>`` (flattened
row-major), without units: their units are the controller's (see its docstring). A run with a sensor suite adds
the readings its estimator was given, each IMU i in its own frame (``imu_<i>_accel_x_m_s2``,
``imu_<i>_gyro_x_rad_s``, ``imu_<i>_mag_x_uT``; ``imu_<i>_valid`` and ``imu_<i>_mag_valid`` are 1 in the periods
with a new sample, 0 else), the fix (``fix_p_x_m``, ``fix_v_x_m_s``, ``fix_valid``) and the encoders
(``encoder_roll_deg``…): held values, NaN before a sensor's first sample (:class:`quadctl.results.Readings`).

Metadata: Parquet keeps the run's metadata (JSON) and the scenario TOML in the schema metadata (keys ``quadctl``
and ``scenario_toml``); CSV in leading comment lines, ``# quadctl: {json}`` and ``# scenario: <line>`` per TOML
line, so ``pandas.read_csv(path, comment="#")`` reads the table. Numbers are written with 17 significant digits:
the CSV round-trips float64 exactly.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from quadctl import frames
from quadctl.errors import ConfigError
from quadctl.io import atomic_path
from quadctl.logs.flight import Flight

__all__ = ["columns", "read_csv", "read_parquet", "write_csv", "write_parquet"]

#: (metadata, time series, internals, sensor readings): what quadctl.results.load builds a SimResult of.
Parts = tuple[dict[str, Any], dict[str, np.ndarray], dict[str, np.ndarray], dict[str, np.ndarray]]

_XYZ = ("x", "y", "z")
_Q = ("w", "x", "y", "z")
_RPY = ("roll", "pitch", "yaw")
_U = ("v", "p", "q", "r")
_ROTORS = ("1", "2", "3", "4")


def _vector_columns() -> list[tuple[str, tuple[str, ...], str, str]]:
    """(series, component names, column pattern, where) of every SimResult/Flight series but R's and internals."""
    return [
        ("t", (), "t_s", "result"),
        ("p", _XYZ, "p_{}_m", "result"),
        ("v", _XYZ, "v_{}_m_s", "result"),
        ("euler", _RPY, "{}_deg", "result"),
        ("omega", _XYZ, "omega_{}_rad_s", "result"),
        ("Omega", _ROTORS, "Omega_{}_rad_s", "result"),
        ("p_d", _XYZ, "p_d_{}_m", "result"),
        ("v_d", _XYZ, "v_d_{}_m_s", "result"),
        ("a_d", _XYZ, "a_d_{}_m_s2", "result"),
        ("psi_d", (), "psi_d_rad", "result"),
        ("euler_c", _RPY, "{}_c_deg", "result"),
        ("omega_cmd", _ROTORS, "omega_cmd_{}_rad_s", "result"),
        ("u", _U, "u_{}_rad2_s2", "result"),
        ("thrust_cmd", (), "thrust_cmd_N", "flight"),
        ("torque_cmd", _XYZ, "torque_cmd_{}_Nm", "flight"),
        ("thrust", (), "thrust_N", "flight"),
        ("torque", _XYZ, "torque_{}_Nm", "flight"),
        ("specific_force", _XYZ, "specific_force_{}_m_s2", "flight"),
        ("wind", _XYZ, "wind_{}_m_s", "flight"),
        ("d_force", _XYZ, "d_force_{}_N", "flight"),
        ("d_torque", _XYZ, "d_torque_{}_Nm", "flight"),
    ]


_ROTATIONS = (("R", "q_{}"), ("R_ref", "q_ref_{}"), ("R_c", "q_c_{}"))


def _reading_columns(spec: dict[str, Any] | None) -> list[tuple[str, int | None, tuple[str, ...], str]]:
    """(reading, IMU index or None, component names, column pattern) of the readings ``meta["readings"]`` lists
    (:class:`quadctl.results.Readings`; a flag has no components)."""
    if not spec:
        return []
    out: list[tuple[str, int | None, tuple[str, ...], str]] = []
    for i, _imu in enumerate(spec["imus"]):
        out += [
            ("accel", i, _XYZ, f"imu_{i}_accel_{{}}_m_s2"),
            ("gyro", i, _XYZ, f"imu_{i}_gyro_{{}}_rad_s"),
            ("mag", i, _XYZ, f"imu_{i}_mag_{{}}_uT"),
            ("imu_valid", i, (), f"imu_{i}_valid"),
            ("mag_valid", i, (), f"imu_{i}_mag_valid"),
        ]
    if spec["fix"]:
        out += [
            ("p_fix", None, _XYZ, "fix_p_{}_m"),
            ("v_fix", None, _XYZ, "fix_v_{}_m_s"),
            ("fix_valid", None, (), "fix_valid"),
        ]
    if spec["encoders"]:
        out += [("encoders", None, _RPY, "encoder_{}_deg")]
    return out


def _ctrl_name(key: str) -> str:
    return "ctrl_" + key.replace("/", "_")


def columns(fl: Flight) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The table's columns (name → (N,) float array, in order) and the metadata (with the internals' layout)."""
    r = fl.result
    cols: dict[str, np.ndarray] = {}
    for name, parts, pattern, where in _vector_columns():
        a = np.asarray(getattr(r if where == "result" else fl, name), dtype=float)
        if not parts:
            cols[pattern] = a
        for i, part in enumerate(parts):
            cols[pattern.format(part)] = a[:, i]
    for name, pattern in _ROTATIONS:
        q = frames.quat_from_matrix(getattr(r, name)) if r.n else np.zeros((0, 4))
        for i, part in enumerate(_Q):
            cols[pattern.format(part)] = q[:, i]
    layout = []
    for key, a in fl.internals.items():
        a = np.asarray(a)
        flat = a.reshape(a.shape[0], -1).astype(float)
        names = [_ctrl_name(key)] if a.ndim == 1 else [f"{_ctrl_name(key)}_{i}" for i in range(flat.shape[1])]
        for i, c in enumerate(names):
            cols[c] = flat[:, i]
        layout.append({"key": key, "columns": names, "shape": list(a.shape[1:]), "dtype": a.dtype.str})
    rd = r.readings.arrays() if r.readings is not None else {}
    for name, i, parts, pattern in _reading_columns(fl.meta.get("readings")):
        a = np.asarray(rd[name] if i is None else rd[name][:, i], dtype=float)
        if not parts:
            cols[pattern] = a
        for j, part in enumerate(parts):
            cols[pattern.format(part)] = a[:, j]
    return cols, {**fl.meta, "internals": {"columns": layout}}


def _parts(source: str, cols: dict[str, np.ndarray], meta: dict[str, Any]) -> Parts:
    """(metadata, time series, internals) of a result, from a table's columns."""
    try:
        arrays: dict[str, np.ndarray] = {}
        for name, parts, pattern, where in _vector_columns():
            if where != "result":
                continue
            arrays[name] = cols[pattern] if not parts else np.stack([cols[pattern.format(p)] for p in parts], 1)
        for name, pattern in _ROTATIONS:
            arrays[name] = frames.matrix_from_quat(np.stack([cols[pattern.format(p)] for p in _Q], 1))
        internals = {}
        for row in meta["internals"]["columns"]:
            flat = np.stack([cols[c] for c in row["columns"]], 1)
            internals[row["key"]] = flat.reshape(flat.shape[0], *row["shape"]).astype(np.dtype(row["dtype"]))
        per_imu: dict[str, list[np.ndarray]] = {}
        readings: dict[str, np.ndarray] = {}
        for name, i, parts, pattern in _reading_columns(meta.get("readings")):
            a = np.stack([cols[pattern.format(p)] for p in parts], 1) if parts else cols[pattern] != 0
            if i is None:
                readings[name] = a
            else:
                per_imu.setdefault(name, []).append(a)
        readings.update({name: np.stack(a, 1) for name, a in per_imu.items()})
    except KeyError as exc:
        raise ConfigError("log file", source, f"is not a quadctl flight table: no column {exc}") from None
    return meta, arrays, internals, readings


def write_parquet(path: Path, fl: Flight) -> Path:
    """Write the table as Parquet (atomically; needs pyarrow); returns the path."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols, meta = columns(fl)
    table = pa.table(cols)
    table = table.replace_schema_metadata(
        {"quadctl": json.dumps(meta, ensure_ascii=False), "scenario_toml": fl.scenario_toml}
    )
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return path


def read_parquet(path: Path) -> Parts:
    """The parts of the result in a Parquet table written by :func:`write_parquet`."""
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
    except Exception as exc:  # pyarrow raises ArrowInvalid and OSError subclasses
        raise ConfigError("log file", str(path), f"is not a readable Parquet file ({exc})") from None
    md = table.schema.metadata or {}
    if b"quadctl" not in md:
        raise ConfigError("log file", str(path), "is not a quadctl flight table (no 'quadctl' schema metadata)")
    cols = {name: table.column(name).to_numpy() for name in table.column_names}
    return _parts(str(path), cols, json.loads(md[b"quadctl"]))


def write_csv(path: Path, fl: Flight) -> Path:
    """Write the table as CSV with the metadata in leading ``#`` lines (atomically); returns the path."""
    cols, meta = columns(fl)
    data = np.stack(list(cols.values()), 1) if cols else np.zeros((0, 0))
    head = [f"# quadctl: {json.dumps(meta, ensure_ascii=False)}"]
    head += [f"# scenario: {line}" for line in fl.scenario_toml.splitlines()]
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as f:
        f.write("\n".join(head) + "\n")
        np.savetxt(f, data, fmt="%.17g", delimiter=",", header=",".join(cols), comments="")
    return path


def read_csv(path: Path) -> Parts:
    """The parts of the result in a CSV table written by :func:`write_csv`."""
    meta: dict[str, Any] | None = None
    try:
        with open(path, encoding="utf-8") as f:
            line = f.readline()
            while line.startswith("#"):
                if line.startswith("# quadctl: "):
                    meta = json.loads(line.removeprefix("# quadctl: "))
                line = f.readline()
            names = line.strip().split(",")
            data = np.loadtxt(f, delimiter=",", ndmin=2)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ConfigError("log file", str(path), f"is not a readable CSV table ({exc})") from None
    if meta is None:
        raise ConfigError("log file", str(path), "is not a quadctl flight table (no '# quadctl:' line)")
    if data.size == 0:
        data = np.zeros((0, len(names)))
    return _parts(str(path), {c: data[:, i] for i, c in enumerate(names)}, meta)
