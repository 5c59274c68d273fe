"""Scenario files: every shipped one compiles; invalid files fail naming the field and the allowed range."""

from __future__ import annotations

import math
import textwrap
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from quadctl import model, so3
from quadctl.errors import ConfigError, NonPhysicalInertiaWarning
from quadctl.model import QuadrotorParams
from quadctl.scenarios import ScenarioError, describe_scenarios, list_scenarios, load_scenario
from quadctl.scenarios.schema import MissionTrajectory, NominalPlant
from quadctl.trajectory import AttitudePulses, Hover, Mission

pytestmark = pytest.mark.filterwarnings("ignore::quadctl.errors.NonPhysicalInertiaWarning")

SHIPPED = {
    "hover",
    "paper-mission",
    "paper-mission-ideal",
    "paper-table4",
    "paper-table4-dist",
    "paper-table4-120",
    "paper-table4-120-dist",
    "paper-testbed-noisy-truth",
}
#: Shipped with an estimator in the loop (they compile like the others; tests/test_sensing_loop.py flies them).
ESTIMATED = {"paper-mission-estimated", "paper-table4-estimated", "paper-testbed", "paper-testbed-uncalibrated"}
PHYSICAL = "[plant.nominal]\ninertia = [0.01, 0.01, 0.02]\n"  # satisfies the triangle inequality


def write(tmp_path: Path, body: str, name: str = "t", kind: str = "hover", duration: float = 2.0) -> Path:
    """A scenario file with the given extra TOML ``body``."""
    path = tmp_path / f"{name}.toml"
    path.write_text(f'name = "{name}"\nkind = "{kind}"\nduration = {duration}\n' + textwrap.dedent(body))
    return path


def load_error(tmp_path: Path, body: str, **kw: object) -> str:
    with pytest.raises(ConfigError) as exc:
        load_scenario(write(tmp_path, body, **kw))  # type: ignore[arg-type]
    return str(exc.value)


# ------------------------------------------------------------------------------------------------------------
# shipped scenarios
# ------------------------------------------------------------------------------------------------------------


def test_shipped_names() -> None:
    assert set(list_scenarios()) == SHIPPED | ESTIMATED
    assert {row[0] for row in describe_scenarios()} == SHIPPED | ESTIMATED
    assert all(row[3] for row in describe_scenarios()), "every shipped scenario has a description"


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SHIPPED | ESTIMATED))
def test_shipped_scenario_compiles(name: str) -> None:
    sc = load_scenario(name)
    assert sc.name == name
    assert sc.timing.n_steps == round(sc.duration / sc.timing.control_dt)
    assert sc.plant.attitude_only == (sc.kind == "attitude")
    assert sc.phases and sc.phases[0][1] == 0.0 and sc.phases[-1][2] <= sc.duration
    ref = sc.trajectory(jnp.asarray(0.5))
    assert all(bool(jnp.all(jnp.isfinite(leaf))) for leaf in jax.tree_util.tree_leaves(ref))
    assert float(so3.orthogonality_error(sc.x0.R)) < 1e-12
    # rotors at hover speed: the true vehicle's in position mode, the nominal one (fixed collective) in
    # attitude mode
    hover = model.hover_speed(sc.nominal if sc.kind == "attitude" else sc.plant.params)
    np.testing.assert_allclose(sc.x0.Omega, float(hover))


def test_paper_mission_matches_spec() -> None:
    sc = load_scenario("paper-mission")
    p, d = sc.plant.params, sc.plant.dist
    assert float(p.m) == pytest.approx(1.2)
    J = np.diag([0.01, 0.01, 0.1]) * 1.25
    J[0, 1] = J[1, 0] = 5e-4
    J[0, 2] = J[2, 0] = 3e-4
    np.testing.assert_allclose(p.J, J)
    assert float(p.K_b) == pytest.approx(4.5e-4) and float(p.K_d) == pytest.approx(0.12)
    assert float(d.tau_m) == 0.02
    np.testing.assert_allclose(d.r_cm, [0.005, -0.005, 0.0])
    np.testing.assert_allclose(d.r_cp, [0.0, 0.0, 0.03])
    np.testing.assert_allclose(d.C_DA, [0.08, 0.08, 0.12])
    np.testing.assert_allclose(d.gusts.t0, [7, 10, 13, 20, 26, 32, 38])
    np.testing.assert_allclose(d.gusts.T, [2, 2, 1.5, 3, 3, 2, 3])
    np.testing.assert_allclose(d.gusts.V_m[-1], [3, -3, 1])
    np.testing.assert_allclose(d.turbulence.phi[1], np.array([0.3, 1.1, 2.0]) + 1.7)
    assert (float(d.turbulence.t_on), float(d.turbulence.t_off)) == (6.5, 46.0)
    assert sc.duration == 62.0 and isinstance(sc.trajectory, Mission)
    assert sc.phases == tuple(Mission.paper().phases())
    # the nominal model is Table 2
    for a, b in zip(
        jax.tree_util.tree_leaves(sc.nominal), jax.tree_util.tree_leaves(QuadrotorParams.paper()), strict=True
    ):
        np.testing.assert_allclose(a, b)


def test_table4_scenarios() -> None:
    for name, A in (("paper-table4", 60.0), ("paper-table4-120", 120.0)):
        base, dist = load_scenario(name), load_scenario(f"{name}-dist")
        assert isinstance(base.trajectory, AttitudePulses) and base.duration == 24.5
        np.testing.assert_allclose(base.trajectory.amplitude, np.radians([A, 0.0, A]))
        assert float(base.plant.params.m) == pytest.approx(1.2) and float(base.plant.dist.tau_m) == 0.02
        assert not np.any(np.asarray(base.plant.dist.torque.bias)) and base.plant.dist.impacts.t0.size == 0
        np.testing.assert_allclose(dist.plant.dist.torque.bias, [0.10, -0.10, 0.05])
        np.testing.assert_allclose(dist.plant.dist.impacts.t0, [3.3, 7.3, 11.3, 15.3])
        # roll switches every 2 s from 0.5 s, yaw every 4 s from 1.5 s (spec §5.2)
        e = np.degrees(np.asarray(base.trajectory.euler(jnp.asarray(2.6))))
        np.testing.assert_allclose(e, [-A, 0.0, A])


def test_testbed_scenarios() -> None:
    """paper-testbed: two IMUs → MEKF; -noisy-truth the same rig with the white-noise state model instead;
    -uncalibrated the same IMUs with ten times the hard iron."""
    sc, white, raw = (load_scenario(f"paper-testbed{s}") for s in ("", "-noisy-truth", "-uncalibrated"))
    for s in (sc, white, raw):
        assert s.timing.n_sub == 10 and s.timing.control_dt == pytest.approx(0.01)
        assert float(s.nominal.l) == 0.3
        np.testing.assert_allclose(s.plant.dist.impacts.T, 0.05)
        assert "gimbal" in s.description
    assert sc.plant.suite is not None and sc.plant.suite.imus.n == 2 and sc.plant.estimator.name == "mekf"
    assert white.plant.suite is None and white.plant.estimator.name == "noisy-truth"
    assert float(white.plant.sensors.sigma_R) == pytest.approx(math.radians(0.3) / math.sqrt(2))
    assert raw.plant.suite is not None
    hard, hard_raw = (np.asarray(s.plant.suite.imus.mag.bias) for s in (sc, raw))
    np.testing.assert_allclose(10.0 * hard, hard_raw, rtol=1e-12)
    assert np.abs(hard).max() < 0.5  # µT: calibrated


def test_defaults_are_the_paper_values() -> None:
    n = NominalPlant()
    params = model.make_params(
        m=n.mass,
        J=np.asarray(n.inertia),
        K_b=n.K_b,
        K_d=n.K_d,
        l=n.arm_length,
        omega_min=n.omega_min,
        omega_max=n.omega_max,
    )
    for a, b in zip(jax.tree_util.tree_leaves(params), jax.tree_util.tree_leaves(QuadrotorParams.paper()), strict=True):
        np.testing.assert_allclose(a, b)
    m = MissionTrajectory()
    paper = Mission.paper()
    for key, value in m.model_dump(exclude={"kind"}).items():
        assert value == pytest.approx(float(getattr(paper, key))), key


def test_load_by_path_equals_load_by_name() -> None:
    import quadctl.scenarios as pkg

    path = Path(pkg.__file__).parent / "paper-mission.toml"
    by_name, by_path = load_scenario("paper-mission"), load_scenario(path)
    assert by_path.spec == by_name.spec and by_path.source == path
    assert by_path.timing == by_name.timing and by_path.phases == by_name.phases
    for obj in ("plant", "x0", "trajectory", "nominal"):
        a, b = getattr(by_name, obj), getattr(by_path, obj)
        assert jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b)
        for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True):
            np.testing.assert_array_equal(x, y)


def test_unknown_name_lists_shipped() -> None:
    with pytest.raises(ConfigError, match="unknown scenario") as exc:
        load_scenario("paper-misson")
    assert all(name in str(exc.value) for name in SHIPPED)


def test_missing_file() -> None:
    with pytest.raises(ConfigError, match="file not found"):
        load_scenario("does/not/exist.toml")


# ------------------------------------------------------------------------------------------------------------
# invalid files
# ------------------------------------------------------------------------------------------------------------


def test_unknown_key_rejected_naming_it(tmp_path: Path) -> None:
    msg = load_error(tmp_path, PHYSICAL + "masss = 1.2\n")
    assert msg.startswith("scenario t: plant.nominal.masss = 1.2: unknown key 'masss'")
    assert "mass" in msg.split("allowed here:")[1]
    assert "unknown key 'gust'" in load_error(tmp_path, "[disturbances]\ngust = 1.0\n")
    assert "unknown key 'foo'" in load_error(tmp_path, "foo = 1\n")


def test_wrong_type(tmp_path: Path) -> None:
    msg = load_error(tmp_path, '[plant.nominal]\nmass = "heavy"\n')
    assert msg == "scenario t: plant.nominal.mass = 'heavy': must be a number [kg]"
    assert "must be a number" in load_error(tmp_path, "[sim]\ndt = true\n")
    assert "sim.seed = 1.5: must be an integer" in load_error(tmp_path, "[sim]\nseed = 1.5\n")
    assert "trajectory.point = [0.0, 1.0]: must be a list of 3 numbers" in load_error(
        tmp_path, "[trajectory]\npoint = [0.0, 1.0]\n"
    )


def test_non_positive_mass_names_field_and_range(tmp_path: Path) -> None:
    assert load_error(tmp_path, "[plant.nominal]\nmass = -1\n") == "scenario t: plant.nominal.mass = -1: must be > 0 kg"
    assert (
        load_error(tmp_path, "[plant.true]\nmass_scale = -1\n", name="paper-mission")
        == "scenario paper-mission: plant.true.mass_scale = -1: must be > 0"
    )
    assert (
        load_error(
            tmp_path,
            "[[disturbances.gusts]]\nt0 = 1.0\nduration = 2.0\namplitude = [1, 0, 0]\n"
            "[[disturbances.gusts]]\nt0 = 1.0\nduration = 0.0\namplitude = [1, 0, 0]\n",
        )
        == "scenario t: disturbances.gusts[1].duration = 0.0: must be > 0 s"
    )
    assert "sensors.sigma_p = -0.1: must be ≥ 0 m" in load_error(tmp_path, "[sensors]\nsigma_p = -0.1\n")
    assert "sim.dt = nan: must be a finite number" in load_error(tmp_path, "[sim]\ndt = nan\n")


def test_inertia_not_spd(tmp_path: Path) -> None:
    msg = load_error(tmp_path, "[plant.nominal]\ninertia = [[0.01, 0.02, 0.0], [0.02, 0.01, 0.0], [0.0, 0.0, 0.02]]\n")
    assert msg.startswith("scenario t: plant.nominal.inertia = ") and "positive definite" in msg
    msg = load_error(tmp_path, "[plant.nominal]\ninertia = [0.01, -0.01, 0.02]\n")
    assert "plant.nominal.inertia" in msg and "positive definite" in msg
    msg = load_error(tmp_path, PHYSICAL + "[plant.true]\nJ_xy = 0.02\n")
    assert msg.startswith("scenario t: plant.true (inertia of the true vehicle)") and "positive definite" in msg


def test_triangle_inequality_only_warns(tmp_path: Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_scenario(write(tmp_path, PHYSICAL, name="physical"))  # no warning
    with pytest.warns(
        NonPhysicalInertiaWarning, match=r"scenario paper: plant\.nominal\.inertia: .*triangle inequality"
    ) as rec:
        sc = load_scenario(write(tmp_path, "[plant.nominal]\ninertia = [0.01, 0.01, 0.1]\n", name="paper"))
    assert float(sc.nominal.J[2, 2]) == 0.1
    assert len([w for w in rec if issubclass(w.category, NonPhysicalInertiaWarning)]) == 1, (
        "reported once, not again for the true plant"
    )
    with pytest.warns(NonPhysicalInertiaWarning, match=r"plant\.true \(inertia of the true vehicle\).*triangle"):
        load_scenario(
            write(
                tmp_path,
                "[plant.nominal]\ninertia = [0.01, 0.01, 0.019]\n[plant.true]\nJ_xz = 0.003\n",
                name="true-only",
            )
        )


def test_rotors_cannot_lift_true_vehicle(tmp_path: Path) -> None:
    msg = load_error(tmp_path, PHYSICAL + "[plant.true]\nmass_scale = 2.5\n")
    assert msg.startswith("scenario t: plant.true (omega_max of the true vehicle) = 110.0: rotors cannot lift")
    load_scenario(write(tmp_path, PHYSICAL + "[plant.true]\nmass_scale = 2.4\n"))  # T/W = 1.03 still flies
    assert "plant.nominal.omega_max" in load_error(tmp_path, PHYSICAL + "omega_max = 60.0\n")


def test_dt_must_divide_control_dt(tmp_path: Path) -> None:
    msg = load_error(tmp_path, PHYSICAL + "[sim]\ndt = 0.003\ncontrol_dt = 0.01\n")
    assert msg.startswith("scenario t: sim.dt = 0.003: must be ≤ sim.control_dt = 0.01 s and divide it")
    sc = load_scenario(write(tmp_path, PHYSICAL + "[sim]\ndt = 0.002\ncontrol_dt = 0.01\n"))
    assert sc.timing.n_sub == 5


def test_kind_and_turbulence_discriminators(tmp_path: Path) -> None:
    assert "kind = 'flight': must be 'mission', 'attitude' or 'hover'" in load_error(tmp_path, "", kind="flight")
    msg = load_error(tmp_path, PHYSICAL + '[disturbances.turbulence]\nkind = "karman"\n')
    assert msg.startswith("scenario t: disturbances.turbulence.kind = 'karman': must be one of")
    msg = load_error(
        tmp_path, PHYSICAL + '[disturbances.turbulence]\nkind = "sines"\na = [0.1]\nf = [-1.0]\nphi = [0.0]\n'
    )
    assert "disturbances.turbulence.f[0] = -1.0: must be > 0 Hz" in msg
    msg = load_error(
        tmp_path,
        PHYSICAL + '[disturbances.turbulence]\nkind = "sines"\na = [0.1, 0.2]\nf = [1.0]\nphi = [0.0]\n',
    )
    assert "same length" in msg
    sc = load_scenario(
        write(
            tmp_path,
            PHYSICAL + '[disturbances.turbulence]\nkind = "dryden"\nseed = 3\n'
            "sigma = [1, 1, 0.5]\nlength = [200, 200, 50]\nairspeed = 5.0\n",
        )
    )
    assert sc.plant.dist.turbulence.a.shape[0] == 3 and float(sc.plant.dist.turbulence.t_off) == sc.duration
    msg = load_error(tmp_path, PHYSICAL + '[trajectory]\nkind = "mission"\n')
    assert msg.startswith("scenario t: trajectory.kind = 'mission' contradicts kind = 'hover'")
    # a trajectory key of another kind is rejected
    assert "unknown key 'altitude'" in load_error(tmp_path, PHYSICAL + "[trajectory]\naltitude = 5.0\n")


def test_mission_timeline_validated(tmp_path: Path) -> None:
    msg = load_error(tmp_path, PHYSICAL + "[trajectory]\nt_path = 4.0\n", kind="mission", duration=62.0)
    assert msg.startswith("scenario t: trajectory: take-off ends at 6.5 s, after t_path = 4 s")


def test_initial_state(tmp_path: Path) -> None:
    msg = load_error(tmp_path, PHYSICAL + "[initial]\nrotation_vector = [0, 0, 1]\neuler_deg = [0, 0, 10]\n")
    assert msg == "scenario t: initial: give rotation_vector or euler_deg, not both"
    sc = load_scenario(write(tmp_path, PHYSICAL + "[initial]\nposition = [1, 2, 3]\neuler_deg = [10, 20, 30]\n"))
    np.testing.assert_allclose(sc.x0.p, [1, 2, 3])
    np.testing.assert_allclose(np.degrees(so3.euler_zyx(sc.x0.R)), [10, 20, 30], atol=1e-12)
    default = load_scenario(write(tmp_path, PHYSICAL + "[trajectory]\npoint = [1, 0, 2]\n"))
    np.testing.assert_allclose(default.x0.p, [1, 0, 2])  # default: the reference at t = 0


def test_with_options_clips_phases() -> None:
    sc = load_scenario("paper-mission").with_options(duration=10.0, seed=7)
    assert sc.duration == 10.0 and sc.seed == 7 and sc.timing.n_steps == 10000
    assert sc.phases == (("ground", 0.0, 1.0), ("takeoff", 1.0, 6.5), ("hover", 6.5, 10.0))
    assert sc.trajectory.duration == 10.0 and sc.spec.sim.seed == 7
    with pytest.raises(ScenarioError, match=r"duration = -1\.0: must be > 0 s"):
        sc.with_options(duration=-1.0)


def test_hover_scenario() -> None:
    sc = load_scenario("hover")
    assert isinstance(sc.trajectory, Hover) and sc.duration == 10.0
    np.testing.assert_allclose(sc.x0.p, [0, 0, 1])
    np.testing.assert_allclose(sc.trajectory(jnp.asarray(3.0)).p, [0, 0, 1])
    for a, b in zip(jax.tree_util.tree_leaves(sc.plant.params), jax.tree_util.tree_leaves(sc.nominal), strict=True):
        np.testing.assert_array_equal(a, b)  # exact plant


def test_an_empty_scenario_lists_every_problem(tmp_path: Path) -> None:
    path = tmp_path / "empty.toml"
    path.write_text("")
    with pytest.raises(ConfigError) as exc:
        load_scenario(path)
    # [trajectory] defaults from kind, so its absence is no problem of its own
    assert str(exc.value) == "scenario empty: kind: is required; duration: is required"


def test_a_bad_field_is_counted_once(tmp_path: Path) -> None:
    """pydantic reports rotor index 0 twice (the element, and the list it leaves short): one problem."""
    for index in (0, 5):
        msg = load_error(tmp_path, PHYSICAL + f"[[faults.rotors]]\nrotors = [{index}]\nt0 = 1.0\nloss = 0.5\n")
        assert msg == f"scenario t: faults.rotors[0].rotors[0] = {index}: must be {'≥ 1' if index == 0 else '≤ 4'}"


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ("[[faults.rotors]]\nrotors = [1]\nt0 = 50.0\nloss = 0.5\n", "faults.rotors[0].t0 = 50.0"),
        ("[faults.payload]\nt0 = 99.0\nmass = 0.2\n", "faults.payload.t0 = 99.0"),
        ("[faults.sensors]\nstuck_t0 = 99.0\n", "faults.sensors.stuck_t0 = 99.0"),
        ("[[faults.sensors.dropouts]]\nt0 = 12.0\nduration = 1.0\n", "faults.sensors.dropouts[0].t0 = 12.0"),
        ("[[faults.step_wind]]\nt0 = 13.0\nvelocity = [1.0, 0.0, 0.0]\n", "faults.step_wind[0].t0 = 13.0"),
    ],
)
def test_a_fault_after_the_run_is_refused(tmp_path: Path, body: str, field: str) -> None:
    msg = load_error(tmp_path, PHYSICAL + body, duration=12.0)
    assert msg == f"scenario t: {field}: must be < duration = 12 s (a fault starting after the run never acts)"


def test_a_shorter_duration_names_the_faults_it_leaves_out(tmp_path: Path) -> None:
    body = "[[faults.rotors]]\nrotors = [1]\nt0 = 3.0\nloss = 0.5\n[faults.payload]\nt0 = 8.0\nmass = 0.2\n"
    sc = load_scenario(write(tmp_path, PHYSICAL + body, duration=12.0))
    assert sc.with_options(duration=8.5).duration == 8.5
    with pytest.raises(ConfigError) as exc:
        sc.with_options(duration=5.0)
    assert exc.value.field == "duration"
    assert str(exc.value) == "duration = 5.0: ends before these faults start: faults.payload.t0 = 8 s"


def test_text_that_is_not_utf8_names_the_byte(tmp_path: Path) -> None:
    path = tmp_path / "latin.toml"
    path.write_bytes(b'name = "latin"\n# I_zz [kg m\xb2]\n')
    with pytest.raises(ConfigError, match=r"^scenario = '.*latin.toml': not UTF-8 text at byte 27$"):
        load_scenario(path)
    bom = write(tmp_path, PHYSICAL, name="bom")
    bom.write_bytes(b"\xef\xbb\xbf" + bom.read_bytes())
    assert load_scenario(bom).name == "bom"
    bom.write_bytes(bom.read_bytes() + b"# \xff\n")
    with pytest.raises(ConfigError, match=f"at byte {len(bom.read_bytes()) - 2}$"):
        load_scenario(bom)


def test_an_inertia_far_past_the_triangle_limit_is_an_error(tmp_path: Path) -> None:
    """The paper's 5× past I3 ≤ I1 + I2 warns (once, pointing to the errata); 25× is refused (MAX_TRIANGLE_EXCESS)."""
    with pytest.warns(UserWarning, match=r"triangle inequality.*paper-errata.md E22") as seen:
        load_scenario(write(tmp_path, "[plant.nominal]\ninertia = [0.01, 0.01, 0.1]\n"))
    assert len([w for w in seen if "triangle" in str(w.message)]) == 1
    msg = load_error(tmp_path, "[plant.nominal]\ninertia = [0.01, 0.01, 0.5]\n")
    assert msg == (
        "scenario t: plant.nominal.inertia = [0.01, 0.01, 0.5]: principal moments must satisfy I3 ≤ 10·(I1 + I2) "
        "(see docs/paper-errata.md E22)"
    )
