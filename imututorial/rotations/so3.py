"""Rotation-matrix (SO(3)) array functions: skew matrices, exponential and logarithm maps.

Matrices are ``(..., 3, 3)`` with ``v_a = R_ab @ v_b`` (the convention of
:func:`imututorial.rotations.quaternion.matrix_from_quat`); rotation vectors are ``(..., 3)`` in
rad. All functions broadcast over leading dimensions and never modify their inputs.
"""

from __future__ import annotations

import numpy as np

from imututorial.rotations import quaternion

__all__ = ["exp_so3", "is_rotation", "log_so3", "skew", "vee"]

#: Below this angle (rad) :func:`exp_so3` uses the Taylor series of its coefficients.
_SMALL_ANGLE = 1e-6


def skew(v: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrices ``[v×]`` (..., 3, 3) with ``[v×] u = v × u`` for ``v`` (..., 3)."""
    v = np.asarray(v, dtype=float)
    if v.shape[-1:] != (3,):
        raise ValueError(f"expected vectors of shape (..., 3), got {v.shape}")
    x, y, z = np.moveaxis(v, -1, 0)
    o = np.zeros_like(x)
    return np.stack(
        [np.stack([o, -z, y], -1), np.stack([z, o, -x], -1), np.stack([-y, x, o], -1)], axis=-2
    )


def vee(S: np.ndarray) -> np.ndarray:
    """Inverse of :func:`skew`: the vectors (..., 3) of matrices ``S`` (..., 3, 3).

    Uses the skew-symmetric part ``(S - Sᵀ)/2``, so a not exactly skew input is projected.
    """
    S = np.asarray(S, dtype=float)
    if S.shape[-2:] != (3, 3):
        raise ValueError(f"expected matrices of shape (..., 3, 3), got {S.shape}")
    return 0.5 * np.stack(
        [S[..., 2, 1] - S[..., 1, 2], S[..., 0, 2] - S[..., 2, 0], S[..., 1, 0] - S[..., 0, 1]],
        axis=-1,
    )


def exp_so3(v: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of rotation vectors ``v`` (..., 3, rad): Rodrigues' formula.

    ``R = I + (sin θ/θ) [v×] + ((1 - cos θ)/θ²) [v×]²`` with ``θ = |v|`` (Taylor series of the
    coefficients below 1e-6 rad). Equals ``matrix_from_quat(quaternion.exp(v))``.
    """
    v = np.asarray(v, dtype=float)
    K = skew(v)
    theta = np.linalg.norm(v, axis=-1)[..., None, None]
    small = theta < _SMALL_ANGLE
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    return np.eye(3) + a * K + b * (K @ K)


def log_so3(R: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3, rad, angle in ``[0, π]``) of rotation matrices ``R`` (..., 3, 3).

    Inverse of :func:`exp_so3`. Goes through the quaternion (Shepperd's method, then
    ``atan2``), which stays accurate near 0 and near π where the ``arccos``/``vee`` formula
    is ill-conditioned. At exactly π the sign of the axis is arbitrary.
    """
    return quaternion.log(quaternion.from_matrix(R))


def is_rotation(R: np.ndarray, atol: float = 1e-9) -> np.ndarray:
    """Whether each ``R`` (..., 3, 3) is a proper rotation: ``RᵀR = I`` and ``det R = +1``.

    Both within ``atol`` (absolute, per entry). Returns a bool array of shape ``(...)``; a
    non-finite matrix is not a rotation.
    """
    R = np.asarray(R, dtype=float)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"expected matrices of shape (..., 3, 3), got {R.shape}")
    finite = np.all(np.isfinite(R), axis=(-2, -1))
    Rf = np.where(finite[..., None, None], R, np.eye(3))
    orth = np.all(np.abs(np.swapaxes(Rf, -1, -2) @ Rf - np.eye(3)) <= atol, axis=(-2, -1))
    det = np.abs(np.linalg.det(Rf) - 1.0) <= atol
    return finite & orth & det
