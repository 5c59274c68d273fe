"""The fault matrix: every fault of :func:`fault_cases` flown with each controller on a short mission segment, and
the outcome classified (:func:`classify`).

The faults are the models of :mod:`quadctl.faults` (rotors, sensors, payload) and the disturbances of
:mod:`quadctl.disturbances` (step wind, gusts, impacts). ``python -m quadctl.experiments.fault_matrix --out
docs/fault-matrix.md`` regenerates the table; ``tests/reliability/test_fault_matrix.py`` asserts every cell.
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from functools import partial
from typing import Any

import jax.numpy as jnp
import numpy as np

from quadctl import batch, model, sim
from quadctl._jax import host_array
from quadctl.controllers.registry import make_controller
from quadctl.disturbances import Gusts, Impacts, StepWind
from quadctl.errors import NonPhysicalInertiaWarning, catching_warnings
from quadctl.experiments.common import side_by_side
from quadctl.faults import Faults, PayloadChange, RotorFaults, SensorFaults
from quadctl.io import write_atomic
from quadctl.model import QuadrotorParams, State
from quadctl.sim import ExitStatus
from quadctl.trajectory import Mission

__all__ = [
    "OUTCOMES",
    "FaultCase",
    "MatrixEntry",
    "classify",
    "fault_cases",
    "fault_matrix",
    "main",
    "matrix_markdown",
]

#: Outcome classes of a faulty run, best first.
OUTCOMES = ("recovered", "degraded", "out of bounds", "crashed")
#: Length of the mission segment [s]: hover, then the start of a figure-8 (from :data:`MATRIX_T_PATH`).
MATRIX_DURATION = 12.0
#: Start of the path [s].
MATRIX_T_PATH = 4.0
#: Onset of every time-triggered fault [s] (1 s into the path).
MATRIX_T_FAULT = 5.0
#: Window at the end of the run [s] over which recovery is judged.
MATRIX_FINAL_WINDOW = 3.0
#: A run has recovered if its max position error over the final window is at most this many times the
#: fault-free run's, or at most :data:`RECOVERY_MARGIN` [m] above it.
RECOVERY_FACTOR = 2.0
#: See :data:`RECOVERY_FACTOR` [m].
RECOVERY_MARGIN = 0.05
#: Largest final-window position error [m] of a completed run that counts as degraded (not out of bounds).
DEGRADED_BOUND = 1.0


@dataclass(frozen=True)
class FaultCase:
    """One row of the fault matrix: a name, what it does, and how it changes the fault-free plant."""

    name: str
    description: str
    build: Callable[[Any], Any]


def _with_faults(**groups: Any) -> Callable[[Any], Any]:
    return lambda plant: replace(plant, faults=Faults.make(**groups))


def _payload(plant: Any) -> Any:
    pc = PayloadChange.point_mass(plant.params, 0.3, (0.1, 0.0, -0.1), MATRIX_T_FAULT, r_cm=plant.dist.r_cm)
    return replace(plant, faults=Faults.make(payload=pc))


def _stuck_slow(plant: Any) -> Any:
    speed = 0.95 * float(model.hover_speed(plant.params))
    rotors = RotorFaults.make(stuck=(True, False, False, False), stuck_speed=speed, t_stuck=MATRIX_T_FAULT)
    return replace(plant, faults=Faults.make(rotors=rotors))


def _dist(**changes: Any) -> Callable[[Any], Any]:
    return lambda plant: replace(plant, dist=replace(plant.dist, **changes))


def _sensors(**kw: Any) -> Callable[[Any], Any]:
    def build(plant: Any) -> Any:
        return replace(plant, sensors=type(plant.sensors).make(**kw))

    return build


def fault_cases() -> tuple[FaultCase, ...]:
    """The rows of the fault matrix: each fault of issue 7, most beyond the nominal design envelope."""
    tf = MATRIX_T_FAULT
    one = (1.0, 0.0, 0.0, 0.0)
    return (
        FaultCase("none", "fault-free reference run", lambda plant: plant),
        FaultCase(
            "rotor 1 loss 30 %",
            f"rotor 1 loses 30 % of its thrust at {tf:g} s",
            _with_faults(rotors=RotorFaults.make(loss=np.multiply(one, 0.3), t_loss=tf)),
        ),
        FaultCase(
            "rotor 1 loss 100 %",
            f"rotor 1 fails completely at {tf:g} s",
            _with_faults(rotors=RotorFaults.make(loss=one, t_loss=tf)),
        ),
        FaultCase(
            "rotor 1 stuck",
            f"rotor 1 keeps the speed it has at {tf:g} s",
            _with_faults(rotors=RotorFaults.make(stuck=np.asarray(one, bool), t_stuck=tf)),
        ),
        FaultCase("rotor 1 stuck at 95 %", f"rotor 1 turns at 95 % of hover speed from {tf:g} s", _stuck_slow),
        FaultCase(
            "speed limit 70.5 rad/s",
            "every rotor limited to 70.5 rad/s from the start (nominal 110, hover 70.04: thrust/weight 1.013)",
            _with_faults(rotors=RotorFaults.make(omega_max=70.5)),
        ),
        FaultCase(
            "speed limit 69.5 rad/s",
            f"every rotor limited to 69.5 rad/s from {tf:g} s (below hover: thrust/weight 0.985)",
            _with_faults(rotors=RotorFaults.make(omega_max=69.5, t_limit=tf)),
        ),
        FaultCase(
            "sensor noise",
            "from the start: σ_p = 2 cm, σ_v = 5 cm/s, σ_R = 0.5°, σ_gyro = 0.02 rad/s",
            _sensors(sigma_p=0.02, sigma_v=0.05, sigma_R=math.radians(0.5), sigma_gyro=0.02),
        ),
        FaultCase(
            "sensor bias",
            "from the start: bias 20 cm in x, 2 cm/s in y, 1° about x, gyro 0.01 rad/s about z",
            _sensors(
                bias_p=(0.2, 0.0, 0.0),
                bias_v=(0.0, 0.02, 0.0),
                bias_R=(math.radians(1.0), 0.0, 0.0),
                gyro_bias=(0.0, 0.0, 0.01),
            ),
        ),
        FaultCase(
            "dropout 0.5 s",
            f"every channel holds its last value over [{tf:g}, {tf + 0.5:g}) s",
            _with_faults(sensors=SensorFaults.make(dropouts=[(tf, 0.5)])),
        ),
        FaultCase(
            "position stuck",
            f"position and velocity frozen from {tf:g} s (lost position fix)",
            _with_faults(sensors=SensorFaults.make(stuck_t0=tf, stuck_channels=("p", "v"))),
        ),
        FaultCase(
            "gyro stuck",
            f"body-rate measurement frozen from {tf:g} s",
            _with_faults(sensors=SensorFaults.make(stuck_t0=tf, stuck_channels=("omega",))),
        ),
        FaultCase(
            "delay 20 ms",
            "every channel delayed by 20 control periods",
            _with_faults(sensors=SensorFaults.make(delay=20)),
        ),
        FaultCase(
            "rate 50 Hz",
            "a new measurement every 20 control periods, held in between",
            _with_faults(sensors=SensorFaults.make(rate_divider=20)),
        ),
        FaultCase(
            "step wind 5 m/s",
            f"5 m/s wind along x from {tf:g} s",
            _dist(step_wind=StepWind.make([(tf, (5.0, 0.0, 0.0))])),
        ),
        FaultCase(
            "gust 12 m/s",
            f"1-cosine gust of 12 m/s along y over [{tf:g}, {tf + 2:g}] s (design: 5 m/s)",
            _dist(gusts=Gusts(t0=jnp.array([tf]), T=jnp.array([2.0]), V_m=jnp.array([[0.0, 12.0, 0.0]]))),
        ),
        FaultCase(
            "impact",
            f"0.1 s pulses of 0.3 N m about x and 10 N along x at {tf:g} s",
            _dist(
                impacts=Impacts(
                    t0=jnp.array([tf]),
                    T=jnp.array([0.1]),
                    torque=jnp.array([[0.3, 0.0, 0.0]]),
                    force=jnp.array([[10.0, 0.0, 0.0]]),
                )
            ),
        ),
        FaultCase("payload +0.3 kg", f"a 0.3 kg point mass hooks on at (0.1, 0, −0.1) m at {tf:g} s", _payload),
    )


@dataclass(frozen=True)
class MatrixEntry:
    """One cell of the fault matrix: the outcome, the exit status (``ExitStatus`` name) and its time [s] (NaN if
    none), the max position error after the fault and over the final window [m], and the max attitude error
    to the commanded attitude after the fault [deg]."""

    fault: str
    controller: str
    outcome: str
    status: str
    t_event: float
    max_err: float
    final_err: float
    max_att_deg: float


def classify(status: int, final_err: float, base_final: float) -> str:
    """Outcome of one run (see :data:`OUTCOMES`) from its exit status and its max position error over the final
    window [m], against the fault-free run's ``base_final`` [m].

    crashed: the run ended with an exit status (crash, divergence, NaN, left SO(3)), data kept up to then;
    recovered: completed, and the final-window error is within :data:`RECOVERY_FACTOR` × or
    :data:`RECOVERY_MARGIN` m of the fault-free run's (whatever the transient); degraded: completed, not
    recovered, final-window error ≤ :data:`DEGRADED_BOUND` m; out of bounds: completed, but further off (a
    fly-away the simulator's limits have not caught yet).
    """
    if status != ExitStatus.COMPLETED:
        return "crashed"
    if final_err <= max(RECOVERY_FACTOR * base_final, base_final + RECOVERY_MARGIN):
        return "recovered"
    return "degraded" if final_err <= DEGRADED_BOUND else "out of bounds"


def _matrix_setup() -> tuple[QuadrotorParams, Any, Any, Any, State]:
    """(nominal paper vehicle, its plant with drag, the mission segment, the timing, the start state)."""
    with catching_warnings():
        warnings.filterwarnings("ignore", category=NonPhysicalInertiaWarning)
        params = QuadrotorParams.paper()
    plant = sim.Plant.ideal(params)
    plant = replace(plant, dist=replace(plant.dist, C_DA=jnp.array([0.08, 0.08, 0.12])))
    f = host_array
    traj = Mission(
        altitude=f(5.0),
        t_takeoff=f(-10.0),
        v_takeoff=f(1.0),
        t_path=f(MATRIX_T_PATH),
        t_path_end=f(MATRIX_T_PATH + 16.0),
        loops=f(1.0),
        A_x=f(3.0),
        A_y=f(1.5),
        t_landing=f(1e3),
        v_landing=f(0.5),
        blend=f(0.5),
        path_blend=f(3.0),
        psi=f(0.0),
        duration=MATRIX_DURATION,
    )
    timing = sim.Timing.make(MATRIX_DURATION)
    x0 = State.hover(params, position=jnp.array([0.0, 0.0, 5.0]))
    return params, plant, traj, timing, x0


def fault_matrix(controllers: Sequence[str] = ("adsc", "lee", "pid"), seed: int = 0) -> list[MatrixEntry]:
    """Fly every fault of :func:`fault_cases` with every controller on the mission segment and classify it.

    One batch per controller (:func:`quadctl.batch.run_batch`, one compilation each, compiled in parallel threads):
    hover at 5 m, faults at
    :data:`MATRIX_T_FAULT`, a figure-8 from :data:`MATRIX_T_PATH`, :data:`MATRIX_DURATION` s in all, on the
    nominal paper vehicle with drag (so that wind acts). Returns the cells row by row.
    """
    params, plant0, traj, timing, x0 = _matrix_setup()
    cases = fault_cases()
    plants = batch.align([c.build(plant0) for c in cases])
    phases = ((MATRIX_T_FAULT, MATRIX_DURATION), (MATRIX_DURATION - MATRIX_FINAL_WINDOW, MATRIX_DURATION))
    n = len(cases)
    stacked, x0s = batch.stack(plants), batch.broadcast(x0, n)

    def run(name: str) -> Any:
        ctrl = make_controller(name, params)
        return batch.run_batch(batch.broadcast(ctrl, n), stacked, traj, x0s, np.full(n, seed), timing, phases)

    # one compilation per controller dominates the cost: compile them side by side (XLA releases the GIL)
    results = side_by_side([partial(run, name) for name in controllers], workers=len(controllers))
    out: list[MatrixEntry] = []
    for name, res in zip(controllers, results, strict=True):
        max_p = res.metrics["max_p"][:, :, 3]
        base_final = float(max_p[0, 1])
        for i, case in enumerate(cases):
            status = int(res.status[i])
            out.append(
                MatrixEntry(
                    fault=case.name,
                    controller=name,
                    outcome=classify(status, float(max_p[i, 1]), base_final),
                    status=ExitStatus(status).name,
                    t_event=float(res.t_event[i]),
                    max_err=float(max_p[i, 0]),
                    final_err=float(max_p[i, 1]),
                    max_att_deg=float(res.metrics["max_att_deg"][i, 0]),
                )
            )
    return out


def matrix_markdown(entries: Sequence[MatrixEntry]) -> str:
    """The fault matrix as a Markdown document (the content of ``docs/fault-matrix.md``)."""
    controllers = list(dict.fromkeys(e.controller for e in entries))
    faults = list(dict.fromkeys(e.fault for e in entries))
    cell = {(e.fault, e.controller): e for e in entries}
    desc = {c.name: c.description for c in fault_cases()}

    def fmt(e: MatrixEntry) -> str:
        if e.outcome == "crashed":
            return f"**crashed** (exit status {e.status} at {e.t_event:.2f} s)"
        return f"{e.outcome} ({e.max_err:.2f} / {e.final_err:.2f} m)"

    lines = [
        "# Fault matrix",
        "",
        "<!-- generated by `python -m quadctl.experiments.fault_matrix --out docs/fault-matrix.md`; do not edit -->",
        "",
        f"Each fault flown with each controller on a {MATRIX_DURATION:g} s mission segment: hover at 5 m, faults at "
        f"t = {MATRIX_T_FAULT:g} s, a figure-8 (A_x = 3 m, A_y = 1.5 m, one loop in 16 s) from "
        f"t = {MATRIX_T_PATH:g} s, on the nominal paper vehicle (Table 2) with drag C_DA = (0.08, 0.08, 0.12) m²; "
        "1 kHz physics and control, default gains. Cells: outcome (max position error after the fault / over the "
        f"last {MATRIX_FINAL_WINDOW:g} s). Asserted by `tests/reliability/test_fault_matrix.py`.",
        "",
        "Outcomes (`quadctl.experiments.fault_matrix.classify`): **recovered**: the final-window error is within "
        f"{RECOVERY_FACTOR:g}× or {RECOVERY_MARGIN * 100:g} cm of the fault-free run's, whatever the transient; "
        f"**degraded**: not recovered, final-window error ≤ {DEGRADED_BOUND:g} m; **out of bounds**: completed "
        "but further off (a fly-away the simulator's limits have not stopped yet); **crashed**: the simulator ended "
        "the run with an exit status (time given), data kept up to then.",
        "",
        "| fault | " + " | ".join(controllers) + " |",
        "|---|" + "---|" * len(controllers),
    ]
    for f in faults:
        lines.append(f"| {f} | " + " | ".join(fmt(cell[f, c]) for c in controllers) + " |")
    lines += ["", "## Faults", ""]
    lines += [f"* **{f}**: {desc.get(f, '')}" for f in faults]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m quadctl.experiments.fault_matrix [--out PATH]``: compute the fault matrix, print or write it."""
    ap = argparse.ArgumentParser(prog="python -m quadctl.experiments.fault_matrix", description=main.__doc__)
    ap.add_argument("--out", help="write the Markdown table here (atomically) instead of printing it")
    ap.add_argument("--controllers", default="adsc,lee,pid", help="comma-separated controller names")
    args = ap.parse_args(argv)
    text = matrix_markdown(fault_matrix(tuple(args.controllers.split(","))))
    if args.out is None:
        sys.stdout.write(text)
    else:
        write_atomic(args.out, text)
    return 0


if __name__ == "__main__":
    # run the copy the package imports, not this __main__ copy (its dataclasses would be distinct types)
    from quadctl.experiments.fault_matrix import main as _main

    raise SystemExit(_main())
