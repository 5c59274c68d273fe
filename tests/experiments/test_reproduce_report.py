"""``quadctl reproduce``: every file is written, report.html is self-contained, the output is deterministic,
files are replaced atomically, and the command line works."""

from __future__ import annotations

import base64
import csv
import html
import io
import os
import re
import warnings
from pathlib import Path

import pytest
from experiments_quick import QUICK_SEED, quick_report_dir

import quadctl
from quadctl.cli import EXIT_ERROR, main
from quadctl.experiments import common
from quadctl.experiments.report import Reproduction
from quadctl.experiments.table4 import TABLE4_CASES

pytestmark = pytest.mark.filterwarnings("ignore::quadctl.errors.NonPhysicalInertiaWarning")


FIGURES = {
    "fig3_mission_path3d.png",
    "fig4_mission_position.png",
    "fig5_mission_euler.png",
    "fig6_mission_position_error.png",
    "fig7_mission_attitude_error.png",
    "mission_inputs.png",
    "mission_adaptive.png",
    "table4_response.png",
    "table4_iae.png",
    "fig10_testbed_euler.png",
    "fig11_testbed_errors.png",
    "fig12_testbed_inputs.png",
    "testbed_estimators.png",
}
TABLES = {
    "mission_errors.csv",
    "mission_tuned.csv",
    "table4_runs.csv",
    "table4_paper_style.csv",
    "table4_fair.csv",
    "table4_tuned.csv",
    "testbed_iae.csv",
    "testbed_estimation.csv",
    "estimated_loop.csv",
    "testbed_estimators.csv",
}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def read_csv(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(path.read_text(encoding="utf-8"))))


@pytest.mark.slow
def test_writes_every_file_and_nothing_else(quick_report: Reproduction) -> None:
    names = set(os.listdir(quick_report.out))
    assert names == FIGURES | TABLES | {"report.html"}  # no temporary files left behind
    assert quick_report.files[-1] == quick_report.report  # the report is written last
    for name in FIGURES:
        assert (quick_report.out / name).read_bytes().startswith(PNG_MAGIC)
    assert quick_report.completed


def test_report_embeds_every_figure(quick_report: Reproduction) -> None:
    text = quick_report.report.read_text(encoding="utf-8")
    assert text.count('src="data:image/png;base64,') == len(FIGURES)
    for name in FIGURES:
        b64 = base64.b64encode((quick_report.out / name).read_bytes()).decode("ascii")
        assert b64 in text, name  # the very bytes of the PNG on disk
    assert "<img" in text and 'src="fig' not in text  # nothing points outside the file


def test_report_contents(quick_report: Reproduction) -> None:
    text = quick_report.report.read_text(encoding="utf-8")
    # tables, with the paper's numbers beside ours
    assert text.count("<table>") >= 6
    for case in TABLE4_CASES:
        for value in case.paper:
            assert f'<td class="paper">{value:.0f}</td>' in text
    for head in ("ours PID/ADSC", "paper PID/Proposed", "IAE_eul ADSC", "steady ADSC [deg]", "IAE roll"):
        assert head in text
    # definitions, matched-bandwidth rule, reading, scenarios, versions, seed
    assert "IAE_geo = ∫ angle(R_refᵀR) dt in deg·s" in text
    assert "k_R = J0 K_ω K_R" in text and "K_att = K_R and K_rate = K_ω" in text
    assert quick_report.reading and quick_report.reading.split(".")[0] in text
    for toml_fragment in ('name = "paper-mission"', 'name = "paper-table4-120-dist"', "[gimbal]"):
        assert toml_fragment in text
    versions = common.software_versions()
    for pkg in ("python", "jax", "numpy", "quadctl"):
        assert f"<td>{versions[pkg]}</td>" in text
    assert f"quadctl {quadctl.__version__}, seed 0" in text
    assert "Quick mode" in text
    assert "<h2>Gains files</h2><p>None (no <code>--gains</code>)" in text  # the defaults, and the report says so


def test_csv_tables(quick_report: Reproduction) -> None:
    out = quick_report.out
    mission = read_csv(out / "mission_errors.csv")
    assert {r["controller"] for r in mission} == {e.key for e in quick_report.mission.entries}
    assert {"hover", "total"} <= {r["phase"] for r in mission}
    fair = read_csv(out / "table4_fair.csv")
    assert [r["scenario"] for r in fair] == [c.scenario for c in TABLE4_CASES]
    for r in fair:  # the ratio columns are the quotients of the value columns
        assert float(r["PID/ADSC"]) == pytest.approx(float(r["PID"]) / float(r["ADSC"]), rel=1e-4)
        assert float(r["paper_Lee/Proposed"]) == pytest.approx(
            float(r["paper_Lee"]) / float(r["paper_Proposed"]), rel=1e-5
        )
    runs = read_csv(out / "table4_runs.csv")
    assert len(runs) == len(TABLE4_CASES) * len(quick_report.table4.entries)
    assert all(r["status"] == "COMPLETED" for r in runs)
    testbed = read_csv(out / "testbed_iae.csv")
    assert [r["controller"] for r in testbed] == [e.key for e in quick_report.testbed.entries]


@pytest.mark.slow
def test_cli_reproduce_only_is_deterministic(
    tmp_path: Path, tmp_path_factory: pytest.TempPathFactory, capsys: pytest.CaptureFixture[str]
) -> None:
    """``quadctl reproduce --quick --only table4`` writes Table 4's files only, and, run again with the same seed in
    another process (another pytest-xdist worker, while the shared quick reproduction runs), byte-identical tables
    and figures: Table 4 paper-style, fair, tuned and its estimated twin. One experiment, not the whole reproduction
    a second time: every experiment runs through the same ``simulate`` and writers, and the second run was 190 s of
    the suite's time on 2 cores. (The command-line run and the determinism check were two tests that flew Table 4
    twice more; one run serves both.) This run flies in turn (``--workers 1``), the shared one with the mission's
    runs on a second thread beside Table 4's: equal files also say the threads change nothing."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        args = [
            "reproduce",
            "--quick",
            "--only",
            "table4",
            "--seed",
            str(QUICK_SEED),
            "--no-progress",
            "--workers",
            "1",
        ]
        code = main([*args, "--out", str(tmp_path)])
    assert code == 0
    out = capsys.readouterr().out
    assert "Table 4, fair (matched bandwidth)" in out and "Reading: " in out and "Mission" not in out
    assert sorted(os.listdir(tmp_path)) == sorted(
        [
            "report.html",
            "table4_response.png",
            "table4_iae.png",
            "table4_runs.csv",
            "table4_paper_style.csv",
            "table4_fair.csv",
            "table4_tuned.csv",
            "estimated_loop.csv",  # only Table 4's estimated twin
        ]
    )
    first = quick_report_dir(tmp_path_factory)
    assert first != tmp_path
    names = sorted(n for n in os.listdir(tmp_path) if n.startswith("table4_"))
    assert len(names) == 6  # four tables, two figures
    for name in names:
        assert (tmp_path / name).read_bytes() == (first / name).read_bytes(), name
    twin = (tmp_path / "estimated_loop.csv").read_text(encoding="utf-8").splitlines()
    assert twin[0].startswith("experiment,") and {row.split(",")[0] for row in twin[1:]} == {"table4"}
    # the estimated twin's rows of Table 4 (the shared file also has the mission's)
    rows = lambda d: [r for r in (d / "estimated_loop.csv").read_text().splitlines()[1:] if r.startswith("table4")]  # noqa: E731
    assert rows(tmp_path) and rows(tmp_path) == rows(first)


def test_cli_reproduce_rejects_unknown_experiment(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce", "--only", "fig99"]) == EXIT_ERROR
    assert "invalid choice" in capsys.readouterr().err


def test_cli_reproduce_help(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce", "--help"]) == 0
    out = capsys.readouterr().out
    for opt in ("--out", "--seed", "--only", "--quick", "./quadctl-"):
        assert opt in out


@pytest.mark.slow
def test_cli_reproduce_with_gains_files(
    quick_report: Reproduction, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--gains`` files override their controllers wherever they fly, and the report shows which files (path,
    SHA-256, contents) so a reader sees the run was not on the defaults."""
    import hashlib
    import html

    from quadctl.controllers.gains_file import write_gains

    adsc = write_gains(tmp_path / "adsc-gains.toml", "adsc", {"K_R": [12.0, 12.0, 5.0]}, {"method": "hand"})
    lee = write_gains(tmp_path / "lee-gains.toml", "lee", {"k_R": [0.3, 0.3, 0.5]})
    out = tmp_path / "rep"
    args = ["reproduce", "--quick", "--only", "testbed", "--out", str(out), "--no-progress"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main([*args, "--gains", str(adsc), "--gains", str(lee)]) == 0
    printed = capsys.readouterr().out
    text = (out / "report.html").read_text(encoding="utf-8")
    assert "<b>These runs are not on the registry's gains.</b>" in text
    assert f"--gains {adsc} --gains {lee}</code>" in text  # the command that made the report
    for path in (adsc, lee):
        sha = hashlib.sha256(path.read_bytes()).hexdigest()
        assert sha in text and f"(sha256 {sha})" in printed
        assert f"<pre>{html.escape(path.read_text(), quote=False)}</pre>" in text  # the contents, verbatim
    rows = {r["controller"]: r for r in read_csv(out / "testbed_iae.csv")}
    base = {r["controller"]: r for r in read_csv(quick_report.out / "testbed_iae.csv")}
    assert rows.keys() == base.keys()
    for key, r in rows.items():
        if key in ("adsc", "lee"):  # flown with the file's gains: the setting says so and the numbers move
            assert r["setting"] == f"{base[key]['setting']}, gains {key}-gains.toml"
            assert r["IAE_geo_deg_s"] != base[key]["IAE_geo_deg_s"]
        else:  # the other controllers are untouched
            assert r == base[key]


def test_the_summary_leads_with_the_equal_budget_tuned_result(quick_report: Reproduction) -> None:
    """The report's summary names who is lowest after equal-budget tuning before anything else, as a list."""
    tt = quick_report.tuned
    assert tt is not None and quick_report.summary
    lowest = {c.scenario: min(tt.controllers, key=lambda k: tt.iae(c.scenario, k, True)) for c in tt.base.cases}
    first = quick_report.summary[0]
    winner = max(set(lowest.values()), key=list(lowest.values()).count)
    assert "after equal-budget tuning" in first.lower() and "Table-4 IAE_geo" in first
    assert f"in {list(lowest.values()).count(winner)} of {len(tt.base.cases)} cases" in first
    text = quick_report.report.read_text(encoding="utf-8")
    summary = text[text.index("<h2>Summary</h2>") :]
    assert summary.index(html.escape(first, quote=False)) < summary.index("<h2>", 5)  # inside the summary
    assert summary.startswith('<h2>Summary</h2>\n<ul class="reading"><li class="caveat">')
    assert all(html.escape(b, quote=False) in text for b in quick_report.summary)


def test_contents_alt_text_and_tables_that_fit(quick_report: Reproduction) -> None:
    text = quick_report.report.read_text(encoding="utf-8")
    toc = text[text.index('<nav class="toc">') : text.index("</nav>")]
    anchors = re.findall(r'href="#([a-z0-9-]+)"', toc)
    assert len(anchors) == text.count("<h2>") >= 8
    assert all(f'<a id="{a}"></a><h2>' in text for a in anchors)
    alts = re.findall(r'<img alt="([^"]*)"', text)
    assert len(alts) == len(FIGURES) and all(len(a) > 30 and not a.endswith(".png") for a in alts)
    assert "overflow-x: auto" in text and "white-space: pre-wrap" in text


def test_printed_summary_is_wrapped(quick_report: Reproduction) -> None:
    from quadctl.experiments.report import summary_text

    out = summary_text(quick_report)
    assert out.index("Summary:\n- ") < out.index("Mission: RMS")
    prose = [p for p in out.split("\n\n") if p.startswith(("Summary:", "Reading:"))]
    assert len(prose) == 2 and all(len(line) <= 100 for p in prose for line in p.splitlines())
