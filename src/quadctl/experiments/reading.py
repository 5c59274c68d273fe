"""The honest reading of a reproduction: one paragraph generated from the measured numbers, saying where the
paper's claims hold and where they do not.

Every sentence is conditional on the numbers (an ordering is stated only in the direction it was measured), and
each ordering it states for the shipped scenarios is asserted on the shortened runs by
``tests/experiments/test_experiment_claims.py``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from quadctl.experiments.mission import MissionExperiment
from quadctl.experiments.table4 import PAPER_STYLE_KEYS, Table4Experiment
from quadctl.experiments.testbed_exp import STOP_LIMIT_DEG, TestbedExperiment

__all__ = ["CHATTER_FRACTION", "TIE_RATIO", "honest_reading", "ranking", "summary_bullets", "tuned_caveats"]

#: How the reading names each controller in a sentence.
_PROSE = {
    "adsc": "ADSC",
    "lee": "the matched Lee",
    "pid": "the matched quaternion PID",
    "pid-euler": "the matched Euler PID",
    "pid-euler-paper": "the paper-style Euler PID",
    "lee-published": "Lee with the published gains",
    "adsc-noadapt": "ADSC with its adaptation frozen",
    "indi": "the matched INDI",
    "l1-lee": "the matched L1-Lee",
    "l1-lee-paper": "L1-Lee with the authors' L1 parameters",
}


def _prose(key: str) -> str:
    return _PROSE.get(key, key)


def _listing(items: Sequence[str]) -> str:
    """``a``, ``a and b``, ``a, b and c``."""
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def _span(vals: Sequence[float], fmt: str = "{:.2f}") -> str:
    lo, hi = min(vals), max(vals)
    return fmt.format(lo) if fmt.format(lo) == fmt.format(hi) else f"{fmt.format(lo)}–{fmt.format(hi)}"


_ORDINALS = ("first", "second", "third", "fourth", "fifth", "sixth", "seventh", "eighth", "ninth", "tenth")


def ranking(values: dict[str, float], measure: str, fmt: str) -> str:
    """One sentence ranking every controller of ``values`` (lower is better) by ``measure``, each value written
    with ``fmt``, and saying where ADSC stands; empty when there are fewer than two."""
    if len(values) < 2:
        return ""
    order = sorted(values, key=values.get)
    text = f"Ranked by {measure}: " + ", ".join(f"{_name(k)} {fmt.format(values[k])}" for k in order)
    if "adsc" in values:
        place = order.index("adsc")
        text += f"; ADSC is {_ORDINALS[place] if place < len(_ORDINALS) else place + 1} of {len(order)}"
    return text + "."


def _mission_sentences(m: MissionExperiment) -> list[str]:
    tot = {k: v["total"]["pos.norm.rms"] for k, v in m.metrics.items() if "total" in v}
    if "adsc" not in tot:
        return []
    s = []
    fair = {e.key: tot[e.key] for e in m.entries if e.setting == "fair" and e.key in tot}
    if fair:
        best = min(fair, key=fair.get)
        verdict = "has the lowest" if tot["adsc"] < fair[best] else "does not have the lowest"
        s.append(
            f"In the mission ADSC {verdict} whole-flight RMS position error of the bandwidth-matched controllers, "
            f"{tot['adsc']:.3f} m against "
            + _listing([f"{fair[k]:.3f} m ({_prose(k)})" for k in fair])
            + (
                ", Lee's large error being the steady sag of a controller without integral action under the "
                "+20 % mass, −10 % K_b mismatch"
                if "lee" in fair and fair["lee"] > 2 * tot["adsc"]
                else ""
            )
            + "."
        )
    if "adsc-noadapt" in tot:
        na = tot["adsc-noadapt"]
        if na > tot["adsc"]:
            s.append(
                f"With its adaptation frozen ADSC's error grows to {na:.3f} m, so the mission advantage "
                "comes from the adaptive terms, not from the surface design."
            )
        else:
            s.append(
                f"Freezing its adaptation does not hurt ({na:.3f} m), so the adaptive terms are not what "
                "makes ADSC track well here."
            )
    s.append(ranking(tot, "the mission's whole-flight RMS position error", "{:.3f} m"))
    return [x for x in s if x]


#: A baseline whose IAE_geo is at most this multiple of ADSC's is reported as a tie (or better).
TIE_RATIO = 1.01


def _table4_sentences(t: Table4Experiment) -> list[str]:
    r = t.runs
    cases = t.cases
    keys = {e.key for e in t.entries}
    s: list[str] = []
    if {"pid", "lee", "adsc"} <= keys:
        pid = [r[(c.scenario, "pid")].iae_geo / r[(c.scenario, "adsc")].iae_geo for c in cases]
        lee = [r[(c.scenario, "lee")].iae_geo / r[(c.scenario, "adsc")].iae_geo for c in cases]
        wins = sum(p > 1 and q > 1 for p, q in zip(pid, lee, strict=True))
        paper_pid = [c.paper[0] / c.paper[2] for c in cases]
        paper_lee = [c.paper[1] / c.paper[2] for c in cases]
        s.append(
            f"In Table 4 with the paper's two baselines matched in bandwidth ADSC has a lower IAE_geo than both in "
            f"{wins} of {len(cases)} cases, but the margins are small: PID/ADSC = {_span(pid)} and Lee/ADSC = "
            f"{_span(lee)}, against the paper's {_span(paper_pid, '{:.1f}')} and {_span(paper_lee, '{:.1f}')}."
        )
        rise = {}
        for k in ("adsc", "pid", "lee", "adsc-noadapt"):
            if k in keys:
                ratios = [
                    r[(d.scenario, k)].iae_geo / r[(u.scenario, k)].iae_geo
                    for u in cases
                    if not u.disturbed
                    for d in cases
                    if d.disturbed and d.amplitude == u.amplitude
                ]
                if ratios:
                    rise[k] = 100.0 * (sum(ratios) / len(ratios) - 1.0)
        if {"adsc", "pid", "lee"} <= rise.keys():
            s.append(
                f"The torque disturbance raises ADSC's IAE_geo by {rise['adsc']:.0f} % on average, the matched "
                f"PID's by {rise['pid']:.0f} % and Lee's by {rise['lee']:.0f} %"
                + (
                    f"; with its adaptation frozen ADSC's rises by {rise['adsc-noadapt']:.0f} %, so disturbance "
                    "rejection is where the adaptive terms pay off"
                    if "adsc-noadapt" in rise
                    else ""
                )
                + "."
            )
        if "adsc-noadapt" in keys:
            calm = [c for c in cases if not c.disturbed]
            dev = [
                100.0 * abs(r[(c.scenario, "adsc-noadapt")].iae_geo / r[(c.scenario, "adsc")].iae_geo - 1.0)
                for c in calm
            ]
            if calm:
                s.append(
                    f"Without disturbance the adaptation changes ADSC's IAE_geo by at most {max(dev):.1f} %: there "
                    "the step response is set by the matched linear gains, not by the adaptive law."
                )
        ties = [
            f"{_prose(e.key)} at {c.label} ({r[(c.scenario, e.key)].iae_geo:.0f} against "
            f"{r[(c.scenario, 'adsc')].iae_geo:.0f} deg·s)"
            for c in cases
            for e in t.entries
            if e.key not in ("adsc", "adsc-noadapt")
            and r[(c.scenario, e.key)].iae_geo <= TIE_RATIO * r[(c.scenario, "adsc")].iae_geo
        ]
        if ties:
            s.append("Within 1 % of ADSC or better: " + "; ".join(ties) + ".")
    if set(PAPER_STYLE_KEYS) <= keys:
        pid = [r[(c.scenario, "pid-euler-paper")].iae_geo / r[(c.scenario, "adsc")].iae_geo for c in cases]
        lee = [r[(c.scenario, "lee-published")].iae_geo / r[(c.scenario, "adsc")].iae_geo for c in cases]
        s.append(
            f"Against the paper-style baselines (an Euler PID with about half the bandwidth, Lee with the "
            f"published gains of a 4.34 kg vehicle) the margins grow to {_span(pid)}× (PID) and {_span(lee)}× "
            "(Lee): the size of the paper's margins depends on how the baselines were tuned, and even so ours "
            "stay well below the paper's."
        )
    big = [c for c in cases if c.amplitude == "±2π/3"]
    small = [c for c in cases if c.amplitude == "±π/3"]
    euler = [k for k in ("pid-euler-paper", "pid-euler") if k in keys]
    geo = [k for k in ("adsc", "pid", "lee") if k in keys]
    if big and euler and geo:
        e_max = min(r[(c.scenario, k)].max_err for c in big for k in euler)
        g_max = max(r[(c.scenario, k)].max_err for c in big for k in geo)
        text = (
            f"At ±2π/3 the Euler PIDs turn 240° the long way round (largest geodesic error ≥ {e_max:.0f}°, "
            f"against ≤ {g_max:.0f}° for ADSC, Lee and the quaternion PID, which take the 120° short way)"
        )
        if small:

            def growth(k: str) -> float:
                return sum(r[(c.scenario, k)].iae_geo for c in big) / sum(r[(c.scenario, k)].iae_geo for c in small)

            pp = sum(c.paper[0] for c in big) / sum(c.paper[0] for c in small)
            pl = sum(c.paper[1] for c in big) / sum(c.paper[1] for c in small)
            ge = [growth(k) for k in euler]
            gg = [growth(k) for k in geo]
            text += (
                f"; from ±π/3 to ±2π/3 the Euler PIDs' IAE_geo grows {_span(ge)}× and that of ADSC, Lee and the "
                f"quaternion PID {_span(gg)}× (the paper: PID {pp:.2f}×, Lee {pl:.2f}×)"
                + (
                    ", the paper's pattern, which supports the reading that its PID was an Euler-angle PID, though "
                    "its growth is larger than ours"
                    if min(ge) > max(gg)
                    else ", so the paper's pattern (PID growing, Lee not) is not reproduced"
                )
            )
        s.append(text + ".")
    total = {e.key: sum(r[(c.scenario, e.key)].iae_geo for c in cases) for e in t.entries}
    s.append(ranking(total, "Table 4's IAE_geo summed over the four cases", "{:.0f} deg·s"))
    if "adsc" in keys:
        scale = [c.paper[2] / r[(c.scenario, "adsc")].iae_geo for c in cases]
        s.append(
            f"The paper's absolute values cannot be matched: its units are not stated, and its ADSC values are "
            f"{_span(scale)}× ours in deg·s, a factor that is not constant across the cases."
        )
    return [x for x in s if x]


#: Fraction of control periods at a rotor limit above which the reading calls a controller chattering.
CHATTER_FRACTION = 0.2


def _discrete_rate_gain(tb: TestbedExperiment, key: str) -> float | None:
    """k_Ω·dt/J0,xx of a Lee entry on the testbed (the discrete rate loop is unstable above 2), else None."""
    entry = next(e for e in tb.entries if e.key == key)
    if entry.controller not in ("lee", "lee-published"):
        return None
    from quadctl.controllers.registry import make_controller

    ctrl: Any = make_controller(entry.controller, tb.scenario.nominal, dict(entry.overrides) or None)
    J_xx = float(tb.scenario.nominal.J[0, 0])
    return float(ctrl.gains.k_Omega[0]) * tb.scenario.timing.control_dt / J_xx


def _testbed_sentences(tb: TestbedExperiment) -> list[str]:
    m = tb.metrics
    reach = {k: max(v.max_roll, v.max_pitch) for k, v in m.items()}
    hit = [k for k in m if reach[k] > STOP_LIMIT_DEG]
    s = [
        f"On the 3-DOF testbed every controller stays inside the ±35° stops (largest encoder |roll| or |pitch| "
        f"{max(reach.values()):.1f}°)."
        if not hit
        else "On the 3-DOF testbed "
        + ", ".join(f"{_prose(k)} ({reach[k]:.1f}°)" for k in hit)
        + f" {'reaches' if len(hit) == 1 else 'reach'} the ±35° stops"
        + (
            f"; the others stay inside (largest encoder |roll| or |pitch| "
            f"{max(v for k, v in reach.items() if k not in hit):.1f}°)."
            if len(hit) < len(reach)
            else "."
        )
    ]
    fair = {k: m[k] for k in ("pid", "lee") if k in m}
    if "adsc" in m and fair:
        a = m["adsc"]

        def lowest(attr: str) -> bool:
            return getattr(a, attr) < min(getattr(v, attr) for v in fair.values())

        def against(attr: str) -> str:
            return " and ".join(f"{getattr(fair[k], attr):.0f} for {_prose(k)}" for k in fair)

        axes = ("roll", "pitch", "yaw")
        better = [ax for ax in axes if getattr(a, f"iae_{ax}") < min(getattr(v, f"iae_{ax}") for v in fair.values())]
        worse = [ax for ax in axes if ax not in better]
        text = (
            f"ADSC {'has' if lowest('iae_geo') else 'does not have'} the lowest geodesic IAE to the command "
            f"({a.iae_geo:.0f} deg·s against {against('iae_geo')}) "
            f"{'and' if lowest('iae_sum') == lowest('iae_geo') else 'but'} {'' if lowest('iae_sum') else 'not '}"
            f"the lowest per-axis Euler IAE sum ({a.iae_sum:.0f} against {against('iae_sum')})"
        )
        if better and worse:
            pitch = max(v.max_pitch for v in fair.values())
            text += f": it is better in {', '.join(better)} and worse in {', '.join(worse)}"
            if "pitch" in worse and a.max_pitch > pitch:
                text += (
                    f", its geodesic response to the combined roll/yaw steps passing through pitch (up to "
                    f"{a.max_pitch:.0f}° against {pitch:.0f}°), which the Euler metric counts against it"
                )
        s.append(text + ".")
    for k in (k for k, v in m.items() if v.sat_frac > CHATTER_FRACTION):
        text = f"At 100 Hz {_prose(k)} chatters ({100 * m[k].sat_frac:.0f} % of periods at a rotor limit)"
        gain = _discrete_rate_gain(tb, k)
        if gain is not None and gain > 2.0:
            text += (
                f": k_Ω·dt/J_xx = {gain:.2f} > 2, so its discrete rate loop is unstable at the testbed's control "
                "rate and only the rotor limits bound it; its testbed numbers say nothing about the control law"
            )
        s.append(text + ".")
    s.append(ranking({k: v.iae_geo for k, v in m.items()}, "the testbed's geodesic IAE to the command", "{:.0f} deg·s"))
    return [x for x in s if x]


def honest_reading(
    mission: MissionExperiment | None, table: Table4Experiment | None, testbed: TestbedExperiment | None
) -> str:
    """One paragraph, generated from the measured numbers: where the paper's claims hold and where not."""
    return " ".join(_sentences(mission, table, testbed))


def _sentences(
    mission: MissionExperiment | None, table: Table4Experiment | None, testbed: TestbedExperiment | None
) -> list[str]:
    s: list[str] = []
    if mission is not None:
        s += _mission_sentences(mission)
    if table is not None:
        s += _table4_sentences(table)
    if testbed is not None:
        s += _testbed_sentences(testbed)
    return s


def _name(key: str) -> str:
    return _PROSE.get(key, key).removeprefix("the matched ").removeprefix("the ")


def tuned_caveats(tuned: Any | None, tuned_mission: Any | None) -> list[str]:
    """The findings that come first in the summary: who is lowest once every controller is tuned with the same
    budget (:class:`~quadctl.experiments.tuned.TunedTable4` / ``TunedMission``), against ADSC."""
    s: list[str] = []
    if tuned is not None and "adsc" in tuned.controllers and len(tuned.controllers) > 1:
        cases = tuned.base.cases
        best = {c.scenario: min(tuned.controllers, key=lambda k: tuned.iae(c.scenario, k, True)) for c in cases}
        before = sum(min(tuned.controllers, key=lambda k: tuned.iae(c.scenario, k, False)) == "adsc" for c in cases)
        winners = sorted(set(best.values()), key=lambda k: -list(best.values()).count(k))
        w = winners[0]
        n = list(best.values()).count(w)
        if w == "adsc":
            s.append(
                f"After equal-budget tuning of every controller ADSC keeps the lowest Table-4 IAE_geo in {n} of "
                f"{len(cases)} cases."
            )
        else:
            below = [
                100.0 * (1.0 - tuned.iae(c.scenario, w, True) / tuned.iae(c.scenario, "adsc", True))
                for c in cases
                if best[c.scenario] == w
            ]
            tail = (
                f"with the Table-4 gains ADSC was lowest in {before} of {len(cases)}, so its Table-4 lead comes from "
                "the baselines' tuning"
                if before
                else "ADSC was not the lowest with the Table-4 gains either"
            )
            s.append(
                f"Caveat: after equal-budget tuning of every controller {_name(w)} has the lowest Table-4 IAE_geo in "
                f"{n} of {len(cases)} cases ({_span(below, '{:.1f}')} % below ADSC); {tail}."
            )
    if tuned_mission is not None and "adsc" in tuned_mission.controllers and len(tuned_mission.controllers) > 1:
        tm = tuned_mission
        w = min(tm.controllers, key=lambda k: tm.rms(k, True))
        a = tm.rms("adsc", True)
        if w == "adsc":
            s.append(f"After equal-budget tuning ADSC keeps the lowest mission RMS ‖e_p‖ ({a:.3f} m).")
        else:
            s.append(
                f"Caveat: after equal-budget tuning {_name(w)} has the lowest mission RMS ‖e_p‖, "
                f"{tm.rms(w, True):.3f} m against ADSC's {a:.3f} m."
            )
    return s


def summary_bullets(
    mission: MissionExperiment | None,
    table: Table4Experiment | None,
    testbed: TestbedExperiment | None,
    tuned: Any | None = None,
    tuned_mission: Any | None = None,
) -> list[str]:
    """The summary as bullets: the equal-budget caveats first, then every sentence of :func:`honest_reading`."""
    return tuned_caveats(tuned, tuned_mission) + _sentences(mission, table, testbed)
