"""What the report's figures draw (the matplotlib figures of the quick reproduction, inspected before they become
PNG): gust onsets on the mission error figure, the desired path above the controllers on equal axes in Fig. 3,
rotor colours that are no controller's, pitch and the whole run in the Table-4 response; and the "lowest" column's
ties."""

from __future__ import annotations

from collections.abc import Callable

import matplotlib.pyplot as plt
import pytest
from matplotlib.colors import same_color
from matplotlib.figure import Figure

from quadctl.experiments import plots
from quadctl.experiments.report import Reproduction
from quadctl.experiments.report_html import _lowest

pytestmark = pytest.mark.filterwarnings("ignore::quadctl.errors.NonPhysicalInertiaWarning")


@pytest.fixture
def draw(monkeypatch: pytest.MonkeyPatch) -> Callable[..., Figure]:
    """``draw(fn, exp)``: the figure ``fn`` draws, before it becomes PNG bytes."""
    figs: list[Figure] = []
    monkeypatch.setattr(plots, "_png", lambda fig: figs.append(fig) or b"png")

    def run(fn: Callable[..., bytes], exp: object) -> Figure:
        fn(exp)
        return figs[-1]

    yield run
    for f in figs:
        plt.close(f)


def vlines(ax: plt.Axes) -> list[float]:
    return [float(ln.get_xdata()[0]) for ln in ax.get_lines() if len(set(ln.get_xdata())) == 1]


def test_the_mission_error_figure_marks_every_gust_onset(quick_report: Reproduction, draw) -> None:
    m = quick_report.mission
    onsets = [g.t0 for g in m.scenario.spec.disturbances.gusts if g.t0 < m.scenario.duration]
    assert len(onsets) >= 3  # the hover's three gusts are in the quick mission
    fig = draw(plots.mission_pos_error, m)
    for ax in fig.axes[:4]:
        assert set(onsets) <= set(vlines(ax))


def test_fig3_draws_the_desired_path_last_on_equal_axes(quick_report: Reproduction, draw) -> None:
    fig = draw(plots.mission_path3d, quick_report.mission)
    panels = [ax for ax in fig.axes if ax.name == "3d"]
    assert len(panels) == 2
    for ax in panels:
        lines = ax.get_lines()
        desired = [ln for ln in lines if ln.get_label() == "desired p_d"]
        assert len(desired) == 1 and lines[-1] is desired[0]
        assert desired[0].get_zorder() > max(ln.get_zorder() for ln in lines[:-1])
    a, b = panels
    assert (a.get_xlim(), a.get_ylim(), a.get_zlim()) == (b.get_xlim(), b.get_ylim(), b.get_zlim())


@pytest.mark.parametrize("which", ["mission", "testbed"])
def test_rotors_are_not_drawn_in_a_controllers_colour(quick_report: Reproduction, draw, which: str) -> None:
    fn = plots.mission_inputs if which == "mission" else plots.testbed_inputs
    fig = draw(fn, getattr(quick_report, which))
    rotors = [ln for ax in fig.axes for ln in ax.get_lines() if ln.get_label().startswith("rotor ")]
    assert sorted(ln.get_label() for ln in rotors) == ["rotor 1", "rotor 2", "rotor 3", "rotor 4"]
    for ln in rotors:
        assert not any(same_color(ln.get_color(), st["color"]) for st in plots.STYLE.values()), ln.get_label()


@pytest.mark.slow
def test_table4_response_shows_pitch_and_the_whole_run(quick_report: Reproduction, draw) -> None:
    t4 = quick_report.table4
    fig = draw(plots.table4_response, t4)
    ylabels = [ax.get_ylabel() for ax in fig.axes if ax.get_ylabel()]
    assert ylabels == ["roll [deg]", "pitch [deg]", "yaw [deg]", "angle(R_refᵀR) [deg]"]
    t_end = max(float(tr.t[-1]) for tr in t4.traces.values())
    whole = [ax for ax in fig.axes if "whole run" in ax.get_title()]
    assert len(whole) == 2 and all(ax.get_xlim() == pytest.approx((0.0, t_end)) for ax in whole)


def test_lowest_says_tie_on_ties_of_the_shown_values() -> None:
    assert _lowest({"adsc": "10.1", "lee": "9.9", "pid": "12.0"}) == "lee"
    assert _lowest({"adsc": "9.9", "lee": "9.9", "pid": "12.0"}) == "tie: adsc, lee"
    assert _lowest({"adsc": "0.100", "lee": "0.100"}) == "tie: adsc, lee"
    assert _lowest({"a": "1"}) == "a"


def test_every_figure_has_alt_text_that_describes_it() -> None:
    """Each figure's caption (its alt text in the report) says what is drawn against what, with units."""
    import re

    from quadctl.experiments.reproduction import MISSION_FIGURES, TABLE4_FIGURES, TESTBED_FIGURES

    for name, caption, _ in (*MISSION_FIGURES, *TABLE4_FIGURES, *TESTBED_FIGURES):
        assert len(caption) >= 120 and re.search(r"\[(m|deg|N m|rad/s|deg s|m/s²)\]", caption), name
