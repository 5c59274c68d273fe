"""Cost of sensing and estimation in the loop: ns per vehicle-step of the mission with and without them.

Run: ``python bench/bench_sensing.py [--quick] [--sizes 1,100] [--estimators truth,mekf,...]``

Configurations, measured in the same run on the same machine:

* ``noisy-truth``: ``paper-mission`` as shipped (the white-noise state model, no sensor suite): the baseline of
  the first ratio column (the cost of sensing and estimation together);
* ``suite+truth``: ``paper-mission-estimated``'s sensors (two BMI088-class IMUs, motion-capture fix, rotor
  vibration) with the ``truth`` estimator (the controller reads the true state): the sensor models' own cost, and
  the baseline of the second ratio column and of the "estimator" column (the estimator's own cost, ns per
  vehicle-step: this configuration's time minus suite+truth's);
* ``suite+E``: the same sensors feeding estimator E (built by the scenario, so its ``mag_ref`` is the scenario's
  field, as in a real run).

ADSC, RK4 at 1 kHz, controller at 1 kHz, float64, ``sim.rollout`` without records (the blocked noise draw of
``sim.noise_source``), ``vmap`` over N vehicles with their own seeds. Medians of several repetitions.
"""

from __future__ import annotations

import argparse
import statistics
import time
import tomllib
import warnings
from functools import partial
from importlib import resources

import jax

import quadctl  # noqa: F401  (configures JAX)
from quadctl import sim
from quadctl.controllers.registry import make_controller
from quadctl.errors import ConfigError
from quadctl.scenarios import compile_scenario, load_scenario
from quadctl.scenarios.schema import validate

warnings.filterwarnings("ignore", message=".*triangle")


def estimated_plant(duration: float, estimator: str) -> sim.Plant:
    name = "paper-mission-estimated"
    data = tomllib.loads((resources.files("quadctl.scenarios") / f"{name}.toml").read_text(encoding="utf-8"))
    data["estimator"], data["duration"] = {"kind": estimator}, duration
    return compile_scenario(validate(data, name)).plant


def ns_per_vehicle_step(ctrl, plant, sc, n: int, repeats: int) -> float:
    f = jax.jit(jax.vmap(partial(sim.rollout, timing=sc.timing, record=False), in_axes=(None, None, None, None, 0)))
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    jax.block_until_ready(f(ctrl, plant, sc.trajectory, sc.x0, keys))  # compile
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(f(ctrl, plant, sc.trajectory, sc.x0, keys))
        times.append(time.perf_counter() - t0)
    return statistics.median(times) / (n * sc.timing.n_steps) * 1e9


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1 s missions, 2 repetitions")
    ap.add_argument("--sizes", default="1,100", help="batch sizes N")
    ap.add_argument("--estimators", default="complementary,madgwick,mekf,position-ekf", help="estimators on the suite")
    args = ap.parse_args()
    duration, repeats = (1.0, 2) if args.quick else (5.0, 5)
    sc = load_scenario("paper-mission").with_options(duration=duration)
    ctrl = make_controller("adsc", sc.nominal)
    configs = {"noisy-truth": sc.plant, "suite+truth": estimated_plant(duration, "truth")}
    for name in args.estimators.split(","):
        try:
            configs[f"suite+{name}"] = estimated_plant(duration, name)
        except ConfigError as exc:
            print(f"suite+{name}: skipped ({exc})")
    sizes = [int(s) for s in args.sizes.split(",")]
    print(f"ADSC on paper-mission, {duration:g} s at 1 kHz, {jax.devices()[0].platform}, median of {repeats}")
    for n in sizes:
        print(f"\nN = {n}: ns per vehicle-step; ratio to noisy-truth, to suite+truth; the estimator's own ns")
        print(f"{'configuration':<22} {'ns/step':>9} {'/noisy':>7} {'/suite':>7} {'estimator':>10}")
        t0 = t_suite = None
        for label, plant in configs.items():
            t = ns_per_vehicle_step(ctrl, plant, sc, n, repeats)
            t0 = t if t0 is None else t0
            t_suite = t if label == "suite+truth" else t_suite
            rel = f"{t / t_suite:6.2f}x" if t_suite is not None else ""
            own = f"{t - t_suite:8.0f} ns" if t_suite is not None and label != "suite+truth" else ""
            print(f"{label:<22} {t:9.0f} {t / t0:6.2f}x {rel:>7} {own:>10}")


if __name__ == "__main__":
    main()
