"""Figures of the reproduction (matplotlib, Agg backend): each function takes an experiment and returns PNG
bytes; :mod:`quadctl.experiments.report` writes them to disk and embeds them in the HTML report.

Every controller keeps one colour and line style across all figures (:data:`STYLE`): solid for ADSC and the
bandwidth-matched baselines, dashed for the paper-style baselines, dotted for ablations.
"""

from __future__ import annotations

import io
from collections.abc import Iterable, Sequence

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from quadctl.angles import wrap_deg
from quadctl.experiments.common import Trace
from quadctl.experiments.estimated import EstimatedExperiment
from quadctl.experiments.mission import MissionExperiment
from quadctl.experiments.table4 import FAIR_KEYS, PAPER_STYLE_KEYS, Table4Experiment
from quadctl.experiments.testbed_exp import STOP_LIMIT_DEG, TestbedExperiment

__all__ = [
    "DPI",
    "LABELS",
    "STYLE",
    "mission_adaptive",
    "mission_att_error",
    "mission_euler",
    "mission_inputs",
    "mission_path3d",
    "mission_pos_error",
    "mission_position",
    "table4_iae",
    "table4_response",
    "testbed_errors",
    "testbed_estimators",
    "testbed_euler",
    "testbed_inputs",
]

#: Resolution of the PNG files [dots per inch].
DPI = 110

#: Legend label of each controller key.
LABELS: dict[str, str] = {
    "adsc": "ADSC (proposed)",
    "lee": "Lee, matched",
    "pid": "PID quaternion, matched",
    "pid-euler": "PID Euler, matched",
    "pid-euler-paper": "PID Euler, paper-style",
    "lee-published": "Lee, published gains",
    "adsc-noadapt": "ADSC, adaptation off",
    "indi": "INDI, matched",
    "l1-lee": "L1-Lee, matched",
    "l1-lee-paper": "L1-Lee, authors' L1 parameters",
}

#: Colour, line style and width of each controller key.
STYLE: dict[str, dict[str, object]] = {
    "adsc": {"color": "#d62728", "ls": "-", "lw": 1.6},
    "lee": {"color": "#1f77b4", "ls": "-", "lw": 1.2},
    "pid": {"color": "#2ca02c", "ls": "-", "lw": 1.2},
    "pid-euler": {"color": "#8c564b", "ls": "-.", "lw": 1.2},
    "pid-euler-paper": {"color": "#ff7f0e", "ls": "--", "lw": 1.2},
    "lee-published": {"color": "#9467bd", "ls": "--", "lw": 1.2},
    "adsc-noadapt": {"color": "#7f7f7f", "ls": ":", "lw": 1.4},
    "indi": {"color": "#e377c2", "ls": "-", "lw": 1.2},
    "l1-lee": {"color": "#393b79", "ls": "-", "lw": 1.2},
    "l1-lee-paper": {"color": "#393b79", "ls": "--", "lw": 1.2},
}
#: Colours of the attitude estimators (none of them a controller's colour).
ESTIMATOR_COLORS = {"complementary": "#1b9e77", "madgwick": "#d95f02", "mekf": "#7570b3"}

#: Colours of rotors 1–4 (greys and dark tones, none of them a controller's colour in STYLE).
ROTOR_COLORS = ("#000000", "#6b6b6b", "#17becf", "#bcbd22")
#: Colours of the body axes x, y, z where one controller's three components share a panel (not controllers').
AXIS_COLORS = ROTOR_COLORS[:3]

_REF = {"color": "black", "ls": "--", "lw": 1.0}
_AXES = ("x", "y", "z")
_EULER = ("roll", "pitch", "yaw")


def _label(key: str) -> str:
    return LABELS.get(key, key)


def _style(key: str) -> dict[str, object]:
    return dict(STYLE.get(key, {"color": "black", "ls": "-", "lw": 1.0}))


def _png(fig: Figure) -> bytes:
    """The figure as PNG bytes (then closed)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()


def _phases(ax: Axes, phases: Iterable[tuple[str, float, float]], label: bool = False) -> None:
    """Shade every other phase and (optionally) name the phases at the top of ``ax``."""
    for i, (name, t0, t1) in enumerate(phases):
        if i % 2 == 1:
            ax.axvspan(t0, t1, color="0.93", zorder=0)
        if label:
            ax.text(
                0.5 * (t0 + t1),
                1.01,
                name,
                transform=ax.get_xaxis_transform(),
                ha="center",
                va="bottom",
                fontsize=7,
                color="0.35",
            )


def _impacts(ax: Axes, times: Sequence[float]) -> None:
    for t0 in times:
        ax.axvline(t0, color="0.5", lw=0.8, ls=":", zorder=0)


def _legend_below(fig: Figure, ax: Axes, ncol: int = 4, top: float = 0.96) -> None:
    """One legend for the whole figure, below the axes, from ``ax``'s lines; then a tight layout."""
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    rows = -(-len(labels) // ncol)
    fig.tight_layout(rect=(0.0, 0.012 + 0.028 * rows, 1.0, top))


def _rotor_commands(ax: Axes, tr: Trace, key: str, lo: float, hi: float) -> None:
    """One panel of ``key``'s rotor commands Ω_cmd [rad/s] (rotor colours, not controller colours) and the limits."""
    for r in range(4):
        ax.plot(tr.t, tr.omega_cmd[:, r], lw=0.8, color=ROTOR_COLORS[r], label=f"rotor {r + 1}")
    for v in (lo, hi):
        ax.axhline(v, color="black", lw=0.8, ls="-.")
    ax.set_ylabel(f"{_label(key)}\nΩ_cmd [rad/s]")
    ax.legend(loc="upper right", fontsize=8, ncol=4)
    ax.grid(alpha=0.3)


def _breaks(y: np.ndarray, jump: float = 180.0) -> np.ndarray:
    """``y`` [deg] with NaN where it wraps (|Δ| > ``jump``), so a wrapped angle is not drawn across the axes."""
    y = np.array(y, dtype=float)
    y[1:][np.abs(np.diff(y)) > jump] = np.nan
    return y


def _mission_keys(exp: MissionExperiment) -> list[str]:
    """The controllers in the mission figures (the ablation only appears in the table)."""
    return [e.key for e in exp.entries if e.setting != "ablation"]


# ------------------------------------------------------------------------------------------------------------
# Mission (Figs 3–7)
# ------------------------------------------------------------------------------------------------------------


def mission_path3d(exp: MissionExperiment) -> bytes:
    """Fig 3: desired and actual 3-D path, fair comparison and paper-style baselines side by side."""
    fig = plt.figure(figsize=(12, 5.6))
    groups = (
        ("ADSC vs bandwidth-matched baselines", [k for k in ("adsc", "lee", "pid") if k in exp.traces]),
        ("ADSC vs paper-style baselines", [k for k in ("adsc", "pid-euler-paper", "lee-published") if k in exp.traces]),
    )
    first = exp.traces[exp.entries[0].key]
    # both panels on the same axis ranges, taken over every path drawn
    pts = np.concatenate([first.p_d] + [exp.traces[k].p for _, keys in groups for k in keys])
    lims = [(float(np.nanmin(pts[:, j])), float(np.nanmax(pts[:, j]))) for j in range(3)]
    for i, (title, keys) in enumerate(groups):
        ax = fig.add_subplot(1, 2, i + 1, projection="3d")
        for k in keys:
            ax.plot(*exp.traces[k].p.T, label=_label(k), **_style(k))
        ax.plot(*first.p_d.T, label="desired p_d", zorder=10, **_REF)  # drawn last: above the controllers
        ax.set_xlim(*lims[0])
        ax.set_ylim(*lims[1])
        ax.set_zlim(*lims[2])
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.set_title(title, fontsize=10)
        ax.view_init(elev=22, azim=-60)
        ax.legend(loc="upper left", fontsize=8)
    fig.suptitle(f"Mission ({exp.scenario.name}): desired vs actual path", fontsize=11)
    fig.subplots_adjust(left=0.0, right=0.97, top=0.9, bottom=0.04, wspace=0.08)
    return _png(fig)


def mission_position(exp: MissionExperiment) -> bytes:
    """Fig 4: x, y, z desired vs actual against time (the command p_c equals p_d: no prefilter)."""
    fig, axes = plt.subplots(3, 1, figsize=(11, 7.5), sharex=True)
    first = exp.traces[exp.entries[0].key]
    for i, ax in enumerate(axes):
        _phases(ax, exp.scenario.phases, label=i == 0)
        ax.plot(first.t, first.p_d[:, i], label="command = desired (p_c = p_d)", **_REF)
        for k in _mission_keys(exp):
            tr = exp.traces[k]
            ax.plot(tr.t, tr.p[:, i], label=_label(k), **_style(k))
        ax.set_ylabel(f"{_AXES[i]} [m]")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("Mission: position, command / desired vs actual", fontsize=11)
    _legend_below(fig, axes[0])
    return _png(fig)


def mission_euler(exp: MissionExperiment) -> bytes:
    """Fig 5: ZYX Euler angles of the actual attitude, with ADSC's commanded attitude R_c."""
    fig, axes = plt.subplots(3, 1, figsize=(11, 7.5), sharex=True)
    ref = exp.traces.get("adsc", exp.traces[exp.entries[0].key])
    for i, ax in enumerate(axes):
        _phases(ax, exp.scenario.phases, label=i == 0)
        for k in _mission_keys(exp):
            tr = exp.traces[k]
            ax.plot(tr.t, tr.euler[:, i], label=_label(k), **_style(k))
        ax.plot(ref.t, ref.euler_c[:, i], color="black", lw=0.7, ls="--", label="ADSC command R_c")
        ax.set_ylabel(f"{_EULER[i]} [deg]")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("Mission: Euler angles (ZYX) of the actual attitude", fontsize=11)
    _legend_below(fig, axes[0])
    return _png(fig)


def _gust_onsets(exp: MissionExperiment) -> list[float]:
    """Onset times [s] of the mission's gusts (1-cosine, [[disturbances.gusts]])."""
    return [g.t0 for g in exp.scenario.spec.disturbances.gusts if g.t0 < exp.scenario.duration]


def mission_pos_error(exp: MissionExperiment) -> bytes:
    """Fig 6: position tracking errors e_p = p − p_d per axis and their norm; gust onsets dotted."""
    fig, axes = plt.subplots(4, 1, figsize=(11, 8.5), sharex=True)
    for i, ax in enumerate(axes):
        _phases(ax, exp.scenario.phases, label=i == 0)
        _impacts(ax, _gust_onsets(exp))
        for k in _mission_keys(exp):
            tr = exp.traces[k]
            e = tr.p - tr.p_d
            y = np.linalg.norm(e, axis=1) if i == 3 else e[:, i]
            ax.plot(tr.t, y, label=_label(k), **_style(k))
        ax.set_ylabel("‖e_p‖ [m]" if i == 3 else f"e_{_AXES[i]} [m]")
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("Mission: position tracking error e_p = p − p_d (gust onsets dotted)", fontsize=11)
    _legend_below(fig, axes[0])
    return _png(fig)


def mission_att_error(exp: MissionExperiment) -> bytes:
    """Fig 7: attitude tracking error, the geodesic angle between R and each controller's own command R_c."""
    fig, ax = plt.subplots(1, 1, figsize=(11, 4.6))
    _phases(ax, exp.scenario.phases, label=True)
    for k in _mission_keys(exp):
        tr = exp.traces[k]
        ax.plot(tr.t, np.maximum(tr.att_c, 1e-4), label=_label(k), **_style(k))
    ax.set_yscale("log")
    ax.set_ylim(1e-3, None)
    ax.set_ylabel("angle(R_cᵀR) [deg]")
    ax.set_xlabel("t [s]")
    ax.grid(alpha=0.3, which="both")
    fig.suptitle("Mission: attitude tracking error (geodesic, to each controller's own command R_c)", fontsize=11)
    _legend_below(fig, ax, ncol=3, top=0.93)
    return _png(fig)


def mission_adaptive(exp: MissionExperiment) -> bytes:
    """ADSC's adaptive estimates over the mission: θ̂_v and the diagonal of θ̂_ω (normalised by their nominal values)
    against the true plant's, and the RBF estimates D̂_v, D̂_ω per axis against the model's true disturbances and
    against what they must carry with ADSC's own θ̂ (:func:`quadctl.experiments.mission.lumped_disturbances`).
    Empty bytes when ADSC did not fly."""
    a = exp.adaptive
    if a is None:
        return b""
    fig, axes = plt.subplots(4, 2, figsize=(12, 10), sharex=True)
    adsc = {**_style("adsc"), "lw": 1.0}
    for ax in axes.flat:
        _phases(ax, exp.scenario.phases)
        _impacts(ax, _gust_onsets(exp))
        ax.grid(alpha=0.3)
    ax = axes[0, 0]
    ax.plot(a.t, a.theta_v_hat / a.theta_v0, label="estimate θ̂_v", **adsc)
    ax.axhline(a.theta_v / a.theta_v0, color="black", lw=1.0, ls="--", label="true θ_v = K_b/m")
    ax.set_ylabel("θ_v / θ_v0")
    ax.legend(loc="lower left", fontsize=8)
    ax = axes[0, 1]
    for i in range(3):
        c = AXIS_COLORS[i]
        ax.plot(a.t, a.theta_omega_hat[:, i] / a.theta_omega0[i], color=c, lw=1.0, label=f"θ̂_ω,{_AXES[i]}")
        ax.axhline(a.theta_omega[i] / a.theta_omega0[i], color=c, lw=0.9, ls="--")
    ax.plot([], [], color="black", lw=0.9, ls="--", label="true diag(J⁻¹B) (dashed)")
    ax.set_ylabel("θ_ω,i / θ_ω0,i")
    ax.legend(loc="lower left", fontsize=8, ncol=2)
    for i in range(3):
        for j, (hat, true, given, name, theta, unit) in enumerate(
            (
                (a.D_v_hat, a.D_v, a.D_v_given_hat, "D_v", "θ̂_v", "m/s²"),
                (a.D_omega_hat, a.D_omega, a.D_omega_given_hat, "D_ω", "θ̂_ω", "rad/s²"),
            )
        ):
            ax = axes[i + 1, j]
            ax.plot(a.t, true[:, i], color="black", lw=0.8, label=f"true {name}")
            ax.plot(a.t, given[:, i], color="0.45", lw=0.8, ls="--", label=f"{name} with ADSC's {theta}")
            ax.plot(a.t, hat[:, i], label=f"RBF estimate {name[0]}̂{name[1:]}", **adsc)
            ax.set_ylabel(f"{name},{_AXES[i]} [{unit}]")
            if i == 0:
                ax.legend(loc="upper right", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    _phases(axes[0, 0], exp.scenario.phases, label=True)
    _phases(axes[0, 1], exp.scenario.phases, label=True)
    fig.suptitle(
        "Mission: ADSC's adaptive estimates vs the true values (gust onsets dotted; true disturbances not drawn "
        "on the ground)",
        fontsize=11,
    )
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.95))
    return _png(fig)


# ------------------------------------------------------------------------------------------------------------
# Table 4
# ------------------------------------------------------------------------------------------------------------

_T4_PLOT_KEYS = ("adsc", "pid", "lee", "pid-euler", "pid-euler-paper", "lee-published")
#: Zoom window [s] on the first ±A roll jump (2.5 s), where the Euler PIDs turn the long way round.
T4_ZOOM_S = (2.3, 3.7)


def mission_inputs(exp: MissionExperiment) -> bytes:
    """The mission's control inputs: collective thrust f = K_b ΣΩ_cmd² [N] and body torques B u_ω [N m] of every
    controller under the nominal model, and ADSC's four rotor speed commands with the rotor limits."""
    nom = exp.scenario.nominal
    fig, axes = plt.subplots(5, 1, figsize=(11, 10), sharex=True)
    names = ("f (thrust) [N]", "τ_x (roll) [N m]", "τ_y (pitch) [N m]", "τ_z (yaw) [N m]")
    for i in range(4):
        ax = axes[i]
        _phases(ax, exp.scenario.phases, label=i == 0)
        _impacts(ax, _gust_onsets(exp))
        for k in _mission_keys(exp):
            tr = exp.traces[k]
            y = float(nom.K_b) * np.sum(tr.omega_cmd**2, axis=1) if i == 0 else tr.tau[:, i - 1]
            ax.plot(tr.t, y, label=_label(k), **{**_style(k), "lw": 0.8})
        ax.set_ylabel(names[i])
        ax.grid(alpha=0.3)
    lo, hi = float(nom.omega_min), float(nom.omega_max)
    f_max = 4 * float(nom.K_b) * hi**2
    axes[0].axhline(f_max, color="black", lw=0.8, ls="-.")
    axes[0].text(0.0, f_max, f" 4 K_b Ω_max² = {f_max:.1f} N", va="bottom", fontsize=7)
    key = "adsc" if "adsc" in exp.traces else _mission_keys(exp)[0]
    tr = exp.traces[key]
    ax = axes[4]
    _phases(ax, exp.scenario.phases)
    _rotor_commands(ax, tr, key, lo, hi)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(
        "Mission: control inputs (thrust and torques from the rotor commands under the nominal model; rotor "
        "limits dash-dot; gust onsets dotted)",
        fontsize=10.5,
    )
    _legend_below(fig, axes[0])
    return _png(fig)


def table4_response(exp: Table4Experiment) -> bytes:
    """Roll, pitch, yaw and geodesic error to the raw command over the whole run of the undisturbed ±π/3 and ±2π/3
    cases, plus a zoom on the first ±2π/3 roll jump: the Euler PIDs turn 240° the long way (through 0°, geodesic
    error up to 180°), the geometric and quaternion controllers 120° through the inverted attitude (through ±180°).
    Pitch is never commanded (0°): its row shows the coupling from the roll and yaw jumps."""
    cases = [c for c in exp.cases if not c.disturbed]
    keys = [k for k in _T4_PLOT_KEYS if all((c.scenario, k) in exp.traces for c in cases)]
    zoom = cases[-1]
    t_end = max(float(exp.traces[(c.scenario, keys[0])].t[-1]) for c in cases)
    panels = [(c, (0.0, t_end)) for c in cases]
    if t_end > T4_ZOOM_S[1]:
        panels.append((zoom, T4_ZOOM_S))
    fig, axes = plt.subplots(
        4,
        len(panels),
        figsize=(8.0 * len(cases) + 3.6 * (len(panels) - len(cases)), 10.5),
        squeeze=False,
        gridspec_kw={"width_ratios": [3] * len(cases) + [1] * (len(panels) - len(cases))},
    )
    rows = (("roll [deg]", 0), ("pitch [deg]", 1), ("yaw [deg]", 2), ("angle(R_refᵀR) [deg]", None))
    for j, (c, (t0, t1)) in enumerate(panels):
        ref = exp.traces[(c.scenario, keys[0])]
        win = (ref.t >= t0) & (ref.t <= t1)
        for i, (ylabel, col) in enumerate(rows):
            ax = axes[i, j]
            if col is not None:
                ax.plot(ref.t[win], _breaks(ref.euler_ref[win, col], 1.0), label="command", **_REF)
            for k in keys:
                tr = exp.traces[(c.scenario, k)]
                w = (tr.t >= t0) & (tr.t <= t1)
                y = tr.att_ref[w] if col is None else _breaks(tr.euler[w, col])
                ax.plot(tr.t[w], y, label=_label(k), **{**_style(k), "lw": 0.8 * float(_style(k)["lw"])})
            if col is None:
                ax.axhline(150.0, color="0.4", lw=0.7, ls=":")
                ax.text(t0, 153.0, " 150°: long way round", fontsize=7, color="0.3")
                ax.set_ylim(0, 190)
            elif col != 1:
                ax.set_yticks(np.arange(-180, 181, 60))
                ax.set_ylim(-190, 190)
            ax.set_xlim(t0, t1)
            if j == 0:
                ax.set_ylabel(ylabel)
            ax.grid(alpha=0.3)
        title = f"{c.label} ({c.scenario}), whole run" if j < len(cases) else f"zoom: {c.amplitude}, first roll jump"
        axes[0, j].set_title(title, fontsize=10)
        axes[-1, j].set_xlabel("t [s]")
    fig.suptitle(
        "Table-4 pulse trains (no disturbance): response and geodesic error to the raw command "
        "(ZYX Euler angles wrap at ±180°; pitch is commanded 0°)",
        fontsize=11,
    )
    _legend_below(fig, axes[0, 0], ncol=7, top=0.95)
    return _png(fig)


def table4_iae(exp: Table4Experiment) -> bytes:
    """IAE_geo of every case for the paper-style and the fair controller sets (grouped bars)."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.4), sharey=True)
    x = np.arange(len(exp.cases))
    for ax, (title, keys) in zip(
        axes, (("paper-style baselines", PAPER_STYLE_KEYS), ("bandwidth-matched baselines", FAIR_KEYS)), strict=True
    ):
        width = 0.8 / len(keys)
        for i, k in enumerate(keys):
            vals = [exp.runs[(c.scenario, k)].iae_geo for c in exp.cases]
            st = _style(k)
            bars = ax.bar(x + (i - (len(keys) - 1) / 2) * width, vals, width, color=st["color"], label=_label(k))
            ax.bar_label(bars, fmt="%.0f", fontsize=7, padding=1)
        ax.set_xticks(x, [c.label for c in exp.cases], fontsize=8)
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=8, loc="upper left")
    axes[0].set_ylabel("IAE_geo = ∫ angle(R_refᵀR) dt [deg s]")
    fig.suptitle("Table 4, ours: geodesic IAE to the raw command", fontsize=11)
    fig.tight_layout()
    return _png(fig)


# ------------------------------------------------------------------------------------------------------------
# Testbed (Figs 10–12)
# ------------------------------------------------------------------------------------------------------------


def _impact_times(exp: TestbedExperiment) -> list[float]:
    t_end = exp.scenario.duration
    return [float(t) for t in np.asarray(exp.scenario.plant.dist.impacts.t0) if t < t_end]


def testbed_euler(exp: TestbedExperiment) -> bytes:
    """Fig 10: encoder roll, pitch, yaw against the command, with the ±35° stops and the impacts."""
    fig, axes = plt.subplots(3, 1, figsize=(11, 7.5), sharex=True)
    first = exp.traces[exp.entries[0].key]
    for i, ax in enumerate(axes):
        _impacts(ax, _impact_times(exp))
        ax.plot(first.t, first.euler_ref[:, i], label="command", **_REF)
        for e in exp.entries:
            ax.plot(exp.traces[e.key].t, exp.encoders[e.key][:, i], label=_label(e.key), **_style(e.key))
        if i < 2:
            for s in (-1, 1):
                ax.axhline(s * STOP_LIMIT_DEG, color="black", lw=0.8, ls="-.")
            ax.set_ylim(-40, 40)
        ax.set_ylabel(f"{_EULER[i]} [deg]")
        ax.grid(alpha=0.3)
    axes[0].text(0.2, STOP_LIMIT_DEG + 1, "gimbal stop ±35°", fontsize=7)
    axes[1].text(0.2, -STOP_LIMIT_DEG + 1, "dotted: stick impacts", fontsize=7, color="0.3")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("3-DOF testbed: Euler angles from the encoders vs command (100 Hz control)", fontsize=11)
    _legend_below(fig, axes[0], ncol=3)
    return _png(fig)


def testbed_errors(exp: TestbedExperiment) -> bytes:
    """Fig 11: per-axis tracking error (command − encoder, wrapped) and the geodesic error."""
    fig, axes = plt.subplots(4, 1, figsize=(11, 8.5), sharex=True)
    for i, ax in enumerate(axes):
        _impacts(ax, _impact_times(exp))
        for e in exp.entries:
            tr = exp.traces[e.key]
            y = tr.att_ref if i == 3 else wrap_deg(tr.euler_ref[:, i] - exp.encoders[e.key][:, i])
            ax.plot(tr.t, y, label=_label(e.key), **_style(e.key))
        ax.set_ylabel("angle(R_refᵀR) [deg]" if i == 3 else f"e_{_EULER[i]} [deg]")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(
        "3-DOF testbed: tracking errors (command − encoder, wrapped; geodesic from the true attitude)", fontsize=11
    )
    _legend_below(fig, axes[0], ncol=3)
    return _png(fig)


def testbed_inputs(exp: TestbedExperiment) -> bytes:
    """Fig 12: control inputs, the applied body torques B u_ω [N m] (paper-style baselines faded, drawn
    underneath) and ADSC's rotor speed commands with the rotor limits."""
    fig, axes = plt.subplots(4, 1, figsize=(11, 9), sharex=True)
    names = ("τ_x (roll)", "τ_y (pitch)", "τ_z (yaw)")
    order = sorted(exp.entries, key=lambda e: e.setting != "paper-style")  # paper-style first: underneath
    for i in range(3):
        ax = axes[i]
        _impacts(ax, _impact_times(exp))
        for e in order:
            tr = exp.traces[e.key]
            faded = e.setting == "paper-style"
            ax.plot(
                tr.t,
                tr.tau[:, i],
                label=_label(e.key),
                zorder=1 if faded else 2,
                **{**_style(e.key), "lw": 0.6 if faded else 0.9, "alpha": 0.35 if faded else 1.0},
            )
        ax.set_ylabel(f"{names[i]} [N m]")
        ax.grid(alpha=0.3)
    key = "adsc" if "adsc" in exp.traces else exp.entries[0].key
    tr = exp.traces[key]
    ax = axes[3]
    _impacts(ax, _impact_times(exp))
    _rotor_commands(ax, tr, key, float(exp.scenario.nominal.omega_min), float(exp.scenario.nominal.omega_max))
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(
        "3-DOF testbed: control inputs (applied torque B u_ω under the nominal model; rotor limits "
        "dash-dot; paper-style baselines faded)",
        fontsize=10.5,
    )
    _legend_below(fig, axes[0], ncol=3)
    return _png(fig)


def testbed_estimators(exp: EstimatedExperiment) -> bytes:
    """The estimate's error against the encoders per axis over time, one line per estimator (empty: none ran)."""
    if not exp.testbed:
        return b""
    fig, axes = plt.subplots(3, 1, figsize=(11, 7), sharex=True)
    for i, ax in enumerate(axes):
        for row, r in enumerate(exp.testbed):
            rms = r.errors.rms[i]
            ax.plot(
                r.t, r.error[:, i], lw=0.8, color=ESTIMATOR_COLORS.get(r.estimator, "black"), label=f"{r.estimator}"
            )
            ax.text(
                0.995,
                0.95 - 0.12 * row,
                f"{r.estimator}: RMS {rms:.2f}°",
                transform=ax.transAxes,
                ha="right",
                va="top",
                fontsize=7,
                color=ESTIMATOR_COLORS.get(r.estimator, "black"),
            )
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.set_ylabel(f"{_EULER[i]} error [deg]")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("3-DOF testbed, ADSC: attitude estimate − encoders, per estimator in the loop", fontsize=11)
    _legend_below(fig, axes[0], ncol=len(exp.testbed))
    return _png(fig)
