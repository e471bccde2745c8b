"""Kernels the fast engines share: numba copies of library helpers and filterpy's KF steps.

Every function here copies one original (named in its docstring) and
``tests/methods/test_fast_kernels.py`` checks that the two agree. Arrays are C-contiguous float64;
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
    """Hamilton product ``p ⊗ q`` — copy of :func:`imututorial.rotations.quaternion.multiply`."""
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
    """Conjugate — copy of :func:`imututorial.rotations.quaternion.conjugate`."""
    out = np.empty(4)
    out[0] = q[0]
    out[1] = -q[1]
    out[2] = -q[2]
    out[3] = -q[3]
    return out


@njit
def qnormalize(q):
    """Unit quaternion ``q / |q|`` — copy of :func:`imututorial.rotations.quaternion.normalize`."""
    return q / np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])


@njit
def qmatrix(q):
    """Rotation matrix — copy of :func:`imututorial.rotations.quaternion.matrix_from_quat`."""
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
    """Cross-product matrix ``[v]×`` — copy of :func:`imututorial.rotations.so3.skew`."""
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
def cov_predict(P, F, Q):
    """``F P Fᵀ + Q`` with explicit loops — the covariance of filterpy's ``predict`` (as
    :func:`kf_predict`, which calls BLAS once per product)."""
    out = P.copy()
    cov_predict_into(out, F, Q, np.empty(P.shape))
    return out


@njit
def cov_predict_into(P, F, Q, FP):
    """:func:`cov_predict` in place (``P``), with the work array ``FP`` (n, n)."""
    n = P.shape[0]
    for i in range(n):
        for j in range(n):
            FP[i, j] = 0.0
        for k in range(n):
            f = F[i, k]
            if f != 0.0:
                for j in range(n):
                    FP[i, j] += f * P[k, j]
    for i in range(n):
        for j in range(n):
            s = 0.0
            for k in range(n):
                s += FP[i, k] * F[j, k]
            P[i, j] = s + Q[i, j]


@njit
def inv_small(S):
    """Inverse of a small non-singular matrix: Gauss-Jordan with partial pivoting (the
    ``numpy.linalg.inv`` of filterpy's update; equal to rounding)."""
    out = np.empty(S.shape)
    inv_small_into(S.copy(), out)
    return out


@njit
def inv_small_into(A, out):
    """:func:`inv_small` of ``A`` into ``out`` (``A`` is overwritten)."""
    m = A.shape[0]
    for i in range(m):
        for k in range(m):
            out[i, k] = 1.0 if i == k else 0.0
    for c in range(m):
        p = c
        big = abs(A[c, c])
        for r in range(c + 1, m):
            if abs(A[r, c]) > big:
                big, p = abs(A[r, c]), r
        if p != c:
            for k in range(m):
                A[c, k], A[p, k] = A[p, k], A[c, k]
                out[c, k], out[p, k] = out[p, k], out[c, k]
        d = 1.0 / A[c, c]
        for k in range(m):
            A[c, k] *= d
            out[c, k] *= d
        for r in range(m):
            if r != c:
                f = A[r, c]
                if f != 0.0:
                    for k in range(m):
                        A[r, k] -= f * A[c, k]
                        out[r, k] -= f * out[c, k]


@njit
def kf_update_block(x, P, z, R, lo):
    """Joseph-form update for a measurement of the state block ``x[lo:lo + m]`` (``H`` = those
    rows of the identity, ``m = z.size``) — filterpy ``KalmanFilter.update`` /
    :func:`kf_update` with that ``H``, the zeros of ``H`` skipped. Returns ``(x, P)``."""
    n = x.shape[0]
    xn, Pn = x.copy(), P.copy()
    kf_update_block_into(xn, Pn, z, R, lo, np.empty((6, n, n)))
    return xn, Pn


@njit
def kf_update_block_into(x, P, z, R, lo, W):
    """:func:`kf_update_block` in place (``x``, ``P``), with the work array ``W`` (6, n, n):
    ``W[0]`` S, ``W[1]`` S⁻¹, ``W[2]`` K, ``W[3]`` (I − K H) P, ``W[4]`` K R, ``W[5, 0]`` the
    innovation (indexed directly: no views)."""
    n = x.shape[0]
    m = z.shape[0]
    for k in range(m):
        for c in range(m):
            W[0, k, c] = P[lo + k, lo + c] + R[k, c]
    inv_small_into(W[0, :m, :m], W[1, :m, :m])
    for i in range(n):  # K = P Hᵀ S⁻¹
        for c in range(m):
            s = 0.0
            for k in range(m):
                s += P[i, lo + k] * W[1, k, c]
            W[2, i, c] = s
    for k in range(m):
        W[5, 0, k] = z[k] - x[lo + k]
    for i in range(n):
        s = 0.0
        for k in range(m):
            s += W[2, i, k] * W[5, 0, k]
        x[i] += s
    for i in range(n):  # (I − K H) P and K R
        for j in range(n):
            s = 0.0
            for k in range(m):
                s += W[2, i, k] * P[lo + k, j]
            W[3, i, j] = P[i, j] - s
        for c in range(m):
            s = 0.0
            for k in range(m):
                s += W[2, i, k] * R[k, c]
            W[4, i, c] = s
    for i in range(n):  # P = (I − K H) P (I − K H)ᵀ + K R Kᵀ
        for j in range(n):
            s = 0.0
            for k in range(m):
                s += W[3, i, lo + k] * W[2, j, k]
            t = 0.0
            for c in range(m):
                t += W[4, i, c] * W[2, j, c]
            P[i, j] = (W[3, i, j] - s) + t


@njit
def jacobi4(A, V):
    """Diagonalise the symmetric 4×4 ``A`` in place by cyclic Jacobi rotations, ``V`` (set to
    the identity here) collecting them: afterwards ``diag(A)`` are the eigenvalues and the
    columns of ``V`` the eigenvectors (unsorted). The core of :func:`eigh4`."""
    for i in range(4):
        for k in range(4):
            V[i, k] = 1.0 if i == k else 0.0
    for _ in range(50):
        off = 0.0
        for p in range(3):
            for q in range(p + 1, 4):
                off += A[p, q] * A[p, q]
        if off == 0.0:
            break
        for p in range(3):
            for q in range(p + 1, 4):
                apq = A[p, q]
                g = 100.0 * abs(apq)
                if abs(A[p, p]) + g == abs(A[p, p]) and abs(A[q, q]) + g == abs(A[q, q]):
                    A[p, q] = 0.0  # below the rounding of both diagonal entries
                    A[q, p] = 0.0
                    continue
                theta = (A[q, q] - A[p, p]) / (2.0 * apq)
                t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / np.sqrt(t * t + 1.0)
                s = t * c
                tau = s / (1.0 + c)
                # A ← Jᵀ A J on the entries it changes (rows and columns p, q; symmetric)
                A[p, p] -= t * apq
                A[q, q] += t * apq
                A[p, q] = 0.0
                A[q, p] = 0.0
                for k in range(4):
                    if k != p and k != q:
                        g, h = A[k, p], A[k, q]
                        A[k, p] = g - s * (h + g * tau)
                        A[k, q] = h + s * (g - h * tau)
                        A[p, k] = A[k, p]
                        A[q, k] = A[k, q]
                for k in range(4):
                    g, h = V[k, p], V[k, q]
                    V[k, p] = g - s * (h + g * tau)
                    V[k, q] = h + s * (g - h * tau)


@njit
def eigh4(K):
    """Eigenvalues (ascending) and eigenvectors (columns) of a symmetric 4×4 matrix by
    :func:`jacobi4` — ``numpy.linalg.eigh`` for QUEST's Davenport matrices (several times
    faster per matrix than LAPACK through numpy; eigenvectors equal up to sign and rounding)."""
    A = K.copy()
    V = np.empty((4, 4))
    jacobi4(A, V)
    w = np.empty(4)
    for i in range(4):
        w[i] = A[i, i]
    order = np.argsort(w)
    return w[order], V[:, order]


# --- attitude from vectors and the aiding (imututorial.rotations.attitude, methods.aiding)
# -----------


@njit
def davenport4(b, r, a):
    """Davenport's ``K`` (4, 4) of one sample —
    :func:`imututorial.rotations.attitude.davenport_matrix`
    for body and reference vectors ``b``, ``r`` (m, 3) (normalised here) and weights ``a`` (m,)."""
    K = np.empty((4, 4))
    davenport4_into(b, r, a, K, np.empty((3, 3)), np.empty(3))
    return K


@njit
def davenport4_into(b, r, a, K, B, z):
    """:func:`davenport4` into ``K``, with work arrays ``B`` (3, 3) and ``z`` (3,)."""
    m = b.shape[0]
    B[:] = 0.0
    z[:] = 0.0
    for i in range(m):
        nb = np.sqrt(b[i, 0] * b[i, 0] + b[i, 1] * b[i, 1] + b[i, 2] * b[i, 2])
        nr = np.sqrt(r[i, 0] * r[i, 0] + r[i, 1] * r[i, 1] + r[i, 2] * r[i, 2])
        b0, b1, b2 = b[i, 0] / nb, b[i, 1] / nb, b[i, 2] / nb
        r0, r1, r2 = r[i, 0] / nr, r[i, 1] / nr, r[i, 2] / nr
        ai = a[i]
        bv = (b0, b1, b2)
        rv = (r0, r1, r2)
        for j in range(3):
            for k in range(3):
                B[j, k] += ai * rv[j] * bv[k]
        z[0] += ai * (b1 * r2 - b2 * r1)
        z[1] += ai * (b2 * r0 - b0 * r2)
        z[2] += ai * (b0 * r1 - b1 * r0)
    sigma = B[0, 0] + B[1, 1] + B[2, 2]
    K[0, 0] = sigma
    for j in range(3):
        K[0, 1 + j] = z[j]
        K[1 + j, 0] = z[j]
        for k in range(3):
            K[1 + j, 1 + k] = B[j, k] + B[k, j]
        K[1 + j, 1 + j] -= sigma


@njit
def quest1(b, r, a):
    """:func:`imututorial.rotations.attitude.quest` of one sample (``w ≥ 0``) with
    :func:`jacobi4`."""
    A = davenport4(b, r, a)
    V = np.empty((4, 4))
    jacobi4(A, V)
    q = np.empty(4)
    top_eigenvector(A, V, q)
    return q


@njit
def top_eigenvector(A, V, out):
    """The eigenvector of the largest eigenvalue after :func:`jacobi4` (the last of numpy's
    ascending order on ties), sign chosen ``w ≥ 0``
    (:func:`imututorial.rotations.quaternion.canonical`)."""
    top = 0
    for c in range(1, 4):
        if A[c, c] >= A[top, top]:
            top = c
    sg = -1.0 if V[0, top] < 0.0 else 1.0
    for i in range(4):
        out[i] = sg * V[i, top]


@njit
def quest_sequence_loop(b, r, a, bad, continuity, threshold, start_index, prev, out, held):
    """The loop of :func:`imututorial.rotations.attitude.quest_sequence` (after its input checks)
    for constant references ``r`` (m, 3) and weights ``a`` (m,): fills ``out`` (n, 4) and ``held``
    (n,); ``prev`` (4,) is the output before row 0 (NaN: none). Returns −1, or the first bad row
    that has no previous output (the caller raises)."""
    n, m = b.shape[0], b.shape[1]
    has_prev = np.isfinite(prev).all()
    p = prev.copy()
    A = np.empty((4, 4))
    V = np.empty((4, 4))
    B = np.empty((3, 3))
    zb = np.empty(3)
    for k in range(n):
        if bad[k]:
            if not has_prev:
                return k
            for i in range(4):
                out[k, i] = p[i]
            held[k] = True
            continue
        davenport4_into(b[k], r, a, A, B, zb)
        jacobi4(A, V)
        finite = np.isfinite(V).all()
        if not continuity or k < start_index or not has_prev:
            top_eigenvector(A, V, out[k])
        else:
            par = np.inf
            for i in range(m):  # every pair |b̂ᵢ·b̂ⱼ| above the threshold: hold
                ni = np.sqrt(b[k, i, 0] ** 2 + b[k, i, 1] ** 2 + b[k, i, 2] ** 2)
                for j in range(i + 1, m):
                    nj = np.sqrt(b[k, j, 0] ** 2 + b[k, j, 1] ** 2 + b[k, j, 2] ** 2)
                    d = abs(
                        (b[k, i, 0] / ni) * (b[k, j, 0] / nj)
                        + (b[k, i, 1] / ni) * (b[k, j, 1] / nj)
                        + (b[k, i, 2] / ni) * (b[k, j, 2] / nj)
                    )
                    par = min(par, d)
            if par > threshold or not finite:
                for i in range(4):
                    out[k, i] = p[i]
                held[k] = True
            else:  # the eigenvector nearest to the previous output, sign-matched
                best, ib, sb = -1.0, 0, 1.0
                for c in range(4):
                    d = p[0] * V[0, c] + p[1] * V[1, c] + p[2] * V[2, c] + p[3] * V[3, c]
                    if abs(d) > best:
                        best, ib, sb = abs(d), c, (1.0 if d >= 0.0 else -1.0)
                for i in range(4):
                    out[k, i] = sb * V[i, ib]
        for i in range(4):
            p[i] = out[k, i]
        has_prev = True
    return -1


@njit
def _rotate_wxyz(w, x, y, z, v):
    """``q ⊗ v ⊗ q*`` for ``q = (w, x, y, z)``, in the operation order of
    :func:`imututorial.methods.aiding.rotate` (the one body of :func:`rotate_vec` and
    :func:`rotate_inverse`)."""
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
def rotate_inverse(q, v):
    """``R(q)ᵀ v`` — copy of :func:`imututorial.methods.aiding.rotate_inverse`."""
    return _rotate_wxyz(q[0], -q[1], -q[2], -q[3], v)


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
    """``R(q) v`` — copy of :func:`imututorial.methods.aiding.rotate`."""
    return _rotate_wxyz(q[0], q[1], q[2], q[3], v)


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
