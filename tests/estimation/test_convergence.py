"""Convergence from a 90° initial error, gyro-bias estimation, covariance health over a long run, MEKF consistency.

BMI088-class IMUs (gyro 0.014 °/s/√Hz, accelerometer 120 µg/√Hz: Bosch BMI088 datasheet BST-BMI088-DS001) on a
static vehicle, two IMUs mounted differently, BMM150-class magnetometers (0.5 µT), a constant gyro bias of
(0.5, −0.3, 0.4) °/s (inside the BMI088's ±1 °/s zero-rate offset).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from estimation_streams import angle_error, initial_state, make_stream, run, run_jit
from scipy.spatial.transform import Rotation

from quadctl.estimation.complementary import Complementary
from quadctl.estimation.mekf import MEKF
from quadctl.estimation.position_ekf import PositionEKF

DT = 0.01
BIAS = np.radians([0.5, -0.3, 0.4])
R_TRUE = Rotation.from_euler("xyz", [5.0, -8.0, 40.0], degrees=True).as_matrix()
#: 90° off the truth about an axis that mixes tilt and heading.
R_GUESS = R_TRUE @ Rotation.from_rotvec(math.radians(90.0) * np.array([1.0, 0.0, 1.0]) / math.sqrt(2.0)).as_matrix()
#: The estimate must be within 1° of the truth from this time on [s].
CONVERGED_BY = 5.0


@pytest.fixture(scope="module")
def long_static():
    """60 s, static, with a 3-period-late position fix at 33 Hz."""
    return make_stream(6000, seed=21, R0=R_TRUE, bias=BIAS, fix_sigma=0.005, fix_delay=3, fix_every=3)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["mekf", "complementary"])
def test_converges_from_90_degrees_and_estimates_the_bias(name, long_static):
    """< 1° from 5 s on, and every axis of the gyro bias within 10 % after 60 s. The MEKF runs inside the
    position filter (the same attitude filter), so the same run checks that its covariances stay symmetric
    positive definite over 6,000 updates, with a latency-compensated fix."""
    st = long_static
    est = PositionEKF.make() if name == "mekf" else Complementary.make()
    xs, ss = run_jit(est, initial_state(R_GUESS, st.p[0] + 0.5), st.meas, DT)
    err = np.degrees(angle_error(np.asarray(xs.R), st.R[1:]))
    t = DT * np.arange(1, len(st.R))
    assert math.isclose(np.degrees(angle_error(R_GUESS[None], R_TRUE[None]))[0], 90.0)
    b = np.asarray((ss.att.b if name == "mekf" else ss.b)[-1])
    below = t[np.flatnonzero(err >= 1.0).max() + 1]
    print(
        f"{name}: < 1° from {below:.2f} s, max after {CONVERGED_BY} s {err[t >= CONVERGED_BY].max():.3f}°, "
        f"bias error {np.round(100 * (b - BIAS) / BIAS, 2)} %"
    )
    assert err[t >= CONVERGED_BY].max() < 1.0, err[t >= CONVERGED_BY].max()
    assert np.all(np.abs(b - BIAS) <= 0.1 * np.abs(BIAS)), (b, BIAS)
    if name == "mekf":
        for P in (np.asarray(ss.att.P), np.asarray(ss.P[:, 0]), np.asarray(ss.P[:, -1])):
            np.testing.assert_array_equal(P, np.swapaxes(P, -1, -2))
            assert np.linalg.eigvalsh(P).min() > 0.0
        assert np.abs(np.asarray(xs.p[-1]) - st.p[-1]).max() < 0.01


#: Monte Carlo runs and their length for the consistency test.
N_RUNS, T_NEES = 100, 1000


@pytest.mark.slow
def test_mekf_nees_inside_95_percent_chi2_bounds():
    """Markley & Crassidis §7.2 / Bar-Shalom's NEES test: over 100 Monte Carlo runs (vmapped) with the filter's own
    noise model (initial error and bias drawn from P0, bias random walk, BMI088 densities), the 100-run mean NEES of
    the 6-dim error (δθ = log(R̂ᵀR), b − b̂) lies inside the two-sided 95 % χ²(600)/100 interval at ≥ 90 % of the
    periods, and its time average inside the interval too."""
    from scipy.stats import chi2  # imported here: 1.6 s of every pytest-xdist worker's collection

    rng = np.random.default_rng(22)
    s_att, s_b, walk = 0.05, 0.005, 1e-4
    est = MEKF.make(accel_dyn=0.0, sigma_att0=s_att, sigma_bias0=s_b, bias_walk=walk)
    x0s, metas, Rs, bs = [], [], [], []
    for i in range(N_RUNS):
        bias = s_b * rng.standard_normal(3)
        st = make_stream(T_NEES, seed=100 + i, R0=R_TRUE, bias=bias, bias_walk=walk)
        guess = R_TRUE @ Rotation.from_rotvec(-s_att * rng.standard_normal(3)).as_matrix()  # R = R̂ exp(δθ)
        x0s.append(initial_state(guess))
        metas.append(st.meas)
        Rs.append(st.R[1:])
        bs.append(st.bias[1:])
    stack = lambda xs: jax.tree_util.tree_map(lambda *a: jnp.stack(a), *xs)  # noqa: E731
    _, ss = jax.jit(jax.vmap(lambda x0, m: run(est, x0, m, DT)))(stack(x0s), stack(metas))
    R_hat, b_hat, P = np.asarray(ss.R), np.asarray(ss.b), np.asarray(ss.P)
    d_theta = Rotation.from_matrix(np.swapaxes(R_hat, -1, -2).reshape(-1, 3, 3) @ np.stack(Rs).reshape(-1, 3, 3))
    e = np.concatenate([d_theta.as_rotvec().reshape(N_RUNS, -1, 3), np.stack(bs) - b_hat], -1)
    nees = np.einsum("rti,rti->rt", e, np.linalg.solve(P, e[..., None])[..., 0])
    mean = nees.mean(0)
    lo, hi = chi2.ppf([0.025, 0.975], 6 * N_RUNS) / N_RUNS
    inside = np.mean((mean >= lo) & (mean <= hi))
    print(f"mean NEES {mean.mean():.3f} in [{lo:.3f}, {hi:.3f}] at {inside:.1%} of the periods")
    assert inside >= 0.9
    assert lo <= mean.mean() <= hi


@pytest.mark.parametrize("omega", [None, (1.0, 0.0, 0.0)])
def test_mekf_heading_holds_without_a_magnetometer(omega) -> None:
    """No magnetometer: the heading is unobserved (σ_ψ = σ_att0 = 1 rad), so from the true attitude it may only drift
    with the gyro's noise. Before the reset re-expressed P in the new body frame (mekf.reset_jacobian) the
    accelerometer updates moved it 13.7° in 2 s on a static vehicle; the tilt is held as before. 1 kHz, one IMU,
    static or rolling at 1 rad/s for the first second."""
    dt, T = 0.001, 2000
    w = None if omega is None else (lambda t: np.asarray(omega) * (t < 1.0))
    st = make_stream(T, dt, seed=5, omega=w, with_mag=False, mounts=np.eye(3)[None])
    xs, _ = run_jit(MEKF.make(), initial_state(np.eye(3)), st.meas, dt)
    R_hat = np.asarray(xs.R)
    yaw = lambda M: np.arctan2(M[..., 1, 0], M[..., 0, 0])  # noqa: E731
    heading = np.degrees(np.abs(np.angle(np.exp(1j * (yaw(R_hat) - yaw(st.R[1:]))))))
    assert heading.max() < 0.5, heading.max()
    assert np.degrees(angle_error(R_hat, st.R[1:])).max() < 1.0
