"""Method 2's fast engine: the extended Kalman filter loop of
:func:`imututorial.methods.m2_quat_ekf.orientation`, compiled.

The setup (measurement noise, the QUEST measurement sequence or the start of the per-sample
one, the start of the filter) and the assembly (``q_ref``, state, diagnostics) are the
method's own; this replaces its filterpy loop: the process of
:func:`~imututorial.methods.m2_quat_ekf.transition`, ``ExtendedKalmanFilter.predict`` /
``update``, and the per-sample measurement (QUEST or the aided attitude, the magnetic gate,
the acceleration low-pass, the heading update).
"""

from __future__ import annotations

import math

import numpy as np

from imututorial.methods._kernels import linalg as kernels
from imututorial.methods._kernels.linalg import njit
from imututorial.methods.aiding import GateState


@njit
def _transition(x, h, a, s, midpoint, gyro_next, exact, full, xn, F):
    """:func:`imututorial.methods.m2_quat_ekf.transition` into ``xn`` (7,) and ``F`` (7, 7)."""
    w0, w1, w2, q0, q1, q2, q3 = x[0], x[1], x[2], x[3], x[4], x[5], x[6]
    v0, v1, v2 = w0, w1, w2
    if midpoint:
        v0 = 0.5 * (w0 + gyro_next[0])
        v1 = 0.5 * (w1 + gyro_next[1])
        v2 = 0.5 * (w2 + gyro_next[2])
    F[:] = 0.0
    F[0, 0] = a
    F[1, 1] = a
    F[2, 2] = a
    xn[0], xn[1], xn[2] = a * w0, a * w1, a * w2
    if exact:
        th = 2.0 * h * math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        if th < 1e-8:
            c, k = 1.0, h * (1.0 - th * th / 24.0)
        else:
            c, k = math.cos(0.5 * th), math.sin(0.5 * th) * h * 2.0 / th
        e0, e1, e2, e3 = c, k * v0, k * v1, k * v2
        se1, se2, se3 = s * e1, s * e2, s * e3
        M = F[3:, 3:]
        M[0, 0], M[0, 1], M[0, 2], M[0, 3] = e0, -e1, -e2, -e3
        M[1, 0], M[1, 1], M[1, 2], M[1, 3] = e1, e0, -se3, se2
        M[2, 0], M[2, 1], M[2, 2], M[2, 3] = e2, se3, e0, -se1
        M[3, 0], M[3, 1], M[3, 2], M[3, 3] = e3, -se2, se1, e0
        for i in range(4):
            xn[3 + i] = M[i, 0] * q0 + M[i, 1] * q1 + M[i, 2] * q2 + M[i, 3] * q3
        p0, p1, p2, p3 = xn[3], xn[4], xn[5], xn[6]
    else:
        hx, hy, hz = h * v0, h * v1, h * v2
        shx, shy, shz = s * hx, s * hy, s * hz
        F[3, 3], F[3, 4], F[3, 5], F[3, 6] = 1.0, -hx, -hy, -hz
        F[4, 3], F[4, 4], F[4, 5], F[4, 6] = hx, 1.0, -shz, shy
        F[5, 3], F[5, 4], F[5, 5], F[5, 6] = hy, shz, 1.0, -shx
        F[6, 3], F[6, 4], F[6, 5], F[6, 6] = hz, -shy, shx, 1.0
        xn[3] = q0 - hx * q1 - hy * q2 - hz * q3
        xn[4] = hx * q0 + q1 - shz * q2 + shy * q3
        xn[5] = hy * q0 + shz * q1 + q2 - shx * q3
        xn[6] = hz * q0 - shy * q1 + shx * q2 + q3
        p0, p1, p2, p3 = q0, q1, q2, q3
    if full:  # ∂q/∂ω = ½ T J(q) (J at the prior for first order, at q_j for exact)
        f = 0.5 * h if midpoint else h
        F[3, 0], F[3, 1], F[3, 2] = f * -p1, f * -p2, f * -p3
        F[4, 0], F[4, 1], F[4, 2] = f * p0, f * (s * p3), f * (-s * p2)
        F[5, 0], F[5, 1], F[5, 2] = f * (-s * p3), f * p0, f * (s * p1)
        F[6, 0], F[6, 1], F[6, 2] = f * (s * p2), f * (-s * p1), f * p0


@njit
def _set_q(z, j, q):
    for i in range(4):
        z[j, 3 + i] = q[i]


@njit
def _normalise_q(x):
    nq = math.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5] + x[6] * x[6])
    for i in range(3, 7):
        x[i] /= nq


@njit
def _loop(
    x, P, z, gyro, acc, mag, held, xs, ptr, start, proc, flags, Q, R, R_quat, ref, weights,
    up, north, acc_lp, gate, tol,
):  # fmt: skip
    h, a, s, thr, acc_alpha = proc[0], proc[1], proc[2], proc[3], proc[4]
    midpoint, exact, full = flags[0], flags[1], flags[2]
    per_sample, use_mag, quest_fuse, gate_on, has_lp = (
        flags[3],
        flags[4],
        flags[5],
        flags[6],
        flags[7],
    )
    n = z.shape[0]
    xn = np.empty(7)
    F = np.empty((7, 7))
    # the transition Jacobian is block-diagonal: so are P (from P₀ = p0 I) and the updates
    # (H = I, R diagonal), and the 7-state filter is a 3-state and a 4-state one
    blocks = not full and np.all(P[:3, 3:] == 0.0) and np.all(P[3:, :3] == 0.0)
    blocks = blocks and np.all(R[:3, 3:] == 0.0) and np.all(Q[:3, 3:] == 0.0)
    Pw, Pq = P[:3, :3].copy(), P[3:, 3:].copy()
    Qw, Qq, Rw = Q[:3, :3].copy(), Q[3:, 3:].copy(), R[:3, :3].copy()
    # contiguous block copies (slices of x would compile the kernels a second time)
    xw, xq, zw = np.empty(3), np.empty(4), np.empty(3)
    W3, W4, W7 = np.empty((6, 3, 3)), np.empty((6, 4, 4)), np.empty((6, 7, 7))
    F4 = np.empty((4, 4))
    b = np.empty((2, 3))
    zero3 = np.zeros(3)
    # run-time values, not constants: a literal argument (0 or 3, True or False) would
    # compile the kernel once per value
    lo0 = n - n
    lo3 = lo0 + 3
    yes = n >= 0
    no = not yes
    for j in range(start, n):
        _transition(x, h, a, s, midpoint, gyro[j], exact, full, xn, F)
        for i in range(7):
            x[i] = xn[i]
        if blocks:  # P = blkdiag(P_ω, P_q) and F = blkdiag(a I₃, M): two products
            for i in range(3):
                for k in range(3):
                    Pw[i, k] = (a * Pw[i, k]) * a + Qw[i, k]
            for i in range(4):  # a contiguous copy: one compiled signature of the kernel
                for k in range(4):
                    F4[i, k] = F[3 + i, 3 + k]
            kernels.cov_predict_into(Pq, F4, Qq, W4[0])
        else:
            kernels.cov_predict_into(P, F, Q, W7[0])
        heading = False
        if per_sample:
            nq = math.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5] + x[6] * x[6])
            qp = x[3:] / nq
            m_ok = False
            if use_mag:
                m = mag[j]
                nm = m[0] * m[0] + m[1] * m[1] + m[2] * m[2]
                m_ok = nm > 0.0 and np.isfinite(nm)
                if m_ok and gate_on:
                    u = kernels.rotate_inverse(qp, up)
                    m_ok = kernels.mag_gate_accept(gate, m, u, tol[0], tol[1], tol[2], tol[3])
            have_qm = False
            if m_ok and quest_fuse:
                na = math.sqrt(acc[j, 0] ** 2 + acc[j, 1] ** 2 + acc[j, 2] ** 2)
                nm = math.sqrt(mag[j, 0] ** 2 + mag[j, 1] ** 2 + mag[j, 2] ** 2)
                d = (
                    (acc[j, 0] / na) * (mag[j, 0] / nm)
                    + (acc[j, 1] / na) * (mag[j, 1] / nm)
                    + (acc[j, 2] / na) * (mag[j, 2] / nm)
                )
                if abs(d) <= thr:
                    for i in range(3):
                        b[0, i], b[1, i] = acc[j, i], mag[j, i]
                    _set_q(z, j, kernels.quest1(b, ref, weights))
                    have_qm = True
                else:
                    m_ok = False
            if not have_qm:
                a_j = acc[j]
                if acc_alpha != 0.0:  # low-passed in the reference frame (acc_lowpass_tau)
                    aw = kernels.rotate_vec(qp, a_j)
                    if not has_lp:
                        for i in range(3):
                            acc_lp[i] = aw[i]
                        has_lp = True
                    else:
                        for i in range(3):
                            acc_lp[i] = acc_lp[i] + acc_alpha * (aw[i] - acc_lp[i])
                    a_j = kernels.rotate_inverse(qp, acc_lp)
                _set_q(z, j, kernels.aided_attitude(qp, a_j, zero3, no, up, north, 1.0))
                heading = m_ok
            held[j] = not m_ok
        if z[j, 3] * x[3] + z[j, 4] * x[4] + z[j, 5] * x[5] + z[j, 6] * x[6] < 0.0:
            for i in range(3, 7):
                z[j, i] = -z[j, i]
        if blocks:  # H = I₇ and R diagonal: the ω and q blocks update separately
            for i in range(3):
                xw[i], zw[i] = x[i], z[j, i]
            for i in range(4):
                xq[i] = x[3 + i]
            kernels.kf_update_block_into(xw, Pw, zw, Rw, lo0, W3)
            kernels.kf_update_block_into(xq, Pq, z[j, 3:].copy(), R_quat, lo0, W4)
            for i in range(3):
                x[i] = xw[i]
            for i in range(4):
                x[3 + i] = xq[i]
        else:
            kernels.kf_update_block_into(x, P, z[j], R, lo0, W7)
        _normalise_q(x)
        if heading:
            zh = kernels.aided_attitude(x[3:].copy(), zero3, mag[j], yes, up, north, 1.0)
            _set_q(z, j, zh)
            if blocks:
                for i in range(4):
                    xq[i] = x[3 + i]
                kernels.kf_update_block_into(xq, Pq, zh, R_quat, lo0, W4)
                for i in range(4):
                    x[3 + i] = xq[i]
            else:
                kernels.kf_update_block_into(x, P, zh, R_quat, lo3, W7)
            _normalise_q(x)
        for i in range(7):
            xs[j, i] = x[i]
        tr = 0.0
        if blocks:
            for i in range(3):
                tr += Pw[i, i]
            for i in range(4):
                tr += Pq[i, i]
        else:
            for i in range(7):
                tr += P[i, i]
        ptr[j] = tr
    if blocks:
        for i in range(4):
            for k in range(4):
                if i < 3 and k < 3:
                    P[i, k] = Pw[i, k]
                P[3 + i, 3 + k] = Pq[i, k]
    return x, P, has_lp


def filter_loop(loop):
    """:func:`imututorial.methods.m2_quat_ekf._filter_loop` on its :class:`~imututorial.
    methods.m2_quat_ekf._Loop` (same fields and results): rows ``start:`` of ``xs``,
    ``ptr``, ``z`` and ``held`` filled; returns ``(x, P, acc_lp, gate_state)``."""
    c = loop
    p = c.params
    a = math.exp(-c.dt / p.tau) if p.omega_decay else 1.0
    s = 1.0 if p.rate_frame == "world" else -1.0
    acc_alpha = c.acc_alpha
    proc = np.array([0.5 * c.dt, a, s, p.parallel_threshold, acc_alpha])
    flags = np.array(
        [
            p.rate_integration == "midpoint",
            p.transition_form == "exact",
            p.jacobian == "full",
            c.per_sample,
            c.use_mag,
            p.aiding == "quest",
            c.gate is not None,
            c.acc_lp is not None,
        ]
    )
    g = np.full(3, np.nan)
    tol = np.zeros(4)
    if c.gate is not None:
        st = c.gate.state
        g[:] = (st.norm_ref, st.dip_ref, st.rejected_s)
        tol[:] = (c.gate.norm_tol, c.gate.dip_tol, c.gate.timeout, c.gate.dt)
    n = c.z.shape[0]
    acc = np.ascontiguousarray(c.acc, dtype=float)
    mag = np.zeros((n, 3)) if c.mag is None else np.ascontiguousarray(c.mag, dtype=float)
    acc_lp = np.zeros(3) if c.acc_lp is None else np.array(c.acc_lp, dtype=float)
    x, P, has_lp = _loop(
        np.array(c.x, dtype=float),
        np.array(c.P, dtype=float),
        c.z,
        np.ascontiguousarray(c.gyro, dtype=float),
        acc,
        mag,
        c.held,
        c.xs,
        c.ptr,
        c.start,
        proc,
        flags,
        c.Q,
        c.R,
        np.ascontiguousarray(c.R[3:, 3:]),
        np.ascontiguousarray(c.ref, dtype=float),
        np.asarray(c.weights, dtype=float),
        np.asarray(c.up, dtype=float),
        np.asarray(c.north, dtype=float),
        acc_lp,
        g,
        tol,
    )
    gate_state = None if c.gate is None else GateState(float(g[0]), float(g[1]), float(g[2]))
    return x, P, (list(acc_lp) if has_lp else None), gate_state
