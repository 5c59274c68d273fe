"""Per-sample randomness and the sampled vehicles of a campaign.

Every random quantity of sample ``i`` comes from its own generator, ``numpy.random.default_rng([seed, i,
crc32(tag)])`` with ``tag`` the parameter's name (``"initial_attitude"``, ``"sensor-noise"`` for the noise seed).
So a sample depends only on (campaign seed, sample index, its distributions): it can be drawn alone, in any
chunk, on any worker, and adding a parameter to a campaign does not change the values of the others. The same
sample index is the same vehicle for every controller of the campaign (paired comparison).

The vehicles are built with the scenario's own objects and the public constructors (``QuadrotorParams.perturbed``,
``dataclasses.replace`` on the plant and its disturbances, ``Sensors.make``), so every sample of a campaign
has the same pytree structure and shapes and a chunk of them is one batch of the fast engine, except across the
choices of ``[sensing]``: another estimator (or IMU part) is another structure. Samples of one choice
(:func:`sensing_key`) share one; :func:`quadctl.campaign.runner.run_chunk` flies a chunk as one batch per choice.
"""

from __future__ import annotations

import math
import warnings
import zlib
from dataclasses import dataclass, replace
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from quadctl import model, sim, so3
from quadctl.campaign.spec import Campaign, CampaignSpec
from quadctl.errors import ConfigError, catching_warnings
from quadctl.model import State
from quadctl.sensors import Sensors

__all__ = ["Chunk", "build_chunk", "build_vehicle", "noise_seed", "sample_parameters", "sample_rng", "sensing_key"]


def sample_rng(seed: int, index: int, tag: str) -> np.random.Generator:
    """The generator of quantity ``tag`` of sample ``index`` in a campaign with seed ``seed``."""
    return np.random.default_rng([int(seed), int(index), zlib.crc32(tag.encode("utf-8"))])


def noise_seed(seed: int, index: int) -> int:
    """The sensor-noise seed of sample ``index`` (a uint32; ``jax.random.PRNGKey(noise_seed)`` in the run)."""
    ss = np.random.SeedSequence([int(seed), int(index), zlib.crc32(b"sensor-noise")])
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def _uniform_rotvec(rng: np.random.Generator) -> np.ndarray:
    """Rotation vector [rad] of a rotation uniform on SO(3) (Shoemake's uniform unit quaternion)."""
    u1, u2, u3 = rng.random(3)
    x, y = math.sqrt(1 - u1) * math.sin(2 * math.pi * u2), math.sqrt(1 - u1) * math.cos(2 * math.pi * u2)
    z, w = math.sqrt(u1) * math.sin(2 * math.pi * u3), math.sqrt(u1) * math.cos(2 * math.pi * u3)
    v = np.array([x, y, z]) * (1.0 if w >= 0 else -1.0)
    s = float(np.linalg.norm(v))
    angle = 2.0 * math.atan2(s, abs(w))
    return v / s * angle if s > 0 else np.zeros(3)


def _random_axis(rng: np.random.Generator) -> np.ndarray:
    while True:
        v = rng.standard_normal(3)
        n = float(np.linalg.norm(v))
        if n > 1e-12:
            return v / n


def sensing_key(spec: CampaignSpec, index: int) -> tuple[str, ...]:
    """The ``[sensing]`` choices of sample ``index``, in :meth:`SensingSection.items` order (``()`` without any):
    the key of :attr:`Campaign.variants`."""
    return tuple(choice.draw(sample_rng(spec.seed, index, name)) for name, choice in spec.sensing.items())


def sample_parameters(spec: CampaignSpec, index: int) -> dict[str, float | str]:
    """The sampled values of sample ``index``, keyed by :meth:`CampaignSpec.columns` (units of PARAMETERS;
    ``att0_angle_deg`` [deg] and ``att0_rotvec_*`` [rad] for the initial attitude error; the ``[sensing]``
    choices as strings)."""
    out = {name: dist.draw(sample_rng(spec.seed, index, name)) for name, dist in spec.uncertainty.items()}
    att = spec.initial_attitude
    if att.kind != "none":
        rng = sample_rng(spec.seed, index, "initial_attitude")
        if att.kind == "uniform_so3":
            rv = _uniform_rotvec(rng)
        else:
            assert att.angle_deg is not None
            axis = _random_axis(rng)
            rv = axis * math.radians(att.angle_deg.draw(rng))
        out["att0_angle_deg"] = math.degrees(float(np.linalg.norm(rv)))
        out["att0_rotvec_x"], out["att0_rotvec_y"], out["att0_rotvec_z"] = (float(v) for v in rv)
    names = [name for name, _ in spec.sensing.items()]
    return out | dict(zip(names, sensing_key(spec, index), strict=True))


def _f(x: Any) -> jnp.ndarray:
    return jnp.asarray(np.asarray(x, dtype=float))


def build_vehicle(campaign: Campaign, params: dict[str, Any], index: int = -1) -> tuple[sim.Plant, State]:
    """The true plant and initial state of one sample (``params`` from :func:`sample_parameters`).

    Raises :class:`ConfigError` naming the sample if its plant is invalid (e.g. an inertia that is not positive
    definite).
    """
    sc = campaign.scenario
    tru = sc.spec.plant.true
    g = params.get
    try:
        with catching_warnings():  # the scenario's load already reported the nominal inertia
            warnings.simplefilter("ignore")
            true = sc.nominal.perturbed(
                mass_scale=g("mass_scale", tru.mass_scale),
                inertia_scale=g("inertia_scale", tru.inertia_scale),
                J_offdiag=(g("J_xy", tru.J_xy), g("J_xz", tru.J_xz), g("J_yz", tru.J_yz)),
                K_b_scale=g("K_b_scale", tru.K_b_scale),
                K_d_scale=g("K_d_scale", tru.K_d_scale),
            )
    except ConfigError as exc:
        raise ConfigError(
            f"campaign {campaign.name} sample {index}: {exc.field}", exc.value, f"{exc.allowed} (sampled {params})"
        ) from None

    d = sc.plant.dist
    changes: dict[str, Any] = {}
    if "motor_lag" in params:
        changes["tau_m"] = _f(params["motor_lag"])
    r_cm = np.array(d.r_cm, dtype=float)
    for i, ax in enumerate("xyz"):
        r_cm[i] = g(f"com_offset_{ax}", r_cm[i])
    changes["r_cm"] = _f(r_cm)
    changes["C_DA"] = _f(np.asarray(d.C_DA) * g("drag_scale", 1.0))
    az = math.radians(g("gust_azimuth_deg", 0.0))
    Rz = np.array([[math.cos(az), -math.sin(az), 0.0], [math.sin(az), math.cos(az), 0.0], [0.0, 0.0, 1.0]])
    V = np.asarray(d.gusts.V_m, dtype=float) @ Rz.T * g("gust_scale", 1.0)
    changes["gusts"] = replace(
        d.gusts,
        t0=_f(np.asarray(d.gusts.t0) + g("gust_time_shift", 0.0)),
        T=_f(np.asarray(d.gusts.T) * g("gust_duration_scale", 1.0)),
        V_m=_f(V),
    )
    changes["turbulence"] = replace(d.turbulence, a=_f(np.asarray(d.turbulence.a) * g("turbulence_scale", 1.0)))
    dist = replace(d, **changes)

    s = sc.spec.sensors
    bias = np.array(s.gyro_bias, dtype=float)
    for i, ax in enumerate("xyz"):
        bias[i] = g(f"gyro_bias_{ax}", bias[i])
    sensors = Sensors.make(
        sigma_p=g("sigma_p", s.sigma_p),
        sigma_v=g("sigma_v", s.sigma_v),
        sigma_R=math.radians(g("sigma_R_deg", s.sigma_R_deg)),
        sigma_gyro=g("sigma_gyro", s.sigma_gyro),
        gyro_bias=bias,
    )
    sensors = replace(sensors, noisy=campaign.noisy)  # one structure for the whole campaign
    plant = replace(sc.plant, params=true, dist=dist, sensors=sensors)
    choices = [name for name, _ in campaign.spec.sensing.items()]
    if choices:
        suite, estimator = campaign.variants[tuple(str(params[k]) for k in choices)]
        plant = replace(plant, suite=suite, estimator=estimator)

    x0 = sc.x0
    R0 = np.asarray(x0.R, dtype=float)
    if "att0_rotvec_x" in params:
        rv = np.array([params["att0_rotvec_x"], params["att0_rotvec_y"], params["att0_rotvec_z"]])
        R0 = R0 @ np.asarray(so3.exp(_f(rv)))
    omega = np.array(x0.omega, dtype=float)
    for i, ax in enumerate("xyz"):
        omega[i] = g(f"omega0_{ax}", omega[i])
    hover = model.hover_speed(sc.nominal if sc.kind == "attitude" else true)
    x = State(p=_f(x0.p), v=_f(x0.v), R=_f(R0), omega=_f(omega), Omega=_f(np.full(4, float(hover))))
    return plant, x


@dataclass(frozen=True)
class Chunk:
    """Inputs of one batch: stacked plants and initial states (leading axis N), noise seeds (N,) and the sampled
    values of each vehicle."""

    indices: np.ndarray
    plants: sim.Plant
    x0s: State
    seeds: np.ndarray
    params: list[dict[str, Any]]


def _stack(items: list[Any]) -> Any:
    return jax.tree_util.tree_map(lambda *a: jnp.asarray(np.stack([np.asarray(x) for x in a])), *items)


def build_chunk(campaign: Campaign, indices: Any) -> Chunk:
    """The batch of samples ``indices`` (any order, repeats allowed), all of one ``[sensing]`` choice (raises
    :class:`ValueError` otherwise: their plants are different structures)."""
    indices = np.asarray(indices, dtype=np.int64).reshape(-1)
    keys = {sensing_key(campaign.spec, int(i)) for i in indices}
    if len(keys) > 1:
        raise ValueError(f"samples of different [sensing] choices {sorted(keys)} cannot share one batch")
    params = [sample_parameters(campaign.spec, int(i)) for i in indices]
    vehicles = [build_vehicle(campaign, p, int(i)) for p, i in zip(params, indices, strict=True)]
    seeds = np.array([noise_seed(campaign.spec.seed, int(i)) for i in indices], dtype=np.uint32)
    return Chunk(
        indices=indices,
        plants=_stack([v[0] for v in vehicles]),
        x0s=_stack([v[1] for v in vehicles]),
        seeds=seeds,
        params=params,
    )
