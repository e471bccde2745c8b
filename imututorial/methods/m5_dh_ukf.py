"""Method 5 (paper Sec. 3.5, Eq. 17 and Eq. 22): Peppoloni et al.'s unscented Kalman filter on a
Denavit–Hartenberg model of the arm.

The state is ``X = [q₁ q̇₁ q̈₁ … q_n q̇_n q̈_n]`` (joint angle, rate and acceleration of every
DoF, rad, rad/s, rad/s²); the process (Eq. 17) is constant angular acceleration per joint,
``F_i = [[1, T, T²/2], [0, 1, T], [0, 0, 1]]``. The measurement (Eq. 22) of every unit *s* on
link *k* is the outward Newton–Euler kinematics of the chain, evaluated at the unit:

* gyro ``ω_s = R_0sᵀ ω_k``;
* accelerometer (in g) ``f_s = R_0sᵀ (a_P + ω̇_k × r + ω_k × (ω_k × r) + g ẑ) / g`` with ``a_P``
  the acceleration of the proximal joint centre and ``r`` the lever arm from it to the unit
  (specific force: +1 g upwards at rest);
* magnetometer ``m_s = R_0sᵀ m₀,s`` with a fitted Earth-field vector per unit.

The filter is filterpy's :class:`~filterpy.kalman.UnscentedKalmanFilter` with
:class:`~filterpy.kalman.MerweScaledSigmaPoints` (the authors' α = 1, β = 2, κ = 1; filterpy's
``λ = α²(n + κ) − n`` equals the authors' ``n + κ`` scaling: λ = 1, ``c = n + λ`` = 16 for
n = 15, W_m0 = 1/16, W_c0 = 2.0625, W_i = 1/32) and angle-aware ``x_mean_fn`` (circular mean
of the angle components), ``residual_x`` and ``state_add`` (wrapped to (−π, π]). Two parts are
overridden for speed (:class:`BatchedUKF`): the prediction is the linear Kalman prediction
``x⁻ = F x``, ``P⁻ = F P Fᵀ + Q`` (exact for the linear Eq. 17 and what the authors' code
does; filterpy's sigma-point prediction gives the same moments up to rounding), and the
measurement function is evaluated on all sigma points in one numpy call instead of filterpy's
per-point loop. Sigma points, weights, the update equations and the angle functions are
filterpy's.

Engines (:func:`track`'s ``engine``): ``"filterpy"`` runs :class:`BatchedUKF` (the filter
the chapter reads); ``"fast"`` (the default) runs the same arithmetic as one compiled loop
(``imututorial.methods._fast.m5``: the sigma points from the upper Cholesky factor of
``(λ+n)P`` with the same jitter, Eq. 22 on every point, filterpy's weights and update, the
gain through a Cholesky factor of ``S``). Both share the setup (``_setup``: model,
mountings, R, the input checks) and the assembly of the Trajectory; they agree to rounding
(``tests/test_methods_contract.py``). With the authors' preset ``S`` is ill-conditioned in
the first samples (x₀ = 0 and the authors' tiny R; condition numbers of order 1e7 measured on
the contract test's twin run): there the reference itself moves by a few 1e-9 rad when
numpy's inverse is replaced by scipy's, and the engines differ by a few 1e-10 rad (below
1e-10 of the arm's reach in the positions); after the start-up both agree to ≈ 1e-13.

Kinematic models (:func:`arm_model`; theory in the book's method-5 chapter):

``"authors_5dof"``
    ``h_pep_5D_L``/``DHCh`` of the authors' code (matlab reference §3.6), the one that produced
    the published numbers: root rotation ``T₀ = [[−1,0,0],[0,0,1],[0,1,0]]`` (base frame x =
    subject's right, y forward, z up), the shoulder at the origin, two units (upper arm,
    forearm). Standard DH (θ = q + offset, d, a, α):

    ====  =========  ====  ====  =====  =====================================
    i     offset     d     a     α      meaning (left arm)
    ====  =========  ====  ====  =====  =====================================
    1     0          0     0     π/2    q₁ abduction (π/2: arm lateral, −x)
    2     −π/2       0     0     π/2    q₂ humeral rotation
    3     +π/2       0     la    0      q₃ shoulder flexion (arm → +y)
    4     +π/2       0     0     π/2    q₄ elbow flexion (forearm → +y)
    5     +π/2       lf    0     π/2    q₅ pronation/supination
    ====  =========  ====  ====  =====  =====================================

    Elbow = origin of frame 3, wrist = origin of frame 5.
``"paper_7dof"``
    The paper's model: chest as root, two clavicle DoFs and the clavicle (shoulder) unit, then
    three shoulder and two elbow DoFs. The paper gives no table; ours follows the joint order
    of Peppoloni et al.'s 7-DoF model with the book's anatomical axes (the convention of the
    body model the twin also uses, so the angles are comparable with its DoFs; the lengths are
    the calibration's and :mod:`imututorial.methods.nominal`'s, never the twin's) (left arm;
    base frame as above, same ``T₀``):

    ====  =========  =====  =====  =====  =======================================
    i     offset     d      a      α      DoF (twin name), axis in the N-pose
    ====  =========  =====  =====  =====  =======================================
    1     0          0      0      −π/2   clavicle elevation (sc_elevation), +y
    2     +π/2       c_z    −c_y   −π/2   clavicle retraction (sc_retraction), +z
    3     +π/2       c_x    0      −π/2   shoulder flexion, +x through the shoulder
    4     +π/2       0      0      +π/2   shoulder abduction, +y
    5     +π/2       la     0      −π/2   shoulder (internal) rotation, −z
    6     0          0      0      +π/2   elbow flexion, +x through the elbow
    7     0          lf     0      0      pronation, −z
    ====  =========  =====  =====  =====  =======================================

    ``c = (c_x, c_y, c_z)`` = sternoclavicular joint → shoulder joint centre in the base frame
    (:attr:`Params.clavicle_offset_m`; default ``nominal.CLAVICLE_MM`` in the base frame:
    −175, 0, 0 mm). Shoulder centre = origin
    of frame 3, elbow = origin of frame 5, wrist = origin of frame 7. All angles are zero in the
    N-pose.
``"paper_5dof"``
    Rows 3-7 of the 7-DoF table rooted at the shoulder centre (``T₀ = [[0,0,1],[−1,0,0],
    [0,−1,0]]``): the paper's model without the clavicle DoFs, used by :meth:`Params.paper`
    when the input has no clavicle ("shoulder") unit.

The right arm is the mirror image: positions ``M p``, frames ``M R M``, joint axes ``−M u``
(``M = diag(−1, 1, 1)``), so positive angles keep their anatomical meaning on both sides.

Outputs (:class:`~imututorial.methods.base.Trajectory`): elbow and wrist in mm **relative to
the shoulder joint centre** (the origin of the 5-DoF chains; the 7-DoF chain's shoulder centre
moves with the clavicle and is subtracted), in the base frame; this is the reference that
:func:`imututorial.pipelines.reproduce.truth_errors` uses (true wrist − true shoulder centre).
``q_upper_arm``, ``q_forearm``: the units' orientations ``R_0s`` (unit → base) at the posterior
mean; ``joint_angles`` (n, 5 or 7) in the model's joint order (``ArmModel.joints``).
``diagnostics``: ``P_diag`` (n, dim_x) posterior variances, ``nis`` (n,) normalised innovation
squared ``yᵀS⁻¹y`` (NaN where an update was undone), ``jitter`` (n,) Cholesky regularisations,
``rejected`` (n,) updates undone because they produced non-finite values, ``diverged`` (n,)
bool (sticky), ``shoulder_mm`` (shoulder centre relative to the chain root), ``wrist_root_mm``
(wrist relative to the chain root: the sternoclavicular joint for the 7-DoF model),
``joint_angles_posterior``/``_prior``/``_lagged``, ``joint_rates``; with the unscented output
also ``wrist_unscented_mm``, ``elbow_unscented_mm`` (raw unscented means) and
``wrist_cov_mm2`` (n, 3, 3).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Literal

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from imututorial.conventions import GRAVITY, MM_PER_M
from imututorial.errors import ConfigurationError
from imututorial.methods import nominal
from imututorial.methods.base import ArmInput, MethodSpec, Trajectory, check_engine, register
from imututorial.methods.joint_chain import (
    ChainTrajectory,
    ChainUnit,
    chain_outputs,
    chain_problem,
    unit_measurements,
)
from imututorial.rotations import quaternion as quat

__all__ = [
    "AUTHORS_T0",
    "NOMINAL_CLAVICLE_M",
    "ArmModel",
    "BatchedUKF",
    "ChainTrajectory",
    "ChainUnit",
    "DHChain",
    "Params",
    "SensorModel",
    "State",
    "arm_chain",
    "arm_chain_units",
    "arm_model",
    "authors_code_ablation_params",
    "authors_code_departures",
    "euler_zyx",
    "fit_mounting",
    "measurement",
    "track",
    "track_chain",
]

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


#: engines of :func:`track` (:data:`~imututorial.methods.base.ENGINES`), the default first
ENGINES = ("fast", "filterpy")
_ENGINE_OWNER = "m5"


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
    frame, default the nominal :data:`NOMINAL_CLAVICLE_M`)."""
    if clavicle_offset_m is None:
        clavicle_offset_m = NOMINAL_CLAVICLE_M
    if side not in ("L", "R"):
        raise ConfigurationError(f"side must be 'L' or 'R', got {side!r}")
    mirror = side == "R"
    hp = _HALF_PI
    if model == "authors_5dof":
        chain = DHChain(
            np.array([0.0, -hp, hp, hp, hp]),
            np.array([0.0, 0.0, 0.0, 0.0, lf_m]),
            np.array([0.0, 0.0, la_m, 0.0, 0.0]),
            np.array([hp, hp, 0.0, hp, hp]),
            AUTHORS_T0,
            mirror,
        )
        return ArmModel(
            model,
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
    names7 = (
        "sc_elevation",
        "sc_retraction",
        "shoulder_flexion",
        "shoulder_abduction",
        "shoulder_rotation",
        "elbow_flexion",
        "pronation",
    )
    if model == "paper_7dof":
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
            model,
            chain,
            names7,
            {"shoulder": (2, 0, 3), "upper_arm": (5, 3, 5), "forearm": (7, 5, 7)},
            3,
            5,
            7,
            np.zeros(7),
            tpose,
            {n: (n, 1.0) for n in names7},
        )
    if model == "paper_5dof":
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
        return ArmModel(
            model,
            chain,
            names7[2:],
            {"upper_arm": (3, 0, 3), "forearm": (5, 3, 5)},
            0,
            3,
            5,
            np.zeros(5),
            tpose,
            {n: (n, 1.0) for n in names7[2:]},
        )
    raise ConfigurationError(
        f"unknown method-5 model {model!r}; known: authors_5dof, paper_7dof, paper_5dof"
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
    the DH table (``tests/test_joint_chain.py``): joint angles, positions and link frames up
    to each link's constant DH frame rotation.

    ``trunk="free"``: the trunk is a free root carrying the trunk unit (``unit: trunk``), its
    orientation estimated about the sternoclavicular joint (a moving chest instead of the DH
    models' fixed base; its translation is neglected, as method 4 does).
    """
    from imututorial.io.chain import chain_from_dict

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


# ---------------------------------------------------------------------------- parameters
@dataclass(frozen=True)
class Params:
    """Tunables of method 5. Defaults = :meth:`paper`; :meth:`authors_code` for ``pepmodel.m``.

    Attributes
    ----------
    model
        DH model (module doc): ``"authors_5dof"``, ``"paper_7dof"`` or ``"paper_5dof"``.
    clavicle_fallback
        With ``"paper_7dof"`` and no ``"shoulder"`` (clavicle unit) signals in the input, run
        ``"paper_5dof"`` instead (the clavicle DoFs are not observable without that unit);
        ``False`` raises. ``Trajectory.final_state.model`` says which ran.
    prediction
        ``"linear"``: ``x⁻ = F x``, ``P⁻ = F P Fᵀ + Q`` (the authors; one Cholesky factorisation
        less per sample); ``"unscented"``: filterpy's sigma-point prediction with the circular
        ``x_mean_fn`` (the same moments for the linear Eq. 17 up to the circular mean of the
        angles, which equals the arithmetic one to O(σ²)).
    q_process
        Process-noise variances per joint for (q, q̇, q̈) of Eq. 17, rad², (rad/s)², (rad/s²)²;
        the authors' ``0.1·diag((T²/2)², T², 1)`` at T = 0.01 s = (2.5e-10, 1e-5, 0.1). Diagonal.
    p0
        Initial covariance ``P₀ = p0·I`` (authors 0.1).
    alpha, beta, kappa
        Merwe scaled sigma points (authors 1, 2, 1: λ = 1).
    initial
        ``"zero"`` (authors: x₀ = 0, q₅ = 0 although their N-pose has q₅ = −π/2) or
        ``"npose"`` (x₀ = the model's N-pose angles, zero rates).
    sensor_calibration
        How each unit's rotation relative to its link (``R_ks``) is found.
        ``"fit"``: the authors' ``hnjoint_SensOr_5L``: three z-y-x Euler angles per unit,
        minimising ``Σ ‖f̄/g − R_0s(q_pose)ᵀ ĝ₀‖²`` over the N- and T-pose with the model's
        assumed pose configurations (``scipy.optimize.minimize``, BFGS like ``fminunc``, from
        the authors' initial angles (0, 0, π/2), (π/2, 0, π/2); several starts for the other
        units). :class:`~imututorial.methods.base.ArmCalibration` carries N-pose means only,
        so the T-pose gravity is rebuilt from ``R_segment_sensor`` at the assumed 90° abduction
        (:func:`fit_mounting` takes measured T-pose means instead).
        ``"segment"``: ``R_ks = R_0k(q_N)ᵀ R_base,segment R_segment_sensor`` from
        :func:`imututorial.calibration.sensor_to_segment` (N-pose gravity + T-pose abduction
        plane; independent of the actual abduction angle and of the clavicle's elevation in the
        T-pose).
    gravity
        ``"physical"``: the accelerometer model is the specific force, ``+g ẑ`` at rest.
        ``"authors"``: their ``g₀ = (0, 0, −9.81)`` added to the linear acceleration; the
        fitted mounting then absorbs the sign by a 180° flip of the unit (the gyro and the
        linear-acceleration terms then have the wrong sign about the flipped axes).
    double_count
        The authors' double count: the last joint angle of the unit's link (q₃ for the upper
        arm, q₅ for the forearm) is added to the unit's z mounting angle although it is already
        in the DH chain: ``R_0s = R_0k(q) Rz(q_k) R_ks``.
    lever_arm
        Where the unit is: ``"sensor_x"`` (authors): ``r = R_0s (f·l, 0, δ)`` from the
        proximal joint, i.e. along the unit's own x axis; ``"link"``: ``r = f·(distal −
        proximal joint) + δ·z_s`` (along the link, δ along the unit's z, away from the bone).
    lever_arm_fraction, lever_arm_offset_m
        ``f`` and ``δ`` (m) per segment (shoulder, upper arm, forearm). Authors: 0.66, 0.66
        and −0.05 m. :meth:`paper`: the protocol's nominal mounting and published anthropometry
        (``nominal.UNIT_FRACTION``: mid-clavicle, mid upper arm, the forearm near the wrist;
        ``nominal.SKIN_OFFSET_MM``: 20, 60, 35 mm out), standing for the paper's "measured"
        translation a user measures on the subject; :meth:`oracle`: the twin's truth.
    r_scale
        ``R = blkdiag(k_ω cov_N(gyro), k_a cov_N(acc), k_m cov_N(mag))`` per unit (plus
        ``model_error`` and ``r_floor``); authors (0.1, 1e-5, 0.05): on the real units that
        trusts the accelerometer to ≈ 0.01 m/s², far below its model error.
    model_error
        Standard deviation of each measurement's model error (gyro rad/s, accelerometer m/s²,
        magnetometer as a fraction of the unit's N-pose field norm), added in quadrature to
        the N-pose covariances: the budgets of :mod:`imututorial.methods.nominal`
        (``rss(GYRO_BUDGET)``, ``rss(ACC_BUDGET)``, ``MAG_RELATIVE_STD``; the white-noise term
        then counts twice, which is negligible). ``None`` (authors): none.
    acc_cov_in_g
        Divide the accelerometer covariance (m/s²)² by g² (the measurement is in g). The
        authors did not (their acc variance is 96× too large for its unit... and still tiny).
    r_from_upper_arm
        The authors' code overwrote the forearm block with the upper arm's: every unit gets the
        upper-arm unit's covariances.
    r_floor
        Variance added to the diagonal of each block (gyro (rad/s)², acc g², mag unit²): a
        numerical floor that keeps ``S`` invertible; the model errors are ``model_error``,
        the noise floor of the N-pose rule the ``*_noise_floor`` fields.
    acc_noise_floor
        The noise floor's test for the accelerometer's N-pose covariance (m/s²)², before
        ``r_scale`` and ``acc_cov_in_g``: a white-noise density, m/s²/√Hz, at the per-sample
        variance ``σ²/T``; an eigenvalue below it is not sensor noise (a simulation, a
        processed signal) and is replaced by ``acc_noise_typical``
        (:func:`~imututorial.methods.nominal.floor_covariance`, as method 1's); ``None``: no
        floor. Not in the paper or the authors' code; without it a noise-free recording gives
        the authors' preset (whose R is their rule only) ``R ≈ r_floor``, and on the short twin
        (seed 0) L_EF/L_SF land at 286/414 mm against 21/207 mm with the units' noise (with
        the floor 9/101). Default the Xsens MTx's 0.002 m/s²/√Hz
        (:data:`~imututorial.methods.nominal.ACC_NOISE_DENSITY`); on the real units' rest
        (UpS1) the smallest eigenvalue is 2.3-7.7× the test, so it does not bind on real data
        and every preset has it (the paper preset's ``model_error`` dwarfs it anyway).
    acc_noise_typical
        The density (m/s²/√Hz, variance ``σ²/T``) that replaces an eigenvalue below the test:
        the authors' units' typical rest noise, 0.007 (UpS1;
        :data:`~imututorial.methods.nominal.ACC_TYPICAL_DENSITY`); ``None``: the test's value.
    mag_noise_floor, mag_noise_typical
        The same for the magnetometer, σ per sample as a fraction of the unit's N-pose field
        norm (:data:`~imututorial.methods.nominal.MAG_NOISE_RELATIVE`, the MTx's, and
        :data:`~imututorial.methods.nominal.MAG_TYPICAL_RELATIVE`, 0.3 %, method 1's values);
        ``None`` (every preset): no floor. On UpS1 it would bind only on the Trunk unit, which
        method 5 does not use; on the short twin it makes the authors' preset's noise-free L_SF
        worse than with the units' noise (237 against 207 mm with the accelerometer's floor:
        the substitute, 0.3 % of the field, trusts the field 3.4× more in σ than the N-pose
        rest of the twin with noise, which also holds the body's sway), so no preset sets
        it.
    gyro_noise_floor, gyro_noise_typical
        The same for the gyroscope (rad/s/√Hz); ``None`` (every preset): no floor, a noise-free
        gyroscope then gives ``R_ω ≈ r_floor``, right for a gyroscope without noise (method 2's
        argument). The Xsens MTx's 0.05 °/s/√Hz
        (:data:`~imututorial.methods.nominal.GYRO_NOISE_DENSITY`) fails the real units as a
        test: their rest variance (UpS1) is 0.10-0.15 of its ``σ²/T`` on every arm unit but
        R_upper_arm (static σ 0.017 rad/s), and
        their typical static σ, 0.003-0.004 rad/s (matlab reference §1), is below it, so it
        would change every preset's results on real data.
    use_gyro_bias
        Subtract the calibration's at-rest gyro bias (neither the paper nor the authors).
    position_output
        ``"unscented"`` (authors): elbow and wrist = unscented mean of the forward kinematics
        over sigma points drawn from the posterior (then put back on the arm's lengths, see
        :func:`track`); ``"mean"``: forward kinematics of the posterior mean.
    angles_output
        ``"lagged"`` (authors: the stored angles are the state before the step, i.e. the
        posterior of the previous sample: their stored ``ang(:, k+1)`` through the forward
        kinematics gives their stored wrist ``k`` to 0.02 mm) or ``"posterior"``.
    clavicle_offset_m
        Sternoclavicular joint → shoulder centre, base frame (left arm; m).
    npose_pronation
        Pronation angle (last joint) assumed in the N-pose, rad, for the sensor calibration,
        the Earth-field vectors and ``initial="npose"``. ``None``: the model's: the authors'
        −π/2 (5 DoF; their T-pose has 0, i.e. palms forward in the N-pose and down in the
        T-pose) or 0 for the paper models (palms facing the thighs in the N-pose and down in
        the T-pose without pronation, the book's N-pose convention). With that convention the
        authors' −π/2 is a protocol mismatch: the forearm unit's Earth-field vector comes out
        rotated by 90° (and, with the double count, the N-pose gravity too);
        :func:`imututorial.pipelines.reproduce.reproduce` therefore sets it from the subject's
        N/T-pose convention (:func:`imututorial.pipelines.reproduce.authors_npose_pronation`).
    nis_probability, nis_factor
        Divergence test on the normalised innovation squared: ``diverged`` when the NIS summed
        over the last ``divergence_window`` samples exceeds ``nis_factor`` times the χ²
        quantile ``nis_probability`` of ``divergence_window · dim_z`` degrees of freedom (the
        distribution of that sum for a consistent filter). The filter is not consistent in
        fast movements: with the authors' process noise the prediction lags and the windowed
        NIS sum of a clean realistic twin run reaches 12-18 times the plain quantile in the
        fast repetitions (twin seed 11, which no reported result uses), hence ``nis_factor``
        = 30: a sustained NIS beyond that is a failure, not a fast movement (a broken gyro is
        caught). ``nis_probability=None``: no NIS test (the authors: with their R the NIS is
        always far beyond any bound).
    divergence_angle_std
        ``diverged`` when the standard deviation of any joint angle exceeds this (rad).
    divergence_window
        Samples of the windowed NIS sum (the divergence test).
    q_process_position
        :func:`track_chain` only: process-noise variances of a prismatic DoF (a free root's
        position; m², (m/s)², (m/s²)²), Eq. 17 as for the angles: the position and velocity
        terms of ``q_process`` and an acceleration step of 0.1 m/s² standard deviation per
        sample (a jerk of 10 m/s³ at 100 Hz, slow hand-held or trunk motion; assumed, not
        tuned on data). Per sample like ``q_process``. The position is observed only through
        the double integral of the accelerometers: it drifts.
    """

    model: Model = "paper_7dof"
    clavicle_fallback: bool = True
    prediction: Literal["linear", "unscented"] = "linear"
    q_process: tuple[float, float, float] = (2.5e-10, 1e-5, 0.1)
    p0: float = 0.1
    alpha: float = 1.0
    beta: float = 2.0
    kappa: float = 1.0
    initial: Literal["zero", "npose"] = "npose"
    sensor_calibration: Literal["fit", "segment"] = "segment"
    gravity: Literal["physical", "authors"] = "physical"
    double_count: bool = False
    lever_arm: Literal["sensor_x", "link"] = "link"
    lever_arm_fraction: tuple[float, float, float] = tuple(
        nominal.UNIT_FRACTION[s] for s in ("shoulder", "upper_arm", "forearm")
    )
    lever_arm_offset_m: tuple[float, float, float] = tuple(
        nominal.SKIN_OFFSET_MM[s] / 1000.0 for s in ("shoulder", "upper_arm", "forearm")
    )
    r_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    model_error: tuple[float, float, float] | None = (
        round(nominal.rss(nominal.GYRO_BUDGET), 3),
        round(nominal.rss(nominal.ACC_BUDGET), 2),
        nominal.MAG_RELATIVE_STD,
    )
    acc_cov_in_g: bool = True
    r_from_upper_arm: bool = False
    r_floor: tuple[float, float, float] = (1e-9, 1e-9, 1e-9)
    acc_noise_floor: float | None = nominal.ACC_NOISE_DENSITY
    acc_noise_typical: float | None = nominal.ACC_TYPICAL_DENSITY
    mag_noise_floor: float | None = None
    mag_noise_typical: float | None = None
    gyro_noise_floor: float | None = None
    gyro_noise_typical: float | None = None
    use_gyro_bias: bool = False
    position_output: Literal["unscented", "mean"] = "mean"
    angles_output: Literal["lagged", "posterior"] = "posterior"
    clavicle_offset_m: tuple[float, float, float] = NOMINAL_CLAVICLE_M
    npose_pronation: float | None = None
    nis_probability: float | None = 0.999
    nis_factor: float = 30.0
    divergence_angle_std: float = 1.0
    divergence_window: int = 100
    q_process_position: tuple[float, float, float] = (2.5e-10, 1e-5, 1e-2)

    def __post_init__(self):
        choices = {
            "model": ("authors_5dof", "paper_7dof", "paper_5dof"),
            "prediction": ("linear", "unscented"),
            "initial": ("zero", "npose"),
            "sensor_calibration": ("fit", "segment"),
            "gravity": ("physical", "authors"),
            "lever_arm": ("sensor_x", "link"),
            "position_output": ("unscented", "mean"),
            "angles_output": ("lagged", "posterior"),
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ConfigurationError(
                    f"m5 Params.{name} must be one of {allowed}, got {getattr(self, name)!r}"
                )
        for name in ("q_process", "q_process_position", "r_scale", "r_floor", "lever_arm_fraction"):
            v = getattr(self, name)
            if len(v) != 3 or not all(math.isfinite(x) and x >= 0 for x in v):
                raise ConfigurationError(f"m5 Params.{name} needs 3 finite values ≥ 0, got {v}")
        for sensor in ("acc", "mag", "gyro"):
            test, typical = (getattr(self, f"{sensor}_noise_{k}") for k in ("floor", "typical"))
            for name, v in ((f"{sensor}_noise_floor", test), (f"{sensor}_noise_typical", typical)):
                if v is not None and not (math.isfinite(v) and v >= 0):
                    raise ConfigurationError(f"m5 Params.{name} must be ≥ 0 or None, got {v!r}")
            if test is not None and typical is not None and typical < test:
                raise ConfigurationError(
                    f"m5 Params.{sensor}_noise_typical ({typical!r}) must not be below "
                    f"{sensor}_noise_floor ({test!r})"
                )
        if len(self.lever_arm_offset_m) != 3 or len(self.clavicle_offset_m) != 3:
            raise ConfigurationError("m5 Params: offsets need 3 values")
        if not (math.isfinite(self.p0) and self.p0 > 0):
            raise ConfigurationError(f"m5 Params.p0 must be > 0, got {self.p0}")
        if not (self.alpha > 0 and math.isfinite(self.beta) and math.isfinite(self.kappa)):
            raise ConfigurationError("m5 Params: sigma-point α > 0, finite β, κ")
        if self.model_error is not None and (
            len(self.model_error) != 3
            or not all(math.isfinite(x) and x >= 0 for x in self.model_error)
        ):
            raise ConfigurationError(
                f"m5 Params.model_error needs 3 finite values ≥ 0 or None, got {self.model_error}"
            )
        if self.nis_probability is not None and not 0.0 < self.nis_probability < 1.0:
            raise ConfigurationError("m5 Params.nis_probability must be in (0, 1) or None")
        if not (math.isfinite(self.nis_factor) and self.nis_factor > 0):
            raise ConfigurationError("m5 Params.nis_factor must be > 0")
        if self.divergence_window < 1 or not self.divergence_angle_std > 0:
            raise ConfigurationError("m5 Params: divergence_window ≥ 1, divergence_angle_std > 0")

    @classmethod
    def paper(cls) -> Params:
        """Sec. 3.5 as stated: the 7-DoF model rooted at the chest with the clavicle unit
        (5 DoF without it), the physical accelerometer model, no double count, lever arms
        along the links (the nominal mounting), each unit's own N-pose covariances plus the
        model-error budgets, x₀ = the N-pose, sensor rotations from the N/T-pose calibration,
        posterior angles and the FK of the posterior mean, and a χ² divergence test over a
        window. Filter numbers the paper does not give are the authors' (Q, P₀, α, β, κ)."""
        return cls()

    @classmethod
    def oracle(cls, truth, side: str = "L", **changes) -> Params:
        """The truth-fed variant: the units' true lever arms and the true clavicle vector from
        a twin truth mapping (:func:`imututorial.methods.oracle.truth_geometry`, e.g.
        ``DataSet.truth``), everything else as :meth:`paper` (or ``changes``). Only for
        showing what a perfect model buys: a real user has no such file."""
        from imututorial.methods.oracle import truth_geometry

        g = truth_geometry(truth, side)
        order = ("shoulder", "upper_arm", "forearm")
        base = cls()
        frac = tuple(g.fraction.get(s, base.lever_arm_fraction[i]) for i, s in enumerate(order))
        off = tuple(g.skin_m.get(s, base.lever_arm_offset_m[i]) for i, s in enumerate(order))
        cx, cy, cz = g.clavicle_m  # trunk frame (left-arm signs) → DH base frame
        values = {
            "lever_arm_fraction": frac,
            "lever_arm_offset_m": off,
            "clavicle_offset_m": (-cy, cx, cz),
        }
        values.update(changes)
        return cls(**values)

    @classmethod
    def authors_code(cls) -> Params:
        """``pepmodel.m`` mode 0 (matlab reference §3.6): 5 DoF, two units, ``g₀ = (0,0,−9.81)``
        absorbed by the fitted mounting, the q₃/q₅ double count, x₀ = 0, lever arms
        ``(0.66 l, 0, −0.05)`` in the unit frames, R from the upper-arm unit for both
        (0.1, 1e-5, 0.05 × N-pose covariances, acc in (m/s²)² on a g measurement), the
        unscented FK mean and the lagged (one sample late) angles. Numerical safeguards: a tiny
        R floor and a multi-start mounting fit (see :func:`fit_mounting`)."""
        return cls(
            model="authors_5dof",
            initial="zero",
            sensor_calibration="fit",
            gravity="authors",
            double_count=True,
            lever_arm="sensor_x",
            lever_arm_fraction=(0.66, 0.66, 0.66),
            lever_arm_offset_m=(-0.05, -0.05, -0.05),
            acc_cov_in_g=False,
            r_from_upper_arm=True,
            r_floor=(1e-9, 1e-9, 1e-9),
            r_scale=(0.1, 1e-5, 0.05),
            model_error=None,
            position_output="unscented",
            angles_output="lagged",
            nis_probability=None,
        )


def authors_code_departures() -> dict[str, tuple[object, object]]:
    """Where :meth:`Params.authors_code` departs from :meth:`Params.paper`: parameter name →
    (authors' value, paper value), in the field order of :class:`Params`.

    Computed from the two presets, so a change of either preset shows here (and in the
    ablation of :func:`imututorial.pipelines.reproduce.authors_code_ablation`)."""
    a, p = Params.authors_code(), Params.paper()
    return {
        f.name: (getattr(a, f.name), getattr(p, f.name))
        for f in dataclasses.fields(Params)
        if getattr(a, f.name) != getattr(p, f.name)
    }


def authors_code_ablation_params() -> dict[str, Params]:
    """The authors' preset with each of its departures from the paper preset switched off
    alone: parameter name → ``Params.authors_code()`` with that one parameter set to the paper
    preset's value (:func:`authors_code_departures`)."""
    base = Params.authors_code()
    return {
        name: dataclasses.replace(base, **{name: paper})
        for name, (_, paper) in authors_code_departures().items()
    }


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


# ---------------------------------------------------------------------------- calibration
def _R_base_segment(side: str) -> np.ndarray:
    """Twin/book segment frame in the N-pose (x forward, y left, z up) → DH base frame."""
    del side  # the same for both arms: base x = subject's right, y = forward
    return np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def fit_mounting(
    model: ArmModel,
    segment: str,
    poses: list[tuple[np.ndarray, np.ndarray]],
    *,
    gravity_sign: float = 1.0,
    double_count: bool = False,
    starts: list[tuple[float, float, float]] | None = None,
) -> tuple[np.ndarray, float]:
    """The authors' sensor-orientation fit for one unit: z-y-x Euler angles of ``R_ks``.

    Parameters
    ----------
    poses
        ``[(q_pose (n_joints,), f (m, 3) or (3,) accelerometer samples/mean in m/s²), …]``.
    gravity_sign
        The model's gravity direction ``ĝ₀ = (0, 0, gravity_sign)`` in the base frame (the
        authors: −1).
    starts
        Initial Euler angles tried first (the authors': one start, from which BFGS can stop in a
        saddle of this cost with a residual of √2 g on a mounting unlike theirs, e.g. the
        twin's); a grid of 24 more starts follows and a later one is kept only if it is
        clearly better.

    Minimises ``Σ_poses Σ_samples ‖f/g − R_0s(q_pose)ᵀ ĝ₀‖²`` (the square of the authors'
    cost, same minimiser) with :func:`scipy.optimize.minimize` (BFGS). Returns the mounting
    rotation (3, 3) and the RMS residual (g).
    """
    from scipy.optimize import minimize

    link = model.links[segment][0]
    frames = []
    data = []
    for q_pose, f in poses:
        R, _, _ = model.chain.forward(np.asarray(q_pose, dtype=float))
        Rk = R[link]
        if double_count:
            Rk = Rk @ _rot_z(np.asarray(q_pose[link - 1]))
        fs = np.atleast_2d(np.asarray(f, dtype=float)) / GRAVITY
        frames.append(Rk)
        data.append(fs)
    g0 = np.array([0.0, 0.0, gravity_sign])
    n_total = sum(d.shape[0] for d in data)

    def cost(e):
        Rm = euler_zyx(e[0], e[1], e[2])
        c = 0.0
        for Rk, fs in zip(frames, data, strict=True):
            pred = (Rk @ Rm).T @ g0
            c += float(((fs - pred) ** 2).sum())
        return c

    grid = [
        (a, 0.0, c)
        for a in (0.0, _HALF_PI, np.pi, -_HALF_PI)
        for c in (0.0, _HALF_PI, np.pi, -_HALF_PI)
    ]
    grid += [(a, b, 0.0) for a in (0.0, _HALF_PI, np.pi, -_HALF_PI) for b in (_HALF_PI, -_HALF_PI)]
    starts = list(starts or []) + grid
    best = None
    for s in starts:
        res = minimize(cost, np.asarray(s, dtype=float), method="BFGS", options={"gtol": 1e-10})
        # a later start must be clearly better: the first (e.g. the authors') wins ties
        if best is None or res.fun < best.fun - 1e-9 * max(1.0, n_total):
            best = res
    n = sum(d.shape[0] for d in data)
    return euler_zyx(*best.x), float(np.sqrt(best.fun / n))


def _unit(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


#: The authors' initial mounting angles (z, y, x) of hnjoint_SensOr_5L.
_AUTHORS_STARTS = {"upper_arm": [(0.0, 0.0, _HALF_PI)], "forearm": [(_HALF_PI, 0.0, _HALF_PI)]}


def _sensor_models(model: ArmModel, segments: tuple[str, ...], arm: ArmInput, p: Params):
    cal = arm.calibration
    gsign = 1.0 if p.gravity == "physical" else -1.0
    Rbs = _R_base_segment(arm.side)
    R_all, o_n, _ = model.chain.forward(model.q_npose)
    lengths = {
        "shoulder": float(np.linalg.norm(o_n[model.links.get("shoulder", (0, 0, 0))[2]])),
        "upper_arm": cal.upper_arm_length_mm / MM_PER_M,
        "forearm": cal.forearm_length_mm / MM_PER_M,
    }
    out = []
    for seg in segments:
        link, prox, dist = model.links[seg]
        if seg not in cal.g_npose or seg not in cal.m_npose:
            raise ConfigurationError(f"method 5 needs the N-pose vectors of {seg!r}")
        if seg not in cal.R_segment_sensor:
            raise ConfigurationError(
                f"method 5 needs calibration.R_segment_sensor[{seg!r}] (calibrate_arm with "
                "tpose=True and this segment)"
            )
        R_seg_sensor = np.asarray(cal.R_segment_sensor[seg])
        R_base_sensor_N = Rbs @ R_seg_sensor
        Rk_N = R_all[link]
        dc = p.double_count
        if dc:
            Rk_N = Rk_N @ _rot_z(np.asarray(model.q_npose[link - 1]))
        if p.sensor_calibration == "segment":
            R_mount = Rk_N.T @ R_base_sensor_N
        else:
            g_n = np.asarray(cal.g_npose[seg], dtype=float)
            # T-pose gravity rebuilt at the assumed 90° abduction (segment frame: +y for the
            # left arm, −y for the right), with the N-pose norm
            s = 1.0 if arm.side == "L" else -1.0
            g_t = np.linalg.norm(g_n) * (R_seg_sensor.T @ np.array([0.0, s, 0.0]))
            starts = _AUTHORS_STARTS.get(seg) if p.model == "authors_5dof" else None
            R_mount, _ = fit_mounting(
                model,
                seg,
                [(model.q_npose, g_n), (model.q_tpose, g_t)],
                gravity_sign=gsign,
                double_count=dc,
                starts=starts,
            )
        R0s_N = Rk_N @ R_mount
        m0 = R0s_N @ np.asarray(cal.m_npose[seg], dtype=float)
        i = _SEGMENT_ORDER.index(seg)
        f, off = p.lever_arm_fraction[i], p.lever_arm_offset_m[i]
        if p.lever_arm == "sensor_x":
            lever = np.array([f * lengths[seg], 0.0, off])
        else:
            lever = np.array([f, 0.0, off])
        out.append(SensorModel(seg, link, prox, dist, R_mount, dc, p.lever_arm, lever, m0))
    return tuple(out)


def _floored_covariances(
    cov: Mapping[str, np.ndarray], dt: float, field_norm: float | None, p: Params
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """A unit's rest covariances (gyro (rad/s)², acc (m/s²)², mag or ``None``) through the
    noise floor of :class:`Params` (``*_noise_floor`` the test at period ``dt``, the field's
    relative to ``field_norm``, an eigenvalue below it replaced by ``*_noise_typical``:
    :func:`~imututorial.methods.nominal.floor_covariance`), before ``r_scale``."""

    def density(test, typical):
        if test is None:
            return None, None
        sub = None if typical is None else nominal.white_noise_variance(typical, dt)
        return nominal.white_noise_variance(test, dt), sub

    gyro = nominal.floor_covariance(
        np.asarray(cov["gyro"], float), *density(p.gyro_noise_floor, p.gyro_noise_typical)
    )
    acc = nominal.floor_covariance(
        np.asarray(cov["acc"], float), *density(p.acc_noise_floor, p.acc_noise_typical)
    )
    if "mag" not in cov:
        return gyro, acc, None
    mag_test = mag_sub = None
    if p.mag_noise_floor is not None and field_norm:
        mag_test = (p.mag_noise_floor * field_norm) ** 2
        if p.mag_noise_typical is not None:
            mag_sub = (p.mag_noise_typical * field_norm) ** 2
    return gyro, acc, nominal.floor_covariance(np.asarray(cov["mag"], float), mag_test, mag_sub)


def _noise(segments: tuple[str, ...], arm: ArmInput, p: Params) -> np.ndarray:
    cal = arm.calibration
    blocks = []
    for seg in segments:
        src = "upper_arm" if p.r_from_upper_arm else seg
        if src not in cal.cov_npose:
            raise ConfigurationError(f"method 5 needs the N-pose covariances of {src!r}")
        src_norm = float(np.linalg.norm(cal.m_npose[src])) if src in cal.m_npose else None
        gyro, acc, mag = _floored_covariances(cal.cov_npose[src], arm.dt, src_norm, p)
        acc = acc / (GRAVITY**2 if p.acc_cov_in_g else 1.0)
        extra = np.zeros(3)
        if p.model_error is not None:
            m_norm = float(np.linalg.norm(cal.m_npose[seg])) if seg in cal.m_npose else 0.0
            sg, sa, sm = p.model_error
            extra = np.array([sg**2, (sa / GRAVITY) ** 2, (sm * m_norm) ** 2])
        for k, m, e in zip(
            p.r_scale,
            (gyro, acc, mag),
            extra,
            strict=True,
        ):
            blocks.append(k * m + e * np.eye(3))
    R = np.zeros((9 * len(segments),) * 2)
    floors = np.tile(np.repeat(np.asarray(p.r_floor, dtype=float), 3), len(segments))
    for i, b in enumerate(blocks):
        R[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = b
    R = 0.5 * (R + R.T) + np.diag(floors)
    return R


_CHI2: dict[tuple[int, float], float] = {}


def _chi2(dof: int, prob: float) -> float:
    """The χ² quantile ``prob`` of ``dof`` degrees of freedom (cached)."""
    key = (dof, prob)
    if key not in _CHI2:
        from scipy.stats import chi2

        _CHI2[key] = float(chi2.ppf(prob, dof))
    return _CHI2[key]


def _process(n_joints: int, dt: float, qp) -> tuple[np.ndarray, np.ndarray]:
    F1 = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    F = np.kron(np.eye(n_joints), F1)
    Q = np.diag(np.tile(np.asarray(qp, dtype=float), n_joints))
    return F, Q


# ---------------------------------------------------------------------------- the UKF
class _SigmaPoints(MerweScaledSigmaPoints):
    """filterpy's Merwe scaled sigma points (same weights and factor ``sqrt((λ+n)P)``), with the
    ``2n+1`` points formed in one vectorised step (the angle-wrapping ``subtract`` applied to
    all rows at once instead of filterpy's loop)."""

    def sigma_points(self, x, P):
        n = self.n
        lam = self.alpha**2 * (n + self.kappa) - n
        U = self.sqrt((lam + n) * np.asarray(P))
        x = np.asarray(x, dtype=float)
        return np.concatenate(
            [x[None, :], self.subtract(x[None, :], -U), self.subtract(x[None, :], U)], axis=0
        )


class _RobustSqrt:
    """Upper Cholesky factor (filterpy's convention; ``numpy.linalg.cholesky`` transposed, the
    factor of filterpy's default ``scipy.linalg.cholesky``) with symmetrisation and, when
    it fails, diagonal jitter ``ε·max(diag)·I`` with ε = 1e-12 … 1e-4 (each attempt counted in
    ``events``); beyond that :class:`numpy.linalg.LinAlgError`."""

    def __init__(self):
        self.events = 0

    def regularise(self, A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(A', U)``: ``A`` symmetrised (plus jitter if needed) and its upper factor."""
        A = 0.5 * (A + A.T)
        if not np.isfinite(A).all():
            raise np.linalg.LinAlgError("non-finite covariance")
        try:  # numpy's factor (less call overhead than scipy's), transposed to filterpy's upper
            return A, np.linalg.cholesky(A).T
        except np.linalg.LinAlgError:
            pass
        scale = max(float(np.abs(np.diag(A)).max()), 1e-300)
        for k in range(-12, -3):
            self.events += 1
            Aj = A + (10.0**k * scale) * np.eye(A.shape[0])
            try:
                return Aj, np.linalg.cholesky(Aj).T
            except np.linalg.LinAlgError:
                continue
        raise np.linalg.LinAlgError("covariance is not positive definite even with jitter")

    def __call__(self, A: np.ndarray) -> np.ndarray:
        return self.regularise(A)[1]


class BatchedUKF(UnscentedKalmanFilter):
    """filterpy's UKF with a linear prediction and a batched measurement function.

    ``hx_batch(sigmas (m, dim_x)) -> (m, dim_z)`` replaces filterpy's per-sigma-point loop;
    ``predict`` is the Kalman prediction with the transition matrix ``F`` (angles
    wrapped), or with ``unscented=True`` filterpy's own sigma-point prediction (Eq. 17 on all
    sigma points at once, state mean by ``x_mean_fn``); the unscented transform, cross
    covariance, gain and update are filterpy's equations (vectorised: ``UT``,
    ``cross_variance``).
    """

    def __init__(self, dim_x, dim_z, dt, hx_batch, F, points, angle_idx, unscented=False, **kw):
        super().__init__(dim_x, dim_z, dt, hx=None, fx=None, points=points, **kw)
        self.hx_batch = hx_batch
        self.F = F
        self.angle_idx = angle_idx
        self.unscented_prediction = unscented

    def predict(self, dt=None, UT=None, fx=None, **fx_args):
        if self.unscented_prediction:  # filterpy's predict: sigma points → F → x_mean_fn
            super().predict(dt, UT=_ut_state)
            self.P = 0.5 * (self.P + self.P.T)
            return
        x = self.F @ self.x
        x[self.angle_idx] = _wrap(x[self.angle_idx])
        self.x = x
        P = self.F @ self.P @ self.F.T + self.Q
        self.P = 0.5 * (P + P.T)
        self.sigmas_f = self.points_fn.sigma_points(self.x, self.P)
        self.x_prior = self.x.copy()
        self.P_prior = self.P.copy()

    def compute_process_sigmas(self, dt, fx=None, **fx_args):
        """The linear Eq. 17 on all sigma points at once (angles wrapped)."""
        sig = self.points_fn.sigma_points(self.x, self.P) @ self.F.T
        sig[:, self.angle_idx] = _wrap(sig[:, self.angle_idx])
        self.sigmas_f = sig

    def update(self, z, R=None, UT=None, hx=None, **hx_args):
        if R is None:
            R = self.R
        self.sigmas_h = self.hx_batch(self.sigmas_f)
        zp, S = _ut_plain(self.sigmas_h, self.Wm, self.Wc, R)
        self.S = 0.5 * (S + S.T)
        self.SI = self.inv(self.S)
        Pxz = self.cross_variance(self.x, zp, self.sigmas_f, self.sigmas_h)
        self.K = Pxz @ self.SI
        self.y = self.residual_z(z, zp)
        self.x = self.state_add(self.x, self.K @ self.y)
        P = self.P - self.K @ self.S @ self.K.T
        self.P = 0.5 * (P + P.T)
        self.z = np.array(z, copy=True)
        self.x_post = self.x.copy()
        self.P_post = self.P.copy()
        self._log_likelihood = self._likelihood = self._mahalanobis = None

    def cross_variance(self, x, z, sigmas_f, sigmas_h):
        dx = self.residual_x(sigmas_f, x[None, :])
        dz = sigmas_h - z[None, :]
        return (dx * self.Wc[:, None]).T @ dz


def _ut_state(sigmas, Wm, Wc, noise_cov=None, mean_fn=None, residual_fn=None):
    """filterpy's ``unscented_transform`` for the state, vectorised (``mean_fn`` = the
    circular mean, ``residual_fn`` = the wrapped difference, applied to all rows at once)."""
    x = mean_fn(sigmas, Wm)
    y = residual_fn(sigmas, x[None, :])
    return x, (y * Wc[:, None]).T @ y + noise_cov


def _ut_plain(sigmas, Wm, Wc, noise):
    x = Wm @ sigmas
    y = sigmas - x[None, :]
    return x, (y * Wc[:, None]).T @ y + noise


def _angle_functions(angle_idx: np.ndarray):
    def residual_x(a, b):
        d = np.subtract(a, b)
        d[..., angle_idx] = _wrap(d[..., angle_idx])
        return d

    def state_add(a, b):
        s = np.add(a, b)
        s[..., angle_idx] = _wrap(s[..., angle_idx])
        return s

    def x_mean(sigmas, Wm):
        x = Wm @ sigmas
        a = sigmas[:, angle_idx]
        x[angle_idx] = np.arctan2(Wm @ np.sin(a), Wm @ np.cos(a))
        return x

    return residual_x, state_add, x_mean


# ---------------------------------------------------------------------------- state, track
@dataclass(frozen=True, eq=False)
class State:
    """Filter state after the last sample (pass it to :func:`track` to continue a run).

    ``x`` (3n,) and ``P`` (3n, 3n) posterior; ``model`` the DH model that ran (a continued run
    must use the same one); ``n_samples`` processed so far; ``diverged`` whether the run was
    flagged diverged so far (and ``nis_window`` the recent NIS values of the divergence window).
    """

    x: np.ndarray
    P: np.ndarray
    model: str
    n_samples: int = 0
    diverged: bool = False
    nis_window: np.ndarray = field(default_factory=lambda: np.zeros(0))


def _segments_for(model: ArmModel) -> tuple[str, ...]:
    return tuple(s for s in _SEGMENT_ORDER if s in model.links)


def _resolve_model(arm: ArmInput, p: Params) -> str:
    if p.model != "paper_7dof":
        return p.model
    if "shoulder" in arm.segments and "shoulder" in arm.calibration.g_npose:
        return "paper_7dof"
    if p.clavicle_fallback:
        return "paper_5dof"
    raise ConfigurationError(
        "method 5 'paper_7dof' needs the clavicle unit: calibrate_arm/arm_input with "
        "segments including 'shoulder' (or Params(clavicle_fallback=True))"
    )


def _unscented_positions(model, xs, Ps, points, sqrt_fn, shoulder_frame_sub):
    """Unscented mean and covariance of elbow and wrist (relative to the shoulder centre) over
    posterior sigma points, for a batch of steps (k, dim_x), (k, dim_x, dim_x)."""
    n = xs.shape[1]
    lam = points.alpha**2 * (n + points.kappa) - n
    A = (lam + n) * Ps
    A = 0.5 * (A + np.swapaxes(A, -1, -2))
    try:
        L = np.linalg.cholesky(A)
    except np.linalg.LinAlgError:
        L = np.stack([sqrt_fn(a).T for a in A])
    cols = np.swapaxes(L, -1, -2)  # rows = columns of L = rows of filterpy's upper factor
    sig = np.concatenate([xs[:, None, :], xs[:, None, :] + cols, xs[:, None, :] - cols], axis=1)
    sh, el, wr = model.positions(sig[..., 0::3])
    el = el - sh
    wr = wr - sh
    Wm, Wc = points.Wm, points.Wc
    el_m = np.einsum("s,ksj->kj", Wm, el)
    wr_m = np.einsum("s,ksj->kj", Wm, wr)
    d = wr - wr_m[:, None, :]
    cov = np.einsum("s,ksi,ksj->kij", Wc, d, d)
    return el_m, wr_m, cov


@dataclass(frozen=True, eq=False)
class _Setup:
    """What both engines of :func:`track` run on (built once by ``_setup``)."""

    p: Params
    dt: float
    model_name: str
    model: ArmModel
    sensors: tuple[SensorModel, ...]
    R: np.ndarray
    F: np.ndarray
    Q: np.ndarray
    Z: np.ndarray
    angle_idx: np.ndarray
    gsign: float
    x0: np.ndarray
    P0: np.ndarray
    diverged: bool
    nis_window: np.ndarray
    n_done: int
    points: MerweScaledSigmaPoints
    sqrt_fn: _RobustSqrt
    residual_x: object
    state_add: object
    x_mean: object


@dataclass(frozen=True, eq=False)
class _Loop:
    """What an engine's per-sample loop returns (per sample, and the final ``x``, ``P``)."""

    xs: np.ndarray
    x_prior: np.ndarray
    x_lag: np.ndarray
    P_diag: np.ndarray
    nis: np.ndarray
    jitter: np.ndarray
    rejected: np.ndarray
    x: np.ndarray
    P: np.ndarray
    elbow_unscented: np.ndarray | None = None
    wrist_unscented: np.ndarray | None = None
    wrist_cov: np.ndarray | None = None


#: samples per batch of the unscented position output (:func:`_unscented_positions`)
_UNSCENTED_CHUNK = 256


def _setup(arm: ArmInput, p: Params, state: State | None) -> _Setup:
    """The model, the units, R, F, Q, the measurements and the initial state of :func:`track`
    (the input checks of both engines)."""
    if state is not None and not isinstance(state, State):
        raise ConfigurationError(f"state must be a m5_dh_ukf.State, got {type(state)}")
    cal = arm.calibration
    model_name = _resolve_model(arm, p)
    if state is not None and state.model != model_name:
        raise ConfigurationError(
            f"state is from model {state.model!r}, this run uses {model_name!r}"
        )
    model = arm_model(
        model_name,
        cal.upper_arm_length_mm / MM_PER_M,
        cal.forearm_length_mm / MM_PER_M,
        arm.side,
        p.clavicle_offset_m,
    )
    if p.npose_pronation is not None:
        qn = model.q_npose.copy()
        qn[-1] = float(p.npose_pronation)
        model = dataclasses.replace(model, q_npose=qn)
    segments = _segments_for(model)
    for seg in segments:
        if seg not in arm.segments:
            raise ConfigurationError(f"method 5 ({model_name}) needs the {seg!r} signals")
    sensors = _sensor_models(model, segments, arm, p)
    R = _noise(segments, arm, p)
    nj = model.n_joints
    dim_x = 3 * nj
    F, Q = _process(nj, arm.dt, p.q_process)
    angle_idx = np.arange(0, dim_x, 3)
    gsign = 1.0 if p.gravity == "physical" else -1.0

    # measurements (n, dim_z): [gyro, acc/g, mag] per unit, root first
    cols = []
    for seg in segments:
        s = arm.segments[seg]
        gyro = s.gyro
        if p.use_gyro_bias:
            if seg not in cal.gyro_bias:
                raise ConfigurationError(f"use_gyro_bias: no gyro bias for {seg!r}")
            gyro = gyro - np.asarray(cal.gyro_bias[seg])
        cols += [gyro, s.acc / GRAVITY, s.mag]
    Z = np.concatenate(cols, axis=1)

    sqrt_fn = _RobustSqrt()
    residual_x, state_add, x_mean = _angle_functions(angle_idx)
    points = _SigmaPoints(
        dim_x, alpha=p.alpha, beta=p.beta, kappa=p.kappa, sqrt_method=sqrt_fn, subtract=residual_x
    )
    if state is None:
        x0 = np.zeros(dim_x)
        if p.initial == "npose":
            x0[angle_idx] = model.q_npose
        P0 = p.p0 * np.eye(dim_x)
        diverged, nis_window, n_done = False, np.zeros(0), 0
    else:
        x0 = np.array(state.x, dtype=float)
        P0 = np.array(state.P, dtype=float)
        diverged = bool(state.diverged)
        nis_window = np.array(state.nis_window, dtype=float)[-p.divergence_window :]
        n_done = state.n_samples
    return _Setup(
        p, arm.dt, model_name, model, sensors, R, F, Q, Z, angle_idx, gsign, x0, P0, diverged,
        nis_window, n_done, points, sqrt_fn, residual_x, state_add, x_mean,
    )  # fmt: skip


class _UnscentedOutput:
    """The unscented elbow/wrist output (``position_output="unscented"``), computed from the
    posteriors in batches of :data:`_UNSCENTED_CHUNK` samples (both engines)."""

    def __init__(self, run: _Setup, n: int):
        self.run = run
        self.el = np.empty((n, 3))
        self.wr = np.empty((n, 3))
        self.cov = np.empty((n, 3, 3))

    def add(self, start: int, xs: np.ndarray, Ps: np.ndarray) -> None:
        """The posteriors ``xs`` (k, dim_x), ``Ps`` (k, dim_x, dim_x) of samples ``start…``."""
        if len(xs):
            e, w, c = _unscented_positions(
                self.run.model, xs, Ps, self.run.points, self.run.sqrt_fn, None
            )
            end = start + len(xs)
            self.el[start:end], self.wr[start:end], self.cov[start:end] = e, w, c


def _loop_filterpy(run: _Setup) -> _Loop:
    """The reference loop: :class:`BatchedUKF` sample by sample."""
    p, model, sensors, Z = run.p, run.model, run.sensors, run.Z
    n, dim_z = Z.shape
    dim_x = run.x0.shape[0]
    sqrt_fn, angle_idx = run.sqrt_fn, run.angle_idx

    def hx_batch(sig):
        return measurement(model, sensors, sig, run.gsign)

    ukf = BatchedUKF(
        dim_x,
        dim_z,
        run.dt,
        hx_batch,
        run.F,
        run.points,
        angle_idx,
        unscented=p.prediction == "unscented",
        x_mean_fn=run.x_mean,
        residual_x=run.residual_x,
        state_add=run.state_add,
    )
    ukf.Q = run.Q
    ukf.R = run.R
    ukf.x = run.x0.copy()
    ukf.P = run.P0.copy()

    xs = np.empty((n, dim_x))
    x_prior = np.empty((n, dim_x))
    x_lag = np.empty((n, dim_x))
    P_diag = np.empty((n, dim_x))
    nis = np.full(n, np.nan)
    jitter = np.zeros(n, dtype=np.int64)
    rejected = np.zeros(n, dtype=bool)
    unscented = _UnscentedOutput(run, n) if p.position_output == "unscented" else None
    buf_x, buf_P, buf_start = [], [], 0
    for j in range(n):
        ev0 = sqrt_fn.events
        x_keep, P_keep = ukf.x.copy(), ukf.P.copy()
        x_lag[j] = x_keep
        xp, Pp = x_keep, P_keep
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            try:
                ukf.predict()
                xp, Pp = ukf.x.copy(), ukf.P.copy()
                ukf.update(Z[j])
                ok = bool(np.isfinite(ukf.x).all() and np.isfinite(ukf.y).all())
                if ok:  # P must stay symmetric positive definite (jitter if needed)
                    ukf.P = sqrt_fn.regularise(ukf.P)[0]
                    nis[j] = float(ukf.y @ ukf.SI @ ukf.y)
                    ok = bool(np.isfinite(nis[j]))
            except (np.linalg.LinAlgError, ValueError):
                ok = False
        x_prior[j] = xp
        if not ok:  # undo the update: keep the prior (or the last posterior)
            rejected[j] = True
            nis[j] = np.nan
            ukf.x, ukf.P = xp, Pp
        jitter[j] = sqrt_fn.events - ev0
        xs[j] = ukf.x
        P_diag[j] = np.diag(ukf.P)
        if unscented is not None:
            buf_x.append(ukf.x.copy())
            buf_P.append(ukf.P.copy())
            if len(buf_x) >= _UNSCENTED_CHUNK or j == n - 1:
                unscented.add(buf_start, np.asarray(buf_x), np.asarray(buf_P))
                buf_x, buf_P, buf_start = [], [], j + 1
    return _Loop(
        xs, x_prior, x_lag, P_diag, nis, jitter, rejected, ukf.x.copy(), ukf.P.copy(),
        *((unscented.el, unscented.wr, unscented.cov) if unscented is not None else ()),
    )  # fmt: skip


def _divergence(
    nis: np.ndarray,
    P_diag: np.ndarray,
    rejected: np.ndarray,
    angle_idx: np.ndarray,
    p: Params,
    dim_z: int,
    diverged: bool,
    nis_window: np.ndarray,
) -> tuple[np.ndarray, bool, np.ndarray]:
    """The divergence bookkeeping of :func:`track` and :func:`track_chain`, from a run's
    per-sample values.

    ``diverged`` (sticky) from the first sample whose update was undone (``rejected``), whose
    joint-angle variance exceeds ``divergence_angle_std²``, or where the NIS summed over the
    last ``divergence_window`` finite values (the window continued from ``nis_window``; summed
    oldest first) exceeds ``nis_factor`` × the χ² quantile ``nis_probability`` of
    ``divergence_window · dim_z`` degrees of freedom (``nis_probability=None``: no NIS test
    and the window is kept as it is). Returns ``(diverged (n,), diverged after the run, the
    NIS window after the run)``.
    """
    n = nis.shape[0]
    win = p.divergence_window
    flag = np.asarray(rejected, dtype=bool).copy()
    flag |= (P_diag[:, angle_idx] > p.divergence_angle_std**2).any(axis=1)
    window = np.asarray(nis_window, dtype=float)
    if p.nis_probability is not None:
        bound = p.nis_factor * _chi2(win * dim_z, p.nis_probability)
        good = np.flatnonzero(np.isfinite(nis))
        seq = np.concatenate([window, nis[good]])
        L0 = window.size
        if L0 <= win and seq.size >= win:  # a longer window never has `win` values
            n_sums = seq.size - win + 1
            sums = np.zeros(n_sums)
            for i in range(win):  # sequential, oldest first (the order of `sum(list)`)
                sums = sums + seq[i : i + n_sums]
            # after the k-th new value the window is seq[L0 + k − win : L0 + k]
            start = L0 + np.arange(1, good.size + 1) - win
            full = start >= 0
            flag[good[full]] |= sums[start[full]] > bound
        window = seq[-max(L0, win) :]
    div = np.logical_or.accumulate(flag) | bool(diverged)
    return div, bool(div[-1]) if n else bool(diverged), window


def _assemble(arm: ArmInput, run: _Setup, out: _Loop) -> Trajectory:
    """The Trajectory of :func:`track` from an engine's loop output (both engines)."""
    p, model, angle_idx = run.p, run.model, run.angle_idx
    cal = arm.calibration
    div, diverged, window = _divergence(
        out.nis, out.P_diag, out.rejected, angle_idx, p, run.Z.shape[1], run.diverged,
        run.nis_window,
    )  # fmt: skip
    xs = out.xs
    q_post = xs[:, angle_idx]
    R_all, o_all, _ = model.chain.forward(q_post)
    sh = o_all[:, model.shoulder_frame]
    el_mean = (o_all[:, model.elbow_frame] - sh) * MM_PER_M
    wr_mean = (o_all[:, model.wrist_frame] - sh) * MM_PER_M
    la, lf = cal.upper_arm_length_mm, cal.forearm_length_mm
    diag = {
        "P_diag": out.P_diag,
        "nis": out.nis,
        "jitter": out.jitter,
        "rejected": out.rejected,
        "diverged": div,
        "shoulder_mm": sh * MM_PER_M,
        "joint_angles_posterior": q_post,
        "joint_angles_prior": out.x_prior[:, angle_idx],
        "joint_angles_lagged": out.x_lag[:, angle_idx],
        "joint_rates": xs[:, 1::3],
    }
    if p.position_output == "unscented":
        el_raw = out.elbow_unscented * MM_PER_M
        wr_raw = out.wrist_unscented * MM_PER_M
        elbow = la * el_raw / np.linalg.norm(el_raw, axis=1, keepdims=True)
        fore = wr_raw - el_raw
        wrist = elbow + lf * fore / np.linalg.norm(fore, axis=1, keepdims=True)
        diag["wrist_unscented_mm"] = wr_raw
        diag["elbow_unscented_mm"] = el_raw
        diag["wrist_cov_mm2"] = out.wrist_cov * MM_PER_M**2
    else:
        elbow, wrist = el_mean, wr_mean
    # the wrist relative to the chain root (the Vicon comparison, reproduce.vicon_wrist):
    # the reported wrist plus the shoulder centre the girdle DoFs moved (constant in 5 DoF)
    diag["wrist_root_mm"] = wrist + diag["shoulder_mm"]
    Rs = _sensor_frames(R_all, run.sensors, q_post)
    q_units = {s.segment: quat.from_matrix(Rk) for s, Rk in zip(run.sensors, Rs, strict=True)}
    angles = diag["joint_angles_lagged"] if p.angles_output == "lagged" else q_post
    final = State(out.x, out.P, run.model_name, run.n_done + xs.shape[0], diverged, window)
    return Trajectory(
        method="m5",
        q_upper_arm=q_units["upper_arm"],
        q_forearm=q_units["forearm"],
        elbow_mm=elbow,
        wrist_mm=wrist,
        joint_angles=angles,
        diagnostics=MappingProxyType(diag),
        final_state=final,
    )


def track(
    arm: ArmInput,
    params: Params | None = None,
    state: State | None = None,
    *,
    engine: str = ENGINES[0],
) -> Trajectory:
    """Method 5 on one arm and one run.

    Builds the DH model with the calibration's segment lengths, the units' mountings and
    Earth-field vectors (:class:`Params` ``sensor_calibration``), R from the N-pose
    covariances, and runs the UKF sample by sample (predict with Eq. 17, update with Eq. 22).

    Unscented output (authors): the weighted mean of the elbow and wrist over the posterior
    sigma points is slightly inside the arm's reach (a mean of points on a sphere); it is put
    back on the lengths (``|elbow| = la``, ``|wrist − elbow| = lf``, the Trajectory contract)
    by moving each point radially; the raw mean is ``diagnostics["wrist_unscented_mm"]``
    (the difference is of the order of ``l·σ_q²``, micrometres for a converged filter).

    Robustness: P is symmetrised after every step; a failing Cholesky factorisation gets
    diagonal jitter (counted in ``diagnostics["jitter"]``); an update that produces
    non-finite values is undone (``rejected``), and the run is flagged ``diverged`` from then
    on, as it is when a joint-angle standard deviation exceeds ``divergence_angle_std`` or
    the NIS summed over ``divergence_window`` samples exceeds its χ² bound (``nis_factor`` ×
    the ``nis_probability`` quantile of ``divergence_window · dim_z`` degrees of freedom).

    ``engine``: ``"fast"`` (default, compiled loop) or ``"filterpy"`` (:class:`BatchedUKF`);
    the same trajectory to rounding (module doc).
    """
    check_engine(_ENGINE_OWNER, engine, ENGINES)
    run = _setup(arm, Params() if params is None else params, state)
    if engine == "fast":
        from imututorial.methods._fast import m5 as fast

        out = fast.loop(run)
    else:
        out = _loop_filterpy(run)
    return _assemble(arm, run, out)


# ---------------------------------------------------------------------------- any chain
def track_chain(
    chain,
    units: Mapping[str, ChainUnit],
    dt: float,
    params: Params | None = None,
    *,
    m_world: np.ndarray | None = None,
    root_position: bool = False,
    rest_samples: int = 50,
    state: State | None = None,
) -> ChainTrajectory:
    """Method 5 on any chain description (:mod:`imututorial.io.chain`): the same UKF (Eq. 17
    per DoF, Eq. 22 per unit) on the kinematics of
    :func:`imututorial.methods.joint_chain.chain_model`, a free root's orientation (and,
    with ``root_position``, position) estimated with the joints.

    Parameters
    ----------
    chain
        The :class:`~imututorial.io.chain.Chain`; a root is ``free`` (estimated) or ``fixed``.
    units
        Segment → :class:`ChainUnit` (a free root needs one).
    dt
        Sample period, s.
    params
        :class:`Params`: ``q_process`` (revolute DoFs), ``q_process_position`` (prismatic),
        ``p0``, the sigma points, ``r_scale``, ``model_error``, ``acc_cov_in_g``, ``r_floor``
        and the divergence test are used; the arm-specific fields (model, mounting, lever
        arms, outputs) are not.
    m_world
        The Earth field in the world frame (the units' calibrated magnitude, e.g.
        ``|m_rest| · m_ref`` of :func:`imututorial.pipelines.tracking.calibrate_chain`), or segment
        → that unit's field (as method 5's per-unit fit: e.g. ``R_segment_sensor · m_npose`` when
        the rest is the zero configuration of a fixed root); ``None``: no magnetometer (6D; the
        heading of a free root then follows the gyros only).
    rest_samples
        The first rows, taken as a rest in the zero configuration (every joint angle zero):
        a free root's initial orientation is the TRIAD of its unit's mean accelerometer (and
        magnetometer) there; without a magnetometer the initial heading is zero.
    state
        A previous run's :attr:`ChainTrajectory.final_state` to continue from.

    Raises
    ------
    ConfigurationError
        A unit on an unknown segment, a free root without a unit, shapes that do not match.
    """
    p = Params() if params is None else params
    pb = chain_problem(
        chain, units, m_world=m_world, root_position=root_position, rest_samples=rest_samples
    )
    model = pb.model
    k = pb.per_unit // 3
    nd = model.n_dofs
    n = pb.Z.shape[0]
    dim_x, dim_z = 3 * nd, pb.Z.shape[1]
    Z = pb.Z

    # R: each unit's rest covariances (acc in g²) plus the model errors and the floor
    blocks = []
    for iu, c in enumerate(pb.cov):
        norm = float(np.linalg.norm(pb.m0[iu])) if pb.m0 is not None else None
        gyro, acc, mag = _floored_covariances(c, dt, norm, p)
        covs = [gyro, acc / (GRAVITY**2 if p.acc_cov_in_g else 1.0)]
        if pb.m0 is not None:
            covs.append(mag)
        extra = np.zeros(3)
        if p.model_error is not None:
            sg, sa, sm = p.model_error
            m_norm = float(np.linalg.norm(pb.m0[iu])) if pb.m0 is not None else 0.0
            extra = np.array([sg**2, (sa / GRAVITY) ** 2, (sm * m_norm) ** 2])
        for i, cv in enumerate(covs[:k]):
            blocks.append(p.r_scale[i] * cv + (extra[i] + p.r_floor[i]) * np.eye(3))
    R = np.zeros((dim_z, dim_z))
    for i, b in enumerate(blocks):
        R[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = 0.5 * (b + b.T)

    # process: Eq. 17 per DoF, revolute and prismatic noise
    F1 = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    F = np.kron(np.eye(nd), F1)
    qp = [p.q_process if rev else p.q_process_position for rev in model.chain.revolute]
    Q = np.diag(np.concatenate([np.asarray(v, dtype=float) for v in qp]))
    angle_idx = 3 * model.angle_dofs

    sqrt_fn = _RobustSqrt()
    residual_x, state_add, x_mean = _angle_functions(angle_idx)
    points = _SigmaPoints(
        dim_x, alpha=p.alpha, beta=p.beta, kappa=p.kappa, sqrt_method=sqrt_fn, subtract=residual_x
    )

    def hx_batch(sig):
        return unit_measurements(pb, sig)

    ukf = BatchedUKF(
        dim_x,
        dim_z,
        dt,
        hx_batch,
        F,
        points,
        angle_idx,
        x_mean_fn=x_mean,
        residual_x=residual_x,
        state_add=state_add,
    )
    ukf.Q, ukf.R = Q, R
    if state is None:
        x0 = np.zeros(dim_x)
        x0[0::3] = pb.x0_values
        ukf.x = x0
        ukf.P = p.p0 * np.eye(dim_x)
        diverged, nis_window, n_done = False, np.zeros(0), 0
    else:
        if state.model != "chain" or state.x.shape != (dim_x,):
            raise ConfigurationError("track_chain: state is not from this chain")
        ukf.x, ukf.P = np.array(state.x, dtype=float), np.array(state.P, dtype=float)
        diverged, nis_window, n_done = state.diverged, state.nis_window, state.n_samples

    xs = np.empty((n, dim_x))
    P_diag = np.empty((n, dim_x))
    nis = np.full(n, np.nan)
    rejected = np.zeros(n, dtype=bool)
    for j in range(n):
        xp, Pp = ukf.x.copy(), ukf.P.copy()
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            try:
                ukf.predict()
                xp, Pp = ukf.x.copy(), ukf.P.copy()
                ukf.update(Z[j])
                ok = bool(np.isfinite(ukf.x).all() and np.isfinite(ukf.y).all())
                if ok:
                    ukf.P = sqrt_fn.regularise(ukf.P)[0]
                    nis[j] = float(ukf.y @ ukf.SI @ ukf.y)
                    ok = bool(np.isfinite(nis[j]))
            except (np.linalg.LinAlgError, ValueError):
                ok = False
        if not ok:
            rejected[j] = True
            nis[j] = np.nan
            ukf.x, ukf.P = xp, Pp
        xs[j] = ukf.x
        P_diag[j] = np.diag(ukf.P)
    div, diverged, nis_window = _divergence(
        nis, P_diag, rejected, angle_idx, p, dim_z, diverged, nis_window
    )

    values = xs[:, 0::3]
    q_seg, q_sensor, joints = chain_outputs(pb, values)
    final = State(ukf.x.copy(), ukf.P.copy(), "chain", n_done + n, diverged, nis_window)
    return ChainTrajectory(
        method="m5",
        dofs=model.chain.names,
        values=values,
        rates=xs[:, 1::3],
        q_world_segment=q_seg,
        q_world_sensor=q_sensor,
        joints_m=joints,
        diagnostics=MappingProxyType(
            {"P_diag": P_diag, "nis": nis, "rejected": rejected, "diverged": div}
        ),
        final_state=final,
    )


def arm_chain_units(
    arm: ArmInput, params: Params | None = None, *, trunk: Literal["fixed", "free"] = "fixed"
) -> tuple[object, dict[str, ChainUnit], dict[str, np.ndarray]]:
    """The paper models' arm as :func:`track_chain` input: ``(chain, units, m_world)``.

    The chain is :func:`arm_chain` of the model :class:`Params` resolves to (7 DoF with the
    clavicle unit, else 5), with the calibration's lengths; each unit gets the calibration's
    ``R_segment_sensor``, its N-pose covariances, and the lever arm of ``lever_arm="link"``
    (``f · link + δ · z_s`` in the segment frame); the Earth field per unit is
    ``R_segment_sensor · m_npose`` (the N-pose is the zero configuration, the fixed trunk the
    world). ``track_chain(chain, units, arm.dt, params, m_world=m_world)`` then equals
    :func:`track` with the paper preset (``tests/test_chain_methods.py``).

    ``trunk="free"``: the trunk unit (``arm.segments["trunk"]``) becomes the free root
    (:func:`arm_chain`), its rotation from :func:`imututorial.calibration.unit_in_npose_frame`
    and its lever arm neglected (the unit taken at the sternoclavicular joint).

    Raises
    ------
    ConfigurationError
        The authors' model or options :func:`track_chain` does not have (``double_count``,
        ``lever_arm="sensor_x"``, ``sensor_calibration="fit"``, ``gravity="authors"``,
        ``use_gyro_bias``).
    """
    p = Params.paper() if params is None else params
    unsupported = {
        "model": p.model == "authors_5dof",
        "double_count": p.double_count,
        "lever_arm": p.lever_arm != "link",
        "sensor_calibration": p.sensor_calibration != "segment",
        "gravity": p.gravity != "physical",
        "use_gyro_bias": p.use_gyro_bias,
        "r_from_upper_arm": p.r_from_upper_arm,
    }
    bad = [k for k, v in unsupported.items() if v]
    if bad:
        raise ConfigurationError(f"arm_chain_units: track_chain has no {bad} (the authors' code)")
    cal = arm.calibration
    name = _resolve_model(arm, p)
    chain = arm_chain(
        name,
        cal.upper_arm_length_mm / MM_PER_M,
        cal.forearm_length_mm / MM_PER_M,
        arm.side,
        p.clavicle_offset_m,
        trunk=trunk,
    )
    units, m_world = {}, {}
    if trunk == "free":
        from imututorial.calibration import unit_in_npose_frame

        M = unit_in_npose_frame(cal, "trunk") if "trunk" in arm.segments else None
        if M is None or "trunk" not in cal.cov_npose:
            raise ConfigurationError(
                "arm_chain_units(trunk='free') needs the trunk unit (calibrate_arm and "
                "arm_input with segments including 'trunk')"
            )
        s = arm.segments["trunk"]
        units["trunk"] = ChainUnit(s.acc, s.gyro, s.mag, M, cal.cov_npose["trunk"], np.zeros(3))
        m_world["trunk"] = M @ np.asarray(cal.m_npose["trunk"], dtype=float)
    for i, seg in enumerate(_SEGMENT_ORDER):
        if seg not in chain.segments:
            continue
        if seg not in cal.R_segment_sensor:
            raise ConfigurationError(f"arm_chain_units: no R_segment_sensor for {seg!r}")
        M = np.asarray(cal.R_segment_sensor[seg], dtype=float)
        link = chain.segments[seg].length_m * chain.segments[seg].axis_segment
        pos = p.lever_arm_fraction[i] * link + p.lever_arm_offset_m[i] * M[:, 2]
        s = arm.segments[seg]
        units[seg] = ChainUnit(s.acc, s.gyro, s.mag, M, cal.cov_npose[seg], pos)
        m_world[seg] = M @ np.asarray(cal.m_npose[seg], dtype=float)
    return chain, units, m_world


register(
    MethodSpec(
        name="m5",
        label="5",
        description=(
            "Peppoloni et al.: unscented Kalman filter on a Denavit-Hartenberg arm model, "
            "Newton-Euler prediction of every unit's gyro, accelerometer and magnetometer "
            "(paper Sec. 3.5)"
        ),
        track=track,
        params=Params,
        engines=ENGINES,
        presets=MappingProxyType({"paper": Params.paper, "authors_code": Params.authors_code}),
    )
)
