"""The frames contract: converters to ROS (REP-103) and PX4 (NED/FRD) round-trip, agree with rotation matrices
(scipy as an independent oracle), and PX4's rotor numbering produces the same wrench as quadctl's eq (5)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from quadctl import frames, model, so3
from quadctl.errors import ConfigError

finite = st.floats(-10.0, 10.0, allow_nan=False)
quaternions = st.tuples(finite, finite, finite, finite).filter(lambda q: np.linalg.norm(q) > 1e-3)
vectors = st.tuples(finite, finite, finite).map(np.array)

# compiled once: eager JAX per hypothesis example would dominate these tests' time
_so3_quat = jax.jit(so3.quat_from_matrix)
_so3_matrix = jax.jit(so3.matrix_from_quat)
_body_wrench = jax.jit(model.body_wrench)
_rotor_thrusts = jax.jit(model.rotor_thrusts)


def rotation(q: tuple[float, float, float, float]) -> np.ndarray:
    """The rotation matrix of an (unnormalised, x y z w) quaternion, by scipy."""
    return Rotation.from_quat(q).as_matrix()


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(quaternions)
def test_ros_quaternion_round_trips_and_matches_scipy(q: tuple[float, float, float, float]) -> None:
    R = rotation(q)
    q_ros = frames.to_ros_quaternion(R)
    expected = Rotation.from_matrix(R).as_quat()  # scipy's order is REP-103's (x, y, z, w)
    sign = 1.0 if np.dot(q_ros, expected) >= 0 else -1.0
    np.testing.assert_allclose(q_ros, sign * expected, atol=1e-12)
    assert q_ros[3] >= 0.0  # quadctl's w ≥ 0, in the last slot
    np.testing.assert_allclose(frames.from_ros_quaternion(q_ros), R, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(quaternions)
def test_quaternion_order_swaps_are_inverse(q: tuple[float, float, float, float]) -> None:
    a = np.asarray(q)
    np.testing.assert_array_equal(frames.xyzw_to_wxyz(frames.wxyz_to_xyzw(a)), a)
    assert frames.wxyz_to_xyzw(a)[3] == a[0]


@settings(max_examples=60, deadline=None)
@given(quaternions, vectors, vectors)
def test_px4_attitude_maps_frd_vectors_like_quadctl_maps_flu(
    q: tuple[float, float, float, float], b: np.ndarray, w: np.ndarray
) -> None:
    """R_px4 (NED ← FRD) applied to a body vector in FRD is the world vector of R (ENU ← FLU), in NED."""
    R = rotation(q)
    R_px4 = frames.to_px4_attitude(R)
    np.testing.assert_allclose(R_px4 @ frames.flu_to_frd(b), frames.enu_to_ned(R @ b), atol=1e-12)
    np.testing.assert_allclose(R_px4.T @ R_px4, np.eye(3), atol=1e-12)
    assert np.linalg.det(R_px4) == pytest.approx(1.0)
    np.testing.assert_allclose(frames.from_px4_attitude(R_px4), R, atol=1e-12)
    np.testing.assert_allclose(frames.from_px4_quaternion(frames.to_px4_quaternion(R)), R, atol=1e-12)
    np.testing.assert_allclose(frames.ned_to_enu(frames.enu_to_ned(w)), w, atol=0)
    np.testing.assert_allclose(frames.frd_to_flu(frames.flu_to_frd(w)), w, atol=0)


def test_named_axes() -> None:
    """East is PX4's y, north its x, up its −z; quadctl's left is PX4's −y (FRD)."""
    east, north, up = np.eye(3)
    np.testing.assert_array_equal(frames.enu_to_ned(east), [0.0, 1.0, 0.0])
    np.testing.assert_array_equal(frames.enu_to_ned(north), [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(frames.enu_to_ned(up), [0.0, 0.0, -1.0])
    np.testing.assert_array_equal(frames.flu_to_frd([0.0, 1.0, 0.0]), [0.0, -1.0, 0.0])
    # level, nose east (quadctl's identity) is PX4's yaw +90° (nose east from north, clockwise seen from above)
    q = frames.to_px4_quaternion(np.eye(3))
    np.testing.assert_allclose(Rotation.from_quat(frames.wxyz_to_xyzw(q)).as_euler("ZYX"), [np.pi / 2, 0, 0])


def test_quadctl_rotors_read_off_eq5() -> None:
    r = frames.quadctl_rotors()
    assert [x.position for x in r] == [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (-1.0, 0.0, 0.0), (0.0, -1.0, 0.0)]
    assert [x.direction for x in r] == ["CW", "CCW", "CW", "CCW"]  # erratum E2


def _px4_wrench(f: np.ndarray, geometry: str, l: float, K_d: float) -> tuple[float, np.ndarray]:
    """Thrust [N] and FRD torque [N m] of rotor forces f in PX4 motor order, by PX4's own formula
    (px_generate_mixers.py: torque = Ct r × axis − Cm axis dir, axis = −z_FRD, dir = +1 for CCW)."""
    axis = np.array([0.0, 0.0, -1.0])
    torque = np.zeros(3)
    for fi, rotor in zip(f, frames.PX4_GEOMETRIES[geometry], strict=True):
        r = l * np.asarray(rotor.position)
        direction = 1.0 if rotor.direction == "CCW" else -1.0
        torque += fi * np.cross(r, axis) - K_d * fi * axis * direction
    return float(np.sum(f)), torque


@pytest.mark.slow
@settings(max_examples=40, deadline=None)
@given(st.tuples(*[st.floats(10.0, 110.0)] * 4).map(np.array))
def test_px4_motor_order_gives_the_same_wrench(Omega: np.ndarray) -> None:
    p = model.QuadrotorParams.paper(I_zz=0.02)
    F, tau = _body_wrench(jnp.asarray(Omega), p)
    f_px4 = frames.rotors_to_px4(np.asarray(_rotor_thrusts(jnp.asarray(Omega), p)))
    F_px4, tau_px4 = _px4_wrench(f_px4, "quad_plus", float(p.l), float(p.K_d))
    assert F_px4 == pytest.approx(float(F), rel=1e-12)
    np.testing.assert_allclose(tau_px4, frames.flu_to_frd(np.asarray(tau)), atol=1e-12)
    np.testing.assert_array_equal(frames.rotors_from_px4(frames.rotors_to_px4(Omega)), Omega)


def test_px4_motor_numbers() -> None:
    assert frames.px4_motor_map("quad_plus") == (3, 2, 4, 1)  # front, left, rear, right
    with pytest.raises(ConfigError, match="quad_plus"):
        frames.px4_motor_map("quad_x")
    with pytest.raises(ConfigError, match="geometry"):
        frames.px4_motor_map("hexa")


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(quaternions)
def test_numpy_quaternions_equal_so3s(q: tuple[float, float, float, float]) -> None:
    """frames' NumPy quaternion ↔ matrix maps are quadctl.so3's (w ≥ 0, the same signs), not another convention."""
    R = rotation(q)
    mine, theirs = frames.quat_from_matrix(R), np.asarray(_so3_quat(jnp.asarray(R)))
    if abs(theirs[0]) < 1e-9:  # a half turn: w = 0 up to rounding, so q and −q both have w ≥ 0
        mine = mine * np.sign(mine @ theirs)
    np.testing.assert_allclose(mine, theirs, atol=1e-12)
    qq = np.asarray(q)[[3, 0, 1, 2]]
    np.testing.assert_allclose(
        frames.matrix_from_quat(qq), np.asarray(so3.matrix_from_quat(jnp.asarray(qq))), atol=1e-12
    )


def test_one_matrix_takes_the_same_numbers_as_a_stack() -> None:
    """quat_from_matrix computes one matrix with Python floats (the ROS nodes' case, ~10× faster than NumPy on
    one-element arrays) and a stack with NumPy: bit for bit the same quaternions, on random rotations and on the
    half turns, where each of the four pivots is chosen."""
    rng = np.random.default_rng(7)
    axes = rng.normal(size=(400, 3))
    angles = rng.uniform(0, np.pi, 400)
    q = np.concatenate(
        [np.cos(angles / 2)[:, None], np.sin(angles / 2)[:, None] * axes / np.linalg.norm(axes, axis=1, keepdims=True)],
        axis=1,
    )
    Rs = np.concatenate(
        [
            frames.matrix_from_quat(q),
            np.diag([1.0, -1, -1])[None],
            np.diag([-1.0, 1, -1])[None],
            np.diag([-1.0, -1, 1])[None],
            np.eye(3)[None],
        ]
    )
    stacked = frames.quat_from_matrix(Rs)
    one_by_one = np.array([frames.quat_from_matrix(R) for R in Rs])
    assert np.array_equal(stacked, one_by_one)
    assert {int(np.argmax(np.abs(qi))) for qi in stacked[-4:]} == {0, 1, 2, 3}  # every pivot taken


def test_numpy_rotation_vectors_and_euler_angles_are_so3s_and_scipys() -> None:
    """The sensors' set-up builds mounting, misalignment and attitude-bias matrices with frames' NumPy maps: the
    formulas of quadctl.so3 (exp, from_euler_zyx; compiled, XLA may fuse them into other roundings) and scipy's
    ``Rotation`` (the independent oracle, and what the set-up used before), to rounding, at every scale of angle
    (the series branch below so3.SMALL_ANGLE included)."""
    rng = np.random.default_rng(3)
    w = rng.normal(size=(600, 3)) * rng.choice([1e-9, 1e-5, 1e-3, 0.1, 1.0, 3.0], size=(600, 1))
    mine = frames.matrix_from_rotvec(w)
    np.testing.assert_allclose(mine, np.asarray(jax.jit(so3.exp)(w)), rtol=0, atol=4e-15)  # a few ulps of 1
    np.testing.assert_allclose(mine, Rotation.from_rotvec(w).as_matrix(), rtol=0, atol=4e-15)
    rpy = rng.uniform(-np.pi, np.pi, size=(100, 3))
    mine = np.array([frames.matrix_from_euler_zyx(*a) for a in rpy])
    theirs = np.asarray(jax.jit(so3.from_euler_zyx)(rpy[:, 0], rpy[:, 1], rpy[:, 2]))
    np.testing.assert_allclose(mine, theirs, rtol=0, atol=4e-15)  # a few ulps of 1
    np.testing.assert_allclose(mine, Rotation.from_euler("ZYX", rpy[:, ::-1]).as_matrix(), rtol=0, atol=4e-15)
