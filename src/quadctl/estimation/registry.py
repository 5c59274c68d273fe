"""Estimators by name, for scenarios and the command line (``[estimator] kind = "..."``).

Each entry names a module and a class and is imported only when built, so a missing or broken estimator module
affects only its own entry (like :mod:`quadctl.controllers.registry`). An estimator class is a frozen dataclass
whose fields are its gains (numbers or arrays with units in its docstring); :func:`make_estimator` passes the
scenario's gains as keyword arguments and reports unknown ones. Add an estimator with one line in
:data:`ESTIMATORS`.

The world magnetic field an estimator assumes (its ``mag_ref`` gain) is decided here, once: the value given with
the gains if there is one, else the field the scenario's magnetometers measure (``mag_field``), else the
estimator's own default. :func:`takes_gain` says whether an estimator has such a gain.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import typing
from typing import Any

import jax.numpy as jnp
import numpy as np

from quadctl.controllers.gains import gain_facts
from quadctl.errors import ConfigError

__all__ = [
    "DEFAULT_ESTIMATOR",
    "ESTIMATORS",
    "MAG_REF",
    "estimator_class",
    "gains_markdown",
    "make_estimator",
    "takes_gain",
]

#: name → (module, class).
ESTIMATORS: dict[str, tuple[str, str]] = {
    "truth": ("quadctl.estimation.truth", "Truth"),
    "noisy-truth": ("quadctl.estimation.truth", "NoisyTruth"),
    "complementary": ("quadctl.estimation.complementary", "Complementary"),
    "madgwick": ("quadctl.estimation.madgwick", "Madgwick"),
    "mekf": ("quadctl.estimation.mekf", "MEKF"),
    "position-ekf": ("quadctl.estimation.position_ekf", "PositionEKF"),
}
#: The estimator of a scenario without ``[estimator]``: quadctl's original white-noise loop.
DEFAULT_ESTIMATOR = "noisy-truth"
#: The gain that holds the world magnetic field [µT] an estimator compares its magnetometers with.
MAG_REF = "mag_ref"


def estimator_class(name: str) -> type:
    """The class registered as ``name`` (raises :class:`ConfigError` if unknown or not importable)."""
    if name not in ESTIMATORS:
        raise ConfigError("estimator.kind", name, f"unknown estimator; available: {', '.join(sorted(ESTIMATORS))}")
    module, cls = ESTIMATORS[name]
    try:
        return getattr(importlib.import_module(module), cls)
    except (ImportError, AttributeError) as exc:
        raise ConfigError("estimator.kind", name, f"is registered but cannot be imported ({exc})") from exc


def _gains_class(cls: type) -> Any:
    """The type of an estimator class's ``gains`` field (None if it has none, or its annotation cannot be resolved)."""
    if not dataclasses.is_dataclass(cls):
        return None
    try:
        return typing.get_type_hints(cls).get("gains")
    except (NameError, TypeError):
        return None


def takes_gain(cls: type, gain: str) -> bool:
    """Whether the estimator class ``cls`` takes the gain ``gain``: a field of its ``gains`` dataclass (declared
    with :func:`quadctl.controllers.gains.gain`) or a named parameter of its ``make``."""
    gains_cls = _gains_class(cls)
    if isinstance(gains_cls, type) and dataclasses.is_dataclass(gains_cls) and gain in gain_facts(gains_cls):
        return True
    factory = getattr(cls, "make", None)
    return callable(factory) and gain in inspect.signature(factory).parameters


def make_estimator(name: str, mag_field: Any = None, **gains: Any) -> Any:
    """Build the estimator registered as ``name`` with ``gains`` overriding its defaults (keyword = field name).

    ``mag_field`` (3,) [µT]: the world magnetic field the vehicle's magnetometers measure; an estimator that
    :func:`takes_gain` :data:`MAG_REF` gets it as that gain unless ``gains`` sets it (the one rule of the module
    docstring). A class may offer ``make(**gains)`` (validating constructor); otherwise its dataclass constructor
    is used. Raises :class:`ConfigError` naming ``estimator.GAIN`` for an unknown gain.
    """
    cls = estimator_class(name)
    if mag_field is not None and MAG_REF not in gains and takes_gain(cls, MAG_REF):
        gains = {**gains, MAG_REF: [float(v) for v in mag_field]}
    factory = getattr(cls, "make", None)  # a validating constructor checks its own gains' names and ranges
    fields = dataclasses.fields(cls) if dataclasses.is_dataclass(cls) else ()
    allowed = [f.name for f in fields if not f.metadata.get("static", False)]  # static fields are not gains
    unknown = [] if callable(factory) else sorted(set(gains) - set(allowed))
    if unknown:
        raise ConfigError(
            f"estimator.{unknown[0]}",
            gains[unknown[0]],
            f"unknown gain of {name!r}; allowed: {', '.join(allowed)}" if allowed else f"{name!r} takes no gains",
        )
    gains = {k: jnp.asarray(v, dtype=float) if isinstance(v, list | tuple) else v for k, v in gains.items()}
    try:
        return factory(**gains) if callable(factory) else cls(**gains)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"estimator ({name})", gains, str(exc)) from exc


def _fmt(v: Any) -> str:
    a = np.asarray(v, dtype=float)
    return f"{float(a):.4g}" if a.shape == () else "(" + ", ".join(f"{x:.4g}" for x in a) + ")"


def gains_markdown() -> str:
    """The table of every estimator gain in ``docs/estimation.md``: default, allowed range, unit and tunability,
    read from the gains classes' field facts (:func:`quadctl.controllers.gains.gain`) and ``default()``."""
    lines = ["| estimator | gain | default | allowed | unit | tunable |", "|---|---|---|---|---|---|"]
    for name in ESTIMATORS:
        gains_cls = _gains_class(estimator_class(name))
        if gains_cls is None:
            continue
        default = gains_cls.default()
        for gain, f in gain_facts(gains_cls).items():
            allowed = f"{f.allowed}" + (" (norm)" if f.norm else "")
            lines.append(
                f"| `{name}` | `{gain}` | {_fmt(getattr(default, gain))} | {allowed} | {f.unit} | "
                f"{'yes' if f.tunable else ''} |"
            )
    return "\n".join(lines) + "\n"
