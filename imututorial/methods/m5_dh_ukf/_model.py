"""Method 5's kinematics and measurement model: the DH chain, the arm models (the module
doc of :mod:`imututorial.methods.m5_dh_ukf`), the units' sensor models and Eq. 22."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from imututorial.conventions import GRAVITY
from imututorial.errors import ConfigurationError
from imututorial.io.chain import chain_from_dict
from imututorial.methods import nominal

#: The authors' root rotation (base frame x = subject's right, y = forward, z = up).
AUTHORS_T0 = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
_MIRROR = np.diag([-1.0, 1.0, 1.0])
#: The nominal sternoclavicular joint → shoulder centre (``nominal.CLAVICLE_MM``, trunk frame
#: x forward, y left, z up) in the DH base frame (x = subject's right, y forward, z up), m.
NOMINAL_CLAVICLE_M: tuple[float, float, float] = (
    -nominal.CLAVICLE_MM[1] / 1000.0,
    nominal.CLAVICLE_MM[0] / 1000.0,
    nominal.CLAVICLE_MM[2] / 1000.0,
)
_HALF_PI = 0.5 * np.pi
#: Segment → the Earth-field/unit order of the measurement vector (root first).
_SEGMENT_ORDER = ("shoulder", "upper_arm", "forearm")

#: The arm models of :func:`arm_model`: the authors' 5 DoFs, the paper's 7 or its 5.
Model = Literal["authors_5dof", "paper_7dof", "paper_5dof"]


# ---------------------------------------------------------------------------- DH chain
def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a × b`` over the last axis (``np.cross`` without its per-call overhead)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(a.shape if a.shape == b.shape else np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def _wrap(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to (−π, π]."""
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


@dataclass(frozen=True, eq=False)
class DHChain:
    """A serial chain of revolute joints in standard Denavit–Hartenberg form.

    Joint *i* (1-based) contributes ``A_i = Rz(q_i + offset_i) Tz(d_i) Tx(a_i) Rx(α_i)``;
    frame 0 is the base rotated by ``T0`` (3, 3). Lengths in metres, angles in rad.
    ``mirror=True`` builds the mirror image (right arm) of the chain (see the module doc).
    """

    offset: np.ndarray
    d: np.ndarray
    a: np.ndarray
    alpha: np.ndarray
    T0: np.ndarray
    mirror: bool = False

    @property
    def n_joints(self) -> int:
        return int(self.offset.size)

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Frames of the chain for joint angles ``q`` (..., n).

        Returns ``R`` (..., n+1, 3, 3) frame → base, ``o`` (..., n+1, 3) frame origins (m) and
        ``u`` (..., n, 3) the joint axes (unit, base frame): joint *i* turns about ``u[i-1]``.
        """
        q = np.asarray(q, dtype=float)
        lead = q.shape[:-1]
        th = q + self.offset
        ct, st = np.cos(th), np.sin(th)
        ca, sa = np.cos(self.alpha), np.sin(self.alpha)
        n = self.n_joints
        R = np.empty((*lead, n + 1, 3, 3))
        o = np.zeros((*lead, n + 1, 3))
        R[..., 0, :, :] = self.T0
        # column form of R_i = R_{i-1} Rz(θ_i) Rx(α_i), o_i = o_{i-1} + a_i x_i + d_i z_{i-1}
        X, Y, Zc = self.T0[:, 0], self.T0[:, 1], self.T0[:, 2]
        for i in range(n):
            c, s_ = ct[..., i, None], st[..., i, None]
            Xn = c * X + s_ * Y
            Yr = c * Y - s_ * X
            o[..., i + 1, :] = o[..., i, :] + self.a[i] * Xn + self.d[i] * Zc
            Y, Zc = ca[i] * Yr + sa[i] * Zc, ca[i] * Zc - sa[i] * Yr
            X = Xn
            R[..., i + 1, :, 0] = X
            R[..., i + 1, :, 1] = Y
            R[..., i + 1, :, 2] = Zc
        u = R[..., :n, :, 2].copy()
        if self.mirror:  # M R M, M o, −M u with M = diag(−1, 1, 1)
            R[..., 0, 1:] *= -1.0
            R[..., 1:, 0] *= -1.0
            o[..., 0] *= -1.0
            u[..., 1:] *= -1.0
        return R, o, u

    def kinematics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray):
        """Outward Newton–Euler recursion (the base is fixed).

        Returns ``R``, ``o`` as :meth:`forward`, and per frame (..., n+1, 3), base
        coordinates: ``omega`` (rad/s), ``omega_dot`` (rad/s²) of the link the frame is attached
        to, and ``acc`` (m/s², gravity excluded) of the frame origin. The origin of frame i−1
        lies on the axis of joint i, so it belongs to links i−1 and i alike:
        ``ω_i = ω_{i−1} + q̇_i u_i``, ``ω̇_i = ω̇_{i−1} + q̈_i u_i + ω_{i−1} × q̇_i u_i``,
        ``a_i = a_{i−1} + ω̇_i × r_i + ω_i × (ω_i × r_i)`` with ``r_i = o_i − o_{i−1}``.
        """
        R, o, u = self.forward(q)
        qd = np.asarray(qd, dtype=float)
        qdd = np.asarray(qdd, dtype=float)
        # the recursion as cumulative sums over the joints (one vectorised step each)
        w = np.zeros(o.shape)
        wd = np.zeros(o.shape)
        acc = np.zeros(o.shape)
        wu = qd[..., None] * u
        np.cumsum(wu, axis=-2, out=w[..., 1:, :])
        np.cumsum(qdd[..., None] * u + _cross(w[..., :-1, :], wu), axis=-2, out=wd[..., 1:, :])
        r = o[..., 1:, :] - o[..., :-1, :]
        wi = w[..., 1:, :]
        np.cumsum(
            _cross(wd[..., 1:, :], r) + _cross(wi, _cross(wi, r)), axis=-2, out=acc[..., 1:, :]
        )
        return R, o, w, wd, acc

    def table(self) -> np.ndarray:
        """The DH table (n, 4): offset, d, a, α (the order of the module doc)."""
        return np.column_stack([self.offset, self.d, self.a, self.alpha])


@dataclass(frozen=True, eq=False)
class ArmModel:
    """A DH chain plus where the arm's segments and points are in it.

    Attributes
    ----------
    name
        The ``Model`` name (``"authors_5dof"``, ``"paper_7dof"`` or ``"paper_5dof"``).
    chain
        The :class:`DHChain`.
    joints
        Joint names (our DoF names; the twin's without the side prefix).
    links
        Segment → (frame index of the link, frame index of its proximal joint centre, frame
        index of its distal joint centre).
    shoulder_frame, elbow_frame, wrist_frame
        Frames whose origins are the shoulder centre, elbow and wrist.
    q_npose, q_tpose
        The configurations assumed in the N-pose and the T-pose (sensor calibration).
    twin_dofs
        Joint → (twin DoF name without side, sign) such that ``twin = sign · (ours − q_npose)``
        (exact for the paper models; for the authors' 5 DoF, whose order is abduction →
        rotation → flexion instead of the twin's flexion → abduction → rotation, exact only
        for movements of one DoF at a time).
    """

    name: str
    chain: DHChain
    joints: tuple[str, ...]
    links: dict[str, tuple[int, int, int]]
    shoulder_frame: int
    elbow_frame: int
    wrist_frame: int
    q_npose: np.ndarray
    q_tpose: np.ndarray
    twin_dofs: dict[str, tuple[str, float]] = field(default_factory=dict)

    @property
    def n_joints(self) -> int:
        return self.chain.n_joints

    def positions(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Shoulder centre, elbow, wrist (..., 3) m in the base frame (root at the origin)."""
        _, o, _ = self.chain.forward(q)
        return (
            o[..., self.shoulder_frame, :],
            o[..., self.elbow_frame, :],
            o[..., self.wrist_frame, :],
        )


def arm_model(
    model: Model,
    la_m: float,
    lf_m: float,
    side: str = "L",
    clavicle_offset_m: tuple[float, float, float] | None = None,
) -> ArmModel:
    """The DH arm models of the module doc (lengths in m; ``clavicle_offset_m`` in the base
    frame, default the nominal :data:`~imututorial.methods.m5_dh_ukf.NOMINAL_CLAVICLE_M`)."""
    if clavicle_offset_m is None:
        clavicle_offset_m = NOMINAL_CLAVICLE_M
    if side not in ("L", "R"):
        raise ConfigurationError(f"side must be 'L' or 'R', got {side!r}")
    mirror = side == "R"
    if model == "authors_5dof":
        return _authors_5dof(la_m, lf_m, mirror)
    if model == "paper_7dof":
        return _paper_7dof(la_m, lf_m, mirror, clavicle_offset_m)
    if model == "paper_5dof":
        return _paper_5dof(la_m, lf_m, mirror)
    raise ConfigurationError(
        f"unknown method-5 model {model!r}; known: authors_5dof, paper_7dof, paper_5dof"
    )


#: The joint names of the paper's 7-DoF model (the 5-DoF model's are the last five).
_NAMES_7 = (
    "sc_elevation",
    "sc_retraction",
    "shoulder_flexion",
    "shoulder_abduction",
    "shoulder_rotation",
    "elbow_flexion",
    "pronation",
)


def _authors_5dof(la_m: float, lf_m: float, mirror: bool) -> ArmModel:
    """The authors' 5-DoF DH table (their ``T0``, shoulder at the base)."""
    hp = _HALF_PI
    chain = DHChain(
        np.array([0.0, -hp, hp, hp, hp]),
        np.array([0.0, 0.0, 0.0, 0.0, lf_m]),
        np.array([0.0, 0.0, la_m, 0.0, 0.0]),
        np.array([hp, hp, 0.0, hp, hp]),
        AUTHORS_T0,
        mirror,
    )
    return ArmModel(
        "authors_5dof",
        chain,
        ("abduction", "rotation", "flexion", "elbow_flexion", "pronation"),
        {"upper_arm": (3, 0, 3), "forearm": (5, 4, 5)},
        0,
        3,
        5,
        np.array([0.0, 0.0, 0.0, 0.0, -hp]),
        np.array([hp, 0.0, 0.0, 0.0, 0.0]),
        {
            "abduction": ("shoulder_abduction", 1.0),
            "rotation": ("shoulder_rotation", 1.0),
            "flexion": ("shoulder_flexion", 1.0),
            "elbow_flexion": ("elbow_flexion", 1.0),
            "pronation": ("pronation", 1.0),
        },
    )


def _paper_7dof(la_m: float, lf_m: float, mirror: bool, clavicle_offset_m) -> ArmModel:
    """The paper's 7-DoF model: the sternoclavicular joint (2 DoFs) at the clavicle offset,
    then the shoulder, elbow and forearm."""
    hp = _HALF_PI
    cx, cy, cz = (float(c) for c in clavicle_offset_m)
    chain = DHChain(
        np.array([0.0, hp, hp, hp, hp, 0.0, 0.0]),
        np.array([0.0, cz, cx, 0.0, la_m, 0.0, lf_m]),
        np.array([0.0, -cy, 0.0, 0.0, 0.0, 0.0, 0.0]),
        np.array([-hp, -hp, -hp, hp, -hp, hp, 0.0]),
        AUTHORS_T0,
        mirror,
    )
    tpose = np.zeros(7)
    tpose[3] = hp
    return ArmModel(
        "paper_7dof",
        chain,
        _NAMES_7,
        {"shoulder": (2, 0, 3), "upper_arm": (5, 3, 5), "forearm": (7, 5, 7)},
        3,
        5,
        7,
        np.zeros(7),
        tpose,
        {n: (n, 1.0) for n in _NAMES_7},
    )


def _paper_5dof(la_m: float, lf_m: float, mirror: bool) -> ArmModel:
    """The paper's model without the sternoclavicular joint (shoulder at the base)."""
    hp = _HALF_PI
    chain = DHChain(
        np.array([hp, hp, hp, 0.0, 0.0]),
        np.array([0.0, 0.0, la_m, 0.0, lf_m]),
        np.zeros(5),
        np.array([-hp, hp, -hp, hp, 0.0]),
        np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]),
        mirror,
    )
    tpose = np.zeros(5)
    tpose[1] = hp
    names = _NAMES_7[2:]
    return ArmModel(
        "paper_5dof",
        chain,
        names,
        {"upper_arm": (3, 0, 3), "forearm": (5, 3, 5)},
        0,
        3,
        5,
        np.zeros(5),
        tpose,
        {n: (n, 1.0) for n in names},
    )


def arm_chain(
    model: Model,
    la_m: float,
    lf_m: float,
    side: str = "L",
    clavicle_offset_m: tuple[float, float, float] | None = None,
    *,
    trunk: Literal["fixed", "free"] = "fixed",
):
    """The DH arm models of :func:`arm_model` as chain descriptions
    (:class:`imututorial.io.chain.Chain`, the type any user's chain has), in the book's segment
    frames (x forward, y left, z up in the N-pose; the DH base is ``_R_base_segment`` of it).

    Joint axes (s = +1 left, −1 right), each in the parent's frame at zero angles, in the
    order of the DH joints: ``"paper_7dof"`` a fixed trunk, the clavicle (universal: s·x
    elevation, s·z retraction; link = the clavicle offset), the shoulder (spherical: −y
    flexion, s·x abduction, −s·z rotation), the elbow (universal: −y flexion, −s·z
    pronation); ``"paper_5dof"`` the same from the shoulder centre; ``"authors_5dof"`` the
    shoulder in the authors' order (s·x abduction, −s·z rotation, −y flexion), the elbow as
    above. :func:`imututorial.methods.joint_chain.chain_model` of it has the kinematics of
    the DH table (``tests/methods/test_joint_chain.py``): joint angles, positions and link frames up
    to each link's constant DH frame rotation.

    ``trunk="free"``: the trunk is a free root carrying the trunk unit (``unit: trunk``), its
    orientation estimated about the sternoclavicular joint (a moving chest instead of the DH
    models' fixed base; its translation is neglected, as method 4 does).
    """

    if side not in ("L", "R"):
        raise ConfigurationError(f"side must be 'L' or 'R', got {side!r}")
    sg = 1.0 if side == "L" else -1.0
    x, y, z = ([sg, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -sg])
    elbow = {"type": "universal", "axes": [y, z]}
    if model == "authors_5dof":
        shoulder = {"type": "spherical", "axes": [x, z, y]}
    elif model in ("paper_7dof", "paper_5dof"):
        shoulder = {"type": "spherical", "axes": [y, x, z]}
    else:
        raise ConfigurationError(
            f"unknown method-5 model {model!r}; known: authors_5dof, paper_7dof, paper_5dof"
        )
    if trunk not in ("fixed", "free"):
        raise ConfigurationError(f"trunk must be 'fixed' or 'free', not {trunk!r}")
    segs: list[dict] = [{"name": "trunk", "joint": {"type": trunk}}]
    if trunk == "free":
        segs[0]["unit"] = "trunk"
    arm_parent = "trunk"
    if model == "paper_7dof":
        c = np.asarray(NOMINAL_CLAVICLE_M if clavicle_offset_m is None else clavicle_offset_m)
        c_seg = _R_base_segment(side).T @ (_MIRROR @ c if side == "R" else c)
        segs.append(
            {
                "name": "shoulder",
                "parent": "trunk",
                "unit": "shoulder",
                "length_m": float(np.linalg.norm(c_seg)),
                "placement": {"axis": c_seg.tolist()},
                "joint": {"type": "universal", "axes": [[sg, 0.0, 0.0], [0.0, 0.0, sg]]},
            }
        )
        arm_parent = "shoulder"
    segs += [
        {
            "name": "upper_arm",
            "parent": arm_parent,
            "unit": "upper_arm",
            "length_m": float(la_m),
            "joint": shoulder,
        },
        {
            "name": "forearm",
            "parent": "upper_arm",
            "unit": "forearm",
            "length_m": float(lf_m),
            "joint": elbow,
        },
    ]
    return chain_from_dict({"version": 1, "segments": segs}, f"<method 5 {model}>")


def euler_zyx(psi: np.ndarray, theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """``Rz(ψ) Ry(θ) Rx(φ)`` (..., 3, 3), the authors' z-y-x mounting angles."""
    cz, sz = np.cos(psi), np.sin(psi)
    cy, sy = np.cos(theta), np.sin(theta)
    cx, sx = np.cos(phi), np.sin(phi)
    return np.stack(
        [
            np.stack([cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx], -1),
            np.stack([sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx], -1),
            np.stack([-sy, cy * sx, cy * cx], -1),
        ],
        -2,
    )


def _rot_z(angle: np.ndarray) -> np.ndarray:
    z = np.zeros_like(angle)
    return euler_zyx(angle, z, z)


def _R_base_segment(side: str) -> np.ndarray:
    """Twin/book segment frame in the N-pose (x forward, y left, z up) → DH base frame."""
    del side  # the same for both arms: base x = subject's right, y = forward
    return np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


# ---------------------------------------------------------------------------- sensors
@dataclass(frozen=True, eq=False)
class SensorModel:
    """One unit in the chain: link, mounting, lever arm, Earth field.

    ``R_0s = R_0k(q) · Rz(q_k)^[double_count] · R_mount``; lever arm from the proximal joint
    centre (``lever`` (3,): in the unit frame for ``"sensor_x"``; for ``"link"`` the fraction
    along the link and the offset along the unit's z in ``lever[0]``, ``lever[2]``).
    """

    segment: str
    link: int
    proximal: int
    distal: int
    R_mount: np.ndarray
    double_count: bool
    lever_mode: str
    lever: np.ndarray
    m0: np.ndarray


def _sensor_frames(R, sensors: tuple[SensorModel, ...], q):
    """``R_0s`` (..., 3, 3) of every unit from the chain frames ``R`` (..., n+1, 3, 3)."""
    out = []
    for s in sensors:
        Rk = R[..., s.link, :, :]
        if s.double_count:
            Rk = Rk @ _rot_z(q[..., s.link - 1])
        out.append(Rk @ s.R_mount)
    return out


def measurement(
    model: ArmModel,
    sensors: tuple[SensorModel, ...],
    x: np.ndarray,
    gravity_sign: float = 1.0,
) -> np.ndarray:
    """Eq. 22: the predicted ``[ω_s; f_s/g; m_s]`` of every unit for states ``x`` (..., 3n).

    Vectorised over the leading dimensions (all sigma points at once). ``gravity_sign`` +1:
    specific force ``R_0sᵀ(a + g ẑ)``; −1: the authors' ``R_0sᵀ(a − g ẑ)``. Returns
    (..., 9·units).
    """
    x = np.asarray(x, dtype=float)
    q, qd, qdd = x[..., 0::3], x[..., 1::3], x[..., 2::3]
    R, o, w, wd, acc = model.chain.kinematics(q, qd, qdd)
    Rs = _sensor_frames(R, sensors, q)
    links = [sm.link for sm in sensors]
    R0s = np.stack(Rs, axis=-3)  # (..., units, 3, 3)
    wk = w[..., links, :]
    wdk = wd[..., links, :]
    r = np.empty(wk.shape)
    for i, sm in enumerate(sensors):
        if sm.lever_mode == "sensor_x":
            r[..., i, :] = R0s[..., i, :, :] @ sm.lever
        else:
            r[..., i, :] = (
                sm.lever[0] * (o[..., sm.distal, :] - o[..., sm.proximal, :])
                + sm.lever[2] * R0s[..., i, :, 2]
            )
    a = acc[..., [sm.proximal for sm in sensors], :] + _cross(wdk, r) + _cross(wk, _cross(wk, r))
    a[..., 2] += gravity_sign * GRAVITY
    m0 = np.stack([sm.m0 for sm in sensors])
    v = np.empty((*wk.shape, 3))  # (..., units, 3, 3): columns ω, f/g, m₀
    v[..., 0], v[..., 1], v[..., 2] = wk, a / GRAVITY, m0
    out = np.swapaxes(R0s, -1, -2) @ v  # columns: ω_s, f_s/g, m_s
    return np.swapaxes(out, -1, -2).reshape(*out.shape[:-3], 9 * len(sensors))
