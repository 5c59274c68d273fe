"""``quadctl ros testbed``: fly the testbed scenario through the ROS graph and print a summary (registered into
the ``quadctl`` command by :func:`register`).

The summary gives the run's outcome, the IAE of the true attitude against the command (geodesic, and per ZYX
Euler axis of the encoder readings, as the testbed experiment scores it), the watchdog's motor cuts, the inputs
the controller refused and, in real time, the loop timing. The bag is read back into a SimResult; ``--out``
also saves it as NPZ. Registering the parser imports no JAX (the defaults it shows come from
:mod:`quadctl.ros.defaults`); the command imports the graph's settings and everything it runs.
"""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from quadctl.controllers.registry import CONTROLLERS
from quadctl.ros.defaults import DEFAULT_DURATION, DEFAULT_RATE, DEFAULT_SCENARIO

if TYPE_CHECKING:  # imported where used: registering the parser imports no JAX
    from quadctl.results import SimResult
    from quadctl.ros.setup import GraphSettings

__all__ = ["GraphRun", "cmd_ros_testbed", "fly_graph", "format_summary", "register"]


@dataclass(frozen=True)
class GraphRun:
    """What one graph run left: the testbed's and controller's summaries, and the bag read back."""

    settings: GraphSettings
    testbed: dict[str, Any]
    controller: dict[str, Any] | None
    result: SimResult | None
    bag: Path | None
    workdir: Path


def fly_graph(
    settings: GraphSettings, workdir: str | Path, bag: str | Path | None = None, **graph_options: Any
) -> GraphRun:
    """Start the graph, wait for the testbed to finish, stop everything and read the bag back."""
    from quadctl.ros.bag import read_bag
    from quadctl.ros.graph import Graph

    with Graph(settings, workdir, bag=bag, **graph_options) as g:
        testbed = g.wait()
    controller = g.read_summary("controller") if g.summary_path("controller").is_file() else None
    result = read_bag(g.bag) if g.bag is not None else None
    return GraphRun(settings, testbed, controller, result, g.bag, g.workdir)


def iae(result: SimResult) -> dict[str, float]:
    """IAE of the whole run [deg s]: geodesic (true attitude vs command) and per Euler axis vs the command."""
    m = result.metrics()
    phase = m["total"] if "total" in m else next(iter(m.values()))
    return {k: phase[f"{k}.iae"] for k in ("att_ref", "eul_ref.roll", "eul_ref.pitch", "eul_ref.yaw", "eul_ref.sum")}


def format_summary(run: GraphRun) -> str:
    import numpy as np

    from quadctl.ros.timing import describe

    s, tb = run.settings, run.testbed
    mode = "real time (wall clock)" if s.realtime else "lock-step (/use_sim_time)"
    lines = [
        f"ROS testbed: {tb['scenario']}, controller {s.controller} at {s.rate:g} Hz, {mode}",
        f"status: {tb['status']} after {tb['steps']} periods ({tb['steps'] * tb['control_dt']:.2f} s)",
    ]
    missing = int(np.sum(~np.isfinite(run.result.R).all(axis=(1, 2)))) if run.result is not None else 0
    if run.result is not None and missing:
        lines.append(
            f"IAE: n/a, {missing} of {run.result.n} periods are missing from the bag (the recorder fell behind)"
        )
    elif run.result is not None:
        e = iae(run.result)
        lines.append(
            f"IAE: geodesic {e['att_ref']:.3f} deg s; roll {e['eul_ref.roll']:.3f}, pitch {e['eul_ref.pitch']:.3f}, "
            f"yaw {e['eul_ref.yaw']:.3f}, sum {e['eul_ref.sum']:.3f} deg s"
        )
    cuts = tb.get("cuts", [])
    lines.append(
        f"motor cuts (command older than {1e3 * tb['command_timeout']:g} ms): {len(cuts)}"
        + "".join(f"; at t = {c['t']:.3f} s (command age {1e3 * c['age']:.1f} ms)" for c in cuts[:3])
    )
    if run.controller is not None:
        c = run.controller
        lines.append(f"refused inputs: {c['refused_samples']} samples, {c['refused_commands']} attitude commands")
    if s.realtime:
        from quadctl.ros.timing import describe

        lines += describe(tb, run.controller)
    if run.bag is not None:
        lines.append(f"bag: {run.bag}")
    return "\n".join(lines)


def register(subparsers: Any) -> None:
    """Add ``ros`` (with ``testbed``) to the ``quadctl`` sub-command parsers."""
    p = subparsers.add_parser(
        "ros",
        help="the 3-DOF testbed as a ROS 1 graph (testbed, controller, ground station)",
        description="ROS 1 adapters of quadctl's node cores; see docs/ros.md.",
    )
    sub = p.add_subparsers(dest="ros_command", metavar="COMMAND", required=True)
    t = sub.add_parser(
        "testbed",
        help="fly the testbed scenario through the ROS graph and print a summary",
        description="Start a roscore (on a free loopback port, unless one answers at $ROS_MASTER_URI), the "
        "testbed, controller and ground-station nodes and a bag recorder; fly the testbed scenario; print the "
        "IAE, the watchdog's motor cuts and (with --realtime) the loop timing; read the bag back.",
    )
    t.add_argument("--controller", "-c", default="adsc", metavar="NAME", help=f"one of {', '.join(CONTROLLERS)}")
    t.add_argument("--realtime", action="store_true", help="wall clock instead of lock-step sim time")
    t.add_argument(
        "--duration", type=float, default=DEFAULT_DURATION, metavar="S", help="seconds (default %(default)s)"
    )
    t.add_argument(
        "--rate", type=float, default=DEFAULT_RATE, metavar="HZ", help="controller rate (default %(default)s)"
    )
    t.add_argument("--seed", type=int, metavar="N", help="sensor-noise seed (default: the scenario's)")
    t.add_argument(
        "--scenario", metavar="NAME", help=f"an attitude scenario without a sensor suite (default: {DEFAULT_SCENARIO})"
    )
    t.add_argument(
        "--bag",
        type=Path,
        metavar="FILE",
        help="where to write the bag (default: DIR/testbed.bag with --out, else ./quadctl-ros-testbed.bag)",
    )
    t.add_argument("--out", "-o", type=Path, metavar="DIR", help="keep logs, summaries, bag and the NPZ result here")
    t.set_defaults(func=cmd_ros_testbed)


def cmd_ros_testbed(args: argparse.Namespace, out: TextIO) -> int:
    """``quadctl ros testbed``."""
    import numpy as np

    from quadctl.ros import require_ros
    from quadctl.ros.setup import GraphSettings, build_scenario

    given = dict(
        scenario=args.scenario,
        controller=args.controller,
        duration=args.duration,
        rate=args.rate,
        realtime=args.realtime,
        seed=args.seed,
    )
    settings = GraphSettings(**{k: v for k, v in given.items() if v is not None}).check()  # not given: its default

    build_scenario(settings)  # a bad scenario is refused here, before any process starts
    require_ros()
    with tempfile.TemporaryDirectory(prefix="quadctl-ros-") as tmp:
        workdir = args.out if args.out is not None else Path(tmp)
        bag = args.bag if args.bag is not None else (Path(workdir) / "testbed.bag" if args.out is not None else None)
        if bag is None:
            bag = Path.cwd() / "quadctl-ros-testbed.bag"
        run = fly_graph(settings, workdir, bag=bag)
        print(format_summary(run), file=out)
        if args.out is not None and run.result is not None:
            path = run.result.save(Path(args.out) / f"{run.result.scenario}-{run.result.controller}-ros.npz")
            print(f"saved {path}", file=out)
    ok = run.testbed["status"] == "COMPLETED" and np.isfinite(run.testbed.get("steps", np.nan))
    return 0 if ok else 1
