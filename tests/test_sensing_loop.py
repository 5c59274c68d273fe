"""Sensors → estimator → controller in the loop: noisy-truth is the white-noise model, truth is the true state,
the records keep both, a sensor suite with a stateful estimator batches exactly, and the scenario keys are
validated with errors naming the field."""

from __future__ import annotations

import tomllib
from dataclasses import replace
from functools import partial
from importlib import resources
from pathlib import Path
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from quadctl import batch, sim, so3
from quadctl._jax import pytree_dataclass
from quadctl.cli import EXIT_ERROR, main
from quadctl.controllers.registry import make_controller
from quadctl.errors import ConfigError
from quadctl.estimation.base import Estimator, Measurements
from quadctl.estimation.registry import make_estimator
from quadctl.estimation.truth import NoisyTruth, Truth
from quadctl.model import State
from quadctl.scenarios import compile_scenario, load_scenario
from quadctl.scenarios.schema import validate
from quadctl.sensors import Encoders, IMUSpec, PositionFix, Sensors, SensorSuite, Vibration, make_imus

pytestmark = pytest.mark.filterwarnings("ignore:.*triangle inequality:UserWarning")

#: Batched and one-vehicle results must agree to this absolute tolerance.
BATCH_TOL = 1e-10
#: Scenarios shipped with an estimator in the loop (their estimators come from the estimation branch).
ESTIMATED = ("paper-mission-estimated", "paper-table4-estimated", "paper-testbed", "paper-testbed-uncalibrated")


@pytree_dataclass
class GyroIntegrator:
    """Test-only estimator: R̂ ← R̂ exp(ω̄ Δt), ω̄ the mean of the IMUs' gyros in the body frame; p, v from the
    truth. A non-finite gyro sample is skipped and counted."""

    name: ClassVar[str] = "gyro-integrator"

    def init(self, x0: State, meas: Measurements) -> dict[str, jax.Array]:
        return {"R": x0.R, "rejected": jnp.asarray(0, dtype=jnp.int32)}

    def update(self, est: Any, meas: Measurements, dt: float) -> tuple[State, Any]:
        w = jnp.mean(jnp.einsum("nij,nj->ni", meas.R_mount, meas.gyro), axis=0)
        ok = jnp.all(jnp.isfinite(w))
        R = jnp.where(ok, so3.orthonormalize(est["R"] @ so3.exp(jnp.where(ok, w, 0.0) * dt)), est["R"])
        x_hat = State(p=meas.truth.p, v=meas.truth.v, R=R, omega=jnp.where(ok, w, 0.0), Omega=meas.Omega)
        return x_hat, {"R": R, "rejected": est["rejected"] + (~ok).astype(jnp.int32)}


def suite(dt_c: float, gyro_bias: tuple[float, float, float] = (0.01, -0.02, 0.005)) -> SensorSuite:
    imus = make_imus(
        [
            IMUSpec(part="mpu9250", lever_arm=(0.03, 0.0, 0.05), gyro_bias=gyro_bias),
            IMUSpec(part="bmi088", rotation_deg=(180.0, 0.0, 0.0), lever_arm=(-0.03, 0.0, 0.05)),
        ],
        dt_c,
    )
    return SensorSuite(
        imus=imus,
        fix=PositionFix.make(dt_c, rate=100.0, latency=0.01, sigma_p=0.001, sigma_v=0.01, dropout=0.1),
        encoders=Encoders.make(0.02, 100.0),
        vibration=Vibration.make((0.5, 0.5, 1.0)),
    )


@pytest.fixture(scope="module")
def hover():
    sc = load_scenario("hover").with_options(duration=0.1)
    return sc, make_controller("hover", sc.nominal)


def test_trivial_estimators_satisfy_the_protocol() -> None:
    assert isinstance(Truth(), Estimator) and isinstance(NoisyTruth(), Estimator)
    assert isinstance(make_estimator("noisy-truth"), NoisyTruth) and isinstance(make_estimator("truth"), Truth)
    with pytest.raises(ConfigError, match=r"estimator\.kind = 'ukf': unknown estimator; available: complementary"):
        make_estimator("ukf")
    with pytest.raises(ConfigError, match=r"estimator\.k_P = 1\.0: 'truth' takes no gains"):
        make_estimator("truth", k_P=1.0)


@pytest.mark.slow
def test_noisy_truth_feeds_the_white_noise_measurement(rollout_jit: Any, hover: Any) -> None:
    """The default estimator hands the controller exactly Sensors.measure_with(x, noise(key, k)) (quadctl's
    original loop), and the records keep the true state beside it."""
    sc, ctrl = hover
    s = Sensors.make(sigma_p=0.01, sigma_v=0.02, sigma_R=0.003, sigma_gyro=0.01, gyro_bias=(0.01, 0.0, 0.0))
    plant = replace(sc.plant, sensors=s)
    assert isinstance(plant.estimator, NoisyTruth)
    key = jax.random.PRNGKey(7)
    _, rec = rollout_jit(ctrl, plant, sc.trajectory, sc.x0, key, sc.timing)
    k = jnp.arange(sc.timing.n_steps, dtype=jnp.int32)
    expected = jax.vmap(lambda x, kk: s.measure_with(x, s.noise(key, kk)))(rec["x"], k)
    for name in ("p", "v", "R", "omega", "Omega"):
        np.testing.assert_allclose(getattr(rec["x_hat"], name), getattr(expected, name), rtol=0, atol=1e-13)
    assert float(jnp.max(jnp.abs(rec["x_hat"].p - rec["x"].p))) > 1e-3  # the estimate is not the truth


@pytest.mark.slow
def test_truth_and_noisy_truth_are_different_pytree_structures() -> None:
    """A shared jit keys its programs on the pytree structure: the two must not compare equal (they did, with no
    fields, and the session jit ran a Truth plant with a noisy-truth program late in a full test run)."""
    assert jax.tree_util.tree_structure(Truth()) != jax.tree_util.tree_structure(NoisyTruth())


@pytest.mark.slow
def test_truth_estimator_reads_the_true_state(rollout_jit: Any, hover: Any) -> None:
    sc, ctrl = hover
    plant = replace(sc.plant, sensors=Sensors.make(sigma_p=0.05), estimator=Truth())
    _, rec = rollout_jit(ctrl, plant, sc.trajectory, sc.x0, jax.random.PRNGKey(0), sc.timing)
    for a, b in zip(jax.tree_util.tree_leaves(rec["x_hat"]), jax.tree_util.tree_leaves(rec["x"]), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.slow
def test_suite_needs_the_plant_in_init_carry(hover: Any) -> None:
    sc, ctrl = hover
    plant = replace(sc.plant, suite=suite(sc.timing.control_dt), estimator=GyroIntegrator())
    carry = sim.init_carry(ctrl, sc.trajectory, sc.x0, jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match=r"init_carry\(\.\.\., plant=plant\)"):
        sim.control_period(carry, ctrl, plant, sc.trajectory, sc.timing, jnp.asarray(sc.timing.n_steps))


@pytest.mark.slow
def test_suite_and_estimator_batched_equals_single(rollout_jit: Any, hover: Any) -> None:
    """Two vehicles with their own IMU errors and seeds: vmap(rollout) equals two single rollouts to 1e-10;
    the records carry the truth, the estimate and the encoders; the scan's blocked draws equal per-period
    draws (control_period called alone)."""
    sc, ctrl = hover
    dt_c = sc.timing.control_dt
    plants = [
        replace(sc.plant, suite=suite(dt_c, b), estimator=GyroIntegrator())
        for b in ((0.01, -0.02, 0.005), (-0.03, 0.01, 0.0))
    ]
    keys = jnp.stack([jax.random.PRNGKey(1), jax.random.PRNGKey(2)])
    single = [rollout_jit(ctrl, p, sc.trajectory, sc.x0, k, sc.timing) for p, k in zip(plants, keys, strict=True)]
    f = jax.jit(jax.vmap(partial(sim.rollout, timing=sc.timing), in_axes=(None, 0, None, None, 0)))
    carry_b, rec_b = f(ctrl, batch.stack(plants), sc.trajectory, sc.x0, keys)
    np.testing.assert_array_equal(carry_b.status, [sim.ExitStatus.COMPLETED] * 2)
    for i, (carry, rec) in enumerate(single):
        assert int(carry.status) == sim.ExitStatus.COMPLETED
        for a, b in zip(jax.tree_util.tree_leaves(rec), jax.tree_util.tree_leaves(rec_b), strict=True):
            np.testing.assert_allclose(np.asarray(b)[i], a, rtol=0, atol=BATCH_TOL)
        x, x_hat = rec["x"], rec["x_hat"]
        err = jax.vmap(so3.geodesic_angle)(x.R, x_hat.R)
        assert 0.0 < float(err[-1]) < 0.05  # the gyro bias makes the integrated attitude drift a little
        np.testing.assert_allclose(rec["encoders"][-1], np.degrees(so3.euler_zyx(x.R[-1])), atol=0.02)
        assert int(carry.est["rejected"]) == 0
    # one period by hand (draws made in place) equals the scan's blocked draws
    carry0 = sim.init_carry(ctrl, sc.trajectory, sc.x0, keys[0], plants[0])
    _, rec0 = sim.control_period(carry0, ctrl, plants[0], sc.trajectory, sc.timing, jnp.asarray(sc.timing.n_steps))
    np.testing.assert_allclose(rec0["x_hat"].R, single[0][1]["x_hat"].R[0], rtol=0, atol=1e-14)


# ------------------------------------------------------------------------------------------------------------
# scenario keys
# ------------------------------------------------------------------------------------------------------------


def _shipped_data(name: str) -> dict[str, Any]:
    text = (resources.files("quadctl.scenarios") / f"{name}.toml").read_text(encoding="utf-8")
    return tomllib.loads(text)


#: The truth-fed scenario of each estimated one (the same vehicle and rates with the white-noise state model).
TRUTH_FED = {
    "paper-mission-estimated": "paper-mission",
    "paper-table4-estimated": "paper-table4",
    "paper-testbed": "paper-testbed-noisy-truth",
    "paper-testbed-uncalibrated": "paper-testbed-noisy-truth",
}


@pytest.mark.parametrize("name", ESTIMATED)
def test_estimated_scenarios_validate_and_compile(name: str) -> None:
    """The shipped estimator-in-the-loop scenarios: their keys validate, their sensor suite compiles (also with
    ``truth`` in place of their estimator), and their truth-fed twin has the same timing and no suite."""
    data = _shipped_data(name)
    spec = validate(data, name)
    assert spec.estimator.kind in ("mekf", "complementary") and spec.sensors.imu
    data["estimator"] = {"kind": "truth"}
    sc = compile_scenario(validate(data, name))
    assert sc.plant.suite is not None and sc.plant.suite.imus.n == len(spec.sensors.imu)
    base = load_scenario(TRUTH_FED[name])
    assert base.plant.suite is None and isinstance(base.plant.estimator, NoisyTruth)
    assert sc.timing == base.timing


def write(tmp_path: Path, body: str, kind: str = "hover") -> Path:
    path = tmp_path / "t.toml"
    path.write_text(f'name = "t"\nkind = "{kind}"\nduration = 1.0\n[plant.nominal]\ninertia = [0.01, 0.01, 0.02]\n'
                    + body)  # fmt: skip
    return path


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ('[[sensors.imu]]\npart = "mpu6000"\n', "sensors.imu[0].part = 'mpu6000': must be 'mpu9250', 'bmi088'"),
        ("[[sensors.imu]]\nrate = -1.0\n", "sensors.imu[0].rate = -1.0: must be > 0 Hz"),
        ("[[sensors.imu]]\nlever_arm = [0.0, 1.0]\n", "sensors.imu[0].lever_arm"),
        ('[[sensors.imu]]\npart = "bmi088"\nmagnetometer = true\n', "sensors.imu[0].magnetometer = True: part"),
        ("[[sensors.imu]]\n[sensors.fix]\nlatency = 2.0\n", "sensors.fix.latency = 2.0: must be ≤ 1 s"),
        ("[[sensors.imu]]\n[sensors.fix]\ndropout = 1.0\n", "sensors.fix.dropout = 1.0: must be < 1"),
        ('[sensors.fix]\npreset = "mocap"\n', "[sensors.fix] needs at least one [[sensors.imu]]"),
        ("[[sensors.imu]]\n[sensors.encoders]\nresolution_deg = 0.0\n", "sensors.encoders.resolution_deg = 0.0"),
        ("[[sensors.imu]]\n[sensors.vibration]\nbandwidth = 5.0\n", "sensors.vibration.amplitude: is required"),
        ('[estimator]\nkind = "ukf"\n', "estimator.kind = 'ukf': must be 'truth', 'noisy-truth'"),
        ('[estimator]\nkind = "mekf"\n', "estimator.kind = 'mekf' needs at least one [[sensors.imu]]"),
        ('[estimator]\nkind = "truth"\nk_P = 1.0\n', "estimator.k_P = 1.0: 'truth' takes no gains"),
        ('[estimator]\nkind = "truth"\nk_P = "big"\n', "estimator.k_P = 'big': a gain must be a finite number"),
        ('[sensors]\nsigma_p = 0.1\n[estimator]\nkind = "truth"\n', "noisy-truth model; estimator.kind = 'truth'"),
    ],
)
def test_bad_sensor_and_estimator_keys_exit_2_naming_the_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], body: str, message: str
) -> None:
    path = write(tmp_path, body)
    with pytest.raises(ConfigError) as exc:
        load_scenario(path)
    assert message in str(exc.value)
    assert main(["simulate", str(path), "--controller", "hover"]) == EXIT_ERROR
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and "Traceback" not in err
