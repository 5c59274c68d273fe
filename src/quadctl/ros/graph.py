"""Start and stop the testbed graph: a roscore (on a free loopback port when none runs), the bag recorder and
the three nodes as child processes, with every process accounted for and stopped on exit.

:class:`Graph` is a context manager::

    with Graph(GraphSettings(controller="adsc"), workdir) as g:
        g.wait()                      # until the testbed has flown the whole duration
    result = read_bag(g.bag)          # quadctl.ros.bag

Each child runs in its own process group with its output in ``workdir/<name>.log``; :meth:`Graph.close` sends
SIGINT (rospy and rosbag shut down cleanly: summaries written, the bag indexed), then SIGKILL to whatever is left
after :data:`STOP_GRACE` s, and stops the roscore it started. Networking is loopback only (``ROS_IP=127.0.0.1``).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from quadctl.errors import QuadctlError
from quadctl.ros import RosMissingError, install_hint, msgs, require_ros
from quadctl.ros.rosnode import PARAM_NS
from quadctl.ros.setup import GraphSettings, build_scenario

__all__ = ["NODES", "STOP_GRACE", "Graph", "GraphError", "free_port"]

#: The graph's nodes, in start order.
NODES = ("ground_station", "controller", "testbed")
#: Niceness of the processes off the control loop's path (IMU → controller → motor command): they yield the cores
#: to the testbed and the controller when all want one. The recorder costs ~2.3 ms of CPU per 10 ms period at
#: 100 Hz (a wake-up per message on this VM); the ground station sends one command per change (real time).
NICE = {"recorder": 19, "ground_station": 10}
#: Seconds between SIGINT and SIGKILL when stopping a child.
STOP_GRACE = 10.0
#: Seconds to wait for a roscore to come up.
MASTER_TIMEOUT = 60.0
#: Wall-clock allowance [s] for start-up (imports, compilation) on top of the run itself.
STARTUP_ALLOWANCE = 240.0


class GraphError(QuadctlError, RuntimeError):
    """A process of the graph failed; the message ends with the tail of its log."""


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _tail(path: Path, n: int = 25) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-n:])
    except OSError:
        return "(no log)"


class Graph:
    """The running graph (see the module docstring).

    ``master_uri``: use this ROS master (default: ``$ROS_MASTER_URI`` if a master answers there, else a new
    roscore on a free port). ``testbed_params``: extra private parameters of the testbed node (``corrupt_imu_at``).
    """

    def __init__(
        self,
        settings: GraphSettings,
        workdir: str | os.PathLike[str],
        bag: str | os.PathLike[str] | None = None,
        master_uri: str | None = None,
        testbed_params: dict[str, Any] | None = None,
    ) -> None:
        self.settings = settings.check()
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.bag = Path(bag) if bag is not None else (self.workdir / "testbed.bag" if settings.record else None)
        self.testbed_params = dict(testbed_params or {})
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.own_master = False
        self._requested_uri = master_uri
        self.master_uri = ""
        self.env: dict[str, str] = {}

    # start ----------------------------------------------------------------------------------------------------

    def __enter__(self) -> Graph:
        try:
            self.start()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _base_env(self, uri: str) -> dict[str, str]:
        env = dict(os.environ)
        env.pop("ROS_HOSTNAME", None)
        env.update(
            ROS_MASTER_URI=uri,
            ROS_IP="127.0.0.1",
            ROS_HOME=str(self.workdir / "ros_home"),
            PYTHONUNBUFFERED="1",
            QUADCTL_HOST_DEVICES="1",
        )
        src = str(Path(__file__).resolve().parents[2])  # the quadctl being run, also in the children
        env["PYTHONPATH"] = os.pathsep.join([src, *[p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]])
        return env

    def start(self) -> None:
        """roscore (if needed), parameters, recorder, then the nodes."""
        require_ros()
        import shutil

        import rosgraph

        if shutil.which("roscore") is None:
            raise RosMissingError(f"roscore is not on PATH; {install_hint()}")
        uri = self._requested_uri or os.environ.get("ROS_MASTER_URI", "")
        if not (uri and rosgraph.is_master_online(uri)):
            uri = f"http://127.0.0.1:{free_port()}"
            self.env = self._base_env(uri)
            port = uri.rsplit(":", 1)[1]
            self._spawn("roscore", ["roscore", "-p", port])
            self.own_master = True
            t_end = time.monotonic() + MASTER_TIMEOUT
            while not rosgraph.is_master_online(uri):
                self._check_alive("roscore")
                if time.monotonic() > t_end:
                    raise GraphError(f"roscore did not come up on {uri} in {MASTER_TIMEOUT:g} s")
                time.sleep(0.05)
        self.master_uri = uri
        self.env = self._base_env(uri)
        self._set_params(rosgraph.Master("/quadctl_graph", master_uri=uri))
        if self.bag is not None:
            self.bag.parent.mkdir(parents=True, exist_ok=True)
            topics = msgs.recorded(build_scenario(self.settings).plant.suite)
            self._spawn("recorder", ["rosbag", "record", "--lz4", "-O", str(self.bag), *topics, "__name:=recorder"])
        for name in NODES:
            self.start_node(name)

    def _set_params(self, master: Any) -> None:
        master.setParam("/use_sim_time", not self.settings.realtime)
        master.deleteParam(PARAM_NS) if master.hasParam(PARAM_NS) else None
        for key, value in self.settings.as_params().items():
            master.setParam(f"{PARAM_NS}/{key}", value)
        master.setParam(f"{PARAM_NS}/record", self.bag is not None)

    def summary_path(self, name: str) -> Path:
        return self.workdir / f"{name}-summary.json"

    def start_node(self, name: str) -> None:
        """Start (or restart) node ``name`` of :data:`NODES`."""
        args = [sys.executable, "-m", "quadctl.ros", name, f"__name:={name}", f"_summary:={self.summary_path(name)}"]
        if name == "testbed":
            args += [f"_{k}:={json.dumps(v)}" for k, v in self.testbed_params.items()]
        with contextlib.suppress(FileNotFoundError):
            self.summary_path(name).unlink()
        self._spawn(name, args)

    def _spawn(self, name: str, args: list[str]) -> None:
        old = self.procs.get(name)
        if old is not None and old.poll() is None:
            raise GraphError(f"{name} is still running (pid {old.pid})")
        log = open(self.workdir / f"{name}.log", "ab")  # noqa: SIM115  (closed with the process)
        nice = NICE.get(name, 0)
        try:
            self.procs[name] = subprocess.Popen(
                ["nice", "-n", str(nice), *args] if nice else args,
                env=self.env,
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
            )
        finally:
            log.close()

    # run ------------------------------------------------------------------------------------------------------

    def _check_alive(self, name: str) -> None:
        p = self.procs[name]
        if p.poll() is not None and p.returncode != 0:
            raise GraphError(f"{name} exited with {p.returncode}; its log ends:\n{_tail(self.workdir / f'{name}.log')}")

    def wait(self, timeout: float | None = None) -> dict[str, Any]:
        """Wait until the testbed has finished; returns its summary. Raises :class:`GraphError` when a node dies
        (except a controller stopped on purpose with :meth:`kill`) or the run takes longer than ``timeout``."""
        limit = timeout if timeout is not None else STARTUP_ALLOWANCE + 3 * self.settings.duration
        t_end = time.monotonic() + limit
        while self.procs["testbed"].poll() is None:
            for name in ("ground_station", "testbed", "recorder", "roscore"):
                if name in self.procs:
                    self._check_alive(name)
            if time.monotonic() > t_end:
                raise GraphError(
                    f"the testbed did not finish in {limit:g} s; its log ends:\n{self.log_tail('testbed')}"
                )
            time.sleep(0.05)
        self._check_alive("testbed")
        return self.read_summary("testbed")

    def finish(self) -> dict[str, Any]:
        """End the run now (SIGINT to the testbed, which writes its summary); returns the summary."""
        p = self.procs["testbed"]
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGINT)
        p.wait(timeout=STOP_GRACE)
        return self.read_summary("testbed")

    def log_mark(self, name: str) -> int:
        """The current length of node ``name``'s log [bytes] (for :meth:`wait_log`)."""
        path = self.workdir / f"{name}.log"
        return path.stat().st_size if path.is_file() else 0

    def _log_since(self, name: str, since: int) -> str:
        try:
            with open(self.workdir / f"{name}.log", "rb") as f:
                f.seek(since)
                return f.read().decode(errors="replace")
        except OSError:
            return ""

    def wait_log(self, name: str, text: str, timeout: float = STARTUP_ALLOWANCE, since: int = 0) -> float:
        """Wait until ``text`` appears in node ``name``'s log after byte ``since`` (:meth:`log_mark`); returns the
        wall time (``time.time()``) it was seen."""
        t_end = time.monotonic() + timeout
        while text not in self._log_since(name, since):
            self._check_alive(name)
            if time.monotonic() > t_end:
                raise GraphError(f"{text!r} not in the log of {name} after {timeout:g} s:\n{self.log_tail(name)}")
            time.sleep(0.01)
        return time.time()

    def read_summary(self, name: str) -> dict[str, Any]:
        path = self.summary_path(name)
        if not path.is_file():
            raise GraphError(f"{name} wrote no summary ({path}); its log ends:\n{self.log_tail(name)}")
        return json.loads(path.read_text())

    def log_tail(self, name: str, n: int = 25) -> str:
        return _tail(self.workdir / f"{name}.log", n)

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        """Send ``sig`` (default SIGKILL: a crash) to node ``name`` and reap it."""
        p = self.procs[name]
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, sig)
        p.wait(timeout=STOP_GRACE)

    # stop -----------------------------------------------------------------------------------------------------

    def _stop(self, name: str) -> None:
        p = self.procs.get(name)
        if p is None:
            return
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGINT)
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=STOP_GRACE)
        _wait_group(p.pid, STOP_GRACE)  # children that outlive it (rosbag's `record` still closing the bag)
        with contextlib.suppress(ProcessLookupError):  # the group: anything the child started
            os.killpg(p.pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.wait(timeout=STOP_GRACE)

    def close(self) -> None:
        """Stop every child (nodes, then the recorder, then the roscore this graph started)."""
        if "testbed" in self.procs and self.procs["testbed"].poll() is None:
            self._stop("testbed")
        time.sleep(0.3 if self.bag is not None else 0.0)  # the last messages reach the recorder
        for name in ("controller", "ground_station", "recorder", "roscore"):
            self._stop(name)


def _wait_group(pgid: int, timeout: float) -> None:
    """Wait until process group ``pgid`` is empty, at most ``timeout`` seconds (bounded polling)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except (ProcessLookupError, PermissionError):
            return
        time.sleep(0.05)
