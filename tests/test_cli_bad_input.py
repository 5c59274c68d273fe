"""Every bad value of every ``quadctl`` command exits 2 with a one-line ``error:`` naming the flag (or the file's
field), before any work: the work functions are replaced by ones that fail the test, so nothing compiles."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from quadctl.cli import EXIT_ERROR, main

pytestmark = pytest.mark.filterwarnings("ignore:.*triangle inequality:UserWarning")

SPEC = Path(__file__).parent / "campaign" / "data" / "tiny-campaign.toml"
HOVER = Path(__file__).parent / "campaign" / "data" / "tiny-hover.toml"


class WorkStartedError(AssertionError):
    """A bad value was not refused before the work began."""


@pytest.fixture
def no_work(monkeypatch: pytest.MonkeyPatch) -> None:
    """Replace what each command runs by a function that fails the test."""
    import quadctl.batch
    import quadctl.campaign
    import quadctl.experiments
    import quadctl.experiments.report as report
    import quadctl.tune

    def fail(*_: object, **__: object) -> None:
        raise WorkStartedError("work started before the bad value was refused")

    for module, name in (
        (quadctl.experiments, "simulate"),
        (report, "run_mission"),
        (report.t4, "run_table4"),
        (report, "run_testbed"),
        (quadctl.campaign, "run_campaign"),
        (quadctl.campaign, "rerun_sample"),
        (quadctl.batch, "run_batch"),  # roa's sweep, after its own checks
        (quadctl.tune, "tune_optuna"),  # tune's search, after its checks and the problem's
        (quadctl.tune, "tune_grad"),
    ):
        monkeypatch.setattr(module, name, fail)


@pytest.fixture
def files(tmp_path: Path) -> dict[str, str]:
    """Paths the cases name: a plain file, a Latin-1 file, a binary file, a scenario with a late fault."""
    (tmp_path / "afile").write_text("x")
    (tmp_path / "latin1.toml").write_bytes('# I_zz in kg m\xb2\nname = "x"\n'.encode("latin-1"))
    (tmp_path / "binary.toml").write_bytes(bytes(range(256)))
    (tmp_path / "late.toml").write_text(
        'name = "late"\nkind = "hover"\nduration = 12.0\n[[faults.rotors]]\nrotors = [1]\nt0 = 50.0\nloss = 0.5\n'
    )
    (tmp_path / "fault8.toml").write_text(
        'name = "f8"\nkind = "hover"\nduration = 12.0\n[[faults.rotors]]\nrotors = [2]\nt0 = 8.0\nloss = 0.5\n'
        "[faults.payload]\nt0 = 9.0\nmass = 0.2\n"
    )
    (tmp_path / "nosuch_campaign.toml").write_text(
        'name = "c"\nscenario = "nosuch"\ncontrollers = ["adsc"]\nsamples = 2\n'
    )
    return {
        k.removesuffix(".toml"): str(tmp_path / k)
        for k in ("afile", "latin1.toml", "binary.toml", "late.toml", "fault8.toml", "nosuch_campaign.toml")
    } | {
        "under": str(tmp_path / "afile" / "sub"),
        "dir": str(tmp_path),
        "new": str(tmp_path / "new"),
    }


S = ["simulate", "hover", "-c", "hover", "--no-progress"]
T = ["tune", "-c", "adsc", "-s", "hover", "--budget", "1"]
R = ["roa", "-c", "adsc"]
C = ["campaign", str(SPEC), "--no-progress"]

#: (argv with {placeholders} from ``files``, text the one-line error must contain)
CASES = [
    ([*S, "--out", "{afile}"], "--out = '{afile}': is an existing file"),
    ([*S, "--out", "{under}"], "--out = '{under}': lies under"),
    ([*S, "--seed", "-1"], "--seed = -1: must be in 0 … 4294967295"),
    ([*S, "--seed", "4294967296"], "--seed = 4294967296"),
    ([*S, "--duration", "0"], "--duration = 0.0: must be > 0 s and ≤ 3600 s"),
    ([*S, "--duration", "nan"], "--duration = nan"),
    ([*S, "--duration", "inf"], "--duration = inf"),
    ([*S, "--duration", "4000"], "--duration = 4000.0"),
    ([*S[:2], "-c", "nosuch"], "controller = 'nosuch'"),
    (["simulate", "{latin1}"], "not UTF-8 text at byte 14"),
    (["simulate", "{binary}"], "not UTF-8 text at byte 128"),
    (["simulate", "{late}"], "faults.rotors[0].t0 = 50.0: must be < duration = 12 s"),
    (["simulate", "{fault8}", "--duration", "5"], "--duration = 5.0: ends before these faults start"),
    ([*S, "--gains", "{binary}"], "not UTF-8 text at byte 128"),
    (["reproduce", "--out", "{afile}"], "--out = '{afile}': is an existing file"),
    (["reproduce", "--out", "{under}"], "lies under"),
    (["reproduce", "--seed", "-2", "--out", "{new}"], "--seed = -2"),
    (["reproduce", "--workers", "0", "--out", "{new}"], "--workers = 0: must be ≥ 1"),
    (["reproduce", "--gains", "{latin1}", "--out", "{new}"], "not UTF-8 text at byte 14"),
    ([*C, "--out", "{afile}"], "--out = '{afile}': is an existing file"),
    ([*C, "--workers", "0"], "--workers = 0: must be ≥ 1"),
    (["campaign", "{binary}"], "campaign = '{binary}': not UTF-8 text at byte 128"),
    ([*C, "--rerun", "lee-9", "--out", "{new}"], "--rerun = 'lee-9'"),
    ([*R, "--angles", "a:b"], "--angles = 'a:b'"),
    ([*R, "--angles", "0:400:10"], "--angles"),
    ([*R, "--rates", "x"], "--rates = 'x'"),
    ([*R, "--rates", "-1"], "--rates = '-1'"),
    ([*R, "--random-axes", "-1"], "--random-axes = -1: must be ≥ 0"),
    ([*R, "--duration", "0"], "--duration = 0.0"),
    ([*R, "--duration", "0.5"], "--duration = 0.5: must be ≥ 1 s"),
    ([*R, "--scenario", "hover"], "--scenario = 'hover': must be an attitude scenario"),
    ([*R, "--threshold", "-1"], "--threshold = -1.0: must be a finite number > 0 deg"),
    ([*R, "--threshold", "nan"], "--threshold = nan"),
    (["roa", "-c", "nosuch"], "--controller = 'nosuch'"),
    ([*R, "--gains", "adsc"], "gains = 'adsc': file not found"),
    ([*R, "--gains", "{binary}"], "not UTF-8 text at byte 128"),
    ([*R, "--out", "{afile}"], "--out = '{afile}': is an existing file"),
    ([*T[:-1], "0"], "--budget = 0: must be ≥ 1"),
    ([*T, "--plants", "0"], "--plants = 0: must be ≥ 1"),
    ([*T, "--trial-batch", "0"], "--trial-batch = 0: must be ≥ 1"),
    ([*T, "--validate", "-1"], "--validate = -1: must be ≥ 0"),
    ([*T, "--seed", "-1"], "--seed = -1"),
    ([*T, "--duration", "0"], "--duration = 0.0"),
    ([*T, "--range", "1"], "--range = 1.0: must be a finite number > 1"),
    ([*T, "--lr", "0"], "--lr = 0.0: must be a finite number > 0"),
    ([*T, "--lr", "nan"], "--lr = nan"),
    ([*T, "--workers", "0"], "--workers = 0"),
    ([*T, "--out", "{dir}"], "--out = '{dir}': is an existing directory"),
    ([*T, "--out", "{under}"], "--out = '{under}': lies under"),
    ([*T, "--storage", "{dir}"], "--storage = '{dir}': is an existing directory"),
    ([*T, "--uncertainty-from", "{binary}"], "--uncertainty-from = '{binary}': not UTF-8"),
    ([*T, "--uncertainty-from", "{afile}"], "--uncertainty-from = '{afile}': invalid TOML"),
    (["tune", "-c", "nosuch", "-s", "hover", "--budget", "1"], "nosuch"),
    (["tune", "-c", "adsc", "-s", "nosuch", "--budget", "1"], "error: --scenario = 'nosuch': unknown scenario;"),
    (["tune", "-c", "adsc", "-s", "{fault8}", "--budget", "1", "--duration", "5"], "error: --duration = 5.0: ends"),
    ([*R, "--scenario", "nosuch"], "error: --scenario = 'nosuch': unknown scenario;"),
    (["campaign", "{nosuch_campaign}"], "error: campaign c: scenario = 'nosuch': unknown scenario;"),
]


@pytest.mark.slow
@pytest.mark.parametrize(("argv", "expected"), CASES, ids=[" ".join(a) for a, _ in CASES])
def test_bad_values_exit_2_with_the_flag_before_any_work(
    argv: list[str], expected: str, files: dict[str, str], no_work: None, capsys: pytest.CaptureFixture[str]
) -> None:
    args = [a.format(**files) for a in argv]
    code = main(args)
    out, err = capsys.readouterr()
    assert code == EXIT_ERROR, (args, out, err)
    assert "Traceback" not in err and err.startswith("error: ") and err.count("\n") == 1, err
    assert expected.format(**files) in err
    named = re.findall(r"[\w.\-\[\]]+ = (?:'[^']*'|[^\s:,]+)", err)
    assert len(named) == len(set(named)), f"a field named twice: {err}"


def test_usage_errors_exit_2_without_a_traceback(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (["simulate"], ["tune", "-c", "adsc"], ["roa", "--duration", "x"], ["campaign"], ["nosuch"]):
        assert main(argv) == EXIT_ERROR
        err = capsys.readouterr().err
        assert "Traceback" not in err and "error: " in err, argv


def test_a_utf8_byte_order_mark_is_accepted(tmp_path: Path) -> None:
    from quadctl.scenarios import load_scenario

    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + HOVER.read_bytes())
    assert load_scenario(path).name == load_scenario(HOVER).name


def test_a_read_only_out_dir_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_work: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A directory in which no file can be created (faked: this suite may run as root, who can write anywhere)."""
    import quadctl.cli

    def denied(*_: object, **__: object) -> None:
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(quadctl.cli_checks.tempfile, "TemporaryFile", denied)
    for argv in (["reproduce", "--no-progress"], C, R, ["simulate", "hover", "-c", "hover"]):
        assert main([*argv, "--out", str(tmp_path / "out")]) == EXIT_ERROR
        err = capsys.readouterr().err
        assert err == f"error: --out = '{tmp_path / 'out'}': cannot be written (Permission denied: {tmp_path})\n"
