"""INDI (Smeur, Chu & de Croon 2016; Tal & Karaman 2021): the filter, the law, the 180° attitude test, batching,
gradients and the disturbance rejection that defines it."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from support import healthy

from quadctl import model, sim, so3, trajectory
from quadctl.controllers.adsc import ADSCGains
from quadctl.controllers.base import MAX_TILT, MIN_VERTICAL_ACCEL_G
from quadctl.controllers.indi import INDI, INDIGains, INDIState, LowPass2, shortest_error
from quadctl.controllers.lee import Lee, LeeGains
from quadctl.disturbances import Disturbances, TorqueDisturbance
from quadctl.model import QuadrotorParams, State
from quadctl.sensors import Sensors
from quadctl.trajectory import Reference

DT = 1e-3


@pytest.fixture(scope="module")
def indi(paper_params: QuadrotorParams) -> INDI:
    return INDI(gains=INDIGains.default(paper_params), nominal=paper_params)


# ------------------------------------------------------------------------- independent NumPy evaluations


def np_filter_step(y: np.ndarray, yd: np.ndarray, x: np.ndarray, w: float, z: float, h: float) -> tuple:
    """Backward Euler of ÿ = w²(x − y) − 2zwẏ, solved as a 2×2 linear system per channel."""
    A = np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]])
    M = np.eye(2) - h * A
    out = [np.linalg.solve(M, np.array([y[i], yd[i] + h * w * w * x[i]])) for i in range(len(x))]
    return np.array([o[0] for o in out]), np.array([o[1] for o in out])


def np_attitude_from_thrust(b3: np.ndarray, psi: float) -> np.ndarray:
    b1i = np.array([np.cos(psi), np.sin(psi), 0.0])
    b1 = b1i - b1i @ b3 * b3
    b1 /= np.linalg.norm(b1)
    return np.stack([b1, np.cross(b3, b1), b3], axis=1)


def np_safeguard(q: np.ndarray, g: float) -> np.ndarray:
    qz = max(q[2], MIN_VERTICAL_ACCEL_G * g)
    n = np.linalg.norm(q[:2])
    lim = qz * np.tan(float(MAX_TILT))
    return np.array([*(q[:2] * min(1.0, lim / n)), qz])


def test_filter_step_matches_the_linear_solve_and_settles(rng: np.random.Generator) -> None:
    w, z = 50.0, 0.7
    y, yd, x = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    f = LowPass2(y=jnp.asarray(y), y_dot=jnp.asarray(yd)).step(jnp.asarray(x), w, z, DT)
    y_ref, yd_ref = np_filter_step(y, yd, x, w, z, DT)
    np.testing.assert_allclose(np.asarray(f.y), y_ref, rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(np.asarray(f.y_dot), yd_ref, rtol=1e-13, atol=1e-13)
    # a ramp x = r t: after the transient y_dot → r (the filtered derivative), y lags by 2ζ/ω·r
    step = jax.jit(lambda f, x: f.step(x, w, z, DT))
    f, r = LowPass2.at_rest(jnp.zeros(1)), 3.0
    for k in range(1, 1001):
        f = step(f, jnp.array([r * k * DT]))
    np.testing.assert_allclose(float(f.y_dot[0]), r, rtol=1e-6)
    np.testing.assert_allclose(r * 1.0 - float(f.y[0]), 2 * z / w * r, rtol=2e-2)


@pytest.mark.parametrize("theta", [0.0, 1e-4, 0.5, 2.0, np.pi - 1e-3])
def test_attitude_error_is_2_sin_half_angle_times_axis(theta: float, rng: np.random.Generator) -> None:
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    R = Rotation.random(random_state=1).as_matrix()
    R_d = R @ Rotation.from_rotvec(theta * n).as_matrix()
    xi = jax.jit(shortest_error)(jnp.asarray(R), jnp.asarray(R_d))
    np.testing.assert_allclose(np.asarray(xi), 2.0 * np.sin(theta / 2.0) * n, atol=1e-12)


@pytest.mark.slow
def test_law_matches_an_independent_numpy_evaluation(indi: INDI, paper_params: QuadrotorParams) -> None:
    """One period from a filter state off equilibrium, at a small-error state (no safeguard or mixer limits)."""
    p, g = paper_params, indi.gains
    rng = np.random.default_rng(7)
    ref = Reference(
        p=jnp.array([0.1, -0.2, 2.0]),
        v=jnp.array([0.3, 0.1, 0.0]),
        a=jnp.array([0.2, -0.1, 0.1]),
        psi=jnp.asarray(0.3),
        R=jnp.eye(3),
        omega=jnp.zeros(3),
    )
    x = State(
        p=jnp.array([0.0, 0.0, 2.05]),
        v=jnp.array([0.2, 0.0, -0.1]),
        R=so3.exp(jnp.array([0.04, -0.03, 0.25])),
        omega=jnp.array([0.2, -0.1, 0.05]),
        Omega=jnp.array([72.0, 69.0, 71.0, 70.5]),
    )
    # adaptive (Smeur's LMS on): the fixed-effectiveness law is its μ_G = 0 case
    adaptive = dataclasses.replace(indi.gains, mu_G=jnp.array([0.3, 0.2, 0.1]), eps_G=jnp.asarray(0.02))
    indi = dataclasses.replace(indi, gains=adaptive)
    g = indi.gains
    cs0 = indi.init(x, ref)
    noisy = lambda f: LowPass2(y=f.y + 0.01 * rng.normal(size=f.y.shape), y_dot=0.3 * rng.normal(size=f.y.shape))  # noqa: E731
    cs = INDIState(
        omega=noisy(cs0.omega),
        u=LowPass2(y=cs0.u.y * (1 + 0.01 * rng.normal(size=4)), y_dot=10.0 * rng.normal(size=4)),
        v=noisy(cs0.v),
        thrust=noisy(cs0.thrust),
        R_d_prev=cs0.R_d_prev @ so3.exp(jnp.array([0.0, 0.0, 1e-3])),
        Omega_d=jnp.array([0.01, -0.02, 0.05]),
        G_scale=jnp.array([[0.9, 0.05, -0.02], [0.03, 1.1, 0.01], [-0.04, 0.02, 0.8]]),
        est_omega=noisy(cs0.est_omega),
        est_u=LowPass2(y=cs0.est_u.y + 5.0 * rng.normal(size=3), y_dot=10.0 * rng.normal(size=3)),
        est_gyro=noisy(cs0.est_gyro),
    )
    cmd, new = jax.jit(lambda x, ref, cs: indi.update(x, ref, cs, DT))(x, ref, cs)

    w, z = float(g.omega_f), float(g.zeta_f)
    npx = {k: np.asarray(getattr(x, k)) for k in ("p", "v", "R", "omega", "Omega")}
    J, l, Kb, Kd, m, grav = (np.asarray(p.J), float(p.l), float(p.K_b), float(p.K_d), float(p.m), float(p.g))
    Mu = np.array([[1, 1, 1, 1], [0, l, 0, -l], [-l, 0, l, 0], [1, -1, 1, -1]], dtype=float)
    _, wdot_f = np_filter_step(np.asarray(cs.omega.y), np.asarray(cs.omega.y_dot), npx["omega"], w, z, DT)
    u_f, _ = np_filter_step(np.asarray(cs.u.y), np.asarray(cs.u.y_dot), Mu @ npx["Omega"] ** 2, w, z, DT)
    _, a_f = np_filter_step(np.asarray(cs.v.y), np.asarray(cs.v.y_dot), npx["v"], w, z, DT)
    s = Kb / m * np.sum(npx["Omega"] ** 2) * npx["R"][:, 2]
    t_f, _ = np_filter_step(np.asarray(cs.thrust.y), np.asarray(cs.thrust.y_dot), s, w, z, DT)
    a_c = (
        np.asarray(ref.a)
        - np.asarray(g.k_x) * (npx["p"] - np.asarray(ref.p))
        - np.asarray(g.k_v) * (npx["v"] - np.asarray(ref.v))
    )
    tau_c = np_safeguard(t_f + a_c - a_f, grav)
    R_d = np_attitude_from_thrust(tau_c / np.linalg.norm(tau_c), float(ref.psi))
    u_v = m * tau_c @ npx["R"][:, 2] / Kb
    raw = Rotation.from_matrix(np.asarray(cs.R_d_prev).T @ R_d).as_rotvec() / DT
    tau = float(g.tau_Omega_d)
    Omega_d = (tau * np.asarray(cs.Omega_d) + DT * raw) / (tau + DT)
    phi = Rotation.from_matrix(npx["R"].T @ R_d).as_rotvec()
    th = np.linalg.norm(phi)
    xi = 2 * np.sin(th / 2) * phi / th
    omega_c = npx["R"].T @ R_d @ Omega_d + np.asarray(g.K_xi) * xi
    nu = np.asarray(g.K_Omega) * (omega_c - npx["omega"])
    B = np.array([Kb, Kb, Kb * Kd])
    # Smeur's LMS on the H_G-filtered increments, normalised, projected
    wG = float(g.omega_G)
    _, wdot_G = np_filter_step(np.asarray(cs.est_omega.y), np.asarray(cs.est_omega.y_dot), npx["omega"], wG, z, DT)
    u_G, _ = np_filter_step(np.asarray(cs.est_u.y), np.asarray(cs.est_u.y_dot), (Mu @ npx["Omega"] ** 2)[1:], wG, z, DT)
    G0 = np.linalg.inv(J) @ np.diag(B)
    S = np.asarray(cs.G_scale)
    phi_G = G0 @ (u_G - np.asarray(cs.est_u.y))
    c = -np.linalg.solve(J, np.cross(npx["omega"], J @ npx["omega"]))  # the nominal gyroscopic acceleration
    c_G, _ = np_filter_step(np.asarray(cs.est_gyro.y), np.asarray(cs.est_gyro.y_dot), c, wG, z, DT)
    err = S @ phi_G - ((wdot_G - np.asarray(cs.est_omega.y_dot)) - (c_G - np.asarray(cs.est_gyro.y)))
    mu, eps, bound = np.asarray(g.mu_G), float(g.eps_G), float(g.G_bound)
    S_new = S - np.outer(mu * err, phi_G) / (eps**2 + phi_G @ phi_G)
    off = 1 - 1 / bound
    s_hat = np.where(np.eye(3, dtype=bool), np.clip(S_new, 1 / bound, bound), np.clip(S_new, -off, off))
    assert np.all(np.abs(s_hat - S) > 1e-8)  # the step moved every element, none at a bound
    u_w = u_f[1:] + J @ np.linalg.solve(s_hat, nu - wdot_f) / B

    np.testing.assert_allclose(np.asarray(cmd.R_c), R_d, atol=1e-12)
    np.testing.assert_allclose(np.asarray(cmd.u), np.concatenate([[u_v], u_w]), rtol=1e-10)
    np.testing.assert_allclose(np.asarray(new.Omega_d), Omega_d, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.asarray(new.G_scale), s_hat, rtol=1e-12)
    assert float(cmd.internals["fallback"]) == 0.0


@pytest.mark.slow
def test_at_rest_on_the_reference_the_command_is_the_measured_hover(indi: INDI, paper_params: QuadrotorParams) -> None:
    ref = Reference.hold(jnp.array([1.0, 2.0, 3.0]), psi=0.7)
    x = State.hover(paper_params, position=ref.p, R=so3.rot_z(jnp.asarray(0.7)))
    cmd, _ = jax.jit(lambda x, ref: indi.update(x, ref, indi.init(x, ref), DT))(x, ref)
    np.testing.assert_allclose(np.asarray(cmd.omega_cmd), float(model.hover_speed(paper_params)), rtol=1e-12)


def test_matched_gains_follow_the_adsc_bandwidth(paper_params: QuadrotorParams) -> None:
    a = ADSCGains.default()
    g = INDIGains.matched(a, paper_params)
    np.testing.assert_allclose(g.k_x, np.asarray(a.K_p) * np.asarray(a.Lambda_p))
    np.testing.assert_allclose(g.k_v, np.asarray(a.K_p) + np.asarray(a.Lambda_p))
    np.testing.assert_allclose(g.K_xi, a.K_R)
    np.testing.assert_allclose(g.K_Omega, a.K_omega)
    t = INDIGains.matched(ADSCGains.testbed(), paper_params)  # follows its argument
    np.testing.assert_allclose(t.K_Omega, ADSCGains.testbed().K_omega)


@pytest.mark.slow
def test_batched_update_equals_single_and_gradients_are_finite(indi: INDI, paper_params: QuadrotorParams) -> None:
    """vmap over 3 states of a 20-period scan == each alone (1e-10); d(loss)/d(gains) finite and non-zero."""
    ref = Reference.hold(jnp.array([0.3, -0.2, 1.0]), psi=0.4)
    xs = [
        State.hover(paper_params, R=so3.exp(jnp.array(r)))
        for r in ([0.3, -0.2, 0.1], [0.0, 2.5, 0.0], [1.0, 1.0, -1.0])
    ]

    def run(gains: INDIGains, x: State) -> jax.Array:
        c = INDI(gains=gains, nominal=paper_params)

        def body(cs: INDIState, _: None) -> tuple[INDIState, jax.Array]:
            cmd, cs = c.update(x, ref, cs, DT)
            return cs, cmd.u

        return jax.lax.scan(body, c.init(x, ref), None, length=20)[1]

    single = jax.jit(run)
    batch = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *xs)
    us = jax.jit(jax.vmap(run, in_axes=(None, 0)))(indi.gains, batch)
    for i, x in enumerate(xs):
        np.testing.assert_allclose(np.asarray(us[i]), np.asarray(single(indi.gains, x)), rtol=1e-10, atol=1e-10)
    grads = jax.jit(jax.grad(lambda g: jnp.sum(run(g, xs[0])[:, 1:] ** 2) * 1e-8))(indi.gains)
    assert all(bool(jnp.all(jnp.isfinite(leaf))) for leaf in jax.tree_util.tree_leaves(grads))
    assert float(jnp.abs(grads.K_Omega).sum()) > 0.0 and float(jnp.abs(grads.omega_f)) > 0.0


# ------------------------------------------------------------------------------------- closed loops


def hold_identity(duration: float) -> trajectory.AttitudePulses:
    f = lambda v: jnp.asarray(v, dtype=float)  # noqa: E731
    return trajectory.AttitudePulses(
        amplitude=f([0.0, 0.0, 0.0]),
        half_period=f([1.0, 1.0, 1.0]),
        start=f([1e9] * 3),
        point=f([0.0] * 3),
        duration=duration,
    )


@pytest.mark.slow
def test_180_degree_attitude_errors_settle(indi: INDI, paper_params: QuadrotorParams) -> None:
    """Upside down (180° about x, y, z) and 179° about a tilted axis, commanded level: settles within 3 s."""
    starts = jnp.stack(
        [
            so3.rot_x(jnp.pi),
            so3.rot_y(jnp.pi),
            so3.rot_z(jnp.pi),
            so3.exp(jnp.deg2rad(179.0) * jnp.array([0.6, 0.8, 0.0])),
        ]
    )
    plant = sim.Plant.ideal(paper_params, attitude_only=True)
    timing = sim.Timing.make(3.0)

    def one(R: jax.Array) -> tuple[jax.Array, jax.Array]:
        x0 = State(
            p=jnp.zeros(3), v=jnp.zeros(3), R=R, omega=jnp.zeros(3), Omega=jnp.full(4, model.hover_speed(paper_params))
        )
        carry, _ = sim.rollout(indi, plant, hold_identity(3.0), x0, jax.random.PRNGKey(0), timing, record=False)
        return so3.angle(carry.x.R), carry.status

    err, status = jax.jit(jax.vmap(one))(starts)
    assert np.all(np.asarray(status) == sim.ExitStatus.COMPLETED)
    assert np.degrees(np.asarray(err)).max() < 0.5


@pytest.mark.slow
def test_step_torque_is_rejected_faster_than_by_lee(paper_params: QuadrotorParams) -> None:
    """A 0.1 N m roll / −0.05 N m yaw torque step at hover: Lee (no integral action) keeps e = d/k_R; INDI drives
    the error to zero through the measured angular acceleration (its defining property)."""
    d = jnp.array([0.1, 0.0, -0.05])
    step = TorqueDisturbance(bias=d, amp=jnp.zeros(3), freq=jnp.zeros(3), phase=jnp.zeros(3))
    dist = dataclasses.replace(Disturbances.none(), torque=step)
    plant = sim.Plant(params=paper_params, dist=dist, sensors=Sensors.none(), attitude_only=True)
    x0 = State.hover(paper_params)
    timing = sim.Timing.make(2.0)
    ctrls = {
        "indi": INDI(gains=INDIGains.default(paper_params), nominal=paper_params),
        "lee": Lee(gains=LeeGains.default(paper_params), nominal=paper_params),
    }
    err = {}
    for name, c in ctrls.items():
        carry, rec = sim.run(c, plant, hold_identity(2.0), x0, timing)
        assert healthy(carry.status)
        err[name] = np.degrees(np.asarray(jax.vmap(so3.angle)(jnp.asarray(rec["x"].R))))
    t = np.arange(err["lee"].size) * 1e-3
    late = t > 1.5
    k_R = np.asarray(LeeGains.default(paper_params).k_R)
    lee_steady = np.degrees(np.linalg.norm(np.arcsin(np.asarray(d) / k_R)))  # e_R = sin θ n = d/k_R
    assert err["lee"][late].mean() == pytest.approx(lee_steady, rel=0.1)  # Lee keeps its offset
    assert err["indi"][late].max() < 0.05 * err["lee"][late].mean()  # INDI rejects it
    assert err["indi"].max() < err["lee"].max()  # and never deviates as far


@pytest.mark.slow
def test_short_mission_tracking(indi: INDI, paper_params: QuadrotorParams) -> None:
    from support import short_mission

    carry, rec = sim.run(
        indi, sim.Plant.ideal(paper_params), short_mission(), State.hover(paper_params), sim.Timing.make(20.0)
    )
    assert int(carry.status) in (sim.ExitStatus.RUNNING, sim.ExitStatus.COMPLETED)
    err = np.linalg.norm(rec["x"].p - rec["ref"].p, axis=1)
    assert np.sqrt(np.mean(err**2)) < 0.01
    assert err.max() < 0.03


@pytest.mark.slow
def test_adaptive_indi_learns_the_true_effectiveness() -> None:
    """Smeur's LMS (μ_G = 0.3) on Table 4's uncertain plant: Ŝ converges to the true G G0⁻¹ (K_b 0.9×, J 1.25×
    with products of inertia: 0.72 on roll and pitch, 0.86 on yaw)."""
    import warnings

    from quadctl.experiments.common import simulate
    from quadctl.scenarios import load_scenario

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the paper's inertia (E22)
        sc = load_scenario("paper-table4")
    nom, true = sc.nominal, sc.plant.params
    G0 = np.linalg.solve(np.asarray(nom.J), np.diag(np.asarray(model.input_gains(nom))))
    S_true = np.linalg.solve(np.asarray(true.J), np.diag(np.asarray(model.input_gains(true)))) @ np.linalg.inv(G0)
    r = simulate(sc, "indi", overrides={"mu_G": np.full(3, 0.3)})
    S = np.asarray(r.internals["G_scale"])
    assert r.status.name == "COMPLETED"
    S_end = S[-len(S) // 6 :].mean(axis=0)  # the last 4 s
    np.testing.assert_allclose(np.diag(S_end), np.diag(S_true), rtol=0.04)
    np.testing.assert_allclose(S_end, S_true, atol=0.05)
    assert np.abs(np.diag(S[0]) - 1).max() < 0.05 and np.abs(np.diag(S_end) - 1).min() > 0.1  # it moved


def test_without_adaptation_the_law_is_the_fixed_effectiveness_indi(paper_params: QuadrotorParams) -> None:
    """μ_G = 0 (the matched and default gains): Ŝ stays I exactly and the increment equals the fixed-G law bit for
    bit, so every experiment flown before the LMS existed is unchanged."""
    from quadctl.controllers.indi import indi_torque_input, lms_effectiveness, nominal_effectiveness

    rng = np.random.default_rng(3)
    du, dw, nu, wdot, uf = (jnp.asarray(rng.normal(size=3) * s) for s in (50.0, 2.0, 5.0, 5.0, 300.0))
    S = lms_effectiveness(jnp.eye(3), du, dw, nominal_effectiveness(paper_params), jnp.zeros(3), 0.5, 2.0)
    assert np.array_equal(np.asarray(S), np.eye(3))
    fixed = indi_torque_input(uf, nu, wdot, paper_params)
    assert np.array_equal(np.asarray(indi_torque_input(uf, nu, wdot, paper_params, S)), np.asarray(fixed))
