"""The calibration step shared by the tracking methods: what the units tell before the runs.

From three sessions (the layout of the authors' data and of the digital twin):

* the **static** table recording (UpS1 / TwinS1): the global reference vectors ``g_ref``,
  ``m_ref`` of the reference unit (the authors' ``statref``: the cam_imu frame as it lay on the
  table is the "world" of methods 1-3), and the gyroscope bias at rest;
* the **calibration** session (UpS4 / TwinS4): the N-pose statistics (mean accelerometer and
  magnetometer per segment, the noise covariances) and, with the T-pose, the sensor-to-segment
  rotation;
* the **analysis** session (UpS10 / TwinS10): the magnetometer ellipsoid fit per unit (the
  authors fitted every unit on all non-zero magnetometer rows of the whole file and used only
  the centre, the hard-iron offset).

:func:`calibrate_arm` does all of it and returns the
:class:`~imututorial.methods.base.ArmCalibration` that every method gets; :func:`arm_input`
cuts one run into an :class:`~imututorial.methods.base.ArmInput`.

Frames: every vector is in the sensor frame of its unit. The accelerometer reads specific force
(+g along the upward axis at rest), so ``g_npose`` points *up* in each unit's frame.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np

from imututorial.arm import ArmCalibration, ArmInput, SegmentSignals
from imututorial.conventions import DT
from imututorial.errors import ConfigurationError, DataFormatError, FallbackWarning
from imututorial.io.recording import ImuStream, Session

__all__ = [
    "ARM_SEGMENTS",
    "AUTHORS_NPOSE_WINDOW",
    "NPOSE_CONVENTIONS",
    "HingeAxes",
    "MagCalibration",
    "NPoseStatistics",
    "NoiseSettings",
    "arm_input",
    "calibrate_arm",
    "detect_rest",
    "fit_ellipsoid",
    "fit_offset",
    "gyro_bias_at_rest",
    "hinge_axes",
    "npose_convention_rotation",
    "npose_heading_difference",
    "npose_statistics",
    "segment_units",
    "sensor_to_segment",
    "sensor_to_segment_from_axis",
    "static_reference",
    "unit_in_npose_frame",
]

#: The two segments every method tracks.
ARM_SEGMENTS: tuple[str, ...] = ("upper_arm", "forearm")
#: The authors' ``par.nidxs = 150:300`` (MATLAB, into the N segment of UpS4) as 0-based rows of
#: the N-pose (their L_SA run used ``1:50`` instead).
AUTHORS_NPOSE_WINDOW = slice(149, 300)

Window = slice | np.ndarray | Sequence[int] | None


def segment_units(side: str) -> dict[str, str]:
    """Segment name → unit (limb name in the session) for one arm.

    ``upper_arm``, ``forearm``, ``shoulder`` are the arm's units; ``trunk`` and ``head``
    (``cam_imu``) are shared by both arms.
    """
    _check_side(side)
    return {
        "upper_arm": f"{side}_upper_arm",
        "forearm": f"{side}_lower_arm",
        "shoulder": f"{side}_Shoulder",
        "trunk": "Trunk",
        "head": "cam_imu",
    }


def _check_side(side: str) -> None:
    if side not in ("L", "R"):
        raise ConfigurationError(f"side must be 'L' or 'R', got {side!r}")


# ------------------------------------------------------------------------- magnetometer
@dataclass(frozen=True, eq=False)
class MagCalibration:
    """A magnetometer calibration: hard-iron offset and soft-iron correction.

    Model of the readings: ``m = S h + offset`` with ``h`` the field (constant norm) and ``S``
    symmetric positive definite. The corrected reading is

    * ``soft_iron @ (m - offset)`` (``apply(m, soft=True)``), where ``soft_iron`` = ``S⁻¹`` scaled
      to determinant 1, so the readings land on a sphere of ``radius`` (the geometric mean of the
      ellipsoid's semi-axes, i.e. the units are kept);
    * ``m - offset`` (``apply(m, soft=False)``): what the authors used.

    Attributes
    ----------
    offset : (3,)
        Ellipsoid centre, magnetometer units.
    soft_iron : (3, 3)
        Symmetric correction matrix, det = 1 (identity: no soft iron).
    radius
        Field norm after the correction.
    radii : (3,)
        The ellipsoid's semi-axes (ascending).
    n_samples
        Rows the fit used.
    residual
        RMS of ``(|corrected| - radius) / radius`` over those rows.
    determined
        False for :meth:`identity` placeholders (a unit whose data did not determine an
        ellipsoid); ``note`` says why.
    """

    offset: np.ndarray
    soft_iron: np.ndarray
    radius: float
    radii: np.ndarray = None  # type: ignore[assignment]
    n_samples: int = 0
    residual: float = float("nan")
    determined: bool = True
    note: str = ""

    @property
    def distortion(self) -> np.ndarray:
        """``S`` (det 1) of the model ``m = S h + offset``: the inverse of ``soft_iron``."""
        return np.linalg.inv(self.soft_iron)

    @classmethod
    def identity(cls, note: str = "", radius: float = float("nan")) -> MagCalibration:
        """No correction (zero offset, identity soft iron), marked ``determined=False``."""
        return cls(np.zeros(3), np.eye(3), radius, np.full(3, radius), 0, float("nan"), False, note)

    def apply(self, mag: np.ndarray, soft: bool = True) -> np.ndarray:
        """Corrected readings (n, 3) (or (3,)): offset removed, and soft iron if ``soft``."""
        m = np.asarray(mag, dtype=float) - self.offset
        if soft:
            m = m @ self.soft_iron.T
        return m


def fit_ellipsoid(
    mag: np.ndarray,
    *,
    min_samples: int = 50,
    min_spread: float = 0.1,
    max_axis_ratio: float = 2.0,
    max_residual: float = 0.05,
) -> MagCalibration:
    """General algebraic least-squares ellipsoid through magnetometer readings.

    Solves ``A x² + B y² + C z² + 2D xy + 2E xz + 2F yz + 2G x + 2H y + 2I z = 1`` in the least-
    squares sense (the authors' ``ellipsoid_fit``), on data centred and scaled first for
    conditioning. Centre = ``−A₃₃⁻¹ [G H I]ᵀ`` with ``A₃₃ = [[A D E], [D B F], [E F C]]``.
    Rows that are all zero (dropped samples) are ignored.

    Parameters
    ----------
    min_samples
        Fewer usable rows is an error.
    min_spread
        The readings must not lie near a plane or a line: the smallest standard deviation of
        the centred readings along a principal axis must be at least ``min_spread`` times the
        largest. A unit that rotated about a single axis traces a circle (planar), one that
        did not move a point; neither determines an ellipsoid.
    max_axis_ratio
        The fitted ellipsoid's longest/shortest semi-axis may not exceed this (soft iron of real
        units is a few %; a larger ratio means the fit is not determined by the data).
    max_residual
        Largest RMS relative deviation of the corrected norm from ``radius``. A unit at rest
        gives a ball of noise that a small "ellipsoid" fits with a large residual.

    Raises
    ------
    ConfigurationError
        Not (n, 3) finite data, too few rows, degenerate motion, or the fitted quadric is not a
        plausible ellipsoid. The message says which.
    """
    m = np.asarray(mag, dtype=float)
    if m.ndim != 2 or m.shape[1] != 3:
        raise ConfigurationError(f"fit_ellipsoid: expected (n, 3) readings, got shape {m.shape}")
    if not np.isfinite(m).all():
        raise ConfigurationError("fit_ellipsoid: the readings contain NaN or Inf")
    m = m[np.any(m != 0, axis=1)]
    n = m.shape[0]
    if n < max(min_samples, 9):
        raise ConfigurationError(
            f"fit_ellipsoid: {n} non-zero readings, need at least {max(min_samples, 9)} "
            "to determine the 9 ellipsoid parameters"
        )
    mu = m.mean(axis=0)
    d = m - mu
    scale = float(np.sqrt((d**2).sum(axis=1).mean()))
    if scale <= 1e-9 * max(1.0, float(np.linalg.norm(mu))):
        raise ConfigurationError(
            "fit_ellipsoid: all readings are identical (the unit did not move)"
        )
    x = d / scale
    spread = np.sqrt(np.clip(np.linalg.eigvalsh(np.cov(x, rowvar=False)), 0, None))
    ratio = spread[0] / spread[-1]
    if ratio < min_spread:
        shape = "linear" if spread[1] < min_spread * spread[-1] else "planar"
        raise ConfigurationError(
            f"fit_ellipsoid: the readings are nearly {shape} "
            f"(principal spread ratio {ratio:.3g} < {min_spread}): the unit did not rotate "
            "about enough axes during the recording for an ellipsoid to be determined"
        )
    X, Y, Z = x.T
    D = np.column_stack([X * X, Y * Y, Z * Z, 2 * X * Y, 2 * X * Z, 2 * Y * Z, 2 * X, 2 * Y, 2 * Z])
    sv = np.linalg.svd(D, compute_uv=False)
    if sv[-1] <= 1e-10 * sv[0]:
        raise ConfigurationError(
            "fit_ellipsoid: the design matrix is rank deficient (degenerate motion)"
        )
    v, *_ = np.linalg.lstsq(D, np.ones(n), rcond=None)
    A33 = np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]])
    try:
        c_n = -np.linalg.solve(A33, v[6:9])
    except np.linalg.LinAlgError as exc:
        raise ConfigurationError(
            "fit_ellipsoid: singular quadric: the readings do not determine an ellipsoid"
        ) from exc
    k = 1.0 + c_n @ A33 @ c_n
    M = A33 / k  # (x - c)ᵀ M (x - c) = 1 in the scaled coordinates
    lam, V = np.linalg.eigh(M)
    if not np.all(lam > 0):
        raise ConfigurationError(
            "fit_ellipsoid: the fitted quadric is not an ellipsoid (eigenvalues "
            f"{np.array2string(lam, precision=3)}): the readings do not determine one"
        )
    radii = scale / np.sqrt(lam)  # physical semi-axes, descending with ascending lam
    radii_sorted = np.sort(radii)
    if radii_sorted[-1] / radii_sorted[0] > max_axis_ratio:
        axes = np.array2string(radii_sorted, precision=3)
        raise ConfigurationError(
            f"fit_ellipsoid: implausible ellipsoid (semi-axes {axes}, "
            f"ratio > {max_axis_ratio}): the readings do not determine it"
        )
    offset = mu + scale * c_n
    radius = float(np.prod(radii) ** (1.0 / 3.0))
    # M_phys = M / scale², soft_iron = radius · M_phys^{1/2}  (symmetric, det 1)
    W = radius * (V * (np.sqrt(lam) / scale)) @ V.T
    W = (W + W.T) / 2
    corrected = (m - offset) @ W.T
    resid = float(np.sqrt(np.mean((np.linalg.norm(corrected, axis=1) / radius - 1.0) ** 2)))
    if resid > max_residual:
        raise ConfigurationError(
            f"fit_ellipsoid: the readings are far from the fitted ellipsoid (RMS relative "
            f"residual {resid:.3g} > {max_residual}, radius {radius:.3g}): noise around a "
            "fixed reading, or a varying field; no ellipsoid is determined"
        )
    return MagCalibration(offset, W, radius, radii_sorted, n, resid, True, "")


def fit_offset(mag: np.ndarray, *, min_samples: int = 50) -> MagCalibration:
    """The authors' magnetometer calibration: the centre of the algebraic ellipsoid, only.

    ``main.m`` fits the general ellipsoid of :func:`fit_ellipsoid` to every non-zero row and
    subtracts its centre, without any plausibility check and without the soft iron. This is
    the fallback of :func:`calibrate_arm` when :func:`fit_ellipsoid` rejects the data. The
    centre is accepted only if the quadric is an ellipsoid (positive definite) and the
    corrected norms vary relatively no more than the raw ones (a centre that makes the field
    norm *less* constant is worse than no correction); otherwise
    :class:`~imututorial.errors.ConfigurationError`.

    Caveat: along a direction the readings hardly span (a unit that rotated about one axis
    traces a circle), the centre is not determined by the data; the returned offset may be
    off along it although the norms look constant. ``note`` records that it is offset-only.

    Returns
    -------
    MagCalibration
        ``soft_iron`` = identity, ``radius`` = mean corrected norm, ``residual`` = RMS
        relative deviation of the corrected norm, ``radii`` = the fitted quadric's semi-axes.
    """
    m = np.asarray(mag, dtype=float)
    if m.ndim != 2 or m.shape[1] != 3 or not np.isfinite(m).all():
        raise ConfigurationError(f"fit_offset: expected finite (n, 3) readings, got {m.shape}")
    m = m[np.any(m != 0, axis=1)]
    n = m.shape[0]
    if n < max(min_samples, 9):
        raise ConfigurationError(f"fit_offset: {n} non-zero readings, need {max(min_samples, 9)}")
    mu = m.mean(axis=0)
    d = m - mu
    scale = float(np.sqrt((d**2).sum(axis=1).mean()))
    if scale <= 1e-9 * max(1.0, float(np.linalg.norm(mu))):
        raise ConfigurationError("fit_offset: all readings are identical (the unit did not move)")
    X, Y, Z = (d / scale).T
    D = np.column_stack([X * X, Y * Y, Z * Z, 2 * X * Y, 2 * X * Z, 2 * Y * Z, 2 * X, 2 * Y, 2 * Z])
    v, *_ = np.linalg.lstsq(D, np.ones(n), rcond=None)
    A33 = np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]])
    try:
        c_n = -np.linalg.solve(A33, v[6:9])
    except np.linalg.LinAlgError as exc:
        raise ConfigurationError("fit_offset: singular quadric, no centre") from exc
    k = 1.0 + c_n @ A33 @ c_n
    lam = np.linalg.eigvalsh(A33 / k)
    if not np.all(lam > 0):
        raise ConfigurationError(
            "fit_offset: the fitted quadric is not an ellipsoid (eigenvalues "
            f"{np.array2string(lam, precision=3)}): it has no meaningful centre"
        )
    offset = mu + scale * c_n

    def spread(x: np.ndarray) -> float:
        r = np.linalg.norm(x, axis=1)
        return float(np.sqrt(np.mean((r / r.mean() - 1.0) ** 2)))

    resid, raw = spread(m - offset), spread(m)
    if resid > raw:
        raise ConfigurationError(
            f"fit_offset: the centre makes the field norm less constant than no correction "
            f"(relative RMS {resid:.3g} > {raw:.3g} raw): it is not determined by the data"
        )
    radius = float(np.linalg.norm(m - offset, axis=1).mean())
    radii = np.sort(scale / np.sqrt(lam))
    return MagCalibration(offset, np.eye(3), radius, radii, n, resid, True, "offset only")


# ------------------------------------------------------------------------- rest, gyro bias
def _rows(n: int, window: Window, what: str) -> np.ndarray:
    idx = np.arange(n)
    if window is not None:
        try:
            idx = idx[window]
        except IndexError as exc:
            raise ConfigurationError(f"{what}: window {window!r} outside 0..{n - 1}") from exc
    idx = np.atleast_1d(idx)
    if idx.size == 0:
        raise ConfigurationError(f"{what}: window {window!r} selects no row of {n}")
    return idx


def gyro_bias_at_rest(gyro: np.ndarray, *, window: Window = None) -> np.ndarray:
    """Mean gyroscope reading (3,) rad/s over ``window`` (rows, slice or mask; all if None).

    The unit must be at rest there (see :func:`detect_rest`); the mean is then the bias.
    """
    g = np.asarray(gyro, dtype=float)
    if g.ndim != 2 or g.shape[1] != 3:
        raise ConfigurationError(f"gyro_bias_at_rest: expected (n, 3), got shape {g.shape}")
    return g[_rows(g.shape[0], window, "gyro_bias_at_rest")].mean(axis=0)


def detect_rest(
    gyro: np.ndarray,
    acc: np.ndarray,
    *,
    dt: float = DT,
    window_s: float = 0.5,
    gyro_threshold: float = 0.05,
    acc_threshold: float = 0.15,
) -> np.ndarray:
    """Rows (n,) bool where the unit is at rest.

    At rest = over a centred moving window of ``window_s`` the mean gyro norm (bias included)
    stays below ``gyro_threshold`` (rad/s) and the standard deviation of the accelerometer
    norm below ``acc_threshold`` (m/s²).
    """
    from scipy.ndimage import uniform_filter1d

    g = np.linalg.norm(np.asarray(gyro, dtype=float), axis=1)
    a = np.linalg.norm(np.asarray(acc, dtype=float), axis=1)
    if g.shape != a.shape:
        raise ConfigurationError("detect_rest: gyro and acc need the same number of rows")
    w = max(1, round(window_s / dt))
    g_mean = uniform_filter1d(g, w, mode="nearest")
    a_mean = uniform_filter1d(a, w, mode="nearest")
    a_var = uniform_filter1d(a * a, w, mode="nearest") - a_mean**2
    return (g_mean < gyro_threshold) & (np.sqrt(np.clip(a_var, 0, None)) < acc_threshold)


# ------------------------------------------------------------------------- session helpers
def _stream(session: Session, limb: str) -> ImuStream:
    if limb not in session.imu:
        raise DataFormatError(
            session.path,
            f"q.imu.{limb}",
            f"no such unit in the session (have: {', '.join(session.imu)})",
        )
    return session.imu[limb]


def _segment_rows(session: Session, name: str) -> np.ndarray:
    if name not in session.segments:
        have = ", ".join(session.segments) or "none"
        raise DataFormatError(
            session.path, f"q.seg.{name}", f"no such segment (the file has: {have})"
        )
    return np.asarray(session.segments[name])


def _good_rows(session: Session, limb: str, rows: np.ndarray, what: str) -> ImuStream:
    s = _stream(session, limb)
    sub = s.select(rows)
    ok = ~sub.dropped & np.any(sub.acc != 0, axis=1)
    if not ok.any():
        raise DataFormatError(
            session.path, f"q.imu.{limb}", f"{what}: every selected row is a drop"
        )
    return sub.select(ok)


def static_reference(
    static_session: Session,
    unit: str = "cam_imu",
    mag_cal: MagCalibration | None = None,
    *,
    soft: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """The authors' ``statref``: mean accelerometer and magnetometer of ``unit`` on the table.

    Returns ``(g_ref (3,) m/s², m_ref (3,))`` in that unit's frame, averaged over every row of the
    static session except dropped ones; ``m_ref`` is corrected by ``mag_cal`` (offset only unless
    ``soft``) when given.
    """
    s = _good_rows(static_session, unit, np.arange(static_session.n_samples), "static_reference")
    g = s.acc.mean(axis=0)
    m = s.mag.mean(axis=0)
    if mag_cal is not None:
        m = mag_cal.apply(m, soft=soft)
    return g, m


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


#: How the subject stood in the calibration session. ``"palms_to_thighs"`` (the twin's and the
#: book's): N-pose with the palms facing the thighs, T-pose = pure abduction, the forearm does
#: not rotate about its long axis between the poses. ``"authors"`` (``pepmodel.m``: assumed
#: configurations N = (0, 0, 0, 0, −π/2), T = (π/2, 0, 0, 0, 0)): palms forward in the N-pose,
#: down in the T-pose, i.e. the forearm pronates by 90° between N and T.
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


def _fallback(msg: str) -> None:
    warnings.warn(msg, FallbackWarning, stacklevel=3)


def _fit_arm_unit(session: Session, limb: str) -> MagCalibration:
    """An arm unit's magnetometer: the checked ellipsoid, else the authors' offset-only
    centre (warning), else no correction (warning)."""
    s = _stream(session, limb)
    mag = s.mag[~s.dropped]
    try:
        return fit_ellipsoid(mag)
    except ConfigurationError as exc:
        first = str(exc)
    where = f"magnetometer of {limb} in {session.path.name}"
    try:
        cal = fit_offset(mag)
    except ConfigurationError as exc:
        _fallback(
            f"{where}: {first}; the authors' offset-only fit failed too ({exc}); "
            "no magnetometer correction is applied"
        )
        return MagCalibration.identity(f"not determined by {session.path.name}: {first}; {exc}")
    _fallback(
        f"{where}: {first}; falling back to the authors' offset-only fit (offset "
        f"{np.array2string(cal.offset, precision=2)}, no soft iron; along directions the "
        "readings hardly span the offset is not determined)"
    )
    return dataclasses.replace(cal, note=f"offset only (authors' rule): {first}")


# ------------------------------------------------------------------------- the whole step
def _fit_unit(session: Session, limb: str) -> MagCalibration:
    s = _stream(session, limb)
    return fit_ellipsoid(s.mag[~s.dropped])


def calibrate_arm(
    static: Session,
    calibration: Session,
    analysis: Session | None,
    side: str,
    *,
    la_mm: float = 280.0,
    lf_mm: float = 265.0,
    npose_window: Window = None,
    soft_iron: bool = False,
    segments: Sequence[str] = ARM_SEGMENTS,
    reference_unit: str = "cam_imu",
    mag_calibration: Mapping[str, MagCalibration] | None = None,
    gyro_bias_from: str = "static",
    tpose: bool = True,
    npose_convention: str = "palms_to_thighs",
    R_segment_sensor: Mapping[str, np.ndarray] | None = None,
) -> ArmCalibration:
    """Everything the methods need for one arm.

    Parameters
    ----------
    static, calibration, analysis
        The table recording, the N/T-pose session, the session whose magnetometer rows fit the
        ellipsoids (the authors: the whole analysis file). ``analysis=None``: fit on the
        calibration session (it rarely spans enough orientations: the arm only abducts).
    side
        ``"L"`` or ``"R"``.
    la_mm, lf_mm
        The subject's upper-arm and forearm lengths in mm, as measured on the subject
        (:func:`imututorial.pipelines.reproduce.session_lengths` gives a data set's: its
        ``lengths.csv``,
        :mod:`imututorial.io.lengths`). The defaults are the authors' subject's 280, 265 mm.
    npose_window
        Sub-window of the N-pose rows (see :func:`npose_statistics`); ``None`` = all of them,
        :data:`AUTHORS_NPOSE_WINDOW` = the authors' 150:300.
    soft_iron
        Also remove the fitted soft iron (the authors: offset only).
    segments
        Segments to calibrate; the default two are what methods 1-3 use; ``"shoulder"``,
        ``"trunk"``, ``"head"`` may be added.
    reference_unit
        The unit whose table readings define ``g_ref``, ``m_ref``.
    mag_calibration
        Precomputed calibrations by unit (limb name); units not in it are fitted.
    gyro_bias_from
        ``"static"`` (mean gyro on the table, the authors' unused ``Indata.wav``) or
        ``"npose"`` (mean gyro over the N-pose window).
    tpose
        Compute ``R_segment_sensor`` from the N- and T-pose (arm segments and shoulder).
    R_segment_sensor
        User-supplied sensor → segment rotations (3, 3) by segment, used instead of the T-pose
        ones (e.g. measured on the subject, the ``placement`` of a chain description,
        :attr:`imututorial.io.chain.Segment.R_segment_sensor`, or
        :func:`sensor_to_segment_from_axis` with a hinge axis from :func:`hinge_axes`).
        Checked to be rotations; segments not in it follow ``tpose``.
    npose_convention
        How the subject stood (:data:`NPOSE_CONVENTIONS`). ``"authors"`` (palms forward in
        the N-pose, the forearm pronating by 90° into the T-pose, as ``pepmodel.m`` assumes):
        the forearm's N-pose vectors ``g_npose``, ``m_npose`` are rotated into the zero posture
        (:func:`npose_convention_rotation`), so every method gets the N-pose vectors of the
        posture its model starts from (palms to the thighs); covariances and gyro bias are
        properties of the unit and are not rotated. Needs ``tpose=True``.

    Magnetometer fits (every unit of the arm, the trunk, the head and the reference unit): for
    the upper-arm and forearm units :func:`fit_ellipsoid`; when its plausibility checks reject
    the data (a unit that hardly rotated in the session, e.g. the upper arm of an elbow-only
    session) a :class:`~imututorial.errors.FallbackWarning` is issued and the authors'
    offset-only centre (:func:`fit_offset`) is used, or, if that centre makes the field norm
    less constant than the raw readings, no correction. The shoulder, trunk, head and
    reference units rarely move enough (the head hardly rotates in a session of arm
    movements): when their fit is not determined they get :meth:`MagCalibration.identity`
    (``determined=False``, ``note`` = the reason), i.e. no correction.

    Optional segments (``shoulder``, ``trunk``, ``head``) whose N-pose statistics or
    sensor-to-segment rotation cannot be computed (e.g. a shoulder-girdle unit that does not
    rotate between N and T) are dropped with a :class:`~imututorial.errors.FallbackWarning`:
    they are absent from ``units`` and every per-segment field, and the methods run without
    them (method 5 falls back to its 5-DoF model). The arm segments must calibrate.
    """
    _check_side(side)
    if gyro_bias_from not in ("static", "npose"):
        raise ConfigurationError(
            f"gyro_bias_from must be 'static' or 'npose', not {gyro_bias_from!r}"
        )
    if la_mm <= 0 or lf_mm <= 0:
        raise ConfigurationError("segment lengths must be positive (mm)")
    if npose_convention not in NPOSE_CONVENTIONS:
        raise ConfigurationError(
            f"npose_convention must be one of {NPOSE_CONVENTIONS}, not {npose_convention!r}"
        )
    if npose_convention != "palms_to_thighs" and not tpose:
        raise ConfigurationError(
            f"npose_convention={npose_convention!r} needs tpose=True (the forearm's axes)"
        )
    all_units = segment_units(side)
    unknown = [s for s in segments if s not in all_units]
    if unknown:
        raise ConfigurationError(f"unknown segment(s) {unknown}; known: {list(all_units)}")
    missing_arm = [s for s in ARM_SEGMENTS if s not in segments]
    if missing_arm:
        raise ConfigurationError(f"calibrate_arm needs the segments {list(ARM_SEGMENTS)}")
    given_R = {}
    for seg, M in (R_segment_sensor or {}).items():
        if seg not in segments:
            raise ConfigurationError(
                f"R_segment_sensor[{seg!r}]: not a calibrated segment ({list(segments)})"
            )
        M = np.asarray(M, dtype=float)
        ok = M.shape == (3, 3) and bool(np.isfinite(M).all())
        if not ok or not np.allclose(M @ M.T, np.eye(3), atol=1e-6) or np.linalg.det(M) < 0:
            raise ConfigurationError(
                f"R_segment_sensor[{seg!r}]: expected a 3×3 rotation matrix, got {M.tolist()}"
            )
        given_R[seg] = M
    fit_session = analysis if analysis is not None else calibration
    given = dict(mag_calibration or {})
    units = {seg: all_units[seg] for seg in segments}
    # magnetometer: every mapped unit present in the session, plus the reference unit
    mags: dict[str, MagCalibration] = {}
    wanted = dict.fromkeys([*units.values(), reference_unit, *all_units.values()])
    for limb in wanted:
        if limb in given:
            mags[limb] = given[limb]
            continue
        if limb not in fit_session.imu:
            if limb in units.values() or limb == reference_unit:
                _stream(fit_session, limb)  # raises DataFormatError naming the unit
            continue
        if limb in (all_units["upper_arm"], all_units["forearm"]):
            mags[limb] = _fit_arm_unit(fit_session, limb)
            continue
        try:
            mags[limb] = _fit_unit(fit_session, limb)
        except ConfigurationError as exc:
            mags[limb] = MagCalibration.identity(
                f"not determined by {fit_session.path.name}: {exc}"
            )
    g_ref, m_ref = static_reference(static, reference_unit, mags[reference_unit], soft=soft_iron)
    g_np, m_np, cov, bias, R = {}, {}, {}, {}, {}
    for seg, limb in list(units.items()):
        try:
            st = npose_statistics(calibration, limb, npose_window, mags[limb], soft=soft_iron)
            if gyro_bias_from == "npose":
                b = st.gyro_mean
            else:
                s = _good_rows(static, limb, np.arange(static.n_samples), "gyro bias")
                b = gyro_bias_at_rest(s.gyro)
            if seg in given_R:
                R[seg] = given_R[seg]
            elif tpose and seg in _ABDUCTING:
                tt = npose_statistics(calibration, limb, None, None, pose="T")
                R[seg] = sensor_to_segment(st.acc_mean, tt.acc_mean, side, seg)
        except (ConfigurationError, DataFormatError) as exc:
            if seg in ARM_SEGMENTS:
                raise
            R.pop(seg, None)
            del units[seg]
            _fallback(
                f"{calibration.path.name}: the optional {seg} unit {limb} is dropped, its "
                f"calibration failed ({exc}); the methods run without it"
            )
            continue
        A = npose_convention_rotation(R.get(seg, np.eye(3)), side, seg, npose_convention)
        g_np[seg] = A @ st.acc_mean
        m_np[seg] = A @ st.mag_mean
        cov[seg] = MappingProxyType(st.covariances)
        bias[seg] = b
    out = ArmCalibration(
        side=side,
        upper_arm_length_mm=float(la_mm),
        forearm_length_mm=float(lf_mm),
        g_npose=MappingProxyType(g_np),
        m_npose=MappingProxyType(m_np),
        g_ref=g_ref,
        m_ref=m_ref,
        cov_npose=MappingProxyType(cov),
        gyro_bias=MappingProxyType(bias),
        R_segment_sensor=MappingProxyType(R),
        mag_calibration=MappingProxyType(mags),
        mag_soft_iron=bool(soft_iron),
        reference_unit=reference_unit,
        units=MappingProxyType(units),
        npose_window=npose_window,
    )
    if tpose:
        psi = npose_heading_difference(out)
        if abs(psi) > 45.0:
            _fallback(
                f"{calibration.path.name}: in the N-pose the {side} forearm's Earth field is "
                f"turned by {psi:.0f}° about the vertical from the upper arm's (near 0 "
                f"expected): the subject's N-pose may not be npose_convention="
                f"{npose_convention!r} (about ±90° points to the other convention), or a "
                "magnetometer calibration is off"
            )
    return out


def arm_input(
    session: Session,
    run: str,
    calibration: ArmCalibration,
    *,
    segments: Sequence[str] = ARM_SEGMENTS,
    dt: float = DT,
) -> ArmInput:
    """One run of one arm as a method's input.

    The drops of each unit's stream are repaired over the whole session (previous row, the
    authors' ``AugDataSetup``; repairing the whole stream first also covers a run whose first
    row is a drop), then rows ``q.seg.<run>`` are cut and the magnetometer calibration of the
    unit is applied (offset; soft iron too if ``calibration.mag_soft_iron``). Segments map to
    units by :func:`segment_units` (``upper_arm`` → ``<side>_upper_arm``, ``forearm`` →
    ``<side>_lower_arm``, ``shoulder`` → ``<side>_Shoulder``, ``trunk`` → ``Trunk``,
    ``head`` → ``cam_imu``).

    Raises
    ------
    DataFormatError
        The run (``q.seg.<run>``) or a unit (``q.imu.<limb>``) is not in the session file.
    ConfigurationError
        Unknown segment name, or no magnetometer calibration for a unit.
    """
    side = calibration.side
    all_units = segment_units(side)
    unknown = [s for s in segments if s not in all_units]
    if unknown:
        raise ConfigurationError(f"unknown segment(s) {unknown}; known: {list(all_units)}")
    if "upper_arm" not in segments:
        raise ConfigurationError("arm_input needs the 'upper_arm' segment")
    rows = _segment_rows(session, run)
    out: dict[str, SegmentSignals] = {}
    for seg in segments:
        limb = calibration.units.get(seg, all_units[seg])
        s = _stream(session, limb).with_drops_filled().select(rows)
        cal: Any = calibration.mag_calibration.get(limb)
        if cal is None:
            raise ConfigurationError(
                f"no magnetometer calibration for unit {limb} (calibrate_arm with "
                f"segments including {seg!r}, or pass mag_calibration)"
            )
        mag = cal.apply(s.mag, soft=calibration.mag_soft_iron)
        out[seg] = SegmentSignals(np.array(s.acc, dtype=float), np.array(s.gyro, dtype=float), mag)
    return ArmInput(side, float(dt), MappingProxyType(out), calibration, None)


# ------------------------------------------------------------------ joint axis from the gyros
@dataclass(frozen=True, eq=False)
class HingeAxes:
    """:func:`hinge_axes`' result: a hinge joint's axis in each unit's sensor frame.

    Attributes
    ----------
    j1, j2
        (3,) unit axis in the frame of the unit on the parent (1) and the child (2) segment.
    rms
        RMS of the residual ``‖ω₁ × j₁‖ − ‖ω₂ × j₂‖`` at the solution (rad/s): near the gyro
        noise for a hinge, larger when the joint is not one (or the axis is not determined).
    n_samples
        Samples used (those with ``max(‖ω₁‖, ‖ω₂‖) ≥ min_rate``, thinned to ``max_samples``).
    excitation
        (2,) rad/s: the smallest singular value, per √n, of the residual's Jacobian with respect
        to each axis' two angles (how much the residual changes per radian of axis error in
        the least excited direction; 0 when a segment did not turn at all).
    std_deg
        (2,) deg: ``rms / (excitation · √n)``, the standard deviation of each axis in its least
        excited direction (∞ when not excited).
    determined
        (2,) bool: ``std_deg ≤ max_std_deg`` (the data fixed that axis).
    sign_score
        Evidence for the relative sign, in [0, 1] after the sign choice: the normalised
        correlation of ``a₁·j₁`` with ``a₂·j₂`` (or, without accelerometers, of ``ω₁·j₁``
        with ``ω₂·j₂``; see :func:`hinge_axes`).
    sign_from
        ``"accelerometers"`` or ``"gyroscopes"``.
    sign_determined
        ``sign_score ≥ min_sign_score``: the data fixed the relative sign.
    absolute_sign
        ``"reference"``: the sign of ``j₁`` followed ``reference1`` (``j₁ · reference1 > 0``);
        ``"convention"``: no reference, the largest-magnitude component of ``j₁`` is positive
        (the sign of the joint angle is then arbitrary).
    iterations
        Gauss–Newton iterations of the best start.
    """

    j1: np.ndarray
    j2: np.ndarray
    rms: float
    n_samples: int
    excitation: tuple[float, float]
    std_deg: tuple[float, float]
    determined: tuple[bool, bool]
    sign_score: float
    sign_from: str
    sign_determined: bool
    absolute_sign: str
    iterations: int


def _spherical(phi: float, theta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``j(φ, θ) = (cos φ cos θ, cos φ sin θ, sin φ)`` and its two partial derivatives."""
    cp, sp, ct, st = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)
    return (
        np.array([cp * ct, cp * st, sp]),
        np.array([-sp * ct, -sp * st, cp]),
        np.array([-cp * st, cp * ct, 0.0]),
    )


def _angles(j: np.ndarray) -> tuple[float, float]:
    """``(φ, θ)`` of a unit vector (the inverse of :func:`_spherical`)."""
    return float(np.arcsin(np.clip(j[2], -1.0, 1.0))), float(np.arctan2(j[1], j[0]))


def _norm_cross(w: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``‖w × j‖`` (n,) and its gradient with respect to ``j`` (n, 3)."""
    c = np.cross(w, j)
    nc = np.linalg.norm(c, axis=1)
    grad = np.cross(c, w) / np.maximum(nc, 1e-12)[:, None]
    return nc, grad


def _hinge_gauss_newton(w1, w2, x0, max_iter, tol):
    x = np.asarray(x0, dtype=float).copy()
    it = 0
    while it < max_iter:
        it += 1
        j1, d1p, d1t = _spherical(x[0], x[1])
        j2, d2p, d2t = _spherical(x[2], x[3])
        n1, g1 = _norm_cross(w1, j1)
        n2, g2 = _norm_cross(w2, j2)
        e = n1 - n2
        J = np.column_stack([g1 @ d1p, g1 @ d1t, -(g2 @ d2p), -(g2 @ d2t)])
        step = np.linalg.lstsq(J, e, rcond=None)[0]
        x = x - step
        if np.linalg.norm(step) < tol:
            break
    j1 = _spherical(x[0], x[1])[0]
    j2 = _spherical(x[2], x[3])[0]
    e = np.linalg.norm(np.cross(w1, j1), axis=1) - np.linalg.norm(np.cross(w2, j2), axis=1)
    return j1, j2, float(np.sqrt(np.mean(e**2))), it


def _correlation(a: np.ndarray, b: np.ndarray) -> float:
    d = float(np.sqrt((a @ a) * (b @ b)))
    return float(a @ b) / d if d > 0 else 0.0


def hinge_axes(
    gyro1: np.ndarray,
    gyro2: np.ndarray,
    *,
    gyro_bias1: np.ndarray | None = None,
    gyro_bias2: np.ndarray | None = None,
    acc1: np.ndarray | None = None,
    acc2: np.ndarray | None = None,
    reference1: np.ndarray | None = None,
    min_rate: float = 0.1,
    max_samples: int = 4000,
    max_iter: int = 50,
    tol: float = 1e-10,
    min_sign_score: float = 0.1,
    max_std_deg: float = 5.0,
) -> HingeAxes:
    """Axis of a hinge joint in the frames of the two units beside it, from the gyroscopes
    during free motion (Seel, Raisch and Schauer, "IMU-based joint angle measurement for gait
    analysis", Sensors 14(4):6891-6909, 2014, Sec. 2.1).

    For a hinge, the angular velocities of the two segments differ only by a rotation about
    the joint axis, so their components perpendicular to it have the same length at every
    instant: ``‖ω₁(t) × j₁‖ − ‖ω₂(t) × j₂‖ = 0`` with ``j₁``, ``j₂`` the (constant) axis in
    the two sensor frames. With ``j = (cos φ cos θ, cos φ sin θ, sin φ)`` (unit by
    construction) the four angles are the least-squares solution, found by Gauss–Newton
    (Seel et al.'s method); several starts on the sphere avoid a local minimum and the one
    with the smallest residual is kept. No magnetometer, no pose and no knowledge of how the
    units sit are needed, only motion that excites the joint and, for a unique solution, some
    rotation of the segments about other axes (the parent's sway suffices).

    Identifiability: an axis is determined only if its segment turns about other axes too; a
    parent that stays perfectly still (the noise-free twin's upper arm in an elbow run) leaves
    ``j₁`` free. :attr:`HingeAxes.determined` says which axes the data fixed (from the
    Jacobian at the solution, :attr:`HingeAxes.std_deg`); check it before using an axis. (A
    segment that turns about the hinge only, ``ω ∥ j`` at every instant, sits on a kink of the
    residual: its axis is the direction of ``ω`` but the first-order measure reports it as not
    excited.)

    Sign ambiguity: the residual depends only on ``±j₁``, ``±j₂``, so each axis comes out up
    to sign. Both must point the same way (one physical axis), which the data decide: as the
    centripetal and tangential accelerations of a rotation about the axis are perpendicular
    to it, ``a₂·j₂ − a₁·j₁`` holds only the parent's own lever-arm terms, while gravity and
    the joint centre's acceleration along the axis are common to both; so ``j₂`` is flipped
    when the normalised correlation of ``a₁·j₁`` with ``a₂·j₂`` is negative. Without
    accelerometers the gyros decide (``ω₂·j₂ = ω₁·j₁ + θ̇``: weak, the joint rate dominates,
    unless the parent turns about the axis). Below ``min_sign_score`` the relative sign is
    reported as not determined. The common sign (that of the joint angle)
    needs outside knowledge: ``reference1``, a vector in unit 1's frame the axis should point
    along (e.g. ``R_segment_sensorᵀ`` times the hinge axis of the chain description), makes
    ``j₁ · reference1 > 0``; without it the largest component of ``j₁`` is made positive.

    Parameters
    ----------
    gyro1, gyro2
        (n, 3) rad/s, the parent's and the child's unit, same rows.
    gyro_bias1, gyro_bias2
        (3,) subtracted first (e.g. the calibration's at-rest bias).
    acc1, acc2
        (n, 3) m/s², optional, for the relative sign.
    reference1
        (3,) in unit 1's frame, optional, for the common sign.
    min_rate
        Rows where both units turn slower than this (rad/s) carry no information and are left
        out.
    max_samples
        At most this many rows are used (evenly thinned).
    max_iter, tol
        Gauss–Newton iterations per start and the step norm (rad) that ends them.
    min_sign_score, max_std_deg
        Thresholds of :attr:`HingeAxes.sign_determined` and :attr:`HingeAxes.determined`.

    Raises
    ------
    ConfigurationError
        Shapes that do not match, non-finite rates, or fewer than 50 rows with motion.
    """
    w1 = np.asarray(gyro1, dtype=float)
    w2 = np.asarray(gyro2, dtype=float)
    if w1.ndim != 2 or w1.shape[1] != 3 or w1.shape != w2.shape:
        raise ConfigurationError(
            f"hinge_axes: gyro1 and gyro2 must be (n, 3) of the same n, got {w1.shape}, {w2.shape}"
        )
    if gyro_bias1 is not None:
        w1 = w1 - np.asarray(gyro_bias1, dtype=float).reshape(3)
    if gyro_bias2 is not None:
        w2 = w2 - np.asarray(gyro_bias2, dtype=float).reshape(3)
    use = np.isfinite(w1).all(axis=1) & np.isfinite(w2).all(axis=1)
    if not use.all():
        raise ConfigurationError(
            f"hinge_axes: {int((~use).sum())} row(s) with non-finite gyro readings"
        )
    moving = np.maximum(np.linalg.norm(w1, axis=1), np.linalg.norm(w2, axis=1)) >= min_rate
    rows = np.flatnonzero(moving)
    if rows.size < 50:
        raise ConfigurationError(
            f"hinge_axes: only {rows.size} row(s) turn faster than {min_rate} rad/s; the "
            "joint must move (need at least 50)"
        )
    if rows.size > max_samples:
        rows = rows[np.linspace(0, rows.size - 1, max_samples).round().astype(int)]
    a, b = w1[rows], w2[rows]
    best = None
    for phi in (-0.6, 0.6):
        for theta in (0.0, 2.1, 4.2):
            for phi2 in (-0.6, 0.6):
                for theta2 in (0.0, 2.1, 4.2):
                    res = _hinge_gauss_newton(a, b, (phi, theta, phi2, theta2), max_iter, tol)
                    if best is None or res[2] < best[2] - 1e-12:
                        best = res
    j1, j2, rms, it = best
    # excitation: the smallest singular value of each axis' Jacobian block per √n (rad/s):
    # how much the residual changes per radian of axis error in the least-excited direction
    _, d1p, d1t = _spherical(*_angles(j1))
    _, d2p, d2t = _spherical(*_angles(j2))
    g1 = _norm_cross(a, j1)[1]
    g2 = _norm_cross(b, j2)[1]
    exc = tuple(
        float(np.linalg.svd(np.column_stack([g @ dp, g @ dt]), compute_uv=False)[-1])
        / np.sqrt(rows.size)
        for g, dp, dt in ((g1, d1p, d1t), (g2, d2p, d2t))
    )
    std = tuple(
        float(np.degrees(rms / (e * np.sqrt(rows.size)))) if e > 0 else float("inf") for e in exc
    )
    # relative sign: the projected specific forces (else rates) must agree
    if acc1 is not None and acc2 is not None:
        f1 = np.asarray(acc1, dtype=float)[rows]
        f2 = np.asarray(acc2, dtype=float)[rows]
        score = _correlation(f1 @ j1, f2 @ j2)
        sign_from = "accelerometers"
    else:
        score = _correlation(a @ j1, b @ j2)
        sign_from = "gyroscopes"
    if score < 0:
        j2, score = -j2, -score
    if reference1 is not None:
        ref = np.asarray(reference1, dtype=float).reshape(3)
        flip = j1 @ ref < 0
        how = "reference"
    else:
        flip = j1[np.argmax(np.abs(j1))] < 0
        how = "convention"
    if flip:
        j1, j2 = -j1, -j2
    return HingeAxes(
        j1=j1,
        j2=j2,
        rms=rms,
        n_samples=int(rows.size),
        excitation=exc,
        std_deg=std,
        determined=(std[0] <= max_std_deg, std[1] <= max_std_deg),
        sign_score=score,
        sign_from=sign_from,
        sign_determined=score >= min_sign_score,
        absolute_sign=how,
        iterations=it,
    )


def sensor_to_segment_from_axis(
    g_npose: np.ndarray,
    axis_sensor: np.ndarray,
    axis_segment: np.ndarray = (0.0, -1.0, 0.0),
    *,
    up_segment: np.ndarray = (0.0, 0.0, 1.0),
    min_angle_deg: float = 30.0,
) -> np.ndarray:
    """``R_segment_sensor`` (3, 3) from N-pose gravity and a joint axis known in both frames
    (a calibration without the T-pose: e.g. the elbow's hinge axis from :func:`hinge_axes`).

    The segment's z is vertical in the N-pose (``z = ĝ_N`` in sensor coordinates, as in
    :func:`sensor_to_segment`); the axis, ``axis_sensor`` in the sensor frame and
    ``axis_segment`` in the segment frame (the twin's and the book's elbow-flexion axis is
    −y for both arms), fixes the rotation about it (TRIAD: the parts of both perpendicular to
    z are matched). The sign of ``axis_sensor`` matters (see :func:`hinge_axes` on the sign).
    ``up_segment``: the vertical in the segment frame at the rest, if not its z (e.g. a chain
    segment at rest in the zero configuration of a tilted root).

    Raises
    ------
    ConfigurationError
        Non-finite or zero vectors, or the axis within ``min_angle_deg`` of the vertical (in
        either frame: it does not fix the heading of the frame).
    """
    gn = np.asarray(g_npose, dtype=float).reshape(3)
    js = np.asarray(axis_sensor, dtype=float).reshape(3)
    jb = np.asarray(axis_segment, dtype=float).reshape(3)
    for name, v in (("g_npose", gn), ("axis_sensor", js), ("axis_segment", jb)):
        if not np.isfinite(v).all() or np.linalg.norm(v) == 0:
            raise ConfigurationError(
                f"sensor_to_segment_from_axis: {name} must be a finite non-zero vector"
            )
    z_s = gn / np.linalg.norm(gn)
    z_b = np.asarray(up_segment, dtype=float).reshape(3)
    if not np.isfinite(z_b).all() or np.linalg.norm(z_b) == 0:
        raise ConfigurationError("sensor_to_segment_from_axis: up_segment must be non-zero")
    z_b = z_b / np.linalg.norm(z_b)
    pairs = []
    for name, z, j in (("axis_sensor", z_s, js), ("axis_segment", z_b, jb)):
        j = j / np.linalg.norm(j)
        angle = np.degrees(np.arccos(np.clip(abs(j @ z), 0.0, 1.0)))
        if angle < min_angle_deg:
            raise ConfigurationError(
                f"sensor_to_segment_from_axis: {name} is {angle:.1f}° from the N-pose vertical "
                f"(< {min_angle_deg}°): it does not fix the rotation about the vertical"
            )
        y = j - (j @ z) * z
        y = y / np.linalg.norm(y)
        pairs.append(np.column_stack([np.cross(y, z), y, z]))
    frame_s, frame_b = pairs
    return frame_b @ frame_s.T


def unit_in_npose_frame(calibration: ArmCalibration, segment: str) -> np.ndarray | None:
    """Rotation (3, 3) of a unit (e.g. the trunk's or the head's) into the upper arm's N-pose
    segment frame: ``R_W,ua · R(QUEST([g_u, m_u] → [g_ua, m_ua]))`` from the N-pose vectors of
    the unit against the upper arm's (method 4's trunk and head calibration). In the N-pose,
    the zero configuration of the chain models, this is the unit's ``R_segment_sensor`` on a
    segment whose frame is then aligned with the upper arm's (the trunk's). ``None`` without
    the unit's N-pose vectors."""
    from imututorial.rotations import quaternion as quat
    from imututorial.rotations.attitude import quest

    cal = calibration
    if segment not in cal.g_npose or segment not in cal.m_npose:
        return None
    q_ua_u = quest(
        np.stack([cal.g_npose[segment], cal.m_npose[segment]]),
        np.stack([cal.g_npose["upper_arm"], cal.m_npose["upper_arm"]]),
    )
    return np.asarray(cal.R_segment_sensor["upper_arm"]) @ quat.matrix_from_quat(q_ua_u)
