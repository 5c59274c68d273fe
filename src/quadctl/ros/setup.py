"""What every node of the testbed graph builds from the same settings: the scenario at the graph's rate and the
controller with the gains the testbed experiment flies (middleware-free; the nodes read the settings as ROS
parameters, :class:`GraphSettings` carries them)."""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass
from typing import Any

from quadctl.controllers.base import Controller
from quadctl.controllers.registry import CONTROLLERS, make_controller
from quadctl.errors import ConfigError, require
from quadctl.experiments.testbed_exp import default_entries
from quadctl.node import COMMAND_TIMEOUT, esc_for
from quadctl.ros.defaults import DEFAULT_DURATION, DEFAULT_RATE, DEFAULT_SCENARIO, MAX_RATE
from quadctl.scenarios import Scenario, compile_scenario, load_scenario
from quadctl.scenarios.schema import validate

__all__ = [
    "DEFAULT_DURATION",
    "DEFAULT_RATE",
    "MAX_RATE",
    "GraphSettings",
    "build_controller",
    "build_scenario",
    "esc_for",
]


@dataclass(frozen=True)
class GraphSettings:
    """The settings every node of one graph shares (ROS parameters ``/quadctl/...``)."""

    scenario: str = DEFAULT_SCENARIO  # shipped name or TOML path (an attitude scenario)
    controller: str = "adsc"  # a registered controller
    duration: float = DEFAULT_DURATION  # s simulated (lock-step) or wall-clock (real time)
    rate: float = DEFAULT_RATE  # Hz controller and IMU rate
    realtime: bool = False  # wall clock instead of lock-step /clock
    seed: int | None = None  # sensor-noise seed (None: the scenario's)
    record: bool = True  # a bag recorder is part of the graph (the nodes wait for its subscriptions)
    command_timeout: float = COMMAND_TIMEOUT  # s, the testbed cuts the motors when the command is older

    def check(self) -> GraphSettings:
        """Raise :class:`ConfigError` naming the CLI flag for a value out of range; returns self."""
        require(self.controller in CONTROLLERS, "--controller", self.controller, f"one of {', '.join(CONTROLLERS)}")
        require(math.isfinite(self.duration) and self.duration > 0, "--duration", self.duration, "must be > 0 s")
        ok_rate = math.isfinite(self.rate) and 0 < self.rate <= MAX_RATE
        require(ok_rate, "--rate", self.rate, f"must be in (0, {MAX_RATE:g}] Hz")
        n_ms = 1000.0 / self.rate
        require(abs(n_ms - round(n_ms)) < 1e-9 * n_ms, "--rate", self.rate, "period must be a whole number of ms")
        ok_timeout = math.isfinite(self.command_timeout) and self.command_timeout > 0
        require(ok_timeout, "command_timeout", self.command_timeout, "must be > 0 s")
        return self

    def as_params(self) -> dict[str, Any]:
        """The settings as ROS parameter values (None → omitted)."""
        return {k: v for k, v in asdict(self).items() if v is not None}

    @staticmethod
    def from_params(values: dict[str, Any]) -> GraphSettings:
        known = {k: values[k] for k in asdict(GraphSettings()) if k in values}
        return GraphSettings(**known).check()


def build_scenario(s: GraphSettings) -> Scenario:
    """The scenario with the graph's duration, seed and control period 1/rate (physics step as in the file)."""
    with warnings.catch_warnings():  # the scenario's own warnings (e.g. the paper's inertia) were shown at load
        warnings.simplefilter("ignore")
        sc = load_scenario(s.scenario)
        data = sc.spec.model_dump()
        data["duration"] = float(s.duration)
        data["sim"]["control_dt"] = 1.0 / float(s.rate)
        if s.seed is not None:
            data["sim"]["seed"] = int(s.seed)
        out = compile_scenario(validate(data, sc.name), sc.source)
    if out.kind != "attitude":
        raise ConfigError("scenario", s.scenario, 'the ROS testbed flies attitude scenarios (kind = "attitude")')
    if out.plant.faults.sensors_on:
        raise ConfigError("scenario", s.scenario, "has sensor faults: the ROS rig does not inject them")
    return out


def build_controller(s: GraphSettings, sc: Scenario) -> Controller:
    """The controller as the testbed experiment flies it (:func:`default_entries`: ADSC's testbed gains, the
    baselines matched to them); a controller the experiment does not fly gets its registry gains."""
    entries = {e.controller: e for e in default_entries(sc)}
    overrides = dict(entries[s.controller].overrides) if s.controller in entries else None
    return make_controller(s.controller, sc.nominal, overrides)
