"""The middleware-free node cores (no ROS needed): ESC path, input checks, hold-and-recover, the watchdog."""

from __future__ import annotations

import threading

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from quadctl.node import (
    COMMAND_TIMEOUT,
    QUAT_NORM_TOLERANCE,
    CommandSchedule,
    ControllerCore,
    Esc,
    GimbalRig,
    Packing,
    Sample,
    check_sample,
)
from quadctl.ros.setup import GraphSettings, build_controller, build_scenario, esc_for


@pytest.fixture(scope="module")
def setup():
    s = GraphSettings(scenario="paper-testbed-noisy-truth", duration=0.3)
    sc = build_scenario(s)
    esc = esc_for(sc)
    errors: list[str] = []
    infos: list[str] = []
    core = ControllerCore(
        build_controller(s, sc), sc.timing.control_dt, esc, log_error=errors.append, log_info=infos.append
    )
    return sc, esc, core, errors, infos


def level_sample(t: float = 0.0, **changes) -> Sample:
    base = dict(
        t=t,
        q=np.array([1.0, 0, 0, 0]),
        gyro=np.zeros((1, 3)),
        accel=np.array([[0, 0, 9.81]]),
        mag=np.zeros((1, 3)),
        Omega=np.full(4, 70.0),
    )
    base.update(changes)
    return Sample(**base)


def test_esc_round_trip_within_one_count():
    esc = Esc.for_params(110.0)
    omega = np.linspace(0.0, 110.0, 1001)
    back = esc.decode(esc.encode(omega))
    step = esc.omega_full * esc.us_per_count / (esc.pulse_max_us - esc.pulse_min_us)
    assert np.max(np.abs(back - omega)) <= 0.5 * step + 1e-12
    assert esc.encode(np.array([0.0]))[0] == round(1000.0 / esc.us_per_count)  # motor stop = 1000 µs
    assert np.all(esc.encode(np.array([-5.0, 500.0])) == esc.encode(np.array([0.0, 110.0])))  # clipped
    assert esc.encode(omega).max() < 2**12


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"gyro": np.array([[np.nan, 0, 0]])}, "gyro"),
        ({"accel": np.array([[0, np.inf, 0]])}, "accel"),
        ({"mag": np.zeros((2, 3))}, "mag has shape (2, 3), expected (1, 3)"),
        ({"imu_valid": np.ones(2, dtype=bool)}, "imu_valid"),
        ({"Omega": np.array([70, 70, np.nan, 70])}, "Omega"),
        ({"q": np.array([1.0 + 10 * QUAT_NORM_TOLERANCE, 0, 0, 0])}, "unit quaternion"),
        ({"q": np.array([np.nan, 0, 0, 0])}, "q"),
        ({"t": float("nan")}, "stamp"),
    ],
)
def test_check_sample_names_the_bad_field(changes, field):
    assert field in (check_sample(level_sample(**changes)) or "")


def test_check_sample_accepts_float32_rounding():
    q = np.array([1.0 + 0.5 * QUAT_NORM_TOLERANCE, 0, 0, 0])
    assert check_sample(level_sample(q=q)) is None


def test_raw_readings_need_no_attitude_solution():
    """A suite's IMUs report no attitude (q is NaN): accepted when the estimator does not read it."""
    raw = level_sample(q=np.full(4, np.nan), gyro=np.zeros((2, 3)), accel=np.zeros((2, 3)), mag=np.zeros((2, 3)))
    assert check_sample(raw, n_imu=2, attitude=False) is None
    assert "q" in (check_sample(raw, n_imu=2, attitude=True) or "")


def test_rig_publishes_the_suites_raw_readings_and_the_core_runs_its_estimator():
    """paper-testbed: the rig's readings of period 0 are the in-process loop's measurements (quadctl.sim.sense), bit
    for bit, per IMU in its own frame; the core built for the scenario runs its MEKF on both IMUs."""
    import jax.numpy as jnp

    from quadctl import sim

    s = GraphSettings(scenario="paper-testbed", duration=0.1)
    sc = build_scenario(s)
    rig = GimbalRig(sc, esc_for(sc))
    r = rig.reading()
    plant = sc.plant
    meas, _ = sim.sense(
        plant, sc.x0, jnp.asarray(0, jnp.int32), rig.key, sc.timing.control_dt, plant.suite.init(sc.x0, plant.params.g)
    )
    assert r.n_imu == 2 and np.all(np.isnan(r.q_imu))
    for name in ("gyro", "accel", "mag", "imu_valid", "mag_valid"):
        np.testing.assert_array_equal(getattr(r, name), np.asarray(getattr(meas, name)), err_msg=name)
    assert not np.allclose(r.accel[0], r.accel[1])  # the second IMU is mounted upside down
    core = ControllerCore.for_scenario(sc, build_controller(s, sc))
    assert core.estimator.name == "mekf" and core.n_imu == 2 and not core.reads_attitude
    out = core.step(r.sample(), np.array([1.0, 0, 0, 0]))
    assert not out.held and np.all(np.isfinite(out.omega_cmd))


def test_refused_sample_holds_last_output_and_recovers(setup):
    _sc, _esc, core, errors, infos = setup
    q_ref = np.array([1.0, 0, 0, 0])
    good = core.step(level_sample(0.0), q_ref)
    assert not good.held
    bad = core.step(level_sample(0.01, gyro=np.array([[np.nan, 0, 0]])), q_ref)
    bad2 = core.step(level_sample(0.02, q=np.array([0.5, 0, 0, 0])), q_ref)
    assert bad.held and bad2.held
    np.testing.assert_array_equal(bad.pwm, good.pwm)
    np.testing.assert_array_equal(bad2.omega_cmd, good.omega_cmd)
    assert len(errors) == 1 and "gyro" in errors[0]  # one error per streak
    again = core.step(level_sample(0.03, gyro=np.array([[0.3, 0, 0]])), q_ref)
    assert not again.held and np.all(np.isfinite(again.omega_cmd))
    assert infos and "2 refused" in infos[-1]
    ref_bad = core.step(level_sample(0.04), np.array([np.nan, 0, 0, 0]))
    assert ref_bad.held and "q_ref" in errors[-1]


def test_watchdog_cuts_after_timeout_and_rearms(setup):
    sc, esc, _core, _, _ = setup
    rig = GimbalRig(sc, esc)
    pwm = esc.encode(np.full(4, 70.0))
    rig.advance([(0.0, pwm)])
    for _ in range(7):  # no command for 70 ms
        rig.advance([])
    assert len(rig.events.cuts) == 1
    cut = rig.events.cuts[0]
    assert COMMAND_TIMEOUT < cut["age"] <= COMMAND_TIMEOUT + sc.timing.dt + 1e-9
    assert np.all(rig.applied == 0.0)  # the last period flew with the motors stopped
    t_period = rig.t
    rig.advance([(t_period + 0.0035, pwm)])  # flown from the next physics step, t_period + 4 ms
    assert len(rig.events.resumes) == 1 and abs(rig.events.resumes[0]["t"] - (t_period + 0.004)) < 1e-9
    assert np.all(rig.applied[:4] == 0.0) and np.allclose(rig.applied[4:], esc.decode(pwm))


def quat_about_z(deg: float) -> np.ndarray:
    a = np.radians(deg) / 2
    return np.array([np.cos(a), 0.0, 0.0, np.sin(a)])


def test_command_schedule_waits_for_the_sample_and_picks_the_one_in_effect():
    """Lock-step: a sample whose command has not arrived yet waits for it (the race behind held periods in the
    graph: the controller answered before the ground station's command for its first sample was in)."""
    cs = CommandSchedule()
    cs.add(1.00, quat_about_z(0.0))
    late = threading.Timer(0.05, lambda: (cs.add(1.02, quat_about_z(20.0)), cs.add(1.03, quat_about_z(30.0))))
    late.start()
    q, known = cs.in_effect(1.025, wait=10.0)
    late.join()
    assert known
    np.testing.assert_array_equal(q, quat_about_z(20.0))  # newest stamped at or before the sample
    q, _ = cs.in_effect(1.01, wait=0.0)
    np.testing.assert_array_equal(q, quat_about_z(0.0))
    cs.add(1.015, quat_about_z(15.0))  # out of order: inserted by stamp
    np.testing.assert_array_equal(cs.in_effect(1.018, wait=0.0)[0], quat_about_z(15.0))
    np.testing.assert_array_equal(cs.newest(), quat_about_z(30.0))


def test_command_schedule_reports_an_unknown_schedule():
    cs = CommandSchedule()
    assert cs.newest() is None
    assert cs.in_effect(1.0, wait=0.01) == (None, False)
    cs.add(1.0, quat_about_z(5.0))
    q, known = cs.in_effect(2.0, wait=0.01)  # in effect so far, but a later one may still come
    assert not known
    np.testing.assert_array_equal(q, quat_about_z(5.0))


def test_packing_carries_a_tree_in_one_vector_exactly() -> None:
    """What the compiled node steps return: one flat vector that unpacks into the tree's shapes, dtypes, values."""
    tree = {
        "R": jnp.arange(9.0).reshape(3, 3) / 7.0,
        "n": {"count": jnp.int32(123_457), "flags": jnp.array([True, False, True])},
        "s": jnp.asarray(-1e-300),
    }
    packing = Packing.of(jax.eval_shape(lambda: tree))
    flat = jax.jit(packing.pack)(tree)
    assert flat.shape == (9 + 1 + 3 + 1,)
    back = packing.unpack(np.asarray(flat))
    for a, b in zip(jax.tree_util.tree_leaves(tree), jax.tree_util.tree_leaves(back), strict=True):
        assert isinstance(b, np.ndarray) and b.dtype == a.dtype and b.shape == a.shape
        np.testing.assert_array_equal(b, np.asarray(a))
