"""The ``campaign``, ``roa`` and ``tune`` sub-commands of ``quadctl`` (registered by :func:`register`).

Registering the parsers imports nothing heavy (``quadctl --help`` starts in a fraction of a second): each
``cmd_*`` function imports what it runs.

Exit codes follow :mod:`quadctl.cli`: 0 success, 1 work done but something did not hold (a re-run that differs
from its campaign row, chunks of a campaign that failed on Dask: the rest is saved, ``--resume`` continues), 2 invalid
input (raised as :class:`~quadctl.errors.ConfigError`).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any, TextIO

from quadctl.cli_checks import (
    load_cli_scenario,
    require_controller,
    require_count,
    require_duration,
    require_out_dir,
    require_out_file,
    require_positive,
    require_seed,
    with_cli_options,
)
from quadctl.cli_gains import add_gains_argument, read_gains_arguments
from quadctl.errors import ConfigError, read_user_text, require

__all__ = ["TuneBar", "cmd_campaign", "cmd_roa", "cmd_tune", "register"]

EXIT_OK = 0
EXIT_MISMATCH = 1

#: Controllers of the ROA sweep when none is named.
ROA_CONTROLLERS = ("adsc", "lee", "pid", "pid-euler", "indi", "l1-lee")


def _scheduler(value: str) -> str | None:
    """``local`` (embedded LocalCluster) → None; ``serial`` and addresses are passed on."""
    return None if value == "local" else value


def register(subparsers: Any) -> None:
    """Add ``campaign``, ``roa`` and ``tune`` to the ``quadctl`` sub-command parsers."""
    p = subparsers.add_parser(
        "campaign",
        help="run a Monte Carlo robustness campaign (Dask, Parquet, resumable)",
        description="Fly every sample of a campaign file (a scenario, distributions over what is uncertain and a "
        "list of controllers; see docs/campaigns.md) in chunks of vehicles on Dask, write one Parquet file per "
        "chunk into DIR/samples, then the summary (success rates with Wilson intervals, metric quantiles, the "
        "worst samples with the command that re-runs each) and plots into DIR. Interrupted campaigns continue "
        "with --resume.",
    )
    p.add_argument("spec", metavar="SPEC.toml", type=Path, help="the campaign file")
    p.add_argument("--out", "-o", type=Path, metavar="DIR", help="output directory (default: campaign-NAME)")
    p.add_argument(
        "--scheduler",
        default="local",
        metavar="ADDR",
        help="'local' (an embedded LocalCluster, the default), 'serial' (no Dask) or the address of a "
        "running Dask scheduler, e.g. tcp://host:8786",
    )
    p.add_argument("--workers", type=int, metavar="N", help="workers of the local cluster (default: all cores)")
    p.add_argument("--processes", action="store_true", help="local cluster with worker processes (default: threads)")
    p.add_argument("--resume", action="store_true", help="continue the campaign in --out, skipping finished chunks")
    p.add_argument(
        "--rerun",
        metavar="LABEL:SAMPLE",
        help="re-run one sample alone, print its row and compare it with the campaign's (in --out)",
    )
    p.add_argument("--no-plots", action="store_true", help="do not draw the summary plots")
    p.add_argument("--no-progress", action="store_true", help="never show the progress bar")
    p.set_defaults(func=cmd_campaign)

    p = subparsers.add_parser(
        "roa",
        help="map the region of attraction of the attitude loop (angle × axis × rate)",
        description="From initial attitude errors 0–180° about many axes and initial rates about the same axis, "
        "fly the attitude-only plant of an attitude scenario with each controller and map the converged fraction "
        "and the time to converge. Writes roa.csv, roa.json, roa.md and roa.png into DIR.",
    )
    p.add_argument(
        "--controller",
        "-c",
        action="append",
        metavar="NAME",
        help=f"a registered controller (repeat; default: {', '.join(ROA_CONTROLLERS)})",
    )
    p.add_argument(
        "--scenario",
        default="paper-table4",
        metavar="S",
        help="an attitude scenario whose plant is used (default: %(default)s)",
    )
    p.add_argument(
        "--angles",
        default="0:180:15",
        metavar="A:B:STEP|LIST",
        help="initial error angles [deg] (default: %(default)s)",
    )
    p.add_argument("--rates", default="0,2,5,10", metavar="LIST", help="initial rates [rad/s] (default: %(default)s)")
    p.add_argument(
        "--random-axes",
        type=int,
        default=5,
        metavar="N",
        help="random axes added to the 7 fixed ones (default: %(default)s)",
    )
    p.add_argument("--duration", type=float, default=10.0, metavar="S", help="seconds per run (default: %(default)s)")
    p.add_argument(
        "--threshold",
        type=float,
        default=2.0,
        metavar="DEG",
        help="converged: error below this over the last second (default: %(default)s)",
    )
    add_gains_argument(p, "flies its controller (one of --controller) with these gains", repeat=True)
    p.add_argument("--out", "-o", type=Path, default=Path("roa"), metavar="DIR", help="output directory")
    p.add_argument("--no-progress", action="store_true", help="never show the progress bar")
    p.set_defaults(func=cmd_roa)

    p = subparsers.add_parser(
        "tune",
        help="tune a controller's gains over sampled uncertain plants (Optuna or gradients)",
        description="Minimise a tracking cost (IAE of position and attitude, control effort, penalties for "
        "saturation and failed runs; see quadctl.tune) averaged over K sampled uncertain plants, with Optuna "
        "(TPE or CMA-ES; trials in parallel on Dask; study in SQLite, resumable) or with gradients through the "
        "simulator (Adam on log-gains). --method compare runs both on the same budget of simulated steps and "
        "scores them on held-out plants. Writes a gains TOML file.",
    )
    p.add_argument("--controller", "-c", required=True, metavar="NAME", help="a registered controller")
    p.add_argument("--scenario", "-s", required=True, metavar="S", help="a shipped scenario or a .toml path")
    p.add_argument(
        "--budget",
        type=int,
        required=True,
        metavar="N",
        help="Optuna trials or gradient steps; each simulates K plants × the scenario's control periods",
    )
    p.add_argument("--method", choices=("optuna", "grad", "compare"), default="optuna")
    p.add_argument("--sampler", choices=("tpe", "cmaes"), default="tpe", help="Optuna sampler (default: tpe)")
    p.add_argument("--plants", type=int, default=8, metavar="K", help="sampled plants (default: %(default)s)")
    p.add_argument(
        "--trial-batch",
        type=int,
        default=1,
        metavar="B",
        help="Optuna trials flown together as one batch of B × K vehicles (faster on long scenarios; default: "
        "%(default)s, one at a time)",
    )
    p.add_argument(
        "--validate",
        type=int,
        default=0,
        metavar="K",
        help="score the result on K held-out plants (compare: default K = --plants)",
    )
    p.add_argument("--seed", type=int, default=0, metavar="N", help="plant sampling and sampler seed")
    p.add_argument("--duration", type=float, metavar="S", help="shorten the scenario to S seconds")
    p.add_argument(
        "--uncertainty-from",
        type=Path,
        metavar="SPEC.toml",
        help="take the [uncertainty] distributions from a campaign file (default: quadctl.tune's)",
    )
    add_gains_argument(p, "the search starts from (and is centred on) these gains of --controller")
    p.add_argument(
        "--range",
        type=float,
        default=4.0,
        metavar="R",
        help="search each gain within [default/R, default·R] (default: %(default)s)",
    )
    p.add_argument("--lr", type=float, default=0.05, metavar="LR", help="Adam learning rate on log-gains")
    p.add_argument(
        "--grad-mode",
        choices=("forward", "reverse"),
        default="forward",
        help="automatic differentiation mode of --method grad (default: forward)",
    )
    p.add_argument("--storage", type=Path, metavar="DB", help="Optuna SQLite file (default: OUT.db)")
    p.add_argument(
        "--scheduler",
        default="local",
        metavar="ADDR",
        help="Optuna trials: 'local' (LocalCluster), 'serial' or a Dask scheduler address",
    )
    p.add_argument("--workers", type=int, metavar="N", help="workers of the local cluster (default: all cores)")
    p.add_argument("--out", "-o", type=Path, metavar="FILE", help="gains file to write (default: tuned-NAME.toml)")
    p.add_argument("--no-progress", action="store_true", help="never show the progress bar")
    p.set_defaults(func=cmd_tune)


# ------------------------------------------------------------------------------------------------------------
# campaign
# ------------------------------------------------------------------------------------------------------------


def _show(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def cmd_campaign(args: argparse.Namespace, out: TextIO) -> int:
    """``quadctl campaign``: run/resume, then summarise; or ``--rerun`` one sample."""
    from quadctl.campaign import (
        CampaignIncompleteError,
        compare_rows,
        load_campaign,
        read_results,
        rerun_sample,
        run_campaign,
        summarize,
        write_summary,
    )

    require_count(args.workers, "--workers")
    campaign = load_campaign(args.spec)
    dest = args.out if args.out is not None else Path(f"campaign-{campaign.name}")
    if args.rerun is None:  # --rerun only reads --out
        require_out_dir(dest, "--out")
    if args.rerun is not None:
        label, _, idx = args.rerun.rpartition(":")
        if not label or not idx.isdigit():
            raise ConfigError("--rerun", args.rerun, "must be LABEL:SAMPLE, e.g. adsc:17")
        campaign.entry(label)
        row = rerun_sample(campaign, label, int(idx))
        print(f"campaign {campaign.name}, controller {label}, sample {idx} (re-run alone)", file=out)
        for k, v in row.items():
            print(f"  {k} = {_show(v)}", file=out)
        stored = _stored_row(dest, label, int(idx))
        if stored is None:
            print(f"no campaign row in {dest} to compare with", file=out)
            return EXIT_OK
        diff = compare_rows(row, stored)
        if diff:
            from quadctl.campaign.runner import recorded_source_hash, source_hash

            print(f"differs from the campaign row in {dest}: {', '.join(diff)}", file=out)
            if recorded_source_hash(dest) != source_hash():
                print(
                    "note: the quadctl sources changed since this campaign ran (campaign.json source_sha256)", file=out
                )
            return EXIT_MISMATCH
        print(f"matches the campaign row in {dest} bit for bit", file=out)
        return EXIT_OK
    scheduler = _scheduler(args.scheduler)
    try:
        run = run_campaign(
            campaign,
            dest,
            scheduler=scheduler,
            workers=args.workers,
            processes=args.processes,
            resume=args.resume,
            progress=not args.no_progress,
        )
    except CampaignIncompleteError as exc:  # the finished chunks are saved; --resume flies the rest
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_MISMATCH
    print(
        f"{run.samples_run} samples flown now ({run.chunks_written} chunks, {run.chunks_skipped} already done) in "
        f"{run.wall_s:.1f} s: {run.samples_per_s:.2f} samples/s, {run.steps_per_s / 1e3:.0f} k vehicle-steps/s",
        file=out,
    )
    table = read_results(dest)
    summary = summarize(table, campaign.name, spec_path=args.spec, out=dest)
    paths = write_summary(summary, dest, table, plots=not args.no_plots)
    print(summary.text(), file=out)
    print(f"\nwrote {len(paths)} summary files and {table.num_rows} rows to {dest}", file=out)
    return EXIT_OK


def _stored_row(dest: Path, label: str, index: int) -> dict[str, Any] | None:
    from quadctl.campaign.runner import read_results

    try:
        table = read_results(dest)
    except ConfigError:
        return None
    import numpy as np

    ctrl = np.asarray(table.column("controller").to_pylist())
    smp = table.column("sample").to_numpy()
    hit = np.nonzero((ctrl == label) & (smp == index))[0]
    if hit.size == 0:
        return None
    return {k: table.column(k)[int(hit[0])].as_py() for k in table.column_names}


# ------------------------------------------------------------------------------------------------------------
# roa
# ------------------------------------------------------------------------------------------------------------


def _floats(text: str, name: str) -> list[float]:
    try:
        if ":" in text:
            a, b, step = (float(x) for x in text.split(":"))
            if step <= 0:
                raise ValueError
            n = math.floor((b - a) / step + 1e-9) + 1
            return [a + i * step for i in range(n)]
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ConfigError(name, text, "must be A:B:STEP (STEP > 0) or a comma-separated list of numbers") from None


def cmd_roa(args: argparse.Namespace, out: TextIO) -> int:
    """``quadctl roa``: the sweep, its table on stdout and the files in ``--out``."""
    from quadctl.controllers.registry import CONTROLLERS
    from quadctl.roa import HOLD_S, roa_axes, run_roa

    names = args.controller or [c for c in ROA_CONTROLLERS if c in CONTROLLERS]
    for n in names:
        require_controller(n)
    require_count(args.random_axes, "--random-axes", low=0)
    require_duration(args.duration)
    require(args.duration >= HOLD_S, "--duration", args.duration, f"must be ≥ {HOLD_S:g} s (the convergence hold)")
    require_positive(args.threshold, "--threshold", " deg")
    rates = _floats(args.rates, "--rates")
    if not all(math.isfinite(r) and r >= 0 for r in rates):
        raise ConfigError("--rates", args.rates, "must be finite rates ≥ 0 rad/s")
    load_cli_scenario(args.scenario)  # an unknown name under --scenario (run_roa checks its kind)
    require_out_dir(args.out, "--out")
    files = read_gains_arguments(args.gains, names)
    result = run_roa(
        names,
        scenario=args.scenario,
        angles_deg=_floats(args.angles, "--angles"),
        rates=rates,
        axes=roa_axes(args.random_axes),
        duration=args.duration,
        threshold_deg=args.threshold,
        overrides={c: dict(g.gains) for c, g in files.items()},
        progress=not args.no_progress,
    )
    paths = result.save(args.out)
    print(result.text(), file=out)
    print(f"\nwrote {', '.join(str(p) for p in paths)}", file=out)
    return EXIT_OK


# ------------------------------------------------------------------------------------------------------------
# tune
# ------------------------------------------------------------------------------------------------------------


class TuneBar:
    """A tqdm bar on stderr over the trials (or gradient steps) of one tuning run: done/total, the best cost so
    far, trials/s and the time left. Use as the ``progress`` callback of :func:`quadctl.tune.tune`; the bar
    appears with the first finished trial, so an error raised before any work prints alone."""

    def __init__(self, total: int, desc: str, enabled: bool = True, file: TextIO | None = None) -> None:
        self._args = dict(total=total, desc=desc, disable=not enabled, file=file)
        self._bar: Any = None

    def __call__(self, done: int, best: float) -> None:
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(
                unit="trial",
                bar_format="{desc}: {n}/{total} trials |{bar}| [{elapsed}<{remaining}, {rate_fmt}{postfix}]",
                **self._args,
            )
        self._bar.set_postfix_str(f"best cost {best:.5g}", refresh=False)
        self._bar.update(done - self._bar.n)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def cmd_tune(args: argparse.Namespace, out: TextIO) -> int:
    """``quadctl tune``: one method, or both on the same budget (``--method compare``)."""
    import json
    import tomllib
    from dataclasses import replace

    import numpy as np

    from quadctl.controllers.gains_file import read_gains, write_gains
    from quadctl.tune import TuneProblem, tune

    require_controller(args.controller)
    for flag, value, low in (
        ("--budget", args.budget, 1),
        ("--plants", args.plants, 1),
        ("--workers", args.workers, 1),
    ):
        require_count(value, flag, low)
    require_count(args.trial_batch, "--trial-batch")
    require_count(args.validate, "--validate", low=0)
    require_seed(args.seed)
    with_cli_options(load_cli_scenario(args.scenario), args.duration, None)  # --scenario, --duration vs its faults
    require_positive(args.range, "--range", low=1.0)
    require_positive(args.lr, "--lr")
    uncertainty = None
    if args.uncertainty_from is not None:
        text = read_user_text(args.uncertainty_from, "--uncertainty-from")
        try:
            uncertainty = tomllib.loads(text).get("uncertainty", {})
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError("--uncertainty-from", str(args.uncertainty_from), f"invalid TOML: {exc}") from None
    # the starting gains: a file for another controller is refused before any plant is sampled
    files = read_gains_arguments(args.gains, [args.controller])
    overrides = dict(files[args.controller].gains) if files else None
    dest = args.out if args.out is not None else Path(f"tuned-{args.controller}.toml")
    require_out_file(dest, "--out")
    if args.storage is not None:
        require_out_file(args.storage, "--storage")
    common: dict[str, Any] = dict(
        plants=args.plants,
        seed=args.seed,
        duration=args.duration,
        uncertainty=uncertainty,
        range_factor=args.range,
        overrides=overrides,
        scheduler=_scheduler(args.scheduler),
        workers=args.workers,
        learning_rate=args.lr,
        grad_mode=args.grad_mode,
        sampler=args.sampler,
        trial_batch=args.trial_batch,
    )
    methods = ("optuna", "grad") if args.method == "compare" else (args.method,)
    results = {}
    for m in methods:
        target = dest if len(methods) == 1 else dest.with_name(f"{dest.stem}-{m}{dest.suffix}")
        storage = args.storage if args.storage is not None else target.with_suffix(".db")
        bar = TuneBar(args.budget, f"tune {args.controller} ({m})", enabled=not args.no_progress)
        try:
            results[m] = tune(
                args.controller, args.scenario, args.budget, m, target, storage=storage, progress=bar, **common
            )
        finally:
            bar.close()
    n_val = args.validate or (args.plants if args.method == "compare" else 0)
    scores: dict[str, float] = {}
    if n_val:
        base = TuneProblem.make(
            args.controller,
            args.scenario,
            plants=n_val,
            seed=args.seed,
            duration=args.duration,
            uncertainty=uncertainty,
            range_factor=args.range,
            overrides=overrides,
            first_sample=args.plants,
        )
        scores["default"] = base.cost(np.zeros(len(base.space)))
        for m, r in results.items():
            scores[m] = base.cost(r.best_theta)
    print(
        f"tuning {args.controller} on {args.scenario}: budget {args.budget}, {args.plants} plants, "
        f"{next(iter(results.values())).extra['steps_per_evaluation']} vehicle-steps per evaluation",
        file=out,
    )
    print("| method | default cost | best cost | improvement | evaluations | wall [s] | held-out cost |", file=out)
    print("|---|---|---|---|---|---|---|", file=out)
    for m, r in results.items():
        held = f"{scores[m]:.5g}" if m in scores else "—"
        print(
            f"| {r.method} | {r.default_cost:.5g} | {r.best_cost:.5g} | {100 * r.improvement():.1f} % | "
            f"{r.evaluations} | {r.wall_s:.1f} | {held} |",
            file=out,
        )
    if "default" in scores:
        print(f"held-out cost of the default gains ({n_val} plants): {scores['default']:.5g}", file=out)
    if len(methods) > 1:
        best = min(results, key=lambda m: scores.get(m, results[m].best_cost))
        chosen = results[best]
        assert chosen.path is not None
        gf = read_gains(chosen.path, args.controller)
        meta = {**gf.meta, "chosen_by": "held-out cost", "compared": ", ".join(results)}
        write_gains(dest, args.controller, gf.gains, meta)
        report = {
            m: {
                "method": r.method,
                "best_cost": r.best_cost,
                "default_cost": r.default_cost,
                "held_out_cost": scores.get(m),
                "evaluations": r.evaluations,
                "wall_s": r.wall_s,
                "history": r.history,
                "gains_file": str(r.path),
            }
            for m, r in results.items()
        }
        report["default"] = {"held_out_cost": scores.get("default")}
        dest.with_suffix(".compare.json").write_text(json.dumps(report, indent=1), encoding="utf-8")
        results = {"chosen": replace(chosen, path=dest)}
        print(f"chosen: {chosen.method} (lower held-out cost)", file=out)
    print(f"wrote {next(iter(results.values())).path}", file=out)
    return EXIT_OK
