"""Method 3's reference loops (part of :mod:`imututorial.methods.m3_complementary`): the plain
Python per-sample loops the chapter reads (``engine="filterpy"``; there is no filterpy filter in
method 3), one per case of :func:`~imututorial.methods.m3_complementary.orientation`:

* ``_loop_fuse``: the fusion of Eq. 14 with precomputed QUEST attitudes;
* ``_loop_rotated``: the parent's acceleration rotated by the prediction, then QUEST and Eq. 14;
* ``_loop_aided``: 6D, decoupled 9D, the magnetic gate, the acceleration low-pass and the
  rest bias.

The compiled engine (``_fast``) has one loop for each, with the same arithmetic in the same
order; both start from ``_engine``'s setup.
"""

from __future__ import annotations

import math

import numpy as np

from imututorial.methods import aiding
from imututorial.methods.aiding import aided_attitude, rotate_inverse

from ._engine import SegmentState, _aided_result, _aided_setup, _zero_vector_error
from ._params import Params


def _initial(p: Params, q_quest0: np.ndarray) -> tuple[float, float, float, float]:
    if p.initial == "identity":
        return 1.0, 0.0, 0.0, 0.0
    w, x, y, z = (float(v) for v in q_quest0)
    return w, x, y, z


def _blend(q_pred, q_meas, g: float) -> tuple[float, float, float, float]:
    """Eq. 14 for one sample: ``normalise(q⁻ + (q^Q − q⁻) g)``, ``q^Q`` first sign-matched to
    ``q⁻`` (the normalised linear interpolation of the two, plain floats)."""
    pw, px, py, pz = q_pred
    qw, qx, qy, qz = q_meas
    if qw * pw + qx * px + qy * py + qz * pz < 0.0:
        qw, qx, qy, qz = -qw, -qx, -qy, -qz
    w = pw + (qw - pw) * g
    x = px + (qx - px) * g
    y = py + (qy - py) * g
    z = pz + (qz - pz) * g
    s = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    return w * s, x * s, y * s, z * s


def _loop_fuse(
    qq: np.ndarray,
    dq: np.ndarray,
    p: Params,
    state: SegmentState | None,
    skip: np.ndarray | None,
    g: float,
) -> np.ndarray:
    """Predict and fuse with precomputed QUEST attitudes (plain floats: the lean loop);
    samples flagged in ``skip`` keep the prediction; ``g`` is the gain ``1/k``."""
    n = qq.shape[0]
    out = np.empty((n, 4))
    qql = qq.tolist()
    dql = dq.tolist()
    skl = [False] * n if skip is None else skip.tolist()
    j0 = 0
    if state is None:
        w, x, y, z = _initial(p, qq[0])
        out[0] = (w, x, y, z)
        j0 = 1
    else:
        w, x, y, z = (float(v) for v in state.q)
    sqrt = math.sqrt
    for j in range(j0, n):
        a, b, c, d = dql[j]
        # q⁻ = q ⊗ dq
        pw = w * a - x * b - y * c - z * d
        px = w * b + x * a + y * d - z * c
        py = w * c - x * d + y * a + z * b
        pz = w * d + x * c - y * b + z * a
        s = 1.0 / sqrt(pw * pw + px * px + py * py + pz * pz)
        pw, px, py, pz = pw * s, px * s, py * s, pz * s
        if skl[j]:
            w, x, y, z = pw, px, py, pz
            out[j] = (w, x, y, z)
            continue
        w, x, y, z = _blend((pw, px, py, pz), qql[j], g)
        out[j] = (w, x, y, z)
    return out


def _davenport(gb, mb, gr, mr) -> np.ndarray:
    """Davenport's K (4, 4) (our convention, equal weights) from unit 3-tuples."""
    B = [[gr[i] * gb[j] + mr[i] * mb[j] for j in range(3)] for i in range(3)]
    sig = B[0][0] + B[1][1] + B[2][2]
    zx = (gb[1] * gr[2] - gb[2] * gr[1]) + (mb[1] * mr[2] - mb[2] * mr[1])
    zy = (gb[2] * gr[0] - gb[0] * gr[2]) + (mb[2] * mr[0] - mb[0] * mr[2])
    zz = (gb[0] * gr[1] - gb[1] * gr[0]) + (mb[0] * mr[1] - mb[1] * mr[0])
    s01, s02, s12 = B[0][1] + B[1][0], B[0][2] + B[2][0], B[1][2] + B[2][1]
    return np.array(
        [
            [sig, zx, zy, zz],
            [zx, 2 * B[0][0] - sig, s01, s02],
            [zy, s01, 2 * B[1][1] - sig, s12],
            [zz, s02, s12, 2 * B[2][2] - sig],
        ]
    )


def _loop_rotated(g_meas, mag, a_ref, refs, dq, p: Params, state: SegmentState | None, g: float):
    """CF whose QUEST input needs the prediction: the parent's acceleration (reference frame)
    is rotated into the sensor frame by ``q⁻`` each sample, then QUEST with continuity."""
    n = g_meas.shape[0]
    out = np.empty((n, 4))
    qq_out = np.empty((n, 4))
    held = np.zeros(n, dtype=bool)
    gr = tuple(refs[0].tolist())
    mr = tuple(refs[1].tolist())
    gl, ml, al, dql = g_meas.tolist(), mag.tolist(), a_ref.tolist(), dq.tolist()
    thr = p.parallel_threshold
    authors = p.quest_selection == "authors"
    sqrt = math.sqrt
    eigh = np.linalg.eigh
    if state is None:
        q_cf = None
        q_prev_quest = None
    else:
        q_cf = tuple(float(v) for v in state.q)
        q_prev_quest = np.array(state.q_quest, dtype=float)
    for j in range(n):
        if q_cf is None:
            pw, px, py, pz = 1.0, 0.0, 0.0, 0.0  # no prediction yet (see below)
        else:
            w, x, y, z = q_cf
            a, b, c, d = dql[j]
            pw = w * a - x * b - y * c - z * d
            px = w * b + x * a + y * d - z * c
            py = w * c - x * d + y * a + z * b
            pz = w * d + x * c - y * b + z * a
            s = 1.0 / sqrt(pw * pw + px * px + py * py + pz * pz)
            pw, px, py, pz = pw * s, px * s, py * s, pz * s
        # the parent's acceleration in the sensor frame: R(q⁻)ᵀ a
        ax, ay, az = al[j]
        tx = 2.0 * (py * az - pz * ay)
        ty = 2.0 * (pz * ax - px * az)
        tz = 2.0 * (px * ay - py * ax)
        sx = ax - pw * tx + (py * tz - pz * ty)
        sy = ay - pw * ty + (pz * tx - px * tz)
        sz = az - pw * tz + (px * ty - py * tx)
        gx, gy, gz = gl[j]
        gx, gy, gz = gx - sx, gy - sy, gz - sz
        mx, my, mz = ml[j]
        ng = sqrt(gx * gx + gy * gy + gz * gz)
        nm = sqrt(mx * mx + my * my + mz * mz)
        if ng == 0.0 or nm == 0.0 or not math.isfinite(ng + nm):
            raise _zero_vector_error(j)
        gb = (gx / ng, gy / ng, gz / ng)
        mb = (mx / nm, my / nm, mz / nm)
        continuous = authors and q_prev_quest is not None
        parallel = abs(gb[0] * mb[0] + gb[1] * mb[1] + gb[2] * mb[2]) > thr
        if continuous and parallel:
            qQ = q_prev_quest
            held[j] = True
        else:
            _, V = eigh(_davenport(gb, mb, gr, mr))
            if continuous:
                dots = q_prev_quest @ V
                i = int(np.argmax(np.abs(dots)))
                qQ = V[:, i] if dots[i] >= 0 else -V[:, i]
            else:
                qQ = V[:, -1] if V[0, -1] >= 0 else -V[:, -1]
        q_prev_quest = qQ
        qq_out[j] = qQ
        qw, qx, qy, qz = qQ.tolist()
        if q_cf is None:
            # first sample of a fresh run: the initial orientation, no fusion
            w, x, y, z = _initial(p, qQ)
        elif parallel and not authors:
            held[j] = True  # not fused: the prediction
            w, x, y, z = pw, px, py, pz
        else:
            w, x, y, z = _blend((pw, px, py, pz), (qw, qx, qy, qz), g)
        q_cf = (w, x, y, z)
        out[j] = q_cf
    return out, qq_out, held


def _loop_aided(
    g_meas,
    mag,
    a_ref,
    refs,
    dq,
    p: Params,
    state: SegmentState | None,
    g: float,
    dt: float,
    omega=None,
):
    """CF whose low-frequency attitude is built from the prediction (6D, decoupled 9D, gated
    field): per sample ``q⁻``, the parent's acceleration rotated into the sensor frame (if
    any), the field gated (``mag_rejection``), then the measurement (QUEST of ``(g*, m)`` for
    an accepted field with ``aiding="quest"``, else
    :func:`~imututorial.methods.aiding.aided_attitude`) fused by Eq. 14 with gain ``g``.
    ``held`` marks the samples fused without the field."""
    n = g_meas.shape[0]
    out = np.empty((n, 4))
    qq_out = np.empty((n, 4))
    held = np.zeros(n, dtype=bool)
    su = _aided_setup(g_meas, mag, refs, p, state, dt, omega)
    up, north, gr, mr, gate = su.up, su.north, su.gr, su.mr, su.gate
    gl, dql = g_meas.tolist(), dq.tolist()
    ml = None if mag is None else mag.tolist()
    al = None if a_ref is None else a_ref.tolist()
    quest_fuse, thr = su.quest_fuse, su.thr
    acc_lp, acc_lp_ready, acc_alpha = su.acc_lp, su.acc_lp_ready, su.acc_alpha
    sqrt = math.sqrt
    q_cf = None if state is None else tuple(float(v) for v in state.q)
    use_rest = su.rest is not None
    if use_rest:
        wl = omega.tolist()
        r_alpha, b_alpha, thg2, tha2 = su.r_alpha, su.b_alpha, su.thg2, su.tha2
        rs = su.rest
        lg, la, t_rest, bias = rs[0:3], rs[3:6], rs[6], rs[7:10]
    for j in range(n):
        if use_rest:
            # VQF's rest detection (Laidig & Seel 2023, Sec. 3.5): the gyro and the
            # accelerometer stay near their low-passed values for rest_min_time
            wj, aj = wl[j], gl[j]
            lg = [lg[i] + r_alpha * (wj[i] - lg[i]) for i in range(3)]
            la = [la[i] + r_alpha * (aj[i] - la[i]) for i in range(3)]
            dg = sum((wj[i] - lg[i]) ** 2 for i in range(3))
            da = sum((aj[i] - la[i]) ** 2 for i in range(3))
            t_rest = t_rest + dt if (dg < thg2 and da < tha2) else 0.0
            if t_rest >= p.rest_min_time:
                bias = [bias[i] + b_alpha * (lg[i] - bias[i]) for i in range(3)]
        if q_cf is None:
            pq = (1.0, 0.0, 0.0, 0.0)
        else:
            w, x, y, z = q_cf
            a, b, c, d = dql[j]
            if use_rest:  # dq ⊗ exp(−b Δt), to first order in the bias
                hb0, hb1, hb2 = -0.5 * dt * bias[0], -0.5 * dt * bias[1], -0.5 * dt * bias[2]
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
            s = 1.0 / sqrt(pw * pw + px * px + py * py + pz * pz)
            pq = (pw * s, px * s, py * s, pz * s)
        gx, gy, gz = gl[j]
        if al is not None:
            sx, sy, sz = rotate_inverse(pq, tuple(al[j]))
            gx, gy, gz = gx - sx, gy - sy, gz - sz
        g_raw = (gx, gy, gz)
        if acc_lp is not None and q_cf is not None:
            # VQF's acceleration low-pass in the reference frame: the mean of a zero-mean
            # linear acceleration vanishes, the mean of the angles it makes does not (a fresh
            # run starts it below, from its first attitude)
            aw = aiding.rotate(pq, (gx, gy, gz))
            if not acc_lp_ready:
                acc_lp = list(aw)
                acc_lp_ready = True
            else:
                acc_lp = [acc_lp[i] + acc_alpha * (aw[i] - acc_lp[i]) for i in range(3)]
            gx, gy, gz = rotate_inverse(pq, tuple(acc_lp))
        m = None
        if ml is not None:
            m = tuple(ml[j])
            mx, my, mz = m
            nm = mx * mx + my * my + mz * mz
            if not (nm > 0.0 and math.isfinite(nm)):
                m = None
            elif gate is not None and q_cf is not None:
                if not gate.accept(m, rotate_inverse(pq, up)):
                    m = None
        qm = None
        if m is not None and quest_fuse:
            ng = sqrt(gx * gx + gy * gy + gz * gz)
            if ng > 0.0:
                gb = (gx / ng, gy / ng, gz / ng)
                nm = sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2])
                mb = (m[0] / nm, m[1] / nm, m[2] / nm)
                if abs(gb[0] * mb[0] + gb[1] * mb[1] + gb[2] * mb[2]) <= thr:
                    _, V = np.linalg.eigh(_davenport(gb, mb, gr, mr))
                    qm = tuple(V[:, -1].tolist())
                    if qm[0] * pq[0] + qm[1] * pq[1] + qm[2] * pq[2] + qm[3] * pq[3] < 0.0:
                        qm = (-qm[0], -qm[1], -qm[2], -qm[3])
            if qm is None:
                m = None
        partial = False
        if qm is None:
            if q_cf is None and m is None:
                # a fresh 6D start: the inclination of the first sample, heading zero
                qm = aided_attitude((1.0, 0.0, 0.0, 0.0), (gx, gy, gz), None, up, north)
            elif q_cf is None:
                qm = aided_attitude(pq, (gx, gy, gz), m, up, north)
            else:
                # each correction by its own fraction g (aided_attitude's gain)
                qm = aided_attitude(pq, (gx, gy, gz), m, up, north, g)
                partial = True
        held[j] = m is None
        qq_out[j] = qm
        if q_cf is None:
            w, x, y, z = _initial(p, np.array(qm))
            if gate is not None and ml is not None:
                gate.accept(tuple(ml[j]), rotate_inverse((w, x, y, z), up))
            if acc_lp is not None:
                # the low-pass starts from the first sample in the reference frame of the
                # first attitude (not of the identity: the estimate must not depend on which
                # reference frame the filter runs in)
                acc_lp = list(aiding.rotate((w, x, y, z), g_raw))
                acc_lp_ready = True
        elif partial:
            w, x, y, z = qm
        else:
            w, x, y, z = _blend(pq, qm, g)
        q_cf = (w, x, y, z)
        out[j] = q_cf
    rest = [*lg, *la, t_rest, *bias] if use_rest else None
    return (
        out,
        qq_out,
        held,
        *_aided_result(None if gate is None else gate.state, acc_lp, acc_lp_ready, rest),
    )
