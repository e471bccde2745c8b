"""Method 3's fast engine: the per-sample loops of :mod:`imututorial.methods.m3_complementary`
(its ``_reference`` part) compiled with numba.

One compiled loop per loop of the reference, each doing its arithmetic in the same order:

* :func:`loop_fuse`: the fusion of Eq. 14 with precomputed QUEST attitudes (``_loop_fuse``;
  the QUEST sequence before it is the shared compiled one, :func:`quest_sequence`);
* :func:`loop_rotated`: the parent's acceleration rotated by the prediction, then QUEST and
  Eq. 14 (``_loop_rotated``);
* :func:`loop_aided`: 6D, decoupled 9D, the magnetic gate, the acceleration low-pass and the
  rest bias (``_loop_aided``).

QUEST's eigenvectors come from the Jacobi kernels (:func:`~imututorial.methods._kernels.linalg.
jacobi4`) rather than LAPACK: equal up to sign, to rounding over the eigenvalue gap, and every
use of them fixes the sign as the reference does. The setup (rates, increments, linear
acceleration, references, the gate's and the rest detector's initial memory) and the assembly
of the results are shared with the reference (the package's ``_engine``: ``_aided_setup``,
``_aided_result``): only the loops are here. Inputs are C-contiguous float64 arrays; memories
travel as small arrays.
"""

from __future__ import annotations

import numpy as np

from imututorial.methods._kernels.linalg import (
    aided_attitude,
    davenport4_into,
    jacobi4,
    mag_gate_accept,
    njit,
    rotate_inverse,
    rotate_vec,
    top_eigenvector,
)
from imututorial.methods._kernels.quest import quest_sequence
from imututorial.methods.aiding import GateState

from ._engine import _aided_result, _aided_setup, _zero_vector_error

__all__ = ["aided", "fuse", "quest_sequence", "rotated"]


@njit
def blend(pw, px, py, pz, qw, qx, qy, qz, g):
    """Eq. 14 for one sample — copy of the reference's ``_blend``."""
    if qw * pw + qx * px + qy * py + qz * pz < 0.0:
        qw, qx, qy, qz = -qw, -qx, -qy, -qz
    w = pw + (qw - pw) * g
    x = px + (qx - px) * g
    y = py + (qy - py) * g
    z = pz + (qz - pz) * g
    s = 1.0 / np.sqrt(w * w + x * x + y * y + z * z)
    return w * s, x * s, y * s, z * s


@njit
def predict(w, x, y, z, dq):
    """``normalise(q ⊗ dq)`` — the prediction of every loop of the reference."""
    a, b, c, d = dq[0], dq[1], dq[2], dq[3]
    pw = w * a - x * b - y * c - z * d
    px = w * b + x * a + y * d - z * c
    py = w * c - x * d + y * a + z * b
    pz = w * d + x * c - y * b + z * a
    s = 1.0 / np.sqrt(pw * pw + px * px + py * py + pz * pz)
    return pw * s, px * s, py * s, pz * s


@njit
def _copy(dst, src):
    """``dst[:] = src`` for 1-D arrays, as a loop (quicker to compile than the slice)."""
    for i in range(src.shape[0]):
        dst[i] = src[i]


@njit
def _pair(b, gx, gy, gz, mx, my, mz):
    """The unit ``g*`` and ``m`` into the rows of ``b`` (2, 3), as the reference divides."""
    ng = np.sqrt(gx * gx + gy * gy + gz * gz)
    nm = np.sqrt(mx * mx + my * my + mz * mz)
    b[0, 0], b[0, 1], b[0, 2] = gx / ng, gy / ng, gz / ng
    b[1, 0], b[1, 1], b[1, 2] = mx / nm, my / nm, mz / nm
    return abs(b[0, 0] * b[1, 0] + b[0, 1] * b[1, 1] + b[0, 2] * b[1, 2])


@njit
def _quest(b, r, a, K, B, z, V):
    """QUEST's eigen-decomposition of one sample, in place: ``diag(K)`` the eigenvalues, the
    columns of ``V`` the eigenvectors (unsorted)."""
    davenport4_into(b, r, a, K, B, z)
    jacobi4(K, V)


@njit
def _closest(prev, V, out):
    """``attitude._closest_eigenvector``: the column nearest to ``prev``, sign-matched."""
    best, ib, sb = -1.0, 0, 1.0
    for c in range(4):
        d = prev[0] * V[0, c] + prev[1] * V[1, c] + prev[2] * V[2, c] + prev[3] * V[3, c]
        if abs(d) > best:
            best, ib, sb = abs(d), c, (1.0 if d >= 0.0 else -1.0)
    for i in range(4):
        out[i] = sb * V[i, ib]


@njit
def loop_fuse(qq, dq, skip, q0, identity, g, out):
    """``_loop_fuse``: predict and fuse the QUEST attitudes ``qq``; ``skip`` (n,) samples keep
    the prediction; ``q0`` NaN on a fresh run. Fills ``out`` (n, 4)."""
    n = qq.shape[0]
    j0 = 0
    if not np.isfinite(q0[0]):
        if identity:
            w, x, y, z = 1.0, 0.0, 0.0, 0.0
        else:
            w, x, y, z = qq[0, 0], qq[0, 1], qq[0, 2], qq[0, 3]
        out[0, 0], out[0, 1], out[0, 2], out[0, 3] = w, x, y, z
        j0 = 1
    else:
        w, x, y, z = q0[0], q0[1], q0[2], q0[3]
    for j in range(j0, n):
        pw, px, py, pz = predict(w, x, y, z, dq[j])
        if skip[j]:
            w, x, y, z = pw, px, py, pz
        else:
            w, x, y, z = blend(pw, px, py, pz, qq[j, 0], qq[j, 1], qq[j, 2], qq[j, 3], g)
        out[j, 0], out[j, 1], out[j, 2], out[j, 3] = w, x, y, z


@njit
def loop_rotated(g_meas, mag, a_ref, refs, dq, thr, authors, q0, qq0, identity, g, out, qq, held):
    """``_loop_rotated``: fills ``out``, ``qq``, ``held``; returns −1, or the first sample whose
    ``g*`` or ``m`` is zero or non-finite (the caller raises). ``refs`` (2, 3): the unit
    references."""
    n = g_meas.shape[0]
    bv, wts = np.empty((2, 3)), np.ones(2)
    K, B, zb, V = np.empty((4, 4)), np.empty((3, 3)), np.empty(3), np.empty((4, 4))
    fresh = not np.isfinite(q0[0])
    prev = qq0.copy()
    has_prev = not fresh
    w, x, y, z = q0[0], q0[1], q0[2], q0[3]
    for j in range(n):
        if fresh and j == 0:
            pw, px, py, pz = 1.0, 0.0, 0.0, 0.0
        else:
            pw, px, py, pz = predict(w, x, y, z, dq[j])
        ax, ay, az = a_ref[j, 0], a_ref[j, 1], a_ref[j, 2]
        tx = 2.0 * (py * az - pz * ay)
        ty = 2.0 * (pz * ax - px * az)
        tz = 2.0 * (px * ay - py * ax)
        sx = ax - pw * tx + (py * tz - pz * ty)
        sy = ay - pw * ty + (pz * tx - px * tz)
        sz = az - pw * tz + (px * ty - py * tx)
        gx, gy, gz = g_meas[j, 0] - sx, g_meas[j, 1] - sy, g_meas[j, 2] - sz
        mx, my, mz = mag[j, 0], mag[j, 1], mag[j, 2]
        ng = np.sqrt(gx * gx + gy * gy + gz * gz)
        nm = np.sqrt(mx * mx + my * my + mz * mz)
        if ng == 0.0 or nm == 0.0 or not np.isfinite(ng + nm):
            return j
        continuous = authors and has_prev
        parallel = _pair(bv, gx, gy, gz, mx, my, mz) > thr
        if continuous and parallel:
            _copy(qq[j], prev)
            held[j] = True
        else:
            _quest(bv, refs, wts, K, B, zb, V)
            if continuous:
                _closest(prev, V, qq[j])
            else:  # the optimum, w ≥ 0
                top_eigenvector(K, V, qq[j])
        _copy(prev, qq[j])
        has_prev = True
        if fresh and j == 0:
            if identity:
                w, x, y, z = 1.0, 0.0, 0.0, 0.0
            else:
                w, x, y, z = qq[0, 0], qq[0, 1], qq[0, 2], qq[0, 3]
        elif parallel and not authors:
            held[j] = True
            w, x, y, z = pw, px, py, pz
        else:
            w, x, y, z = blend(pw, px, py, pz, qq[j, 0], qq[j, 1], qq[j, 2], qq[j, 3], g)
        out[j, 0], out[j, 1], out[j, 2], out[j, 3] = w, x, y, z
    return -1


@njit
def loop_aided(
    g_meas,
    mag,
    use_mag,
    a_ref,
    use_aref,
    up,
    north,
    refs,
    dq,
    omega,
    q0,
    identity,
    g,
    dt,
    quest_fuse,
    thr,
    gate,
    use_gate,
    gate_tol,
    acc_lp,
    use_lp,
    lp_ready,
    acc_alpha,
    rest,
    use_rest,
    rest_par,
    out,
    qq,
    held,
):
    """``_loop_aided``. ``gate`` (3,): the gate memory ``[norm_ref, dip_ref, rejected_s]``,
    ``gate_tol`` = ``(norm_tol, dip_tol, timeout)``; ``acc_lp`` (3,) the low-pass;
    ``rest`` (10,) the rest detector, ``rest_par`` = ``(r_alpha, b_alpha, th_gyro², th_acc²,
    min_time)`` (the memories are updated in place). ``q0``: NaN on a fresh run. Returns
    whether the low-pass has started."""
    n = g_meas.shape[0]
    fresh = not np.isfinite(q0[0])
    w, x, y, z = q0[0], q0[1], q0[2], q0[3]
    r_alpha, b_alpha, thg2, tha2, min_time = rest_par
    norm_tol, dip_tol, timeout = gate_tol
    pq = np.empty(4)
    bv, wts = np.empty((2, 3)), np.ones(2)
    K, B, zb, V = np.empty((4, 4)), np.empty((3, 3)), np.empty(3), np.empty((4, 4))
    gv = np.empty(3)
    g_raw = np.empty(3)
    mj = np.empty(3)
    for j in range(n):
        if use_rest:
            dg = 0.0
            da = 0.0
            for i in range(3):
                rest[i] = rest[i] + r_alpha * (omega[j, i] - rest[i])
            for i in range(3):
                rest[3 + i] = rest[3 + i] + r_alpha * (g_meas[j, i] - rest[3 + i])
            for i in range(3):
                dg += (omega[j, i] - rest[i]) ** 2
            for i in range(3):
                da += (g_meas[j, i] - rest[3 + i]) ** 2
            rest[6] = rest[6] + dt if (dg < thg2 and da < tha2) else 0.0
            if rest[6] >= min_time:
                for i in range(3):
                    rest[7 + i] = rest[7 + i] + b_alpha * (rest[i] - rest[7 + i])
        if fresh and j == 0:
            pq[0], pq[1], pq[2], pq[3] = 1.0, 0.0, 0.0, 0.0
        else:
            a, b, c, d = dq[j, 0], dq[j, 1], dq[j, 2], dq[j, 3]
            if use_rest:  # dq ⊗ exp(−b Δt), to first order in the bias
                hb0 = -0.5 * dt * rest[7]
                hb1 = -0.5 * dt * rest[8]
                hb2 = -0.5 * dt * rest[9]
                a, b, c, d = (
                    a - b * hb0 - c * hb1 - d * hb2,
                    a * hb0 + b + c * hb2 - d * hb1,
                    a * hb1 - b * hb2 + c + d * hb0,
                    a * hb2 + b * hb1 - c * hb0 + d,
                )
            pw = w * a - x * b - y * c - z * d
            px = w * b + x * a + y * d - z * c
            py = w * c - x * d + y * a + z * b
            pz = w * d + x * c - y * b + z * a
            s = 1.0 / np.sqrt(pw * pw + px * px + py * py + pz * pz)
            pq[0], pq[1], pq[2], pq[3] = pw * s, px * s, py * s, pz * s
        gv[0], gv[1], gv[2] = g_meas[j, 0], g_meas[j, 1], g_meas[j, 2]
        if use_aref:
            sv = rotate_inverse(pq, a_ref[j])
            gv[0], gv[1], gv[2] = gv[0] - sv[0], gv[1] - sv[1], gv[2] - sv[2]
        _copy(g_raw, gv)
        if use_lp and not (fresh and j == 0):
            aw = rotate_vec(pq, gv)
            if not lp_ready:
                _copy(acc_lp, aw)
                lp_ready = True
            else:
                for i in range(3):
                    acc_lp[i] = acc_lp[i] + acc_alpha * (aw[i] - acc_lp[i])
            _copy(gv, rotate_inverse(pq, acc_lp))
        have_m = False
        if use_mag:
            mj[0], mj[1], mj[2] = mag[j, 0], mag[j, 1], mag[j, 2]
            nm = mj[0] * mj[0] + mj[1] * mj[1] + mj[2] * mj[2]
            have_m = nm > 0.0 and np.isfinite(nm)
            if have_m and use_gate and not (fresh and j == 0):
                have_m = mag_gate_accept(
                    gate, mj, rotate_inverse(pq, up), norm_tol, dip_tol, timeout, dt
                )
        have_q = False
        if have_m and quest_fuse:
            gx, gy, gz = gv[0], gv[1], gv[2]
            ng = np.sqrt(gx * gx + gy * gy + gz * gz)
            if ng > 0.0:
                if _pair(bv, gx, gy, gz, mj[0], mj[1], mj[2]) <= thr:
                    _quest(bv, refs, wts, K, B, zb, V)
                    qm = qq[j]
                    top_eigenvector(K, V, qm)  # the optimum, on q⁻'s side
                    if qm[0] * pq[0] + qm[1] * pq[1] + qm[2] * pq[2] + qm[3] * pq[3] < 0.0:
                        for i in range(4):
                            qm[i] = -qm[i]
                    have_q = True
            if not have_q:
                have_m = False
        partial = False
        if not have_q:
            if fresh and j == 0:
                _copy(qq[j], aided_attitude(pq, gv, mj, have_m, up, north, 1.0))
            else:
                _copy(qq[j], aided_attitude(pq, gv, mj, have_m, up, north, g))
                partial = True
        held[j] = not have_m
        if fresh and j == 0:
            if identity:
                w, x, y, z = 1.0, 0.0, 0.0, 0.0
            else:
                w, x, y, z = qq[0, 0], qq[0, 1], qq[0, 2], qq[0, 3]
            if use_gate and use_mag:
                q_init = np.empty(4)
                q_init[0], q_init[1], q_init[2], q_init[3] = w, x, y, z
                mag_gate_accept(
                    gate, mag[j], rotate_inverse(q_init, up), norm_tol, dip_tol, timeout, dt
                )
            if use_lp:
                q_init = np.empty(4)
                q_init[0], q_init[1], q_init[2], q_init[3] = w, x, y, z
                _copy(acc_lp, rotate_vec(q_init, g_raw))
                lp_ready = True
        elif partial:
            w, x, y, z = qq[j, 0], qq[j, 1], qq[j, 2], qq[j, 3]
        else:
            w, x, y, z = blend(
                pq[0], pq[1], pq[2], pq[3], qq[j, 0], qq[j, 1], qq[j, 2], qq[j, 3], g
            )
        out[j, 0], out[j, 1], out[j, 2], out[j, 3] = w, x, y, z
    return lp_ready


# ---------------------------------------------------------------------------- the callers
# Same arguments and results as the reference loops (``_reference``; the package's orientation
# chooses between them).


def _start(p, state):
    """``q0``, ``qq0`` (NaN on a fresh run) and whether a fresh run starts at the identity."""
    if state is None:
        return np.full(4, np.nan), np.full(4, np.nan), p.initial == "identity"
    q0 = np.array(state.q, dtype=float)
    qq0 = np.array(state.q_quest, dtype=float)
    return q0, qq0, p.initial == "identity"


def _c(a):
    """C-contiguous, writeable float64 (one compiled signature whatever the caller passes)."""
    return np.require(a, np.float64, ["C", "W"])


def fuse(qq, dq, p, state, skip, g):
    """``_loop_fuse`` of the reference (same arguments): the estimate (n, 4)."""
    n = qq.shape[0]
    out = np.empty((n, 4))
    q0, _, identity = _start(p, state)
    no_skip = np.zeros(n, dtype=bool) if skip is None else np.ascontiguousarray(skip, dtype=bool)
    loop_fuse(_c(qq), _c(dq), no_skip, q0, identity, float(g), out)
    return out


def rotated(g_meas, mag, a_ref, refs, dq, p, state, g):
    """``_loop_rotated`` of the reference: ``(q, q_quest, held)``."""
    n = g_meas.shape[0]
    out, qq, held = np.empty((n, 4)), np.empty((n, 4)), np.zeros(n, dtype=bool)
    q0, qq0, identity = _start(p, state)
    j = loop_rotated(
        _c(g_meas),
        _c(mag),
        _c(a_ref),
        _c(refs),
        _c(dq),
        float(p.parallel_threshold),
        p.quest_selection == "authors",
        q0,
        qq0,
        identity,
        float(g),
        out,
        qq,
        held,
    )
    if j >= 0:
        raise _zero_vector_error(int(j))
    return out, qq, held


def aided(g_meas, mag, a_ref, refs, dq, p, state, g, dt, omega=None):
    """``_loop_aided`` of the reference: ``(q, q_quest, held, gate, acc_lp, rest)``."""
    su = _aided_setup(g_meas, mag, refs, p, state, dt, omega)
    n = g_meas.shape[0]
    out, qq, held = np.empty((n, 4)), np.empty((n, 4)), np.zeros(n, dtype=bool)
    q0, _, identity = _start(p, state)
    gate = np.full(3, np.nan)
    if su.gate is not None:
        gs = su.gate.state
        gate[:] = (gs.norm_ref, gs.dip_ref, gs.rejected_s)
    acc_lp = np.zeros(3) if su.acc_lp is None else np.array(su.acc_lp, dtype=float)
    rest = np.zeros(10) if su.rest is None else np.array(su.rest, dtype=float)
    empty = np.zeros((0, 3))
    ready = loop_aided(
        _c(g_meas),
        empty if mag is None else _c(mag),
        mag is not None,
        empty if a_ref is None else _c(a_ref),
        a_ref is not None,
        np.array(su.up),
        np.array(su.north),
        _c(refs),
        _c(dq),
        empty if omega is None else _c(omega),
        q0,
        identity,
        float(g),
        float(dt),
        su.quest_fuse,
        float(su.thr),
        gate,
        su.gate is not None,
        (float(p.mag_norm_tol), float(p.mag_dip_tol), float(p.mag_reject_timeout)),
        acc_lp,
        su.acc_lp is not None,
        su.acc_lp_ready,
        float(su.acc_alpha),
        rest,
        su.rest is not None,
        (su.r_alpha, su.b_alpha, su.thg2, su.tha2, float(p.rest_min_time)),
        out,
        qq,
        held,
    )
    gate_state = None if su.gate is None else GateState(*(float(v) for v in gate))
    return (
        out,
        qq,
        held,
        *_aided_result(gate_state, acc_lp, bool(ready), None if su.rest is None else rest),
    )
