"""The simulator: exact solutions (free fall, hover), conservation laws, RK4 order, SO(3) drift, zero-order
hold, rate validation, exit statuses and ground contact."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import Array
from support import OpenLoop, at_rest, healthy

from quadctl import model, sim, so3
from quadctl.controllers.registry import make_controller
from quadctl.errors import ConfigError
from quadctl.model import QuadrotorParams, State
from quadctl.scenarios import load_scenario
from quadctl.sensors import Sensors
from quadctl.trajectory import Hover

#: Tolerance of solutions that RK4 reproduces exactly (polynomials of degree ≤ 4 in t) [m, m/s].
EXACT_TOL = 1e-9
#: Tolerance of the hover equilibrium (only thrust round-off acts) [m, m/s, rad/s].
HOVER_TOL = 1e-12
#: Relative drift of kinetic energy and angular momentum over 100 s of torque-free tumbling at dt = 1 ms.
CONSERVATION_TOL = 1e-10
#: Largest ‖RᵀR − I‖ allowed after 10⁶ steps.
SO3_DRIFT_TOL = 1e-12

#: One simulated second at the default 1 kHz physics and control rates (shared so it compiles once).
TIMING = sim.Timing.make(1.0)
TRAJ = Hover(point=jnp.zeros(3), psi=jnp.asarray(0.0))
KEY = jax.random.PRNGKey(0)

Rollout = Callable[..., tuple[sim.Carry, dict[str, Any] | None]]


@pytest.fixture(scope="module")
def zero_min(paper_params_factory: Callable[..., QuadrotorParams]) -> QuadrotorParams:
    """Paper plant whose rotors may stop (Ω_min = 0), with the physical I_zz = 0.02."""
    return paper_params_factory(I_zz=0.02, omega_min=0.0)


def run_open_loop(
    rollout_jit: Rollout,
    params: QuadrotorParams,
    omega: Any,
    x0: State,
    timing: sim.Timing = TIMING,
    plant: sim.Plant | None = None,
    controller: OpenLoop | None = None,
) -> tuple[sim.Carry, dict[str, Any]]:
    plant = sim.Plant.ideal(params) if plant is None else plant
    ctrl = OpenLoop.constant(omega, params) if controller is None else controller
    carry, rec = rollout_jit(ctrl, plant, TRAJ, x0, KEY, timing, True)
    return carry, jax.tree_util.tree_map(np.asarray, rec)


# ------------------------------------------------------------------------------------- exact solutions


@pytest.mark.slow
def test_free_fall_is_exact(rollout_jit: Rollout, zero_min: QuadrotorParams) -> None:
    z0, g = 100.0, float(zero_min.g)
    carry, rec = run_open_loop(rollout_jit, zero_min, 0.0, at_rest(zero_min, [1.0, -2.0, z0]))
    t = rec["t"]
    assert healthy(carry.status)
    np.testing.assert_allclose(t, np.arange(TIMING.n_steps) * TIMING.control_dt, atol=1e-12)
    np.testing.assert_allclose(rec["x"].p[:, 2], z0 - 0.5 * g * t**2, rtol=0.0, atol=EXACT_TOL)
    np.testing.assert_allclose(rec["x"].v[:, 2], -g * t, rtol=0.0, atol=EXACT_TOL)
    np.testing.assert_allclose(rec["x"].p[:, :2], np.broadcast_to([1.0, -2.0], (t.size, 2)), atol=0.0)
    np.testing.assert_allclose(carry.x.p[2], z0 - 0.5 * g * 1.0**2, atol=EXACT_TOL)
    np.testing.assert_array_equal(carry.x.R, np.eye(3))


def test_hover_is_an_exact_equilibrium(rollout_jit: Rollout, paper_params: QuadrotorParams) -> None:
    p = paper_params
    x0 = State.hover(p, position=jnp.array([0.5, -1.0, 5.0]))
    carry, rec = run_open_loop(rollout_jit, p, model.hover_speed(p), x0)
    assert healthy(carry.status)
    for field in ("p", "v", "omega"):
        np.testing.assert_allclose(getattr(carry.x, field), getattr(x0, field), rtol=0.0, atol=HOVER_TOL)
    np.testing.assert_allclose(carry.x.R, np.eye(3), rtol=0.0, atol=HOVER_TOL)
    np.testing.assert_allclose(rec["x"].p, np.broadcast_to(x0.p, rec["x"].p.shape), rtol=0.0, atol=HOVER_TOL)


def test_thrust_above_weight_climbs_exactly(rollout_jit: Rollout, paper_params: QuadrotorParams) -> None:
    """Constant rotor speed Ω: z(t) = z0 + (4 K_b Ω²/m − g) t²/2."""
    p = paper_params
    Om = 1.1 * float(model.hover_speed(p))
    _, rec = run_open_loop(rollout_jit, p, Om, State.hover(p, position=jnp.array([0.0, 0.0, 1.0])))
    a = 4 * float(p.K_b) * Om**2 / float(p.m) - float(p.g)
    t = rec["t"]
    np.testing.assert_allclose(rec["x"].p[:, 2], 1.0 + 0.5 * a * t**2, atol=EXACT_TOL)


# ------------------------------------------------------------------------------------- rigid body only


@jax.jit
def _rk4_loop(x: State, plant: sim.Plant, n: Array, dt: Array) -> State:
    return jax.lax.fori_loop(0, n, lambda i, y: sim.rk4_step(i * dt, y, jnp.zeros(4), plant, dt), x)


def _tumbling_plant() -> tuple[sim.Plant, QuadrotorParams]:
    J = np.array([[0.012, 0.001, -0.0005], [0.001, 0.015, 0.0008], [-0.0005, 0.0008, 0.02]])
    p = model.make_params(m=1.0, J=J, K_b=5e-4, K_d=0.1, l=0.5, omega_min=0.0, omega_max=110.0)
    return sim.Plant.ideal(p, attitude_only=True), p


def _tumbling_state() -> State:
    return State(
        p=jnp.zeros(3),
        v=jnp.zeros(3),
        R=so3.exp(jnp.array([0.3, -0.2, 0.5])),
        omega=jnp.array([1.0, -2.0, 3.0]),
        Omega=jnp.zeros(4),
    )


@pytest.mark.slow
def test_torque_free_rotation_conserves_energy_and_momentum() -> None:
    """Non-diagonal J, no torque: ½ωᵀJω and the inertial angular momentum R J ω are constant over 100 s."""
    plant, p = _tumbling_plant()
    J = np.asarray(p.J)
    x0 = _tumbling_state()
    y = _rk4_loop(x0, plant, jnp.asarray(100_000), jnp.asarray(1e-3))

    def energy(x: State) -> float:
        w = np.asarray(x.omega)
        return 0.5 * w @ J @ w

    def momentum(x: State) -> np.ndarray:
        return np.asarray(x.R) @ J @ np.asarray(x.omega)

    # the body rate really moved (not a trivial steady spin)
    assert np.linalg.norm(np.asarray(y.omega) - np.asarray(x0.omega)) > 0.1
    np.testing.assert_allclose(energy(y), energy(x0), rtol=CONSERVATION_TOL)
    np.testing.assert_allclose(
        momentum(y), momentum(x0), rtol=0.0, atol=CONSERVATION_TOL * np.linalg.norm(momentum(x0))
    )
    np.testing.assert_array_equal(y.p, x0.p)  # attitude_only freezes the translation


def test_rk4_is_fourth_order_on_constant_rate_rotation() -> None:
    """R(t) = R0 exp(t ω^) for isotropic J; errors at dt = 0.02, 0.01, 0.005 shrink by ≈ 16 per halving."""
    p = model.make_params(m=1.0, J=0.01 * np.eye(3), K_b=5e-4, K_d=0.1, l=0.5, omega_min=0.0, omega_max=110.0)
    plant = sim.Plant.ideal(p, attitude_only=True)
    x0 = _tumbling_state()
    T = 1.0
    exact = np.asarray(x0.R @ so3.exp(T * x0.omega))
    errs = []
    for dt in (0.02, 0.01, 0.005):
        y = _rk4_loop(x0, plant, jnp.asarray(round(T / dt)), jnp.asarray(dt))
        errs.append(np.abs(np.asarray(y.R) - exact).max())
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert errs[-1] > 1e-11  # still far above round-off, so the ratio measures truncation error
    np.testing.assert_allclose(ratios, 16.0, rtol=0.05)
    orders = np.log2(ratios)
    assert np.all(np.abs(orders - 4.0) < 0.1)


@pytest.mark.slow
def test_attitude_stays_on_so3_for_a_million_steps() -> None:
    plant, _ = _tumbling_plant()
    y = _rk4_loop(_tumbling_state(), plant, jnp.asarray(1_000_000), jnp.asarray(1e-3))
    assert float(so3.orthogonality_error(y.R)) < SO3_DRIFT_TOL
    np.testing.assert_allclose(np.linalg.det(np.asarray(y.R)), 1.0, atol=SO3_DRIFT_TOL)


# ------------------------------------------------------------------------------------------ rates, ZOH


@pytest.mark.slow
def test_zero_order_hold_holds_command_for_n_sub_steps(rollout_jit: Rollout, paper_params: QuadrotorParams) -> None:
    """control_dt = 10 dt: one controller call per 10 physics steps, its command held over all of them.

    The rotor command ramps every period; with the command constant over a period, the climb rate changes by
    exactly (4 K_b Ω_k²/m − g)·control_dt in period k.
    """
    p = paper_params
    timing = sim.Timing.make(0.5, dt=1e-3, control_dt=1e-2)
    assert timing.n_sub == 10 and timing.n_steps == 50
    Om_h = float(model.hover_speed(p))
    ctrl = OpenLoop(
        omega0=jnp.full(4, Om_h), omega1=jnp.full(4, Om_h), k_switch=jnp.asarray(0), ramp=jnp.full(4, 0.5), nominal=p
    )
    carry, rec = run_open_loop(
        rollout_jit, p, 0.0, State.hover(p, position=jnp.array([0.0, 0.0, 5.0])), timing=timing, controller=ctrl
    )
    assert int(carry.cstate) == timing.n_steps  # one update per control period
    np.testing.assert_allclose(rec["t"], np.arange(50) * 1e-2, atol=1e-12)
    Om_k = rec["cmd"].omega_cmd[:, 0]
    np.testing.assert_allclose(Om_k, Om_h + 0.5 * np.arange(50), rtol=1e-15)
    a_k = 4 * float(p.K_b) * Om_k**2 / float(p.m) - float(p.g)
    dv = np.diff(np.concatenate([rec["x"].v[:, 2], [carry.x.v[2]]]))
    np.testing.assert_allclose(dv, a_k * timing.control_dt, rtol=0.0, atol=1e-12)
    # without motor lag the rotor state equals the previous period's command
    np.testing.assert_allclose(rec["x"].Omega[1:, 0], Om_k[:-1], rtol=1e-15)


def test_timing_make_validates_rates() -> None:
    t = sim.Timing.make(2.0, dt=1e-3, control_dt=1e-2)
    assert (t.n_sub, t.n_steps) == (10, 200)
    np.testing.assert_allclose(t.control_dt, 1e-2, rtol=1e-15)
    with pytest.raises(ConfigError, match=r"sim\.dt.*must be ≤ sim\.control_dt.*and divide it"):
        sim.Timing.make(1.0, dt=3e-3, control_dt=1e-2)
    with pytest.raises(ConfigError, match=r"sim\.dt"):
        sim.Timing.make(1.0, dt=2e-2, control_dt=1e-2)
    with pytest.raises(ConfigError, match=r"sim\.dt"):
        sim.Timing.make(1.0, dt=0.0)
    with pytest.raises(ConfigError, match=r"sim\.control_dt"):
        sim.Timing.make(1.0, control_dt=-1.0)
    with pytest.raises(ConfigError, match=r"duration"):
        sim.Timing.make(float("inf"))


# --------------------------------------------------------------------------------------- exit statuses


@pytest.mark.slow
def test_nan_command_stops_with_nan_status_and_keeps_data(paper_params: QuadrotorParams) -> None:
    """A controller that starts emitting NaN at period 300: status NAN at t = 0.301 s, earlier data kept."""
    p = paper_params
    x0 = State.hover(p, position=jnp.array([0.0, 0.0, 5.0]))
    Om_h = float(model.hover_speed(p))
    ctrl = OpenLoop.step(Om_h, float("nan"), 300, p)
    carry, rec = sim.run(ctrl, sim.Plant.ideal(p), TRAJ, x0, TIMING, chunk_seconds=0.2)
    assert int(carry.status) == sim.ExitStatus.NAN
    np.testing.assert_allclose(float(carry.t_event), 0.301, atol=1e-12)
    # records run up to and including the failing period, all with finite states
    assert rec["t"].shape == (301,)
    assert np.all(rec["status"][:300] == sim.ExitStatus.RUNNING) and rec["status"][300] == sim.ExitStatus.NAN
    for leaf in jax.tree_util.tree_leaves(rec["x"]):
        assert np.all(np.isfinite(leaf))
    assert np.isnan(rec["cmd"].omega_cmd[300]).all()
    # the final state is the last healthy one (the hover state)
    for field in ("p", "v", "R", "omega", "Omega"):
        np.testing.assert_allclose(getattr(carry.x, field), getattr(x0, field), atol=HOVER_TOL)


def test_state_is_frozen_after_the_event(rollout_jit: Rollout, paper_params: QuadrotorParams) -> None:
    p = paper_params
    x0 = State.hover(p, position=jnp.array([0.0, 0.0, 5.0]))
    ctrl = OpenLoop.step(float(model.hover_speed(p)), float("nan"), 300, p)
    carry, rec = run_open_loop(rollout_jit, p, 0.0, x0, controller=ctrl)
    assert int(carry.status) == sim.ExitStatus.NAN
    assert np.all(rec["status"][300:] == sim.ExitStatus.NAN)
    np.testing.assert_array_equal(rec["x"].p[301:], np.broadcast_to(rec["x"].p[300], (699, 3)))
    assert int(carry.cstate) == 300  # the controller state is frozen too


def test_full_pitch_torque_diverges_on_body_rate(rollout_jit: Rollout, paper_params: QuadrotorParams) -> None:
    """Rotor 1 at Ω_max, rotor 3 at Ω_min, rotors 2 and 4 at √((Ω_max² + Ω_min²)/2) (no roll or yaw torque):
    τ_q = −l K_b (Ω_max² − Ω_min²) = −3 N m with thrust 1.24 m g, so |ω_y| = 300 t rad/s passes
    MAX_RATE = 200 rad/s at t = 2/3 s, long before the vehicle gets near the ground."""
    p = paper_params
    wmax, wmin = float(p.omega_max), float(p.omega_min)
    wmid = math.sqrt(0.5 * (wmax**2 + wmin**2))
    carry, rec = run_open_loop(
        rollout_jit, p, jnp.array([wmax, wmid, wmin, wmid]), State.hover(p, position=jnp.array([0.0, 0.0, 50.0]))
    )
    assert int(carry.status) == sim.ExitStatus.DIVERGED
    alpha = float(p.l * p.K_b * (wmax**2 - wmin**2) / p.J[1, 1])
    t_cross = sim.MAX_RATE / alpha
    assert t_cross < float(carry.t_event) <= t_cross + 2 * TIMING.control_dt
    # the vehicle is flipping: pure −y rate, many turns, still high in the air
    w = rec["x"].omega[-1]
    assert w[1] < -0.9 * sim.MAX_RATE and abs(w[0]) < 1e-9 and abs(w[2]) < 1e-9
    assert float(carry.x.p[2]) > 40.0


def test_falling_fast_onto_the_ground_crashes(rollout_jit: Rollout, paper_params: QuadrotorParams) -> None:
    p = paper_params
    wmin = float(p.omega_min)
    carry, _ = run_open_loop(rollout_jit, p, wmin, at_rest(p, [0.0, 0.0, 2.0], wmin))
    assert int(carry.status) == sim.ExitStatus.CRASHED
    a = float(p.g) - 4 * float(p.K_b) * wmin**2 / float(p.m)
    t_hit = math.sqrt(2 * 2.0 / a)
    assert t_hit < float(carry.t_event) <= t_hit + 2 * TIMING.control_dt


def test_landing_upside_down_crashes(rollout_jit: Rollout, paper_params: QuadrotorParams) -> None:
    """A slow touch-down (< CRASH_SPEED) is still a crash when the vehicle is inverted."""
    p = paper_params
    wmin = float(p.omega_min)
    carry, _ = run_open_loop(rollout_jit, p, wmin, at_rest(p, [0.0, 0.0, 0.05], wmin, R=so3.rot_x(jnp.pi)))
    assert int(carry.status) == sim.ExitStatus.CRASHED
    assert float(carry.t_event) < 0.2


def test_ground_holds_vehicle_with_low_thrust(rollout_jit: Rollout, paper_params: QuadrotorParams) -> None:
    p = paper_params
    Om = 0.9 * float(model.hover_speed(p))  # thrust 0.81 m g
    carry, rec = run_open_loop(rollout_jit, p, Om, at_rest(p, [1.0, 2.0, 0.0], Om))
    assert healthy(carry.status)
    np.testing.assert_array_equal(rec["x"].p, np.broadcast_to([1.0, 2.0, 0.0], rec["x"].p.shape))
    np.testing.assert_array_equal(carry.x.v, np.zeros(3))
    # more thrust than weight lifts off
    carry2, _ = run_open_loop(rollout_jit, p, 1.05 * float(model.hover_speed(p)), at_rest(p, [0.0, 0.0, 0.0]))
    assert float(carry2.x.p[2]) > 0.0 and float(carry2.x.v[2]) > 0.0


@pytest.mark.slow
def test_vmap_rollout_equals_single_runs(paper_params: QuadrotorParams) -> None:
    """A batch of vehicles (different masses and start heights) equals the loop of single runs."""
    p = paper_params
    timing = sim.Timing.make(0.2)
    masses = jnp.array([0.9, 1.0, 1.1])
    z0 = jnp.array([1.0, 3.0, 5.0])
    Om = 1.02 * float(model.hover_speed(p))

    def one(m: Array, z: Array) -> tuple[sim.Carry, Any]:
        pm = p.with_(m=m)
        x0 = State.hover(p, position=jnp.stack([0.0, 0.0, z]))
        return sim.rollout(OpenLoop.constant(Om, p), sim.Plant.ideal(pm), TRAJ, x0, KEY, timing, record=False)

    batch, _ = jax.jit(jax.vmap(one))(masses, z0)
    single = jax.jit(one)
    for i in range(3):
        ci, _ = single(masses[i], z0[i])
        np.testing.assert_allclose(batch.x.p[i], ci.x.p, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(batch.x.v[i], ci.x.v, rtol=1e-14, atol=1e-14)
    # heavier vehicles climb less
    assert np.all(np.diff(np.asarray(batch.x.p[:, 2] - z0)) < 0)


@pytest.mark.slow
def test_noise_drawn_in_blocks_equals_one_draw_per_period() -> None:
    """scan_periods draws NOISE_BLOCK periods at once; the numbers must be those of one draw per period, so the
    run does not depend on how it is blocked or chunked."""
    s = Sensors.make(sigma_p=0.01, sigma_v=0.02, sigma_R=0.003, sigma_gyro=0.01)
    key = jax.random.PRNGKey(7)
    block = np.asarray(s.noise_block(key, jnp.asarray(5, dtype=jnp.int32), 40))
    single = np.stack([np.asarray(s.noise(key, jnp.asarray(k, dtype=jnp.int32))) for k in range(5, 45)])
    np.testing.assert_array_equal(block, single)


@pytest.mark.parametrize(("n", "block"), [(1000, 125), (20000, 125), (500, 125), (100, 100), (1, 1), (257, 128)])
def test_noise_blocks_divide_the_scan_when_they_can(n: int, block: int) -> None:
    """A scan of n periods draws its noise in blocks that divide n (one copy of the step in the compiled program),
    unless n's largest divisor up to NOISE_BLOCK is below NOISE_BLOCK_MIN (257 is prime: blocks of 128 and a rest)."""
    m = sim.noise_block_size(n)
    assert m == block and m <= sim.NOISE_BLOCK
    assert n % m == 0 or m == sim.NOISE_BLOCK


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::quadctl.errors.NonPhysicalInertiaWarning")
def test_noisy_run_is_independent_of_chunking() -> None:
    """A noisy run gives bit-identical states whether it runs in 1 s chunks (sim.run) or in one scan."""
    sc = load_scenario("hover").with_options(duration=0.4)
    plant = dataclasses.replace(sc.plant, sensors=Sensors.make(sigma_p=0.01, sigma_gyro=0.01))
    ctrl = make_controller("adsc", sc.nominal)
    whole, _ = sim.rollout(ctrl, plant, sc.trajectory, sc.x0, jax.random.PRNGKey(3), sc.timing, record=False)
    chunked, _ = sim.run(ctrl, plant, sc.trajectory, sc.x0, sc.timing, seed=3, chunk_seconds=0.15)
    np.testing.assert_array_equal(np.asarray(whole.x.p), np.asarray(chunked.x.p))
    np.testing.assert_array_equal(np.asarray(whole.x.R), np.asarray(chunked.x.R))


# ------------------------------------------------------------------------------------- the step functions


_rk4_jit = jax.jit(sim.rk4_step, static_argnames=("dt",))
_physics_jit = jax.jit(sim.physics_step, static_argnames=("dt",))


@pytest.mark.slow
def test_rk4_step_flies_the_command_it_is_given(paper_params: QuadrotorParams) -> None:
    """Without a motor lag the rotors turn at Ω_cmd over the step, whatever Ω the state holds; with one, Ω
    follows Ω_cmd from the state's Ω through Ω̇ = (Ω_cmd − Ω)/τ_m."""
    p, dt = paper_params, 1e-3
    w_h = float(model.hover_speed(p))
    x = at_rest(p, [0.0, 0.0, 5.0], Omega=0.0)  # rotors stopped in the state
    cmd = jnp.full(4, w_h)
    y = _rk4_jit(jnp.asarray(0.0), x, cmd, sim.Plant.ideal(p), dt)
    np.testing.assert_array_equal(y.Omega, cmd)
    assert abs(float(y.v[2])) < 1e-12  # hover thrust: no free fall (−g·dt = −9.8e-3 m/s)
    tau_m = 0.05
    lag = sim.Plant.ideal(p)
    lag = dataclasses.replace(lag, dist=dataclasses.replace(lag.dist, tau_m=jnp.asarray(tau_m)))
    y = _rk4_jit(jnp.asarray(0.0), x, cmd, lag, dt)
    h = dt / tau_m  # RK4 of Ω̇ = (Ω_cmd − Ω)/τ_m from Ω = 0: Ω_cmd (h − h²/2 + h³/6 − h⁴/24), exactly
    np.testing.assert_allclose(y.Omega, w_h * (h - h**2 / 2 + h**3 / 6 - h**4 / 24), rtol=1e-12)
    assert float(y.v[2]) < -0.9 * float(p.g) * dt  # the lagging rotors barely push yet


@pytest.mark.slow
def test_ground_contact_can_be_switched_off(paper_params: QuadrotorParams) -> None:
    p, dt = paper_params, 1e-3
    wmin = float(p.omega_min)
    x = State(
        p=jnp.array([0.0, 0.0, 0.001]),
        v=jnp.array([1.0, 0.0, -3.0]),
        R=jnp.eye(3),
        omega=jnp.zeros(3),
        Omega=jnp.full(4, wmin),
    )
    cmd = jnp.full(4, wmin)
    assert sim.Plant.ideal(p).ground_contact  # the default is unchanged
    y, crash = _physics_jit(jnp.asarray(0.0), x, cmd, sim.Plant.ideal(p), dt)
    assert bool(crash) and float(y.p[2]) == 0.0 and float(y.v[0]) == 0.0  # hit the ground at 3 m/s
    y, crash = _physics_jit(jnp.asarray(0.0), x, cmd, sim.Plant.ideal(p, ground_contact=False), dt)
    assert not bool(crash) and float(y.p[2]) < 0.0 and float(y.v[2]) < -3.0 and float(y.v[0]) == 1.0
