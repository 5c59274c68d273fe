"""Reference trajectories: the paper's mission (take-off, hover, figure-8, landing) and attitude pulse trains.

A trajectory is a small pytree with ``__call__(t) -> Reference``. Position trajectories are written as a position
function p_d(t) only; velocity and acceleration come from forward-mode differentiation, so the feed-forward a_d is
exactly the second derivative of what is tracked. Velocity blends use the smoothstep S(x) = 3x² − 2x³, so v_d is C¹
and a_d is continuous (controller-spec §5.1).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from quadctl import so3
from quadctl._jax import host_array, pytree_dataclass, static


@pytree_dataclass
class Reference:
    """What a controller is asked to track at one instant.

    Position mode: p_d [m], v_d [m/s], a_d [m/s²] and heading ψ_d [rad]. Attitude-only mode
    (``attitude_only=True``, the Table-4 test and the testbed): the attitude command R_c and its body rate
    ω_c [rad/s]; the collective is the nominal hover thrust.
    """

    p: Array
    v: Array
    a: Array
    psi: Array
    R: Array
    omega: Array
    attitude_only: bool = static(False)

    @staticmethod
    def hold(p: Array, psi: float = 0.0) -> Reference:
        return Reference(
            p=jnp.asarray(p, dtype=float),
            v=jnp.zeros(3),
            a=jnp.zeros(3),
            psi=jnp.asarray(psi),
            R=so3.rot_z(jnp.asarray(psi, dtype=float)),
            omega=jnp.zeros(3),
        )


def _P(x: Array) -> Array:
    """∫₀ˣ S, with S the clipped smoothstep: 0 for x < 0, x³ − x⁴/2 on [0, 1], x − ½ beyond."""
    # piecewise by `where`, not clip/maximum: their derivatives split 0.5/0.5 at a tie, which made v_d and a_d
    # wrong exactly at the blend end points under jit(vmap(jvp))
    return jnp.where(x <= 0.0, 0.0, jnp.where(x >= 1.0, x - 0.5, x**3 - 0.5 * x**4))


def blended_ramp(t: Array, t_a: Array, t_b: Array, T_b: Array) -> Array:
    """A 0 → 1 transition on [t_a, t_b] at constant rate between smoothstep velocity blends of length T_b."""
    V = 1.0 / (t_b - t_a - T_b)
    return V * T_b * (_P((t - t_a) / T_b) - _P((t - (t_b - T_b)) / T_b))


@pytree_dataclass
class Mission:
    """The paper's mission (Figs 3–7, controller-spec §5.1).

    Ground until ``t_takeoff``; climb to ``altitude`` at ``v_takeoff``; hover; ``loops`` figure-8 loops
    x = A_x sin σ, y = A_y sin 2σ from ``t_path`` to ``t_path_end``; hover; descend at ``v_landing`` from
    ``t_landing``; on the ground until ``duration``. Heading ψ_d = ``psi``.
    """

    altitude: Array
    t_takeoff: Array
    v_takeoff: Array
    t_path: Array
    t_path_end: Array
    loops: Array
    A_x: Array
    A_y: Array
    t_landing: Array
    v_landing: Array
    blend: Array
    path_blend: Array
    psi: Array
    duration: float = static(62.0)

    @staticmethod
    def paper() -> Mission:
        f = host_array
        return Mission(
            altitude=f(5.0),
            t_takeoff=f(1.0),
            v_takeoff=f(1.0),
            t_path=f(16.0),
            t_path_end=f(46.0),
            loops=f(2.0),
            A_x=f(3.0),
            A_y=f(1.5),
            t_landing=f(50.0),
            v_landing=f(0.5),
            blend=f(0.5),
            path_blend=f(3.0),
            psi=f(0.0),
            duration=62.0,
        )

    def t_takeoff_end(self) -> Array:
        return self.t_takeoff + self.altitude / self.v_takeoff + self.blend

    def t_landing_end(self) -> Array:
        return self.t_landing + self.altitude / self.v_landing + self.blend

    def phases(self) -> list[tuple[str, float, float]]:
        """(name, start, end) of each phase, for per-phase metrics (on the host: on device arrays each sum would
        compile a small program)."""
        f, m = float, jax.tree_util.tree_map(np.asarray, self)
        return [
            ("ground", 0.0, f(m.t_takeoff)),
            ("takeoff", f(m.t_takeoff), f(m.t_takeoff_end())),
            ("hover", f(m.t_takeoff_end()), f(m.t_path)),
            ("path", f(m.t_path), f(m.t_path_end)),
            ("hover2", f(m.t_path_end), f(m.t_landing)),
            ("landing", f(m.t_landing), f(m.t_landing_end())),
            ("post", f(m.t_landing_end()), f(m.duration)),
        ]

    def position(self, t: Array) -> Array:
        z = self.altitude * (
            blended_ramp(t, self.t_takeoff, self.t_takeoff_end(), self.blend)
            - blended_ramp(t, self.t_landing, self.t_landing_end(), self.blend)
        )
        sigma = 2.0 * jnp.pi * self.loops * blended_ramp(t, self.t_path, self.t_path_end, self.path_blend)
        return jnp.stack([self.A_x * jnp.sin(sigma), self.A_y * jnp.sin(2.0 * sigma), z])

    def __call__(self, t: Array) -> Reference:
        return position_reference(self.position, t, self.psi)


def position_reference(position, t: Array, psi: Array) -> Reference:
    """Reference from a position function p_d(t): v_d and a_d by forward-mode differentiation."""
    t = jnp.asarray(t, dtype=float)

    def pv(tt: Array) -> tuple[Array, Array]:
        return jax.jvp(position, (tt,), (jnp.ones_like(tt),))

    (p, v), (_, a) = jax.jvp(pv, (t,), (jnp.ones_like(t),))
    return Reference(p=p, v=v, a=a, psi=jnp.asarray(psi, dtype=float), R=so3.rot_z(psi), omega=jnp.zeros(3))


@pytree_dataclass
class Hover:
    """Hold a point with heading ψ for ``duration`` seconds."""

    point: Array
    psi: Array
    duration: float = static(10.0)

    def phases(self) -> list[tuple[str, float, float]]:
        return [("hover", 0.0, self.duration)]

    def __call__(self, t: Array) -> Reference:
        return Reference.hold(self.point, self.psi)


def square_wave(t: Array, amplitude: Array, half_period: Array, start: Array) -> Array:
    """0 before ``start``, then +amplitude, switching sign every ``half_period`` seconds."""
    n = jnp.floor((t - start) / half_period)
    sign = 1.0 - 2.0 * jnp.mod(n, 2.0)
    return jnp.where(t >= start, amplitude * sign, 0.0)


@pytree_dataclass
class AttitudePulses:
    """Attitude-only pulse trains R_c = Rz(ψ_c) Ry(θ_c) Rx(φ_c) (Table 4 and the testbed, spec §5.2–5.3).

    Each of roll, pitch, yaw is a square wave with its amplitude [rad], half period [s] and start time [s].
    The position is held at ``point``.
    """

    amplitude: Array  # (3,) roll, pitch, yaw [rad]
    half_period: Array  # (3,) [s]
    start: Array  # (3,) [s]
    point: Array
    duration: float = static(24.5)

    @staticmethod
    def table4(A: float, duration: float = 24.5) -> AttitudePulses:
        """Roll ±A every 2 s from 0.5 s, yaw ±A every 4 s from 1.5 s, no pitch (spec §5.2)."""
        f = host_array
        return AttitudePulses(
            amplitude=f([A, 0.0, A]),
            half_period=f([2.0, 1.0, 4.0]),
            start=f([0.5, 1e9, 1.5]),
            point=f([0.0, 0.0, 0.0]),
            duration=duration,
        )

    def phases(self) -> list[tuple[str, float, float]]:
        return [("all", 0.0, self.duration)]

    def euler(self, t: Array) -> Array:
        return square_wave(t, self.amplitude, self.half_period, self.start)

    def __call__(self, t: Array) -> Reference:
        e = self.euler(t)
        return Reference(
            p=self.point,
            v=jnp.zeros(3),
            a=jnp.zeros(3),
            psi=e[2],
            R=so3.from_euler_zyx(e[0], e[1], e[2]),
            omega=jnp.zeros(3),
            attitude_only=True,
        )
