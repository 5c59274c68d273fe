"""The frames contract: quadctl's world and body frames, quaternion order and rotor numbering, with converters to
ROS (REP-103) and PX4 (NED/FRD). Every exporter (:mod:`quadctl.logs`) goes through these functions.

quadctl (``docs/conventions.md``, errata E1, E2 of ``docs/paper-errata.md``)
    * world frame ENU: x east, y north, z up; body frame FLU: x forward, y left, z up; ``R`` maps body → world;
    * quaternions (w, x, y, z) with w ≥ 0 (:func:`quadctl.so3.quat_from_matrix`; :func:`quat_from_matrix` here is
      its NumPy twin, tested equal);
    * the "+" airframe of eq (5): rotor 1 front (+x), 2 left (+y), 3 rear (−x), 4 right (−y); rotors 1 and 3
      spin clockwise seen from above, 2 and 4 counter-clockwise (read off :func:`quadctl.model.allocation_matrix`).

ROS (REP-103)
    the same axes (world ENU, body FLU): vectors pass unchanged; only the quaternion order differs, (x, y, z, w).

PX4
    world NED (x north, y east, z down), body FRD (x forward, y right, z down), quaternions (w, x, y, z) of the
    NED ← FRD rotation. quadctl's airframe is PX4's *quadrotor +* (``quad_plus``, SYS_AUTOSTART 5001), with
    motor 1 right, 2 left, 3 front, 4 rear; PX4's *quadrotor x* (``quad_x``, 4001) puts its rotors on the
    diagonals, which no relabelling of quadctl's rotors matches (:func:`px4_motor_map` says so).

All functions are NumPy, vectorised over leading axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadctl import model, so3
from quadctl._jax import host_array
from quadctl.errors import ConfigError

__all__ = [
    "BODY_FRAME",
    "PX4_GEOMETRIES",
    "WORLD_FRAME",
    "Rotor",
    "enu_to_ned",
    "flu_to_frd",
    "frd_to_flu",
    "from_px4_attitude",
    "from_px4_quaternion",
    "from_ros_quaternion",
    "matrix_from_euler_zyx",
    "matrix_from_quat",
    "matrix_from_rotvec",
    "ned_to_enu",
    "px4_motor_map",
    "quadctl_rotors",
    "quat_from_matrix",
    "rotors_from_px4",
    "rotors_to_px4",
    "to_px4_attitude",
    "to_px4_quaternion",
    "to_ros_quaternion",
    "wxyz_to_xyzw",
    "xyzw_to_wxyz",
]

#: ``frame_id`` of quadctl's world frame (ENU) in exported logs.
WORLD_FRAME = "world"
#: ``frame_id`` of the body frame (FLU) in exported logs (REP-105's name for the vehicle frame).
BODY_FRAME = "base_link"

#: v_NED = T v_ENU (and back: T is its own inverse): swap x and y, negate z.
_T_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: v_FRD = T v_FLU (its own inverse): negate y and z.
_T_FRD_FLU = np.diag([1.0, -1.0, -1.0])


# --------------------------------------------------------------------------------------------------------------
# Quaternions (quadctl: w, x, y, z; ROS: x, y, z, w)
# --------------------------------------------------------------------------------------------------------------


def _shepperd(r: Any) -> tuple[list[list[Any]], list[Any]]:
    """Shepperd's four candidate quaternions (unnormalised, (w, x, y, z)) and their pivots, from the entries
    ``r(i, j)`` of R (floats, or arrays of them): :func:`quadctl.so3.quat_from_matrix`'s formulas."""
    tr = r(0, 0) + r(1, 1) + r(2, 2)
    cands = [
        [1 + tr, r(2, 1) - r(1, 2), r(0, 2) - r(2, 0), r(1, 0) - r(0, 1)],
        [r(2, 1) - r(1, 2), 1 + 2 * r(0, 0) - tr, r(0, 1) + r(1, 0), r(0, 2) + r(2, 0)],
        [r(0, 2) - r(2, 0), r(0, 1) + r(1, 0), 1 + 2 * r(1, 1) - tr, r(1, 2) + r(2, 1)],
        [r(1, 0) - r(0, 1), r(0, 2) + r(2, 0), r(1, 2) + r(2, 1), 1 + 2 * r(2, 2) - tr],
    ]
    return cands, [tr, r(0, 0), r(1, 1), r(2, 2)]


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w ≥ 0, of rotation matrices (..., 3, 3): :func:`quadctl.so3.quat_from_matrix`
    (Shepperd's method, the same candidates and pivot) in NumPy, so no JAX compilation per log length.

    Not scipy's ``Rotation``: it took 0.3–0.5 ms for one matrix, 30 % of the ROS controller node's Python time per
    period. One matrix (the nodes' case) is computed with Python floats, ~40 NumPy calls on 1-element arrays
    costing ~0.2 ms; the same operations in the same order, so the same numbers as the array path."""
    R = np.asarray(R, dtype=float)
    if R.shape == (3, 3):
        rows = R.tolist()
        cands, pivots = _shepperd(lambda i, j: rows[i][j])
        q = cands[max(range(4), key=pivots.__getitem__)]  # the first largest pivot, as np.argmax
        norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        sign = -1.0 if q[0] / norm < 0 else 1.0
        return np.array([c / norm * sign for c in q])
    m = R.reshape(-1, 3, 3)
    cands, pivots = _shepperd(lambda i, j: m[:, i, j])
    k = np.argmax(np.array(pivots), axis=0)
    qs = np.array(cands)[k, :, np.arange(len(m))]  # (n, 4): each matrix's pivot candidate
    qs = qs / np.sqrt(np.sum(qs * qs, axis=-1, keepdims=True))
    qs = qs * np.where(qs[:, :1] < 0, -1.0, 1.0)
    return qs.reshape(*R.shape[:-2], 4)


def matrix_from_quat(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of quaternions (w, x, y, z) (..., 4), normalised first:
    :func:`quadctl.so3.matrix_from_quat` in NumPy."""
    q = np.asarray(q, dtype=float)
    q = q / np.sqrt(np.sum(q * q, axis=-1, keepdims=True))
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    M = np.array(  # (3, 3, ...): moved to the back below (np.array, not np.stack, as above)
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    return np.moveaxis(M, (0, 1), (-2, -1))


def matrix_from_rotvec(w: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of rotation vectors ``w`` (..., 3) [rad]: :func:`quadctl.so3.exp` (Rodrigues,
    the same series below :data:`quadctl.so3.SMALL_ANGLE`) in NumPy, for the set-up of a scenario's sensors
    (mounting, misalignment, attitude bias) without eager JAX programs or SciPy's ``Rotation`` (importing
    ``scipy.spatial`` cost every process ~0.7 s, bench/README.md)."""
    w = np.asarray(w, dtype=float)
    theta2 = np.sum(w * w, axis=-1)
    small = theta2 < so3.SMALL_ANGLE**2
    t = np.sqrt(np.where(small, 1.0, theta2))
    A = np.where(small, 1.0 - theta2 / 6.0, np.sin(t) / t)[..., None, None]
    B = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(t)) / (t * t))[..., None, None]
    W = _hat(w)
    return np.eye(3) + A * W + B * (W @ W)


def matrix_from_euler_zyx(phi: Any, theta: Any, psi: Any) -> np.ndarray:
    """R = Rz(ψ) Ry(θ) Rx(φ) from roll φ, pitch θ, yaw ψ [rad]: :func:`quadctl.so3.from_euler_zyx` in NumPy."""
    axes = np.eye(3)
    return matrix_from_rotvec(psi * axes[2]) @ matrix_from_rotvec(theta * axes[1]) @ matrix_from_rotvec(phi * axes[0])


def _hat(w: np.ndarray) -> np.ndarray:
    """The skew matrices (..., 3, 3) of vectors (..., 3): :func:`quadctl.so3.hat` in NumPy."""
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    o = np.zeros_like(x)
    return np.moveaxis(np.array([[o, -z, y], [z, o, -x], [-y, x, o]]), (0, 1), (-2, -1))


#: (w, x, y, z) → (x, y, z, w) and back, as indices (on this VM np.roll cost ~23 µs per quaternion, the index ~8)
_TO_XYZW, _TO_WXYZ = [1, 2, 3, 0], [3, 0, 1, 2]


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """Reorder quaternions (w, x, y, z) → (x, y, z, w)."""
    return np.asarray(q, dtype=float)[..., _TO_XYZW]


def xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    """Reorder quaternions (x, y, z, w) → (w, x, y, z)."""
    return np.asarray(q, dtype=float)[..., _TO_WXYZ]


def to_ros_quaternion(R: np.ndarray) -> np.ndarray:
    """REP-103 quaternion (x, y, z, w) of body → world rotations R (..., 3, 3) (same axes as quadctl's)."""
    return wxyz_to_xyzw(quat_from_matrix(R))


def from_ros_quaternion(q_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of REP-103 quaternions (x, y, z, w)."""
    return matrix_from_quat(xyzw_to_wxyz(q_xyzw))


# --------------------------------------------------------------------------------------------------------------
# PX4: world NED, body FRD
# --------------------------------------------------------------------------------------------------------------


def enu_to_ned(v: np.ndarray) -> np.ndarray:
    """World vectors (..., 3) from ENU (quadctl, ROS) to NED (PX4)."""
    return np.asarray(v, dtype=float) @ _T_NED_ENU.T


def ned_to_enu(v: np.ndarray) -> np.ndarray:
    """World vectors (..., 3) from NED (PX4) to ENU (quadctl, ROS)."""
    return np.asarray(v, dtype=float) @ _T_NED_ENU.T


def flu_to_frd(v: np.ndarray) -> np.ndarray:
    """Body vectors (..., 3) (rates, torques, forces) from FLU (quadctl, ROS) to FRD (PX4)."""
    return np.asarray(v, dtype=float) @ _T_FRD_FLU.T


def frd_to_flu(v: np.ndarray) -> np.ndarray:
    """Body vectors (..., 3) from FRD (PX4) to FLU (quadctl, ROS)."""
    return np.asarray(v, dtype=float) @ _T_FRD_FLU.T


def to_px4_attitude(R: np.ndarray) -> np.ndarray:
    """PX4's attitude R_NED←FRD = T_NED←ENU R T_FLU←FRD of quadctl's R_ENU←FLU (..., 3, 3)."""
    return _T_NED_ENU @ np.asarray(R, dtype=float) @ _T_FRD_FLU


def from_px4_attitude(R_px4: np.ndarray) -> np.ndarray:
    """quadctl's R_ENU←FLU of PX4's attitude R_NED←FRD (..., 3, 3)."""
    return _T_NED_ENU @ np.asarray(R_px4, dtype=float) @ _T_FRD_FLU


def to_px4_quaternion(R: np.ndarray) -> np.ndarray:
    """PX4's attitude quaternion (w, x, y, z) (``vehicle_attitude.q``) of quadctl's R (..., 3, 3)."""
    return quat_from_matrix(to_px4_attitude(R))


def from_px4_quaternion(q_px4: np.ndarray) -> np.ndarray:
    """quadctl's R (..., 3, 3) of a PX4 attitude quaternion (w, x, y, z)."""
    return from_px4_attitude(matrix_from_quat(q_px4))


# --------------------------------------------------------------------------------------------------------------
# Rotors
# --------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Rotor:
    """One rotor: where it sits and which way it spins.

    Attributes
    ----------
    position : direction from the CoM to the rotor in the airframe's body frame (unit length; FLU for quadctl's
        rotors, FRD for PX4's, as PX4's geometry files write it)
    direction : ``"CW"`` or ``"CCW"``, seen from above
    """

    position: tuple[float, float, float]
    direction: str


#: PX4's geometry files ``src/lib/mixer/MultirotorMixer/geometries/{quad_plus,quad_x}.toml``: rotors in PX4's
#: motor order (motor 1 first), positions FRD.
PX4_GEOMETRIES: dict[str, tuple[Rotor, ...]] = {
    "quad_plus": (
        Rotor((0.0, 1.0, 0.0), "CCW"),  # 1 right
        Rotor((0.0, -1.0, 0.0), "CCW"),  # 2 left
        Rotor((1.0, 0.0, 0.0), "CW"),  # 3 front
        Rotor((-1.0, 0.0, 0.0), "CW"),  # 4 rear
    ),
    "quad_x": (
        Rotor((0.707107, 0.707107, 0.0), "CCW"),  # 1 front right
        Rotor((-0.707107, -0.707107, 0.0), "CCW"),  # 2 rear left
        Rotor((0.707107, -0.707107, 0.0), "CW"),  # 3 front left
        Rotor((-0.707107, 0.707107, 0.0), "CW"),  # 4 rear right
    ),
}


def quadctl_rotors() -> tuple[Rotor, ...]:
    """quadctl's rotors 1–4 (positions FLU), read off the allocation matrix A of eq (5).

    Rows 2–3 of A are (r_i × e3)_{x,y} = (y_i, −x_i) l; row 4 is the reaction torque about +z (up), which is
    positive for a rotor spinning clockwise seen from above (erratum E2).
    """
    A = np.asarray(model.allocation_matrix(_unit_params()))
    rotors = []
    for i in range(A.shape[1]):
        x, y = -A[2, i], A[1, i]
        rotors.append(Rotor((float(x) + 0.0, float(y) + 0.0, 0.0), "CW" if A[3, i] > 0 else "CCW"))
    return tuple(rotors)


def _unit_params() -> model.QuadrotorParams:
    """A parameter set with arm length 1 (only the allocation's geometry and signs are read from it)."""
    f = host_array
    return model.QuadrotorParams(
        m=f(1.0), J=f(np.eye(3)), K_b=f(1.0), K_d=f(0.1), l=f(1.0), omega_min=f(0.0), omega_max=f(10.0), g=f(model.G)
    )


def px4_motor_map(geometry: str = "quad_plus") -> tuple[int, ...]:
    """PX4 motor number (1-based) of each of quadctl's rotors 1–4 for PX4 airframe ``geometry``.

    A rotor matches the PX4 motor at the same place (quadctl's FLU position in FRD) with the same spin; raises
    :class:`~quadctl.errors.ConfigError` if some rotor has no match (``quad_x``: the rotors sit on other arms).
    """
    if geometry not in PX4_GEOMETRIES:
        raise ConfigError("geometry", geometry, f"one of {', '.join(PX4_GEOMETRIES)}")
    px4 = PX4_GEOMETRIES[geometry]
    out = []
    for i, r in enumerate(quadctl_rotors(), start=1):
        pos = flu_to_frd(np.asarray(r.position))
        hits = [
            j
            for j, m in enumerate(px4, start=1)
            if m.direction == r.direction and np.allclose(np.asarray(m.position), pos, atol=1e-6)
        ]
        if not hits:
            raise ConfigError(
                "geometry",
                geometry,
                f"quadctl's rotor {i} ({r.direction} at {r.position} FLU) has no PX4 motor at the same place with "
                "the same spin: quadctl flies the '+' airframe of eq (5), PX4's quad_plus",
            )
        out.append(hits[0])
    return tuple(out)


def rotors_to_px4(x: np.ndarray, geometry: str = "quad_plus") -> np.ndarray:
    """Per-rotor values (..., 4) in quadctl's order → PX4's motor order (motor 1 first)."""
    x = np.asarray(x)
    out = np.empty_like(x)
    for i, j in enumerate(px4_motor_map(geometry)):
        out[..., j - 1] = x[..., i]
    return out


def rotors_from_px4(x: np.ndarray, geometry: str = "quad_plus") -> np.ndarray:
    """Per-rotor values (..., 4) in PX4's motor order → quadctl's rotor order."""
    x = np.asarray(x)
    return np.stack([x[..., j - 1] for j in px4_motor_map(geometry)], axis=-1)
