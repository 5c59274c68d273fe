"""Every ordering or bound the report's honest reading claims, asserted on the shortened (quick) runs.

The quick runs are: mission 20 s (take-off, the hover with its three gusts, the start of the path), Table 4
6.5 s (roll jumps at 2.5 and 4.5 s, yaw at 5.5 s, the first torque hit at 3.3 s), testbed 17.5 s (impacts at 7 s
and 16 s).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from quadctl.controllers.adsc import ADSCGains
from quadctl.controllers.gains import as_overrides
from quadctl.experiments import testbed_exp
from quadctl.experiments.common import run_entry
from quadctl.experiments.report import Reproduction
from quadctl.experiments.table4 import TABLE4_CASES
from quadctl.scenarios import load_scenario
from quadctl.sensors.encoders import encoder_reading

pytestmark = pytest.mark.filterwarnings("ignore::quadctl.errors.NonPhysicalInertiaWarning")


#: Largest geodesic error [deg] of a controller that takes the 120° short way (120° step plus overshoot).
SHORT_WAY_MAX_DEG = 125.0
#: The same under the torque disturbance and hits.
SHORT_WAY_MAX_DIST_DEG = 130.0
#: Above this geodesic error [deg] a ±120° roll jump went the long way (240°) round.
LONG_WAY_MIN_DEG = 150.0
#: Overshoot [deg] beyond the static give of the spring-damper stop when the vehicle arrives at speed.
STOP_OVERSHOOT_DEG = 2.0
#: Margin [deg] over the ±35° stops allowed in the experiment runs (which never reach the stops).
STOP_MARGIN_DEG = 3.0
#: Upper bound of the matched baselines' IAE_geo over ADSC's that the report calls "small margins".
SMALL_MARGIN = 1.5


def iae(rep: Reproduction, scenario: str, key: str) -> float:
    return rep.table4.runs[(scenario, key)].iae_geo


# ------------------------------------------------------------------------------------------------ mission


@pytest.mark.slow
def test_mission_adsc_beats_matched_baselines_and_its_frozen_self(quick_report: Reproduction) -> None:
    rms = {k: v["total"]["pos.norm.rms"] for k, v in quick_report.mission.metrics.items()}
    assert rms["adsc"] < rms["pid"] < rms["lee"]
    assert rms["adsc"] < 0.5 * rms["adsc-noadapt"]  # the adaptive terms carry the advantage
    assert rms["lee"] > 2 * rms["adsc"]  # no integral action: a steady sag under the mass/K_b mismatch
    hover = quick_report.mission.metrics["lee"]["hover"]
    assert hover["pos.z.max"] > 0.4  # the sag is vertical


# ------------------------------------------------------------------------------------------------ Table 4


def test_euler_pid_turns_the_long_way_at_two_thirds_pi(quick_report: Reproduction) -> None:
    runs = quick_report.table4.runs
    for case in TABLE4_CASES:
        bound = SHORT_WAY_MAX_DIST_DEG if case.disturbed else SHORT_WAY_MAX_DEG
        for key in ("adsc", "pid", "lee"):
            assert runs[(case.scenario, key)].max_err <= bound, (case.scenario, key)
        for key in ("pid-euler", "pid-euler-paper"):
            err = runs[(case.scenario, key)].max_err
            if case.amplitude == "±2π/3":
                assert err > LONG_WAY_MIN_DEG, (case.scenario, key)
            else:  # a ±π/3 jump is 120° either way: no long way round
                assert err <= SHORT_WAY_MAX_DIST_DEG + 15.0, (case.scenario, key)


def test_fair_table_adsc_lowest_but_small_margins(quick_report: Reproduction) -> None:
    for case in TABLE4_CASES:
        a = iae(quick_report, case.scenario, "adsc")
        for key in ("pid", "lee"):
            assert 1.0 < iae(quick_report, case.scenario, key) / a < SMALL_MARGIN, (case.scenario, key)
        # ... far from the paper's margins
        assert case.paper[0] / case.paper[2] > 3 * SMALL_MARGIN and case.paper[1] / case.paper[2] > 2 * SMALL_MARGIN


def test_paper_style_margins_exceed_fair_margins(quick_report: Reproduction) -> None:
    for case in TABLE4_CASES:
        a = iae(quick_report, case.scenario, "adsc")
        assert iae(quick_report, case.scenario, "pid-euler-paper") / a > iae(quick_report, case.scenario, "pid") / a
        assert iae(quick_report, case.scenario, "lee-published") / a > iae(quick_report, case.scenario, "lee") / a
        assert iae(quick_report, case.scenario, "pid-euler-paper") / a > SMALL_MARGIN
        # ... yet below the paper's margins
        assert iae(quick_report, case.scenario, "pid-euler-paper") / a < case.paper[0] / case.paper[2]
        assert iae(quick_report, case.scenario, "lee-published") / a < case.paper[1] / case.paper[2]


def test_disturbance_hurts_adsc_least(quick_report: Reproduction) -> None:
    def rise(key: str) -> float:
        pairs = [
            (u, d)
            for u in TABLE4_CASES
            for d in TABLE4_CASES
            if not u.disturbed and d.disturbed and u.amplitude == d.amplitude
        ]
        return float(
            np.mean([iae(quick_report, d.scenario, key) / iae(quick_report, u.scenario, key) for u, d in pairs])
        )

    assert rise("adsc") < rise("pid") and rise("adsc") < rise("lee")
    assert rise("adsc") < rise("adsc-noadapt")  # the adaptation is what rejects the disturbance


def test_adaptation_changes_little_without_disturbance(quick_report: Reproduction) -> None:
    for case in TABLE4_CASES:
        if not case.disturbed:
            ratio = iae(quick_report, case.scenario, "adsc-noadapt") / iae(quick_report, case.scenario, "adsc")
            assert abs(ratio - 1.0) < 0.02, case.scenario
    assert "Without disturbance the adaptation changes ADSC's IAE_geo by at most" in quick_report.reading


def test_euler_pid_grows_more_from_third_to_two_thirds_pi(quick_report: Reproduction) -> None:
    def growth(key: str) -> float:
        big = sum(iae(quick_report, c.scenario, key) for c in TABLE4_CASES if c.amplitude == "±2π/3")
        small = sum(iae(quick_report, c.scenario, key) for c in TABLE4_CASES if c.amplitude == "±π/3")
        return big / small

    geometric = max(growth(k) for k in ("adsc", "pid", "lee"))
    assert min(growth("pid-euler"), growth("pid-euler-paper")) > geometric
    assert "the paper's pattern, which supports the reading" in quick_report.reading


# ------------------------------------------------------------------------------------------------ testbed


def test_testbed_stops_hold_under_the_impacts(quick_report: Reproduction) -> None:
    """Every controller completes, and all but lee-published (whose rate loop is unstable at 100 Hz, the chatter
    claim below) keep the gimbal off its stops; the reading names the one that reaches them."""
    tb = quick_report.testbed
    assert max(float(np.asarray(t)) for t in tb.scenario.plant.dist.impacts.t0[:2]) < tb.scenario.duration
    for key, m in tb.metrics.items():
        assert m.status == "COMPLETED", key
        if key == "lee-published":
            continue
        assert m.max_roll <= testbed_exp.STOP_LIMIT_DEG + STOP_MARGIN_DEG, key
        assert m.max_pitch <= testbed_exp.STOP_LIMIT_DEG + STOP_MARGIN_DEG, key
    hit = [k for k, m in tb.metrics.items() if max(m.max_roll, m.max_pitch) > testbed_exp.STOP_LIMIT_DEG]
    assert set(hit) <= {"lee-published"}
    if hit:
        assert "Lee with the published gains (" in quick_report.reading and "the ±35° stops" in quick_report.reading


def test_testbed_stops_hold_against_a_command_beyond_them(quick_report: Reproduction) -> None:
    """Roll commanded to ±60°, beyond the ±35° stop: the stop engages and holds, yielding no more than its spring
    allows under full rotor authority (same compiled program as the quick testbed run: only the amplitude leaf
    changes)."""
    sc = load_scenario("paper-testbed").with_options(duration=testbed_exp.QUICK_DURATION, seed=0)
    tr = dataclasses.replace(sc.trajectory, amplitude=jnp.asarray(np.radians([60.0, 0.0, 45.0])))
    sc = dataclasses.replace(sc, trajectory=tr)
    entry = testbed_exp.default_entries(sc)[0]
    assert entry.key == "adsc"
    result = run_entry(sc, entry)
    roll = np.abs(encoder_reading(np.radians(result.euler))[:, 0])
    # the spring of the stop yields by τ_max/k under the full roll authority τ_max = K_b l (Ω²max − Ω²min)
    p, gb = sc.plant.params, sc.plant.gimbal
    tau_max = float(p.K_b * p.l * (p.omega_max**2 - p.omega_min**2))
    give = np.degrees(tau_max / float(gb.k_stop))
    assert 3.0 < give < 8.0
    assert roll.max() > testbed_exp.STOP_LIMIT_DEG + 0.5 * give  # pressed hard into the stop ...
    # ... which holds: no flip over; at most the static give plus the overshoot of arriving at speed
    assert roll.max() <= testbed_exp.STOP_LIMIT_DEG + give + STOP_OVERSHOOT_DEG
    assert roll[-10:].max() <= testbed_exp.STOP_LIMIT_DEG + give  # pressed statically: the static give
    assert result.status.name == "COMPLETED"


def test_testbed_adsc_better_in_roll_worse_in_pitch_and_yaw(quick_report: Reproduction) -> None:
    """ADSC removes the pendulum/friction roll offset best, but its geodesic yaw-roll steps couple most into
    pitch, and its yaw is slowest (the per-axis claims of the reading)."""
    m = quick_report.testbed.metrics
    for key in ("lee", "pid"):
        assert m["adsc"].iae_roll < m[key].iae_roll, key
        assert m["adsc"].iae_pitch > m[key].iae_pitch, key
        assert m["adsc"].iae_yaw > m[key].iae_yaw, key
    assert "better in roll and worse in pitch, yaw" in quick_report.reading
    for key in ("lee", "pid"):  # its pitch excursion the largest
        assert m["adsc"].max_pitch > m[key].max_pitch, key
    # the geodesic IAE within 5 % of the better matched baseline's, and the reading's verdict follows the numbers
    best = min(m["lee"].iae_geo, m["pid"].iae_geo)
    assert m["adsc"].iae_geo < 1.05 * best
    lowest = m["adsc"].iae_geo < best
    assert ("ADSC has the lowest geodesic IAE to the command" in quick_report.reading) == lowest


def test_testbed_chatter_claim(quick_report: Reproduction) -> None:
    """The reading calls a controller 'chattering' iff more than 20 % of its periods hit a rotor limit; the
    matched controllers and ADSC do not."""
    m = quick_report.testbed.metrics
    for key in ("adsc", "lee", "pid"):
        assert m[key].sat_frac < 0.2, key
    chatter = [k for k, v in m.items() if v.sat_frac > 0.2]
    assert chatter == ["lee-published"]
    assert f"Lee with the published gains chatters ({100 * m['lee-published'].sat_frac:.0f} % of periods" in (
        quick_report.reading
    )
    assert "k_Ω·dt/J_xx = 2.54 > 2" in quick_report.reading  # 2.54 N m s/rad · 0.01 s / 0.01 kg m²


def test_testbed_adsc_gains_are_the_testbed_ones(quick_report: Reproduction) -> None:
    adsc = next(e for e in quick_report.testbed.entries if e.key == "adsc")
    assert np.allclose(adsc.overrides["K_R"], [6.0, 6.0, 3.0])
    assert set(as_overrides(ADSCGains.testbed())) == set(adsc.overrides)
