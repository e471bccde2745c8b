"""Quaternion array functions, ``(..., 4)`` scalar-first, Hamilton product.

See :mod:`imututorial.conventions` for the frame convention (``q_ab`` maps *b* to *a*).
All functions broadcast over leading dimensions and never modify their inputs.

Rotation vectors (:func:`exp`, :func:`log`) are ``(..., 3)`` in rad, axis times angle.
Kinematics use the **body-frame** angular velocity of ``q = q_wb`` (what a gyroscope measures):
``q̇ = ½ q ⊗ (0, ω_b)`` (:func:`omega_matrix`, :func:`derivative`, :func:`integrate`); the
world-frame form ``q̇ = ½ (0, ω_w) ⊗ q`` is :func:`omega_matrix_left`.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "angle_between",
    "canonical",
    "conjugate",
    "derivative",
    "exp",
    "from_matrix",
    "identity",
    "integrate",
    "integrate_sequence",
    "log",
    "matrix_from_quat",
    "multiply",
    "normalize",
    "omega_matrix",
    "omega_matrix_left",
    "random",
    "rotate",
    "slerp",
]


def multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product ``p ⊗ q`` (so ``q_ac = multiply(q_ab, q_bc)``)."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def conjugate(q: np.ndarray) -> np.ndarray:
    """Conjugate ``(w, -x, -y, -z)``: the inverse rotation of a unit quaternion."""
    q = np.array(q, dtype=float)
    q[..., 1:] *= -1.0
    return q


def normalize(q: np.ndarray) -> np.ndarray:
    """Scale to unit norm; raises ``ValueError`` for a zero quaternion."""
    q = np.asarray(q, dtype=float)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n == 0) or not np.all(np.isfinite(n)):
        raise ValueError("cannot normalise a zero or non-finite quaternion")
    return q / n


def matrix_from_quat(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of unit quaternions: ``v_a = R(q_ab) @ v_b``."""
    w, x, y, z = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q``: ``q ⊗ v ⊗ q*``."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    u = q[..., 1:]
    w = q[..., :1]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


# --- construction, exponential map, conversions -------------------------------------------

#: Below this rotation angle (rad) exp/log use their Taylor series (avoids 0/0).
_SMALL_ANGLE = 1e-6


def identity(shape: int | tuple[int, ...] = ()) -> np.ndarray:
    """Identity quaternions ``(1, 0, 0, 0)`` of shape ``(*shape, 4)``."""
    shape = (shape,) if isinstance(shape, int | np.integer) else tuple(shape)
    q = np.zeros((*shape, 4))
    q[..., 0] = 1.0
    return q


def exp(v: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` of rotation vectors ``v`` (..., 3), rad.

    ``exp(v) = (cos(θ/2), sin(θ/2) v/θ)`` with ``θ = |v|``: the rotation by ``θ`` about ``v/θ``
    (the quaternion exponential of ``(0, v/2)``). Exact at ``v = 0`` (Taylor series below
    1e-6 rad). Same convention as scipy's ``Rotation.from_rotvec``.
    """
    v = np.asarray(v, dtype=float)
    if v.shape[-1:] != (3,):
        raise ValueError(f"expected rotation vectors of shape (..., 3), got {v.shape}")
    theta = np.linalg.norm(v, axis=-1, keepdims=True)
    small = theta < _SMALL_ANGLE
    safe = np.where(small, 1.0, theta)
    # sin(θ/2)/θ, with its series 1/2 - θ²/48 for tiny angles
    k = np.where(small, 0.5 - theta**2 / 48.0, np.sin(0.5 * safe) / safe)
    return np.concatenate([np.cos(0.5 * theta), k * v], axis=-1)


def log(q: np.ndarray) -> np.ndarray:
    """Rotation vectors ``(..., 3)`` (rad) of quaternions ``q`` (..., 4); inverse of :func:`exp`.

    Returns the **shortest** rotation vector (angle in ``[0, π]``), so ``log(q) == log(-q)``.
    Scale-invariant (``q`` need not be exactly unit).
    """
    q = canonical(q)
    w = q[..., :1]
    u = q[..., 1:]
    n = np.linalg.norm(u, axis=-1, keepdims=True)
    small = n < _SMALL_ANGLE * np.abs(w)
    safe_n = np.where(small, 1.0, n)
    safe_w = np.where(small, w, 1.0)
    # θ/|u| with θ = 2 atan2(|u|, w); series 2/w (1 - (|u|/w)²/3) for tiny angles
    k = np.where(
        small, 2.0 / safe_w * (1.0 - (n / safe_w) ** 2 / 3.0), 2.0 * np.arctan2(n, w) / safe_n
    )
    return k * u


def from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)``, ``w ≥ 0``, of rotation matrices ``R`` (..., 3, 3).

    Inverse of :func:`matrix_from_quat` (``v_a = R(q_ab) v_b``). Shepperd's method: each
    matrix uses the largest of ``4w², 4x², 4y², 4z²`` as pivot, which keeps the division well
    conditioned for every angle (including 180°). ``R`` must be a rotation (not checked; use
    :func:`imututorial.rotations.so3.is_rotation`); the result is normalised.
    """
    R = np.asarray(R, dtype=float)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"expected matrices of shape (..., 3, 3), got {R.shape}")
    r00, r11, r22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = r00 + r11 + r22
    # candidates, one per pivot; row i is 4·q_i·q with q_i the pivot component
    d = np.stack(
        [
            np.stack(
                [
                    1 + tr,
                    R[..., 2, 1] - R[..., 1, 2],
                    R[..., 0, 2] - R[..., 2, 0],
                    R[..., 1, 0] - R[..., 0, 1],
                ],
                -1,
            ),
            np.stack(
                [
                    R[..., 2, 1] - R[..., 1, 2],
                    1 + r00 - r11 - r22,
                    R[..., 0, 1] + R[..., 1, 0],
                    R[..., 0, 2] + R[..., 2, 0],
                ],
                -1,
            ),
            np.stack(
                [
                    R[..., 0, 2] - R[..., 2, 0],
                    R[..., 0, 1] + R[..., 1, 0],
                    1 - r00 + r11 - r22,
                    R[..., 1, 2] + R[..., 2, 1],
                ],
                -1,
            ),
            np.stack(
                [
                    R[..., 1, 0] - R[..., 0, 1],
                    R[..., 0, 2] + R[..., 2, 0],
                    R[..., 1, 2] + R[..., 2, 1],
                    1 - r00 - r11 + r22,
                ],
                -1,
            ),
        ],
        axis=-2,
    )  # (..., 4, 4)
    pivot = np.argmax(np.stack([tr, r00, r11, r22], -1), axis=-1)
    q = np.take_along_axis(d, pivot[..., None, None], axis=-2)[..., 0, :]
    return canonical(normalize(q))


def canonical(q: np.ndarray) -> np.ndarray:
    """The same rotations with ``w ≥ 0`` (``-q`` where ``w < 0``; ``w = 0`` is left as is)."""
    q = np.asarray(q, dtype=float)
    return np.where(q[..., :1] < 0, -q, q)


def angle_between(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Rotation angle (rad, in ``[0, π]``) of ``p* ⊗ q``: the geodesic distance of ``p`` and ``q``.

    Sign-invariant (``angle_between(p, -q) == angle_between(p, q)``); computed with ``atan2``,
    so it is accurate for tiny angles too.
    """
    d = multiply(conjugate(p), q)
    return 2.0 * np.arctan2(np.linalg.norm(d[..., 1:], axis=-1), np.abs(d[..., 0]))


def random(n: int | tuple[int, ...], rng: np.random.Generator | int | None = None) -> np.ndarray:
    """Uniformly distributed random unit quaternions of shape ``(*n, 4)``, both signs of ``w``.

    ``rng`` is a ``numpy.random.Generator`` or a seed for ``numpy.random.default_rng``.
    """
    rng = np.random.default_rng(rng)
    shape = (n,) if isinstance(n, int | np.integer) else tuple(n)
    return normalize(rng.normal(size=(*shape, 4)))  # isotropic Gaussian ⇒ uniform on S³


def slerp(p: np.ndarray, q: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Spherical linear interpolation ``p ⊗ exp(t · log(p* ⊗ q))`` along the shortest arc.

    ``p``, ``q`` (..., 4) and ``t`` (...) broadcast; ``t = 0`` gives ``p``, ``t = 1`` gives ``q``
    or ``-q`` (whichever is nearer to ``p``). ``t`` outside ``[0, 1]`` extrapolates.
    """
    t = np.asarray(t, dtype=float)[..., None]
    return multiply(p, exp(t * log(multiply(conjugate(p), q))))


# --- kinematics -------------------------------------------------------------------------


def omega_matrix(w: np.ndarray) -> np.ndarray:
    """The 4×4 matrices ``Ω(ω)`` (..., 4, 4) with ``q̇ = ½ Ω(ω) q = ½ q ⊗ (0, ω)``.

    Parameters
    ----------
    w
        Angular velocity (..., 3), rad/s, in the **body** frame *b* of ``q = q_wb`` (what a
        gyroscope on the body measures).

    Notes
    -----
    ``Ω(ω) = [[0, -ωᵀ], [ω, -[ω×]]]`` in ``(w, x, y, z)`` order: the right-multiplication
    matrix of the pure quaternion ``(0, ω)``. ``Ω(ω)² = -|ω|² I``, hence the closed form of
    :func:`integrate`. For a world-frame rate use :func:`omega_matrix_left`.
    """
    return _pure_product_matrix(w, sign=-1.0)


def omega_matrix_left(w: np.ndarray) -> np.ndarray:
    """The 4×4 matrices ``Ω_L(ω)`` with ``q̇ = ½ Ω_L(ω) q = ½ (0, ω) ⊗ q``.

    Here ``ω`` (..., 3, rad/s) is the angular velocity in the **world** frame *w* of
    ``q = q_wb`` (``ω_w = R(q) ω_b``). ``Ω_L(ω) = [[0, -ωᵀ], [ω, +[ω×]]]``. This is also the form
    of the authors' methods 2/3, whose Shuster quaternion is our conjugate and who feed ``-ω``.
    """
    return _pure_product_matrix(w, sign=1.0)


def _pure_product_matrix(w: np.ndarray, sign: float) -> np.ndarray:
    w = np.asarray(w, dtype=float)
    if w.shape[-1:] != (3,):
        raise ValueError(f"expected angular velocities of shape (..., 3), got {w.shape}")
    x, y, z = np.moveaxis(w, -1, 0)
    o = np.zeros_like(x)
    s = sign
    return np.stack(
        [
            np.stack([o, -x, -y, -z], -1),
            np.stack([x, o, -s * z, s * y], -1),
            np.stack([y, s * z, o, -s * x], -1),
            np.stack([z, -s * y, s * x, o], -1),
        ],
        axis=-2,
    )


def derivative(q: np.ndarray, w_body: np.ndarray) -> np.ndarray:
    """Time derivative ``q̇ = ½ q ⊗ (0, ω_b)`` (..., 4), 1/s, of ``q = q_wb``.

    ``w_body`` (..., 3) is the body-frame angular velocity in rad/s (gyroscope frame).
    """
    w_body = np.asarray(w_body, dtype=float)
    pure = np.concatenate([np.zeros_like(w_body[..., :1]), w_body], axis=-1)
    return 0.5 * multiply(q, pure)


def integrate(q: np.ndarray, w_body: np.ndarray, dt: np.ndarray | float) -> np.ndarray:
    """Orientation after a time ``dt`` at constant body rate: ``q ⊗ exp(ω_b dt)``, renormalised.

    Exact (no Euler or Taylor truncation) for ``ω_b`` constant over ``dt``. ``q`` (..., 4),
    ``w_body`` (..., 3) in rad/s in the body frame, ``dt`` (...) in s; all broadcast.
    """
    dt = np.asarray(dt, dtype=float)[..., None]
    return normalize(multiply(q, exp(np.asarray(w_body, dtype=float) * dt)))


def integrate_sequence(q0: np.ndarray, w_body: np.ndarray, dt: np.ndarray | float) -> np.ndarray:
    """Orientations ``(..., n, 4)`` from integrating ``n`` gyroscope samples (zero-order hold).

    Row ``k`` is the orientation at sample ``k``: ``q_k = q0 ⊗ exp(ω_0 dt_0) ⊗ … ⊗
    exp(ω_{k-1} dt_{k-1})``, i.e. ``ω_k`` is held constant from sample ``k`` to ``k + 1``.
    Row 0 is ``q0``; the last rate ``ω_{n-1}`` is not used.

    Parameters
    ----------
    q0
        Initial orientation ``q_wb`` (..., 4).
    w_body
        Body-frame angular velocity (..., n, 3), rad/s.
    dt
        Sample period in s: a scalar, or (..., n) per sample (``dt[k]`` goes with ``ω_k``).

    Notes
    -----
    Exact for piecewise-constant rates. The running product is computed as a parallel prefix
    scan (``log₂ n`` vectorised products) and renormalised, not as a Python loop.
    """
    w_body = np.asarray(w_body, dtype=float)
    if w_body.ndim < 2 or w_body.shape[-1] != 3:
        raise ValueError(f"expected angular velocities of shape (..., n, 3), got {w_body.shape}")
    q0 = np.asarray(q0, dtype=float)
    dt = np.broadcast_to(np.asarray(dt, dtype=float), w_body.shape[:-1])
    steps = exp(w_body[..., :-1, :] * dt[..., :-1, None])
    lead = np.broadcast_shapes(q0.shape[:-1], steps.shape[:-2])
    a = np.concatenate(
        [
            np.broadcast_to(q0[..., None, :], (*lead, 1, 4)),
            np.broadcast_to(steps, (*lead, *steps.shape[-2:])),
        ],
        axis=-2,
    )
    n = a.shape[-2]
    shift = 1
    while shift < n:  # Hillis–Steele inclusive scan: a[k] ← a[k - shift] ⊗ a[k]
        a = np.concatenate([a[..., :shift, :], multiply(a[..., :-shift, :], a[..., shift:, :])], -2)
        shift *= 2
    return normalize(a)
