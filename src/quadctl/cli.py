"""The ``quadctl`` command line: run scenarios, list them, reproduce the paper's comparison.

Exit codes: 0 success; 1 a simulation did not complete (it diverged, crashed, ...; its data are still
shown and saved); 2 invalid input (unknown scenario or controller, a bad scenario file, a bad option),
reported on stderr as ``error: <message>`` without a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TextIO

import quadctl
from quadctl import cli_campaign, logs
from quadctl.cli_checks import (
    controller_names,
    require_controller,
    require_count,
    require_out_dir,
    require_out_file,
    require_seed,
    with_cli_options,
)
from quadctl.cli_gains import add_gains_argument, read_gains_arguments
from quadctl.controllers.registry import CONTROLLERS, default_controller
from quadctl.errors import ConfigError, require
from quadctl.experiments import EXPERIMENTS
from quadctl.ros import cli as ros_cli

__all__ = ["build_parser", "main"]

EXIT_OK = 0
EXIT_NOT_COMPLETED = 1
EXIT_ERROR = 2

_EPILOG = """\
examples:
  quadctl scenarios                                   list the shipped scenarios
  quadctl simulate hover --controller hover           a 10 s hover on the exact plant
  quadctl simulate paper-mission --out out/           the paper's mission, saved as out/paper-mission-NAME.npz
  quadctl simulate my-scenario.toml --duration 5      your own scenario file, first 5 s only
  quadctl simulate paper-table4 --gains lee.toml      fly gains written by 'quadctl tune' (the file names lee)
  quadctl simulate paper-mission --log run.mcap       also write a flight log (Foxglove, PlotJuggler; docs/logs.md)
  quadctl reproduce --out report/                     the paper's three experiments: report/report.html
  quadctl reproduce --gains adsc.toml --gains lee.toml   the same with tuned gains for those controllers

Scenario files are TOML; see the shipped ones (quadctl scenarios) and the docstring of quadctl.scenarios for
every key, its unit and its default. Results are NPZ files readable with quadctl.results.load().
"""


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the epilog's layout and gives sub-command names room for one line each."""

    def __init__(self, prog: str) -> None:
        super().__init__(prog, max_help_position=28)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``quadctl`` (sub-commands simulate, scenarios, reproduce, and those of
    :mod:`quadctl.cli_campaign` and :mod:`quadctl.ros.cli`). Building it imports no JAX, pydantic or Dask: every
    fact it shows comes from a JAX-free module (the controller registry, :data:`quadctl.experiments.EXPERIMENTS`,
    :data:`quadctl.logs.FORMATS`), and each command imports what it runs."""
    parser = argparse.ArgumentParser(
        prog="quadctl",
        description="Quadrotor tracking control on SE(3): simulate the paper's scenarios with its adaptive "
        "dynamic surface controller and baselines.",
        epilog=_EPILOG,
        formatter_class=_Formatter,
    )
    parser.add_argument("--version", action="version", version=f"quadctl {quadctl.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser(
        "simulate",
        help="run one scenario with one controller and print per-phase errors",
        description="Run one scenario with one controller, print the per-phase error table and how the run "
        "ended; optionally save the full time series. Exit code 1 if the run did not complete.",
    )
    p.add_argument(
        "scenario",
        metavar="SCENARIO",
        help="a shipped scenario name (see 'quadctl scenarios') or the path of a .toml file",
    )
    p.add_argument(
        "--controller",
        "-c",
        metavar="NAME",
        help=f"controller to fly: {', '.join(controller_names())} (default: the one the --gains file names, else "
        f"{default_controller()})",
    )
    p.add_argument(
        "--out",
        "-o",
        type=Path,
        metavar="DIR",
        help="save the result as DIR/<scenario>-<controller>.npz (directory created if needed)",
    )
    p.add_argument("--seed", type=int, metavar="N", help="sensor-noise seed (default: the scenario's [sim] seed)")
    p.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="simulated time in seconds (default: the scenario's duration)",
    )
    add_gains_argument(p, "flies its controller with these gains (a file for another --controller is refused)")
    p.add_argument(
        "--log",
        type=Path,
        metavar="FILE",
        help="also write a flight log: .mcap (ROS 2 schemas: Foxglove, PlotJuggler), .bag (ROS 1), .parquet or .csv "
        "(docs/logs.md)",
    )
    p.add_argument(
        "--every",
        type=int,
        default=1,
        metavar="K",
        help="with --out: keep every K-th sample only (default: all; the file is compressed either way)",
    )
    p.add_argument(
        "--internals",
        default="all",
        metavar="all|none|A,B",
        help="with --out: which controller internals to save (default: %(default)s)",
    )
    p.add_argument("--no-progress", action="store_true", help="never show the progress bar")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser(
        "scenarios",
        help="list the shipped scenarios, or print one to start your own",
        description="List the scenarios shipped with quadctl, with their kind, duration and description, and "
        "the folder they live in. Start a new one from a shipped one: quadctl scenarios --show NAME > my.toml",
    )
    p.add_argument("--show", metavar="NAME", help="print the TOML of one shipped scenario")
    p.set_defaults(func=cmd_scenarios)

    p = sub.add_parser(
        "reproduce",
        help="reproduce the paper's three experiments and write an HTML report",
        description="Run the paper's experiments — the mission (Figs 3–7), Table 4 and the 3-DOF testbed "
        "(Figs 10–12) — with ADSC, the bandwidth-matched baselines and the paper-style baselines, and write PNG "
        "figures, CSV tables and one self-contained report.html into DIR. Exit code 1 if a run did not complete "
        "(the report is still written).",
    )
    p.add_argument(
        "--out",
        "-o",
        type=Path,
        default=Path("quadctl-report"),
        metavar="DIR",
        help="output directory, created if needed (default: ./%(default)s)",
    )
    p.add_argument("--seed", type=int, default=0, metavar="N", help="sensor-noise seed (default: %(default)s)")
    p.add_argument("--only", choices=EXPERIMENTS, help="run one experiment only")
    p.add_argument("--quick", action="store_true", help="shorten every run (smoke tests; not the paper's numbers)")
    add_gains_argument(
        p, "laid over its controller wherever it is flown, listed in the report with its SHA-256", repeat=True
    )
    p.add_argument(
        "--log", type=Path, metavar="DIR", help="also write a flight log of every run into DIR (<scenario>-<entry>.EXT)"
    )
    p.add_argument(
        "--log-format",
        choices=[suffix.lstrip(".") for suffix in logs.FORMATS],
        default="mcap",
        help="format of the --log files (default: %(default)s)",
    )
    p.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="threads flying the experiments side by side (default: all cores; 1: in turn; same files either way)",
    )
    p.add_argument("--no-progress", action="store_true", help="never show the progress bar")
    p.set_defaults(func=cmd_reproduce)

    cli_campaign.register(sub)
    ros_cli.register(sub)
    return parser


# ------------------------------------------------------------------------------------------------------------
# Commands
# ------------------------------------------------------------------------------------------------------------


def cmd_simulate(args: argparse.Namespace, out: TextIO) -> int:
    """``quadctl simulate``: one run, its table and status; saved with ``--out``."""
    from quadctl.experiments import result_path, simulate
    from quadctl.results import summary_table
    from quadctl.scenarios import load_scenario
    from quadctl.sim import ExitStatus

    if args.controller is not None:
        require_controller(args.controller)
    require_count(args.every, "--every")
    internals = _internals(args.internals)
    if args.out is not None:
        require_out_dir(args.out, "--out")
    if args.log is not None:
        logs.check_path(args.log, "--log")
    sc = with_cli_options(load_scenario(args.scenario), args.duration, args.seed)
    flown = [args.controller] if args.controller is not None else list(CONTROLLERS)
    files = read_gains_arguments(args.gains, flown, sc.nominal)  # checked before anything runs
    gf = next(iter(files.values()), None)
    controller = args.controller or (gf.controller if gf is not None else default_controller())
    if args.out is not None:
        require_out_file(result_path(args.out, sc.name, controller), "--out")
    overrides = dict(gf.gains) if gf is not None else None
    with logs.recording(file=args.log) if args.log is not None else contextlib.nullcontext():
        result = simulate(sc, controller, overrides=overrides, progress=not args.no_progress)
    print(
        f"scenario {result.scenario} ({sc.kind}), controller {result.controller}, seed {result.seed}",
        file=out,
    )
    if gf is not None:
        print(f"gains {gf.path} (sha256 {gf.sha256}): {', '.join(gf.gains)}", file=out)
    print(summary_table([result]), file=out)
    print(f"status: {result.message}", file=out)
    if args.out is not None:
        if internals not in (True, False):
            unknown = [k for k in internals if k not in result.internals]
            require(
                not unknown,
                "--internals",
                args.internals,
                f"must name internals of {result.controller}: {', '.join(result.internals) or 'none'}",
            )
        path = result.save(result_path(args.out, result.scenario, result.controller), args.every, internals)
        print(f"saved {path}", file=out)
    if args.log is not None:
        print(f"log {args.log}", file=out)
    return EXIT_OK if result.status == ExitStatus.COMPLETED else EXIT_NOT_COMPLETED


def _internals(text: str) -> bool | list[str]:
    """``--internals``: all, none or a comma-separated list of names."""
    if text == "all":
        return True
    if text == "none":
        return False
    names = [n.strip() for n in text.split(",") if n.strip()]
    require(bool(names), "--internals", text, "must be all, none or a comma-separated list of names")
    return names


def cmd_scenarios(args: argparse.Namespace, out: TextIO) -> int:
    """``quadctl scenarios``: the shipped scenarios with their descriptions, or one's TOML (``--show``)."""
    import textwrap

    from quadctl.scenarios import describe_scenarios, scenario_text, scenarios_folder

    if args.show is not None:
        out.write(scenario_text(args.show))
        return EXIT_OK
    rows = describe_scenarios()
    width = max(len(name) for name, *_ in rows)
    for name, kind, duration, description in rows:
        print(f"{name.ljust(width)}  {kind:<8}  {duration:5.1f} s", file=out)
        for line in textwrap.wrap(" ".join(description.split()), width=100):
            print(f"{'':{width}}  {line}", file=out)
    print(
        f"\nThe files live in {scenarios_folder()}. Start your own from one: "
        "quadctl scenarios --show NAME > my.toml, edit it, then quadctl simulate my.toml",
        file=out,
    )
    return EXIT_OK


def cmd_reproduce(args: argparse.Namespace, out: TextIO) -> int:
    """``quadctl reproduce``: the paper's experiments, their tables on stdout and the report in ``--out``."""
    from quadctl.experiments.report import reproduce, summary_text

    require_out_dir(args.out, "--out")
    require_seed(args.seed)
    require_count(args.workers, "--workers")
    suffix = f".{args.log_format}"
    if args.log is not None:
        logs.check_path(args.log, "--log", directory=True, suffix=suffix)
    with logs.recording(directory=args.log, suffix=suffix) if args.log is not None else contextlib.nullcontext() as rec:
        rep = reproduce(
            args.out,
            seed=args.seed,
            only=args.only,
            quick=args.quick,
            progress=not args.no_progress,
            gains=args.gains,
            workers=args.workers,
        )
    print(summary_text(rep), file=out)
    if rec is not None:
        print(f"\nwrote {len(rec.written)} flight logs to {args.log}", file=out)
    print(f"\nwrote {len(rep.files)} files to {rep.out} (report: {rep.report}) in {rep.wall_s:.0f} s", file=out)
    return EXIT_OK if rep.completed else EXIT_NOT_COMPLETED


def _show_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: TextIO | None = None,
    line: str | None = None,
) -> None:
    print(f"warning: {message}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``quadctl`` and ``python -m quadctl``; returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors
        return int(exc.code) if isinstance(exc.code, int) else EXIT_ERROR
    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        try:
            code: Any = args.func(args, sys.stdout)
        except ConfigError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return EXIT_ERROR
        except KeyboardInterrupt:
            print("interrupted", file=sys.stderr)
            return 130
    return int(code)


if __name__ == "__main__":
    raise SystemExit(main())
