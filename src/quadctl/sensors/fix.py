"""Position/velocity fix: motion capture or a GNSS-like receiver (rate, latency, white noise, dropouts).

One fix sample (period k, when the fix's clock ticks and the sample is not lost)::

    p_fix = p(t_k − τ) + σ_p n_p,   v_fix = v(t_k − τ) + σ_v n_v,   lost with probability P_drop

τ (latency) is a whole number of control periods; the measurement carries its age τ so an estimator can fuse it
at the right time (``Measurements.fix_age``). A lost sample leaves the last fix held and ``fix_valid`` False.
"""

from __future__ import annotations

import math
from typing import Any

import jax.numpy as jnp
import jax.scipy.stats as jstats
import numpy as np
from jax import Array

from quadctl._jax import host_array, pytree_dataclass, static
from quadctl.errors import ConfigError, require
from quadctl.model import State
from quadctl.sensors.triad import new_sample

__all__ = ["FIX_PRESETS", "FixState", "PositionFix"]

#: Fix presets by scenario name: rate [Hz], latency [s], sigma_p [m], sigma_v [m/s], dropout probability.
#: "mocap": a marker-based motion-capture system (representative values: sub-millimetre noise at 100 Hz, 10 ms
#: latency; not one vendor's datasheet). "gnss": a u-blox NEO-M8-class receiver (data sheet UBX-15031086:
#: 2.5 m CEP horizontal → σ ≈ 2.1 m, velocity 0.05 m/s, 10 Hz) with PX4 EKF2's default GPS delay of 110 ms.
FIX_PRESETS: dict[str, dict[str, Any]] = {
    "mocap": {"rate": 100.0, "latency": 0.01, "sigma_p": 0.001, "sigma_v": 0.01, "dropout": 0.01},
    "gnss": {"rate": 10.0, "latency": 0.11, "sigma_p": (2.1, 2.1, 3.5), "sigma_v": 0.05, "dropout": 0.01},
}
#: Longest latency [control periods] a fix may have.
MAX_FIX_DELAY = 500


@pytree_dataclass
class FixState:
    hold: Array  # (6,) last fix (p [m], v [m/s])
    hist: Array  # (L, 6) true (p, v) of the last L control periods, newest first


@pytree_dataclass
class PositionFix:
    """A position and velocity fix in the world frame (see the module docstring)."""

    rate: Array  # () Hz
    delay: Array  # () int  latency [control periods]
    age: Array  # () s      latency reported with each fix (delay·Δt_c)
    sigma: Array  # (6,)    white noise of (p [m], v [m/s])
    dropout: Array  # ()    probability that a sample is lost
    buffer: int = static(0)  # history length − 1 (= delay)

    @staticmethod
    def make(
        control_dt: float,
        rate: float = 100.0,
        latency: float = 0.0,
        sigma_p: Any = 0.0,
        sigma_v: Any = 0.0,
        dropout: float = 0.0,
    ) -> PositionFix:
        """Validated fix for a loop of period ``control_dt`` [s]; σ may be one number or 3 (per axis)."""
        require(math.isfinite(rate) and rate > 0, "sensors.fix.rate", rate, "must be a finite rate > 0 Hz")
        d = round(latency / control_dt) if math.isfinite(latency) else -1
        require(
            0 <= d <= MAX_FIX_DELAY,
            "sensors.fix.latency",
            latency,
            f"must be in [0, {MAX_FIX_DELAY}] control periods of {control_dt:g} s",
        )
        require(0.0 <= dropout < 1.0, "sensors.fix.dropout", dropout, "must be a probability in [0, 1)")
        sig = []
        for name, s in (("sigma_p", sigma_p), ("sigma_v", sigma_v)):
            a = np.broadcast_to(np.asarray(s, dtype=float), (3,)) if np.ndim(s) in (0, 1) else None
            if a is None or a.shape != (3,) or not np.all(np.isfinite(a)) or np.any(a < 0):
                raise ConfigError(f"sensors.fix.{name}", s, "must be a number ≥ 0 or 3 of them")
            sig.append(a)
        f = host_array
        return PositionFix(
            rate=f(rate),
            delay=jnp.asarray(d, dtype=jnp.int32),
            age=f(d * control_dt),
            sigma=f(np.concatenate(sig)),
            dropout=f(dropout),
            buffer=d,
        )

    def init(self, x: State) -> FixState:
        pv = jnp.concatenate([x.p, x.v])
        return FixState(hold=pv, hist=jnp.broadcast_to(pv, (self.buffer + 1, 6)))

    def sample(self, st: FixState, x: State, k: Array, dt_c: float, n: Array) -> tuple[Array, Array, FixState]:
        """(held fix (6,), fix_valid, state); ``n`` (7,): six normal draws and one for the dropout."""
        hist = jnp.concatenate([jnp.concatenate([x.p, x.v])[None], st.hist[:-1]])
        lost = jstats.norm.cdf(n[6]) < self.dropout
        valid = new_sample(k, self.rate * dt_c) & ~lost
        y = hist[self.delay] + self.sigma * n[:6]
        hold = jnp.where(valid, y, st.hold)
        return hold, valid, FixState(hold=hold, hist=hist)
