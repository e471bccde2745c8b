"""Fast engine of method 5 (:func:`imututorial.methods.m5_dh_ukf.track`, ``engine="fast"``).

The per-sample loop of :class:`~imututorial.methods.m5_dh_ukf.BatchedUKF` as one compiled
function: the linear (or filterpy's sigma-point) prediction, filterpy's Merwe sigma points
(upper Cholesky factor of ``(λ+n)P`` with the jitter of ``_RobustSqrt``), the measurement of
Eq. 22 (:func:`~imututorial.methods.m5_dh_ukf.measurement`: the DH frames and the outward
Newton–Euler recursion of :meth:`DHChain.kinematics`) on every sigma point (the points
``x ± U[k]`` share the frames of the joints before component ``k`` with the mean: the same
bits, fewer operations), the unscented transform with the weights ``Wm``/``Wc`` (sums over
the sigma points in their order), filterpy's update and the undo of a failed update. The
gain goes through ``S = UᵀU`` (``x⁺ = x⁻ + Yᵀw``, ``P⁺ = P⁻ − YᵀY`` with ``Y = U⁻ᵀPxzᵀ``,
``w = U⁻ᵀy``: filterpy's ``K y`` and ``K S Kᵀ``); where ``S`` is not positive definite
(negative weights) filterpy's own ``S⁻¹`` (Gauss–Jordan), ``K = Pxz S⁻¹``, ``P − K S Kᵀ``.
The two engines agree to rounding (amplified only by the condition of ``S``, see
:mod:`~imututorial.methods.m5_dh_ukf`). Setup (models, mountings, R), the divergence
bookkeeping and the outputs are the reference's own functions.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from imututorial.conventions import GRAVITY
from imututorial.methods._kernels.chain import chain_measurements
from imututorial.methods._kernels.linalg import JIT, njit
from imututorial.methods.m5_dh_ukf._engine import _UNSCENTED_CHUNK, _Loop, _UnscentedOutput

#: small helpers inlined into their callers (no call or reference-count overhead per point)
inline = numba.njit(inline="always", **JIT)

_PI = math.pi
_TWO_PI = 2.0 * math.pi


@njit
def _wrap1(v):
    """``π − mod(π − v, 2π)`` (``m5_dh_ukf._wrap``, numpy's float ``mod``)."""
    a = _PI - v
    if 0.0 <= a < _TWO_PI:  # fmod(a, 2π) = a exactly: skip the call
        return _PI - a
    m = np.fmod(a, _TWO_PI)
    if m != 0.0:
        if m < 0.0:
            m += _TWO_PI
    else:
        m = 0.0
    return _PI - m


@njit
def _chol_upper(A, U, n):
    """Upper factor ``U`` with ``Uᵀ U = A[:n, :n]``; False if ``A`` is not positive definite."""
    for j in range(n):
        for k in range(j, n):
            U[j, k] = A[j, k]
        for i in range(j):
            f = U[i, j]
            for k in range(j, n):
                U[j, k] -= f * U[i, k]
        dj = U[j, j]
        if not dj > 0.0:
            return False
        s = math.sqrt(dj)
        U[j, j] = s
        for k in range(j + 1, n):
            U[j, k] /= s
        for k in range(j):
            U[j, k] = 0.0
    return True


@njit
def _regularise(A, U, B, n, jit):
    """``_RobustSqrt.regularise`` in place: ``A ← ½(A + Aᵀ)`` (+ jitter), ``U`` its factor
    (``B`` work space). Returns ``(ok, events)``; ``ok`` False where the reference raises
    ``LinAlgError``."""
    for i in range(n):
        for k in range(i + 1, n):
            s = 0.5 * (A[i, k] + A[k, i])
            A[i, k] = s
            A[k, i] = s
    for i in range(n):
        for k in range(n):
            if not math.isfinite(A[i, k]):
                return False, 0
    if _chol_upper(A, U, n):
        return True, 0
    scale = 0.0
    for i in range(n):
        scale = max(scale, abs(A[i, i]))
    scale = max(scale, 1e-300)
    ev = 0
    for f in jit:
        ev += 1
        eps = f * scale
        for i in range(n):
            for k in range(n):
                B[i, k] = A[i, k]
            B[i, i] = A[i, i] + eps
        if _chol_upper(B, U, n):
            for i in range(n):
                for k in range(n):
                    A[i, k] = B[i, k]
            return True, ev
    return False, ev


@njit
def _inv(S, SI, W, n):
    """``S⁻¹`` by Gauss–Jordan elimination with partial pivoting (False if singular)."""
    for i in range(n):
        for k in range(n):
            W[i, k] = S[i, k]
            SI[i, k] = 0.0
        SI[i, i] = 1.0
    for c in range(n):
        piv = c
        best = abs(W[c, c])
        for r in range(c + 1, n):
            if abs(W[r, c]) > best:
                best = abs(W[r, c])
                piv = r
        if not best > 0.0:
            return False
        if piv != c:
            for k in range(n):
                t = W[c, k]
                W[c, k] = W[piv, k]
                W[piv, k] = t
                t = SI[c, k]
                SI[c, k] = SI[piv, k]
                SI[piv, k] = t
        d = W[c, c]
        for k in range(n):
            W[c, k] /= d
            SI[c, k] /= d
        for r in range(n):
            if r != c:
                f = W[r, c]
                if f != 0.0:
                    for k in range(n):
                        W[r, k] -= f * W[c, k]
                        SI[r, k] -= f * SI[c, k]
    return True


@njit
def _sigma_points(x, P, c_sig, angle_idx, jit, A, U, B, sig):
    """filterpy's Merwe points of ``(x, P)`` into ``sig`` (2n+1, n); ``(ok, jitter events)``."""
    n = x.shape[0]
    for i in range(n):
        for k in range(n):
            A[i, k] = c_sig * P[i, k]
    ok, ev = _regularise(A, U, B, n, jit)
    if not ok:
        return False, ev
    for k in range(n):
        sig[0, k] = x[k]
    for r in range(n):
        for k in range(n):
            sig[1 + r, k] = x[k] - (-U[r, k])
            sig[1 + n + r, k] = x[k] - U[r, k]
        for a in angle_idx:
            sig[1 + r, a] = _wrap1(sig[1 + r, a])
            sig[1 + n + r, a] = _wrap1(sig[1 + n + r, a])
    return True, ev


@njit
def _block_apply(F1, v, out):
    """``out = F v`` for ``F = I ⊗ F1`` (Eq. 17)."""
    for b in range(v.shape[0] // 3):
        i = 3 * b
        for r in range(3):
            out[i + r] = F1[r, 0] * v[i] + F1[r, 1] * v[i + 1] + F1[r, 2] * v[i + 2]


@njit
def _block_cov(F1, P, Q, T, out):
    """``out = F P Fᵀ + Q`` for ``F = I ⊗ F1``, then ``½(out + outᵀ)``."""
    n = P.shape[0]
    for b in range(n // 3):
        i = 3 * b
        for r in range(3):
            for k in range(n):
                T[i + r, k] = F1[r, 0] * P[i, k] + F1[r, 1] * P[i + 1, k] + F1[r, 2] * P[i + 2, k]
    for b in range(n // 3):
        i = 3 * b
        for r in range(3):
            for k in range(n):
                out[k, i + r] = (
                    T[k, i] * F1[r, 0] + T[k, i + 1] * F1[r, 1] + T[k, i + 2] * F1[r, 2]
                ) + Q[k, i + r]
    for i in range(n):
        for k in range(i + 1, n):
            s = 0.5 * (out[i, k] + out[k, i])
            out[i, k] = s
            out[k, i] = s


@njit
def _cross(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@inline
def _chain_point(x, i0, offset, d, a, ca, sa, T0, mirror, Ru, ou, R, o, u, w, wd, acc):
    """Frames and Newton–Euler recursion (``DHChain.forward`` + ``kinematics``) of the state
    ``x`` for joints ``i0…``; frames ``0…i0`` must already hold the values of a state equal
    to ``x`` in its first ``3·i0`` components (they depend on those only).

    ``Ru``, ``ou``: the frames before the mirror; ``R``, ``o``, ``u``, ``w``, ``wd``, ``acc``
    as :meth:`DHChain.kinematics` (mirrored for the right arm).
    """
    nj = offset.shape[0]
    if i0 == 0:
        for ii in range(3):
            for jj in range(3):
                Ru[0, ii, jj] = T0[ii, jj]
            ou[0, ii] = 0.0
    X0, X1, X2 = Ru[i0, 0, 0], Ru[i0, 1, 0], Ru[i0, 2, 0]
    Y0, Y1, Y2 = Ru[i0, 0, 1], Ru[i0, 1, 1], Ru[i0, 2, 1]
    Z0, Z1, Z2 = Ru[i0, 0, 2], Ru[i0, 1, 2], Ru[i0, 2, 2]
    for i in range(i0, nj):  # column form of R_i = R_{i-1} Rz(θ_i) Rx(α_i)
        th = x[3 * i] + offset[i]
        c = math.cos(th)
        sn = math.sin(th)
        Xn0, Xn1, Xn2 = c * X0 + sn * Y0, c * X1 + sn * Y1, c * X2 + sn * Y2
        Yr0, Yr1, Yr2 = c * Y0 - sn * X0, c * Y1 - sn * X1, c * Y2 - sn * X2
        ou[i + 1, 0] = ou[i, 0] + a[i] * Xn0 + d[i] * Z0
        ou[i + 1, 1] = ou[i, 1] + a[i] * Xn1 + d[i] * Z1
        ou[i + 1, 2] = ou[i, 2] + a[i] * Xn2 + d[i] * Z2
        Y0, Z0 = ca[i] * Yr0 + sa[i] * Z0, ca[i] * Z0 - sa[i] * Yr0
        Y1, Z1 = ca[i] * Yr1 + sa[i] * Z1, ca[i] * Z1 - sa[i] * Yr1
        Y2, Z2 = ca[i] * Yr2 + sa[i] * Z2, ca[i] * Z2 - sa[i] * Yr2
        X0, X1, X2 = Xn0, Xn1, Xn2
        Ru[i + 1, 0, 0], Ru[i + 1, 1, 0], Ru[i + 1, 2, 0] = X0, X1, X2
        Ru[i + 1, 0, 1], Ru[i + 1, 1, 1], Ru[i + 1, 2, 1] = Y0, Y1, Y2
        Ru[i + 1, 0, 2], Ru[i + 1, 1, 2], Ru[i + 1, 2, 2] = Z0, Z1, Z2
    # M R M, M o, −M u with M = diag(−1, 1, 1) for the right arm (exact sign flips)
    # the right arm: M R M, M o, −M u with M = diag(−1, 1, 1) (exact sign flips); the left
    # arm's R, o are Ru, ou (the same arrays, see measure_workspace)
    sg = -1.0 if mirror else 1.0
    f0 = 0 if i0 == 0 else i0 + 1
    for f in range(f0, nj + 1):
        if mirror:
            for ii in range(3):
                for jj in range(3):
                    R[f, ii, jj] = Ru[f, ii, jj]
            R[f, 0, 1] = -R[f, 0, 1]
            R[f, 0, 2] = -R[f, 0, 2]
            R[f, 1, 0] = -R[f, 1, 0]
            R[f, 2, 0] = -R[f, 2, 0]
            o[f, 0] = -ou[f, 0]
            o[f, 1] = ou[f, 1]
            o[f, 2] = ou[f, 2]
        if f < nj:
            u[f, 0] = Ru[f, 0, 2]
            u[f, 1] = sg * Ru[f, 1, 2]
            u[f, 2] = sg * Ru[f, 2, 2]
    if i0 == 0:
        for k in range(3):
            w[0, k] = 0.0
            wd[0, k] = 0.0
            acc[0, k] = 0.0
    for i in range(i0, nj):  # the outward recursion
        qd = x[3 * i + 1]
        qdd = x[3 * i + 2]
        wu0, wu1, wu2 = qd * u[i, 0], qd * u[i, 1], qd * u[i, 2]
        c0 = w[i, 1] * wu2 - w[i, 2] * wu1
        c1 = w[i, 2] * wu0 - w[i, 0] * wu2
        c2 = w[i, 0] * wu1 - w[i, 1] * wu0
        w[i + 1, 0] = w[i, 0] + wu0
        w[i + 1, 1] = w[i, 1] + wu1
        w[i + 1, 2] = w[i, 2] + wu2
        wd[i + 1, 0] = wd[i, 0] + (qdd * u[i, 0] + c0)
        wd[i + 1, 1] = wd[i, 1] + (qdd * u[i, 1] + c1)
        wd[i + 1, 2] = wd[i, 2] + (qdd * u[i, 2] + c2)
        r0 = o[i + 1, 0] - o[i, 0]
        r1 = o[i + 1, 1] - o[i, 1]
        r2 = o[i + 1, 2] - o[i, 2]
        W0, W1, W2 = w[i + 1, 0], w[i + 1, 1], w[i + 1, 2]
        D0, D1, D2 = wd[i + 1, 0], wd[i + 1, 1], wd[i + 1, 2]
        t0, t1, t2 = W1 * r2 - W2 * r1, W2 * r0 - W0 * r2, W0 * r1 - W1 * r0
        acc[i + 1, 0] = acc[i, 0] + ((D1 * r2 - D2 * r1) + (W1 * t2 - W2 * t1))
        acc[i + 1, 1] = acc[i, 1] + ((D2 * r0 - D0 * r2) + (W2 * t0 - W0 * t2))
        acc[i + 1, 2] = acc[i, 2] + ((D0 * r1 - D1 * r0) + (W0 * t1 - W1 * t0))


@inline
def _unit_measurement(
    x, iu, R, o, w, wd, acc, s_link, s_prox, s_dist, s_Rm, s_dc, s_mode, s_lever, s_m0,
    gsign, g, out, row,
):  # fmt: skip
    """Unit ``iu``'s ``[ω_s; f_s/g; m_s]`` (``m5_dh_ukf.measurement``) into ``out[row]``."""
    lk = s_link[iu]
    if s_dc[iu]:  # R_0k Rz(q_k)
        c = math.cos(x[3 * (lk - 1)])
        sn = math.sin(x[3 * (lk - 1)])
        k00 = R[lk, 0, 0] * c + R[lk, 0, 1] * sn + R[lk, 0, 2] * -0.0
        k01 = R[lk, 0, 0] * -sn + R[lk, 0, 1] * c + R[lk, 0, 2] * 0.0
        k02 = R[lk, 0, 0] * 0.0 + R[lk, 0, 1] * 0.0 + R[lk, 0, 2] * 1.0
        k10 = R[lk, 1, 0] * c + R[lk, 1, 1] * sn + R[lk, 1, 2] * -0.0
        k11 = R[lk, 1, 0] * -sn + R[lk, 1, 1] * c + R[lk, 1, 2] * 0.0
        k12 = R[lk, 1, 0] * 0.0 + R[lk, 1, 1] * 0.0 + R[lk, 1, 2] * 1.0
        k20 = R[lk, 2, 0] * c + R[lk, 2, 1] * sn + R[lk, 2, 2] * -0.0
        k21 = R[lk, 2, 0] * -sn + R[lk, 2, 1] * c + R[lk, 2, 2] * 0.0
        k22 = R[lk, 2, 0] * 0.0 + R[lk, 2, 1] * 0.0 + R[lk, 2, 2] * 1.0
    else:
        k00, k01, k02 = R[lk, 0, 0], R[lk, 0, 1], R[lk, 0, 2]
        k10, k11, k12 = R[lk, 1, 0], R[lk, 1, 1], R[lk, 1, 2]
        k20, k21, k22 = R[lk, 2, 0], R[lk, 2, 1], R[lk, 2, 2]
    # R_0s = R_0k R_mount
    s00 = k00 * s_Rm[iu, 0, 0] + k01 * s_Rm[iu, 1, 0] + k02 * s_Rm[iu, 2, 0]
    s01 = k00 * s_Rm[iu, 0, 1] + k01 * s_Rm[iu, 1, 1] + k02 * s_Rm[iu, 2, 1]
    s02 = k00 * s_Rm[iu, 0, 2] + k01 * s_Rm[iu, 1, 2] + k02 * s_Rm[iu, 2, 2]
    s10 = k10 * s_Rm[iu, 0, 0] + k11 * s_Rm[iu, 1, 0] + k12 * s_Rm[iu, 2, 0]
    s11 = k10 * s_Rm[iu, 0, 1] + k11 * s_Rm[iu, 1, 1] + k12 * s_Rm[iu, 2, 1]
    s12 = k10 * s_Rm[iu, 0, 2] + k11 * s_Rm[iu, 1, 2] + k12 * s_Rm[iu, 2, 2]
    s20 = k20 * s_Rm[iu, 0, 0] + k21 * s_Rm[iu, 1, 0] + k22 * s_Rm[iu, 2, 0]
    s21 = k20 * s_Rm[iu, 0, 1] + k21 * s_Rm[iu, 1, 1] + k22 * s_Rm[iu, 2, 1]
    s22 = k20 * s_Rm[iu, 0, 2] + k21 * s_Rm[iu, 1, 2] + k22 * s_Rm[iu, 2, 2]
    if s_mode[iu] == 0:  # "sensor_x": R_0s · lever
        r0 = s00 * s_lever[iu, 0] + s01 * s_lever[iu, 1] + s02 * s_lever[iu, 2]
        r1 = s10 * s_lever[iu, 0] + s11 * s_lever[iu, 1] + s12 * s_lever[iu, 2]
        r2 = s20 * s_lever[iu, 0] + s21 * s_lever[iu, 1] + s22 * s_lever[iu, 2]
    else:  # "link": f (distal − proximal) + δ z_s
        pd, ds = s_prox[iu], s_dist[iu]
        r0 = s_lever[iu, 0] * (o[ds, 0] - o[pd, 0]) + s_lever[iu, 2] * s02
        r1 = s_lever[iu, 0] * (o[ds, 1] - o[pd, 1]) + s_lever[iu, 2] * s12
        r2 = s_lever[iu, 0] * (o[ds, 2] - o[pd, 2]) + s_lever[iu, 2] * s22
    W0, W1, W2 = w[lk, 0], w[lk, 1], w[lk, 2]
    D0, D1, D2 = wd[lk, 0], wd[lk, 1], wd[lk, 2]
    t0, t1, t2 = W1 * r2 - W2 * r1, W2 * r0 - W0 * r2, W0 * r1 - W1 * r0
    pd = s_prox[iu]
    a0 = acc[pd, 0] + (D1 * r2 - D2 * r1) + (W1 * t2 - W2 * t1)
    a1 = acc[pd, 1] + (D2 * r0 - D0 * r2) + (W2 * t0 - W0 * t2)
    a2 = acc[pd, 2] + (D0 * r1 - D1 * r0) + (W0 * t1 - W1 * t0)
    a2 += gsign * g
    a0, a1, a2 = a0 / g, a1 / g, a2 / g
    m0, m1, m2 = s_m0[iu, 0], s_m0[iu, 1], s_m0[iu, 2]
    b = 9 * iu
    # R_0sᵀ (ω, f/g, m₀)
    out[row, b + 0] = s00 * W0 + s10 * W1 + s20 * W2
    out[row, b + 1] = s01 * W0 + s11 * W1 + s21 * W2
    out[row, b + 2] = s02 * W0 + s12 * W1 + s22 * W2
    out[row, b + 3] = s00 * a0 + s10 * a1 + s20 * a2
    out[row, b + 4] = s01 * a0 + s11 * a1 + s21 * a2
    out[row, b + 5] = s02 * a0 + s12 * a1 + s22 * a2
    out[row, b + 6] = s00 * m0 + s10 * m1 + s20 * m2
    out[row, b + 7] = s01 * m0 + s11 * m1 + s21 * m2
    out[row, b + 8] = s02 * m0 + s12 * m1 + s22 * m2


@njit
def _measure(
    xs, base, offset, d, a, ca, sa, T0, mirror, s_link, s_prox, s_dist, s_Rm, s_dc, s_mode,
    s_lever, s_m0, gsign, g, ws, H,
):  # fmt: skip
    """Eq. 22 (``m5_dh_ukf.measurement``) of every row of ``xs`` (m, 3·nj) into ``H``.

    ``base`` (3·nj,): the rows are the sigma points ``x`` (row 0) and ``x ± U[k]`` (rows
    ``1 + k``, ``1 + n + k``) of an upper factor ``U``, and ``base`` is ``x`` with its angles
    wrapped, which equals the rows ``x ± U[k]`` in their first ``k`` components: those rows
    share the frames of the joints before component ``k`` with ``base`` (computed once,
    rows in decreasing ``k`` so that no frame needs copying). ``base`` of size 0: the rows
    are independent. ``ws``: :func:`measure_workspace`.
    """
    Ru, ou, R, o, u, w, wd, acc, Hb = ws
    nu = s_link.shape[0]
    m, n = xs.shape
    maxf = np.empty(nu, dtype=np.int64)
    for iu in range(nu):
        maxf[iu] = max(s_link[iu], s_dist[iu])
    shared = base.shape[0] == n
    # the order of evaluation: [base,] rows 1+k and 1+n+k for k = n−1 … 0, row 0 (shared)
    # or the rows in order; one call site per helper (each is inlined: compile time)
    for t in range(m + 1 if shared else m):
        s, i0, out = t, 0, H
        if shared:
            if t == 0:
                s, out = -1, Hb
            elif t < m:
                k = n - 1 - (t - 1) // 2
                s = 1 + k if (t - 1) % 2 == 0 else 1 + n + k
                i0 = k // 3  # joints before i0 have none of the components ≥ k
            else:
                s = 0
        x = base if s < 0 else xs[s]
        row = 0 if s < 0 else s
        _chain_point(x, i0, offset, d, a, ca, sa, T0, mirror, Ru, ou, R, o, u, w, wd, acc)
        for iu in range(nu):
            if i0 > 0 and maxf[iu] <= i0:  # the unit sees none of the changed joints
                for c in range(9 * iu, 9 * iu + 9):
                    H[row, c] = Hb[0, c]
            else:
                _unit_measurement(
                    x, iu, R, o, w, wd, acc, s_link, s_prox, s_dist, s_Rm, s_dc, s_mode,
                    s_lever, s_m0, gsign, g, out, row,
                )  # fmt: skip


def measure_workspace(nj: int, nz: int, mirror: bool):
    """Work arrays of :func:`_measure` for ``nj`` joints, ``nz`` measurements (the left arm's
    mirrored frames are its frames: the same arrays)."""
    Ru, ou = np.zeros((nj + 1, 3, 3)), np.zeros((nj + 1, 3))
    R, o = (np.zeros((nj + 1, 3, 3)), np.zeros((nj + 1, 3))) if mirror else (Ru, ou)
    u = np.zeros((nj, 3))
    w, wd, acc = np.zeros((nj + 1, 3)), np.zeros((nj + 1, 3)), np.zeros((nj + 1, 3))
    return Ru, ou, R, o, u, w, wd, acc, np.zeros((1, nz))


@njit
def _gain_chol(SU, Pxz, y, xp, Pp, Y, wv, xn, Pn, T):
    """The update with ``S = Uᵀ U``: ``Y = U⁻ᵀ Pxzᵀ``, ``w = U⁻ᵀ y``; ``x = x⁻ + Yᵀ w``
    (= ``K y``), ``P = P⁻ − Yᵀ Y`` (= ``K S Kᵀ``). Returns the NIS ``wᵀ w`` (= ``yᵀ S⁻¹ y``)."""
    n, nz = xp.shape[0], y.shape[0]
    for i in range(nz):
        for a in range(n):
            Y[i, a] = Pxz[a, i]
        wv[i] = y[i]
        for k in range(i):
            f = SU[k, i]
            for a in range(n):
                Y[i, a] -= f * Y[k, a]
            wv[i] -= f * wv[k]
        d = SU[i, i]
        for a in range(n):
            Y[i, a] /= d
        wv[i] /= d
    v = 0.0
    for i in range(nz):
        v += wv[i] * wv[i]
    for a in range(n):
        xn[a] = 0.0
        for b in range(n):
            T[a, b] = 0.0
    for i in range(nz):
        f = wv[i]
        for a in range(n):
            xn[a] += Y[i, a] * f
    for a in range(n):
        xn[a] = xp[a] + xn[a]
    for i in range(nz):
        for a in range(n):
            f = Y[i, a]
            for b in range(n):
                T[a, b] += f * Y[i, b]
    for a in range(n):
        for b in range(n):
            Pn[a, b] = Pp[a, b] - T[a, b]
    for a in range(n):  # exactly symmetric
        for b in range(a + 1, n):
            Pn[b, a] = Pn[a, b]
    return v


@njit
def _gain_inv(S, SI, Pxz, y, xp, Pp, K, KS, yS, xn, Pn, T):
    """filterpy's update with ``S⁻¹``: ``K = Pxz S⁻¹``, ``x = x⁻ + K y``,
    ``P = P⁻ − K S Kᵀ`` (symmetrised). Returns the NIS ``yᵀ S⁻¹ y``."""
    n, nz = xp.shape[0], y.shape[0]
    for i in range(n):
        for k in range(nz):
            K[i, k] = 0.0
            KS[i, k] = 0.0
        for c in range(nz):
            f = Pxz[i, c]
            for k in range(nz):
                K[i, k] += f * SI[c, k]
        for c in range(nz):
            f = K[i, c]
            for k in range(nz):
                KS[i, k] += f * S[c, k]
    for i in range(n):
        acc = 0.0
        for k in range(nz):
            acc += K[i, k] * y[k]
        xn[i] = xp[i] + acc
    for i in range(n):
        for k in range(n):
            T[i, k] = 0.0
        for c in range(nz):
            f = KS[i, c]
            for k in range(n):
                T[i, k] += f * K[k, c]
    for i in range(n):
        for k in range(n):
            Pn[i, k] = Pp[i, k] - T[i, k]
    for i in range(n):
        for k in range(i + 1, n):
            sm = 0.5 * (Pn[i, k] + Pn[k, i])
            Pn[i, k] = sm
            Pn[k, i] = sm
    for k in range(nz):
        yS[k] = 0.0
    for c in range(nz):
        f = y[c]
        for k in range(nz):
            yS[k] += f * SI[c, k]
    v = 0.0
    for k in range(nz):
        v += yS[k] * y[k]
    return v


@njit
def run_filter(
    x, P, Z, F1, Q, Rn, Wm, Wc, c_sig, angle_idx, unscented, jit, offset, d, a, ca, sa, T0,
    mirror, s_link, s_prox, s_dist, s_Rm, s_dc, s_mode, s_lever, s_m0, gsign, g, xs, x_prior,
    x_lag, P_diag, nis, jitter, rejected, P_hist, keep_P, ws,
):  # fmt: skip
    """The filter over the rows of ``Z``; ``x``, ``P`` (the state) are updated in place.

    Writes per sample: ``xs`` posterior, ``x_prior``, ``x_lag`` (the state before the step),
    ``P_diag``, ``nis`` (NaN where undone), ``jitter`` (Cholesky regularisations),
    ``rejected``, and with ``keep_P`` the posterior covariance into ``P_hist``.
    """
    n = x.shape[0]
    nz = Z.shape[1]
    m = 2 * n + 1
    nj = offset.shape[0]
    A = np.empty((n, n))
    U = np.empty((n, n))
    T = np.empty((n, n))
    sig = np.empty((m, n))
    sigp = np.empty((m, n))
    xp = np.empty(n)
    Pp = np.empty((n, n))
    xn = np.empty(n)
    Pn = np.empty((n, n))
    x_keep = np.empty(n)
    P_keep = np.empty((n, n))
    H = np.empty((m, nz))
    dy = np.empty((m, nz))
    dx = np.empty((m, n))
    zp = np.empty(nz)
    y = np.empty(nz)
    S = np.empty((nz, nz))
    SI = np.empty((nz, nz))
    SU = np.empty((nz, nz))
    Y = np.empty((nz, n))
    wv = np.empty(nz)
    W = np.empty((nz, nz))
    Pxz = np.empty((n, nz))
    K = np.empty((n, nz))
    KS = np.empty((n, nz))
    yS = np.empty(nz)
    ssum = np.empty(nj)
    csum = np.empty(nj)
    xb = np.empty(n)
    for j in range(Z.shape[0]):
        ev = 0
        v = np.nan
        for i in range(n):
            x_keep[i] = x[i]
            x_lag[j, i] = x[i]
            for k in range(n):
                P_keep[i, k] = P[i, k]
        # ---- predict
        if not unscented:  # x⁻ = F x (angles wrapped), P⁻ = F P Fᵀ + Q
            _block_apply(F1, x, xp)
            for ai in angle_idx:
                xp[ai] = _wrap1(xp[ai])
            _block_cov(F1, P, Q, T, Pp)
            ok, e = _sigma_points(xp, Pp, c_sig, angle_idx, jit, A, U, T, sig)
            ev += e
        else:  # filterpy: sigma points → F → circular mean, covariance + Q
            ok, e = _sigma_points(x, P, c_sig, angle_idx, jit, A, U, T, sigp)
            ev += e
            if ok:
                for s in range(m):
                    _block_apply(F1, sigp[s], dx[s])
                    for ai in angle_idx:
                        dx[s, ai] = _wrap1(dx[s, ai])
                for k in range(n):
                    xp[k] = 0.0
                for s in range(m):
                    for k in range(n):
                        xp[k] += Wm[s] * dx[s, k]
                for ia in range(nj):
                    ssum[ia] = 0.0
                    csum[ia] = 0.0
                for s in range(m):
                    for ia in range(nj):
                        ang = dx[s, angle_idx[ia]]
                        ssum[ia] += Wm[s] * math.sin(ang)
                        csum[ia] += Wm[s] * math.cos(ang)
                for ia in range(nj):
                    xp[angle_idx[ia]] = math.atan2(ssum[ia], csum[ia])
                for s in range(m):
                    for k in range(n):
                        sigp[s, k] = dx[s, k] - xp[k]
                    for ai in angle_idx:
                        sigp[s, ai] = _wrap1(sigp[s, ai])
                for i in range(n):
                    for k in range(n):
                        Pp[i, k] = 0.0
                for s in range(m):
                    for i in range(n):
                        f = sigp[s, i] * Wc[s]
                        for k in range(n):
                            Pp[i, k] += f * sigp[s, k]
                for i in range(n):
                    for k in range(n):
                        Pp[i, k] += Q[i, k]
                ok, e = _sigma_points(xp, Pp, c_sig, angle_idx, jit, A, U, T, sig)
                ev += e
                for i in range(n):
                    for k in range(i + 1, n):
                        sm = 0.5 * (Pp[i, k] + Pp[k, i])
                        Pp[i, k] = sm
                        Pp[k, i] = sm
        if not ok:  # the prediction failed: keep the last posterior
            for i in range(n):
                xp[i] = x_keep[i]
                for k in range(n):
                    Pp[i, k] = P_keep[i, k]
        else:
            # ---- update: unscented transform of the measurement
            for k in range(n):
                xb[k] = xp[k]
            for ai in angle_idx:
                xb[ai] = _wrap1(xb[ai])
            _measure(
                sig, xb, offset, d, a, ca, sa, T0, mirror, s_link, s_prox, s_dist, s_Rm, s_dc,
                s_mode, s_lever, s_m0, gsign, g, ws, H,
            )  # fmt: skip
            for k in range(nz):
                zp[k] = 0.0
            for s in range(m):
                for k in range(nz):
                    zp[k] += Wm[s] * H[s, k]
            for s in range(m):
                for k in range(nz):
                    dy[s, k] = H[s, k] - zp[k]
                for k in range(n):
                    dx[s, k] = sig[s, k] - xp[k]
                for ai in angle_idx:
                    dx[s, ai] = _wrap1(dx[s, ai])
            for i in range(nz):
                for k in range(nz):
                    S[i, k] = 0.0
            for s in range(m):
                for i in range(nz):
                    f = dy[s, i] * Wc[s]
                    for k in range(nz):
                        S[i, k] += f * dy[s, k]
            for i in range(nz):  # + R, then ½(S + Sᵀ)
                for k in range(nz):
                    S[i, k] += Rn[i, k]
            for i in range(nz):
                for k in range(i + 1, nz):
                    sm = 0.5 * (S[i, k] + S[k, i])
                    S[i, k] = sm
                    S[k, i] = sm
            for i in range(n):
                for k in range(nz):
                    Pxz[i, k] = 0.0
            for s in range(m):
                for i in range(n):
                    f = dx[s, i] * Wc[s]
                    for k in range(nz):
                        Pxz[i, k] += f * dy[s, k]
            for k in range(nz):
                y[k] = Z[j, k] - zp[k]
            if _chol_upper(S, SU, nz):  # S = Uᵀ U: the gain through U
                v = _gain_chol(SU, Pxz, y, xp, Pp, Y, wv, xn, Pn, T)
                ok = True
            else:  # S not positive definite (negative weights): filterpy's S⁻¹
                ok = _inv(S, SI, W, nz)
                if ok:
                    v = _gain_inv(S, SI, Pxz, y, xp, Pp, K, KS, yS, xn, Pn, T)
            if ok:
                for ai in angle_idx:
                    xn[ai] = _wrap1(xn[ai])
                for i in range(n):
                    if not math.isfinite(xn[i]):
                        ok = False
                for k in range(nz):
                    if not math.isfinite(y[k]):
                        ok = False
            if ok:  # P must stay symmetric positive definite (jitter if needed)
                ok, e = _regularise(Pn, U, T, n, jit)
                ev += e
            if ok:
                ok = math.isfinite(v)
        for i in range(n):
            x_prior[j, i] = xp[i]
        if ok:
            nis[j] = v
            for i in range(n):
                x[i] = xn[i]
                for k in range(n):
                    P[i, k] = Pn[i, k]
        else:  # undo the update: keep the prior (or the last posterior)
            rejected[j] = True
            nis[j] = np.nan
            for i in range(n):
                x[i] = xp[i]
                for k in range(n):
                    P[i, k] = Pp[i, k]
        jitter[j] = ev
        for i in range(n):
            xs[j, i] = x[i]
            P_diag[j, i] = P[i, i]
        if keep_P:
            for i in range(n):
                for k in range(n):
                    P_hist[j, i, k] = P[i, k]


@njit
def positions_unscented(
    xs, Ps, c_sig, Wm, Wc, jit, offset, d, a, ca, sa, T0, mirror, frames, el, wr, cov
):  # fmt: skip
    """``m5_dh_ukf._unscented_positions`` for the rows of ``xs``, ``Ps``: elbow and wrist
    (relative to the shoulder centre; ``frames`` = shoulder, elbow, wrist frame) averaged over
    the unwrapped sigma points ``x``, ``x ± U`` of the posterior (``UᵀU = (λ+n)P`` as the
    reference's factor, jitter included), and the wrist covariance. False if a factor fails
    (the reference then raises)."""
    n = xs.shape[1]
    nj = offset.shape[0]
    m = 2 * n + 1
    A = np.empty((n, n))
    U = np.empty((n, n))
    B = np.empty((n, n))
    pe = np.empty((m, 3))
    pw = np.empty((m, 3))
    o = np.empty((nj + 1, 3))
    sf, ef, wf = frames[0], frames[1], frames[2]
    sg = -1.0 if mirror else 1.0
    for j in range(xs.shape[0]):
        for i in range(n):
            for k in range(n):
                A[i, k] = c_sig * Ps[j, i, k]
        ok, _ = _regularise(A, U, B, n, jit)
        if not ok:
            return False
        for s in range(m):
            r = (s - 1) % n
            sign = 0.0 if s == 0 else (1.0 if s <= n else -1.0)
            X0, X1, X2 = T0[0, 0], T0[1, 0], T0[2, 0]
            Y0, Y1, Y2 = T0[0, 1], T0[1, 1], T0[2, 1]
            Z0, Z1, Z2 = T0[0, 2], T0[1, 2], T0[2, 2]
            o[0, 0] = o[0, 1] = o[0, 2] = 0.0
            for i in range(nj):
                q = xs[j, 3 * i]
                if sign > 0.0:
                    q = q + U[r, 3 * i]
                elif sign < 0.0:
                    q = q - U[r, 3 * i]
                th = q + offset[i]
                c = math.cos(th)
                sn = math.sin(th)
                Xn0, Xn1, Xn2 = c * X0 + sn * Y0, c * X1 + sn * Y1, c * X2 + sn * Y2
                Yr0, Yr1, Yr2 = c * Y0 - sn * X0, c * Y1 - sn * X1, c * Y2 - sn * X2
                o[i + 1, 0] = o[i, 0] + a[i] * Xn0 + d[i] * Z0
                o[i + 1, 1] = o[i, 1] + a[i] * Xn1 + d[i] * Z1
                o[i + 1, 2] = o[i, 2] + a[i] * Xn2 + d[i] * Z2
                Y0, Z0 = ca[i] * Yr0 + sa[i] * Z0, ca[i] * Z0 - sa[i] * Yr0
                Y1, Z1 = ca[i] * Yr1 + sa[i] * Z1, ca[i] * Z1 - sa[i] * Yr1
                Y2, Z2 = ca[i] * Yr2 + sa[i] * Z2, ca[i] * Z2 - sa[i] * Yr2
                X0, X1, X2 = Xn0, Xn1, Xn2
            for k in range(3):
                f = sg if k == 0 else 1.0
                pe[s, k] = f * o[ef, k] - f * o[sf, k]
                pw[s, k] = f * o[wf, k] - f * o[sf, k]
        for k in range(3):
            el[j, k] = 0.0
            wr[j, k] = 0.0
        for s in range(m):
            for k in range(3):
                el[j, k] += Wm[s] * pe[s, k]
                wr[j, k] += Wm[s] * pw[s, k]
        for i in range(3):
            for k in range(3):
                cov[j, i, k] = 0.0
        for s in range(m):
            for i in range(3):
                di = pw[s, i] - wr[j, i]
                for k in range(3):
                    cov[j, i, k] += Wc[s] * di * (pw[s, k] - wr[j, k])
    return True


#: the jitter factors ``10^k``, k = −12 … −4, of ``_RobustSqrt`` (Python's ``10.0**k``)
_JITTER = np.array([10.0**k for k in range(-12, -3)])


def loop(run):
    """The fast loop over a ``_engine._setup`` result.

    Returns the same ``_Loop`` as the reference loop (the unscented position output by
    :func:`positions_unscented`, in batches of ``_UNSCENTED_CHUNK`` posteriors).
    """

    p, chain, sensors = run.p, run.model.chain, run.sensors
    Z = np.ascontiguousarray(run.Z, dtype=float)
    n = Z.shape[0]
    dim_x = run.x0.shape[0]
    pts = run.points
    lam = pts.alpha**2 * (pts.n + pts.kappa) - pts.n
    x = np.array(run.x0, dtype=float)
    P = np.array(run.P0, dtype=float)
    xs = np.empty((n, dim_x))
    x_prior = np.empty((n, dim_x))
    x_lag = np.empty((n, dim_x))
    P_diag = np.empty((n, dim_x))
    nis = np.full(n, np.nan)
    jitter = np.zeros(n, dtype=np.int64)
    rejected = np.zeros(n, dtype=bool)
    unscented = _UnscentedOutput(run, n) if p.position_output == "unscented" else None
    step = _UNSCENTED_CHUNK if unscented is not None else max(n, 1)
    P_hist = np.empty((step if unscented is not None else 0, dim_x, dim_x))
    consts = (
        np.ascontiguousarray(run.F[:3, :3]),
        np.ascontiguousarray(run.Q, dtype=float),
        np.ascontiguousarray(run.R, dtype=float),
        np.asarray(pts.Wm, dtype=float),
        np.asarray(pts.Wc, dtype=float),
        float(lam + pts.n),
        np.asarray(run.angle_idx, dtype=np.int64),
        p.prediction == "unscented",
        _JITTER,
        np.asarray(chain.offset, dtype=float),
        np.asarray(chain.d, dtype=float),
        np.asarray(chain.a, dtype=float),
        np.cos(chain.alpha),
        np.sin(chain.alpha),
        np.ascontiguousarray(chain.T0, dtype=float),
        bool(chain.mirror),
        np.array([s.link for s in sensors], dtype=np.int64),
        np.array([s.proximal for s in sensors], dtype=np.int64),
        np.array([s.distal for s in sensors], dtype=np.int64),
        np.ascontiguousarray(np.stack([s.R_mount for s in sensors]), dtype=float),
        np.array([s.double_count for s in sensors], dtype=np.bool_),
        np.array([0 if s.lever_mode == "sensor_x" else 1 for s in sensors], dtype=np.int64),
        np.ascontiguousarray(np.stack([s.lever for s in sensors]), dtype=float),
        np.ascontiguousarray(np.stack([s.m0 for s in sensors]), dtype=float),
        float(run.gsign),
        float(GRAVITY),
    )
    ws = measure_workspace(run.model.n_joints, Z.shape[1], bool(chain.mirror))
    mdl = run.model
    frames = np.array([mdl.shoulder_frame, mdl.elbow_frame, mdl.wrist_frame], dtype=np.int64)
    for a in range(0, n, step):
        b = min(a + step, n)
        run_filter(
            x, P, Z[a:b], *consts, xs[a:b], x_prior[a:b], x_lag[a:b], P_diag[a:b], nis[a:b],
            jitter[a:b], rejected[a:b], P_hist, unscented is not None, ws,
        )  # fmt: skip
        if unscented is not None and not positions_unscented(
            xs[a:b], P_hist[: b - a], *consts[5:6], *consts[3:5], _JITTER, *consts[9:16],
            frames, unscented.el[a:b], unscented.wr[a:b], unscented.cov[a:b],
        ):  # fmt: skip
            unscented.add(a, xs[a:b], P_hist[: b - a])  # the reference's (and its error)
    return _Loop(
        xs, x_prior, x_lag, P_diag, nis, jitter, rejected, x, P,
        *((unscented.el, unscented.wr, unscented.cov) if unscented is not None else ()),
    )  # fmt: skip


def chain_measurement(pb):
    """:func:`~imututorial.methods.m5_dh_ukf.track_chain`'s measurement function: the compiled
    copy of ``joint_chain.unit_measurements`` for the chain problem ``pb``, rows of states."""
    ch = pb.model.chain
    f64 = np.ascontiguousarray
    args = (
        f64(ch.parent, dtype=np.int64), f64(ch.offset, dtype=float), f64(ch.axis, dtype=float),
        f64(ch.revolute, dtype=np.bool_), f64(pb.frames, dtype=np.int64),
        f64(pb.R_ss, dtype=float), f64(pb.levers, dtype=float),
        np.zeros((0, 3)) if pb.m0 is None else f64(pb.m0, dtype=float),
    )  # fmt: skip
    dim_z = pb.Z.shape[1]

    def hx(x):
        rows = f64(np.atleast_2d(x), dtype=float)
        out = np.empty((rows.shape[0], dim_z))
        chain_measurements(rows, *args, out)
        return out.reshape(*np.shape(x)[:-1], dim_z)

    return hx
