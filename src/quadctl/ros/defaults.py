"""The rate and duration of the testbed graph: defaults and limits (JAX-free, so that ``quadctl ros testbed``'s
parser shows them without importing the simulator; :class:`quadctl.ros.setup.GraphSettings` builds on them)."""

from __future__ import annotations

__all__ = ["DEFAULT_DURATION", "DEFAULT_RATE", "DEFAULT_SCENARIO", "MAX_RATE"]

#: Controller (and IMU) rate of the graph [Hz]: the paper's "data interchange was running at 100 Hz".
DEFAULT_RATE = 100.0
#: Highest rate accepted [Hz] (the physics step is 1 ms: the control period must be a whole number of them).
MAX_RATE = 1000.0
#: Simulated time of ``quadctl ros testbed`` when none is given [s].
DEFAULT_DURATION = 10.0
#: The scenario the graph flies when none is given: the testbed experiment's own, two IMUs whose raw readings the
#: rig publishes and the MEKF in the controller node (``paper-testbed-noisy-truth``: one IMU attitude solution).
DEFAULT_SCENARIO = "paper-testbed"
