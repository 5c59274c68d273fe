"""The ``controller`` node: estimator + a registered controller (:class:`quadctl.node.ControllerCore`).

Each control period's samples (every IMU's ``/imuN/data`` and ``/imuN/mag`` with the ``/joint_states`` of the same
stamp, published by the testbed at the graph's rate, 100 Hz by default) give one motor command on
``/motor_command`` stamped like the sample, plus the attitude set-point and the internals for the log. The
commanded orientation is, in lock-step, the newest ``/ground_station/attitude_command`` whose stamp is not after
the sample's (the node waits, bounded, until the ground station has sent it, so runs are deterministic), and in
real time the newest one received.

In real time the node answers the newest complete sample only: a worker thread takes it from a one-slot mailbox,
and a sample that a newer one replaced before the worker got to it is skipped (counted in the summary; the
testbed counts it as a missed deadline). A controller that fell behind (a CPU stall) so resumes on fresh data at
once instead of working through a backlog of stale samples, each answered too late. Lock-step answers every sample
in its callback, in order.

Refused inputs (NaN/inf, a non-unit quaternion, a missing attitude command) are logged with ``rospy.logerr`` and
the last safe command is sent again; a refused attitude command is dropped (the previous one stays in effect).
Private parameter ``~summary``: path of the JSON summary written at shutdown (refusals, compute-time statistics).
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from typing import Any

import numpy as np

from quadctl import frames
from quadctl.node import CommandSchedule, ControllerCore, check_quaternion
from quadctl.ros import msgs, rosnode
from quadctl.ros.setup import GraphSettings, build_controller, build_scenario
from quadctl.ros.timing import percentiles, period_stats

__all__ = ["Controller", "main"]

rospy = rosnode.rospy
from geometry_msgs.msg import QuaternionStamped  # noqa: E402
from sensor_msgs.msg import Imu, JointState, MagneticField  # noqa: E402
from std_msgs.msg import String  # noqa: E402

#: Wall-clock wait [s] in lock-step for the attitude command of a sample before it is refused.
COMMAND_WAIT = 30.0
#: Samples kept while waiting for their other parts (stamps older than the newest by more are dropped).
SYNC_WINDOW = 50


class Controller:
    """The node: the core, the per-stamp synchroniser of the inputs and the command buffer."""

    def __init__(self, s: GraphSettings) -> None:
        self.s = s
        sc = build_scenario(s)
        self.dt = sc.timing.control_dt
        self.core = ControllerCore.for_scenario(
            sc,
            build_controller(s, sc),
            log_error=lambda m: rospy.logerr(f"controller: {m}"),
            log_info=lambda m: rospy.loginfo(f"controller: {m}"),
        )
        self.imus = msgs.imu_names(sc.plant.suite)
        self.n_parts = 2 * len(self.imus) + 1  # every IMU's data and mag, and the joint state
        self.internal_shapes = {k: list(np.shape(v)) for k, v in self.core._last.internals.items()}
        q = 100
        self.pub_motor = rosnode.publisher(msgs.MOTORS, JointState, tcp_nodelay=True)
        self.pub_setpoint = rosnode.publisher(msgs.SETPOINT, QuaternionStamped)
        self.pub_internals = rosnode.publisher(msgs.INTERNALS, JointState)
        self.pub_info = rospy.Publisher(msgs.CONTROLLER_INFO, String, queue_size=2, latch=True)
        self.is_ready = threading.Event()
        self.sync_lock = threading.Lock()
        self.step_lock = threading.Lock()
        self.parts: dict[Any, dict[tuple[str, int], Any]] = {}
        self.commands = CommandSchedule()
        self.refused_commands = 0
        self.no_command = 0
        self.compute: list[float] = []
        self.cpu: tuple[float, float] | None = None  # the node's CPU seconds (every thread) at its first, last answer
        self.out_mono: list[float] = []
        self.mailbox: tuple[Any, dict[tuple[str, int], Any]] | None = None  # real time: the newest complete sample
        self.mail = threading.Condition()
        self.skipped = 0  # real time: complete samples replaced by a newer one before they were answered
        if s.realtime:
            threading.Thread(target=self.worker, name="controller-step", daemon=True).start()
        for i, name in enumerate(self.imus):
            rospy.Subscriber(msgs.imu_topic(name), Imu, self.on_part(("imu", i)), queue_size=q, tcp_nodelay=True)
            rospy.Subscriber(
                msgs.mag_topic(name), MagneticField, self.on_part(("mag", i)), queue_size=q, tcp_nodelay=True
            )
        rospy.Subscriber(msgs.JOINTS, JointState, self.on_part(("joints", 0)), queue_size=q, tcp_nodelay=True)
        rospy.Subscriber(msgs.COMMAND, QuaternionStamped, self.on_command, queue_size=1000)

    # inputs -----------------------------------------------------------------------------------------------------

    def on_part(self, part: tuple[str, int]) -> Any:
        def callback(m: Any) -> None:
            stamp = m.header.stamp
            with self.sync_lock:
                got = self.parts.setdefault(stamp, {})
                got[part] = m
                if len(got) < self.n_parts:
                    if len(self.parts) > SYNC_WINDOW:
                        for old in sorted(self.parts)[:-SYNC_WINDOW]:
                            del self.parts[old]
                    return
                del self.parts[stamp]
            if self.s.realtime:
                self.post(stamp, got)
            else:
                self.step(stamp, got)

        return callback

    def post(self, stamp: Any, got: dict[tuple[str, int], Any]) -> None:
        """Real time: put a complete sample in the mailbox for the worker (replacing one not taken yet)."""
        with self.mail:
            if self.mailbox is not None:
                self.skipped += 1
            self.mailbox = (stamp, got)
            self.mail.notify()

    def worker(self) -> None:
        """Real time: answer the newest complete sample, one at a time."""
        while not rospy.is_shutdown():
            with self.mail:
                if not self.mail.wait_for(lambda: self.mailbox is not None, timeout=0.1):
                    continue
                stamp, got = self.mailbox
                self.mailbox = None
            self.step(stamp, got)

    def on_command(self, m: Any) -> None:
        q = msgs.from_xyzw(m.quaternion)
        reason = check_quaternion(q, "attitude command")
        if reason is not None:
            self.refused_commands += 1
            rospy.logerr(f"controller: refused {reason} at t = {m.header.stamp.to_sec():.3f} s; previous one kept")
            return
        self.commands.add(m.header.stamp, q)

    def command_at(self, stamp: Any) -> np.ndarray | None:
        """Lock-step: the newest attitude command stamped at or before ``stamp``, once one stamped at or after it
        has arrived (the schedule is known up to the sample; waits up to :data:`COMMAND_WAIT` s). Real time: the
        newest command received (what a live ground station has in effect now, also when the testbed lags the
        wall clock)."""
        if self.s.realtime:
            return self.commands.newest()
        q, known = self.commands.in_effect(stamp, COMMAND_WAIT)
        if not known:
            rospy.logwarn(f"controller: no attitude command up to t = {stamp.to_sec():.3f} s yet")
        return q

    # the step ---------------------------------------------------------------------------------------------------

    def step(self, stamp: Any, got: dict[str, Any]) -> None:
        if not self.is_ready.is_set():  # no command before the testbed and the recorder listen
            return
        n = len(self.imus)
        sample = msgs.sample_of([got["imu", i] for i in range(n)], [got["mag", i] for i in range(n)], got["joints", 0])
        q_ref = self.command_at(stamp)
        if q_ref is None:
            self.no_command += 1
            rospy.logerr_throttle(1.0, f"controller: no attitude command for t = {stamp.to_sec():.3f} s")
            q_ref = np.full(4, np.nan)  # refused by the core: the last safe command is held
        with self.step_lock:
            t0 = time.perf_counter()
            out = self.core.step(sample, q_ref)
            self.compute.append(time.perf_counter() - t0)
            now = time.process_time()
            self.cpu = (now, now) if self.cpu is None else (self.cpu[0], now)
            self.pub_motor.publish(msgs.motor_msg(out, stamp))
            self.out_mono.append(time.monotonic())
        self.pub_setpoint.publish(msgs.setpoint_msg(out, stamp, frames.quat_from_matrix(out.R_c)))
        self.pub_internals.publish(msgs.internals_msg(out, stamp))

    # start and end ----------------------------------------------------------------------------------------------

    def ready(self) -> None:
        """Announce the node (latched) once the testbed and the recorder listen to its outputs."""
        extra = int(self.s.record)
        rosnode.wait_subscribers(self.pub_motor, 1 + extra)
        for pub in (self.pub_setpoint, self.pub_internals):
            rosnode.wait_subscribers(pub, extra)
        info = {
            "controller": self.s.controller,
            "estimator": self.core.estimator.name,
            "rate": self.s.rate,
            "internals": self.internal_shapes,
            "pid": os.getpid(),
        }
        self.is_ready.set()
        self.pub_info.publish(msgs.json_msg(info))

    def cpu_per_period_ms(self) -> float:
        """The node's CPU time (every thread, ROS's included) per control period of wall time between its first
        and last answer [ms]."""
        if self.cpu is None or self.out_mono[-1] <= self.out_mono[0]:
            return float("nan")
        periods = (self.out_mono[-1] - self.out_mono[0]) / self.dt
        return 1e3 * (self.cpu[1] - self.cpu[0]) / periods

    def summary(self) -> dict[str, Any]:
        return {
            "controller": self.s.controller,
            "samples": len(self.compute),
            "refused_samples": self.core.refused,
            "refused_commands": self.refused_commands,
            "no_command": self.no_command,
            "skipped_samples": self.skipped,
            "timing": {
                "compute": percentiles(np.asarray(self.compute)),
                "output_period": period_stats(np.asarray(self.out_mono), self.dt),
                "cpu_per_period_ms": self.cpu_per_period_ms(),
            },
        }


def main() -> None:
    s = rosnode.start("controller")
    node = Controller(s)
    rospy.on_shutdown(lambda: rosnode.write_summary(node.summary()))
    with contextlib.suppress(KeyboardInterrupt):  # SIGINT while starting: rospy shuts down (summary written)
        node.ready()
        rospy.loginfo(f"controller: {s.controller} at {s.rate:g} Hz, estimator {node.core.estimator.name}")
        rospy.spin()
