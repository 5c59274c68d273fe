"""The MEKF on an accelerating vehicle without a magnetometer: the accelerometer compared with g e3 plus the
acceleration seen by the velocity fix (``fix_accel_tau``), and a tilt-only accelerometer gain that leaves the
heading to the gyros (quadctl.estimation.mekf's module docstring; docs/estimation.md)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
from estimation_streams import initial_state, make_stream, run_jit, tilt_yaw_error
from scipy.spatial.transform import Rotation

from quadctl.estimation._common import FixAccel, track_fix_accel
from quadctl.estimation.mekf import MEKF

DT = 0.01
T = 3000  # 30 s
R_START = Rotation.from_euler("xyz", [3.0, -4.0, 30.0], degrees=True).as_matrix()
#: Gyro bias about horizontal body axes only: without a magnetometer a vertical bias is unobservable and turns the
#: heading at its own rate (0.25 °/s gives 7° in 30 s whatever the filter does), which would hide what is tested.
BIAS = np.radians([0.3, -0.2, 0.0])


def figure_eight(t: float) -> np.ndarray:
    """2 m/s² along x at 0.1 Hz and along y at 0.2 Hz (a figure-8's accelerations, larger than the mission's)."""
    w1, w2 = 2 * np.pi * 0.1, 2 * np.pi * 0.2
    return np.array([2.0 * np.sin(w1 * t), 2.0 * np.sin(w2 * t), 0.0])


def weave(t: float) -> np.ndarray:
    """A slow yaw and roll weave [rad/s], so the heading is not trivially constant."""
    return np.array([0.1 * np.sin(0.5 * t), 0.0, 0.2 * np.sin(0.3 * t)])


def flight(tau: float) -> tuple[np.ndarray, np.ndarray]:
    st = make_stream(T, DT, seed=21, omega=weave, accel_world=figure_eight, R0=R_START, bias=BIAS, with_mag=False)
    xs, _ = run_jit(MEKF.make(fix_accel_tau=tau), initial_state(st.R[0]), st.meas, DT)
    tilt, yaw = tilt_yaw_error(np.asarray(xs.R), st.R[1:])
    return np.degrees(tilt), np.degrees(yaw)


@pytest.mark.slow
def test_the_fix_acceleration_keeps_tilt_and_heading_in_flight() -> None:
    """With â from the fix (noise-free here, every period: τ = 0.02 s) the tilt error over 30 s of 2 m/s² manoeuvres
    is 0.38° RMS (1.26° max, where the acceleration turns fastest and â lags) and the heading stays within 1.05°;
    with Markley & Crassidis' g e3 model (τ = 0) the same flight reads the accelerations as ≈ 14° of tilt RMS."""
    settled = slice(100, None)  # after the first second
    tilt, yaw = flight(0.02)
    rms = lambda x: float(np.sqrt(np.mean(x[settled] ** 2)))  # noqa: E731
    print(f"tau = 0.02 s: tilt {rms(tilt):.3f}° RMS, {tilt[settled].max():.3f}° max; max yaw {yaw.max():.3f}°")
    assert rms(tilt) < 0.5 and tilt[settled].max() < 1.5
    assert yaw.max() < 1.5
    tilt0, _ = flight(0.0)
    print(f"tau = 0: tilt {rms(tilt0):.2f}° RMS")
    assert rms(tilt0) > 5.0


def test_track_fix_accel_low_passes_the_velocity_differences() -> None:
    """A constant 2 m/s² seen by a 100 Hz fix (every period here) is reached with the first-order lag of τ; a lost
    fix leaves â held and the next difference spans both periods; τ = 0 keeps â = 0."""
    a_true = jnp.array([2.0, -1.0, 0.5])
    s = FixAccel.start()
    tau = jnp.asarray(0.05)
    for k in range(100):
        s = track_fix_accel(s, a_true * DT * k, jnp.asarray(k != 50), DT, tau)  # fix 50 lost
        if k == 49:
            held = s.a
        if k == 50:
            np.testing.assert_array_equal(s.a, held)
    np.testing.assert_allclose(s.a, a_true, rtol=1e-6)
    s0 = FixAccel.start()
    for k in range(10):
        s0 = track_fix_accel(s0, a_true * DT * k, jnp.asarray(True), DT, jnp.asarray(0.0))
    np.testing.assert_array_equal(s0.a, np.zeros(3))
    one = track_fix_accel(FixAccel.start(), a_true, jnp.asarray(True), DT, tau)
    np.testing.assert_array_equal(one.a, np.zeros(3))  # one fix: no difference yet
