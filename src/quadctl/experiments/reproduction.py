"""What a reproduction is: the :class:`Reproduction` result, the figures each experiment's report section shows
(name, caption, plotting function) and the definition of the Table-4 metrics. Shared by the orchestration
(:mod:`.report`) and the HTML builders (:mod:`.report_html`), which both read it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from quadctl.controllers.gains_file import GainsFile
from quadctl.experiments import plots
from quadctl.experiments.estimated import EstimatedExperiment
from quadctl.experiments.mission import MissionExperiment
from quadctl.experiments.table4 import Table4Experiment
from quadctl.experiments.testbed_exp import TestbedExperiment
from quadctl.experiments.tuned import TunedMission, TunedTable4

__all__ = [
    "ESTIMATED_FIGURES",
    "IAE_DEFINITION",
    "MISSION_FIGURES",
    "TABLE4_FIGURES",
    "TESTBED_FIGURES",
    "FigureSpec",
    "Reproduction",
]

#: How the Table-4 metrics are defined (shown in the report).
IAE_DEFINITION = (
    "IAE_geo = ∫ angle(R_refᵀR) dt in deg·s over the whole run, where R_ref = Rz(ψ_c)Rx(φ_c) is the raw "
    "command (not a filtered R_d) and angle(·) = ‖log(·)‖ ∈ [0°, 180°] is the geodesic distance on SO(3); "
    "it is the time-weighted sum of the angle sampled at the 1 kHz control rate (SimResult.metrics()"
    "['total']['att_ref.iae']). IAE_eul = Σ_{roll,pitch,yaw} ∫ |wrap(Θ_ref,i − Θ_i)| dt in deg·s of the ZYX "
    "Euler angles, each difference wrapped to (−180°, 180°]. Steady error = mean geodesic error (deg) over "
    "the last 0.3 s before each command switch after the first (the first leaves rest). The paper does not "
    "state its IAE's units, axes, duration or sample rate: a 100 Hz sample sum would be 100× our deg·s value "
    "in degrees, or 1.745× it in radians."
)


@dataclass(frozen=True)
class Reproduction:
    """What :func:`reproduce` ran and wrote.

    Attributes
    ----------
    out : the output directory
    seed, quick, only : the options it ran with
    mission, table4, testbed : the experiments (None where not run)
    files : every file written, report.html last
    reading : the honest-reading paragraph
    summary : the summary's bullets: the equal-budget caveats first, then the reading's sentences
    wall_s : wall time [s]
    gains : the gains files laid over the experiments' entries, by controller (``--gains``; empty: registry gains)
    tuned : Table 4 with the equal-budget tuned gains beside the Table-4 gains (None where Table 4 did not run)
    tuned_mission : the mission with the mission-tuned gains beside the default gains (None where it did not run)
    estimated : the mission and Table 4 with the estimator in the loop and the testbed estimators, for the
        experiments that ran (:mod:`.estimated`)
    """

    out: Path
    seed: int
    quick: bool
    only: str | None
    mission: MissionExperiment | None
    table4: Table4Experiment | None
    testbed: TestbedExperiment | None
    files: list[Path] = field(default_factory=list)
    reading: str = ""
    wall_s: float = 0.0
    gains: dict[str, GainsFile] = field(default_factory=dict)
    tuned: TunedTable4 | None = None
    tuned_mission: TunedMission | None = None
    summary: tuple[str, ...] = ()
    estimated: EstimatedExperiment | None = None

    @property
    def completed(self) -> bool:
        """Whether every run reached its end."""
        exps = [
            e
            for e in (self.mission, self.table4, self.testbed, self.tuned, self.tuned_mission, self.estimated)
            if e is not None
        ]
        return all(e.completed for e in exps)

    @property
    def report(self) -> Path:
        return self.out / "report.html"


#: A figure of the report: file name, caption and the function that draws it from its experiment.
FigureSpec = tuple[str, str, Callable[[Any], bytes]]

MISSION_FIGURES: tuple[FigureSpec, ...] = (
    (
        "fig3_mission_path3d.png",
        "Fig. 3 — the mission's desired 3-D path (black dashed, drawn on top) and the path each controller flew, "
        "in two panels on the same x, y, z ranges [m]: ADSC with the bandwidth-matched baselines (left) and with the "
        "paper-style baselines (right).",
        plots.mission_path3d,
    ),
    (
        "fig4_mission_position.png",
        "Fig. 4 — x, y, z [m] against time [s]: the command (equal to the desired path, black dashed) and each "
        "controller's position; shaded bands and labels mark the mission's phases.",
        plots.mission_position,
    ),
    (
        "fig5_mission_euler.png",
        "Fig. 5 — roll, pitch, yaw [deg] (ZYX Euler angles) of each controller's attitude against time, with ADSC's "
        "commanded attitude R_c (black dashed).",
        plots.mission_euler,
    ),
    (
        "fig6_mission_position_error.png",
        "Fig. 6 — position tracking errors e_x, e_y, e_z and ‖e_p‖ [m] of each controller against time; the gust "
        "onsets are dotted vertical lines and the phases shaded.",
        plots.mission_pos_error,
    ),
    (
        "fig7_mission_attitude_error.png",
        "Fig. 7 — attitude tracking error against time on a log scale [deg]: the geodesic angle between each "
        "controller's attitude and its own command R_c.",
        plots.mission_att_error,
    ),
    (
        "mission_inputs.png",
        "Mission control inputs against time — collective thrust [N] with the most the rotors can give, the three "
        "body torques [N m] of every controller (under the nominal model), and ADSC's four rotor speed commands "
        "[rad/s] in rotor colours with the rotor limits (dash-dot); gust onsets dotted.",
        plots.mission_inputs,
    ),
    (
        "mission_adaptive.png",
        "ADSC's adaptive estimates over the mission — top: θ̂_v and the diagonal of θ̂_ω, each divided by its "
        "nominal value, against the true plant's (dashed); below, per axis: the RBF estimates D̂_v [m/s²] (left) and "
        "D̂_ω [rad/s²] (right) in red against the true disturbances of the model (12), (14) in black and against "
        "what the networks must carry with ADSC's own θ̂ (grey dashed), both from the recorded motion. Where θ̂ "
        "has not reached the true value, the networks carry the rest.",
        plots.mission_adaptive,
    ),
)
TABLE4_FIGURES: tuple[FigureSpec, ...] = (
    (
        "table4_response.png",
        "Table-4 pulse trains without disturbance over the whole run — rows: roll, pitch (never commanded: the "
        "coupling), yaw [deg] and the geodesic error to the raw command [deg] against time [s]; columns: the ±π/3 "
        "and ±2π/3 cases, and a zoom on the first ±2π/3 roll jump, where the Euler PIDs turn 240° the long way "
        "round (geodesic error up to 180°) while the geometric and quaternion controllers turn 120° through the "
        "inverted attitude.",
        plots.table4_response,
    ),
    (
        "table4_iae.png",
        "Our Table 4 as grouped bars: IAE_geo [deg s] of ADSC and the baselines in each of the four cases, the "
        "paper-style baselines (left) and the bandwidth-matched ones (right), each bar labelled with its value.",
        plots.table4_iae,
    ),
)
TESTBED_FIGURES: tuple[FigureSpec, ...] = (
    (
        "fig10_testbed_euler.png",
        "Fig. 10 — the 3-DOF testbed: roll, pitch, yaw [deg] read by the encoders for each controller against the "
        "command (black dashed), with the ±35° gimbal stops (dash-dot) and the stick impacts (dotted).",
        plots.testbed_euler,
    ),
    (
        "fig11_testbed_errors.png",
        "Fig. 11 — testbed tracking errors against time: command minus encoder angle per axis, wrapped [deg], and "
        "the geodesic error of the true attitude [deg]; impacts dotted.",
        plots.testbed_errors,
    ),
    (
        "fig12_testbed_inputs.png",
        "Fig. 12 — testbed control inputs against time: the three body torques [N m] of every controller (the "
        "paper-style baselines faded, underneath) and ADSC's four rotor speed commands [rad/s] in rotor colours "
        "with the rotor limits; impacts dotted.",
        plots.testbed_inputs,
    ),
)

ESTIMATED_FIGURES: tuple[FigureSpec, ...] = (
    (
        "testbed_estimators.png",
        "The testbed's estimation comparison for each attitude estimator: the error of the estimate ADSC flew on "
        "against the encoders, wrap(Θ̂_i − Θ_enc,i) [deg] per axis against time [s], each estimator's RMS in the "
        "corner.",
        plots.testbed_estimators,
    ),
)
