"""``python -m quadctl.ros NODE [ROS remappings/params]``: run one node of the testbed graph.

NODE is ``testbed``, ``controller`` or ``ground_station``; the rest of the command line is rospy's
(``__name:=...``, ``_summary:=PATH``, ...). The launch file starts the nodes this way (scripts/quadctl_node).
"""

from __future__ import annotations

import importlib
import os
import sys

#: XLA flags of every node process: Eigen's ops on the calling thread. A node's steps are a millisecond of work
#: each; XLA's multi-threaded Eigen pool hands ops to worker threads, and the pools of three JAX processes (testbed,
#: controller, ground station) beside the roscore and the recorder contend for the cores and delay the step
#: (bench/bench_ros_realtime.py: the deadline misses, docs/ros.md). Set before any quadctl module starts JAX.
NODE_XLA_FLAGS = ("--xla_cpu_multi_thread_eigen=false",)
#: JAX options of every node process. Synchronous dispatch: a compiled step runs on the calling thread instead of
#: being handed to a worker thread that the caller then waits for; one controller step took 820 → 450 µs of CPU
#: and one physics period of the rig 500 → 175 µs (one process, both settings alternated; bench/README.md). A node
#: waits for every step's result at once, so asynchronous dispatch had nothing to overlap.
NODE_JAX_OPTIONS = {"jax_cpu_enable_async_dispatch": False}

NODES = {
    "testbed": "quadctl.ros.testbed_node",
    "controller": "quadctl.ros.controller_node",
    "ground_station": "quadctl.ros.ground_station_node",
}


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if not args or args[0] not in NODES:
        print(f"usage: python -m quadctl.ros {{{','.join(NODES)}}} [ROS arguments]", file=sys.stderr)
        return 2
    sys.argv = [f"quadctl-{args[0]}", *args[1:]]
    flags = os.environ.get("XLA_FLAGS", "").split()
    os.environ["XLA_FLAGS"] = " ".join([*flags, *(f for f in NODE_XLA_FLAGS if f not in flags)])
    use_node_jax_options()
    importlib.import_module(NODES[args[0]]).main()
    return 0


def use_node_jax_options() -> None:
    """Set :data:`NODE_JAX_OPTIONS` in this process (the nodes, and a benchmark that runs their steps in process)."""
    import jax

    for name, value in NODE_JAX_OPTIONS.items():
        jax.config.update(name, value)


if __name__ == "__main__":
    raise SystemExit(main())
