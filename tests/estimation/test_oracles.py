"""Each estimator against an independent implementation on the same measurements: the ``ahrs`` package (Mahony,
Madgwick, EKF) and ``filterpy`` (KalmanFilter for the position/velocity filter).

The streams use the two-IMU layout of every estimation test with the second IMU silent (``imu_valid`` False), so
the oracle (one IMU) and quadctl read the same samples, and these runs share one compilation with the others.
"""

from __future__ import annotations

import math

import ahrs.filters as ahrs_filters
import jax.numpy as jnp
import numpy as np
import pytest
from estimation_streams import (
    ACCEL_DENSITY,
    GYRO_DENSITY,
    MAG_REF,
    MAG_SIGMA,
    angle_error,
    initial_state,
    make_stream,
    run_jit,
    tilt_yaw_error,
)
from scipy.spatial.transform import Rotation

from quadctl import so3
from quadctl._jax import pytree_dataclass
from quadctl.estimation.complementary import Complementary
from quadctl.estimation.madgwick import Madgwick
from quadctl.estimation.mekf import MEKF
from quadctl.estimation.position_ekf import PositionEKF
from quadctl.model import G, State

#: Each test compiles a scan of its estimator (seconds to tens of seconds on a loaded CPU).
pytestmark = pytest.mark.slow

T = 1000
DT = 0.01
#: A tumbling body rate [rad/s] (every axis excited, up to ≈ 0.6 rad/s).
OMEGA = lambda t: np.array([0.3 * math.sin(0.7 * t), 0.4 * math.cos(0.5 * t), 0.2 + 0.1 * math.sin(1.3 * t)])  # noqa: E731
R_START = Rotation.from_euler("xyz", [10.0, -20.0, 30.0], degrees=True).as_matrix()
#: Initial guess 10° off the truth.
R_GUESS = R_START @ Rotation.from_rotvec(np.radians(10.0) * np.array([0.6, 0.0, 0.8])).as_matrix()


def one_imu(stream):
    """The stream with the second IMU silent."""
    valid = stream.meas.imu_valid.at[:, 1].set(False)
    mag_valid = stream.meas.mag_valid.at[:, 1].set(False)
    return stream.meas.__class__(**{**stream.meas.__dict__, "imu_valid": valid, "mag_valid": mag_valid})


def imu0(stream):
    m = stream.meas
    return np.asarray(m.gyro[:, 0]), np.asarray(m.accel[:, 0]), np.asarray(m.mag[:, 0])


def quat_wxyz(R):
    return np.asarray(so3.quat_from_matrix(jnp.asarray(R)))


def ahrs_R(Q):
    return np.asarray(so3.matrix_from_quat(jnp.asarray(Q)))


def test_complementary_equals_ahrs_mahony_imu_only():
    """IMU-only (no magnetometer), ``lagged`` order: quadctl's Complementary is ahrs.filters.Mahony.updateIMU, except
    that quadctl integrates with the exact exponential and ahrs with one Euler step of the quaternion (an O(‖ω dt‖³)
    difference per step): stated tolerance 1e-5 rad over 10 s of tumbling. Bias gate, bias bound and accelerometer
    gate off (ahrs has none)."""
    st = make_stream(T, seed=1, omega=OMEGA, R0=R_START, bias=np.radians([0.5, -0.3, 0.4]), with_mag=False)
    est = Complementary.make(lagged=True, k_P=1.0, k_I=0.3, bias_gate=10.0, bias_max=10.0, accel_gate=1e3)
    xs, ss = run_jit(est, initial_state(R_GUESS), one_imu(st), DT)
    gyr, acc, _ = imu0(st)
    ref = ahrs_filters.Mahony(frequency=1 / DT, k_P=1.0, k_I=0.3)
    Q = [quat_wxyz(R_GUESS)]
    for k in range(1, T):
        Q.append(ref.updateIMU(Q[-1], gyr[k], acc[k]))
    err = angle_error(np.asarray(xs.R), ahrs_R(np.array(Q[1:])))
    print(f"mahony: max {err.max():.2e} rad")
    assert err.max() < 1e-5, err.max()
    np.testing.assert_allclose(np.asarray(ss.b[-1]), ref.b, atol=1e-6)
    assert tilt_yaw_error(np.asarray(xs.R[-1]), st.R[-1])[0] < math.radians(1.0)  # tilt tracks the truth (yaw: no mag)


def test_madgwick_equals_ahrs_madgwick_marg():
    """MARG with ζ = 0 and the world field along +x (the paper's b = (b_x, 0, b_z)): quadctl's Madgwick is
    ahrs.filters.Madgwick.updateMARG step for step (same Euler step): tolerance 1e-9 rad."""
    field = np.array([30.0, 0.0, -40.0])
    st = make_stream(T, seed=2, omega=OMEGA, R0=R_START, mag_ref=field)
    est = Madgwick.make(beta=0.1, zeta=0.0, mag_ref=field)
    xs, _ = run_jit(est, initial_state(R_GUESS), one_imu(st), DT)
    gyr, acc, mag = imu0(st)
    ref = ahrs_filters.Madgwick(frequency=1 / DT, beta=0.1)
    Q = [quat_wxyz(R_GUESS)]
    for k in range(1, T):
        Q.append(ref.updateMARG(Q[-1], gyr[k], acc[k], mag[k]))
    err = angle_error(np.asarray(xs.R), ahrs_R(np.array(Q[1:])))
    print(f"madgwick: max {err.max():.2e} rad")
    assert err.max() < 1e-9, err.max()


def test_madgwick_equals_ahrs_madgwick_imu_only():
    """IMU-only: quadctl's Madgwick is ahrs.filters.Madgwick.updateIMU step for step: tolerance 1e-9 rad."""
    st = make_stream(T, seed=3, omega=OMEGA, R0=R_START, with_mag=False)
    est = Madgwick.make(beta=0.05, zeta=0.0)
    xs, _ = run_jit(est, initial_state(R_GUESS), one_imu(st), DT)
    gyr, acc, _ = imu0(st)
    ref = ahrs_filters.Madgwick(frequency=1 / DT, beta=0.05)
    Q = [quat_wxyz(R_GUESS)]
    for k in range(1, T):
        Q.append(ref.updateIMU(Q[-1], gyr[k], acc[k]))
    err = angle_error(np.asarray(xs.R), ahrs_R(np.array(Q[1:])))
    print(f"madgwick: max {err.max():.2e} rad")
    assert err.max() < 1e-9, err.max()


def test_mekf_agrees_with_ahrs_ekf():
    """ahrs.filters.EKF is a different algorithm: an *additive* quaternion EKF (4 states, renormalised) without gyro
    bias, fusing the full magnetometer direction; the MEKF has a multiplicative error, a bias state and yaw-only
    magnetometer updates. On the same bias-free stream with matched noise both track the truth; the stated
    tolerance is on their difference: below 0.05° RMS after the 2 s start-up (measured 0.004°; the MEKF is 0.03° RMS
    from the truth)."""
    st = make_stream(T, seed=4, omega=OMEGA, R0=R_START)
    est = MEKF.make(accel_dyn=0.0, bias_walk=1e-6, sigma_bias0=1e-6)
    xs, _ = run_jit(est, initial_state(R_GUESS), one_imu(st), DT)
    gyr, acc, mag = imu0(st)
    s_g2 = (GYRO_DENSITY / math.sqrt(DT)) ** 2
    s_a2 = (ACCEL_DENSITY / math.sqrt(DT) / G) ** 2
    s_m2 = (MAG_SIGMA / np.linalg.norm(MAG_REF)) ** 2
    ref = ahrs_filters.EKF(frequency=1 / DT, frame="NED", magnetic_ref=MAG_REF.copy(), noises=[s_g2, s_a2, s_m2])
    ref.mag = mag  # ahrs reads self.mag to choose the magnetometer model
    Q = [quat_wxyz(R_GUESS)]
    for k in range(1, T):
        Q.append(ref.update(Q[-1], gyr[k], acc[k], mag[k]))
    R_ref = ahrs_R(np.array(Q[1:]))
    late = slice(200, None)
    diff = angle_error(np.asarray(xs.R), R_ref)[late]
    truth = np.sqrt(np.mean(angle_error(np.asarray(xs.R), st.R[1:])[late] ** 2))
    print(f"ekf: RMS difference {np.degrees(np.sqrt(np.mean(diff**2))):.3f}°, MEKF RMS {np.degrees(truth):.3f}°")
    assert np.sqrt(np.mean(diff**2)) < math.radians(0.05)
    assert truth < math.radians(0.1)


@pytree_dataclass
class TrueAttitude:
    """Test stub attitude filter: the true attitude (so the position filter's inputs are known exactly)."""

    name = "true-attitude"

    def init(self, x0, meas):
        return jnp.zeros(())

    def update(self, est, meas, dt):
        t = meas.truth
        return State(p=t.p, v=t.v, R=t.R, omega=t.omega, Omega=meas.Omega), est


def filterpy_reference(st, sigma_p, q, delay):
    """filterpy.kalman.KalmanFilter on the same model: predict with the world acceleration R a − g e3 of IMU 0
    (body frame: its mount is identity), update with the fix *at the time it was measured*; the estimate at period
    k with latency d is the posterior at k − d predicted d periods ahead without updates."""
    from filterpy.kalman import KalmanFilter  # here: it imports scipy.stats, 1.6 s of each worker's collection

    I3 = np.eye(3)
    kf = KalmanFilter(dim_x=6, dim_z=3, dim_u=3)
    kf.F = np.block([[I3, DT * I3], [0 * I3, I3]])
    kf.B = np.vstack([0.5 * DT**2 * I3, DT * I3])
    kf.H = np.hstack([I3, 0 * I3])
    kf.R = sigma_p**2 * I3
    kf.Q = q * np.block([[DT**3 / 3 * I3, DT**2 / 2 * I3], [DT**2 / 2 * I3, DT * I3]])
    kf.x = np.zeros(6)
    kf.P = np.eye(6)
    acc = np.asarray(st.meas.accel[:, 0])
    u = np.einsum("tij,tj->ti", st.R, acc) - np.array([0.0, 0.0, G])
    p_fix = np.asarray(st.meas.p_fix)
    valid = np.asarray(st.meas.fix_valid)
    post, inputs = [], []
    for k in range(1, len(u)):
        kf.predict(u=u[k])
        j = k + delay  # the fix measured at k arrives at k + delay
        if j < len(u) and valid[j]:
            kf.update(p_fix[j])
        post.append((kf.x.copy(), kf.P.copy()))
        inputs.append(u[k])
    out_x, out_P = [], []
    for i in range(len(post)):  # estimate at period i + 1
        if i - delay < 0:
            out_x.append(None)
            out_P.append(None)
            continue
        x, P = post[i - delay]
        for m in range(i - delay + 1, i + 1):
            x = kf.F @ x + kf.B @ inputs[m]
            P = kf.F @ P @ kf.F.T + kf.Q
        out_x.append(x)
        out_P.append(P)
    return out_x, out_P


@pytest.mark.parametrize("delay", [0, 5])
def test_position_ekf_equals_filterpy(delay):
    """With the true attitude, the position/velocity filter is the linear Kalman filter of filterpy step for step
    (tolerance 1e-9 m); with a 5-period latency, fusing against the buffered state and carrying the correction
    forward equals filterpy fusing each fix at its own time and predicting to now (the same tolerance)."""
    accel = lambda t: np.array([math.sin(t), math.cos(0.5 * t), 0.3 * math.sin(2 * t)])  # noqa: E731
    st = make_stream(300, seed=5, omega=OMEGA, accel_world=accel, fix_sigma=0.01, fix_delay=delay, fix_every=3)
    q = 0.5**2
    est = PositionEKF.make(attitude=TrueAttitude(), accel_noise=0.5, sigma_p_fix=0.01, sigma_p0=1.0, sigma_v0=1.0)
    xs, ss = run_jit(est, initial_state(np.eye(3)), one_imu(st), DT)
    ref_x, ref_P = filterpy_reference(st, 0.01, q, delay)
    got = np.concatenate([np.asarray(xs.p), np.asarray(xs.v)], 1)
    P = np.asarray(ss.P[:, 0])
    checked = 0
    for i, (rx, rP) in enumerate(zip(ref_x, ref_P, strict=True)):
        if rx is None:
            continue
        np.testing.assert_allclose(got[i], rx, atol=1e-9)
        np.testing.assert_allclose(P[i], rP, atol=1e-9)
        checked += 1
    assert checked > 250
