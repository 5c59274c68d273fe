"""quadctl: quadrotor tracking control on SE(3).

The paper's adaptive dynamic surface controller (ADSC), fair baselines, a JAX 6-DOF simulator with uncertainty,
gusts and sensor noise, and the paper's experiments reproduced from one command.
"""

from quadctl._jax import configure as _configure

_configure()

__version__ = "0.1.0"
