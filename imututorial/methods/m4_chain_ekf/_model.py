"""Method 4's arm model (see :mod:`imututorial.methods.m4_chain_ekf`): the chain's rotations and
positions, the measurement of Eqs. 18-19 with its analytic (forward-mode) Jacobian, the camera's
noise, the process model of Eq. 17 and the gimbal-lock pseudo-measurement."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from imututorial.conventions import MM_PER_M
from imututorial.errors import ConfigurationError
from imututorial.methods.base import ArmCalibration
from imututorial.methods.m4_chain_ekf._params import _NT, _NX, Params
from imututorial.rotations import so3


# ---------------------------------------------------------------------------- the model
def _axes(side: str) -> tuple[tuple[int, float], ...]:
    """Per chain angle (elevation, retraction, q1..q5): (coordinate axis 0/1/2, sign)."""
    s = 1.0 if side == "L" else -1.0
    return ((0, s), (2, s), (1, -1.0), (0, s), (2, -s), (1, -1.0), (2, -s))


def _cross(a, b) -> np.ndarray:
    """``a × b`` of two 3-vectors (np.cross is slow on single vectors)."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _axis_constants(side: str):
    """Per chain angle: (coordinate axis, sign, unit axis a (3,), −S(a) (3, 3))."""
    out = []
    for a_i, sg in _axes(side):
        a = np.zeros(3)
        a[a_i] = sg
        out.append((a_i, sg, a, -so3.skew(a)))
    return tuple(out)


_AXIS_CONSTANTS = {side: _axis_constants(side) for side in ("L", "R")}


def _rot(axis: int, phi: float, *, authors: bool = False) -> np.ndarray:
    c, s = math.cos(phi), math.sin(phi)
    if axis == 0:
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    if axis == 1:
        # the authors' RPYTrasf: +sin in both off-diagonal places (not a rotation)
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [s if authors else -s, 0.0, c]])
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_t(axis: int, phi: float) -> np.ndarray:
    """``_rot(axis, phi).T`` (the proper rotation by −phi)."""
    return _rot(axis, -phi)


def _rot_batch(axis: int, phi: np.ndarray, *, authors: bool = False) -> np.ndarray:
    """:func:`_rot` for an array of angles: (..., 3, 3)."""
    c, s = np.cos(phi), np.sin(phi)
    out = np.zeros((*np.shape(phi), 3, 3))
    i1, i2 = (axis + 1) % 3, (axis + 2) % 3
    out[..., axis, axis] = 1.0
    out[..., i1, i1] = c
    out[..., i1, i2] = -s
    out[..., i2, i1] = s
    out[..., i2, i2] = c
    if authors and axis == 1:  # the authors' RPYTrasf: +sin in both off-diagonal places
        out[..., 2, 0] = s
    return out


@dataclass(frozen=True, eq=False)
class ArmModel:
    """The geometry of one arm's chain (SI units), built from the calibration and Params.

    Attributes
    ----------
    side
        ``"L"`` or ``"R"``.
    la, lf
        Link lengths, m.
    M : (7, 5)
        Chain angles (girdle elevation, retraction, q₁…q₅) from the joint angles.
    clavicle : (3,)
        Sternoclavicular joint → shoulder joint centre (trunk = girdle frame at rest), m.
    r_ua, r_fa : (3,)
        The units in their link frames (upper arm from the shoulder, forearm from the elbow), m.
    R_ua, R_fa : (3, 3)
        ``R_segment_sensor`` of the two units (sensor → link).
    """

    side: str
    la: float
    lf: float
    M: np.ndarray
    clavicle: np.ndarray
    r_ua: np.ndarray
    r_fa: np.ndarray
    R_ua: np.ndarray
    R_fa: np.ndarray
    columns: tuple = field(init=False, repr=False)
    skews: tuple = field(init=False, repr=False)

    def __post_init__(self):
        # derived constants of the recursion (recomputed by dataclasses.replace)
        object.__setattr__(self, "columns", _joint_columns(self.M, self.side))
        pts = (self.clavicle, self.elbow, self.r_ua, self.r_fa)
        object.__setattr__(self, "skews", tuple(so3.skew(r) for r in pts))

    @property
    def elbow(self) -> np.ndarray:
        """The elbow in the upper-arm frame, m."""
        return np.array([0.0, 0.0, -self.la])

    @classmethod
    def build(cls, cal: ArmCalibration, p: Params) -> ArmModel:
        for seg in ("upper_arm", "forearm"):
            if seg not in cal.R_segment_sensor:
                raise ConfigurationError(
                    f"method 4 needs the sensor-to-segment rotation of {seg!r} "
                    "(calibrate_arm with tpose=True: N- and T-pose)"
                )
        s = 1.0 if cal.side == "L" else -1.0
        la = cal.upper_arm_length_mm / MM_PER_M
        lf = cal.forearm_length_mm / MM_PER_M
        ke1, ke2, kr1, kr2 = p.shoulder_rhythm
        M = np.zeros((_NT, 5))
        M[0, :2] = (ke1, ke2)
        M[1, :2] = (kr1, kr2)
        M[2:, :] = np.eye(5)
        cx, cy, cz = p.clavicle_mm
        fu, ff = p.lever_arm_fraction
        du, df = p.skin_offset_mm
        return cls(
            cal.side,
            la,
            lf,
            M,
            np.array([cx, s * cy, cz]) / MM_PER_M,
            np.array([0.0, s * du / MM_PER_M, -fu * la]),
            np.array([0.0, s * df / MM_PER_M, -ff * lf]),
            np.asarray(cal.R_segment_sensor["upper_arm"], dtype=float),
            np.asarray(cal.R_segment_sensor["forearm"], dtype=float),
        )


def chain_rotations(
    angles: np.ndarray, model: ArmModel
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Link orientations in the trunk frame from joint angles (n, 5): ``R_TC`` (girdle),
    ``R_TU`` (upper arm) and ``R_TF`` (forearm), each (n, 3, 3)."""
    th = np.asarray(angles, dtype=float) @ model.M.T
    ax = _axes(model.side)

    def r(k):
        a, sg = ax[k]
        return _rot_batch(a, sg * th[:, k])

    R_TC = r(0) @ r(1)
    R_TU = R_TC @ r(2) @ r(3) @ r(4)
    return R_TC, R_TU, R_TU @ r(5) @ r(6)


def positions_from_angles(
    angles: np.ndarray, model: ArmModel, *, authors: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Elbow and wrist (n, 3) m relative to the shoulder joint, trunk frame, from joint
    angles (n, 5).

    ``authors=False``: the model's chain, ``elbow = R_TU e_la``, ``wrist = elbow + R_TF e_lf``
    (``e_l = (0, 0, −l)``, the hanging link). ``authors=True``: ``BleserAng2Pos`` (matlab
    reference §3.5) with our angles in its slots: ``R_UA = RPY(a) = Rz(a₃) Ry*(a₂) Rx(a₁)``
    with (a₁, a₂, a₃) the shoulder rotations about x, y, z (abduction ``s·q₂``, flexion ``−q₁``,
    rotation ``−s·q₃``), ``R_LA = RPY(0, −q₄, −s·q₅)``, ``elbow = R_UA e_la``,
    ``wrist = elbow + R_LA R_UA e_lf``: ``Ry*`` has ``+sin`` in both off-diagonal places (not
    orthogonal) and ``R_LA`` is pre-multiplied; no shoulder girdle. The forearm length then
    varies whenever the forearm direction has both an x and a z component in the frame where
    ``Ry*`` acts; with DFKI's angles (unknown convention) it ranged 208-265 mm in their stored
    EF result, with ours it varies only when shoulder and elbow move together.
    """
    q = np.asarray(angles, dtype=float)
    s = 1.0 if model.side == "L" else -1.0
    e_la = np.array([0.0, 0.0, -model.la])
    e_lf = np.array([0.0, 0.0, -model.lf])
    if not authors:
        _, R_TU, R_TF = chain_rotations(q, model)
        return _chain_positions(R_TU, R_TF, model)
    R_UA = (
        _rot_batch(2, -s * q[:, 2])
        @ _rot_batch(1, -q[:, 0], authors=True)
        @ _rot_batch(0, s * q[:, 1])
    )
    R_LA = _rot_batch(2, -s * q[:, 4]) @ _rot_batch(1, -q[:, 3], authors=True)
    elbow = R_UA @ e_la
    return elbow, elbow + R_LA @ R_UA @ e_lf


def _chain_positions(R_TU: np.ndarray, R_TF: np.ndarray, model: ArmModel):
    """Elbow and wrist (n, 3) of the chain from the link orientations (trunk frame, m)."""
    elbow = R_TU @ np.array([0.0, 0.0, -model.la])
    return elbow, elbow + R_TF @ np.array([0.0, 0.0, -model.lf])


class Inputs(NamedTuple):
    """What one measurement update needs besides the state (one sample).

    ``omega_T`` (3,) trunk angular velocity (trunk frame, rad/s); ``g_T`` (3,) gravity up in
    the trunk frame (m/s²); ``m_ua``, ``m_fa`` (3,) the reference field of each unit in the
    trunk frame; ``mag_ua``, ``mag_fa`` (3,) the measured fields (sensor frames);
    ``R_T_cam`` (3, 3) camera → trunk, ``d_T`` (3,) camera relative to the shoulder (m),
    ``intrinsics`` (fx, fy, cx, cy) or None for no camera measurement.
    """

    omega_T: np.ndarray
    g_T: np.ndarray
    m_ua: np.ndarray
    m_fa: np.ndarray
    mag_ua: np.ndarray
    mag_fa: np.ndarray
    R_T_cam: np.ndarray | None = None
    d_T: np.ndarray | None = None
    intrinsics: np.ndarray | None = None


# Forward-mode differentiation: a "packed" vector is a (3, 16) array, column 0 its value and
# columns 1..15 its partial derivatives with respect to the state x (joint-major [q, q̇, q̈]).
_W = 1 + _NX


def _joint_columns(M: np.ndarray, side: str):
    """Per chain angle k: row vectors (15,) mapping a derivative with respect to θ_k, θ̇_k,
    θ̈_k onto the state (θ = M q, joint-major state): ``(∂θ/∂x, ∂θ̇/∂x, sign·∂θ̈/∂x,
    sign·∂θ̇/∂x)`` with ``sign`` the sign of the joint's coordinate axis."""
    out = []
    for k, (_, sg) in enumerate(_axes(side)):
        cq, cqd, cqdd = np.zeros(_NX), np.zeros(_NX), np.zeros(_NX)
        cq[0::3], cqd[1::3], cqdd[2::3] = M[k], M[k], M[k]
        out.append((cq, cqd, sg * cqdd, sg * cqd))
    return tuple(out)


def _heading(g: np.ndarray, mp: np.ndarray, mm: np.ndarray) -> tuple[float, np.ndarray]:
    """ψ and ∂ψ/∂x (15,): the angle about ĝ from the predicted field to the measured one.

    ``g``, ``mp`` packed (3, 16) (any (3, 1 + N): :func:`track_chain`): predicted gravity and
    field in the sensor frame; ``mm`` (3,)
    the measured field. ``ψ = atan2(ĝ·(m_p × m_m), m_p·m_m − (m_p·ĝ)(m_m·ĝ))``.
    """
    gv, mv = g[:, 0], mp[:, 0]
    gn = math.sqrt(gv @ gv)
    gh = gv / gn
    Jgh = g[:, 1:] / gn  # |g| is constant under rotations: dĝ = dg/|g|
    Jm = mp[:, 1:]
    cr = _cross(mv, mm)
    s = gh @ cr
    mg, pg = mm @ gh, mv @ gh
    c = mv @ mm - pg * mg
    den = s * s + c * c
    if den < 1e-24:  # no horizontal field: no heading information
        return 0.0, np.zeros(g.shape[1] - 1)
    ds = cr @ Jgh + _cross(mm, gh) @ Jm
    dc = (mm - mg * gh) @ Jm - (mg * mv + pg * mm) @ Jgh
    return math.atan2(s, c), (c * ds - s * dc) / den


def measurement(
    x: np.ndarray, model: ArmModel, inp: Inputs, *, heading: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Predicted measurement ``h(x)`` and its analytic Jacobian ``H = ∂h/∂x``.

    Order: gyro upper arm (3), accelerometer upper arm (3), gyro forearm (3), accelerometer
    forearm (3), [heading upper arm, heading forearm] (with ``heading``), [u, v] (when
    ``inp.intrinsics`` is given). Units: rad/s, m/s², rad, px.

    The outward recursion (link by link, body frames) carries, with their derivatives, the
    angular velocity ω, angular acceleration α, the acceleration of the current frame's
    origin, gravity and the two reference fields. Per chain angle k with axis a:
    ``v ← R(a,θ)ᵀ v`` (``∂/∂θ += v × a``), ``α ← α + a θ̈ + (ω × a) θ̇``, ``ω ← ω + a θ̇``;
    at a point r of a link ``a_r = a_o + α × r + ω × (ω × r)``.
    """
    M = model.M
    th = M @ x[0::3]
    thd = M @ x[1::3]
    thdd = M @ x[2::3]
    ax = _AXIS_CONSTANTS[model.side]
    cols = model.columns
    # packed vectors: 0 ω, 1 α, 2 origin acceleration, 3 gravity up, 4, 5 the unit fields
    V = np.zeros((3, 6, _W))
    V[:, 0, 0] = inp.omega_T
    V[:, 3, 0] = inp.g_T
    V[:, 4, 0] = inp.m_ua
    V[:, 5, 0] = inp.m_fa

    def joint(V, k):
        a_i, sg, _, mSa = ax[k]  # mSa v = v × a
        cq, cqd, s_cqdd, s_cqd = cols[k]
        V = (_rot_t(a_i, sg * th[k]) @ V.reshape(3, -1)).reshape(3, 6, _W)
        V[:, :, 1:] += (mSa @ V[:, :, 0])[:, :, None] * cq
        t = mSa @ V[:, 0, :]  # ω × a (value and derivatives)
        V[:, 1, :] += t * thd[k]
        V[:, 1, 1:] += t[:, :1] * cqd
        V[a_i, 1, 0] += sg * thdd[k]
        V[a_i, 1, 1:] += s_cqdd
        V[a_i, 0, 0] += sg * thd[k]
        V[a_i, 0, 1:] += s_cqd
        return V

    def point(V, r, Sr):
        """Packed acceleration of the point r (skew matrix Sr) of the current link."""
        w0, w1, w2 = V[:, 0, 0]
        r0, r1, r2 = r
        c0, c1, c2 = w1 * r2 - w2 * r1, w2 * r0 - w0 * r2, w0 * r1 - w1 * r0  # ω × r
        d = w0 * r0 + w1 * r1 + w2 * r2
        # d[ω × (ω × r)] = M2 dω,  M2 = −S(ω × r) − S(ω) S(r) = −S(ω × r) − r ωᵀ + (ω·r) I
        M2 = np.array(
            [
                [d - r0 * w0, c2 - r0 * w1, -c1 - r0 * w2],
                [-c2 - r1 * w0, d - r1 * w1, c0 - r1 * w2],
                [c1 - r2 * w0, -c0 - r2 * w1, d - r2 * w2],
            ]
        )
        out = V[:, 2, :] - Sr @ V[:, 1, :] + M2 @ V[:, 0, :]
        out[:, 0] -= 0.5 * (M2 @ V[:, 0, 0])  # M2 ω = 2 ω × (ω × r)
        return out

    V = joint(V, 0)
    V = joint(V, 1)
    V[:, 2, :] = point(V, model.clavicle, model.skews[0])
    for k in (2, 3, 4):
        V = joint(V, k)
    h_parts, H_parts, units = [], [], []
    for link in ("ua", "fa"):
        if link == "fa":
            V[:, 2, :] = point(V, model.elbow, model.skews[1])
            V = joint(V, 5)
            V = joint(V, 6)
        if link == "ua":
            r, Sr, Rst, col = model.r_ua, model.skews[2], model.R_ua.T, 4
        else:
            r, Sr, Rst, col = model.r_fa, model.skews[3], model.R_fa.T, 5
        acc = point(V, r, Sr) + V[:, 3, :]
        S = Rst @ np.hstack([V[:, 0, :], acc, V[:, 3, :], V[:, col, :]])
        h_parts += [S[:, 0], S[:, _W]]
        H_parts += [S[:, 1:_W], S[:, _W + 1 : 2 * _W]]
        units.append((S[:, 2 * _W : 3 * _W], S[:, 3 * _W :]))
    if heading:
        for (g_s, m_s), mm in zip(units, (inp.mag_ua, inp.mag_fa), strict=True):
            psi, dpsi = _heading(g_s, m_s, np.asarray(mm, dtype=float))
            h_parts.append(np.array([psi]))
            H_parts.append(dpsi[None, :])
    if inp.intrinsics is not None:
        uv, Juv = _camera(x, model, inp)
        h_parts.append(uv)
        H_parts.append(Juv)
    return np.concatenate(h_parts), np.vstack(H_parts)


def _marker(x: np.ndarray, model: ArmModel) -> np.ndarray:
    """Packed (3, 16) position of the forearm unit relative to the shoulder's rest position
    (trunk frame, m): inward recursion of forward rotations, ``∂(R(a,θ) v)/∂θ = a × (R v)``."""
    th = model.M @ x[0::3]
    ax = _AXIS_CONSTANTS[model.side]
    cols = model.columns
    v = np.zeros((3, _W))
    v[:, 0] = model.r_fa

    def rot(v, k):
        a_i, sg, _, mSa = ax[k]
        v = _rot(a_i, sg * th[k]) @ v
        v[:, 1:] -= (mSa @ v[:, 0])[:, None] * cols[k][0]  # a × v
        return v

    v = rot(rot(v, 6), 5)
    v[:, 0] += model.elbow
    for k in (4, 3, 2):
        v = rot(v, k)
    v[:, 0] += model.clavicle
    v = rot(rot(v, 1), 0)
    v[:, 0] -= model.clavicle
    return v


def _camera(x: np.ndarray, model: ArmModel, inp: Inputs) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole projection ``[u, v]`` of the forearm unit and its Jacobian (2, 15)."""
    pc = inp.R_T_cam.T @ _marker(x, model)
    pc[:, 0] -= inp.R_T_cam.T @ inp.d_T
    fx, fy, cx, cy = inp.intrinsics
    X, Y, Z = pc[:, 0]
    uv = np.array([fx * X / Z + cx, fy * Y / Z + cy])
    J = np.vstack(
        [
            fx * (pc[0, 1:] * Z - X * pc[2, 1:]) / (Z * Z),
            fy * (pc[1, 1:] * Z - Y * pc[2, 1:]) / (Z * Z),
        ]
    )
    return uv, J


def camera_noise(x: np.ndarray, model: ArmModel, inp: Inputs, p: Params) -> np.ndarray:
    """Covariance (2, 2) of the camera measurement at state ``x``, px²: the marker's
    detection noise plus the camera's pose error propagated into the pixel,
    ``σ_px² I + J_π (σ_θ² [p_c]ₓ[p_c]ₓᵀ + σ_d² I) J_πᵀ`` (see :class:`Params`)."""
    pc = inp.R_T_cam.T @ (_marker(x, model)[:, 0] - inp.d_T)
    fx, fy, _, _ = inp.intrinsics
    X, Y, Z = pc
    J = np.array([[fx / Z, 0.0, -fx * X / (Z * Z)], [0.0, fy / Z, -fy * Y / (Z * Z)]])
    S = so3.skew(pc)
    sd = p.camera_position_std_mm / MM_PER_M
    C = p.camera_orientation_std**2 * (S @ S.T) + sd * sd * np.eye(3)
    return p.pixel_noise**2 * np.eye(2) + J @ C @ J.T


def process_model(dt: float, p: Params) -> tuple[np.ndarray, np.ndarray]:
    """``F`` and ``Q`` (15, 15) of Eq. 17 (constant angular acceleration, white jerk)."""
    T = float(dt)
    Fb = np.array([[1.0, T, T * T / 2], [0.0, 1.0, T], [0.0, 0.0, 1.0]])
    Qb = np.array(
        [
            [T**5 / 20, T**4 / 8, T**3 / 6],
            [T**4 / 8, T**3 / 3, T**2 / 2],
            [T**3 / 6, T**2 / 2, T],
        ]
    )
    F = np.zeros((_NX, _NX))
    Q = np.zeros((_NX, _NX))
    for i, qj in enumerate(p.jerk_psd):
        sl = slice(3 * i, 3 * i + 3)
        F[sl, sl] = Fb
        Q[sl, sl] = qj * Qb
    return F, Q


#: Half-width of the gimbal-lock band, as |cos q₂| (30° either side of q₂ = ±90°).
_LOCK_BAND = 0.5


def lock_update(x: np.ndarray, P: np.ndarray, std: float) -> tuple[np.ndarray, np.ndarray, float]:
    """The gimbal-lock pseudo-measurement ``0 = sin(q₂) q̇₁ + q̇₃`` (see the module docstring).

    ``x`` (15,), ``P`` (15, 15) after the sample's update; ``std`` the σ at the lock (rad/s).
    Returns the updated ``x``, ``P`` and the weight ``1 − (cos q₂ / 0.5)²`` in (0, 1] (0, and
    ``x``, ``P`` unchanged, outside the band or with ``std = inf``).
    """
    c2 = math.cos(x[3])
    if not math.isfinite(std) or abs(c2) >= _LOCK_BAND:
        return x, P, 0.0
    w = 1.0 - (c2 / _LOCK_BAND) ** 2
    s2 = math.sin(x[3])
    h = s2 * x[1] + x[7]
    H = np.zeros(_NX)
    H[1], H[3], H[7] = s2, c2 * x[1], 1.0
    PH = P @ H
    S = float(H @ PH) + (std / w) ** 2
    K = PH / S
    return x - K * h, P - np.outer(K, PH), w


def _cholesky_min(P: np.ndarray) -> float:
    """Smallest diagonal element of P's Cholesky factor (> 0 ⇔ P SPD), −1 if it fails."""
    try:
        return float(np.diag(np.linalg.cholesky(P)).min())
    except np.linalg.LinAlgError:
        return -1.0
