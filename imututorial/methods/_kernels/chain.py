"""A compiled copy of :func:`imututorial.methods.joint_chain.unit_measurements`: Eq. 22 on any
chain (:class:`~imututorial.methods.joint_chain.JointChain`'s frames and outward Newton–Euler
recursion, then each unit's gyro, accelerometer and magnetometer), one state per row.

The same operations per state as the numpy original (Rodrigues' rotation, the recursion, the
units' lever arms), in loops instead of stacked arrays: the values agree to rounding
(``tests/methods/test_fast_kernels.py``).
"""

from __future__ import annotations

import math

import numpy as np

from imututorial.conventions import GRAVITY
from imututorial.methods._kernels.linalg import njit


@njit
def chain_measurements(xs, parent, offset, axis, revolute, frames, R_ss, levers, m0, out):
    """``unit_measurements`` of every row of ``xs`` (m, 3n) into ``out`` (m, dim_z);
    ``m0`` (u, 3), or of shape (0, 3) without a magnetometer."""
    n = parent.shape[0]
    nu = frames.shape[0]
    k_per = 3 if m0.shape[0] > 0 else 2
    R = np.empty((n + 1, 3, 3))
    o = np.empty((n + 1, 3))
    w = np.empty((n + 1, 3))
    wd = np.empty((n + 1, 3))
    acc = np.empty((n + 1, 3))
    u = np.empty(3)
    Rr = np.empty((3, 3))
    K = np.empty((3, 3))
    KK = np.empty((3, 3))
    R0s = np.empty((3, 3))
    r = np.empty(3)
    g = GRAVITY
    for s in range(xs.shape[0]):
        for i in range(3):
            for j in range(3):
                R[0, i, j] = 1.0 if i == j else 0.0
            o[0, i] = 0.0
            w[0, i] = 0.0
            wd[0, i] = 0.0
            acc[0, i] = 0.0
        for k in range(n):
            p = parent[k]
            q, qd, qdd = xs[s, 3 * k], xs[s, 3 * k + 1], xs[s, 3 * k + 2]
            for i in range(3):
                u[i] = R[p, i, 0] * axis[k, 0] + R[p, i, 1] * axis[k, 1] + R[p, i, 2] * axis[k, 2]
            for i in range(3):
                o[k + 1, i] = o[p, i] + (
                    R[p, i, 0] * offset[k, 0]
                    + R[p, i, 1] * offset[k, 1]
                    + R[p, i, 2] * offset[k, 2]
                )
            if revolute[k]:
                a0, a1, a2 = axis[k, 0], axis[k, 1], axis[k, 2]
                K[0, 0], K[0, 1], K[0, 2] = 0.0, -a2, a1
                K[1, 0], K[1, 1], K[1, 2] = a2, 0.0, -a0
                K[2, 0], K[2, 1], K[2, 2] = -a1, a0, 0.0
                for i in range(3):
                    for j in range(3):
                        KK[i, j] = K[i, 0] * K[0, j] + K[i, 1] * K[1, j] + K[i, 2] * K[2, j]
                sn, cm = math.sin(q), 1.0 - math.cos(q)
                for i in range(3):
                    for j in range(3):
                        Rr[i, j] = ((1.0 if i == j else 0.0) + sn * K[i, j]) + cm * KK[i, j]
                for i in range(3):
                    for j in range(3):
                        R[k + 1, i, j] = (
                            R[p, i, 0] * Rr[0, j] + R[p, i, 1] * Rr[1, j] + R[p, i, 2] * Rr[2, j]
                        )
            else:
                for i in range(3):
                    for j in range(3):
                        R[k + 1, i, j] = R[p, i, j]
                    o[k + 1, i] += q * u[i]
            # the recursion: r from the parent's origin, ω_p × r, ω_p × (ω_p × r)
            for i in range(3):
                r[i] = o[k + 1, i] - o[p, i]
            W0, W1, W2 = w[p, 0], w[p, 1], w[p, 2]
            D0, D1, D2 = wd[p, 0], wd[p, 1], wd[p, 2]
            t0, t1, t2 = W1 * r[2] - W2 * r[1], W2 * r[0] - W0 * r[2], W0 * r[1] - W1 * r[0]
            ac0 = acc[p, 0] + (D1 * r[2] - D2 * r[1]) + (W1 * t2 - W2 * t1)
            ac1 = acc[p, 1] + (D2 * r[0] - D0 * r[2]) + (W2 * t0 - W0 * t2)
            ac2 = acc[p, 2] + (D0 * r[1] - D1 * r[0]) + (W0 * t1 - W1 * t0)
            qu0, qu1, qu2 = qd * u[0], qd * u[1], qd * u[2]
            c0, c1, c2 = W1 * qu2 - W2 * qu1, W2 * qu0 - W0 * qu2, W0 * qu1 - W1 * qu0
            if revolute[k]:
                w[k + 1, 0], w[k + 1, 1], w[k + 1, 2] = W0 + qu0, W1 + qu1, W2 + qu2
                wd[k + 1, 0] = D0 + qdd * u[0] + c0
                wd[k + 1, 1] = D1 + qdd * u[1] + c1
                wd[k + 1, 2] = D2 + qdd * u[2] + c2
            else:
                w[k + 1, 0], w[k + 1, 1], w[k + 1, 2] = W0, W1, W2
                wd[k + 1, 0], wd[k + 1, 1], wd[k + 1, 2] = D0, D1, D2
                ac0 = ac0 + qdd * u[0] + 2.0 * c0
                ac1 = ac1 + qdd * u[1] + 2.0 * c1
                ac2 = ac2 + qdd * u[2] + 2.0 * c2
            acc[k + 1, 0], acc[k + 1, 1], acc[k + 1, 2] = ac0, ac1, ac2
        for iu in range(nu):
            f = frames[iu]
            for i in range(3):
                for j in range(3):
                    R0s[i, j] = (
                        R[f, i, 0] * R_ss[iu, 0, j]
                        + R[f, i, 1] * R_ss[iu, 1, j]
                        + R[f, i, 2] * R_ss[iu, 2, j]
                    )
                r[i] = (
                    R[f, i, 0] * levers[iu, 0]
                    + R[f, i, 1] * levers[iu, 1]
                    + R[f, i, 2] * levers[iu, 2]
                )
            W0, W1, W2 = w[f, 0], w[f, 1], w[f, 2]
            D0, D1, D2 = wd[f, 0], wd[f, 1], wd[f, 2]
            t0, t1, t2 = W1 * r[2] - W2 * r[1], W2 * r[0] - W0 * r[2], W0 * r[1] - W1 * r[0]
            a0 = acc[f, 0] + (D1 * r[2] - D2 * r[1]) + (W1 * t2 - W2 * t1)
            a1 = acc[f, 1] + (D2 * r[0] - D0 * r[2]) + (W2 * t0 - W0 * t2)
            a2 = acc[f, 2] + (D0 * r[1] - D1 * r[0]) + (W0 * t1 - W1 * t0)
            a2 += g
            a0, a1, a2 = a0 / g, a1 / g, a2 / g
            b = 3 * k_per * iu
            for j in range(3):  # R_0sᵀ (ω, f/g, m₀)
                out[s, b + j] = R0s[0, j] * W0 + R0s[1, j] * W1 + R0s[2, j] * W2
                out[s, b + 3 + j] = R0s[0, j] * a0 + R0s[1, j] * a1 + R0s[2, j] * a2
                if k_per == 3:
                    out[s, b + 6 + j] = (
                        R0s[0, j] * m0[iu, 0] + R0s[1, j] * m0[iu, 1] + R0s[2, j] * m0[iu, 2]
                    )
