"""Method 6's backward passes, compiled with numba: the only implementation of
:func:`imututorial.methods.m6_smoother.rts` and :func:`~imututorial.methods.m6_smoother.fixed_lag`
(which check the input and call these).

Per sample k < n − 1 (:func:`_gain`): ``A = F P⁺_k``, ``P⁻_{k+1} = A Fᵀ + Q`` (symmetrised; the
products by the shared kernel :func:`~imututorial.methods._kernels.linalg.cov_predict_into`),
its Cholesky factor and the smoother gain from ``P⁻_{k+1} Gᵀ = A`` (``G = P⁺_k Fᵀ (P⁻)⁻¹``, P⁺
and P⁻ symmetric). The products ``F P⁺`` and ``F x̂⁺`` skip F's zero entries (method 4's F is
block diagonal, 3 × 3 per joint); the gain is kept transposed, so that every inner loop runs along
a contiguous row. ``G_k = 0`` where sample k + 1 was re-initialised (no process-model link).
"""

from __future__ import annotations

import numpy as np

from imututorial.methods._kernels.linalg import cov_predict_into, njit


@njit
def _gain(Pk, F, Q, Z, A, Pm, L, GT):
    """``GT = G_kᵀ`` and ``Pm = P⁻_{k+1}`` (see the module docstring) from ``Pk = P⁺_k``;
    ``Z`` is a zero (d, d), ``A``, ``L`` are work arrays (d, d). Returns False if P⁻ is not
    positive definite."""
    d = Pk.shape[0]
    # F P⁺ Fᵀ by the shared kernel with a zero Q: A = F P⁺ (rows of P⁺ where F ≠ 0), Pm its
    # product with Fᵀ, = (F Aᵀ)ᵀ entry for entry
    for i in range(d):
        for c in range(d):
            Pm[i, c] = Pk[i, c]
    cov_predict_into(Pm, F, Z, A)
    # P⁻ = F P⁺ Fᵀ + Q, symmetrised
    for i in range(d):
        Pm[i, i] += Q[i, i]
        for j in range(i + 1, d):
            v = 0.5 * ((Pm[j, i] + Q[i, j]) + (Pm[i, j] + Q[j, i]))
            Pm[i, j] = v
            Pm[j, i] = v
    # Cholesky P⁻ = L Lᵀ
    for j in range(d):
        s = Pm[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        ljj = np.sqrt(s)
        L[j, j] = ljj
        for i in range(j + 1, d):
            t = Pm[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / ljj
    # L Y = A, then Lᵀ Gᵀ = Y (row by row, in place in GT)
    for i in range(d):
        for c in range(d):
            GT[i, c] = A[i, c]
        for k in range(i):
            lik = L[i, k]
            for c in range(d):
                GT[i, c] -= lik * GT[k, c]
        inv = 1.0 / L[i, i]
        for c in range(d):
            GT[i, c] *= inv
    for i in range(d - 1, -1, -1):
        for k in range(i + 1, d):
            lki = L[k, i]
            for c in range(d):
                GT[i, c] -= lki * GT[k, c]
        inv = 1.0 / L[i, i]
        for c in range(d):
            GT[i, c] *= inv
    return True


@njit
def _predict_mean(xk, F, out):
    """``out = F x̂⁺_k`` (F's zero entries skipped)."""
    d = xk.shape[0]
    for i in range(d):
        t = 0.0
        for b in range(d):
            f = F[i, b]
            if f != 0.0:
                t += f * xk[b]
        out[i] = t


@njit
def _step(xk, xk1s, xp, GT, out, diff):
    """``out = x̂⁺_k + G_k (x̂ˢ_{k+1} − F x̂⁺_k)`` (``GT = G_kᵀ``, ``xp = F x̂⁺_k``)."""
    d = xk.shape[0]
    for i in range(d):
        diff[i] = xk1s[i] - xp[i]
    for i in range(d):
        out[i] = xk[i]
    for j in range(d):
        dj = diff[j]
        for i in range(d):
            out[i] += GT[j, i] * dj


@njit
def rts(x, P, F, Q, broken, covariance, xs, Ps):
    """The RTS backward pass into ``xs`` (n, d) and, with ``covariance``, ``Ps`` (n, d, d),
    both holding the forward posteriors on entry. Returns −1, or the sample k whose P⁻_{k+1}
    is not positive definite (the pass stops there)."""
    n, d = x.shape
    A = np.empty((d, d))
    Z = np.zeros((d, d))
    Pm = np.empty((d, d))
    L = np.zeros((d, d))
    GT = np.empty((d, d))
    D = np.empty((d, d))
    GD = np.empty((d, d))
    xp = np.empty(d)
    diff = np.empty(d)
    for k in range(n - 2, -1, -1):
        if broken[k + 1]:
            continue  # G_k = 0: xs[k], Ps[k] stay the forward ones
        if not _gain(P[k], F, Q, Z, A, Pm, L, GT):
            return k
        _predict_mean(x[k], F, xp)
        _step(x[k], xs[k + 1], xp, GT, xs[k], diff)
        if covariance:
            # Pˢ_k = P⁺_k + G (Pˢ_{k+1} − P⁻) Gᵀ, symmetrised
            for j in range(d):
                for c in range(d):
                    D[j, c] = Ps[k + 1, j, c] - Pm[j, c]
            for i in range(d):
                for c in range(d):
                    GD[i, c] = 0.0
                for j in range(d):
                    g = GT[j, i]
                    for c in range(d):
                        GD[i, c] += g * D[j, c]
            for i in range(d):
                for c in range(d):
                    A[i, c] = 0.0
                for c in range(d):
                    g = GD[i, c]
                    for m in range(d):
                        A[i, m] += g * GT[c, m]
            for i in range(d):
                Ps[k, i, i] = P[k, i, i] + A[i, i]
                for m in range(i + 1, d):
                    v = 0.5 * ((P[k, i, m] + A[i, m]) + (P[k, m, i] + A[m, i]))
                    Ps[k, i, m] = v
                    Ps[k, m, i] = v
    return -1


@njit
def fixed_lag(x, P, F, Q, broken, lag, out):
    """``out[k] = x̂(k | min(k + lag, n − 1))`` (n, d), ``lag ≥ 1``: per k, the RTS mean
    recursion over its window from the window's end. The gains are computed once each, in a
    ring buffer of the last ``lag`` (what one window uses). Returns −1, or the sample whose
    P⁻ is not positive definite."""
    n, d = x.shape
    A = np.empty((d, d))
    Z = np.zeros((d, d))
    Pm = np.empty((d, d))
    L = np.zeros((d, d))
    size = min(lag, n - 1)  # the most gains one window uses
    ring = np.empty((size, d, d))  # G_tᵀ at t % size
    ring_xp = np.empty((size, d))  # F x̂⁺_t at t % size
    zero = np.empty(size, dtype=np.bool_)  # G_t = 0 (sample t + 1 re-initialised)
    s = np.empty(d)
    t_next = np.empty(d)
    diff = np.empty(d)
    ready = 0  # gains G_0 … G_{ready−1} computed
    for k in range(n):
        end = min(k + lag, n - 1)
        while ready < end:  # G_t for t < end: those of windows k … k + lag − 1
            t = ready
            zero[t % size] = broken[t + 1]
            if not broken[t + 1]:
                if not _gain(P[t], F, Q, Z, A, Pm, L, ring[t % size]):
                    return t
                _predict_mean(x[t], F, ring_xp[t % size])
            ready += 1
        for i in range(d):
            s[i] = x[end, i]
        for t in range(end - 1, k - 1, -1):
            if zero[t % size]:
                for i in range(d):
                    s[i] = x[t, i]
            else:
                _step(x[t], s, ring_xp[t % size], ring[t % size], t_next, diff)
                for i in range(d):
                    s[i] = t_next[i]
        for i in range(d):
            out[k, i] = s[i]
    return -1
