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


# --- QUEST's eigen-solver and the aiding (imututorial.attitude, methods.aiding) ------------


@njit
def eigh4(K):
    """Eigenvalues (ascending) and eigenvectors (columns) of a symmetric 4×4 matrix by cyclic
    Jacobi rotations — ``numpy.linalg.eigh`` of QUEST's Davenport matrices (eigenvectors equal
    up to sign, to rounding over the eigenvalue gap; about 0.6 µs against numpy's 3 µs).

    A rotation is skipped once its off-diagonal entry is below ``1e-18`` times the Frobenius
    norm of ``K`` (it could only move the eigenvectors by that over the gap)."""
    A = K.copy()
    V = np.eye(4)
    fro = 0.0
    for i in range(4):
        for j in range(4):
            fro += K[i, j] * K[i, j]
    tiny = 1e-18 * np.sqrt(fro)
    for _ in range(50):
        rotated = False
        for p in range(3):
            for q in range(p + 1, 4):
                apq = A[p, q]
                if abs(apq) <= tiny:
                    continue
                rotated = True
                theta = (A[q, q] - A[p, p]) / (2.0 * apq)
                t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / np.sqrt(t * t + 1.0)
                s = t * c
                tau = s / (1.0 + c)
                A[p, p] -= t * apq
                A[q, q] += t * apq
                A[p, q] = 0.0
                A[q, p] = 0.0
                for r in range(4):
                    if r != p and r != q:
                        arp, arq = A[r, p], A[r, q]
                        A[r, p] = arp - s * (arq + arp * tau)
                        A[p, r] = A[r, p]
                        A[r, q] = arq + s * (arp - arq * tau)
                        A[q, r] = A[r, q]
                for r in range(4):
                    vrp, vrq = V[r, p], V[r, q]
                    V[r, p] = vrp - s * (vrq + vrp * tau)
                    V[r, q] = vrq + s * (vrp - vrq * tau)
        if not rotated:
            break
    w = np.empty(4)
    for i in range(4):
        w[i] = A[i, i]
    for i in range(1, 4):  # insertion sort, ascending (LAPACK's order)
        j = i
        while j > 0 and w[j - 1] > w[j]:
            w[j - 1], w[j] = w[j], w[j - 1]
            for r in range(4):
                V[r, j - 1], V[r, j] = V[r, j], V[r, j - 1]
            j -= 1
    return w, V


@njit
def rotate_inverse(q, v):
    """``R(q)ᵀ v`` — copy of :func:`imututorial.methods.aiding.rotate_inverse` (float order
    kept)."""
    w, x, y, z = q[0], -q[1], -q[2], -q[3]
    vx, vy, vz = v[0], v[1], v[2]
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    out = np.empty(3)
    out[0] = vx + w * tx + (y * tz - z * ty)
    out[1] = vy + w * ty + (z * tx - x * tz)
    out[2] = vz + w * tz + (x * ty - y * tx)
    return out


@njit
def mag_gate_accept(gate, mag, up_sensor, norm_tol, dip_tol, timeout, dt):
    """:meth:`imututorial.methods.aiding.MagGate.accept` on the gate memory ``gate`` =
    ``[norm_ref, dip_ref, rejected_s]`` (updated in place)."""
    mx, my, mz = mag[0], mag[1], mag[2]
    n = np.sqrt(mx * mx + my * my + mz * mz)
    if not (n > 0.0 and np.isfinite(n)):
        return False
    s = -(mx * up_sensor[0] + my * up_sensor[1] + mz * up_sensor[2]) / n
    dip = np.arcsin(max(-1.0, min(1.0, s)))
    if not np.isfinite(gate[0]):
        gate[0], gate[1], gate[2] = n, dip, 0.0
        return True
    if abs(n - gate[0]) <= norm_tol * gate[0] and abs(dip - gate[1]) <= dip_tol:
        gate[2] = 0.0
        return True
    gate[2] += dt
    if gate[2] > timeout:
        gate[0], gate[1], gate[2] = n, dip, 0.0
        return True
    return False


@njit
def rotate_vec(q, v):
    """``R(q) v`` — copy of :func:`imututorial.methods.aiding.rotate` (float order kept)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    vx, vy, vz = v[0], v[1], v[2]
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    out = np.empty(3)
    out[0] = vx + w * tx + (y * tz - z * ty)
    out[1] = vy + w * ty + (z * tx - x * tz)
    out[2] = vz + w * tz + (x * ty - y * tx)
    return out


@njit
def aided_attitude(q_pred, acc, mag, use_mag, up, north, gain):
    """:func:`imututorial.methods.aiding.aided_attitude` (``mag`` ignored unless ``use_mag``)."""
    ux, uy, uz = up[0], up[1], up[2]
    a = rotate_vec(q_pred, acc)
    ax, ay, az = a[0], a[1], a[2]
    na = np.sqrt(ax * ax + ay * ay + az * az)
    q = q_pred.copy()
    if na > 0.0 and np.isfinite(na):
        ax, ay, az = ax / na, ay / na, az / na
        cx, cy, cz = ay * uz - az * uy, az * ux - ax * uz, ax * uy - ay * ux
        sn = np.sqrt(cx * cx + cy * cy + cz * cz)
        if sn > 1e-12:
            half = 0.5 * gain * np.arctan2(sn, ax * ux + ay * uy + az * uz)
            k = np.sin(half) / sn
            r = np.empty(4)
            r[0], r[1], r[2], r[3] = np.cos(half), k * cx, k * cy, k * cz
            q = qmul(r, q)
    if use_mag:
        mm = rotate_vec(q, mag)
        d = mm[0] * ux + mm[1] * uy + mm[2] * uz
        hx, hy, hz = mm[0] - d * ux, mm[1] - d * uy, mm[2] - d * uz
        nx, ny, nz = north[0], north[1], north[2]
        sin_d = ux * (hy * nz - hz * ny) + uy * (hz * nx - hx * nz) + uz * (hx * ny - hy * nx)
        cos_d = hx * nx + hy * ny + hz * nz
        if sin_d * sin_d + cos_d * cos_d > 1e-24:
            half = 0.5 * gain * np.arctan2(sin_d, cos_d)
            sh = np.sin(half)
            r = np.empty(4)
            r[0], r[1], r[2], r[3] = np.cos(half), sh * ux, sh * uy, sh * uz
            q = qmul(r, q)
    n = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return q / n
