"""Method 1's fast engine: the Kalman filter loop of
:func:`imututorial.methods.m1_kf_quest.orientation`, compiled.

The setup (transition matrices, measurements, the start) and the assembly (QUEST or the
decoupled attitude, state, diagnostics) are the method's own; this replaces its filterpy
loop (``KalmanFilter.predict`` / ``update`` per sample, and the magnetic gate) and the
per-sample Python of its assembly. The loop relies on a block-diagonal covariance:
:func:`supports` says when a state lacks it, and the method's dispatcher then runs its
reference loop.
"""

from __future__ import annotations

import numpy as np

from imututorial.methods._kernels import linalg as kernels
from imututorial.methods._kernels.linalg import njit
from imututorial.methods.aiding import GateState


@njit
def _predict3(x, P, F, Q, FP):
    """``x ← F x``, ``P ← F P Fᵀ + Q`` in place for a 3-state filter — filterpy's ``predict``
    (:func:`~imututorial.methods._kernels.linalg.kf_predict`) written out; ``FP`` work (3, 3)."""
    x0 = F[0, 0] * x[0] + F[0, 1] * x[1] + F[0, 2] * x[2]
    x1 = F[1, 0] * x[0] + F[1, 1] * x[1] + F[1, 2] * x[2]
    x2 = F[2, 0] * x[0] + F[2, 1] * x[1] + F[2, 2] * x[2]
    x[0], x[1], x[2] = x0, x1, x2
    for i in range(3):
        for j in range(3):
            FP[i, j] = F[i, 0] * P[0, j] + F[i, 1] * P[1, j] + F[i, 2] * P[2, j]
    for i in range(3):
        for j in range(3):
            P[i, j] = (FP[i, 0] * F[j, 0] + FP[i, 1] * F[j, 1] + FP[i, 2] * F[j, 2]) + Q[i, j]


@njit
def _update3(x, P, z, R, W):
    """Joseph-form update with ``H = I₃`` in place — filterpy's ``update``
    (:func:`~imututorial.methods._kernels.linalg.kf_update`) written out for 3×3; ``W`` work
    (5, 3, 3)."""
    S, SI, K, A, KR = W[0], W[1], W[2], W[3], W[4]
    for i in range(3):
        for j in range(3):
            S[i, j] = P[i, j] + R[i, j]
    # S⁻¹ by cofactors (S is symmetric positive definite)
    c00 = S[1, 1] * S[2, 2] - S[1, 2] * S[2, 1]
    c01 = S[1, 2] * S[2, 0] - S[1, 0] * S[2, 2]
    c02 = S[1, 0] * S[2, 1] - S[1, 1] * S[2, 0]
    det = S[0, 0] * c00 + S[0, 1] * c01 + S[0, 2] * c02
    SI[0, 0] = c00 / det
    SI[1, 0] = c01 / det
    SI[2, 0] = c02 / det
    SI[0, 1] = (S[0, 2] * S[2, 1] - S[0, 1] * S[2, 2]) / det
    SI[1, 1] = (S[0, 0] * S[2, 2] - S[0, 2] * S[2, 0]) / det
    SI[2, 1] = (S[0, 1] * S[2, 0] - S[0, 0] * S[2, 1]) / det
    SI[0, 2] = (S[0, 1] * S[1, 2] - S[0, 2] * S[1, 1]) / det
    SI[1, 2] = (S[0, 2] * S[1, 0] - S[0, 0] * S[1, 2]) / det
    SI[2, 2] = (S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]) / det
    for i in range(3):
        for j in range(3):
            K[i, j] = P[i, 0] * SI[0, j] + P[i, 1] * SI[1, j] + P[i, 2] * SI[2, j]
    y0, y1, y2 = z[0] - x[0], z[1] - x[1], z[2] - x[2]
    for i in range(3):
        x[i] += K[i, 0] * y0 + K[i, 1] * y1 + K[i, 2] * y2
    for i in range(3):
        for j in range(3):
            A[i, j] = P[i, j] - (K[i, 0] * P[0, j] + K[i, 1] * P[1, j] + K[i, 2] * P[2, j])
            KR[i, j] = K[i, 0] * R[0, j] + K[i, 1] * R[1, j] + K[i, 2] * R[2, j]
    for i in range(3):
        for j in range(3):
            P[i, j] = (A[i, j] - (A[i, 0] * K[j, 0] + A[i, 1] * K[j, 1] + A[i, 2] * K[j, 2])) + (
                KR[i, 0] * K[j, 0] + KR[i, 1] * K[j, 1] + KR[i, 2] * K[j, 2]
            )


@njit
def _loop(x, P, A, z, usable, Q, R, gate_on, gate, tol, start, xs, ptr, used):
    # P, Q, R and every A[j] are block-diagonal (gravity, field): the 6-state filter is two
    # 3-state filters, and the field block is left alone where the field is not used (the
    # update with H = [I₃ 0] of the reference changes neither its x nor its P).
    n = z.shape[0]
    xg, xm = x[:3].copy(), x[3:].copy()
    Pg, Pm = P[:3, :3].copy(), P[3:, 3:].copy()
    Qg, Qm = Q[:3, :3].copy(), Q[3:, 3:].copy()
    Rg, Rm = R[:3, :3].copy(), R[3:, 3:].copy()
    W = np.empty((5, 3, 3))
    ug = np.empty(3)
    for j in range(start, n):
        Aj = A[j]
        _predict3(xg, Pg, Aj[:3, :3], Qg, W[0])
        _predict3(xm, Pm, Aj[3:, 3:], Qm, W[0])
        ok = usable[j]
        if ok and gate_on:  # the dip against the predicted gravity
            ng = np.sqrt(xg[0] * xg[0] + xg[1] * xg[1] + xg[2] * xg[2])
            if ng > 0.0:
                ug[0], ug[1], ug[2] = xg[0] / ng, xg[1] / ng, xg[2] / ng
            else:
                ug[0], ug[1], ug[2] = 0.0, 0.0, 1.0
            ok = kernels.mag_gate_accept(gate, z[j, 3:], ug, tol[0], tol[1], tol[2], tol[3])
        _update3(xg, Pg, z[j, :3], Rg, W)
        if ok:
            _update3(xm, Pm, z[j, 3:], Rm, W)
        used[j] = ok
        for i in range(3):
            xs[j, i] = xg[i]
            xs[j, 3 + i] = xm[i]
        ptr[j] = Pg[0, 0] + Pg[1, 1] + Pg[2, 2] + Pm[0, 0] + Pm[1, 1] + Pm[2, 2]
    for i in range(3):  # element loops (an array assignment compiles a shape check)
        x[i], x[3 + i] = xg[i], xm[i]
        for k in range(3):
            P[i, k], P[3 + i, 3 + k] = Pg[i, k], Pm[i, k]
    return x, P


def supports(P) -> str | None:
    """``None`` if :func:`filter_loop` can continue from the covariance ``P`` (6, 6), else the
    reason it cannot.

    The compiled loop relies on the block-diagonal ``P`` every run of the method has (its
    ``P₀``, ``Q``, ``R`` and transitions are; the filter keeps it so exactly); a state with
    coupled gravity and field blocks (made by hand) is for the reference loop.
    """
    P = np.asarray(P, dtype=float)
    if np.any(P[:3, 3:] != 0.0) or np.any(P[3:, :3] != 0.0):
        return "the covariance couples the gravity and field blocks"
    return None


def filter_loop(x, P, A, z, usable, Q, R, R_g, gate, start, xs, ptr, used):
    """``imututorial.methods.m1_kf_quest._filter_loop`` (same arguments and results) for a
    ``P`` that :func:`supports` accepts: rows ``start:`` of ``xs``, ``ptr``, ``used`` filled;
    returns ``(x, P, gate_state)``."""
    P = np.asarray(P, dtype=float)
    g = np.full(3, np.nan)
    tol = np.zeros(4)
    if gate is not None:
        s = gate.state
        g[:] = (s.norm_ref, s.dip_ref, s.rejected_s)
        tol[:] = (gate.norm_tol, gate.dip_tol, gate.timeout, gate.dt)
    x, P = _loop(
        np.array(x, dtype=float),
        P.copy(),
        np.ascontiguousarray(A),
        np.ascontiguousarray(z),
        usable,
        np.asarray(Q, dtype=float),
        np.asarray(R, dtype=float),
        gate is not None,
        g,
        tol,
        start,
        xs,
        ptr,
        used,
    )
    state = None if gate is None else GateState(float(g[0]), float(g[1]), float(g[2]))
    return x, P, state


@njit
def _sign_continuous(q, held, prev, has_prev):
    one = np.array([1.0, 0.0, 0.0, 0.0])
    for j in range(q.shape[0]):
        if held[j]:
            for i in range(4):
                q[j, i] = prev[i] if has_prev else one[i]
        elif has_prev:
            d = q[j, 0] * prev[0] + q[j, 1] * prev[1] + q[j, 2] * prev[2] + q[j, 3] * prev[3]
            if d < 0.0:
                for i in range(4):
                    q[j, i] = -q[j, i]
        for i in range(4):
            prev[i] = q[j, i]
        has_prev = True


def sign_continuous(q, held, q_previous):
    """The loop of ``imututorial.methods.m1_kf_quest._decoupled`` (in place)."""
    prev = np.zeros(4) if q_previous is None else np.asarray(q_previous, dtype=float).copy()
    _sign_continuous(q, held, prev, q_previous is not None)
    return q
