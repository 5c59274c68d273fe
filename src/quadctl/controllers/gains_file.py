"""Gains files: the one reader and the one writer of the TOML files that carry a controller's gains.

Every command and API that takes gains from a file goes through :func:`read_gains` (``quadctl simulate``,
``reproduce``, ``campaign``, ``roa`` and ``tune`` with ``--gains FILE``, a campaign's ``gains = "FILE"``, the
shipped tuned gains of :mod:`quadctl.experiments.tuned`), and every file is written by :func:`write_gains`
(``quadctl tune``). A file names the controller it is for::

    controller = "lee"        # required: the registered controller these gains are for
    method = "optuna-tpe"     # any other top-level keys: metadata (strings, numbers, booleans)
    cost = 0.0185

    [gains]                   # field of the controller's gains class = number or list of numbers
    k_x = [5.82, 5.82, 23.3]  # a per-axis field takes a list of its shape or one number for every axis
    tau_Omega_d = 0.058

Reading checks, in this order and before any work starts: the file exists and is TOML; ``[gains]`` is a
non-empty table of finite numbers; ``controller`` names a registered controller, one the caller flies; every gain
is a field of that controller's gains class, has the field's shape (or is a scalar) and lies in the field's
allowed range (:func:`quadctl.controllers.gains.gain_facts`). Every error is a :class:`ConfigError` whose message
starts with the file's path and names the key, e.g. ``lee.toml: gains.k_R = -1.0: must be in (0, ∞) for lee
(LeeGains.k_R, N m/rad)``.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from quadctl.controllers.gains import gain_facts
from quadctl.errors import ConfigError, NonPhysicalInertiaWarning, catching_warnings, read_user_text
from quadctl.io import write_atomic
from quadctl.model import QuadrotorParams

__all__ = ["GainsFile", "check_gains", "read_gains", "read_gains_files", "write_gains"]

#: The first line of every file :func:`write_gains` writes.
HEADER = "# Gains written by quadctl; fly them with --gains FILE (quadctl.controllers.gains_file.read_gains)."


@dataclass(frozen=True)
class GainsFile:
    """A checked gains file.

    Attributes
    ----------
    controller : the registered controller the file is for (its ``controller = NAME``)
    path : where it was read from
    gains : the ``[gains]`` table (field → float or list of floats), for ``make_controller(..., overrides=...)``
    meta : the other top-level keys (method, budget, costs, ...), without ``controller``
    sha256 : SHA-256 of the file's bytes (hex)
    text : the file as written
    """

    controller: str
    path: Path
    gains: Mapping[str, Any]
    meta: Mapping[str, Any]
    sha256: str
    text: str


def _nominal(nominal: QuadrotorParams | None) -> QuadrotorParams:
    """``nominal``, or the paper's parameters (only the shapes of the default gains are used)."""
    if nominal is not None:
        return nominal
    with catching_warnings():
        warnings.simplefilter("ignore", NonPhysicalInertiaWarning)
        return QuadrotorParams.paper()


def check_gains(
    controller: str, gains: Mapping[str, Any], source: str | Path = "gains", nominal: QuadrotorParams | None = None
) -> None:
    """Check a ``[gains]`` table for the registered ``controller``: every key a field of its gains class, every
    value a scalar or of the field's shape, and within the field's allowed range. Raises :class:`ConfigError`
    naming ``source: gains.FIELD``, the value and what is allowed."""
    from quadctl.controllers.registry import make_controller

    base = make_controller(controller, _nominal(nominal)).gains
    cls = type(base).__name__
    facts = gain_facts(base)
    for key, value in gains.items():
        where = f"{source}: gains.{key}"
        if key not in facts:
            raise ConfigError(where, value, f"unknown gain of {controller}; {cls} has: {', '.join(facts)}")
        shape = np.shape(getattr(base, key))
        if np.shape(value) not in ((), shape):
            raise ConfigError(where, value, f"must have shape {shape} (or be a scalar) for {controller}")
        f = facts[key]
        if not f.allowed.holds(value):
            raise ConfigError(where, value, f"must be in {f.allowed} for {controller} ({cls}.{key}, {f.unit})")


def _table(path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(gains, other top-level keys)`` of the TOML file ``path``; the gains finite numbers or lists of them."""
    try:
        data = tomllib.loads(read_user_text(path, "gains"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError("gains", str(path), f"invalid TOML: {exc}") from None
    table = data.pop("gains", None)
    if not isinstance(table, dict) or not table:
        raise ConfigError("gains", str(path), "needs a non-empty [gains] table of FIELD = value(s)")
    out: dict[str, Any] = {}
    for key, value in table.items():
        vals = value if isinstance(value, list) else [value]
        if not vals or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in vals):
            raise ConfigError(f"{path}: gains.{key}", value, "must be a number or a list of numbers")
        if not all(math.isfinite(float(v)) for v in vals):
            raise ConfigError(f"{path}: gains.{key}", value, "must be finite")
        out[key] = [float(v) for v in value] if isinstance(value, list) else float(value)
    return out, data


def _allowed_phrase(controllers: Sequence[str]) -> str:
    return repr(controllers[0]) if len(controllers) == 1 else "any of " + ", ".join(map(repr, controllers))


def read_gains(
    path: str | Path, controllers: str | Iterable[str] | None = None, nominal: QuadrotorParams | None = None
) -> GainsFile:
    """Read and check the gains file ``path`` (see the module docstring for what is checked).

    ``controllers``: the controller (or controllers) the caller flies; the file's ``controller`` must be one of
    them (``None``: any registered controller). ``nominal``: the nominal parameters the gains will fly with (only
    the shapes of the default gains are used; default: the paper's).
    """
    from quadctl.controllers.registry import CONTROLLERS

    path = Path(path)
    gains, meta = _table(path)
    owner = meta.pop("controller", None)
    if owner is None:
        raise ConfigError(
            f"{path}: controller",
            None,
            'missing: the file must say which controller its gains are for (e.g. controller = "adsc", as quadctl '
            "tune writes it)",
        )
    if not isinstance(owner, str) or owner not in CONTROLLERS:
        raise ConfigError(
            f"{path}: controller", owner, f"unknown controller; available: {', '.join(sorted(CONTROLLERS))}"
        )
    flown = [controllers] if isinstance(controllers, str) else None if controllers is None else list(controllers)
    if flown is not None and owner not in flown:
        raise ConfigError(
            f"{path}: controller",
            owner,
            f"this gains file was written for controller {owner!r}, not for {_allowed_phrase(flown)}",
        )
    check_gains(owner, gains, path, nominal)
    raw = path.read_bytes()
    return GainsFile(owner, path, gains, meta, hashlib.sha256(raw).hexdigest(), raw.decode("utf-8"))


def read_gains_files(
    paths: Iterable[str | Path | GainsFile], controllers: Iterable[str], nominal: QuadrotorParams | None = None
) -> dict[str, GainsFile]:
    """Read and check several gains files, at most one per controller, each for one of ``controllers`` (the
    controllers the caller flies); by controller, in the order given. A :class:`GainsFile` is taken as read."""
    flown = list(controllers)
    files: dict[str, GainsFile] = {}
    for p in paths:
        g = p if isinstance(p, GainsFile) else read_gains(p, flown, nominal)
        if g.controller not in flown:  # a GainsFile read elsewhere
            raise ConfigError(
                f"{g.path}: controller",
                g.controller,
                f"this gains file was written for controller {g.controller!r}, not for {_allowed_phrase(flown)}",
            )
        if g.controller in files:
            raise ConfigError(
                f"{g.path}: controller",
                g.controller,
                f"a second gains file for it (the first: {files[g.controller].path})",
            )
        files[g.controller] = g
    return files


def _toml_value(v: Any) -> str:
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, bool | np.bool_):
        return "true" if v else "false"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        v = float(v)
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to a gains file")


def write_gains(
    path: str | Path,
    controller: str,
    gains: Mapping[str, Any],
    metadata: Mapping[str, Any] | None = None,
    nominal: QuadrotorParams | None = None,
) -> Path:
    """Write a gains file that :func:`read_gains` accepts: ``controller``, the ``metadata`` (top-level strings,
    numbers, booleans or lists of them; ``None`` values are left out) and the ``[gains]`` table.

    The gains are checked for ``controller`` first (:func:`check_gains`): a file the reader would refuse is never
    written. The file is replaced atomically (written beside it, then renamed).
    """
    meta = dict(metadata or {})
    if "controller" in meta or "gains" in meta:
        raise ConfigError("metadata", sorted({"controller", "gains"} & set(meta)), "reserved keys of a gains file")
    table = {k: np.asarray(v, dtype=float) for k, v in gains.items()}
    check_gains(controller, {k: v.tolist() for k, v in table.items()}, path, nominal)
    lines = [HEADER, f"controller = {_toml_value(controller)}"]
    lines += [f"{k} = {_toml_value(v)}" for k, v in meta.items() if v is not None]
    lines += ["", "[gains]"]
    lines += [f"{k} = {_toml_value(a.tolist() if a.ndim else float(a))}" for k, a in table.items()]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, "\n".join(lines) + "\n")
    return path
