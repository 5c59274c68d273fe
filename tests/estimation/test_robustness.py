"""Free fall, accelerometer saturation, a magnetic disturbance and non-finite samples: every estimator stays finite
and its error bounded, and it recovers once the measurements are good again."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from estimation_streams import initial_state, make_stream, run_jit, tilt_yaw_error
from scipy.spatial.transform import Rotation

from quadctl.estimation.complementary import Complementary
from quadctl.estimation.madgwick import Madgwick
from quadctl.estimation.mekf import MEKF
from quadctl.estimation.position_ekf import PositionEKF
from quadctl.model import G

T = 1000
DT = 0.01
R_START = Rotation.from_euler("xyz", [5.0, -8.0, 40.0], degrees=True).as_matrix()
BIAS = np.radians([0.5, -0.3, 0.4])
EVENT = slice(300, 500)  # t ∈ [3, 5) s

ESTIMATORS = {
    "complementary": Complementary.make(),
    "madgwick": Madgwick.make(),
    "mekf": MEKF.make(),
    "position-ekf": PositionEKF.make(),
}


def event(t0: float, t1: float, value: np.ndarray):
    return lambda t: value if t0 <= t < t1 else np.zeros(3)


def free_fall():
    return make_stream(T, seed=11, R0=R_START, bias=BIAS, accel_world=event(3.0, 5.0, np.array([0.0, 0.0, -G])))


def saturation():
    """A 0.3 s, 30 m/s² sideways shove read by accelerometers that saturate at ±16 m/s² per axis."""
    st = make_stream(T, seed=12, R0=R_START, bias=BIAS, accel_world=event(3.0, 3.3, np.array([30.0, 0.0, 0.0])))
    st.meas = st.meas.__class__(**{**st.meas.__dict__, "accel": jnp.clip(st.meas.accel, -16.0, 16.0)})
    return st


def magnetic_disturbance():
    """20 µT east for 2 s: the horizontal field turns by 39° (its norm changes by 4 µT, inside the MEKF's gate)."""
    st = make_stream(T, seed=13, R0=R_START, bias=BIAS)
    d = np.zeros((T, 3))
    d[EVENT] = [20.0, 0.0, 0.0]
    d_imu = np.einsum("nji,tkj,tk->tni", np.asarray(st.meas.R_mount[0]), st.R, d)  # R_mountᵀ Rᵀ d
    st.meas = st.meas.__class__(**{**st.meas.__dict__, "mag": st.meas.mag + d_imu})
    return st


def errors(name, st):
    # start from the truth so the test isolates the event (convergence is tested elsewhere)
    xs, ss = run_jit(ESTIMATORS[name], initial_state(st.R[0], st.p[0]), st.meas, DT)
    leaves = jax.tree_util.tree_leaves((xs, ss))
    assert all(bool(np.all(np.isfinite(np.asarray(x)))) for x in leaves if np.asarray(x).dtype.kind == "f")
    tilt, yaw = tilt_yaw_error(np.asarray(xs.R), st.R[1:])
    return np.degrees(tilt), np.degrees(yaw), xs, ss


#: Allowed (max tilt error, max yaw error) [°] over the run, from the measured values with a margin. Without a
#: gate Madgwick's filter (as published) takes the free fall and the shove in; a disturbed field turns every
#: heading by up to its 39° (the MEKF overshoots to ≈ 45° while its vertical gyro bias follows the false heading)
#: and tilts only Madgwick's estimate (its field objective has a vertical part).
BOUNDS = {
    "free_fall": {"complementary": (2, 2), "madgwick": (3, 2), "mekf": (0.5, 1), "position-ekf": (0.5, 1)},
    "saturation": {"complementary": (1, 1), "madgwick": (5, 2), "mekf": (0.5, 1.5), "position-ekf": (0.5, 1.5)},
    "magnetic_disturbance": {
        "complementary": (1, 45),
        "madgwick": (10, 25),
        "mekf": (0.5, 50),
        "position-ekf": (0.5, 50),
    },
}
SCENARIOS = {"free_fall": free_fall, "saturation": saturation, "magnetic_disturbance": magnetic_disturbance}


@pytest.mark.slow
@pytest.mark.parametrize("scenario", list(SCENARIOS))
@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_bounded_error_and_recovery(scenario, name):
    tilt, yaw, _, _ = errors(name, SCENARIOS[scenario]())
    max_tilt, max_yaw = BOUNDS[scenario][name]
    print(
        f"{scenario} {name}: max tilt {tilt.max():.2f}°, max yaw {yaw.max():.2f}°, end {tilt[-1]:.2f}° / {yaw[-1]:.2f}°"
    )
    assert tilt.max() < max_tilt
    assert yaw.max() < max_yaw
    assert tilt[-1] < 0.5 and yaw[-1] < 3.0  # recovered 5 s after the event


def with_bad_samples(st):
    """NaN/inf injected into flagged samples: (stream, number of injected bad samples the filters must count)."""
    m = st.meas
    accel = m.accel.at[100:110, 0, 1].set(jnp.nan)  # 10 IMU samples
    gyro = m.gyro.at[200:205, 1, 2].set(jnp.inf)  # 5 IMU samples
    mag = m.mag.at[300:304, 0, 0].set(jnp.nan)  # 4 magnetometer samples
    p_fix = m.p_fix.at[400:403, 0].set(jnp.nan)  # 3 fixes
    mount = m.R_mount.at[500, 1].set(jnp.nan)  # 1 period: IMU 1 and its magnetometer
    bad = m.__class__(**{**m.__dict__, "accel": accel, "gyro": gyro, "mag": mag, "p_fix": p_fix, "R_mount": mount})
    st.meas = bad
    return st, 10 + 5 + 4 + 2


@pytest.mark.slow
@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_non_finite_samples_are_skipped_and_counted(name):
    """Every non-finite flagged sample is skipped (the estimate stays finite and accurate) and counted."""
    st, n_bad = with_bad_samples(make_stream(T, seed=14, R0=R_START, bias=BIAS))
    tilt, yaw, xs, ss = errors(name, st)
    att = ss.att if name == "position-ekf" else ss
    counted = int(att.rejected[-1]) + (int(ss.rejected[-1]) if name == "position-ekf" else 0)
    fix_rejects = 3  # the held p (attitude filters) and the position filter both count the NaN fixes
    assert counted == n_bad + fix_rejects * (2 if name == "position-ekf" else 1)
    assert tilt.max() < 1.0 and yaw.max() < 1.0
    if name == "position-ekf":
        assert np.abs(np.asarray(xs.p) - st.p[1:]).max() < 0.05
