"""The ``ground_station`` node: publishes the scenario's commanded orientation schedule.

Once the controller (and the recorder) listen, it announces itself on ``/ground_station/info`` (latched; the
testbed starts after that). The schedule sample of t_k = T0 + k·T (T the graph's control period, T0 the testbed's
start time from ``/testbed/info``) goes out as ``geometry_msgs/QuaternionStamped`` stamped t_k; the controller
flies the newest one whose stamp is not after its sample.

* Lock-step ("now" is ``/clock``): each sample is sent :data:`LOOKAHEAD` s of sim time before it applies (a mission
  uploaded slightly ahead), so the controller always has it when its IMU sample comes (deterministic runs).
* Real time (wall clock): each change of the commanded orientation is sent when it applies, like a live ground
  station (the first one at once, so the controller has it before the testbed's first sample); the topic is
  latched, so a controller that (re)starts gets the command in effect at once. The controller flies the newest
  command it has, so the samples between changes would only repeat it (the paper's schedule is piecewise
  constant: 100 messages a second became a few, each a wake-up of the controller and the recorder).
"""

from __future__ import annotations

import json
import time
from typing import Any

import numpy as np

from quadctl.node import schedule
from quadctl.ros import msgs, rosnode
from quadctl.ros.setup import build_scenario

__all__ = ["LOOKAHEAD", "changes", "main"]

rospy = rosnode.rospy
from geometry_msgs.msg import QuaternionStamped  # noqa: E402
from std_msgs.msg import String  # noqa: E402

#: How far ahead of its time [s] each schedule sample is sent.
LOOKAHEAD = 0.2
#: Longest sleep [s, wall clock] of the publishing loop (lock-step: /clock moves only when the nodes answer).
POLL = 0.01


def main() -> None:
    s = rosnode.start("ground_station")
    sc = build_scenario(s)
    dt, n = sc.timing.control_dt, sc.timing.n_steps
    q = schedule(sc, n)
    pub = rosnode.publisher(msgs.COMMAND, QuaternionStamped, latch=True)
    ahead = 0.0 if s.realtime else LOOKAHEAD
    info: dict[str, Any] = {}

    def on_info(m: Any) -> None:
        info.update(json.loads(m.data))

    rospy.Subscriber(msgs.TESTBED_INFO, String, on_info, queue_size=2)
    pub_info = rospy.Publisher(msgs.GROUND_INFO, String, queue_size=2, latch=True)
    rosnode.wait_subscribers(pub, 1 + int(s.record))
    pub_info.publish(msgs.json_msg({"scenario": sc.name, "commands": n, "lookahead": ahead}))
    rosnode.wait_for(lambda: "t0" in info, "the testbed's start time on /testbed/info")
    t0 = float(info["t0"])
    rospy.loginfo(f"ground_station: {n} commanded orientations of {sc.name}, {ahead:g} s ahead")
    sent = changes(q) if s.realtime else list(range(n))
    i = 0
    while i < len(sent) and not rospy.is_shutdown():
        now = rospy.get_time()
        while i < len(sent) and (i == 0 or t0 + sent[i] * dt <= now + ahead):  # the first: in effect before the start
            k = sent[i]
            m = QuaternionStamped(header=msgs.header(rospy.Time.from_sec(t0 + k * dt), msgs.WORLD_FRAME))
            m.quaternion = msgs.to_xyzw(q[k])
            pub.publish(m)
            i += 1
        if i < len(sent):  # until the next command is due (real time) or for POLL (lock-step: sim time, when it moves)
            due = t0 + sent[i] * dt - ahead - rospy.get_time()
            time.sleep(min(max(due, 0.0), POLL) if s.realtime else POLL)
    rospy.spin()


def changes(q: np.ndarray) -> list[int]:
    """The indices k of the schedule ``q`` (n, 4) whose orientation differs from sample k − 1's (0 included)."""
    differs = np.any(q[1:] != q[:-1], axis=1)
    return [0, *(np.flatnonzero(differs) + 1).tolist()]
