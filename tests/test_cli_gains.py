"""One ``--gains FILE`` convention (quadctl.cli_gains): a gains file for the wrong controller and a gain out of
range get the same one-line error, exit code 2, from ``simulate``, ``reproduce``, ``campaign``, ``roa`` and
``tune``, before any work starts (the check precedes compilation; every work function is replaced by one that
fails the test)."""

from __future__ import annotations

from pathlib import Path

import pytest

from quadctl.cli import EXIT_ERROR, main
from quadctl.controllers.gains_file import write_gains

pytestmark = pytest.mark.filterwarnings("ignore::quadctl.errors.NonPhysicalInertiaWarning")

TINY = Path(__file__).parent / "campaign" / "data" / "tiny-hover.toml"


def _no_work(*args: object, **kwargs: object) -> None:
    raise AssertionError("work started before the gains file was checked")


@pytest.fixture
def no_work(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every command's work function fails the test if it is reached."""
    import quadctl.campaign
    from quadctl import experiments, roa, tune
    from quadctl.experiments import report, table4

    monkeypatch.setattr(experiments, "simulate", _no_work)
    for name in ("run_mission", "run_testbed", "run_tuned_table4", "RunBar"):
        monkeypatch.setattr(report, name, _no_work)
    monkeypatch.setattr(table4, "run_table4", _no_work)
    monkeypatch.setattr(quadctl.campaign, "run_campaign", _no_work)
    monkeypatch.setattr(roa, "run_roa", _no_work)
    monkeypatch.setattr(tune.TuneProblem, "make", _no_work)


def _commands(gains: Path, tmp_path: Path) -> dict[str, list[str]]:
    """Each command, flying Lee (reproduce: its experiments' controllers) with ``--gains`` / a campaign entry."""
    spec = tmp_path / "campaign.toml"
    spec.write_text(
        f'name = "g"\nscenario = "{TINY}"\nsamples = 2\nchunk_size = 2\n'
        f'controllers = [{{ name = "lee", gains = "{gains}" }}]\n[uncertainty]\nmass_scale = 1.0\n'
    )
    out = str(tmp_path / "out")
    return {
        "simulate": ["simulate", "hover", "-c", "lee", "--gains", str(gains), "--no-progress"],
        "reproduce": ["reproduce", "--quick", "--out", out, "--no-progress", "--gains", str(gains)],
        "campaign": ["campaign", str(spec), "--out", out, "--scheduler", "serial", "--no-progress"],
        "roa": ["roa", "-c", "lee", "--gains", str(gains), "--out", out, "--no-progress"],
        "tune": ["tune", "-c", "lee", "-s", "hover", "--budget", "1", "--gains", str(gains), "-o", out + ".toml"],
    }


def _errors(args: list[str], capsys: pytest.CaptureFixture[str]) -> list[str]:
    assert main(args) == EXIT_ERROR, args[0]
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return [line for line in err.splitlines() if line.startswith("error: ")]


def test_a_gain_out_of_range_gets_the_same_message_from_every_command(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_work: None
) -> None:
    path = tmp_path / "lee.toml"
    path.write_text('controller = "lee"\n[gains]\nk_R = [-1.0, 1.0, 1.0]\n')
    want = f"error: {path}: gains.k_R = [-1.0, 1.0, 1.0]: must be in (0, ∞) for lee (LeeGains.k_R, N m/rad)"
    for command, args in _commands(path, tmp_path).items():
        assert _errors(args, capsys) == [want], command
    assert not (tmp_path / "out").exists()


def test_a_file_for_another_controller_gets_the_same_message_from_every_command(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_work: None
) -> None:
    """The message names the file, its controller and the ones the command flies: Lee for all but ``reproduce``,
    which flies its experiments' controllers (and not ``hover``)."""
    path = write_gains(tmp_path / "hover.toml", "hover", {"k_x": [2.0, 2.0, 4.0]})
    head = f"error: {path}: controller = 'hover': this gains file was written for controller 'hover', not for "
    for command, args in _commands(path, tmp_path).items():
        (line,) = _errors(args, capsys)
        if command == "reproduce":
            assert line.startswith(head + "any of 'adsc', 'adsc-noadapt', 'indi', 'l1-lee', "), line
        else:
            assert line == head + "'lee'", command
    assert not (tmp_path / "out").exists()


def test_roa_flies_each_file_with_its_controller(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """``roa --gains`` (repeatable, one file per controller) hands each file's gains to its controller only."""
    from quadctl import roa

    seen: dict[str, object] = {}

    class StopError(Exception):
        pass

    def capture(names: list[str], **kwargs: object) -> None:
        seen.update(names=names, overrides=kwargs["overrides"])
        raise StopError

    monkeypatch.setattr(roa, "run_roa", capture)
    lee = write_gains(tmp_path / "lee.toml", "lee", {"k_R": [0.5, 0.5, 0.8]})
    pid = write_gains(tmp_path / "pid.toml", "pid", {"K_att": 6.0})
    with pytest.raises(StopError):
        main(["roa", "-c", "lee", "-c", "pid", "-c", "adsc", "--gains", str(lee), "--gains", str(pid)])
    assert seen == {
        "names": ["lee", "pid", "adsc"],
        "overrides": {"lee": {"k_R": [0.5, 0.5, 0.8]}, "pid": {"K_att": 6.0}},
    }
    assert main(["roa", "-c", "lee", "--gains", str(lee), "--gains", str(lee)]) == EXIT_ERROR
    assert "a second gains file for it" in capsys.readouterr().err
