"""The testbed as a real ROS 1 graph: a roscore on a free loopback port, the three nodes and the bag recorder.

* lock-step: the same IAE as the in-process testbed run (sim.run) within 1 %, and the same numbers as the
  middleware-free lock-step loop (quadctl.node.fly) bit for bit: the graph adds no nondeterminism;
* real time (one scripted run shared by the tests below): the timing summary, a NaN IMU message refused and
  logged with the loop going on, the controller killed (the testbed cuts the motors 50 ms after the last command)
  and restarted (control resumes).
"""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from quadctl import frames
from quadctl.experiments.common import run_entry
from quadctl.experiments.testbed_exp import default_entries
from quadctl.node import COMMAND_TIMEOUT, ControllerCore, fly
from quadctl.ros.setup import GraphSettings, build_controller, build_scenario, esc_for

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: Simulated seconds of the lock-step run: the +20° roll step at 1 s and its settling.
LOCKSTEP_DURATION = 2.0
#: Plant time [s] of the first NaN IMU message in the real-time run, and of the controller's kill after it. The
#: glitch lasts NAN_PERIODS samples: a real-time controller answers the newest sample and may skip one when it is
#: behind, so at least one of them is answered (and refused) on a loaded machine too.
NAN_AT = 1.0
NAN_PERIODS = 3
KILL_AFTER = 2.0
#: How long the restarted controller flies before the run is ended [s].
AFTER_RESUME = 2.0


@pytest.fixture(scope="module")
def lockstep(ros, tmp_path_factory):
    """``quadctl ros testbed --duration 2 --out DIR``, and what it left in DIR."""
    import contextlib
    import io
    import json

    from quadctl.cli import main
    from quadctl.ros.bag import read_bag
    from quadctl.ros.cli import GraphRun

    out = tmp_path_factory.mktemp("lock")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["ros", "testbed", "--controller", "adsc", "--duration", str(LOCKSTEP_DURATION), "--out", str(out)])
    print(buf.getvalue())
    assert code == 0 and "status: COMPLETED" in buf.getvalue() and "IAE: geodesic" in buf.getvalue()
    summary = json.loads((out / "testbed-summary.json").read_text())
    controller = json.loads((out / "controller-summary.json").read_text())
    s = GraphSettings(controller="adsc", duration=LOCKSTEP_DURATION)
    return GraphRun(s, summary, controller, read_bag(out / "testbed.bag"), out / "testbed.bag", out)


def test_lockstep_iae_matches_in_process_run(lockstep):
    from quadctl.ros.cli import iae

    s = lockstep.settings
    sc = build_scenario(s)
    entry = next(e for e in default_entries(sc) if e.key == s.controller)
    in_process = run_entry(sc, entry).metrics()["all"]["att_ref.iae"]
    graph = iae(lockstep.result)["att_ref"]
    print(f"IAE_geo: graph {graph:.5f} deg s, in-process {in_process:.5f} deg s")
    assert lockstep.testbed["status"] == "COMPLETED" and lockstep.testbed["steps"] == sc.timing.n_steps
    assert lockstep.result.n == sc.timing.n_steps and not lockstep.testbed["cuts"]
    assert in_process > 1.0  # the roll step is in the window: the comparison is not of two near-zeros
    assert abs(graph - in_process) <= 0.01 * in_process


def test_lockstep_is_the_middleware_free_loop(lockstep):
    s = lockstep.settings
    sc = build_scenario(s)
    esc = esc_for(sc)
    local = fly(sc, ControllerCore.for_scenario(sc, build_controller(s, sc)), esc)
    res = lockstep.result
    assert np.all(res.internals["held"] == 0.0), "the controller held its output in a lock-step run"
    assert lockstep.controller["no_command"] == 0 and lockstep.controller["refused_samples"] == 0
    assert res.n == len(local["t"])
    R_local = frames.matrix_from_quat(local["q_true"])
    # the plant bit for bit: the same compiled steps on the same inputs, in the same order, and the same PWM counts
    np.testing.assert_array_equal(res.R, R_local)
    np.testing.assert_array_equal(res.Omega, local["Omega"])
    # the controller to the last bits: the magnetometer crosses the wire in tesla (REP 145), µT → T → µT is 1 ulp
    np.testing.assert_allclose(res.omega_cmd, local["omega_cmd"], rtol=1e-13, atol=0)
    np.testing.assert_allclose(res.u, local["u"], rtol=0, atol=1e-15 * np.abs(local["u"]).max())
    np.testing.assert_allclose(res.R_c, local["R_c"], rtol=0, atol=1e-13)  # and via the setpoint's quaternion


def test_bag_reads_back_into_a_result(lockstep, tmp_path):
    from quadctl.results import load

    res = lockstep.result
    assert load(lockstep.workdir / "paper-testbed-adsc-ros.npz") == res  # what the CLI saved
    assert res.scenario == "paper-testbed" and res.controller == "adsc" and res.status.name == "COMPLETED"
    assert np.all(np.isfinite(res.R_c)) and "held" in res.internals
    assert {"input_valid", "fallback"} <= set(res.internals)
    assert load(res.save(tmp_path / "r.npz")) == res


def test_launch_file_starts_the_same_graph(ros):
    from quadctl.ros import msgs

    pkg = Path(__file__).resolve().parents[2] / "src" / "quadctl" / "ros"
    env = dict(os.environ, ROS_PACKAGE_PATH=str(pkg))
    nodes = subprocess.run(
        ["roslaunch", "--nodes", "quadctl", "testbed.launch"], env=env, capture_output=True, text=True, check=True
    ).stdout.split()
    assert nodes == ["/ground_station", "/controller", "/testbed", "/recorder"]
    rec = subprocess.run(
        ["roslaunch", "--args", "/recorder", "quadctl", "testbed.launch"],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    for name in ("paper-testbed", "paper-testbed-noisy-truth"):
        suite = build_scenario(GraphSettings(scenario=name, duration=0.1)).plant.suite
        assert set(msgs.recorded(suite)) <= set(rec.split()), name
    tb = subprocess.run(
        ["roslaunch", "--args", "/testbed", "quadctl", "testbed.launch"],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "scripts/quadctl_node testbed" in tb


# ----------------------------------------------------------------------------------------------------------------
# real time
# ----------------------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def realtime(ros, tmp_path_factory):
    """A real-time run: NaN IMU at NAN_AT, controller killed at NAN_AT + KILL_AFTER, restarted, ended after it
    has flown AFTER_RESUME s again."""
    from quadctl.ros.bag import read_bag
    from quadctl.ros.graph import Graph

    wd = tmp_path_factory.mktemp("realtime")
    s = GraphSettings(controller="adsc", duration=600.0, realtime=True)  # ended early by finish()
    dt = 1.0 / s.rate
    glitch = [NAN_AT + i * dt for i in range(NAN_PERIODS)]
    with Graph(s, wd, testbed_params={"corrupt_imu_at": glitch}) as g:
        g.wait_log("testbed", "real time")
        niceness = {name: os.getpriority(os.PRIO_PROCESS, p.pid) for name, p in g.procs.items() if p.poll() is None}
        g.wait_log("controller", "input valid again")  # the NaN sample was refused, the next one flown
        time.sleep(KILL_AFTER)
        t_kill = time.time()
        g.kill("controller")
        time.sleep(0.2)
        mark = g.log_mark("testbed")
        g.start_node("controller")
        g.wait_log("testbed", "motors re-armed", since=mark)
        time.sleep(AFTER_RESUME)
        testbed = g.finish()
    return {
        "testbed": testbed,
        "controller": g.read_summary("controller"),
        "result": read_bag(g.bag),
        "controller_log": (wd / "controller.log").read_text(),
        "t_kill": t_kill - testbed["t0"],  # plant time of the kill
        "settings": s,
        "graph": g,
        "niceness": niceness,
    }


def test_real_time_graph_runs_its_side_processes_niced_and_commands_on_change(realtime):
    """The recorder and the ground station yield the cores to the control loop (graph.NICE), and the ground
    station's commands, sent only when the orientation changes, still give the bag the whole schedule."""
    from quadctl import frames
    from quadctl.node import schedule
    from quadctl.ros.graph import NICE

    base = os.getpriority(os.PRIO_PROCESS, 0)
    want = {name: min(19, base + NICE.get(name, 0)) for name in ("recorder", "ground_station", "controller", "testbed")}
    assert {name: realtime["niceness"][name] for name in want} == want
    res = realtime["result"]
    q = schedule(build_scenario(realtime["settings"]), len(res.t))
    np.testing.assert_allclose(res.R_ref, frames.matrix_from_quat(q), rtol=0, atol=1e-12)


def test_realtime_prints_its_timing_summary(realtime):
    from quadctl.ros.cli import GraphRun, format_summary

    tb = realtime["testbed"]
    run = GraphRun(realtime["settings"], tb, realtime["controller"], realtime["result"], None, Path("."))
    text = format_summary(run)
    print(text)
    for key in ("deadline misses", "end-to-end latency", "period jitter", "p50", "p99", "CPU time per control period"):
        assert key in text
    ctl = realtime["controller"]
    assert ctl["skipped_samples"] >= 0 and ctl["timing"]["cpu_per_period_ms"] > 0
    assert tb["timing"]["cpu_per_period_ms"] > 0
    lat = tb["timing"]["latency"]
    assert lat["n"] > 100 and 0 < lat["p50"] <= lat["p99"] <= lat["max"]


def test_nan_imu_is_refused_logged_and_the_loop_goes_on(realtime):
    res, tb = realtime["result"], realtime["testbed"]
    k0 = round(NAN_AT / tb["control_dt"])
    ks = range(k0, k0 + NAN_PERIODS)
    held = res.internals["held"]  # 1: refused, last safe command sent; NaN: no answer in the bag (skipped)
    answered = [k for k in ks if np.isfinite(held[k])]
    assert answered and all(held[k] == 1.0 for k in answered)  # every glitch sample answered was refused
    first = answered[0]
    assert f"refused input at t = {first * tb['control_dt'] + tb['t0']:.3f} s" in realtime["controller_log"]
    assert not np.any(held[k0 - 10 : k0] == 1.0) and not np.any(held[ks[-1] + 1 : ks[-1] + 50] == 1.0)
    assert np.any(held[ks[-1] + 1 : ks[-1] + 20] == 0.0)  # the samples after it were flown (NaN: not in the bag)
    flown = max(k for k in range(k0) if held[k] == 0.0)  # the last command flown before the glitch
    for k in answered:
        np.testing.assert_array_equal(res.omega_cmd[k], res.omega_cmd[flown])  # the last safe command again
    assert held[0] != 1.0  # the ground station's first command was there before the first sample


def kill_cut(tb: dict) -> tuple[dict, float]:
    """The watchdog cut of the kill and the time of the re-arm after it: the longest cut (the restart takes
    seconds; a controller starved for > 50 ms on a loaded machine trips the watchdog for milliseconds)."""
    pairs = [
        (c, min(r["t"] for r in tb["resumes"] if r["t"] > c["t"]))
        for c in tb["cuts"]
        if any(r["t"] > c["t"] for r in tb["resumes"])
    ]
    return max(pairs, key=lambda p: p[1] - p[0]["t"])


def test_killing_the_controller_cuts_the_motors_within_the_timeout(realtime):
    """The watchdog cuts the motors 50 ms (+ at most one 1 ms physics step) after the killed controller's last
    command, and they stay cut until the restarted controller commands again. Times are the testbed's plant time
    (on a starved machine the testbed runs behind the wall clock, and the watchdog counts plant time)."""
    tb, res = realtime["testbed"], realtime["result"]
    dt, T = tb["physics_dt"], tb["control_dt"]
    assert tb["cuts"] and all(COMMAND_TIMEOUT < c["age"] <= COMMAND_TIMEOUT + dt + 1e-9 for c in tb["cuts"])
    cut, resume = kill_cut(tb)
    k_cut, k_resume = int(np.ceil(cut["t"] / T)), int(resume // T)
    answered = np.isfinite(res.omega_cmd).all(axis=1)
    idx = np.nonzero(answered)[0]
    k_last = int(idx[np.argmax(np.diff(idx))])  # the killed controller's last answer: before the longest gap
    assert k_last * T <= cut["t_command"] + 1e-9 and cut["t"] - cut["t_command"] <= COMMAND_TIMEOUT + dt + 1e-9
    assert k_resume > k_cut + 1 and np.all(
        res.Omega[k_cut + 1 : k_resume][np.isfinite(res.Omega[k_cut + 1 : k_resume])] == 0.0
    )


def test_restarted_controller_resumes_control(realtime):
    """After the restart the motors follow commands again and the new controller flies its samples. (Counts are
    loose: on a starved machine the recorder and the testbed fall behind; timing is measured in bench/.)"""
    tb, res = realtime["testbed"], realtime["result"]
    _, resume = kill_cut(tb)
    k = int(np.ceil(resume / tb["control_dt"])) + 1
    assert res.n - k >= 10
    Omega = res.Omega[k:][np.isfinite(res.Omega[k:]).all(axis=1)]
    assert len(Omega) and np.mean(np.all(Omega > 0.0, axis=1)) > 0.5  # the motors follow commands again
    assert np.any(res.internals["held"][k:] == 0.0)  # samples flown by the restarted controller
    assert realtime["controller"]["samples"] >= 10
