"""The HTML of the reproduction report: the page, its sections and tables (:func:`html_page`, called by
:func:`quadctl.experiments.report.reproduce`). Everything here turns measured numbers into text; nothing runs.
"""

from __future__ import annotations

import base64
import html
import math
import re
from collections.abc import Mapping, Sequence
from importlib import resources
from typing import Any

from quadctl.controllers.gains_file import GainsFile
from quadctl.experiments.common import EXPERIMENTS, MATCHED_RULE, software_versions
from quadctl.experiments.estimated import EstimatedExperiment
from quadctl.experiments.mission import MissionExperiment
from quadctl.experiments.reading import tuned_caveats
from quadctl.experiments.reproduction import (
    ESTIMATED_FIGURES,
    IAE_DEFINITION,
    MISSION_FIGURES,
    TABLE4_FIGURES,
    TESTBED_FIGURES,
    FigureSpec,
    Reproduction,
)
from quadctl.experiments.table4 import FAIR_KEYS, PAPER_STYLE_KEYS, Table4Experiment
from quadctl.experiments.testbed_exp import AXES, TestbedExperiment
from quadctl.experiments.tuned import NOISE_CHECK, TunedMission, TunedTable4

__all__ = ["html_page", "num"]


_CSS = """
body { font-family: system-ui, sans-serif; max-width: 1200px; margin: 2em auto; padding: 0 1em; color: #222;
       line-height: 1.45; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em; margin-top: 2em; }
table { border-collapse: collapse; margin: .8em 0 1.4em; font-size: .85em; display: block; max-width: 100%;
        overflow-x: auto; }
th, td { border: 1px solid #ccc; padding: .25em .5em; text-align: right; }
th { background: #f2f2f2; } td:first-child, th:first-child { text-align: left; }
td.paper { background: #fff7e6; } th.paper { background: #ffe9bf; }
figure { margin: 1em 0 2em; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: .9em; color: #555; }
pre { background: #f7f7f7; border: 1px solid #ddd; padding: .6em; overflow-x: auto; font-size: .8em;
      white-space: pre-wrap; overflow-wrap: anywhere; }
nav.toc { background: #fafafa; border: 1px solid #ddd; padding: .4em 1em; font-size: .9em; }
nav.toc ol { margin: .3em 0; } .caveat { font-weight: bold; }
.reading { background: #eef5ff; border-left: 4px solid #4a7ebb; padding: .8em 1em; }
.note { color: #666; font-size: .9em; }
"""


def _e(x: Any) -> str:
    """Text for an HTML text node (quotes kept as they are, so TOML reads as written)."""
    return html.escape(str(x), quote=False)


def num(x: float, digits: int = 1) -> str:
    """A table cell: ``digits`` decimals, or ``nan``."""
    return "nan" if math.isnan(x) else f"{x:.{digits}f}"


def _table(head: Sequence[str], rows: Sequence[Sequence[str]], paper_cols: Sequence[int] = ()) -> str:
    th = "".join(
        f'<th class="paper">{_e(h)}</th>' if i in paper_cols else f"<th>{_e(h)}</th>" for i, h in enumerate(head)
    )
    body = "".join(
        "<tr>"
        + "".join(
            f'<td class="paper">{_e(c)}</td>' if i in paper_cols else f"<td>{_e(c)}</td>" for i, c in enumerate(r)
        )
        + "</tr>"
        for r in rows
    )
    return f"<table><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>"


def _figure_html(name: str, caption: str, png: bytes) -> str:
    data = base64.b64encode(png).decode("ascii")
    return (
        f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,{data}">'
        f'<figcaption>{_e(caption)} <span class="note">({_e(name)})</span></figcaption></figure>'
    )


def _mission_html(m: MissionExperiment) -> str:
    phases = m.phases()
    head = ["controller", "setting", *(f"{p} {w}" for p in phases for w in ("RMS", "max"))]
    rows = []
    for e in m.entries:
        q = m.metrics[e.key]
        rows.append([e.key, e.setting, *(num(q[p][f"pos.norm.{w}"], 3) for p in phases for w in ("rms", "max"))])
    status = "; ".join(f"{k}: {tr.message}" for k, tr in m.traces.items())
    return (
        "<h2>1. Mission (Figs 3–7)</h2>"
        f"<p>Scenario <code>{_e(m.scenario.name)}</code>, {m.scenario.duration:g} s: {_e(m.scenario.description)} "
        "The command p_c equals the desired p_d (the optional prefilter of spec §5.1 is a no-op).</p>"
        "<p><b>RMS and max of ‖e_p‖ = ‖p − p_d‖ [m] per phase</b> (file <code>mission_errors.csv</code>).</p>"
        + _table(head, rows)
        + f'<p class="note">Runs: {_e(status)}.</p>'
    )


def _comparison_html(t: Table4Experiment, keys: Sequence[str], title: str) -> str:
    head = [
        "case",
        f"PID ({keys[0]})",
        f"Lee ({keys[1]})",
        "ADSC",
        "IAE_eul PID",
        "IAE_eul Lee",
        "IAE_eul ADSC",
        "steady PID [deg]",
        "steady Lee [deg]",
        "steady ADSC [deg]",
        "paper PID",
        "paper Lee",
        "paper Proposed",
        "ours PID/ADSC",
        "ours Lee/ADSC",
        "paper PID/Proposed",
        "paper Lee/Proposed",
    ]
    rows = []
    for r in t.comparison(keys):
        rows.append(
            [
                r["case"],
                num(r["PID"]),
                num(r["Lee"]),
                num(r["ADSC"]),
                num(r["PID_eul"]),
                num(r["Lee_eul"]),
                num(r["ADSC_eul"]),
                num(r["PID_steady"], 2),
                num(r["Lee_steady"], 2),
                num(r["ADSC_steady"], 2),
                f"{r['paper_PID']:.0f}",
                f"{r['paper_Lee']:.0f}",
                f"{r['paper_Proposed']:.0f}",
                num(r["PID/ADSC"], 2),
                num(r["Lee/ADSC"], 2),
                num(r["paper_PID/Proposed"], 2),
                num(r["paper_Lee/Proposed"], 2),
            ]
        )
    return f"<h3>{_e(title)}</h3>" + _table(head, rows, paper_cols=(10, 11, 12, 15, 16))


def _table4_html(t: Table4Experiment) -> str:
    allrows = [
        [
            r["scenario"],
            r["controller"],
            r["setting"],
            num(r["IAE_geo_deg_s"]),
            num(r["IAE_eul_deg_s"]),
            num(r["steady_err_deg"], 2),
            num(r["max_err_deg"]),
            r["status"],
        ]
        for r in t.rows()
    ]
    return (
        "<h2>2. Table 4: attitude pulse trains</h2>"
        "<p>Attitude-only plant (p, v frozen), uncertain true plant with 20 ms motor lag, collective at nominal "
        "hover; roll ±A every 2 s from 0.5 s, yaw ±A every 4 s from 1.5 s (spec §5.2). IAE_geo, IAE_eul in deg·s "
        "(ours, first columns); the paper's numbers (shaded) have unknown units. Ratios are IAE_geo of the "
        "baseline over ADSC's.</p>"
        + _comparison_html(
            t,
            PAPER_STYLE_KEYS,
            "Paper-style baselines: Euler PID with PX4-like outer gains and "
            "about half the matched attitude bandwidth (pid-euler-paper), Lee with the published "
            "gains (lee-published)  — table4_paper_style.csv",
        )
        + _comparison_html(
            t, FAIR_KEYS, "Fair: bandwidth-matched baselines (pid = PX4-like quaternion PID, lee) — table4_fair.csv"
        )
        + "<details><summary>Every run, including the matched Euler PID (pid-euler: the Euler structure without "
        "the tuning) and ADSC with its adaptation frozen (adsc-noadapt) — table4_runs.csv</summary>"
        + _table(
            [
                "scenario",
                "controller",
                "setting",
                "IAE_geo [deg s]",
                "IAE_eul [deg s]",
                "steady [deg]",
                "max [deg]",
                "status",
            ],
            allrows,
        )
        + "</details>"
    )


def _gains_html(rep: Reproduction) -> str:
    if not rep.gains:
        return (
            "<h2>Gains files</h2><p>None (no <code>--gains</code>): every controller flies its registry gains "
            "(ADSC's <code>ADSCGains.default()</code>, <code>ADSCGains.testbed()</code> on the testbed, and the "
            "matched and paper-style baselines above).</p>"
        )
    rows = [[c, str(g.path), g.sha256] for c, g in rep.gains.items()]
    texts = "".join(
        f"<h3><code>{_e(g.path)}</code> ({_e(c)})</h3><pre>{_e(g.text)}</pre>" for c, g in rep.gains.items()
    )
    return (
        "<h2>Gains files</h2><p><b>These runs are not on the registry's gains.</b> Each file below was laid over "
        "every entry of the controller it names, in every experiment where that controller appears (the file's "
        "values replace the entry's; its other gains keep the entry's values), and the <i>setting</i> column of "
        "those runs names the file.</p>" + _table(["controller", "file", "SHA-256"], rows) + texts
    )


def _tuning_record_html(files: Mapping[str, GainsFile]) -> str:
    """The tuning record of equal-budget gains files: budget, costs default → tuned, and the files themselves."""
    from quadctl.tune import CostWeights

    w = CostWeights()

    def cost(meta: Any, key: str) -> str:
        v = meta.get(key)
        return "—" if v is None else f"{float(v):.5g}"

    def pct(meta: Any, key: str) -> str:
        v = meta.get(key)
        return "—" if v is None else f"{100 * float(v):.1f} %"

    meta_rows = [
        [
            k,
            f.path.name,
            f.sha256[:12],
            str(f.meta.get("method", "—")),
            str(f.meta.get("budget", "—")),
            str(f.meta.get("trial_batch", 1)),
            str(f.meta.get("simulated_steps", "—")),
            f"{cost(f.meta, 'default_cost')} → {cost(f.meta, 'cost')}",
            f"{cost(f.meta, 'held_out_default_cost')} → {cost(f.meta, 'held_out_cost')}",
            f"{cost(f.meta, 'held_out_default_iae_att')} → {cost(f.meta, 'held_out_iae_att')}",
            f"{pct(f.meta, 'held_out_default_sat_fraction')} → {pct(f.meta, 'held_out_sat_fraction')}",
            str(f.meta.get("held_out_plants", "—")),
        ]
        for k, f in files.items()
    ]
    texts = "".join(
        f"<h3><code>{_e(f.path.name)}</code> ({_e(k)}, SHA-256 {_e(f.sha256)})</h3><pre>{_e(f.text)}</pre>"
        for k, f in files.items()
    )
    return (
        "<p><b>Tuning record</b> (from the files; default → tuned. Cost = the tuning cost of quadctl.tune with "
        f"its default weights, ({w.w_p:g} ∫‖e_p‖ dt + {w.w_att:g} ∫|θ_att| dt + {w.w_u:g} effort)/T + "
        f"{w.w_sat:g} · saturated fraction + {w.w_fail:g} · [failed], on the tuning plants and on held-out plants "
        "of the same distributions, with two of its terms on the held-out plants).</p>"
        + _table(
            [
                "controller",
                "file",
                "SHA-256",
                "method",
                "trials",
                "trials per batch",
                "simulated steps",
                "tuning cost",
                "held-out cost",
                "held-out ∫|θ_att| dt [rad s]",
                "held-out saturated periods",
                "held-out plants",
            ],
            meta_rows,
        )
        + "<details><summary>The tuned gains files</summary>"
        + texts
        + "</details>"
    )


def _budget_html(b: Mapping[str, Any], ctrls: Sequence[str], what: str, folder: str, flags: str) -> str:
    """The sentences (HTML, no paragraph) saying what equal budget the gains files of a comparison had."""
    return (
        f"Every controller of the fair {what} comparison ({_e(', '.join(ctrls))}) was tuned by "
        f"<code>quadctl tune</code> with the same budget: scenario <code>{_e(b['scenario'])}</code>, method "
        f"{_e(b['method'])}, {_e(b['budget'])} trials of {_e(b['plants'])} sampled plants each "
        f"({_e(b['simulated_steps'])} simulated vehicle-steps per controller), seed {_e(b['seed'])}"
        + ("" if b["equal"] else " — <b>the files do not all record the same budget</b>")
        + f". The gains ship with quadctl (<code>quadctl/experiments/{folder}*.toml</code>, regenerated by "
        f"<code>python -m quadctl.experiments.tuned --budget N{flags}</code>)."
    )


def _overridden_note(overridden: Sequence[str], what: str) -> str:
    if not overridden:
        return ""
    return f' <span class="note">For {", ".join(overridden)} the "{what}" are those of the --gains file.</span>'


def _lowest(shown: Mapping[str, str]) -> str:
    """The key with the lowest value as shown in the table, or ``tie: a, b`` when the shown values are equal."""
    best = min(shown, key=lambda k: float(shown[k]))
    tied = [k for k in shown if shown[k] == shown[best]]
    return best if len(tied) == 1 else f"tie: {', '.join(tied)}"


def _tuned_html(tt: TunedTable4, overridden: Sequence[str]) -> str:
    ctrls = tt.controllers
    head = ["case", *(f"{k} {which}" for k in ctrls for which in ("Table-4 gains", "tuned")), "lowest (tuned)"]
    rows = []
    for c in tt.base.cases:
        best = _lowest({k: num(tt.iae(c.scenario, k, True)) for k in ctrls})
        rows.append([c.label, *(num(tt.iae(c.scenario, k, t)) for k in ctrls for t in (False, True)), best])
    return (
        "<h2>Equal-budget tuned: Table 4</h2>"
        + "<p>"
        + _budget_html(tt.budget(), ctrls, "Table-4", "tuned/", "")
        + " They are flown here on the four cases; IAE_geo in deg·s (table4_tuned.csv)."
        + _overridden_note(overridden, "Table-4 gains")
        + "</p>"
        + _table(head, rows)
        + f'<p class="reading">{_e(tt.reading())}</p>'
        + _tuning_record_html(tt.files)
    )


def _tuned_mission_html(tm: TunedMission, overridden: Sequence[str]) -> str:
    ctrls, phases = tm.controllers, tm.base.phases()
    head = ["phase", *(f"{k} {which}" for k in ctrls for which in ("default", "tuned")), "lowest (tuned)"]

    def rows(noisy: bool) -> list[list[str]]:
        out = []
        for ph in phases:
            if not all(ph in tm.metrics(k, t, noisy) for k in ctrls for t in (False, True)):
                continue
            best = _lowest({k: num(tm.rms(k, True, ph, noisy), 3) for k in ctrls})
            out.append([ph, *(num(tm.rms(k, t, ph, noisy), 3) for k in ctrls for t in (False, True)), best])
        return out

    status = "; ".join(f"{k}: {tm.status(k, True)}, with noise {tm.status(k, True, noisy=True)}" for k in ctrls)
    n = NOISE_CHECK
    extra = [k for k in ctrls if k not in tm.base.metrics]
    also = (
        f" ({', '.join(extra)}, not in the mission table, {'is' if len(extra) == 1 else 'are'} flown for this "
        "with the registry gains)"
        if extra
        else ""
    )
    return (
        "<h2>Equal-budget tuned: mission</h2>"
        + "<p>"
        + _budget_html(tm.budget(), ctrls, "mission", "tuned/mission/", f" --scenario {tm.budget()['scenario']}")
        + " They are flown here on the mission above, beside the same controllers with their default gains"
        + also
        + "; RMS ‖e_p‖ [m] per phase (mission_tuned.csv)."
        + _overridden_note(overridden, "default gains")
        + "</p>"
        + _table(head, rows(False))
        + f"<p><b>Noisy check:</b> the same mission and gains with sensor noise σ_p = {n['sigma_p']:g} m, "
        f"σ_v = {n['sigma_v']:g} m/s, σ_R = {n['sigma_R_deg']:g}°, σ_gyro = {n['sigma_gyro']:g} rad/s (the top of "
        "the noise the mission's tuning plants had; the mission itself is noise-free). RMS ‖e_p‖ [m]:</p>"
        + _table(head, rows(True))
        + f'<p class="note">Tuned runs: {_e(status)}.</p>'
        + f'<p class="reading">{_e(tm.reading())}</p>'
        + _tuning_record_html(tm.files)
    )


def _testbed_html(tb: TestbedExperiment) -> str:
    rows = [
        [
            r["controller"],
            r["setting"],
            num(r["IAE_roll_deg_s"]),
            num(r["IAE_pitch_deg_s"]),
            num(r["IAE_yaw_deg_s"]),
            num(r["IAE_sum_deg_s"]),
            num(r["IAE_geo_deg_s"]),
            num(r["max_abs_roll_deg"], 2),
            num(r["max_abs_pitch_deg"], 2),
            f"{100 * r['rotor_limit_fraction']:.1f} %",
            r["status"],
        ]
        for r in tb.rows()
    ]
    return (
        "<h2>3. 3-DOF testbed (Figs 10–12)</h2>"
        f"<p>Scenario <code>{_e(tb.scenario.name)}</code>, {tb.scenario.duration:g} s: "
        f"{_e(tb.scenario.description)} ADSC flies with ADSCGains.testbed() (K_R = (6, 6, 3), K_ω = (20, 20, 10), "
        "τ_R = 0.05 s, τ_ω = 0.02 s, γ_ω = 20); lee, pid, indi and l1-lee are matched to those gains by the rule "
        "above; the "
        "paper-style baselines keep their registry gains. Per-axis IAE = ∫|wrap(Θ_c,i − Θ_enc,i)| dt of the "
        "encoder reading (truth quantised to 0.02°) against the command, in deg·s; IAE_geo from the true attitude."
        "</p>"
        + _table(
            [
                "controller",
                "setting",
                "IAE roll",
                "IAE pitch",
                "IAE yaw",
                "IAE sum",
                "IAE_geo",
                "max |roll| [deg]",
                "max |pitch| [deg]",
                "periods at a rotor limit",
                "status",
            ],
            rows,
        )
        + '<p class="note">File testbed_iae.csv.</p>'
        + _estimation_html(tb)
    )


def _axis_error_table(first: str, rows: Sequence[Mapping[str, Any]]) -> str:
    """A table of estimate-against-encoder errors: the ``first`` column, RMS and max per axis [deg], the status."""
    cells = [
        [r[first], *(num(r[f"{m}_{ax}_deg"], 2) for m in ("RMS", "max_abs") for ax in AXES), r["status"]] for r in rows
    ]
    return _table([first, *(f"{m} {ax} [deg]" for m in ("RMS", "max") for ax in AXES), "status"], cells)


def _estimation_html(tb: TestbedExperiment) -> str:
    """The paper's estimation comparison: the estimate the controller read against the encoders, per axis."""
    return (
        "<h3>Estimation comparison</h3>"
        f"<p>The attitude estimate each controller read (estimator <code>{_e(tb.estimator)}</code>), as ZYX Euler "
        "angles, against the encoders (the testbed's truth, quantised to 0.02°): RMS and max of "
        "wrap(Θ̂_i − Θ_enc,i) over the run, per axis, in degrees."
        + (
            " With noisy-truth the estimate is the white-noise state measurement, not a filter: the table shows "
            "that noise (the two-IMU MEKF loop is the scenario paper-testbed, docs/reproduction.md)."
            if tb.estimator == "noisy-truth"
            else ""
        )
        + "</p>"
        + _axis_error_table("controller", tb.estimation_rows())
        + '<p class="note">File testbed_estimation.csv.</p>'
    )


def _estimated_html(ex: EstimatedExperiment) -> str:
    """The experiments with the estimator in the loop beside their truth-fed numbers, and the testbed estimators."""
    rows = [
        [
            r["experiment"],
            r["controller"],
            r["estimator"],
            r["metric"],
            f"{r['truth_fed']:.4g}",
            f"{r['estimated']:.4g}",
            f"{r['loss_percent']:+.1f} %",
            r["status"],
        ]
        for r in ex.table_rows()
    ]
    return (
        "<h2>4. Estimator in the loop</h2>"
        "<p>The mission and the first Table-4 case flown on their estimated twins (paper-mission-estimated: two "
        "BMI088-class IMUs, motion capture, rotor vibration, the MEKF; paper-table4-estimated: one "
        "BMI088-class IMU, the MEKF; both without magnetometer), beside the same controller reading the true state "
        "(the numbers of sections 1 and 2). Same vehicle, disturbances and reference: the difference is what the "
        "estimate costs.</p>"
        + _table(
            ["experiment", "controller", "estimator", "metric", "truth-fed", "estimated", "change", "status"], rows
        )
        + '<p class="note">File estimated_loop.csv.</p>'
        + "<h3>Testbed: each attitude estimator against the encoders</h3>"
        "<p>ADSC (testbed gains) on the testbed with each estimator in the loop; RMS and max of "
        "wrap(Θ̂_i − Θ_enc,i) per axis [deg] (the error over time is the figure below).</p>"
        + _axis_error_table("estimator", ex.estimator_rows())
        + '<p class="note">File testbed_estimators.csv.</p>'
        + f'<p class="reading">{_e(" ".join(ex.reading()))}</p>'
    )


def _scenario_text(name: str) -> str:
    path = resources.files("quadctl.scenarios").joinpath(f"{name}.toml")
    return path.read_text(encoding="utf-8") if path.is_file() else f"# {name}: not a shipped scenario"


def html_page(rep: Reproduction, figures: list[tuple[str, str, bytes]]) -> str:
    """The whole self-contained ``report.html`` of a reproduction, figures embedded."""
    fig_by_name = {name: (caption, png) for name, caption, png in figures}

    def figs(specs: Sequence[FigureSpec]) -> str:
        return "".join(_figure_html(n, *fig_by_name[n]) for n, _, _ in specs if n in fig_by_name)

    scen: list[tuple[str, float]] = []
    if rep.mission is not None:
        scen.append((rep.mission.scenario.name, rep.mission.scenario.duration))
    if rep.table4 is not None:
        scen += [(c.scenario, rep.table4.scenarios[c.scenario].duration) for c in rep.table4.cases]
    if rep.testbed is not None:
        scen.append((rep.testbed.scenario.name, rep.testbed.scenario.duration))
    versions = software_versions()
    quick = (
        '<p class="note"><b>Quick mode:</b> every run is shortened (durations below), so these numbers are '
        "a smoke test, not the paper's experiments.</p>"
        if rep.quick
        else ""
    )
    parts = [
        '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
        "<title>quadctl reproduction report</title>"
        f"<style>{_CSS}</style></head><body>",
        "<h1>Reproduction of Emran &amp; Najjaran, “Global tracking control of quadrotor based on adaptive "
        "dynamic surface control”</h1>",
        f"<p>quadctl {_e(versions['quadctl'])}, seed {rep.seed}, experiments: "
        f"{_e(rep.only or ', '.join(EXPERIMENTS))}. Command: <code>quadctl reproduce --seed {rep.seed}"
        f"{' --only ' + _e(rep.only) if rep.only else ''}{' --quick' if rep.quick else ''}"
        f"{''.join(' --gains ' + _e(g.path) for g in rep.gains.values())}</code>.</p>",
        quick,
        "<h2>Summary</h2>",
        _summary_html(rep),
        "<h2>Definitions</h2>",
        f"<p><b>IAE.</b> {_e(IAE_DEFINITION)}</p>",
        f"<p><b>Matched bandwidth (the fair setting).</b> {_e(MATCHED_RULE)}</p>",
        "<p><b>Paper-style setting.</b> The baselines as the paper most likely ran them: an Euler-angle cascaded "
        "PID (roll/pitch error not wrapped, so a ±2π/3 jump turns 240°) with PX4-default outer gains and about "
        "half the matched attitude bandwidth (PIDGains.paper_style), and Lee's controller with the published gains "
        "of Lee, Leok &amp; McClamroch 2010 (k_R = 8.81, k_Ω = 2.54, tuned for a 4.34 kg vehicle).</p>",
    ]
    parts.append(_gains_html(rep))
    if rep.mission is not None:
        parts += [_mission_html(rep.mission), figs(MISSION_FIGURES)]
    if rep.tuned_mission is not None:
        tm = rep.tuned_mission
        parts.append(_tuned_mission_html(tm, [c for c in tm.controllers if c in rep.gains]))
    if rep.table4 is not None:
        parts += [_table4_html(rep.table4), figs(TABLE4_FIGURES)]
    if rep.tuned is not None:
        parts.append(_tuned_html(rep.tuned, [c for c in rep.tuned.controllers if c in rep.gains]))
    if rep.testbed is not None:
        parts += [_testbed_html(rep.testbed), figs(TESTBED_FIGURES)]
    if rep.estimated is not None:
        parts += [_estimated_html(rep.estimated), figs(ESTIMATED_FIGURES)]
    overrides = "[sim] seed and the duration" if rep.quick else "[sim] seed"
    parts.append(
        f"<h2>Scenario definitions</h2><p>The shipped TOML of every scenario used (the reproduction "
        f"overrides {overrides}).</p>"
    )
    for name, duration in scen:
        parts.append(f"<h3><code>{_e(name)}</code> (run for {duration:g} s)</h3><pre>{_e(_scenario_text(name))}</pre>")
    parts.append("<h2>Software</h2>" + _table(["package", "version"], [[k, v] for k, v in versions.items()]))
    parts.append("</body></html>\n")
    return _with_contents("\n".join(parts))


def _summary_html(rep: Reproduction) -> str:
    """The summary as a list: the equal-budget caveats first (bold), then the honest reading, sentence by sentence."""
    caveats = set(tuned_caveats(rep.tuned, rep.tuned_mission))
    items = "".join(f'<li class="caveat">{_e(b)}</li>' if b in caveats else f"<li>{_e(b)}</li>" for b in rep.summary)
    return f'<ul class="reading">{items}</ul>'


def _slug(title: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", re.sub(r"<[^>]+>", "", title).lower()).strip("-") or "section"


def _with_contents(page: str) -> str:
    """The page with an anchor before every ``<h2>`` and a table of contents linking them, after the title."""
    titles = re.findall(r"<h2>(.*?)</h2>", page)
    seen: dict[str, int] = {}
    links = []
    for t in titles:
        slug = _slug(t)
        seen[slug] = seen.get(slug, 0) + 1
        anchor = slug if seen[slug] == 1 else f"{slug}-{seen[slug]}"
        page = page.replace(f"<h2>{t}</h2>", f'<a id="{anchor}"></a><h2 data-done>{t}</h2>', 1)
        links.append(f'<li><a href="#{anchor}">{re.sub(r"<[^>]+>", "", t)}</a></li>')
    page = page.replace("<h2 data-done>", "<h2>")
    toc = f'<nav class="toc"><b>Contents</b><ol>{"".join(links)}</ol></nav>'
    return page.replace("</h1>", "</h1>\n" + toc, 1)
