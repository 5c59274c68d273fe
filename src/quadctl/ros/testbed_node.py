"""The ``testbed`` node: the simulated 3-DOF gimbal (:class:`quadctl.node.GimbalRig`) standing in for hardware.

Each control period it publishes every IMU of the scenario (``sensor_msgs/Imu`` + ``sensor_msgs/MagneticField`` on
``/imuN/data`` and ``/imuN/mag``: a sensor suite's raw readings; ``/imu/...`` with the attitude solution without a
suite, :func:`quadctl.ros.msgs.imu_names`), the encoders and rotor speeds (``sensor_msgs/JointState``), the truth
(``/testbed/truth``, simulation only) and, in lock-step, the ``/clock``; it flies the PWM counts of
``/motor_command`` through the ESC model, and cuts the motors when the newest command is older than the command
timeout (50 ms).

* Lock-step (``/use_sim_time``): period k is published at sim time :data:`LOCKSTEP_EPOCH` + t_k, and the rig
  advances only when the controller's command for it has arrived (``/clock`` is re-sent while it waits, so a late
  subscriber catches up); after :data:`LOCKSTEP_WAIT` s of wall time without an answer it advances without one
  (the watchdog then cuts the motors after 50 ms of sim time).
* Real time: period k is published at wall time T0 + k·T, and the commands that arrived meanwhile are flown from
  the physics step after their arrival; the node measures tick lateness, end-to-end latency (IMU message → motor
  command at the testbed) and deadline misses (a command not here before the next sample).

Private parameters: ``~summary`` (path of the JSON summary), ``~corrupt_imu_at`` (list of times [s] at which the
first IMU's message is sent with NaN in it: fault injection).
"""

from __future__ import annotations

import contextlib
import json
import threading
import time
from typing import Any

import numpy as np

from quadctl import sim
from quadctl.node import GimbalRig, esc_for
from quadctl.ros import msgs, rosnode
from quadctl.ros.setup import GraphSettings, build_scenario
from quadctl.ros.timing import percentiles, period_stats

rospy = rosnode.rospy
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import Imu, JointState, MagneticField  # noqa: E402
from std_msgs.msg import String  # noqa: E402

#: Wall-clock wait [s] for the controller's answer in lock-step before the rig advances without one.
LOCKSTEP_WAIT = 60.0
#: How often [s] /clock is re-sent while the testbed waits in lock-step.
CLOCK_RESEND = 0.05
#: Sim time [s] of sample 0 in lock-step (ROS reads a time of 0 as "not set", and sim-time nodes wait for a
#: valid /clock before they subscribe).
LOCKSTEP_EPOCH = 1.0
#: Delay [s] between the start announcement and the first sample of a real-time run.
START_DELAY = 0.5


class Testbed:
    """The node: publishers, the command subscriber and the two loops."""

    def __init__(self, s: GraphSettings) -> None:
        self.s = s
        self.sc = build_scenario(s)
        self.rig = GimbalRig(self.sc, esc_for(self.sc), s.command_timeout)
        self.dt = self.sc.timing.control_dt
        self.n = self.sc.timing.n_steps
        self.corrupt = {round(float(t) / self.dt) for t in rospy.get_param("~corrupt_imu_at", [])}
        self.imus = msgs.imu_names(self.sc.plant.suite)
        pub = rosnode.publisher
        self.pub_imu = [pub(msgs.imu_topic(n), Imu, tcp_nodelay=True) for n in self.imus]
        self.pub_mag = [pub(msgs.mag_topic(n), MagneticField, tcp_nodelay=True) for n in self.imus]
        self.pub_joints = pub(msgs.JOINTS, JointState, tcp_nodelay=True)
        self.pub_truth = pub(msgs.TRUTH, Imu)
        self.pub_info = rospy.Publisher(msgs.TESTBED_INFO, String, queue_size=2, latch=True)
        self.pub_clock = None if s.realtime else rospy.Publisher(msgs.CLOCK, Clock, queue_size=10)
        self.lock = threading.Condition()
        self.inbox: list[tuple[float, Any, np.ndarray]] = []  # (rx monotonic, stamp, pwm)
        self.controller_info: dict[str, Any] | None = None
        self.ground_info: dict[str, Any] | None = None
        self.t0_wall = 0.0 if s.realtime else LOCKSTEP_EPOCH  # stamp of sample 0 [s]
        self.t0_mono = 0.0
        self.pub_mono = np.full(self.n, np.nan)  # real time: when sample k was published (monotonic)
        self.rx_mono = np.full(self.n, np.nan)  # first command answering sample k arrived (monotonic)
        self.lateness = np.full(self.n, np.nan)
        self.malformed = 0
        rospy.Subscriber(msgs.MOTORS, JointState, self.on_command, queue_size=100, tcp_nodelay=True)
        rospy.Subscriber(msgs.CONTROLLER_INFO, String, self.on_controller_info, queue_size=2)
        rospy.Subscriber(msgs.GROUND_INFO, String, self.on_ground_info, queue_size=2)

    # callbacks --------------------------------------------------------------------------------------------------

    def on_command(self, m: Any) -> None:
        rx = time.monotonic()
        pwm = msgs.pwm_of(m)
        if pwm is None:
            self.malformed += 1
            rospy.logerr_throttle(1.0, f"testbed: malformed motor command ignored (names {list(m.name)})")
            return
        with self.lock:
            self.inbox.append((rx, m.header.stamp, pwm))
            k = self.k_of(m.header.stamp)
            if 0 <= k < self.n and not np.isfinite(self.rx_mono[k]):
                self.rx_mono[k] = rx
            self.lock.notify_all()

    def on_controller_info(self, m: Any) -> None:
        self.controller_info = json.loads(m.data)

    def on_ground_info(self, m: Any) -> None:
        self.ground_info = json.loads(m.data)

    def k_of(self, stamp: Any) -> int:
        return round((stamp.to_sec() - self.t0_wall) / self.dt)

    def stamp(self, k: int) -> Any:
        return rospy.Time.from_sec(self.t0_wall + k * self.dt)

    # publishing -------------------------------------------------------------------------------------------------

    def info(self, **extra: Any) -> dict[str, Any]:
        sc = self.sc
        return {
            "scenario": sc.name,
            "seed": sc.seed,
            "control_dt": self.dt,
            "physics_dt": sc.timing.dt,
            "n_steps": self.n,
            "duration": self.n * self.dt,
            "phases": [list(p) for p in sc.phases],
            "point": [float(v) for v in np.asarray(sc.x0.p)],
            "realtime": self.s.realtime,
            "t0": self.t0_wall,
            "command_timeout": self.s.command_timeout,
            **extra,
        }

    def log_events(self, seen: list[int]) -> None:
        """Log the watchdog's new cuts and re-arms (``seen``: how many of each were logged already)."""
        ev = self.rig.events
        for c in ev.cuts[seen[0] :]:
            rospy.logwarn(f"testbed: motors cut at t = {c['t']:.3f} s (newest command {1e3 * c['age']:.1f} ms old)")
        for r in ev.resumes[seen[1] :]:
            rospy.loginfo(f"testbed: motors re-armed at t = {r['t']:.3f} s by a new command")
        seen[:] = [len(ev.cuts), len(ev.resumes)]

    def publish(self, k: int) -> None:
        r = self.rig.reading()
        st = self.stamp(k)
        for i, name in enumerate(self.imus):
            self.pub_mag[i].publish(msgs.mag_msg(r, i, name, st))
        self.pub_joints.publish(msgs.joints_msg(r, st))
        if k in self.corrupt:
            rospy.logwarn(f"testbed: fault injection, NaN {self.imus[0]} message at t = {r.t:.3f} s")
        for i, name in enumerate(self.imus):
            self.pub_imu[i].publish(msgs.imu_msg(r, i, name, st, corrupt=i == 0 and k in self.corrupt))
        self.pub_truth.publish(msgs.truth_msg(r, st))  # last: only the recorder reads it

    def barrier(self) -> None:
        """Wait for the controller and the ground station (ready and connected) and the recorder before the first
        sample."""
        extra = int(self.s.record)
        stop = threading.Event()
        if self.pub_clock is not None:  # sim-time nodes (the recorder) wait for a valid /clock before subscribing
            threading.Thread(target=self._clock_until, args=(stop,), daemon=True).start()
        try:
            for pub in (*self.pub_imu, *self.pub_mag, self.pub_joints):
                rosnode.wait_subscribers(pub, 1 + extra)
            rosnode.wait_subscribers(self.pub_truth, extra)
            rosnode.wait_for(lambda: self.controller_info is not None, "the controller's /controller/info")
            rosnode.wait_for(lambda: self.ground_info is not None, "the ground station's /ground_station/info")
        finally:
            stop.set()

    def _clock_until(self, stop: threading.Event) -> None:
        while not stop.wait(CLOCK_RESEND):
            self.pub_clock.publish(Clock(clock=self.stamp(0)))

    # loops ------------------------------------------------------------------------------------------------------

    def run_lockstep(self) -> None:
        self.pub_info.publish(msgs.json_msg(self.info(state="running")))
        seen = [0, 0]
        for k in range(self.n):
            st = self.stamp(k)
            self.pub_clock.publish(Clock(clock=st))
            self.publish(k)
            pwm = self.wait_answer(st)
            if pwm is None:
                rospy.logwarn(f"testbed: no command for t = {self.rig.t:.3f} s after {LOCKSTEP_WAIT:g} s (wall)")
            status = self.rig.advance([] if pwm is None else [(self.rig.t, pwm)])
            self.log_events(seen)
            if status != sim.ExitStatus.RUNNING:
                break
            if rospy.is_shutdown():
                break
        self.pub_clock.publish(Clock(clock=self.stamp(self.rig.k)))

    def wait_answer(self, st: Any) -> np.ndarray | None:
        t_end = time.monotonic() + LOCKSTEP_WAIT
        with self.lock:
            while not rospy.is_shutdown():
                for i, (_, stamp, pwm) in enumerate(self.inbox):
                    if stamp == st:
                        del self.inbox[: i + 1]
                        return pwm
                left = t_end - time.monotonic()
                if left <= 0:
                    self.inbox.clear()
                    return None
                if not self.lock.wait(min(CLOCK_RESEND, left)):
                    self.pub_clock.publish(Clock(clock=st))
        return None

    def run_realtime(self) -> None:
        self.t0_mono = time.monotonic() + START_DELAY
        self.t0_wall = time.time() + START_DELAY
        self.cpu = [time.process_time(), float("nan")]  # the node's CPU seconds over the loop (every thread)
        self.pub_info.publish(msgs.json_msg(self.info(state="running")))
        seen = [0, 0]
        for k in range(self.n):
            target = self.t0_mono + k * self.dt
            while (left := target - time.monotonic()) > 0:  # one sleep, no spinning: the CPU is the graph's
                time.sleep(left)
            self.lateness[k] = time.monotonic() - target
            if k > 0:
                # arrival in plant time, clamped into the period being integrated: a testbed starved of CPU
                # runs behind the wall clock, and what arrived meanwhile arrived before this period's end
                lo, hi = self.rig.t, self.rig.t + self.dt
                with self.lock:
                    arrivals = [(min(max(rx - self.t0_mono, lo), hi), pwm) for rx, _, pwm in self.inbox]
                    self.inbox.clear()
                status = self.rig.advance(arrivals)
                self.log_events(seen)
                if status != sim.ExitStatus.RUNNING or rospy.is_shutdown():
                    break
            self.publish(k)
            self.pub_mono[k] = time.monotonic()
        self.cpu[1] = time.process_time()
        if not rospy.is_shutdown():
            time.sleep(2 * self.dt)  # the last sample's answer

    def timing(self) -> dict[str, Any]:
        n = self.rig.k
        pub, rx = self.pub_mono[:n], self.rx_mono[:n]
        # the deadline of sample k is the next sample (when the testbed took it; nominally T0 + (k+1)·T)
        nominal = self.t0_mono + (np.arange(n) + 1) * self.dt
        deadline = np.append(pub[1:], pub[-1:] + self.dt) if n else nominal
        missed = ~(rx < np.where(np.isfinite(deadline), deadline, nominal))
        return {
            "samples": int(n),
            "misses": int(np.sum(missed)),
            "miss_fraction": float(np.mean(missed)) if n else float("nan"),
            "latency": percentiles(rx - pub),
            "tick_lateness": percentiles(self.lateness[:n]),
            "command_period": period_stats(rx, self.dt),
            "cpu_per_period_ms": 1e3 * (self.cpu[1] - self.cpu[0]) / max(n, 1),
        }

    def summary(self) -> dict[str, Any]:
        ev = self.rig.events
        out = self.info(
            state="done",
            status=self.rig.status.name if self.rig.status != sim.ExitStatus.RUNNING else "COMPLETED",
            steps=self.rig.k,
            cuts=ev.cuts,
            resumes=ev.resumes,
            malformed_commands=self.malformed,
        )
        if self.s.realtime:
            out["timing"] = self.timing()
        return out


def main() -> None:
    s = rosnode.start("testbed")
    tb = Testbed(s)
    tb.rig.warm_up()
    tb.barrier()
    rospy.loginfo(
        f"testbed: {tb.sc.name}, {tb.n} periods of {tb.dt * 1e3:g} ms, {'real time' if s.realtime else 'lock-step'}"
    )
    with contextlib.suppress(KeyboardInterrupt):  # SIGINT: rospy shuts down; end with what was flown
        tb.run_realtime() if s.realtime else tb.run_lockstep()
    out = tb.summary()
    rosnode.write_summary(out)
    if not rospy.is_shutdown():  # stopped early (SIGINT): the recorder is going too
        tb.pub_info.publish(msgs.json_msg(out))
        time.sleep(0.2)  # let the latched outcome reach the recorder
    print(f"testbed: done after {tb.rig.k} periods, {len(out['cuts'])} motor cut(s)", flush=True)
    rospy.signal_shutdown("run complete")
