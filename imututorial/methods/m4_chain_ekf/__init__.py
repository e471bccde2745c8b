"""Method 4: Bleser et al.'s kinematic-chain EKF with an egocentric camera (paper Sec. 3.4,
Eqs. 17-19).

Three loosely coupled filters, as the paper describes them:

* the **trunk** (and the head that carries the camera) orientation, each from its own unit by
  a small complementary filter (:func:`imututorial.methods.m3_complementary.orientation`,
  pure variant, against the unit's own N-pose vectors); without trunk signals the trunk is
  taken as fixed;
* per **arm** an EKF (filterpy's :class:`~filterpy.kalman.ExtendedKalmanFilter`) on the joint
  angles relative to the trunk, state ``X = [q₁ q̇₁ q̈₁ … q₅ q̇₅ q̈₅]`` (3 shoulder angles:
  flexion, abduction, internal rotation; 2 elbow angles: flexion, pronation; rad, rad/s,
  rad/s²), process Eq. 17 (constant angular acceleration between samples, white-jerk noise).

Kinematic chain (all angles zero in the N-pose, segment frames x forward, y left, z up; the
anatomical axes and order of the book's body-model convention, ``s = +1`` left, ``−1`` right)::

    R_TU = Rx(s·e) Rz(s·r) · R(−y, q₁) R(s·x, q₂) R(−s·z, q₃),   R_UF = R(−y, q₄) R(−s·z, q₅)

where the shoulder girdle follows the humerus (the scapulohumeral rhythm the paper's model
includes): elevation ``e = k_e1 q₁ + k_e2 q₂``, retraction ``r = k_r1 q₁ + k_r2 q₂`` about the
sternoclavicular joint, which sits at ``−c`` from the shoulder joint's rest position
(``Params.clavicle_mm``). The unit on link L is at ``r_L`` (``lever_arm_fraction`` of the link,
``skin_offset_mm`` laterally; the defaults are the nominal mounting and published
anthropometry of :mod:`imututorial.methods.nominal`, ``Params.oracle`` the twin's truth) and
its frame is ``R_L,s = calibration.R_segment_sensor[L]``.

Measurements per sample (Eq. 18), for each arm unit, in its sensor frame:

* gyroscope ``ω̃ = R_L,sᵀ ω_L`` with ``ω_L`` the absolute angular velocity of link L
  (trunk rate from the trunk unit plus the chain's relative rates);
* accelerometer ``ã = R_L,sᵀ (a_L(r_L) + R_WLᵀ g_up)``, ``a_L(r)`` the linear acceleration of
  the unit's point along the chain (outward Newton-Euler recursion: ``α × r + ω × (ω × r)``
  link by link, the trunk's translation neglected), ``g_up`` = +9.81 m/s² up;
* magnetometer **reduced to heading**: the angle ``ψ`` about the predicted vertical between
  the predicted and the measured horizontal field, pseudo-measurement ``0 = ψ(x) + w_h``;

and at the camera rate (Eq. 19), when observations are given, the pixel of the forearm unit
(the wrist marker) in the head camera, ``[u, v] = π(K, R_T,camᵀ (p_m(x) − d_T))`` with
``p_m`` the unit's position from the chain, ``d_T`` the camera relative to the shoulder (the
calibration below) and ``R_T,cam`` from the head and trunk filters and the camera-to-unit
rotation. The camera measurement's covariance is not the detection noise alone: the camera's
pose error (head and trunk orientation, camera-to-shoulder calibration) propagates into the
pixel, and is added per frame (:func:`camera_noise`). A camera frame whose innovation fails a
χ² gate against the predicted covariance is not used (``Params.camera_gate``): the camera's
pose inherits the head and trunk filters' magnetometer headings, which a magnetic
disturbance corrupts.

Gimbal lock: the shoulder's three angles are Euler angles, singular at ``q₂ = ±90°``, where
the flexion and internal-rotation axes align and the co-rotation ``q₁ = ±q₃`` does not turn
the humerus relative to the girdle; with the girdle coupled to the flexion (``k_e1 ≠ 0``)
it elevates the girdle about the abduction axis instead: at the lock the chain has a second,
exact way to abduct the arm. An arm that turns back there (with the 2:1 rhythm the top of a
137° abduction sits at ``q₂ ≈ 92°``) can leave the lock on that branch and end at angles no
shoulder reaches (flexion and rotation near −265°, the girdle lowered by 85°, the shoulder
joint 17 cm from its place) while the orientations still fit. Near the lock a
pseudo-measurement ``0 = sin(q₂) q̇₁ + q̇₃ + w_l`` (the co-rotation rate) holds the redundant
combination still (``Params.lock_rate_std``, weighted to zero 30° away from the lock), so the
motion through the lock is carried by the joint that actually moves; it is not part of the
NIS.

Robustness: P is symmetrised after every update and checked (Cholesky); a non-finite state, a
P that is not SPD or an overflowing update re-initialises the filter from the last good state
and is flagged; a sustained excess of the normalised innovation squared over its χ² bound
declares the filter diverged (``diagnostics["diverged"]``). Outputs are never NaN.

All Jacobians are analytic: every vector of the recursion carries its partial derivatives
with respect to the chain's angles, rates and accelerations, propagated by the chain rule
(``∂(R(a,θ)ᵀ v)/∂θ = (R(a,θ)ᵀ v) × a`` and the cross-product rules); tests compare them with
numerical differentiation. Calibration the method needs and does itself (:func:`calibrate`):
the trunk and head units' rotation into the arm's N-pose frame (QUEST of their N-pose vectors
against the upper arm's), and the camera position relative to the shoulder from the N-pose
observations (the N-pose ray fixes two directions, an anthropometric prior the depth along the
ray). The world frame ``W`` of the output is the upper arm's segment frame in the N-pose
(gravity-aligned, x forward); positions are relative to the (moving) shoulder joint, mm.

Theory and the comparison with the authors' material are in the book's method-4 chapter; the
authors' repository holds only the external joint angles and ``BleserAng2Pos`` (matlab
reference §3.5), whose position reconstruction :class:`Params` can reproduce.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Literal, NamedTuple

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from imututorial.conventions import GRAVITY, MM_PER_M
from imututorial.errors import ConfigurationError
from imututorial.methods import m3_complementary as m3
from imututorial.methods import nominal
from imututorial.methods.base import (
    ArmCalibration,
    ArmInput,
    MethodSpec,
    Trajectory,
    check_engine,
    register,
)
from imututorial.rotations import quaternion as quat
from imututorial.rotations import so3

__all__ = [
    "JOINTS",
    "ArmModel",
    "Calibration",
    "Inputs",
    "Params",
    "State",
    "calibrate",
    "camera_noise",
    "chain_rotations",
    "lock_update",
    "measurement",
    "positions_from_angles",
    "track",
    "track_chain",
]

#: The five joint angles of the state, in order (the body model's ``<side>_<name>`` DoFs).
JOINTS: tuple[str, ...] = (
    "shoulder_flexion",
    "shoulder_abduction",
    "shoulder_rotation",
    "elbow_flexion",
    "pronation",
)
_NX = 15  # state dimension: 5 joints × [q, q̇, q̈]
_NT = 7  # chain angles: girdle elevation, girdle retraction, q1..q5
_NG = 3 * _NT  # generalized coordinates of the derivatives: θ, θ̇, θ̈


# ---------------------------------------------------------------------------- parameters
@dataclass(frozen=True)
class Params:
    """Tunables of method 4. Defaults = :meth:`paper`.

    The defaults are what a real user knows (:mod:`imututorial.methods.nominal`: the protocol's
    nominal mounting, published anthropometry, model-error budgets); nothing is taken from the
    digital twin. :meth:`oracle` builds the truth-fed variant from a twin truth mapping. The
    paper gives no noise values and DFKI's implementation is not public: each noise value
    below is a budget of sensor noise plus the error of the modelled quantity, stated per
    term in :mod:`~imututorial.methods.nominal`.

    Attributes
    ----------
    jerk_psd
        Spectral density of the white angular jerk driving Eq. 17, per joint (q₁…q₅),
        rad²/s⁵. The discrete ``Q`` per joint is ``q·[[T⁵/20, T⁴/8, T³/6], [T⁴/8, T³/3, T²/2],
        [T³/6, T²/2, T]]`` (the paper's ``w_i``).
    gyro_noise
        Standard deviation of the gyroscope measurement ``w_ω`` (rad/s): ``rss(GYRO_BUDGET)``
        (white noise 0.004, uncompensated bias 0.013, soft tissue 0.02).
    acc_noise
        Standard deviation of the accelerometer measurement ``w_a`` (m/s²): ``rss(ACC_BUDGET)``
        (white noise 0.1, lever-arm error 20 mm × α ≈ 20 rad/s² and × ω² ≈ 16 rad²/s², the
        neglected trunk translation 0.1, soft tissue 0.3).
    heading_noise
        Standard deviation of the heading pseudo-measurement (rad): residual soft iron and the
        indoor field's inhomogeneity (``nominal.HEADING_STD``).
    pixel_noise
        Standard deviation of the wrist marker's detection in the image ``w_c`` (px); the
        camera's own pose error is added per frame (``camera_orientation_std``,
        ``camera_position_std_mm``).
    camera_orientation_std, camera_position_std_mm
        The camera's pose error (rad; mm): its orientation comes from the head and trunk
        filters, its position relative to the shoulder from the N-pose calibration with a
        depth prior. Both propagate into the pixel: the camera measurement's covariance per
        frame is ``R_c = σ_px² I + J_π (σ_θ² [p_c]ₓ[p_c]ₓᵀ + σ_d² I) J_πᵀ`` (``p_c`` the
        predicted marker in the camera frame, ``J_π`` the projection's Jacobian): a small
        rotation ``δθ`` of the camera moves the marker by ``p_c × δθ``, a position error
        ``δd`` by ``−δd``. Zero: the white pixel noise only.
    initial_std
        Prior standard deviation of each joint's (q, q̇, q̈) at the first sample (rad, rad/s,
        rad/s²); the prior mean is the N-pose (all zero), where every run starts.
    lever_arm_fraction
        Where the units sit along their links from the proximal joint (upper arm, forearm),
        fraction of la, lf: the nominal mounting (lateral upper arm about mid-segment, distal
        forearm near the wrist: ``nominal.UNIT_FRACTION``). Measure on the subject when you
        can.
    skin_offset_mm
        The units' lateral distance from the link axis (upper arm, forearm), mm: the segment
        radius from ANSUR II arm circumferences plus half the unit (``nominal.SKIN_OFFSET_MM``).
    shoulder_rhythm
        Shoulder girdle coupling ``(k_e1, k_e2, k_r1, k_r2)``: elevation = k_e1 q₁ + k_e2 q₂,
        retraction = k_r1 q₁ + k_r2 q₂ (rad/rad). The paper's model accounts for the
        scapulohumeral rhythm without numbers; ours is the 2:1 rhythm of Inman et al. (1944):
        (0.5, 0.5, 0, 0) (``nominal.SHOULDER_RHYTHM``). All zero: a fixed shoulder (then q₁-q₃
        are humero-thoracic angles).
    clavicle_mm
        Sternoclavicular joint → shoulder joint centre at rest, trunk frame (x forward, y left,
        z up; the y component is mirrored for the right arm), mm: half the shoulder width of
        Winter's segment-length fractions less the sternoclavicular joint's distance from the
        midline (``nominal.CLAVICLE_MM``). Only matters with a rhythm.
    camera_prior_mm
        Prior of the head camera's position relative to the shoulder joint, trunk frame (left
        arm; y mirrored on the right), mm: fixes the depth along the N-pose ray. From the
        authors' protocol (the camera unit on the head, ≈ 25 cm above the shoulder units) and
        the geometry above (``nominal.CAMERA_PRIOR_MM``).
    use_heading
        Use the magnetometer heading measurement (off: gyro, accelerometer and camera only).
    use_camera
        Use the camera observations when the input has them.
    camera_gate
        A camera frame whose innovation's squared Mahalanobis distance (2 dof, against the
        predicted covariance) exceeds this is not used (13.8 = χ²₂ at 0.999; ``inf``: no gate).
        The camera's pose comes from the head and trunk filters, whose magnetometer headings a
        disturbance corrupts: without the gate such frames drag the arm away.
    trunk_rate
        Add the trunk unit's angular velocity to the predicted arm rates.
    orientation_k
        Complementary-filter gain denominator of the trunk and head filters (Eq. 14, k).
    use_gyro_bias
        Subtract ``calibration.gyro_bias`` from the arm gyroscopes (the authors' code never
        removes a bias).
    positions
        Elbow and wrist from the joint angles: ``"chain"`` (the model's own forward
        kinematics) or ``"authors"``: the authors' ``BleserAng2Pos`` defects transplanted to
        our chain (matlab reference §3.5): every y-rotation built with ``+sin`` in both
        off-diagonal places (not orthogonal) and the elbow rotation pre-multiplied (applied in
        the trunk frame). The forearm then changes length, so this option is not used by the
        registered presets (the method contract requires a rigid arm);
        ``Params.authors_code(bleser_positions=True)`` turns it on.
    lock_rate_std
        Standard deviation of the gimbal-lock pseudo-measurement (rad/s) at ``q₂ = ±90°``
        (see the module docstring): the co-rotation rate ``sin(q₂) q̇₁ + q̇₃`` is 0 with this
        σ, divided by ``1 − (cos q₂ / cos 60°)²`` up to 30° away from the lock, not applied
        beyond. 0.5 rad/s: slower than any deliberate arm motion, so it only chooses between
        the two representations of the same orientation. ``inf``: off.
    nis_window, nis_fraction
        Divergence test: the filter is declared diverged when, in the last ``nis_window``
        samples, at least ``nis_fraction`` of the normalised innovations squared (NIS) exceed
        their bound (a sustained excess, not one outlier).
    nis_factor, nis_probability
        A sample's NIS bound: ``nis_factor`` times the χ² quantile ``nis_probability`` of its
        degrees of freedom ("far beyond": our noise values are model-error budgets, not
        white-noise statistics, so a consistent filter stays well below the plain quantile).
    chain_jerk_psd
        :func:`track_chain` only: the white angular jerk's spectral density of every revolute
        DoF of a chain (rad²/s⁵; the arm's ``jerk_psd`` value).
    chain_position_jerk_psd
        :func:`track_chain` only: that of a free root's position DoFs (m²/s⁵; 100: a jerk of
        about 10 m/s³ over 0.01 s, slow hand-held or trunk motion; assumed, not tuned).
    """

    jerk_psd: tuple[float, float, float, float, float] = (2e3, 2e3, 2e3, 2e3, 2e3)
    gyro_noise: float = round(nominal.rss(nominal.GYRO_BUDGET), 3)
    acc_noise: float = round(nominal.rss(nominal.ACC_BUDGET), 2)
    heading_noise: float = nominal.HEADING_STD
    pixel_noise: float = 3.0
    camera_orientation_std: float = nominal.CAMERA_ORIENTATION_STD
    camera_position_std_mm: float = nominal.CAMERA_POSITION_STD_MM
    initial_std: tuple[float, float, float] = (0.1, 0.1, 1.0)
    lever_arm_fraction: tuple[float, float] = (
        nominal.UNIT_FRACTION["upper_arm"],
        nominal.UNIT_FRACTION["forearm"],
    )
    skin_offset_mm: tuple[float, float] = (
        nominal.SKIN_OFFSET_MM["upper_arm"],
        nominal.SKIN_OFFSET_MM["forearm"],
    )
    shoulder_rhythm: tuple[float, float, float, float] = nominal.SHOULDER_RHYTHM
    clavicle_mm: tuple[float, float, float] = nominal.CLAVICLE_MM
    camera_prior_mm: tuple[float, float, float] = nominal.CAMERA_PRIOR_MM
    use_heading: bool = True
    use_camera: bool = True
    camera_gate: float = 13.8
    trunk_rate: bool = True
    orientation_k: float = 100.0
    use_gyro_bias: bool = False
    positions: Literal["chain", "authors"] = "chain"
    lock_rate_std: float = 0.5
    nis_window: int = 50
    nis_fraction: float = 0.5
    nis_factor: float = 10.0
    nis_probability: float = 0.999
    chain_jerk_psd: float = 2e3
    chain_position_jerk_psd: float = 1e2

    def __post_init__(self):
        def finite(name, values, positive=False):
            vals = tuple(values) if isinstance(values, tuple | list) else (values,)
            if not all(isinstance(v, int | float) and math.isfinite(v) for v in vals):
                raise ConfigurationError(f"Params.{name} must be finite numbers, got {values!r}")
            if positive and not all(v > 0 for v in vals):
                raise ConfigurationError(f"Params.{name} must be positive, got {values!r}")

        for name, n in (
            ("jerk_psd", 5),
            ("initial_std", 3),
            ("lever_arm_fraction", 2),
            ("skin_offset_mm", 2),
            ("shoulder_rhythm", 4),
            ("clavicle_mm", 3),
            ("camera_prior_mm", 3),
        ):
            if len(getattr(self, name)) != n:
                raise ConfigurationError(f"Params.{name} needs {n} values")
        for name in (
            "jerk_psd",
            "initial_std",
            "gyro_noise",
            "acc_noise",
            "heading_noise",
            "chain_jerk_psd",
            "chain_position_jerk_psd",
        ):
            finite(name, getattr(self, name), positive=True)
        finite("pixel_noise", self.pixel_noise, positive=True)
        finite("camera_orientation_std", self.camera_orientation_std)
        finite("camera_position_std_mm", self.camera_position_std_mm)
        if self.camera_orientation_std < 0 or self.camera_position_std_mm < 0:
            raise ConfigurationError("Params camera pose standard deviations must be ≥ 0")
        finite("orientation_k", self.orientation_k, positive=True)
        if not (isinstance(self.camera_gate, int | float) and self.camera_gate > 0):
            raise ConfigurationError("Params.camera_gate must be positive (inf: no gate)")
        for name in ("lever_arm_fraction", "skin_offset_mm", "shoulder_rhythm", "clavicle_mm"):
            finite(name, getattr(self, name))
        finite("camera_prior_mm", self.camera_prior_mm)
        if self.orientation_k < 1:
            raise ConfigurationError("Params.orientation_k must be ≥ 1")
        if self.positions not in ("chain", "authors"):
            raise ConfigurationError(
                f"Params.positions must be 'chain' or 'authors', got {self.positions!r}"
            )
        if not (isinstance(self.lock_rate_std, int | float) and self.lock_rate_std > 0):
            raise ConfigurationError("Params.lock_rate_std must be positive (inf: off)")
        if not (isinstance(self.nis_window, int) and self.nis_window >= 1):
            raise ConfigurationError("Params.nis_window must be a positive integer")
        finite("nis_factor", self.nis_factor, positive=True)
        if not 0.0 < self.nis_fraction <= 1.0:
            raise ConfigurationError("Params.nis_fraction must be in (0, 1]")
        if not 0.0 < self.nis_probability < 1.0:
            raise ConfigurationError("Params.nis_probability must be in (0, 1)")

    @classmethod
    def paper(cls) -> Params:
        """Eqs. 17-19 as the paper states them, with the nominal geometry and the noise budgets
        (see the class): what a real user knows."""
        return cls()

    @classmethod
    def oracle(cls, truth: Mapping[str, Any], side: str = "L", **changes) -> Params:
        """The truth-fed variant: the subject's true mounting (lever-arm fractions, skin
        offsets), girdle rhythm, clavicle vector and camera position from a twin truth
        mapping (:func:`imututorial.methods.oracle.truth_geometry`; e.g.
        ``DataSet.truth``), everything else as :meth:`paper` (or ``changes``). Only for
        showing what a perfect model buys: a real user has no such file."""
        from imututorial.methods.oracle import truth_geometry

        g = truth_geometry(truth, side)
        mm = 1000.0
        values = {
            "lever_arm_fraction": (g.fraction["upper_arm"], g.fraction["forearm"]),
            "skin_offset_mm": (g.skin_m["upper_arm"] * mm, g.skin_m["forearm"] * mm),
            "shoulder_rhythm": g.rhythm,
            "clavicle_mm": tuple(v * mm for v in g.clavicle_m),
        }
        if g.camera_m is not None:
            values["camera_prior_mm"] = tuple(v * mm for v in g.camera_m)
        values.update(changes)
        return cls(**values)

    @classmethod
    def authors_code(cls, *, bleser_positions: bool = False) -> Params:
        """The authors' material for method 4 is only the external result and
        ``BleserAng2Pos`` (matlab reference §3.5): the filter is the paper's. With
        ``bleser_positions=True`` the positions are rebuilt with their non-orthogonal RPY
        matrices and pre-multiplied elbow rotation (``positions="authors"``; the forearm
        length then varies, as in their stored EF result, 208-265 mm). The registered preset
        keeps the rigid chain, which the method contract requires."""
        return cls(positions="authors" if bleser_positions else "chain")


# ---------------------------------------------------------------------------- the model
def _axes(side: str) -> tuple[tuple[int, float], ...]:
    """Per chain angle (elevation, retraction, q1..q5): (coordinate axis 0/1/2, sign)."""
    s = 1.0 if side == "L" else -1.0
    return ((0, s), (2, s), (1, -1.0), (0, s), (2, -s), (1, -1.0), (2, -s))


#: engines of :func:`track` (:data:`~imututorial.methods.base.ENGINES`), the default first
ENGINES = ("fast", "filterpy")
_ENGINE_OWNER = "m4"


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


# ---------------------------------------------------------------------------- calibration
@dataclass(frozen=True, eq=False)
class Calibration:
    """What :func:`calibrate` derives for the method (all in the world frame W = the upper
    arm's segment frame in the N-pose).

    Attributes
    ----------
    R_W_trunk_unit, R_W_head_unit : (3, 3) or None
        The trunk and head units' orientation in W during the N-pose (sensor → W).
    m_W_ua, m_W_fa : (3,)
        Each arm unit's N-pose field in W (the heading references).
    camera_shoulder_m : (3,) or None
        The camera relative to the shoulder joint (rest), trunk frame, m.
    camera_source
        ``"npose"`` (ray of the N-pose observations + prior depth), ``"prior"`` (no N-pose
        observation) or ``""`` (no camera).
    """

    R_W_trunk_unit: np.ndarray | None
    R_W_head_unit: np.ndarray | None
    m_W_ua: np.ndarray
    m_W_fa: np.ndarray
    camera_shoulder_m: np.ndarray | None = None
    camera_source: str = ""


def _unit_in_world(cal: ArmCalibration, seg: str) -> np.ndarray | None:
    from imututorial.calibration import unit_in_npose_frame

    return unit_in_npose_frame(cal, seg)


def calibrate(arm: ArmInput, params: Params | None = None) -> Calibration:
    """The method's own calibration from the N-pose (see the module docstring).

    * trunk and head units: ``R_W,u = R_W,ua · R(QUEST([g_u, m_u] → [g_ua, m_ua]))`` (the N-pose
      vectors of the unit against the upper arm's; W is the upper arm's N-pose segment frame);
    * camera-to-shoulder vector ``d``: the N-pose marker ``p₀`` (all angles zero) is on the ray
      ``d + λ ρ`` with ``ρ = R_T,cam K⁻¹ [u, v, 1]`` averaged over the N-pose frames
      (``arm.camera["npose_uv"]``); the ray fixes ``d`` up to λ, which is taken from the prior
      ``d₀`` (``Params.camera_prior_mm``): ``d = p₀ − ρ ρᵀ(p₀ − d₀)`` – the point of the ray
      family nearest to the prior.
    """
    p = Params() if params is None else params
    cal = arm.calibration
    model = ArmModel.build(cal, p)
    R_tu = _unit_in_world(cal, "trunk") if "trunk" in arm.segments else None
    R_hu = _unit_in_world(cal, "head") if "head" in arm.segments else None
    m_ua = np.asarray(cal.R_segment_sensor["upper_arm"]) @ cal.m_npose["upper_arm"]
    m_fa = np.asarray(cal.R_segment_sensor["forearm"]) @ cal.m_npose["forearm"]
    cam = arm.camera
    d = None
    source = ""
    if cam is not None and p.use_camera:
        _check_camera(cam)
        if R_hu is None:
            raise ConfigurationError(
                "method 4 with a camera needs the head unit ('head' segment: calibrate_arm and "
                "arm_input with segments including 'head', and 'trunk')"
            )
        s = 1.0 if cal.side == "L" else -1.0
        d0 = np.array(p.camera_prior_mm) * np.array([1.0, s, 1.0]) / MM_PER_M
        npose = np.asarray(cam.get("npose_uv", np.zeros((0, 2))), dtype=float).reshape(-1, 2)
        if npose.shape[0]:
            fx, fy, cx, cy = np.asarray(cam["intrinsics"], dtype=float)
            rays = np.column_stack(
                [(npose[:, 0] - cx) / fx, (npose[:, 1] - cy) / fy, np.ones(len(npose))]
            )
            rays /= np.linalg.norm(rays, axis=1, keepdims=True)
            R_T_cam = R_hu @ np.asarray(cam["R_unit_camera"], dtype=float)  # W = T at N
            rho = R_T_cam @ rays.mean(axis=0)
            rho /= np.linalg.norm(rho)
            p0 = _marker(np.zeros(_NX), model)[:, 0]
            d = p0 - rho * (rho @ (p0 - d0))
            source = "npose"
        else:
            d = d0
            source = "prior"
    return Calibration(R_tu, R_hu, m_ua, m_fa, d, source)


def _check_camera(cam: Mapping[str, Any]) -> None:
    for key in ("index", "uv", "intrinsics", "R_unit_camera"):
        if key not in cam:
            raise ConfigurationError(
                f"camera input needs {key!r} (see imututorial.calibration.camera.camera_for_run)"
            )
    idx, uv = np.asarray(cam["index"]), np.asarray(cam["uv"])
    if uv.shape != (idx.size, 2):
        raise ConfigurationError(f"camera['uv'] must be ({idx.size}, 2), got {uv.shape}")
    if np.asarray(cam["intrinsics"]).shape != (4,):
        raise ConfigurationError("camera['intrinsics'] must be (fx, fy, cx, cy)")
    if np.asarray(cam["R_unit_camera"]).shape != (3, 3):
        raise ConfigurationError("camera['R_unit_camera'] must be (3, 3)")


# ---------------------------------------------------------------------------- the filter
@dataclass(frozen=True, eq=False)
class State:
    """The filter state after a run's last sample (pass it as ``state=`` to continue).

    Attributes
    ----------
    x : (15,)
        ``[q, q̇, q̈]`` per joint (rad, rad/s, rad/s²).
    P : (15, 15)
        Its covariance.
    trunk, head
        The complementary-filter states of the trunk and head units (or None).
    n_samples
        Samples processed since the run started (camera indices count from the run's start).
    exceed : (nis_window,) bool
        Whether each of the last ``nis_window`` NIS values exceeded its bound (ring buffer
        indexed by ``n_samples % nis_window``).
    diverged
        Whether divergence has been declared.
    """

    x: np.ndarray
    P: np.ndarray
    trunk: m3.SegmentState | None
    head: m3.SegmentState | None
    n_samples: int
    exceed: np.ndarray
    diverged: bool = False


def _cf_params(p: Params) -> m3.Params:
    return m3.Params(variant="pure", k=p.orientation_k, integration="midpoint", initial="quest")


def _orientations(
    arm: ArmInput, p: Params, c: Calibration, state: State | None, engine: str = ENGINES[0]
):
    """R_W,T (n, 3, 3), ω_T (n, 3) trunk frame, R_W,head-unit (n, 3, 3) or None, and the CF
    states (method 3 as sub-filter, with the same engine as method 4)."""
    n = arm.n_samples
    cal = arm.calibration
    cfp = _cf_params(p)
    R_WT = np.broadcast_to(np.eye(3), (n, 3, 3))
    w_T = np.zeros((n, 3))
    st_t = st_h = None
    if c.R_W_trunk_unit is not None:
        est = m3.orientation(
            arm.segments["trunk"],
            cal.g_npose["trunk"],
            cal.m_npose["trunk"],
            cfp,
            dt=arm.dt,
            state=None if state is None else state.trunk,
            engine=engine,
        )
        A = c.R_W_trunk_unit
        R_WT = A @ quat.matrix_from_quat(est.q) @ A.T
        if p.trunk_rate:
            w_T = np.asarray(arm.segments["trunk"].gyro) @ A.T
        st_t = est.state
    R_Wh = None
    if c.R_W_head_unit is not None and c.camera_shoulder_m is not None:
        est = m3.orientation(
            arm.segments["head"],
            cal.g_npose["head"],
            cal.m_npose["head"],
            cfp,
            dt=arm.dt,
            state=None if state is None else state.head,
            engine=engine,
        )
        R_Wh = c.R_W_head_unit @ quat.matrix_from_quat(est.q)
        st_h = est.state
    return R_WT, w_T, R_Wh, st_t, st_h


_CHI2: dict[tuple[int, float], float] = {}


def _chi2(dof: int, prob: float) -> float:
    key = (dof, prob)
    if key not in _CHI2:
        from scipy.stats import chi2

        _CHI2[key] = float(chi2.ppf(prob, dof))
    return _CHI2[key]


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


def track(
    arm: ArmInput,
    params: Params | None = None,
    state: State | None = None,
    *,
    engine: str = ENGINES[0],
) -> Trajectory:
    """Method 4 on one arm (see the module docstring for the equations).

    ``arm.segments`` needs ``upper_arm`` and ``forearm`` (and optionally ``trunk``, and
    ``head`` for the camera); ``arm.calibration.R_segment_sensor`` the two arm units'
    rotations (N- and T-pose); ``arm.camera`` optional observations
    (:func:`imututorial.calibration.camera.camera_for_run`): ``index`` (m,) samples from the run's
    start, ``uv`` (m, 2) px, ``valid`` (m,), ``intrinsics``, ``R_unit_camera`` (camera → head unit),
    ``npose_uv`` (k, 2) the N-pose observations of the calibration session.

    ``engine``: ``"fast"`` (default) runs the per-sample loop compiled with numba
    (``imututorial.methods._fast.m4``), ``"filterpy"`` the reference loop with filterpy's
    ExtendedKalmanFilter (what the chapter reads); both share the setup (calibration, trunk and
    head filters) and the assembly, and give the same trajectory, diagnostics and state to
    rounding (a state from one continues in the other).

    Returns a :class:`~imututorial.arm.Trajectory` in W (shoulder at the origin, mm) with
    ``joint_angles``
    (n, 5) rad (order :data:`JOINTS`) and ``diagnostics``:

    * ``P_diag`` (n, 15): the posterior variances;
    * ``P_cholesky_min`` (n,): smallest diagonal of the Cholesky factor of the posterior P
      (positive while P is symmetric positive definite);
    * ``innovation_norm`` (n,): the IMU innovation, each component divided by its σ;
    * ``camera_innovation_px`` (n,): the camera innovation (NaN without a used camera frame);
      ``camera_gate_d2`` (n,): its squared Mahalanobis distance before the update (NaN without
      a frame), ``camera_rejected`` (n,): frames beyond ``Params.camera_gate``, not used;
    * ``nis``, ``nis_ratio`` (n,): NIS and NIS / its bound; ``nis_exceed_fraction`` (n,): share
      of the last ``nis_window`` samples beyond the bound;
    * ``lock_weight`` (n,): the weight of the gimbal-lock pseudo-measurement (0: ``q₂`` more
      than 30° from ±90°, not applied);
    * ``numerical_failure`` (n,): state or P not finite or not SPD (the filter was
      re-initialised from the last good state, the outputs stay finite);
    * ``diverged`` (n,) bool: true from the sample the divergence was declared (sustained NIS
      beyond its bound, or a numerical failure); also ``final_state.diverged``.
    """
    check_engine(_ENGINE_OWNER, engine, ENGINES)
    s = _setup(arm, params, state, engine)
    return _assemble(s, _loop(s, engine))


class _Setup(NamedTuple):
    """Everything :func:`track`'s per-sample loop needs (shared by both engines)."""

    p: Params
    model: ArmModel
    c: Calibration
    n: int
    R_WT: np.ndarray
    st_t: m3.SegmentState | None
    st_h: m3.SegmentState | None
    #: (n, 12) gyro, acc upper arm, gyro, acc forearm (sensor frames)
    z_imu: np.ndarray
    w_T: np.ndarray
    g_T: np.ndarray
    m_ua_T: np.ndarray
    m_fa_T: np.ndarray
    mag_ua: np.ndarray
    mag_fa: np.ndarray
    #: samples of the run before this call (camera indices count from the run's start)
    offset: int
    #: sample → observed (u, v) of the camera frames used in this call
    cam_at: dict[int, np.ndarray]
    #: (n, 3, 3) camera → trunk, and the intrinsics (None without camera frames)
    R_T_cam: np.ndarray | None
    K: np.ndarray | None
    n_imu: int
    R_imu: np.ndarray
    sig_imu: np.ndarray
    F: np.ndarray
    Q: np.ndarray
    #: the prior covariance (N-pose start, and the re-initialisation after a failure)
    P0: np.ndarray
    #: the filter's state at the first sample of this call
    x: np.ndarray
    P: np.ndarray
    exceed: np.ndarray
    diverged: bool
    #: NIS bound per measurement dimension (n_imu, n_imu + 2)
    bound: dict[int, float]


class _Loop(NamedTuple):
    """What :func:`track`'s per-sample loop returns (each engine the same)."""

    X: np.ndarray
    P_diag: np.ndarray
    innov: np.ndarray
    cam_innov: np.ndarray
    nis: np.ndarray
    nis_ratio: np.ndarray
    nis_frac: np.ndarray
    cam_d2: np.ndarray
    cam_rejected: np.ndarray
    chol: np.ndarray
    failure: np.ndarray
    diverged_at: np.ndarray
    lock_w: np.ndarray
    x: np.ndarray
    P: np.ndarray
    exceed: np.ndarray
    diverged: bool
    #: (n, 15, 15) the posterior covariance of every sample (only with ``keep_P``, else None;
    #: method 6's smoother needs it)
    P_post: np.ndarray | None = None


def _loop(s: _Setup, engine: str, *, keep_P: bool = False) -> _Loop:
    """The per-sample loop of ``engine`` (``"fast"``: the numba loop of
    ``imututorial.methods._fast.m4``, ``"filterpy"``: :func:`_loop_filterpy`) from the shared
    setup; ``keep_P`` also returns every sample's full posterior covariance (``_Loop.P_post``,
    for method 6; off for method 4 itself)."""
    if engine == "fast":
        from . import _fast

        return _fast.loop(s, keep_P=keep_P)
    return _loop_filterpy(s, keep_P=keep_P)


def _setup(
    arm: ArmInput, params: Params | None, state: State | None, engine: str = ENGINES[0]
) -> _Setup:
    """Check the input and prepare the loop: calibration, trunk and head filters, the
    per-sample measurement inputs, noise and process model, the initial state."""
    p = Params() if params is None else params
    if not isinstance(p, Params):
        raise ConfigurationError(f"params must be m4_chain_ekf.Params, got {type(p).__name__}")
    if state is not None and not isinstance(state, State):
        raise ConfigurationError(f"state must be a m4_chain_ekf.State, got {type(state)}")
    for seg in ("upper_arm", "forearm"):
        if seg not in arm.segments:
            raise ConfigurationError(f"method 4 needs the {seg!r} signals")
    cal = arm.calibration
    model = ArmModel.build(cal, p)
    c = calibrate(arm, p)
    n = arm.n_samples
    R_WT, w_T, R_Wh, st_t, st_h = _orientations(arm, p, c, state, engine)
    ua, fa = arm.segments["upper_arm"], arm.segments["forearm"]
    gyro_ua, gyro_fa = np.asarray(ua.gyro, float), np.asarray(fa.gyro, float)
    if p.use_gyro_bias:
        gyro_ua = gyro_ua - np.asarray(cal.gyro_bias["upper_arm"])
        gyro_fa = gyro_fa - np.asarray(cal.gyro_bias["forearm"])
    z_imu = np.hstack([gyro_ua, np.asarray(ua.acc, float), gyro_fa, np.asarray(fa.acc, float)])
    # world-frame inputs rotated into the trunk frame per sample
    R_TW = np.swapaxes(R_WT, 1, 2)
    g_T = R_TW @ np.array([0.0, 0.0, GRAVITY])
    m_ua_T = R_TW @ c.m_W_ua
    m_fa_T = R_TW @ c.m_W_fa
    # camera frames of this call
    offset = 0 if state is None else state.n_samples
    cam_at: dict[int, np.ndarray] = {}
    R_T_cam = K = None
    cam = arm.camera
    if cam is not None and p.use_camera and c.camera_shoulder_m is not None:
        idx = np.asarray(cam["index"], dtype=int) - offset
        uv = np.asarray(cam["uv"], dtype=float)
        valid = np.asarray(cam.get("valid", np.ones(idx.size, bool)), dtype=bool)
        keep = valid & (idx >= 0) & (idx < n) & np.isfinite(uv).all(axis=1)
        cam_at = {int(i): uv[j] for j, i in zip(np.flatnonzero(keep), idx[keep], strict=True)}
        R_T_cam = R_TW @ R_Wh @ np.asarray(cam["R_unit_camera"], dtype=float)
        K = np.asarray(cam["intrinsics"], dtype=float)
    n_imu = 12 + (2 if p.use_heading else 0)
    R_imu = np.diag(
        [p.gyro_noise**2] * 3
        + [p.acc_noise**2] * 3
        + [p.gyro_noise**2] * 3
        + [p.acc_noise**2] * 3
        + ([p.heading_noise**2] * 2 if p.use_heading else [])
    )
    F, Q = process_model(float(arm.dt), p)
    s0 = np.array(p.initial_std, dtype=float)
    P0 = np.diag(np.tile(s0**2, 5))
    if state is None:
        x, P = np.zeros(_NX), P0.copy()
        exceed = np.zeros(p.nis_window, dtype=bool)
        diverged = False
    else:
        x = np.array(state.x, dtype=float)
        P = np.array(state.P, dtype=float)
        exceed = np.array(state.exceed, dtype=bool)
        diverged = bool(state.diverged)
        if exceed.shape != (p.nis_window,):
            raise ConfigurationError("state.exceed does not match Params.nis_window")
    return _Setup(
        p=p,
        model=model,
        c=c,
        n=n,
        R_WT=R_WT,
        st_t=st_t,
        st_h=st_h,
        z_imu=z_imu,
        w_T=w_T,
        g_T=g_T,
        m_ua_T=m_ua_T,
        m_fa_T=m_fa_T,
        mag_ua=np.asarray(ua.mag, float),
        mag_fa=np.asarray(fa.mag, float),
        offset=offset,
        cam_at=cam_at,
        R_T_cam=R_T_cam,
        K=K,
        n_imu=n_imu,
        R_imu=R_imu,
        sig_imu=np.sqrt(np.diag(R_imu)),
        F=F,
        Q=Q,
        P0=P0,
        x=x,
        P=P,
        exceed=exceed,
        diverged=diverged,
        bound={m: p.nis_factor * _chi2(m, p.nis_probability) for m in (n_imu, n_imu + 2)},
    )


def _loop_filterpy(s: _Setup, keep_P: bool = False) -> _Loop:
    """The per-sample loop with filterpy's :class:`~filterpy.kalman.ExtendedKalmanFilter` (the
    reference engine); ``keep_P``: also every sample's posterior covariance (n, 15, 15)."""
    p, model, c, n, n_imu = s.p, s.model, s.c, s.n, s.n_imu
    R_imu, sig_imu, P0, bound, cam_at = s.R_imu, s.sig_imu, s.P0, s.bound, s.cam_at
    w_T, g_T, m_ua_T, m_fa_T, mag_ua, mag_fa = s.w_T, s.g_T, s.m_ua_T, s.m_fa_T, s.mag_ua, s.mag_fa
    R_T_cam, K = s.R_T_cam, s.K
    R_cam = np.diag(np.r_[np.diag(R_imu), [p.pixel_noise**2] * 2])
    ekf = ExtendedKalmanFilter(dim_x=_NX, dim_z=n_imu)
    ekf.F, ekf.Q = s.F, s.Q
    ekf.x, ekf.P = s.x.copy(), s.P.copy()
    exceed, diverged = s.exceed.copy(), s.diverged
    ekf._I = np.eye(_NX)

    X = np.empty((n, _NX))
    P_diag = np.empty((n, _NX))
    innov = np.empty(n)
    cam_innov = np.full(n, np.nan)
    nis_out = np.empty(n)
    nis_ratio = np.empty(n)
    nis_frac = np.empty(n)
    cam_d2 = np.full(n, np.nan)
    cam_rejected = np.zeros(n, dtype=bool)
    chol = np.empty(n)
    failure = np.zeros(n, dtype=bool)
    div_out = np.zeros(n, dtype=bool)
    lock_w = np.zeros(n)
    P_post = np.empty((n, _NX, _NX)) if keep_P else None

    # h and H are computed once per sample (below) and handed to filterpy's update
    def hjac(x, h_H):
        return h_H[1]

    def hx(x, h_H):
        return h_H[0]

    pos = (s.offset + np.arange(n)) % p.nis_window
    z_all = np.hstack([s.z_imu, np.zeros((n, 2))]) if p.use_heading else s.z_imu
    n_exceed = int(exceed.sum())
    heading = p.use_heading
    # non-finite values are detected and handled below (never returned silently)
    with np.errstate(over="ignore", invalid="ignore"):
        for j in range(n):
            x_good = ekf.x.copy()
            ekf.predict()
            uvj = cam_at.get(j)
            if uvj is not None:
                inp = Inputs(
                    w_T[j], g_T[j], m_ua_T[j], m_fa_T[j], mag_ua[j], mag_fa[j],
                    R_T_cam[j], c.camera_shoulder_m, K,
                )  # fmt: skip
            else:
                inp = Inputs(w_T[j], g_T[j], m_ua_T[j], m_fa_T[j], mag_ua[j], mag_fa[j])
            z, Rj = z_all[j], R_imu
            try:
                h_H = measurement(ekf.x, model, inp, heading=heading)
                if uvj is not None:
                    # gate the camera: its innovation against the predicted covariance
                    Hc = h_H[1][-2:]
                    yc = uvj - h_H[0][-2:]
                    R_cam[-2:, -2:] = camera_noise(ekf.x, model, inp, p)
                    Sc = Hc @ ekf.P @ Hc.T + R_cam[-2:, -2:]
                    a, b, d = Sc[0, 0], Sc[0, 1], Sc[1, 1]  # 2 × 2: closed-form inverse
                    d2 = float(d * yc[0] ** 2 - 2 * b * yc[0] * yc[1] + a * yc[1] ** 2)
                    d2 /= float(a * d - b * b)
                    cam_d2[j] = d2
                    if d2 <= p.camera_gate:
                        z, Rj = np.concatenate([z, uvj]), R_cam
                    else:
                        cam_rejected[j] = True
                        h_H = (h_H[0][:-2], h_H[1][:-2])
                ekf.update(z, hjac, hx, R=Rj, args=(h_H,), hx_args=(h_H,))
                ekf.x, ekf.P, lock_w[j] = lock_update(ekf.x, ekf.P, p.lock_rate_std)
                ok = True
            except (ValueError, np.linalg.LinAlgError):  # non-finite or singular S
                ok = False
            P = ekf.P = 0.5 * (ekf.P + ekf.P.T)
            y = ekf.y
            ok = ok and math.isfinite(float(ekf.x.sum() + P.sum()))
            chol[j] = _cholesky_min(P) if ok else -1.0
            nis = float(y @ ekf.SI @ y) if ok else math.inf
            if ok and chol[j] > 0.0 and math.isfinite(nis):  # else: overflow, NaN or not SPD
                e = y[:n_imu] / sig_imu
                innov[j] = math.sqrt(e @ e)
                if z.size > n_imu:
                    cam_innov[j] = math.hypot(y[-2], y[-1])
            else:
                failure[j] = True
                diverged = True
                ekf.x = np.where(np.isfinite(x_good), x_good, 0.0)
                ekf.P = P0.copy()
                nis = innov[j] = float("inf")
            ratio = nis / bound[z.size]
            over = not ratio <= 1.0
            n_exceed += int(over) - int(exceed[pos[j]])
            exceed[pos[j]] = over
            frac = n_exceed / p.nis_window
            if frac >= p.nis_fraction:
                diverged = True
            nis_out[j] = nis
            nis_ratio[j] = ratio
            nis_frac[j] = frac
            div_out[j] = diverged
            X[j] = ekf.x
            P_diag[j] = np.diag(ekf.P)
            if keep_P:
                P_post[j] = ekf.P

    return _Loop(
        X, P_diag, innov, cam_innov, nis_out, nis_ratio, nis_frac, cam_d2, cam_rejected, chol,
        failure, div_out, lock_w, ekf.x.copy(), ekf.P.copy(), exceed, diverged, P_post,
    )  # fmt: skip


def _outputs(
    X: np.ndarray, model: ArmModel, R_WT: np.ndarray, p: Params, method: str = "method 4"
) -> dict[str, np.ndarray]:
    """Orientations, elbow, wrist and the Vicon-comparison points from the states ``X``
    (n, 15) and the trunk orientation ``R_WT`` (n, 3, 3): ``joint_angles`` (n, 5) rad,
    ``q_upper_arm``, ``q_forearm`` (n, 4), ``elbow_mm``, ``wrist_mm``, ``shoulder_mm``,
    ``wrist_root_mm`` (n, 3) in W (shared with method 6, which builds them from its smoothed
    states)."""
    angles = X[:, 0::3]
    R_TC, R_TU, R_TF = chain_rotations(angles, model)
    q_ua = quat.from_matrix(R_WT @ R_TU @ model.R_ua)
    q_fa = quat.from_matrix(R_WT @ R_TF @ model.R_fa)
    if p.positions == "authors":
        elbow_T, wrist_T = positions_from_angles(angles, model, authors=True)
    else:
        elbow_T, wrist_T = _chain_positions(R_TU, R_TF, model)
    elbow = (R_WT @ elbow_T[..., None])[..., 0]
    wrist = (R_WT @ wrist_T[..., None])[..., 0]
    # the shoulder joint relative to the chain root (the sternoclavicular joint), moved by
    # the girdle; the authors' BleserAng2Pos positions have no girdle
    if p.positions == "authors":
        shoulder_T = np.zeros_like(wrist_T)
    else:
        shoulder_T = R_TC @ model.clavicle
    shoulder = (R_WT @ shoulder_T[..., None])[..., 0]
    if not (np.isfinite(elbow).all() and np.isfinite(wrist).all()):  # pragma: no cover
        raise ConfigurationError(f"{method} produced non-finite positions")
    return {
        "joint_angles": angles,
        "q_upper_arm": quat.normalize(q_ua),
        "q_forearm": quat.normalize(q_fa),
        "elbow_mm": elbow * MM_PER_M,
        "wrist_mm": wrist * MM_PER_M,
        "shoulder_mm": shoulder * MM_PER_M,
        # Vicon comparison (reproduce.vicon_wrist): wrist relative to the chain root
        "wrist_root_mm": (shoulder + wrist) * MM_PER_M,
    }


def _final_state(s: _Setup, out: _Loop) -> State:
    """The filter state after the loop's last sample (to continue the run)."""
    return State(
        x=out.x,
        P=out.P,
        trunk=s.st_t,
        head=s.st_h,
        n_samples=s.offset + s.n,
        exceed=out.exceed,
        diverged=out.diverged,
    )


def _loop_diagnostics(out: _Loop) -> dict[str, np.ndarray]:
    """The loop's per-sample diagnostics (see :func:`track`)."""
    return {
        "P_diag": out.P_diag,
        "innovation_norm": out.innov,
        "camera_innovation_px": out.cam_innov,
        "nis": out.nis,
        "nis_ratio": out.nis_ratio,
        "nis_exceed_fraction": out.nis_frac,
        "lock_weight": out.lock_w,
        "numerical_failure": out.failure,
        "P_cholesky_min": out.chol,
        "camera_gate_d2": out.cam_d2,
        "camera_rejected": out.cam_rejected,
        "diverged": out.diverged_at,
    }


def _assemble(s: _Setup, out: _Loop) -> Trajectory:
    """The Trajectory from the loop's output: orientations, positions, diagnostics, state."""
    o = _outputs(out.X, s.model, s.R_WT, s.p)
    diag = _loop_diagnostics(out)
    diag["joint_rates"] = out.X[:, 1::3]
    diag["R_W_trunk"] = np.asarray(s.R_WT)
    diag["shoulder_mm"] = o["shoulder_mm"]
    diag["wrist_root_mm"] = o["wrist_root_mm"]
    return Trajectory(
        method="m4",
        q_upper_arm=o["q_upper_arm"],
        q_forearm=o["q_forearm"],
        elbow_mm=o["elbow_mm"],
        wrist_mm=o["wrist_mm"],
        joint_angles=o["joint_angles"],
        diagnostics=MappingProxyType(diag),
        final_state=_final_state(s, out),
    )


# ---------------------------------------------------------------------------- any chain
def track_chain(
    chain,
    units,
    dt: float,
    params: Params | None = None,
    *,
    m_world=None,
    root_position: bool = False,
    rest_samples: int = 50,
    state: State | None = None,
):
    """Method 4's EKF on any chain description (:mod:`imututorial.io.chain`): the joint angles
    (and a free root's orientation, with ``root_position`` its position) with Eq. 17 per DoF
    (white jerk, ``chain_jerk_psd``), the units' gyro and accelerometer along the chain and the
    magnetometer reduced to heading (Eq. 18), with the analytic Jacobian of
    :func:`imututorial.methods.joint_chain.unit_measurement_jacobian`.

    What the arm's :func:`track` has and this does not: the trunk and head filters, the
    coupled shoulder girdle and the camera (the chain's own segments and units take their
    place: a root's orientation is a state here). Inputs and output as
    :func:`imututorial.methods.m5_dh_ukf.track_chain` (``units``: segment →
    :class:`~imututorial.methods.joint_chain.ChainUnit`; ``m_world``: the Earth field in the
    world, one (3,) or per segment; ``None``: no heading measurement, 6D); the noise values
    are this method's budgets (``gyro_noise``, ``acc_noise``, ``heading_noise``), the prior
    ``initial_std`` per DoF about the rest's zero configuration (a free root's orientation
    from its unit at the rest).

    Returns
    -------
    imututorial.methods.joint_chain.ChainTrajectory
        ``method="m4"``; ``final_state`` a :class:`State` (``trunk``, ``head`` None).
    """
    from imututorial.methods.joint_chain import (
        ChainTrajectory,
        chain_outputs,
        chain_problem,
        unit_measurement_jacobian,
    )

    p = Params() if params is None else params
    pb = chain_problem(
        chain, units, m_world=m_world, root_position=root_position, rest_samples=rest_samples
    )
    model = pb.model
    nd = model.n_dofs
    nx = 3 * nd
    n = pb.Z.shape[0]
    k = pb.per_unit  # 9 with a magnetometer (the field is reduced to one heading angle), 6
    nu = len(pb.segments)
    heading = pb.m0 is not None and p.use_heading
    # z per unit: gyro (rad/s), accelerometer (g); then one heading (rad) per unit
    rows = np.concatenate([np.arange(i * k, i * k + 6) for i in range(nu)])
    z_imu = pb.Z[:, rows]
    mags = [pb.Z[:, i * k + 6 : i * k + 9] for i in range(nu)] if pb.m0 is not None else []
    dim_z = 6 * nu + (nu if heading else 0)
    r_diag = np.tile(np.r_[[p.gyro_noise**2] * 3, [(p.acc_noise / GRAVITY) ** 2] * 3], nu)
    if heading:
        r_diag = np.r_[r_diag, [p.heading_noise**2] * nu]
    R = np.diag(r_diag)
    T = float(dt)
    Fb = np.array([[1.0, T, T * T / 2], [0.0, 1.0, T], [0.0, 0.0, 1.0]])
    Qb = np.array(
        [[T**5 / 20, T**4 / 8, T**3 / 6], [T**4 / 8, T**3 / 3, T**2 / 2], [T**3 / 6, T**2 / 2, T]]
    )
    F = np.kron(np.eye(nd), Fb)
    Q = np.zeros((nx, nx))
    for i, rev in enumerate(model.chain.revolute):
        psd = p.chain_jerk_psd if rev else p.chain_position_jerk_psd
        Q[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = psd * Qb
    angle_idx = 3 * model.angle_dofs
    ekf = ExtendedKalmanFilter(dim_x=nx, dim_z=dim_z)
    ekf.F, ekf.Q, ekf.R = F, Q, R
    if state is None:
        x0 = np.zeros(nx)
        x0[0::3] = pb.x0_values
        ekf.x = x0
        ekf.P = np.diag(np.tile(np.asarray(p.initial_std, dtype=float) ** 2, nd))
        exceed = np.zeros(p.nis_window, dtype=bool)
        diverged, n_done = False, 0
    else:
        if state.x.shape != (nx,) or state.exceed.shape != (p.nis_window,):
            raise ConfigurationError("track_chain: state is not from this chain and Params")
        ekf.x, ekf.P = np.array(state.x, dtype=float), np.array(state.P, dtype=float)
        exceed, diverged = np.array(state.exceed, dtype=bool), bool(state.diverged)
        n_done = state.n_samples
    ekf._I = np.eye(nx)
    bound = p.nis_factor * _chi2(dim_z, p.nis_probability)

    def hjac(x, h_H):
        return h_H[1]

    def hx(x, h_H):
        return h_H[0]

    def residual(a, b):
        y = a - b
        if heading:  # the heading pseudo-measurement is an angle (z = 0, h = ψ)
            y[6 * nu :] = np.pi - np.mod(np.pi - y[6 * nu :], 2.0 * np.pi)
        return y

    X = np.empty((n, nx))
    P_diag = np.empty((n, nx))
    nis = np.full(n, np.nan)
    rejected = np.zeros(n, dtype=bool)
    div = np.zeros(n, dtype=bool)
    with np.errstate(over="ignore", invalid="ignore"):
        for j in range(n):
            x_good, P_good = ekf.x.copy(), ekf.P.copy()
            ekf.predict()
            try:
                packs: list = []
                h, H = unit_measurement_jacobian(pb, ekf.x, packs)
                keep = np.concatenate([np.arange(i * k, i * k + 6) for i in range(nu)])
                h, H = h[keep], H[keep]
                z = z_imu[j]
                if heading:
                    hs, Hs = [], []
                    for (g_s, m_s), mm in zip(packs, mags, strict=True):
                        psi, dpsi = _heading(g_s, m_s, mm[j])
                        hs.append(psi)  # pseudo-measurement 0 = ψ(x) + w_h (as track)
                        Hs.append(dpsi)
                    h = np.r_[h, hs]
                    H = np.vstack([H, np.asarray(Hs)])
                    z = np.r_[z, np.zeros(nu)]
                ekf.update(z, hjac, hx, args=((h, H),), hx_args=((h, H),), residual=residual)
                ekf.P = 0.5 * (ekf.P + ekf.P.T)
                ekf.x[angle_idx] = np.pi - np.mod(np.pi - ekf.x[angle_idx], 2.0 * np.pi)
                nis_j = float(ekf.y @ ekf.SI @ ekf.y)
                ok = (
                    math.isfinite(float(ekf.x.sum() + ekf.P.sum()))
                    and math.isfinite(nis_j)
                    and _cholesky_min(ekf.P) > 0.0
                )
            except (ValueError, np.linalg.LinAlgError):
                ok = False
            if ok:
                nis[j] = nis_j
                exceed[(n_done + j) % p.nis_window] = nis_j > bound
            else:  # undo: keep the last good state (flagged)
                ekf.x, ekf.P = x_good, P_good
                rejected[j] = True
                diverged = True
            if exceed.mean() >= p.nis_fraction:
                diverged = True
            X[j] = ekf.x
            P_diag[j] = np.diag(ekf.P)
            div[j] = diverged
    values = X[:, 0::3]
    q_seg, q_sensor, joints = chain_outputs(pb, values)
    final = State(ekf.x.copy(), ekf.P.copy(), None, None, n_done + n, exceed, diverged)
    return ChainTrajectory(
        method="m4",
        dofs=model.chain.names,
        values=values,
        rates=X[:, 1::3],
        q_world_segment=q_seg,
        q_world_sensor=q_sensor,
        joints_m=joints,
        diagnostics=MappingProxyType(
            {"P_diag": P_diag, "nis": nis, "rejected": rejected, "diverged": div}
        ),
        final_state=final,
    )


register(
    MethodSpec(
        name="m4",
        label="4",
        description=(
            "Bleser et al.: EKF on the arm's joint angles (constant angular acceleration) with "
            "gyroscope, accelerometer and magnetometer-heading models along the kinematic "
            "chain, aided by an egocentric camera's wrist observations (paper Sec. 3.4)"
        ),
        track=track,
        params=Params,
        engines=ENGINES,
        presets=MappingProxyType({"paper": Params.paper, "authors_code": Params.authors_code}),
    )
)
