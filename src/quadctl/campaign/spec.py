"""The campaign file: a scenario, distributions over what is uncertain, the controllers, and how to run it.

One concept in one file, though long: the whole campaign file format (its models, bounds and checks) in one place.

A campaign is a TOML file validated by pydantic models (unknown keys rejected, numbers strict and finite), in the
style of the scenario files (:mod:`quadctl.scenarios`); errors name the dotted field, e.g.
``campaign robustness: uncertainty.mass_scale.high = 0.5: must be > low = 0.8``. Layout (defaults in
parentheses, units in brackets)::

    name = "paper-mission-robustness"     # required; letters, digits, _ . -
    description = "..."
    scenario = "paper-mission"            # required: a shipped scenario or a .toml path (relative to this file)
    duration = 20.0                       # optional override of the scenario's duration [s]
    controllers = ["adsc", "lee", { label = "adsc-tuned", name = "adsc", gains = "adsc-gains.toml" }]
    samples = 1000                        # required: samples per controller (the same plants for every controller)
    seed = 0                              # campaign seed (0); sample i's seeds derive from (seed, i)
    chunk_size = 64                       # vehicles simulated together in one task (64)
    devices_per_task = 1                  # XLA devices one chunk is sharded over (1)

    [uncertainty]                         # each key: a number (fixed) or a distribution table
    mass_scale = { dist = "uniform", low = 0.9, high = 1.5 }
    J_xy = { dist = "normal", mean = 0.0, std = 5e-4, low = -1.5e-3, high = 1.5e-3 }   # truncated normal
    motor_lag = { dist = "loguniform", low = 0.005, high = 0.05 }
    ...                                   # the keys of PARAMETERS (see below)

    [initial_attitude]                    # kind = "none" (the scenario's) | "uniform_so3" (Haar measure) |
    kind = "angle"                        # "angle": a uniformly random axis and angle_deg from a distribution
    angle_deg = { dist = "uniform", low = 0.0, high = 30.0 }

    [success]                             # a sample succeeds if it completes and stays within these bounds
    max_position_error = 2.0              # [m] max ‖e_p‖ over the run (none: any completed run)
    max_attitude_error_deg = 90.0         # [deg] max attitude error over the run (none)

    [sensing]                             # per-sample categorical choices (a plain string: always that one)
    imu_part = { dist = "choice", values = ["mpu9250", "bmi088"], weights = [1.0, 3.0] }  # every [[sensors.imu]]
    estimator = { dist = "choice", values = ["mekf", "complementary"] }                  # the [estimator] kind

A sampled value *replaces* the scenario's value of that quantity (``mass_scale`` replaces ``[plant.true]
mass_scale``, ``sigma_p`` replaces ``[sensors] sigma_p``, ...); the ``*_scale`` keys of disturbances multiply the
scenario's gusts, drag and turbulence. Everything not listed stays as in the scenario.

``[sensing]`` draws, per sample, the sensor grade (``imu_part``: the ``part`` of every ``[[sensors.imu]]`` of the
scenario, which must have some; the keys a scenario's IMU sets itself, such as ``rate`` or ``gyro_density``, stay)
and the estimator (``estimator``: the ``[estimator] kind``; the scenario's estimator gains go only with its own
kind). Each choice is compiled into the scenario when the campaign is loaded, so a value the scenario cannot take
(a part without the magnetometer an IMU asks for, a position estimator without a fix) is refused before anything
runs, naming ``sensing.KEY.values[j]``. The draw of sample i is ``values[k]`` with probability ∝ ``weights[k]``
(equal by default), from its own generator like every parameter; the chosen values are the string columns
``imu_part`` and ``estimator`` of the rows.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    ValidationError,
    create_model,
    field_validator,
    model_validator,
)

from quadctl._pydantic import NAME_PATTERN, more_problems, problem
from quadctl.controllers.gains_file import read_gains
from quadctl.errors import ConfigError, catching_warnings, read_user_text
from quadctl.model import MIXER_MODES

__all__ = [
    "PARAMETERS",
    "Campaign",
    "CampaignError",
    "CampaignSpec",
    "ControllerEntry",
    "ParamInfo",
    "load_campaign",
    "validate_campaign",
]

#: Largest chunk (vehicles per task) accepted.
MAX_CHUNK_SIZE = 8192
#: Largest number of samples per controller accepted.
MAX_SAMPLES = 10_000_000


@dataclass(frozen=True)
class ParamInfo:
    """One uncertain scalar: its unit, the smallest value that makes sense (``low``, ``None``: unbounded),
    whether ``low`` itself is allowed, and what it changes."""

    unit: str
    low: float | None
    low_inclusive: bool
    doc: str


def _p(unit: str, doc: str, low: float | None = None, inclusive: bool = True) -> ParamInfo:
    return ParamInfo(unit=unit, low=low, low_inclusive=inclusive, doc=doc)


#: The uncertain quantities a campaign can sample, in canonical (column) order.
PARAMETERS: dict[str, ParamInfo] = {
    "mass_scale": _p("", "true mass / nominal mass ([plant.true] mass_scale)", 0.0, False),
    "inertia_scale": _p("", "true inertia / nominal inertia, before the off-diagonals", 0.0, False),
    "J_xy": _p("kg m²", "off-diagonal inertia J_xy of the true vehicle"),
    "J_xz": _p("kg m²", "off-diagonal inertia J_xz of the true vehicle"),
    "J_yz": _p("kg m²", "off-diagonal inertia J_yz of the true vehicle"),
    "K_b_scale": _p("", "true / nominal rotor thrust factor K_b", 0.0, False),
    "K_d_scale": _p("", "true / nominal drag-torque ratio K_d", 0.0, False),
    "motor_lag": _p("s", "first-order motor time constant τ_m", 0.0),
    "com_offset_x": _p("m", "centre-of-mass offset, body x"),
    "com_offset_y": _p("m", "centre-of-mass offset, body y"),
    "com_offset_z": _p("m", "centre-of-mass offset, body z"),
    "drag_scale": _p("", "factor on the scenario's drag C_D·A", 0.0),
    "gust_scale": _p("", "factor on the peak wind of every scenario gust", 0.0),
    "gust_azimuth_deg": _p("deg", "rotation of every gust's wind vector about the vertical"),
    "gust_time_shift": _p("s", "shift of every gust's start time"),
    "gust_duration_scale": _p("", "factor on every gust's length", 0.0, False),
    "turbulence_scale": _p("", "factor on the scenario's turbulence amplitudes", 0.0),
    "sigma_p": _p("m", "position noise σ", 0.0),
    "sigma_v": _p("m/s", "velocity noise σ", 0.0),
    "sigma_R_deg": _p("deg", "attitude noise σ", 0.0),
    "sigma_gyro": _p("rad/s", "gyro noise σ", 0.0),
    "gyro_bias_x": _p("rad/s", "constant gyro bias, x"),
    "gyro_bias_y": _p("rad/s", "constant gyro bias, y"),
    "gyro_bias_z": _p("rad/s", "constant gyro bias, z"),
    "omega0_x": _p("rad/s", "initial body rate, x"),
    "omega0_y": _p("rad/s", "initial body rate, y"),
    "omega0_z": _p("rad/s", "initial body rate, z"),
}

#: Parameters that act on the scenario's gusts (the scenario must have some).
GUST_PARAMETERS = ("gust_scale", "gust_azimuth_deg", "gust_time_shift", "gust_duration_scale")
#: Parameters of the sensor model (any of them makes every sample's sensors noisy).
SENSOR_PARAMETERS = ("sigma_p", "sigma_v", "sigma_R_deg", "sigma_gyro")

_Num = Annotated[float, Strict(), Field(allow_inf_nan=False)]
_Name = Annotated[str, Field(pattern=NAME_PATTERN, max_length=80)]


class CampaignError(ConfigError):
    """A campaign file is invalid. ``str()`` is ``"campaign NAME: FIELD = VALUE: ALLOWED"``."""

    def __init__(self, campaign: str, field: str, value: object, allowed: str, show_value: bool = True) -> None:
        super().__init__(field, value, allowed)
        self.campaign = campaign
        shown = f"{field} = {value!r}" if show_value else field
        self.args = (f"campaign {campaign}: {shown}: {allowed}" if field else f"campaign {campaign}: {allowed}",)


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


# ------------------------------------------------------------------------------------------------------------
# Distributions
# ------------------------------------------------------------------------------------------------------------


class Fixed(_Section):
    """A constant (written as a plain number in the file)."""

    dist: Literal["fixed"] = "fixed"
    value: _Num

    def support(self) -> tuple[float, float]:
        return self.value, self.value

    def draw(self, rng: np.random.Generator) -> float:
        return float(self.value)


class _Interval(_Section):
    """A distribution on [low, high) with high > low (shared by :class:`Uniform` and :class:`LogUniform`)."""

    low: float
    high: float

    @model_validator(mode="after")
    def _ordered(self) -> _Interval:
        if not self.high > self.low:
            raise ValueError(f"high = {self.high!r}: must be > low = {self.low!r}")
        return self

    def support(self) -> tuple[float, float]:
        return self.low, self.high


class Uniform(_Interval):
    """Uniform on [low, high)."""

    dist: Literal["uniform"]
    low: _Num
    high: _Num

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low, self.high))


class Normal(_Section):
    """Normal N(mean, std²), truncated to [low, high] when either is given (by inverse-CDF sampling)."""

    dist: Literal["normal"]
    mean: _Num
    std: Annotated[float, Strict(), Field(gt=0, allow_inf_nan=False)]
    low: _Num | None = None
    high: _Num | None = None

    @model_validator(mode="after")
    def _ordered(self) -> Normal:
        if self.low is not None and self.high is not None and not self.high > self.low:
            raise ValueError(f"high = {self.high!r}: must be > low = {self.low!r}")
        return self

    def support(self) -> tuple[float, float]:
        return (-math.inf if self.low is None else self.low), (math.inf if self.high is None else self.high)

    def draw(self, rng: np.random.Generator) -> float:
        from scipy.special import ndtr, ndtri

        a = 0.0 if self.low is None else float(ndtr((self.low - self.mean) / self.std))
        b = 1.0 if self.high is None else float(ndtr((self.high - self.mean) / self.std))
        u = a + (b - a) * float(rng.random())
        u = min(max(u, 1e-300), 1.0 - 1e-16)
        x = self.mean + self.std * float(ndtri(u))
        lo, hi = self.support()
        return float(min(max(x, lo), hi))


class LogUniform(_Interval):
    """log-uniform on [low, high): exp(U(log low, log high)); low > 0."""

    dist: Literal["loguniform"]
    low: Annotated[float, Strict(), Field(gt=0, allow_inf_nan=False)]
    high: _Num

    def draw(self, rng: np.random.Generator) -> float:
        return float(math.exp(rng.uniform(math.log(self.low), math.log(self.high))))


Distribution = Annotated[Fixed | Uniform | Normal | LogUniform, Field(discriminator="dist")]
DISTRIBUTIONS = ("fixed", "uniform", "normal", "loguniform")


def _as_distribution(v: Any) -> Any:
    """A plain number is a :class:`Fixed` distribution; a table needs ``dist``."""
    if isinstance(v, int | float) and not isinstance(v, bool):
        return {"dist": "fixed", "value": float(v)}
    return v


class _UncertaintyBase(_Section):
    @model_validator(mode="before")
    @classmethod
    def _numbers(cls, data: Any) -> Any:
        if isinstance(data, dict):
            return {k: _as_distribution(v) for k, v in data.items()}
        return data

    def items(self) -> list[tuple[str, Any]]:
        """(name, distribution) of every parameter given, in the canonical order of :data:`PARAMETERS`."""
        return [(name, getattr(self, name)) for name in PARAMETERS if getattr(self, name) is not None]


#: ``[uncertainty]``: one optional distribution per key of :data:`PARAMETERS`.
UncertaintySection = create_model(  # type: ignore[call-overload]
    "UncertaintySection",
    __base__=_UncertaintyBase,
    __doc__="``[uncertainty]``: one optional distribution per key of PARAMETERS (see the module docstring).",
    **{
        name: (Distribution | None, Field(None, json_schema_extra={"unit": info.unit}, description=info.doc))
        for name, info in PARAMETERS.items()
    },
)


class InitialAttitude(_Section):
    """``[initial_attitude]``: the initial attitude error, composed with the scenario's initial attitude.

    ``kind = "none"``: the scenario's; ``"uniform_so3"``: uniform on SO(3) (Haar measure); ``"angle"``: a
    rotation by ``angle_deg`` [deg] (a distribution within [0, 180]) about a uniformly random axis.
    """

    kind: Literal["none", "uniform_so3", "angle"] = "none"
    angle_deg: Distribution | None = None

    @model_validator(mode="before")
    @classmethod
    def _number(cls, data: Any) -> Any:
        if isinstance(data, dict) and "angle_deg" in data:
            return {**data, "angle_deg": _as_distribution(data["angle_deg"])}
        return data

    @model_validator(mode="after")
    def _needs_angle(self) -> InitialAttitude:
        if self.kind == "angle" and self.angle_deg is None:
            raise ValueError('kind = "angle" needs angle_deg (a number or a distribution) [deg]')
        if self.kind != "angle" and self.angle_deg is not None:
            raise ValueError(f'angle_deg is only used with kind = "angle" (kind = {self.kind!r})')
        if self.angle_deg is not None:
            lo, hi = self.angle_deg.support()
            if lo < 0.0 or hi > 180.0:
                raise ValueError(f"angle_deg must lie within [0, 180] deg (its support is [{lo:g}, {hi:g}])")
        return self


class Choice(_Section):
    """A categorical distribution: one of ``values``, with probability ∝ ``weights`` (default: equal)."""

    dist: Literal["choice"]
    values: tuple[Annotated[str, Field(min_length=1, max_length=80)], ...] = Field(..., min_length=1, max_length=64)
    weights: tuple[Annotated[float, Strict(), Field(gt=0, allow_inf_nan=False)], ...] | None = None

    @model_validator(mode="after")
    def _consistent(self) -> Choice:
        dup = sorted({v for v in self.values if self.values.count(v) > 1})
        if dup:
            raise ValueError(f"values must differ (repeated: {', '.join(dup)})")
        if self.weights is not None and len(self.weights) != len(self.values):
            raise ValueError(f"weights has {len(self.weights)} entries: must have one per value ({len(self.values)})")
        return self

    def draw(self, rng: np.random.Generator) -> str:
        w = np.ones(len(self.values)) if self.weights is None else np.asarray(self.weights, dtype=float)
        return self.values[int(rng.choice(len(self.values), p=w / w.sum()))]


def _as_choice(v: Any) -> Any:
    """A plain string is a choice of that one value; a table needs ``dist = "choice"``."""
    return {"dist": "choice", "values": [v]} if isinstance(v, str) else v


class SensingSection(_Section):
    """``[sensing]``: per-sample categorical choices of the sensor grade and the estimator (module docstring)."""

    imu_part: Choice | None = Field(None, description="the part of every [[sensors.imu]] of the scenario")
    estimator: Choice | None = Field(None, description="the scenario's [estimator] kind")

    @model_validator(mode="before")
    @classmethod
    def _strings(cls, data: Any) -> Any:
        if isinstance(data, dict):
            return {k: _as_choice(v) for k, v in data.items()}
        return data

    def items(self) -> list[tuple[str, Choice]]:
        """(name, choice) of every choice given, in field order."""
        return [(name, getattr(self, name)) for name in type(self).model_fields if getattr(self, name) is not None]


class SuccessSection(_Section):
    """``[success]``: a sample succeeds if it completes and its maximum errors over the run stay within these."""

    max_position_error: Annotated[float, Strict(), Field(gt=0, allow_inf_nan=False)] | None = Field(
        None, json_schema_extra={"unit": "m"}
    )
    max_attitude_error_deg: Annotated[float, Strict(), Field(gt=0, allow_inf_nan=False)] | None = Field(
        None, json_schema_extra={"unit": "deg"}
    )


class ControllerEntry(_Section):
    """One controller of the campaign: a registered ``name``, an optional gains TOML file (``gains``, relative to
    the campaign file, for controller ``name``; read by :func:`quadctl.controllers.gains_file.read_gains`), the
    ``mixer`` priority (a mode of :data:`quadctl.model.MIXER_MODES`; default the controller's) and the ``label``
    of its rows (default: ``name``)."""

    name: str
    label: _Name | None = None
    gains: str | None = None
    mixer: Literal[MIXER_MODES] | None = None  # type: ignore[valid-type]  # Literal of the tuple's modes

    @property
    def options(self) -> dict[str, Any]:
        """The controller options of this entry (``make_controller(name, nominal, overrides, **options)``)."""
        return {} if self.mixer is None else {"mixer": self.mixer}

    @property
    def key(self) -> str:
        return self.label or self.name


class CampaignSpec(_Section):
    """A whole campaign file (see the module docstring for the layout)."""

    name: _Name
    description: str = ""
    scenario: str
    duration: Annotated[float, Strict(), Field(gt=0, le=3600.0, allow_inf_nan=False)] | None = None
    controllers: list[ControllerEntry] = Field(..., min_length=1)
    samples: Annotated[int, Strict(), Field(ge=1, le=MAX_SAMPLES)]
    seed: Annotated[int, Strict(), Field(ge=0, lt=2**32)] = 0
    chunk_size: Annotated[int, Strict(), Field(ge=1, le=MAX_CHUNK_SIZE)] = 64
    devices_per_task: Annotated[int, Strict(), Field(ge=1, le=1024)] = 1
    uncertainty: UncertaintySection = UncertaintySection()  # type: ignore[valid-type]
    initial_attitude: InitialAttitude = InitialAttitude()
    sensing: SensingSection = SensingSection()
    success: SuccessSection = SuccessSection()

    @model_validator(mode="before")
    @classmethod
    def _controller_names(cls, data: Any) -> Any:
        """A controller given as a string is ``{name = "..."}``."""
        if isinstance(data, dict) and isinstance(data.get("controllers"), list):
            data = {**data, "controllers": [{"name": c} if isinstance(c, str) else c for c in data["controllers"]]}
        return data

    @field_validator("controllers")
    @classmethod
    def _unique_labels(cls, v: list[ControllerEntry]) -> list[ControllerEntry]:
        keys = [c.key for c in v]
        dup = sorted({k for k in keys if keys.count(k) > 1})
        if dup:
            raise ValueError(f"controller labels must be unique (repeated: {', '.join(dup)}); give each a label")
        return v

    def columns(self) -> list[str]:
        """Names of the sampled-parameter columns, in order."""
        cols = [name for name, _ in self.uncertainty.items()]
        if self.initial_attitude.kind != "none":
            cols += ["att0_angle_deg", "att0_rotvec_x", "att0_rotvec_y", "att0_rotvec_z"]
        return cols + [name for name, _ in self.sensing.items()]


# ------------------------------------------------------------------------------------------------------------
# Validation, error translation
# ------------------------------------------------------------------------------------------------------------


def _path(loc: tuple[Any, ...]) -> str:
    """Dotted path of a pydantic ``loc``, without the discriminator tags pydantic inserts."""
    out = ""
    for el in loc:
        if isinstance(el, int):
            out += f"[{el}]"
        elif el in DISTRIBUTIONS or el == "choice" or str(el).startswith("function-"):
            continue
        else:
            out += f".{el}" if out else str(el)
    return out


def validate_campaign(data: dict[str, Any], name: str) -> CampaignSpec:
    """Validate parsed TOML into a :class:`CampaignSpec`; raise :class:`CampaignError` naming the first problem."""
    try:
        return CampaignSpec.model_validate(data)
    except ValidationError as exc:
        errors = exc.errors(include_url=False)
        e = errors[0]
        p = problem(
            e,
            _path(e["loc"]),
            allowed_keys=_allowed_keys(_path(e["loc"][:-1])),
            tag_field="dist",
            tags=f"{', '.join(DISTRIBUTIONS)} (or a plain number)",
        )
        show = p.show_value and not isinstance(p.value, dict)
        raise CampaignError(name, p.field, p.value, p.allowed + more_problems(len(errors)), show_value=show) from None


def _allowed_keys(parent: str) -> str:
    models: dict[str, type[BaseModel]] = {
        "": CampaignSpec,
        "uncertainty": UncertaintySection,
        "initial_attitude": InitialAttitude,
        "sensing": SensingSection,
        "success": SuccessSection,
    }
    if parent.startswith("controllers["):
        return ", ".join(ControllerEntry.model_fields)
    m = models.get(parent)
    return ", ".join(m.model_fields) if m is not None else ""


# ------------------------------------------------------------------------------------------------------------
# The loaded campaign
# ------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Campaign:
    """A validated campaign with its compiled scenario and resolved controllers; what the runner needs.

    Attributes
    ----------
    spec : the validated file
    scenario : the compiled scenario (with the campaign's ``duration``)
    overrides : gain overrides per controller label (from the gains files; empty: the registry's gains)
    noisy : whether the sensors draw noise (the same for every sample, so that batches share one structure)
    source : the campaign file (None if built from a dict)
    variants : the (sensor suite, estimator) of each combination of the ``[sensing]`` choices, keyed by the chosen
        values in :meth:`SensingSection.items` order (empty without ``[sensing]``)
    """

    spec: CampaignSpec
    scenario: Any
    overrides: dict[str, dict[str, Any]]
    noisy: bool
    source: Path | None = None
    variants: dict[tuple[str, ...], tuple[Any, Any]] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def labels(self) -> list[str]:
        return [c.key for c in self.spec.controllers]

    def entry(self, label: str) -> ControllerEntry:
        for c in self.spec.controllers:
            if c.key == label:
                return c
        raise ConfigError("controller", label, f"not in campaign {self.name}; controllers: {', '.join(self.labels)}")

    def controller(self, label: str) -> Any:
        """The controller of entry ``label`` as the campaign flies it: registry name, gains file, options."""
        from quadctl.controllers.registry import make_controller

        entry = self.entry(label)
        return make_controller(entry.name, self.scenario.nominal, self.overrides.get(label) or None, **entry.options)

    def phases(self) -> list[tuple[str, float, float]]:
        """The scenario's phases plus ``run`` = the whole run, as (name, t0 [s], t1 [s])."""
        return [*self.scenario.phases, ("run", 0.0, float(self.scenario.duration))]

    def plan(self) -> dict[str, Any]:
        """Everything a worker needs to rebuild this campaign, as plain JSON-able data (no file access)."""
        return {
            "spec": self.spec.model_dump(mode="json"),
            "scenario": self.scenario.spec.model_dump(mode="json"),
            "overrides": {k: {f: np.asarray(v).tolist() for f, v in d.items()} for k, d in self.overrides.items()},
        }

    @property
    def fingerprint(self) -> str:
        """SHA-256 of :meth:`plan`: two campaigns with the same fingerprint produce the same rows."""
        text = json.dumps(self.plan(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    def n_chunks(self) -> int:
        return -(-self.spec.samples // self.spec.chunk_size)

    def chunk_indices(self, chunk: int) -> np.ndarray:
        """Sample indices of chunk ``chunk`` (the last chunk may be short)."""
        c = self.spec.chunk_size
        return np.arange(chunk * c, min((chunk + 1) * c, self.spec.samples), dtype=np.int64)


_PLAN_CACHE: dict[str, Campaign] = {}


def campaign_from_plan(plan: dict[str, Any]) -> Campaign:
    """Rebuild a :class:`Campaign` from :meth:`Campaign.plan` (cached per process: workers build it once)."""
    key = hashlib.sha256(json.dumps(plan, sort_keys=True).encode()).hexdigest()
    if key not in _PLAN_CACHE:
        from quadctl.scenarios import compile_scenario
        from quadctl.scenarios.schema import validate

        spec = CampaignSpec.model_validate(plan["spec"])
        with catching_warnings():  # the client already showed the scenario's warnings
            warnings.simplefilter("ignore")
            scenario = compile_scenario(validate(plan["scenario"], plan["scenario"]["name"]))
        _PLAN_CACHE[key] = _build(spec, scenario, plan["overrides"], None)
    return _PLAN_CACHE[key]


def load_campaign(path: str | Path) -> Campaign:
    """Read, validate and resolve a campaign file (raises :class:`CampaignError` / :class:`ConfigError`)."""
    path = Path(path)
    try:
        data = tomllib.loads(read_user_text(path, "campaign"))
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError(path.stem, str(path), None, f"invalid TOML: {exc}", show_value=False) from None
    return campaign_from_dict(data, base_dir=path.parent, source=path, default_name=path.stem)


def campaign_from_dict(
    data: dict[str, Any], base_dir: str | Path = ".", source: Path | None = None, default_name: str = "campaign"
) -> Campaign:
    """Validate and resolve a campaign given as a dict (the parsed TOML); relative paths are under ``base_dir``."""
    from quadctl.scenarios import load_scenario

    data = dict(data)
    data.setdefault("name", default_name)
    name = str(data["name"])
    spec = validate_campaign(data, name)
    base = Path(base_dir)
    target = spec.scenario
    local = base / target
    if target.endswith(".toml") or local.exists():
        target = str(local)
    try:
        scenario = load_scenario(target)
    except ConfigError as exc:
        # an unknown name is named once; a problem inside the scenario file keeps its own field
        raise CampaignError(
            name, "scenario", spec.scenario, exc.allowed if exc.field == "scenario" else str(exc)
        ) from None
    if spec.duration is not None:
        scenario = scenario.with_options(duration=spec.duration)
    overrides: dict[str, dict[str, Any]] = {}
    for c in spec.controllers:  # the same check as every --gains FILE: owner, names, shapes, ranges
        overrides[c.key] = (
            dict(read_gains(base / c.gains, c.name, scenario.nominal).gains) if c.gains is not None else {}
        )
    return _build(spec, scenario, overrides, source)


def _build(spec: CampaignSpec, scenario: Any, overrides: dict[str, dict[str, Any]], source: Path | None) -> Campaign:
    """Cross-checks that need the scenario, then the :class:`Campaign`."""
    from quadctl.controllers.registry import make_controller

    name = spec.name
    unc = dict(spec.uncertainty.items())
    for key, dist in unc.items():
        info = PARAMETERS[key]
        lo, _ = dist.support()
        if info.low is not None and (lo < info.low or (lo == info.low and not info.low_inclusive)):
            sym = "≥" if info.low_inclusive else ">"
            why = "its support starts at -inf (give low)" if math.isinf(lo) else f"its support starts at {lo:g}"
            raise CampaignError(name, f"uncertainty.{key}", dist.model_dump(), f"must be {sym} {info.low:g}: {why}")
    gusts = int(np.shape(scenario.plant.dist.gusts.t0)[0])
    for key in GUST_PARAMETERS:
        if key in unc and gusts == 0:
            raise CampaignError(
                name, f"uncertainty.{key}", unc[key].model_dump(), f"scenario {scenario.name} has no gusts to change"
            )
    if "turbulence_scale" in unc and not np.any(np.asarray(scenario.plant.dist.turbulence.a)):
        raise CampaignError(
            name,
            "uncertainty.turbulence_scale",
            unc["turbulence_scale"].model_dump(),
            f"scenario {scenario.name} has no turbulence to scale",
        )
    _check_lift(name, scenario, unc)
    if scenario.kind == "attitude":
        for key in ("gust_scale", "drag_scale"):
            if key in unc:
                warnings.warn(
                    f"campaign {name}: uncertainty.{key} has no effect on an attitude-only plant", stacklevel=3
                )
    for i, c in enumerate(spec.controllers):
        try:
            make_controller(c.name, scenario.nominal, overrides.get(c.key) or None, **c.options)
        except ConfigError as exc:
            raise CampaignError(name, f"controllers[{i}]", c.name, str(exc)) from None
    import jax

    n_dev = len(jax.devices())
    if spec.devices_per_task > n_dev:
        raise CampaignError(name, "devices_per_task", spec.devices_per_task, f"must be ≤ {n_dev} (devices here)")
    noisy = bool(scenario.plant.sensors.noisy) or any(k in unc for k in SENSOR_PARAMETERS)
    variants = _sensing_variants(name, spec, scenario)
    return Campaign(spec=spec, scenario=scenario, overrides=overrides, noisy=noisy, source=source, variants=variants)


def _with_sensing(scenario: Any, picked: dict[str, str]) -> Any:
    """The scenario compiled again with the ``[sensing]`` choices ``picked`` (module docstring)."""
    from quadctl.scenarios import compile_scenario, switch_estimator
    from quadctl.scenarios.schema import validate

    data = scenario.spec.model_dump(mode="json")
    if "imu_part" in picked:
        data["sensors"]["imu"] = [{**e, "part": picked["imu_part"]} for e in data["sensors"]["imu"]]
    if "estimator" in picked:
        switch_estimator(data, picked["estimator"])
    with catching_warnings():  # the scenario's load already reported its warnings
        warnings.simplefilter("ignore")
        return compile_scenario(validate(data, scenario.name))


def _sensing_variants(name: str, spec: CampaignSpec, scenario: Any) -> dict[tuple[str, ...], tuple[Any, Any]]:
    """(suite, estimator) of every combination of the ``[sensing]`` choices; each value is checked alone first, so
    a value the scenario cannot take is named (``sensing.KEY.values[j]``)."""
    choices = spec.sensing.items()
    if not choices:
        return {}
    if spec.sensing.imu_part is not None and scenario.plant.suite is None:
        raise CampaignError(
            name,
            "sensing.imu_part",
            list(spec.sensing.imu_part.values),
            f"scenario {scenario.name} has no [[sensors.imu]] whose part to choose",
        )
    for key, choice in choices:
        for j, value in enumerate(choice.values):
            try:
                _with_sensing(scenario, {key: value})
            except ConfigError as exc:
                raise CampaignError(name, f"sensing.{key}.values[{j}]", value, str(exc)) from None
    out = {}
    for combo in itertools.product(*(c.values for _, c in choices)):
        picked = dict(zip([k for k, _ in choices], combo, strict=True))
        try:
            sc = _with_sensing(scenario, picked)
        except ConfigError as exc:
            raise CampaignError(name, "sensing", picked, f"this combination: {exc}") from None
        out[combo] = (sc.plant.suite, sc.plant.estimator)
    return out


def _check_lift(name: str, scenario: Any, unc: dict[str, Any]) -> None:
    """The heaviest, weakest sampled vehicle must still be able to lift itself (position kinds)."""
    if scenario.kind == "attitude":
        return
    true = scenario.spec.plant.true
    m_hi = unc["mass_scale"].support()[1] if "mass_scale" in unc else true.mass_scale
    kb_lo = unc["K_b_scale"].support()[0] if "K_b_scale" in unc else true.K_b_scale
    nom = scenario.nominal
    weight = float(nom.m) * m_hi * float(nom.g)
    thrust = 4 * float(nom.K_b) * kb_lo * float(nom.omega_max) ** 2
    if not thrust > weight:
        field = "uncertainty.mass_scale" if "mass_scale" in unc else "uncertainty.K_b_scale"
        raise CampaignError(
            name,
            field,
            (unc.get("mass_scale") or unc.get("K_b_scale")).model_dump(),
            f"the heaviest, weakest sample (mass_scale {m_hi:g}, K_b_scale {kb_lo:g}) cannot lift itself: "
            f"thrust/weight = {thrust / weight:.3f} ≤ 1",
        )
