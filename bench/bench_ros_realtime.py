"""Real-time loop of the ROS testbed graph: 100 Hz held over 30 s with < 1 % missed deadlines?

Runs ``quadctl ros testbed --realtime`` for ``--duration`` wall seconds (a roscore on a free loopback port, the
three nodes and the recorder) and prints the timing summary: deadline misses (a command not at the testbed
before the next sample), end-to-end latency IMU message → motor command, period jitter. The baseline, measured in
the same run, is the in-process cost of one period without middleware (controller core step + rig reading and
physics: the loop of :func:`quadctl.node.fly` in steady state, each part timed); the ratio latency p50 / baseline
is what the middleware and the processes add.

    PYTHONPATH=src python bench/bench_ros_realtime.py [--duration 30] [--rate 100] [--controller adsc]
        [--scenario paper-testbed]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import threading
import time

from quadctl.node import ControllerCore, GimbalRig, schedule
from quadctl.ros.__main__ import use_node_jax_options
from quadctl.ros.cli import fly_graph, format_summary
from quadctl.ros.defaults import DEFAULT_SCENARIO
from quadctl.ros.setup import GraphSettings, build_controller, build_scenario, esc_for

#: The issue's target: fraction of missed deadlines at 100 Hz over 30 s.
TARGET_MISS_FRACTION = 0.01
#: /proc/stat's CPU columns (Linux), in order.
CPU_COLUMNS = ("user", "nice", "system", "idle", "iowait", "irq", "softirq", "steal")


def cpu_times() -> list[int] | None:
    """The machine's CPU time per /proc/stat column (:data:`CPU_COLUMNS`, clock ticks), or None off Linux."""
    try:
        with open("/proc/stat") as fh:
            return [int(v) for v in fh.readline().split()[1 : 1 + len(CPU_COLUMNS)]]
    except (OSError, ValueError):
        return None


def cpu_shares(before: list[int] | None, after: list[int] | None) -> dict[str, float]:
    """Each column's share of the machine's CPU time between two :func:`cpu_times` readings. ``steal`` is the
    time the hypervisor ran something else while this VM wanted its cores: deadlines it costs are not the
    graph's."""
    if before is None or after is None:
        return {}
    d = [b - a for a, b in zip(before, after, strict=True)]
    total = sum(d) or 1
    return {name: v / total for name, v in zip(CPU_COLUMNS, d, strict=True)}


def in_process_period_s(s: GraphSettings, n: int = 300, warm: int = 20) -> dict[str, float]:
    """Seconds per period of the middleware-free lock-step loop in steady state (one rig and one core, both
    compiled and warmed up before timing), in total and split into the rig's sensor reading, the controller core's
    step and the rig's physics period."""
    sc = build_scenario(
        GraphSettings(scenario=s.scenario, controller=s.controller, rate=s.rate, duration=(n + warm) / s.rate)
    )
    esc = esc_for(sc)
    core = ControllerCore.for_scenario(sc, build_controller(s, sc))
    rig = GimbalRig(sc, esc)
    rig.warm_up()
    q_ref = schedule(sc, n + warm)
    split = {"reading": 0.0, "core step": 0.0, "physics": 0.0}
    for k in range(n + warm):
        t0 = time.perf_counter()
        r = rig.reading()
        t1 = time.perf_counter()
        out = core.step(r.sample(), q_ref[k])
        t2 = time.perf_counter()
        rig.advance([(r.t, out.pwm)])
        t3 = time.perf_counter()
        if k >= warm:
            for name, dt in zip(split, (t1 - t0, t2 - t1, t3 - t2), strict=True):
                split[name] += dt / n
    return {"period": sum(split.values()), **split}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--duration", type=float, default=30.0)
    p.add_argument("--rate", type=float, default=100.0)
    p.add_argument("--controller", default="adsc")
    p.add_argument("--scenario", default=DEFAULT_SCENARIO, help="the testbed scenario (default %(default)s)")
    a = p.parse_args()
    s = GraphSettings(
        scenario=a.scenario, controller=a.controller, duration=a.duration, rate=a.rate, realtime=True, record=True
    )
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at start")
    use_node_jax_options()  # the baseline runs its steps as the nodes do
    split = in_process_period_s(s)
    base = split["period"]
    samples: list[tuple[float, list[int] | None]] = []
    done = threading.Event()

    def sample_cpu() -> None:
        while not done.wait(0.5):
            samples.append((time.time(), cpu_times()))

    sampler = threading.Thread(target=sample_cpu, daemon=True)
    sampler.start()
    with tempfile.TemporaryDirectory(prefix="bench-ros-") as tmp:
        run = fly_graph(s, tmp)
    done.set()
    sampler.join()
    t0 = float(run.testbed.get("t0", 0.0))  # wall time of the first sample
    window = [c for t, c in samples if t0 <= t <= t0 + a.duration]
    shares = cpu_shares(window[0], window[-1]) if len(window) >= 2 else {}
    print(format_summary(run))
    if shares:
        print(
            "machine CPU while the testbed ran (/proc/stat): "
            + ", ".join(f"{k} {100 * v:.1f} %" for k, v in shares.items() if k in ("user", "nice", "system", "idle"))
            + f"; stolen by the host {100 * shares['steal']:.2f} %"
        )
    tm = run.testbed["timing"]
    lat = tm["latency"]["p50"] * 1e-3
    budget = 1.0 / a.rate
    print(
        f"baseline: in-process period (controller step + rig) {base * 1e3:.3f} ms = {base / budget:.2f}x the "
        f"{budget * 1e3:g} ms budget; latency p50 / baseline = {lat / base:.1f}x, latency p50 / budget = "
        f"{lat / budget:.2f}x"
    )
    print("baseline split: " + ", ".join(f"{k} {v * 1e3:.3f} ms" for k, v in split.items() if k != "period"))
    verdict = "met" if tm["miss_fraction"] < TARGET_MISS_FRACTION else "NOT met"
    print(
        f"target < {100 * TARGET_MISS_FRACTION:g} % missed deadlines at {a.rate:g} Hz over {a.duration:g} s: "
        f"{100 * tm['miss_fraction']:.2f} % = {tm['miss_fraction'] / TARGET_MISS_FRACTION:.2f}x the target "
        f"({verdict}); load average {os.getloadavg()[0]:.1f} at the end"
    )


if __name__ == "__main__":
    main()
