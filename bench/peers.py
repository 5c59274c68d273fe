"""Peer simulators on their closest equivalent of quadctl's closed-loop task (run by bench_speed.py).

Runs inside a throwaway virtual environment with crazyflow and RotorPy installed (never imported by quadctl).
Prints one JSON line: closed-loop (vehicle-)steps per second per configuration.

* crazyflow 0.4: JAX ``lax.scan``, its default (Euler) integrator at 500 Hz, Mellinger state controller at 500 Hz,
  float32, hover command; one world and N worlds (one drone each). Compile time is not counted.
* RotorPy 3: one vehicle, ``SE3Control``, hover trajectory, 100 Hz (``solve_ivp`` every step).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time


def crazyflow_rate(n: int, steps: int, repeats: int) -> float:
    import jax
    import numpy as np
    from crazyflow.control import Control
    from crazyflow.sim import Sim

    sim = Sim(n_worlds=n, n_drones=1, control=Control.state, freq=500, state_freq=500, attitude_freq=500, device="cpu")
    sim.reset()
    cmd = np.zeros((n, 1, 16))  # crazyflow 0.4 state command: pos, vel, acc, yaw, rates, ...
    cmd[..., 2] = 1.0
    sim.state_control(cmd)
    sim.step(steps)
    jax.block_until_ready(sim.data)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        sim.step(steps)
        jax.block_until_ready(sim.data)
        times.append(time.perf_counter() - t0)
    return n * steps / statistics.median(times)


def crazyflow_flops_per_step() -> float:
    """XLA's flop count of one crazyflow step of one drone (a scan of length 1, compiled on its own)."""
    import jax
    import numpy as np
    from crazyflow.control import Control
    from crazyflow.sim import Sim

    sim = Sim(n_worlds=1, n_drones=1, control=Control.state, freq=500, state_freq=500, attitude_freq=500, device="cpu")
    sim.reset()
    cmd = np.zeros((1, 1, 16))
    cmd[..., 2] = 1.0
    sim.state_control(cmd)
    sim.step(1)
    cost = sim._step.lower(sim.data, n_steps=1).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    jax.block_until_ready(sim.data)
    return float(cost.get("flops", float("nan")))


def rotorpy_rate(seconds: float) -> float:
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.environments import Environment
    from rotorpy.trajectories.hover_traj import HoverTraj
    from rotorpy.vehicles.crazyflie_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor

    env = Environment(
        vehicle=Multirotor(quad_params), controller=SE3Control(quad_params), trajectory=HoverTraj(), sim_rate=100
    )
    t0 = time.perf_counter()
    env.run(t_final=seconds, plot=False, animate_bool=False, verbose=False)
    return seconds * 100 / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="1,100,1000,10000")
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    reps = 3 if a.quick else 5
    out: dict[str, float] = {}
    for n in [int(s) for s in a.sizes.split(",")]:
        steps = 5000 if n <= 100 else (1000 if n <= 1000 else 250)
        out[f"crazyflow_{n}"] = crazyflow_rate(n, steps, reps)
    try:
        out["crazyflow_flops_per_step"] = crazyflow_flops_per_step()
    except Exception as exc:  # report, do not hide
        print(f"crazyflow flop count failed: {exc!r}")
    try:
        out["rotorpy_1"] = rotorpy_rate(2.0 if a.quick else 5.0)
    except Exception as exc:  # report, do not hide, a peer that fails
        out["rotorpy_error"] = float("nan")
        print(f"rotorpy failed: {exc!r}")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
