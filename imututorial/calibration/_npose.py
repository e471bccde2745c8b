"""The N- and T-pose: their statistics, the sensor-to-segment rotation, the N-pose conventions.

Private part of :mod:`imututorial.calibration`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from imututorial.arm import ArmCalibration
from imututorial.calibration._magnetic import MagCalibration
from imututorial.calibration._session import (
    ARM_SEGMENTS,
    Window,
    _check_side,
    _good_rows,
    _rows,
    _segment_rows,
)
from imututorial.errors import ConfigurationError
from imututorial.io.recording import Session

# The authors' N-pose rows (documented where the package re-exports it).
AUTHORS_NPOSE_WINDOW = slice(149, 300)


@dataclass(frozen=True, eq=False)
class NPoseStatistics:
    """Statistics of one unit over the N-pose rows (sensor frame; covariances with ddof = 1)."""

    acc_mean: np.ndarray
    mag_mean: np.ndarray
    gyro_mean: np.ndarray
    cov_acc: np.ndarray
    cov_mag: np.ndarray
    cov_gyro: np.ndarray
    n_samples: int

    @property
    def covariances(self) -> dict[str, np.ndarray]:
        """``{"acc", "mag", "gyro"}`` → (3, 3), the layout of ``ArmCalibration.cov_npose``."""
        return {"acc": self.cov_acc, "mag": self.cov_mag, "gyro": self.cov_gyro}


def npose_statistics(
    calibration_session: Session,
    limb: str,
    window: Window = None,
    mag_cal: MagCalibration | None = None,
    *,
    soft: bool = False,
    pose: str = "N",
) -> NPoseStatistics:
    """Mean and covariance of acc, mag (corrected by ``mag_cal``) and gyro over the N-pose.

    Parameters
    ----------
    window
        Sub-window of the N-pose rows (0-based positions *within* ``q.seg.N``); ``None`` = all.
        The authors used :data:`AUTHORS_NPOSE_WINDOW` (MATLAB ``150:300``).
    pose
        The segment of the session to use (``"T"`` gives the same statistics for the T-pose).

    Dropped rows are left out. Raises :class:`~imututorial.errors.DataFormatError` for a
    missing segment or unit.
    """
    rows = _segment_rows(calibration_session, pose)
    rows = rows[_rows(rows.size, window, f"npose_statistics({limb}, q.seg.{pose})")]
    s = _good_rows(calibration_session, limb, rows, f"q.seg.{pose}")
    if s.n_samples < 2:
        raise ConfigurationError(
            f"npose_statistics: {s.n_samples} usable row(s) of q.seg.{pose}; need at least 2"
        )
    mag = s.mag if mag_cal is None else mag_cal.apply(s.mag, soft=soft)
    return NPoseStatistics(
        s.acc.mean(axis=0),
        mag.mean(axis=0),
        s.gyro.mean(axis=0),
        np.cov(s.acc, rowvar=False),
        np.cov(mag, rowvar=False),
        np.cov(s.gyro, rowvar=False),
        s.n_samples,
    )


@dataclass(frozen=True, eq=False)
class NoiseSettings:
    """The noise statistics a method's noise rule starts from, per segment of one arm.

    The authors' rule (``CovMat = k · cov(N-pose data)``, matlab reference §2.2 and §3.7) makes
    a filter's measurement noise a function of the N-pose rest of the recording itself: these
    are the covariances ``{"acc", "mag", "gyro"}`` (3, 3) per segment, the layout of
    ``ArmCalibration.cov_npose``. A real user never needs this object: :func:`calibrate_arm`
    estimates the covariances from the session. A study that changes the data of one subject
    and wants only the data to change (the error budget, :mod:`imututorial.pipelines.budget`)
    estimates them once (:meth:`of` a baseline calibration) and passes them to every configuration
    (:meth:`apply`, ``imututorial.pipelines.reproduce.reproduce(..., noise=...)``).

    Attributes
    ----------
    covariances
        Segment → ``{"acc", "mag", "gyro"}`` → (3, 3).
    source
        Where they were estimated (session and N-pose rows), for the notes.
    """

    covariances: Mapping[str, Mapping[str, np.ndarray]]
    source: str = ""

    @classmethod
    def of(cls, calibration: ArmCalibration, source: str = "") -> NoiseSettings:
        """The N-pose covariances of ``calibration`` (copied, read-only)."""
        cov = {}
        for seg, c in calibration.cov_npose.items():
            blocks = {}
            for k in ("acc", "mag", "gyro"):
                a = np.array(c[k], dtype=float)
                a.setflags(write=False)
                blocks[k] = a
            cov[seg] = MappingProxyType(blocks)
        return cls(MappingProxyType(cov), source)

    def apply(self, calibration: ArmCalibration) -> ArmCalibration:
        """``calibration`` with these covariances instead of its own.

        Every segment of ``calibration`` must be in :attr:`covariances` (a segment the
        baseline did not calibrate has no settings to reuse: a
        :class:`~imututorial.errors.ConfigurationError`); extra segments are ignored.
        """
        missing = [s for s in calibration.cov_npose if s not in self.covariances]
        if missing:
            raise ConfigurationError(
                f"noise settings{' of ' + self.source if self.source else ''}: no covariances "
                f"of segment(s) {missing}; they have {list(self.covariances)}"
            )
        cov = {s: self.covariances[s] for s in calibration.cov_npose}
        return dataclasses.replace(calibration, cov_npose=MappingProxyType(cov))

    def equals(self, other: NoiseSettings) -> bool:
        """The same segments and bit-identical covariances."""
        if set(self.covariances) != set(other.covariances):
            return False
        return all(
            np.array_equal(self.covariances[s][k], other.covariances[s][k])
            for s in self.covariances
            for k in ("acc", "mag", "gyro")
        )


# ------------------------------------------------------------------------- sensor to segment
#: Segments whose frame rotates about the forward axis between N- and T-pose (abduction).
_ABDUCTING = ("upper_arm", "forearm", "shoulder")


def sensor_to_segment(
    g_npose: np.ndarray,
    g_tpose: np.ndarray,
    side: str,
    segment: str = "upper_arm",
    *,
    min_angle_deg: float = 10.0,
) -> np.ndarray:
    """Sensor-to-segment rotation ``R_segment_sensor`` (3, 3) from N- and T-pose gravity.

    Segment frames (the twin's, and the book's): in the N-pose x points forward, y to the
    subject's left, z up, for every segment; in the T-pose the arm is abducted about the
    forward axis (the left arm by +90° about +x, the right arm about −x; the shoulder girdle
    follows by a smaller angle). ``g_npose``, ``g_tpose`` are the mean accelerometer readings
    (specific force: pointing *up*) in the sensor frame.

    TRIAD-like construction, in sensor coordinates:

    * ``z = ĝ_N`` (the segment's z is vertical in the N-pose);
    * abduction is a rotation about x, so ``ĝ_N`` and ``ĝ_T`` both lie in the segment's y-z
      plane and their cross product is along ±x. With u_T = (0, s sin θ, cos θ) in segment
      coordinates (s = +1 left, −1 right), ``x = s · (ĝ_T × ĝ_N) / ‖·‖``, whatever the
      abduction angle θ (so 90° need not be exact, and the twin's scapulohumeral rhythm,
      which abducts the arm further, does not matter);
    * ``y = z × x``.

    The columns (x, y, z) form ``R_sensor_segment``; its transpose maps sensor to segment
    coordinates: ``v_segment = R_segment_sensor @ v_sensor``.

    Raises
    ------
    ConfigurationError
        Unknown side or segment, or ĝ_N and ĝ_T less than ``min_angle_deg`` apart (the segment
        did not rotate between the poses, e.g. trunk or head).
    """
    _check_side(side)
    if segment not in _ABDUCTING:
        raise ConfigurationError(
            f"sensor_to_segment: segment {segment!r} does not abduct in the T-pose; "
            f"supported: {', '.join(_ABDUCTING)}"
        )
    gn = np.asarray(g_npose, dtype=float).reshape(3)
    gt = np.asarray(g_tpose, dtype=float).reshape(3)
    for name, g in (("g_npose", gn), ("g_tpose", gt)):
        if not np.isfinite(g).all() or np.linalg.norm(g) == 0:
            raise ConfigurationError(f"sensor_to_segment: {name} must be a finite non-zero vector")
    z = gn / np.linalg.norm(gn)
    t = gt / np.linalg.norm(gt)
    c = np.cross(t, z)
    angle = np.degrees(np.arctan2(np.linalg.norm(c), t @ z))
    if angle < min_angle_deg:
        raise ConfigurationError(
            f"sensor_to_segment: N- and T-pose gravity only {angle:.2f}° apart "
            f"(< {min_angle_deg}°): the {segment} did not rotate between the poses"
        )
    s = 1.0 if side == "L" else -1.0
    x = s * c / np.linalg.norm(c)
    y = np.cross(z, x)
    return np.vstack([x, y, z])


# How the subject stood in the calibration session (documented where the package re-exports it).
NPOSE_CONVENTIONS: tuple[str, ...] = ("palms_to_thighs", "authors")


def npose_convention_rotation(
    R_segment_sensor: np.ndarray, side: str, segment: str, convention: str
) -> np.ndarray:
    """Rotation ``A`` (3, 3, sensor frame) taking a unit's N-pose readings of world vectors
    (gravity, Earth field) to those of the zero posture (palms to the thighs).

    Under ``"authors"`` the forearm stands in the N-pose supinated by 90° about the vertical
    relative to the zero posture (palm forward instead of medial: ``Rz(+90°)`` for the left
    arm, ``Rz(−90°)`` for the right, in the segment frame whose z is vertical in the N-pose),
    so a reading ``u`` becomes ``A u`` with ``A = Mᵀ Rz(±90°) M``, ``M = R_segment_sensor``.
    Gravity (along the axis) is unchanged. Every other case gives the identity. The T-pose is
    the same in both conventions (palms down), so :func:`sensor_to_segment` needs no change.
    """
    _check_side(side)
    if convention not in NPOSE_CONVENTIONS:
        raise ConfigurationError(
            f"npose_convention must be one of {NPOSE_CONVENTIONS}, not {convention!r}"
        )
    if convention == "palms_to_thighs" or segment != "forearm":
        return np.eye(3)
    M = np.asarray(R_segment_sensor, dtype=float)
    a = np.pi / 2 if side == "L" else -np.pi / 2
    c, s_ = np.cos(a), np.sin(a)
    Rz = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    return M.T @ Rz @ M


def npose_heading_difference(calibration: ArmCalibration) -> float:
    """Angle (deg, about the vertical) between the upper arm's and the forearm's N-pose Earth
    field, each in its segment frame: ``atan2`` of the horizontal parts of
    ``R_segment_sensor @ m_npose``.

    In the zero posture both segment frames coincide, so the two fields agree and the angle is
    near 0 when the N-pose vectors are those of the zero posture, i.e. when ``npose_convention``
    matches how the subject stood; about ±90° points to the other convention (the forearm
    turned by 90° about the vertical). Errors of the magnetometer calibration (a unit that
    hardly rotated) and magnetic disturbance add to it.
    """
    for seg in ARM_SEGMENTS:
        if seg not in calibration.R_segment_sensor or seg not in calibration.m_npose:
            raise ConfigurationError(
                f"npose_heading_difference needs R_segment_sensor and m_npose of {seg!r}"
            )
    a = np.asarray(calibration.R_segment_sensor["upper_arm"]) @ calibration.m_npose["upper_arm"]
    b = np.asarray(calibration.R_segment_sensor["forearm"]) @ calibration.m_npose["forearm"]
    return float(np.degrees(np.arctan2(a[0] * b[1] - a[1] * b[0], a[0] * b[0] + a[1] * b[1])))
