"""Kernels the fast engines share: numba copies of library helpers and filterpy's KF steps.

Every function here copies one original (named in its docstring) and
``tests/test_fast_kernels.py`` checks that the two agree. Arrays are C-contiguous float64;
vectors are 1-D (filterpy's column vectors become 1-D arrays).
"""

from __future__ import annotations

import numba
import numpy as np

#: numba options of every fast kernel: compiled once, cached on disk, IEEE arithmetic
#: (no fastmath, so results match the numpy originals to rounding).
JIT = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}
njit = numba.njit(**JIT)


@njit
def qmul(p, q):
    """Hamilton product ``p ⊗ q`` — copy of :func:`imututorial.quaternion.multiply`."""
    pw, px, py, pz = p[0], p[1], p[2], p[3]
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    out = np.empty(4)
    out[0] = pw * qw - px * qx - py * qy - pz * qz
    out[1] = pw * qx + px * qw + py * qz - pz * qy
    out[2] = pw * qy - px * qz + py * qw + pz * qx
    out[3] = pw * qz + px * qy - py * qx + pz * qw
    return out


@njit
def qconj(q):
    """Conjugate — copy of :func:`imututorial.quaternion.conjugate`."""
    out = np.empty(4)
    out[0] = q[0]
    out[1] = -q[1]
    out[2] = -q[2]
    out[3] = -q[3]
    return out


@njit
def qnormalize(q):
    """Unit quaternion ``q / |q|`` — copy of :func:`imututorial.quaternion.normalize`."""
    return q / np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])


@njit
def qmatrix(q):
    """Rotation matrix — copy of :func:`imututorial.quaternion.matrix_from_quat`."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    R = np.empty((3, 3))
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - w * z)
    R[0, 2] = 2.0 * (x * z + w * y)
    R[1, 0] = 2.0 * (x * y + w * z)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - w * x)
    R[2, 0] = 2.0 * (x * z - w * y)
    R[2, 1] = 2.0 * (y * z + w * x)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return R


@njit
def skew(v):
    """Cross-product matrix ``[v]×`` — copy of :func:`imututorial.so3.skew`."""
    S = np.zeros((3, 3))
    S[0, 1] = -v[2]
    S[0, 2] = v[1]
    S[1, 0] = v[2]
    S[1, 2] = -v[0]
    S[2, 0] = -v[1]
    S[2, 1] = v[0]
    return S


@njit
def kf_predict(x, P, F, Q):
    """``x ← F x``, ``P ← F P Fᵀ + Q`` — filterpy ``KalmanFilter.predict`` (α² = 1, no control)."""
    return F @ x, (F @ P) @ F.T + Q


@njit
def kf_update(x, P, z, H, R, hx):
    """Joseph-form update with predicted measurement ``hx`` — filterpy ``KalmanFilter.update``
    (``hx = H x``) and ``ExtendedKalmanFilter.update`` (``hx = h(x)``), same operation order.

    Returns ``(x, P, y, S)``: the posterior, the innovation and its covariance.
    """
    PHT = P @ H.T
    S = H @ PHT + R
    SI = np.linalg.inv(S)
    K = PHT @ SI
    y = z - hx
    x = x + K @ y
    I_KH = np.eye(x.shape[0]) - K @ H
    P = (I_KH @ P) @ I_KH.T + (K @ R) @ K.T
    return x, P, y, S


@njit
def qrotate(q, v):
    """Rotate ``v`` by unit ``q`` — copy of :func:`imututorial.quaternion.rotate`."""
    u = q[1:]
    t = 2.0 * np.cross(u, v)
    return v + q[0] * t + np.cross(u, t)
