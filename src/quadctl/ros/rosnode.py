"""What the three node adapters share: start-up, the graph's settings as parameters, connection barriers and
the JSON summary each node leaves behind."""

from __future__ import annotations

import json
import os
import time
import warnings
from pathlib import Path
from typing import Any

from quadctl.ros import require_ros
from quadctl.ros.setup import GraphSettings

#: Namespace of the graph's shared parameters (:class:`GraphSettings` fields).
PARAM_NS = "/quadctl"
#: Longest wall-clock wait [s] for the other nodes and the recorder to connect.
CONNECT_TIMEOUT = 120.0

rospy = require_ros()


def start(name: str) -> GraphSettings:
    """``rospy.init_node(name)`` and the graph's settings (parameters under :data:`PARAM_NS`)."""
    rospy.init_node(name)
    return GraphSettings.from_params(rospy.get_param(PARAM_NS, {}))


def publisher(topic: str, msg_class: Any, *, latch: bool = False, tcp_nodelay: bool = False) -> Any:
    """A synchronous publisher: ``publish`` serialises and writes to every subscriber in the calling thread.

    rospy's default (``queue_size=N``) hands each message to a writer thread per subscriber connection; at 100 Hz
    that handoff, a thread switch under the GIL per message and subscriber, is what cost the real-time graph most
    of its CPU (docs/ros.md, *Measured*). Synchronous writes never drop a message either (a full socket makes the
    publisher wait), which a lock-step graph wants. rospy warns that ``queue_size=None`` is synchronous: that is
    the point, so the warning is silenced here.
    """
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "The publisher should be created with an explicit", SyntaxWarning)
        return rospy.Publisher(topic, msg_class, queue_size=None, latch=latch, tcp_nodelay=tcp_nodelay)


def wait_for(cond: Any, what: str, timeout: float = CONNECT_TIMEOUT) -> None:
    """Poll ``cond()`` (wall clock) until true; raise RuntimeError naming ``what`` after ``timeout`` s."""
    t_end = time.monotonic() + timeout
    while not cond():
        if rospy.is_shutdown():
            raise RuntimeError(f"shut down while waiting for {what}")
        if time.monotonic() > t_end:
            raise RuntimeError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(0.01)


def wait_subscribers(pub: Any, n: int) -> None:
    """Wait until ``pub`` has ``n`` subscribers connected (messages sent before would be lost)."""
    wait_for(lambda: pub.get_num_connections() >= n, f"{n} subscriber(s) of {pub.resolved_name}")


def write_summary(data: dict[str, Any]) -> None:
    """Write ``data`` as JSON to the private parameter ``~summary`` (a path), if set (atomically)."""
    path = rospy.get_param("~summary", "")
    if not path:
        return
    p = Path(path)
    tmp = p.with_suffix(p.suffix + f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=1, default=float))
    os.replace(tmp, p)
