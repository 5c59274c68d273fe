"""A gain's facts, declared once on its gains-class field: unit, allowed range and whether the tuner searches it.

Every field of a controller's or an estimator's gains dataclass is made with :func:`gain`, the way the scenario
schema carries the unit and bounds of each of its keys (:mod:`quadctl.scenarios.schema`)::

    @pytree_dataclass
    class LeeGains:
        k_x: Array = gain("1/s²", tunable=True)  # (3,) position gain
        tau_Omega_d: Array = gain("s", tunable=True)  # dirty-derivative time constant

The gains-file reader (:mod:`quadctl.controllers.gains_file`) checks a file's values against :func:`gain_facts`,
the tuner (:mod:`quadctl.tune`) searches the :func:`tunable` fields, and the estimators' validating constructors
(:func:`quadctl.estimation._common.make_gains`) check their gains against the same facts.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "ANY",
    "FRACTION",
    "NEGATIVE",
    "NONNEGATIVE",
    "POSITIVE",
    "GainFacts",
    "GainRange",
    "as_overrides",
    "gain",
    "gain_facts",
    "tunable",
]


@dataclass(frozen=True)
class GainRange:
    """The allowed values of one gain field: the interval from ``low`` to ``high`` (``low_open``/``high_open``: that
    end itself excluded; an infinite end is always excluded)."""

    low: float
    high: float
    low_open: bool
    high_open: bool = False

    def holds(self, values: Any) -> bool:
        """Whether every element of ``values`` lies in the range."""
        v = np.asarray(values, dtype=float)
        above = v > self.low if self.low_open else v >= self.low
        below = v < self.high if self.high_open else v <= self.high
        return bool(np.all(above & below & np.isfinite(v)))

    def __str__(self) -> str:
        lo = f"{'(' if self.low_open else '['}{'−∞' if math.isinf(self.low) else f'{self.low:g}'}"
        hi = "∞)" if math.isinf(self.high) else f"{self.high:g}{')' if self.high_open else ']'}"
        return f"{lo}, {hi}"


#: Gains that close a loop, time constants, norm bounds and normalisations: > 0.
POSITIVE = GainRange(0.0, math.inf, True)
#: Integral and derivative gains, learning rates, leakages, clamps (0 turns the term off): ≥ 0.
NONNEGATIVE = GainRange(0.0, math.inf, False)
#: Fractions: (0, 1].
FRACTION = GainRange(0.0, 1.0, True)
#: Poles of a stable first-order system (state predictors): < 0.
NEGATIVE = GainRange(-math.inf, 0.0, False, high_open=True)
#: Any finite value (e.g. RBF centres on a normalised input).
ANY = GainRange(-math.inf, math.inf, False)

_KEY = "gain"


@dataclass(frozen=True)
class GainFacts:
    """What is known about one gain field: its ``unit``, its ``allowed`` range, whether it is ``tunable`` and
    whether the range bounds the vector's Euclidean ``norm`` instead of each entry (a reference vector such as a
    magnetic field, whose direction is free)."""

    unit: str
    allowed: GainRange
    tunable: bool
    norm: bool = False

    def holds(self, values: Any) -> bool:
        """Whether ``values`` are allowed: every entry in the range, or (``norm``) the vector's norm."""
        v = np.asarray(values, dtype=float)
        return self.allowed.holds(np.linalg.norm(v) if self.norm else v)


def gain(unit: str, allowed: GainRange = POSITIVE, *, tunable: bool = False, norm: bool = False) -> Any:
    """A gains-class field (a pytree leaf) carrying its unit, allowed range and tunable flag as metadata.

    ``unit``: as in the field's comment (``"1/s"``, ``"N m/rad"``, ``"-"``); ``allowed``: :data:`POSITIVE` (the
    default), :data:`NONNEGATIVE`, :data:`FRACTION`, :data:`ANY` or another :class:`GainRange`; ``tunable``: the
    tuner searches this field (a multiplier on its default); ``norm``: ``allowed`` bounds the norm of a vector gain.
    """
    return dataclasses.field(metadata={_KEY: GainFacts(unit, allowed, tunable, norm)})


def gain_facts(gains: Any) -> dict[str, GainFacts]:
    """The facts of every field of a gains dataclass (class or instance), in field order.

    Raises :class:`TypeError` for a field declared without :func:`gain` (every gains field must say its range).
    """
    out = {}
    for f in dataclasses.fields(gains):
        facts = f.metadata.get(_KEY)
        if facts is None:
            name = gains.__name__ if isinstance(gains, type) else type(gains).__name__
            raise TypeError(f"{name}.{f.name} is not declared with quadctl.controllers.gains.gain(unit, allowed)")
        out[f.name] = facts
    return out


def tunable(gains: Any) -> tuple[str, ...]:
    """The fields of a gains dataclass (class or instance) the tuner searches, in field order."""
    return tuple(name for name, facts in gain_facts(gains).items() if facts.tunable)


def as_overrides(gains: Any) -> dict[str, np.ndarray]:
    """Every field of a gains object as a gain-override dict (for ``make_controller(..., overrides=...)``)."""
    return {f.name: np.asarray(getattr(gains, f.name)) for f in dataclasses.fields(gains)}
