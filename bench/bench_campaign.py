"""Campaign throughput: samples/s and vehicle-steps/s of ``run_campaign``, serial and on 1 and 2 Dask workers.

Run from the repository root::

    PYTHONPATH=src python bench/bench_campaign.py                  # ~2 min on 2 cores
    PYTHONPATH=src python bench/bench_campaign.py --help           # controller, duration, samples, chunk, workers

What runs: the shipped example campaign (``paper-mission-robustness``: the paper mission on sampled plants with
sensor noise, gusts and lag), one controller, the mission shortened to ``--duration`` seconds, ``--samples``
samples in chunks of ``--chunk`` vehicles. A *step* is one 1 ms control period of one vehicle (controller update,
mixer, RK4 step), so a sample is ``duration / 1 ms`` steps.

Each configuration writes a fresh output directory. The compiled program is warmed up first (one chunk, not
timed): worker threads share this process's compilation cache, so the timings are simulation, sampling, Dask and
Parquet, not compilation. ``--processes`` adds runs with worker processes, whose time includes starting the
processes and loading the program from the persistent compilation cache.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
import tomllib
import warnings
from importlib import resources
from pathlib import Path

import jax

from quadctl.campaign import campaign_from_dict, run_campaign
from quadctl.campaign.runner import run_chunk


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--controller", default="lee", help="registered controller (default: %(default)s)")
    ap.add_argument("--duration", type=float, default=10.0, help="seconds of mission per sample (default: 10)")
    ap.add_argument("--samples", type=int, default=96, help="samples per configuration (default: 96)")
    ap.add_argument("--chunk", type=int, default=16, help="vehicles per chunk (default: 16)")
    ap.add_argument("--workers", default="1,2", help="worker counts to time (default: 1,2)")
    ap.add_argument("--processes", action="store_true", help="also time worker processes")
    args = ap.parse_args()

    text = (resources.files("quadctl.campaign") / "examples" / "paper-mission-robustness.toml").read_text()
    data = tomllib.loads(text)
    data.update(controllers=[args.controller], duration=args.duration, samples=args.samples, chunk_size=args.chunk)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        c = campaign_from_dict(data)
    steps = c.scenario.timing.n_steps
    print(
        f"jax {jax.__version__}, devices {len(jax.devices())} × {jax.devices()[0].platform}; "
        f"{args.controller} on paper-mission, {args.duration:g} s ({steps} steps) per sample, "
        f"{args.samples} samples in chunks of {args.chunk}"
    )
    t0 = time.perf_counter()
    run_chunk(c, args.controller, c.chunk_indices(0))
    print(f"warm-up (compile + one chunk): {time.perf_counter() - t0:.1f} s\n")
    configs: list[tuple[str, dict]] = [("serial (no Dask)", {"scheduler": "serial"})]
    for w in (int(x) for x in args.workers.split(",")):
        configs.append((f"LocalCluster, {w} thread worker{'s' * (w > 1)}", {"workers": w}))
        if args.processes:
            configs.append((f"LocalCluster, {w} process worker{'s' * (w > 1)}", {"workers": w, "processes": True}))
    print("| configuration | wall [s] | samples/s | vehicle-steps/s |")
    print("|---|---|---|---|")
    for label, kw in configs:
        out = Path(tempfile.mkdtemp(prefix="bench-campaign-"))
        try:
            run = run_campaign(c, out, progress=False, **kw)
        finally:
            shutil.rmtree(out, ignore_errors=True)
        print(f"| {label} | {run.wall_s:.1f} | {run.samples_per_s:.2f} | {run.steps_per_s / 1e3:.0f} k |", flush=True)


if __name__ == "__main__":
    main()
