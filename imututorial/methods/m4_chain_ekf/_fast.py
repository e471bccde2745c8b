"""Fast engine of method 4's :func:`~imututorial.methods.m4_chain_ekf.track`: the per-arm EKF
loop compiled with numba.

The same filter as the filterpy loop (the package's ``_reference.loop``), sample by sample:
Eq. 17's prediction, the measurement model of :func:`~imututorial.methods.m4_chain_ekf.measurement`
with its forward-mode Jacobian (gyro, accelerometer, heading, camera), the camera's χ² gate with
:func:`~imututorial.methods.m4_chain_ekf.camera_noise`, the update,
:func:`~imututorial.methods.m4_chain_ekf.lock_update`, the symmetrisation, the Cholesky check,
the re-initialisation after a numerical failure and the NIS ring buffer. Setup (calibration,
trunk and head filters, inputs) and assembly are shared with the filterpy engine.

Where the arithmetic differs (the results agree to rounding; ``tests/methods/test_m4.py`` and the
contract test compare the two engines):

* the prediction uses the block-diagonal structure of ``F`` (3 × 3 per joint) and computes P on
  and above the diagonal (P stays exactly symmetric through the prediction and the IMU rows);
* the Jacobian recursion carries only the columns the girdle and shoulder angles reach until the
  elbow (the others are zero there);
* the update processes the measurement rows one after another (scalar updates for the IMU rows,
  whose noise is diagonal, one 2 × 2 update for the camera's pixel), each against the same
  linearisation: algebraically the batch update ``K = P Hᵀ S⁻¹``, ``P ← (I − K H) P (I − K H)ᵀ
  + K R Kᵀ`` (Joseph form with the optimal gain = ``P − P Hᵀ S⁻¹ H P``), and the NIS
  ``yᵀ S⁻¹ y`` as the sum of the sequential innovations' ``ν²/s``; no 14 × 14 inverse.

The reference raises (and the sample counts as a numerical failure) where Python's ``math``
functions get an infinite angle and where :func:`scipy.linalg.inv` gets a non-finite ``S``; this
engine tests the same conditions explicitly.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from imututorial.conventions import MM_PER_M
from imututorial.methods._kernels.linalg import JIT, njit, skew
from imututorial.methods.m4_chain_ekf._engine import Loop
from imututorial.methods.m4_chain_ekf._model import _axes

#: the helpers below are only called from compiled code: no Python wrappers (a quarter less
#: compile time)
_inner = numba.njit(no_cpython_wrapper=True, no_cfunc_wrapper=True, **JIT)

_NX = 15
_W = 16  # packed vector: value and 15 partial derivatives


@_inner
def _joint(V, k, axis, sign, M, th, thd, thdd, ncol):
    """``m4_chain_ekf.measurement``'s ``joint``: the packed vectors ``V[v]`` (3, 16) through
    chain angle k (``v ← R(a, θ)ᵀ v`` and the rate terms of ω = V[0] and α = V[1]); columns
    from ``ncol`` on are zero (derivatives with respect to joints not yet in the chain)."""
    a_i = axis[k]
    sg = sign[k]
    ph = -(sg * th[k])
    c, s = math.cos(ph), math.sin(ph)
    i1, i2 = (a_i + 1) % 3, (a_i + 2) % 3
    for v in range(6):
        for col in range(ncol):
            p = V[v, i1, col]
            q = V[v, i2, col]
            V[v, i1, col] = c * p - s * q
            V[v, i2, col] = s * p + c * q
    # ∂(Rᵀ v)/∂θ = (Rᵀ v) × a
    for v in range(6):
        t1 = sg * V[v, i2, 0]
        t2 = -sg * V[v, i1, 0]
        for jj in range(5):
            m = M[k, jj]
            if m != 0.0:
                V[v, i1, 1 + 3 * jj] += t1 * m
                V[v, i2, 1 + 3 * jj] += t2 * m
    # α += (ω × a) θ̇ (value and derivatives), then its ∂/∂θ̇ column
    w1 = sg * V[0, i2, 0]
    w2 = -sg * V[0, i1, 0]
    for col in range(ncol):
        V[1, i1, col] += sg * V[0, i2, col] * thd[k]
        V[1, i2, col] += -sg * V[0, i1, col] * thd[k]
    for jj in range(5):
        m = M[k, jj]
        if m != 0.0:
            V[1, i1, 2 + 3 * jj] += w1 * m
            V[1, i2, 2 + 3 * jj] += w2 * m
    V[1, a_i, 0] += sg * thdd[k]
    V[0, a_i, 0] += sg * thd[k]
    for jj in range(5):
        m = M[k, jj]
        if m != 0.0:
            V[1, a_i, 3 + 3 * jj] += sg * m
            V[0, a_i, 2 + 3 * jj] += sg * m


@_inner
def _point(V, r, Sr, out, ncol):
    """``measurement``'s ``point``: packed acceleration (3, 16) of the point r of the current
    link, ``a_o + α × r + ω × (ω × r)``, written into ``out[:, :ncol]``."""
    w0, w1, w2 = V[0, 0, 0], V[0, 1, 0], V[0, 2, 0]
    r0, r1, r2 = r[0], r[1], r[2]
    c0, c1, c2 = w1 * r2 - w2 * r1, w2 * r0 - w0 * r2, w0 * r1 - w1 * r0
    d = w0 * r0 + w1 * r1 + w2 * r2
    # d[ω × (ω × r)] = M2 dω,  M2 = −S(ω × r) − r ωᵀ + (ω·r) I (row by row)
    for i in range(3):
        ri = r[i]
        if i == 0:
            m0, m1, m2 = d - ri * w0, c2 - ri * w1, -c1 - ri * w2
        elif i == 1:
            m0, m1, m2 = -c2 - ri * w0, d - ri * w1, c0 - ri * w2
        else:
            m0, m1, m2 = c1 - ri * w0, -c0 - ri * w1, d - ri * w2
        s0, s1, s2 = Sr[i, 0], Sr[i, 1], Sr[i, 2]
        for col in range(ncol):
            a = s0 * V[1, 0, col] + s1 * V[1, 1, col] + s2 * V[1, 2, col]
            b = m0 * V[0, 0, col] + m1 * V[0, 1, col] + m2 * V[0, 2, col]
            out[i, col] = V[2, i, col] - a + b
        out[i, 0] -= 0.5 * (m0 * w0 + m1 * w1 + m2 * w2)  # M2 ω = 2 ω × (ω × r)


@_inner
def _to_sensor(Rs, A, out, ncol):
    """``out = Rsᵀ A`` for packed A (3, 16), the first ``ncol`` columns."""
    for i in range(3):
        for col in range(ncol):
            out[i, col] = Rs[0, i] * A[0, col] + Rs[1, i] * A[1, col] + Rs[2, i] * A[2, col]


@_inner
def _heading(g, mp, mm, H, row, ncol):
    """``_model._heading``: ψ (returned) and ∂ψ/∂x into ``H[row]`` (columns of g and mp
    from ``ncol`` on are zero)."""
    gv0, gv1, gv2 = g[0, 0], g[1, 0], g[2, 0]
    mv0, mv1, mv2 = mp[0, 0], mp[1, 0], mp[2, 0]
    m0, m1, m2 = mm[0], mm[1], mm[2]
    gn = math.sqrt(gv0 * gv0 + gv1 * gv1 + gv2 * gv2)
    gh0, gh1, gh2 = gv0 / gn, gv1 / gn, gv2 / gn
    cr0, cr1, cr2 = mv1 * m2 - mv2 * m1, mv2 * m0 - mv0 * m2, mv0 * m1 - mv1 * m0
    s = gh0 * cr0 + gh1 * cr1 + gh2 * cr2
    mg = m0 * gh0 + m1 * gh1 + m2 * gh2
    pg = mv0 * gh0 + mv1 * gh1 + mv2 * gh2
    c = (mv0 * m0 + mv1 * m1 + mv2 * m2) - pg * mg
    den = s * s + c * c
    if den < 1e-24:  # no horizontal field: no heading information
        for col in range(_NX):
            H[row, col] = 0.0
        return 0.0
    x0, x1, x2 = m1 * gh2 - m2 * gh1, m2 * gh0 - m0 * gh2, m0 * gh1 - m1 * gh0  # mm × ĝ
    e0, e1, e2 = m0 - mg * gh0, m1 - mg * gh1, m2 - mg * gh2
    f0, f1, f2 = mg * mv0 + pg * m0, mg * mv1 + pg * m1, mg * mv2 + pg * m2
    for col in range(_NX):
        if col + 1 >= ncol:
            H[row, col] = 0.0
            continue
        j0, j1, j2 = g[0, col + 1] / gn, g[1, col + 1] / gn, g[2, col + 1] / gn
        k0, k1, k2 = mp[0, col + 1], mp[1, col + 1], mp[2, col + 1]
        ds = (cr0 * j0 + cr1 * j1 + cr2 * j2) + (x0 * k0 + x1 * k1 + x2 * k2)
        dc = (e0 * k0 + e1 * k1 + e2 * k2) - (f0 * j0 + f1 * j1 + f2 * j2)
        H[row, col] = (c * ds - s * dc) / den
    return math.atan2(s, c)


@_inner
def _marker(th, axis, sign, M, clavicle, elbow, r_fa, v):
    """``_model._marker``: packed (3, 16) forearm unit relative to the shoulder's rest
    position (trunk frame), into ``v``."""
    for i in range(3):
        for col in range(_W):
            v[i, col] = 0.0
        v[i, 0] = r_fa[i]
    for kk in range(7):
        k = 6 - kk
        a_i = axis[k]
        sg = sign[k]
        ph = sg * th[k]
        c, s = math.cos(ph), math.sin(ph)
        i1, i2 = (a_i + 1) % 3, (a_i + 2) % 3
        for col in range(_W):
            p = v[i1, col]
            q = v[i2, col]
            v[i1, col] = c * p - s * q
            v[i2, col] = s * p + c * q
        t1 = sg * v[i2, 0]  # (v × a), subtracted: a × v
        t2 = -sg * v[i1, 0]
        for jj in range(5):
            m = M[k, jj]
            if m != 0.0:
                v[i1, 1 + 3 * jj] -= t1 * m
                v[i2, 1 + 3 * jj] -= t2 * m
        if k == 5:
            for i in range(3):
                v[i, 0] += elbow[i]
        elif k == 2:
            for i in range(3):
                v[i, 0] += clavicle[i]
    for i in range(3):
        v[i, 0] -= clavicle[i]


@_inner
def _angles(x, M, th, thd, thdd):
    """Chain angles θ = M q and their rates (7,) from the state; False where the reference
    raises (an infinite angle: ``math.cos(inf)``)."""
    ok = True
    for k in range(7):
        a = 0.0
        b = 0.0
        d = 0.0
        for jj in range(5):
            a += M[k, jj] * x[3 * jj]
            b += M[k, jj] * x[3 * jj + 1]
            d += M[k, jj] * x[3 * jj + 2]
        th[k], thd[k], thdd[k] = a, b, d
        if math.isinf(a):
            ok = False
    return ok


@_inner
def measurement(
    th, thd, thdd, M, axis, sign, pts, skews, R_ua, R_fa, inputs, heading, h, H, ws, nc_shoulder
):
    """``m4_chain_ekf.measurement`` without the camera rows: ``h`` (12 or 14,) and ``H``
    (…, 15) written in place (rows 0-11, and 12-13 with ``heading``).

    ``pts`` (4, 3): clavicle, elbow, r_ua, r_fa (m) and ``skews`` (4, 3, 3) their cross-product
    matrices; ``inputs`` (6, 3): ω_T, g_T, m_ua_T, m_fa_T, measured mag_ua, mag_fa; ``ws``
    (10, 3, 16) workspace (0-5: the packed vectors, then scratch); ``nc_shoulder``: the packed
    columns the girdle and shoulder angles reach (value + 3 per joint they depend on).
    """
    V = ws[:6]  # V[v] (3, 16): 0 ω, 1 α, 2 origin acceleration, 3 gravity up, 4, 5 fields
    for v in range(6):
        for i in range(3):
            for col in range(_W):
                V[v, i, col] = 0.0
    for i in range(3):
        V[0, i, 0] = inputs[0, i]
        V[3, i, 0] = inputs[1, i]
        V[4, i, 0] = inputs[2, i]
        V[5, i, 0] = inputs[3, i]
    acc = ws[6]
    S = ws[7]
    gs = ws[8]
    ms = ws[9]
    ncol = nc_shoulder
    for k in range(5):
        if k == 2:  # the shoulder joint: the origin moves to the end of the clavicle
            _point(V, pts[0], skews[0], V[2], ncol)
        _joint(V, k, axis, sign, M, th, thd, thdd, ncol)
    for link in range(2):
        if link == 1:
            ncol = H.shape[1] + 1  # all columns (a run-time value: one specialisation)
            _point(V, pts[1], skews[1], V[2], ncol)
            for k in range(5, 7):
                _joint(V, k, axis, sign, M, th, thd, thdd, ncol)
        Rs = R_ua if link == 0 else R_fa
        _point(V, pts[2 + link], skews[2 + link], acc, ncol)
        for i in range(3):
            for col in range(ncol):
                acc[i, col] += V[3, i, col]
        row = 6 * link
        for part in range(2):
            _to_sensor(Rs, V[0] if part == 0 else acc, S, ncol)
            for i in range(3):
                r = row + 3 * part + i
                h[r] = S[i, 0]
                for col in range(_NX):
                    H[r, col] = S[i, col + 1] if col + 1 < ncol else 0.0
        if heading:
            _to_sensor(Rs, V[3], gs, ncol)
            _to_sensor(Rs, V[4 + link], ms, ncol)
            h[12 + link] = _heading(gs, ms, inputs[4 + link], H, 12 + link, ncol)


@_inner
def _camera(th, M, axis, sign, pts, R_T_cam, d_T, intr, h, H, row, v, pc):
    """``_model._camera``: the pixel [u, v] into ``h[row:row + 2]`` and its Jacobian into
    ``H[row:row + 2]``; ``v`` (3, 16) gets the packed marker (trunk frame)."""
    _marker(th, axis, sign, M, pts[0], pts[1], pts[3], v)
    _to_sensor(R_T_cam, v, pc, v.shape[1])
    for i in range(3):
        pc[i, 0] -= R_T_cam[0, i] * d_T[0] + R_T_cam[1, i] * d_T[1] + R_T_cam[2, i] * d_T[2]
    fx, fy, cx, cy = intr[0], intr[1], intr[2], intr[3]
    X, Y, Z = pc[0, 0], pc[1, 0], pc[2, 0]
    h[row] = fx * X / Z + cx
    h[row + 1] = fy * Y / Z + cy
    for col in range(_NX):
        H[row, col] = fx * (pc[0, col + 1] * Z - X * pc[2, col + 1]) / (Z * Z)
        H[row + 1, col] = fy * (pc[1, col + 1] * Z - Y * pc[2, col + 1]) / (Z * Z)


@_inner
def _camera_noise(v, R_T_cam, d_T, intr, cam, Rc):
    """``m4_chain_ekf.camera_noise`` (2, 2) into ``Rc`` from the marker's value ``v[:, 0]``;
    ``cam`` = (σ_px, σ_θ, σ_d in m, gate)."""
    m = np.empty(3)
    for i in range(3):
        m[i] = v[i, 0] - d_T[i]
    pc = np.empty(3)
    for i in range(3):
        pc[i] = R_T_cam[0, i] * m[0] + R_T_cam[1, i] * m[1] + R_T_cam[2, i] * m[2]
    fx, fy = intr[0], intr[1]
    X, Y, Z = pc[0], pc[1], pc[2]
    J = np.zeros((2, 3))
    J[0, 0] = fx / Z
    J[0, 2] = -fx * X / (Z * Z)
    J[1, 1] = fy / Z
    J[1, 2] = -fy * Y / (Z * Z)
    S = skew(pc)
    sd = cam[2]
    so2 = cam[1] ** 2
    C = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            C[a, b] = so2 * (S[a, 0] * S[b, 0] + S[a, 1] * S[b, 1] + S[a, 2] * S[b, 2]) + (
                sd * sd if a == b else 0.0
            )
    px2 = cam[0] ** 2
    for a in range(2):
        JC0 = J[a, 0] * C[0, 0] + J[a, 1] * C[1, 0] + J[a, 2] * C[2, 0]
        JC1 = J[a, 0] * C[0, 1] + J[a, 1] * C[1, 1] + J[a, 2] * C[2, 1]
        JC2 = J[a, 0] * C[0, 2] + J[a, 1] * C[1, 2] + J[a, 2] * C[2, 2]
        for b in range(2):
            Rc[a, b] = (px2 if a == b else 0.0) + (JC0 * J[b, 0] + JC1 * J[b, 1] + JC2 * J[b, 2])


@_inner
def _lock(x, P, std, PH):
    """``m4_chain_ekf.lock_update`` in place; returns the weight, or −1 where the reference
    raises (``math.cos`` of an infinite q₂)."""
    if math.isinf(x[3]):
        return -1.0
    c2 = math.cos(x[3])
    if not math.isfinite(std) or abs(c2) >= 0.5:
        return 0.0
    w = 1.0 - (c2 / 0.5) ** 2
    s2 = math.sin(x[3])
    h = s2 * x[1] + x[7]
    H3 = c2 * x[1]
    for i in range(_NX):
        PH[i] = P[i, 1] * s2 + P[i, 3] * H3 + P[i, 7]
    S = (s2 * PH[1] + H3 * PH[3] + PH[7]) + (std / w) ** 2
    for i in range(_NX):
        x[i] -= PH[i] / S * h
    for i in range(_NX):
        Ki = PH[i] / S
        for j in range(_NX):
            P[i, j] -= Ki * PH[j]
    return w


@_inner
def _cholesky_min(P, L):
    """``_model._cholesky_min``: smallest diagonal of P's Cholesky factor, −1 if P is not
    positive definite."""
    n = P.shape[0]
    low = math.inf
    for j in range(n):
        s = P[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return -1.0
        d = math.sqrt(s)
        L[j, j] = d
        low = min(low, d)
        for i in range(j + 1, n):
            t = P[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
    return low


@_inner
def _predict(x, P, F, Q, FP):
    """``x ← F x``, ``P ← F P Fᵀ + Q`` for the block-diagonal F of Eq. 17 (3 × 3 per joint);
    P is computed on and above the diagonal and mirrored (exactly symmetric)."""
    xn = np.empty(_NX)
    for i in range(_NX):
        b = 3 * (i // 3)
        xn[i] = F[i, b] * x[b] + F[i, b + 1] * x[b + 1] + F[i, b + 2] * x[b + 2]
        for c in range(_NX):
            FP[i, c] = F[i, b] * P[b, c] + F[i, b + 1] * P[b + 1, c] + F[i, b + 2] * P[b + 2, c]
    for i in range(_NX):
        x[i] = xn[i]
    for i in range(_NX):
        for j in range(i, _NX):
            b = 3 * (j // 3)
            v = (FP[i, b] * F[j, b] + FP[i, b + 1] * F[j, b + 1] + FP[i, b + 2] * F[j, b + 2]) + Q[
                i, j
            ]
            P[i, j] = v
            P[j, i] = v


@_inner
def _update_scalar(P, Hi, r, nu, dx, PH):
    """One scalar measurement row (noise variance r, innovation ν against the running state):
    ``P ← P − P hᵀ h P / s``, ``dx += P hᵀ ν / s``; returns ``ν²/s`` (NaN if s ≤ 0)."""
    for a in range(_NX):
        t = 0.0
        for c in range(_NX):
            t += P[a, c] * Hi[c]
        PH[a] = t
    s = r
    for a in range(_NX):
        s += Hi[a] * PH[a]
    if not s > 0.0:
        return math.nan
    for a in range(_NX):
        dx[a] += PH[a] / s * nu
    for a in range(_NX):
        pa = PH[a] / s
        for b in range(_NX):
            P[a, b] -= pa * PH[b]
    return nu * nu / s


@_inner
def _update_pair(P, H2, Rc, nu0, nu1, dx, PH2):
    """The camera's two rows together (2 × 2 noise ``Rc``); returns ``νᵀ S⁻¹ ν`` (NaN if S is
    not positive definite)."""
    for a in range(_NX):
        t0 = 0.0
        t1 = 0.0
        for c in range(_NX):
            t0 += P[a, c] * H2[0, c]
            t1 += P[a, c] * H2[1, c]
        PH2[a, 0] = t0
        PH2[a, 1] = t1
    s00, s01, s10, s11 = Rc[0, 0], Rc[0, 1], Rc[1, 0], Rc[1, 1]
    for a in range(_NX):
        s00 += H2[0, a] * PH2[a, 0]
        s01 += H2[0, a] * PH2[a, 1]
        s10 += H2[1, a] * PH2[a, 0]
        s11 += H2[1, a] * PH2[a, 1]
    det = s00 * s11 - s01 * s10
    if not (det > 0.0 and s00 > 0.0):
        return math.nan
    i00, i01, i10, i11 = s11 / det, -s01 / det, -s10 / det, s00 / det
    for a in range(_NX):
        k0 = PH2[a, 0] * i00 + PH2[a, 1] * i10
        k1 = PH2[a, 0] * i01 + PH2[a, 1] * i11
        dx[a] += k0 * nu0 + k1 * nu1
        for b in range(_NX):
            P[a, b] -= k0 * PH2[b, 0] + k1 * PH2[b, 1]
    return nu0 * (i00 * nu0 + i01 * nu1) + nu1 * (i10 * nu0 + i11 * nu1)


@_inner
def _all_finite(A):
    """Whether every entry of the 2-D ``A`` is finite (a vectorisable reduction)."""
    ok = True
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            ok &= math.isfinite(A[i, j])
    return ok


@_inner
def _sum_is_finite(x, P):
    """``math.isfinite(x.sum() + P.sum())`` of the reference: every entry finite and the sum
    not overflowing (summed only when an entry is large enough for that)."""
    ok = True
    big = False
    for i in range(_NX):
        ok &= math.isfinite(x[i])
        big |= abs(x[i]) > 1e300
        for k in range(_NX):
            ok &= math.isfinite(P[i, k])
            big |= abs(P[i, k]) > 1e300
    if not ok or not big:
        return ok
    sx = 0.0
    sp = 0.0
    for i in range(_NX):
        sx += x[i]
        for k in range(_NX):
            sp += P[i, k]
    return math.isfinite(sx + sp)


@njit
def _run(state, samples, arm, settings, out, flags):
    """The per-sample loop of ``_reference.loop`` (see the module docstring), its arrays in six
    tuples (:func:`loop` builds them): the filter ``state`` (``x``, ``P``, ``exceed`` updated in
    place), the per-sample inputs, the ``arm`` model, the noise and NIS ``settings``, the
    per-sample outputs and the per-sample ``flags``; the final ``diverged`` is returned; with
    ``keep_P`` every sample's posterior P goes into ``P_post`` (n, 15, 15)."""
    x, P, P0, F, Q, exceed, diverged = state
    z_imu, inputs, has_cam, cam_uv, R_T_cam, d_T, intr = samples
    M, axis, sign, pts, skews, R_ua, R_fa, nc_shoulder, heading = arm
    r_imu, sig_imu, cam, lock_std, window, nis_fraction, bound_imu, bound_cam, offset = settings
    X, P_diag, innov, cam_innov, nis_out, nis_ratio, nis_frac, cam_d2, chol, lock_w = out
    cam_rejected, failure, div_out, keep_P, P_post = flags
    n = z_imu.shape[0]
    n_imu = r_imu.shape[0]
    m_max = n_imu + 2
    h = np.zeros(m_max)
    H = np.zeros((m_max, _NX))
    y = np.zeros(m_max)
    ws = np.zeros((10, 3, _W))
    mk = np.zeros((3, _W))
    pc = np.zeros((3, _W))
    Rc = np.zeros((2, 2))
    th, thd, thdd = np.zeros(7), np.zeros(7), np.zeros(7)
    FP = np.zeros((_NX, _NX))
    L = np.zeros((_NX, _NX))
    PH = np.zeros(_NX)
    PH2 = np.zeros((_NX, 2))
    dx = np.zeros(_NX)
    x_good = np.zeros(_NX)
    n_exceed = 0
    for i in range(window):
        n_exceed += int(exceed[i])
    for j in range(n):
        for i in range(_NX):
            x_good[i] = x[i]
        _predict(x, P, F, Q, FP)
        used_cam = False
        ok = _angles(x, M, th, thd, thdd)
        if ok:
            measurement(
                th, thd, thdd, M, axis, sign, pts, skews, R_ua, R_fa, inputs[j], heading, h, H, ws,
                nc_shoulder,
            )  # fmt: skip
            for i in range(12):
                y[i] = z_imu[j, i] - h[i]
            if heading:
                y[12] = 0.0 - h[12]
                y[13] = 0.0 - h[13]
            if has_cam[j]:
                Rj = R_T_cam[j]
                _camera(th, M, axis, sign, pts, Rj, d_T, intr, h, H, n_imu, mk, pc)
                yc0 = cam_uv[j, 0] - h[n_imu]
                yc1 = cam_uv[j, 1] - h[n_imu + 1]
                _camera_noise(mk, Rj, d_T, intr, cam, Rc)
                # the gate: Sc = Hc P Hc^T + Rc against the predicted P
                s00 = 0.0
                s01 = 0.0
                s11 = 0.0
                for c in range(_NX):
                    t0 = 0.0
                    t1 = 0.0
                    for k in range(_NX):
                        t0 += H[n_imu, k] * P[k, c]
                        t1 += H[n_imu + 1, k] * P[k, c]
                    s00 += t0 * H[n_imu, c]
                    s01 += t0 * H[n_imu + 1, c]
                    s11 += t1 * H[n_imu + 1, c]
                a = s00 + Rc[0, 0]
                b = s01 + Rc[0, 1]
                d = s11 + Rc[1, 1]
                d2 = d * yc0**2 - 2 * b * yc0 * yc1 + a * yc1**2
                d2 /= a * d - b * b
                cam_d2[j] = d2
                if d2 <= cam[3]:
                    used_cam = True
                    y[n_imu] = yc0
                    y[n_imu + 1] = yc1
                else:
                    cam_rejected[j] = True
            m = n_imu + 2 if used_cam else n_imu
            # scipy.linalg.inv refuses a non-finite S (the reference's ValueError)
            ok = _all_finite(P) and _all_finite(H[:m]) and (not used_cam or _all_finite(Rc))
        nis = math.inf
        if ok:
            for i in range(_NX):
                dx[i] = 0.0
            nis = 0.0
            for i in range(n_imu):
                nu = y[i]
                for c in range(_NX):
                    nu -= H[i, c] * dx[c]
                nis += _update_scalar(P, H[i], r_imu[i], nu, dx, PH)
            if used_cam:
                nu0 = y[n_imu]
                nu1 = y[n_imu + 1]
                for c in range(_NX):
                    nu0 -= H[n_imu, c] * dx[c]
                    nu1 -= H[n_imu + 1, c] * dx[c]
                nis += _update_pair(P, H[n_imu:], Rc, nu0, nu1, dx, PH2)
            for i in range(_NX):
                x[i] += dx[i]
            w = _lock(x, P, lock_std, PH)
            if w < 0.0:
                ok = False
            else:
                lock_w[j] = w
        for i in range(_NX):
            for k in range(i + 1, _NX):
                v = 0.5 * (P[i, k] + P[k, i])
                P[i, k] = v
                P[k, i] = v
        if ok:
            ok = _sum_is_finite(x, P)
        chol[j] = _cholesky_min(P, L) if ok else -1.0
        if not ok:
            nis = math.inf
        if ok and chol[j] > 0.0 and math.isfinite(nis):
            e = 0.0
            for i in range(n_imu):
                t = y[i] / sig_imu[i]
                e += t * t
            innov[j] = math.sqrt(e)
            if used_cam:
                cam_innov[j] = math.hypot(y[n_imu], y[n_imu + 1])
        else:
            failure[j] = True
            diverged = True
            for i in range(_NX):
                x[i] = x_good[i] if math.isfinite(x_good[i]) else 0.0
            for i in range(_NX):
                for k in range(_NX):
                    P[i, k] = P0[i, k]
            nis = math.inf
            innov[j] = math.inf
        ratio = nis / (bound_cam if used_cam else bound_imu)
        over = not ratio <= 1.0
        pos = (offset + j) % window
        n_exceed += int(over) - int(exceed[pos])
        exceed[pos] = over
        frac = n_exceed / window
        if frac >= nis_fraction:
            diverged = True
        nis_out[j] = nis
        nis_ratio[j] = ratio
        nis_frac[j] = frac
        div_out[j] = diverged
        for i in range(_NX):
            X[j, i] = x[i]
            P_diag[j, i] = P[i, i]
        if keep_P:
            for i in range(_NX):
                for k in range(_NX):
                    P_post[j, i, k] = P[i, k]
    return diverged


def loop(s, keep_P=False):
    """The fast engine's loop: ``_reference.loop``'s output (a ``_engine.Loop``) from the same
    ``_engine.Setup`` (``keep_P``: with every sample's posterior covariance)."""
    p, model, n, n_imu = s.p, s.model, s.n, s.n_imu
    f64 = np.ascontiguousarray
    ax = _axes(model.side)
    axis = np.array([a for a, _ in ax], dtype=np.int64)
    sign = np.array([sg for _, sg in ax], dtype=float)
    pts = np.array([model.clavicle, model.elbow, model.r_ua, model.r_fa], dtype=float)
    skews = f64(np.array(model.skews, dtype=float))
    # the girdle and shoulder angles (chain angles 0-4) depend on the joints up to the last
    # non-zero column of M's first five rows: their packed vectors have 1 + 3 (j + 1) columns
    used = np.flatnonzero(np.any(model.M[:5] != 0.0, axis=0))
    nc_shoulder = int(1 + 3 * (used.max() + 1))
    inputs = f64(np.stack([s.w_T, s.g_T, s.m_ua_T, s.m_fa_T, s.mag_ua, s.mag_fa], axis=1))
    has_cam = np.zeros(n, dtype=bool)
    cam_uv = np.zeros((n, 2))
    for i, uv in s.cam_at.items():
        has_cam[i] = True
        cam_uv[i] = uv
    if s.cam_at:
        R_T_cam = f64(s.R_T_cam, dtype=float)
        d_T = f64(s.c.camera_shoulder_m, dtype=float)
        intr = f64(s.K, dtype=float)
    else:
        R_T_cam, d_T, intr = np.zeros((1, 3, 3)), np.zeros(3), np.zeros(4)
    cam = np.array(
        [
            p.pixel_noise,
            p.camera_orientation_std,
            p.camera_position_std_mm / MM_PER_M,
            p.camera_gate,
        ],
        dtype=float,
    )
    x = s.x.copy()
    P = f64(s.P.copy())
    exceed = s.exceed.copy()
    X = np.empty((n, 15))
    P_diag = np.empty((n, 15))
    innov = np.empty(n)
    cam_innov = np.full(n, np.nan)
    nis = np.empty(n)
    nis_ratio = np.empty(n)
    nis_frac = np.empty(n)
    cam_d2 = np.full(n, np.nan)
    chol = np.empty(n)
    lock_w = np.zeros(n)
    cam_rejected = np.zeros(n, dtype=bool)
    failure = np.zeros(n, dtype=bool)
    div_out = np.zeros(n, dtype=bool)
    P_post = np.empty((n if keep_P else 0, _NX, _NX))
    state = (x, P, f64(s.P0), f64(s.F), f64(s.Q), exceed, bool(s.diverged))
    samples = (f64(s.z_imu, dtype=float), inputs, has_cam, cam_uv, R_T_cam, d_T, intr)
    arm = (
        f64(model.M, dtype=float),
        axis,
        sign,
        pts,
        skews,
        f64(model.R_ua, dtype=float),
        f64(model.R_fa, dtype=float),
        nc_shoulder,
        bool(p.use_heading),
    )
    settings = (
        f64(np.diag(s.R_imu)),
        f64(s.sig_imu),
        cam,
        float(p.lock_rate_std),
        int(p.nis_window),
        float(p.nis_fraction),
        float(s.bound[n_imu]),
        float(s.bound[n_imu + 2]),
        int(s.offset),
    )
    out = (X, P_diag, innov, cam_innov, nis, nis_ratio, nis_frac, cam_d2, chol, lock_w)
    flags = (cam_rejected, failure, div_out, bool(keep_P), P_post)
    diverged = _run(state, samples, arm, settings, out, flags)
    return Loop(
        X, P_diag, innov, cam_innov, nis, nis_ratio, nis_frac, cam_d2, cam_rejected, chol,
        failure, div_out, lock_w, x, P, exceed, bool(diverged), P_post if keep_P else None,
    )  # fmt: skip


@_inner
def _mul3(A, B, out):
    """``out = A B`` (3 × 3)."""
    for i in range(3):
        for k in range(3):
            out[i, k] = A[i, 0] * B[0, k] + A[i, 1] * B[1, k] + A[i, 2] * B[2, k]


@_inner
def _rot_into(axis, phi, out):
    """``_model._rot(axis, phi)`` into ``out``."""
    c, s = math.cos(phi), math.sin(phi)
    i1, i2 = (axis + 1) % 3, (axis + 2) % 3
    for i in range(3):
        for k in range(3):
            out[i, k] = 0.0
    out[axis, axis] = 1.0
    out[i1, i1] = c
    out[i1, i2] = -s
    out[i2, i1] = s
    out[i2, i2] = c


@njit
def _kinematics(q, M, axis, sign, R_WT, R_ua, R_fa, clavicle, la, lf, R_WU, R_WF, el, wr, sh):
    """``_engine.kinematics`` per sample from the joint angles ``q`` (n, 5) (the chain
    angles ``M q[j]``)."""
    r = np.empty((7, 3, 3))
    th = np.empty(7)
    C, U, F = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    T1, T2 = np.empty((3, 3)), np.empty((3, 3))
    for j in range(q.shape[0]):
        for k in range(7):
            t = 0.0
            for i in range(5):
                t += q[j, i] * M[k, i]
            th[k] = t
        for k in range(7):
            _rot_into(axis[k], sign[k] * th[k], r[k])
        _mul3(r[0], r[1], C)  # R_TC
        _mul3(C, r[2], T1)
        _mul3(T1, r[3], T2)
        _mul3(T2, r[4], U)  # R_TU
        _mul3(U, r[5], T1)
        _mul3(T1, r[6], F)  # R_TF
        W = R_WT[j]
        _mul3(W, U, T1)
        _mul3(T1, R_ua, R_WU[j])
        _mul3(W, F, T1)
        _mul3(T1, R_fa, R_WF[j])
        for i in range(3):
            e = U[i, 2] * -la  # R_TU (0, 0, −la), and the forearm's (0, 0, −lf) after it
            T2[0, i] = e
            T2[1, i] = e + F[i, 2] * -lf
            T2[2, i] = C[i, 0] * clavicle[0] + C[i, 1] * clavicle[1] + C[i, 2] * clavicle[2]
        for i in range(3):
            el[j, i] = W[i, 0] * T2[0, 0] + W[i, 1] * T2[0, 1] + W[i, 2] * T2[0, 2]
            wr[j, i] = W[i, 0] * T2[1, 0] + W[i, 1] * T2[1, 1] + W[i, 2] * T2[1, 2]
            sh[j, i] = W[i, 0] * T2[2, 0] + W[i, 1] * T2[2, 1] + W[i, 2] * T2[2, 2]


def kinematics(angles, model, R_WT):
    """The compiled copy of ``_engine.kinematics`` (the same values to rounding; the
    ``frames`` of ``_engine.outputs``)."""
    q = np.ascontiguousarray(angles, dtype=float)
    ax = _axes(model.side)
    axis = np.array([a for a, _ in ax], dtype=np.int64)
    sign = np.array([sg for _, sg in ax], dtype=float)
    n = q.shape[0]
    R_WU, R_WF = np.empty((n, 3, 3)), np.empty((n, 3, 3))
    el, wr, sh = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    f64 = np.ascontiguousarray
    _kinematics(
        q, f64(model.M, dtype=float), axis, sign, f64(R_WT, dtype=float),
        f64(model.R_ua, dtype=float), f64(model.R_fa, dtype=float),
        f64(model.clavicle, dtype=float), float(model.la), float(model.lf), R_WU, R_WF, el, wr, sh,
    )  # fmt: skip
    return R_WU, R_WF, el, wr, sh
