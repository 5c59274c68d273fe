"""Geometry of SO(3): hat/vee, exponential and logarithm, Jacobians, projection, Euler angles.

Every function is pure JAX on a single element (a vector of shape ``(3,)`` or a matrix of shape ``(3, 3)``);
batch with :func:`jax.vmap`. All maps are robust at θ = 0 and θ = π and have finite gradients everywhere except
on the cut locus of :func:`log` (θ = π exactly), where the logarithm itself is set-valued.

Conventions (see ``docs/paper-errata.md`` E1, E3): rotation matrices map body → inertial, the hat map takes
R³ → so(3) (the paper's eq (10) writes "SO(3)"), and ``vee`` is its inverse, ``vee(hat(a)) = a``.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jax import Array

from quadctl._jax import small_max, small_sum

#: Below this angle [rad] Taylor expansions replace the closed forms (their error is far below float64 eps).
SMALL_ANGLE = 1e-4
#: Above this angle [rad] the axis of :func:`log` is taken from the symmetric part of R.
NEAR_PI_COS = -0.5

_I3 = np.eye(3)  # a host constant: jnp.eye compiles five small programs at import


def hat(w: Array) -> Array:
    """Skew matrix of ``w`` (eq (10)): ``hat(a) @ b == cross(a, b)``."""
    w = jnp.asarray(w)
    z = jnp.zeros_like(w[..., 0])
    return jnp.stack(
        [
            jnp.stack([z, -w[..., 2], w[..., 1]], -1),
            jnp.stack([w[..., 2], z, -w[..., 0]], -1),
            jnp.stack([-w[..., 1], w[..., 0], z], -1),
        ],
        -2,
    )


def vee(M: Array) -> Array:
    """Inverse of :func:`hat`: ``(M32, M13, M21)``. For a non-skew M this reads those three entries only."""
    return jnp.stack([M[..., 2, 1], M[..., 0, 2], M[..., 1, 0]], -1)


def skew_part(M: Array) -> Array:
    """``vee(½(M − Mᵀ))``: the vee of the skew-symmetric part of M."""
    return 0.5 * vee(M - jnp.swapaxes(M, -1, -2))


def _safe_norm(w: Array) -> tuple[Array, Array]:
    """Return (θ, θ²) with θ = ‖w‖, with a gradient that stays finite at w = 0."""
    theta2 = small_sum(w * w, axis=-1)
    safe = jnp.where(theta2 > SMALL_ANGLE**2, theta2, 1.0)
    theta = jnp.where(theta2 > SMALL_ANGLE**2, jnp.sqrt(safe), jnp.sqrt(theta2 + 1e-300))
    return theta, theta2


def exp(w: Array) -> Array:
    """Exponential map so(3) → SO(3) of the rotation vector ``w`` [rad] (Rodrigues)."""
    theta, theta2 = _safe_norm(w)
    small = theta2 < SMALL_ANGLE**2
    t = jnp.where(small, 1.0, theta)
    A = jnp.where(small, 1.0 - theta2 / 6.0, jnp.sin(t) / t)
    B = jnp.where(small, 0.5 - theta2 / 24.0, (1.0 - jnp.cos(t)) / (t * t))
    W = hat(w)
    return _I3 + A[..., None, None] * W + B[..., None, None] * (W @ W)


def _trace(R: Array) -> Array:
    return R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]


def angle(R: Array) -> Array:
    """Rotation angle θ ∈ [0, π] of R, computed as atan2(‖skew‖, cos) so it is accurate at 0 and π."""
    c = 0.5 * (_trace(R) - 1.0)
    s = skew_part(R)
    sn2 = small_sum(s * s, axis=-1)
    sn = jnp.sqrt(jnp.where(sn2 > 0, sn2, 1.0)) * (sn2 > 0)
    return jnp.arctan2(sn, c)


def log(R: Array) -> Array:
    """Logarithm SO(3) → R³ (rotation vector, ‖·‖ = θ ∈ [0, π]).

    Uses θ = atan2(‖½(R − Rᵀ)∨‖, (tr R − 1)/2). Far from π the vector is θ/sin θ · ½(R − Rᵀ)∨; near π the
    axis comes from the largest column of ``(R + Rᵀ)/2 − cos θ·I = (1 − cos θ) n nᵀ``, with its sign taken from
    the skew part (at θ = π exactly either sign is a valid logarithm).
    """
    c = jnp.clip(0.5 * (_trace(R) - 1.0), -1.0, 1.0)
    s = skew_part(R)
    theta = angle(R)
    small = theta < SMALL_ANGLE
    t = jnp.where(small, 1.0, theta)
    sin_t = jnp.sin(t)
    near_pi = c < NEAR_PI_COS
    # regular branch: θ / sin θ · s
    fac = jnp.where(small, 1.0 + theta * theta / 6.0, t / jnp.where(near_pi, 1.0, sin_t))
    w_regular = fac[..., None] * s
    # near-π branch: axis from the symmetric part
    Bm = 0.5 * (R + jnp.swapaxes(R, -1, -2)) - c[..., None, None] * _I3
    diag = jnp.diagonal(Bm, axis1=-2, axis2=-1)
    # column of the largest diagonal entry, by comparisons (an argmax is a slow reduction kernel under vmap)
    d0, d1, d2 = diag[..., 0], diag[..., 1], diag[..., 2]
    first = (d0 >= d1) & (d0 >= d2)
    second = ~first & (d1 >= d2)
    col = jnp.where(first[..., None], Bm[..., :, 0], jnp.where(second[..., None], Bm[..., :, 1], Bm[..., :, 2]))
    cn = jnp.sqrt(jnp.maximum(small_sum(col * col, axis=-1), 1e-300))
    n = col / cn[..., None]
    sign = jnp.where(small_sum(n * s, axis=-1) < 0.0, -1.0, 1.0)
    w_pi = (sign * theta)[..., None] * n
    return jnp.where(near_pi[..., None], w_pi, w_regular)


def right_jacobian(e: Array) -> Array:
    """Right Jacobian J_r(e) = I − (1 − cos θ)/θ² ê + (θ − sin θ)/θ³ ê² of SO(3).

    ``exp(e + δ) ≈ exp(e) exp(J_r(e) δ)``; bounded for all θ ≤ π (singular only at 2π).
    """
    theta, theta2 = _safe_norm(e)
    small = theta2 < SMALL_ANGLE**2
    t = jnp.where(small, 1.0, theta)
    a = jnp.where(small, 0.5 - theta2 / 24.0, (1.0 - jnp.cos(t)) / (t * t))
    b = jnp.where(small, 1.0 / 6.0 - theta2 / 120.0, (t - jnp.sin(t)) / (t * t * t))
    E = hat(e)
    return _I3 - a[..., None, None] * E + b[..., None, None] * (E @ E)


def right_jacobian_inv(e: Array) -> Array:
    """Inverse right Jacobian J_r⁻¹(e) = I + ½ ê + (1/θ² − cot(θ/2)/(2θ)) ê², finite for θ ≤ π."""
    theta, theta2 = _safe_norm(e)
    small = theta2 < SMALL_ANGLE**2
    t = jnp.where(small, 1.0, theta)
    half = 0.5 * t
    c = jnp.where(small, 1.0 / 12.0 + theta2 / 720.0, 1.0 / (t * t) - jnp.cos(half) / (2.0 * t * jnp.sin(half)))
    E = hat(e)
    return _I3 + 0.5 * E + c[..., None, None] * (E @ E)


def geodesic_angle(R1: Array, R2: Array) -> Array:
    """Geodesic distance θ = ‖log(R1ᵀ R2)‖ ∈ [0, π] [rad]."""
    return angle(jnp.swapaxes(R1, -1, -2) @ R2)


def project(M: Array) -> Array:
    """Nearest rotation to M in the Frobenius norm (polar factor ``U Vᵀ`` with det fixed to +1)."""
    U, _, Vt = jnp.linalg.svd(M)
    d = jnp.sign(jnp.linalg.det(U @ Vt))
    D = jnp.ones(M.shape[:-1]).at[..., -1].set(d)
    return (U * D[..., None, :]) @ Vt


def orthonormalize(R: Array) -> Array:
    """One Newton-Schulz step toward the polar factor: ``R (3I − RᵀR)/2``.

    Quadratically convergent for an R that is already close to SO(3) (after one integration step the error is
    O(dt⁵)), and much cheaper than :func:`project`. The simulator applies it after every RK4 step.
    """
    return 0.5 * R @ (3.0 * _I3 - jnp.swapaxes(R, -1, -2) @ R)


def orthogonality_error(R: Array) -> Array:
    """max |RᵀR − I| (element-wise), the distance from O(3) used by the simulator's SO(3) check."""
    D = jnp.abs(jnp.swapaxes(R, -1, -2) @ R - _I3)
    return small_max(D.reshape(*D.shape[:-2], 9), axis=-1)


def rot_x(a: Array) -> Array:
    """Rotation by ``a`` [rad] about x."""
    return exp(jnp.stack([a, 0.0 * a, 0.0 * a], -1))


def rot_y(a: Array) -> Array:
    """Rotation by ``a`` [rad] about y."""
    return exp(jnp.stack([0.0 * a, a, 0.0 * a], -1))


def rot_z(a: Array) -> Array:
    """Rotation by ``a`` [rad] about z."""
    return exp(jnp.stack([0.0 * a, 0.0 * a, a], -1))


def from_euler_zyx(phi: Array, theta: Array, psi: Array) -> Array:
    """R = Rz(ψ) Ry(θ) Rx(φ) from roll φ, pitch θ, yaw ψ [rad]."""
    return rot_z(psi) @ rot_y(theta) @ rot_x(phi)


def euler_zyx(R: Array) -> Array:
    """ZYX Euler angles (φ, θ, ψ) [rad] of R = Rz(ψ)Ry(θ)Rx(φ), for plotting; θ ∈ [−π/2, π/2]."""
    phi = jnp.arctan2(R[..., 2, 1], R[..., 2, 2])
    theta = -jnp.arcsin(jnp.clip(R[..., 2, 0], -1.0, 1.0))
    psi = jnp.arctan2(R[..., 1, 0], R[..., 0, 0])
    return jnp.stack([phi, theta, psi], -1)


def wrap_angle(a: Array) -> Array:
    """Wrap an angle [rad] to (−π, π]."""
    return jnp.pi - jnp.mod(jnp.pi - a, 2.0 * jnp.pi)


def quat_from_matrix(R: Array) -> Array:
    """Unit quaternion (w, x, y, z) with w ≥ 0 of R (Shepperd's method, robust for every R)."""
    tr = jnp.trace(R, axis1=-2, axis2=-1)
    cands = jnp.stack(
        [
            jnp.stack(
                [
                    1 + tr,
                    R[..., 2, 1] - R[..., 1, 2],
                    R[..., 0, 2] - R[..., 2, 0],
                    R[..., 1, 0] - R[..., 0, 1],
                ],
                -1,
            ),
            jnp.stack(
                [
                    R[..., 2, 1] - R[..., 1, 2],
                    1 + 2 * R[..., 0, 0] - tr,
                    R[..., 0, 1] + R[..., 1, 0],
                    R[..., 0, 2] + R[..., 2, 0],
                ],
                -1,
            ),
            jnp.stack(
                [
                    R[..., 0, 2] - R[..., 2, 0],
                    R[..., 0, 1] + R[..., 1, 0],
                    1 + 2 * R[..., 1, 1] - tr,
                    R[..., 1, 2] + R[..., 2, 1],
                ],
                -1,
            ),
            jnp.stack(
                [
                    R[..., 1, 0] - R[..., 0, 1],
                    R[..., 0, 2] + R[..., 2, 0],
                    R[..., 1, 2] + R[..., 2, 1],
                    1 + 2 * R[..., 2, 2] - tr,
                ],
                -1,
            ),
        ],
        -2,
    )
    pivots = jnp.stack([tr, R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]], -1)
    k = jnp.argmax(pivots, axis=-1)
    q = jnp.take_along_axis(cands, k[..., None, None], axis=-2)[..., 0, :]
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    return q * jnp.where(q[..., :1] < 0, -1.0, 1.0)


def matrix_from_quat(q: Array) -> Array:
    """Rotation matrix of the quaternion (w, x, y, z); q need not be normalised."""
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def quat_mul(a: Array, b: Array) -> Array:
    """Hamilton product a ⊗ b of quaternions (w, x, y, z): ``matrix_from_quat(a ⊗ b) = R(a) R(b)``."""
    aw, av = a[..., :1], a[..., 1:]
    bw, bv = b[..., :1], b[..., 1:]
    dot = small_sum(av * bv, axis=-1)[..., None]
    return jnp.concatenate([aw * bw - dot, aw * bv + bw * av + jnp.cross(av, bv)], -1)
