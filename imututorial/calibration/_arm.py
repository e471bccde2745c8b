"""The whole step for one arm: :func:`calibrate_arm` in named steps, and :func:`arm_input`.

Private part of :mod:`imututorial.calibration`.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from imututorial.arm import ArmCalibration, ArmInput, SegmentSignals
from imututorial.calibration._magnetic import MagCalibration, fit_ellipsoid, fit_offset
from imututorial.calibration._npose import (
    _ABDUCTING,
    NPOSE_CONVENTIONS,
    NPoseStatistics,
    npose_convention_rotation,
    npose_heading_difference,
    npose_statistics,
    sensor_to_segment,
)
from imututorial.calibration._rest import gyro_bias_at_rest, static_reference
from imututorial.calibration._session import (
    ARM_SEGMENTS,
    Window,
    _check_side,
    _good_rows,
    _segment_rows,
    _stream,
    segment_units,
)
from imututorial.conventions import DT
from imututorial.errors import ConfigurationError, DataFormatError, FallbackWarning
from imututorial.io.recording import Session


def _fallback(msg: str) -> None:
    """A :class:`~imututorial.errors.FallbackWarning` from a step of :func:`calibrate_arm`.

    Every fallback is issued two calls below :func:`calibrate_arm` (in one of its steps, or in
    :func:`_fit_arm_unit` below :func:`_fit_magnetometers`), so the warning names the line
    that called :func:`calibrate_arm` (a unit's magnetometer: the line of :func:`calibrate_arm`),
    as it did when the steps were written out in one function.
    """
    warnings.warn(msg, FallbackWarning, stacklevel=4)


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


def _fit_unit(session: Session, limb: str) -> MagCalibration:
    """A unit's :func:`fit_ellipsoid` on its rows that are not drops (no fallback)."""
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
    opts = _checked_options(
        side, la_mm, lf_mm, npose_window, soft_iron, gyro_bias_from, tpose, npose_convention
    )
    all_units, units = _units_of(side, segments)
    given_R = _given_rotations(R_segment_sensor, segments)
    fit_session = analysis if analysis is not None else calibration
    given = dict(mag_calibration or {})
    mags = _fit_magnetometers(fit_session, units, all_units, reference_unit, given)
    g_ref, m_ref = static_reference(static, reference_unit, mags[reference_unit], soft=soft_iron)
    segs = _calibrate_segments(static, calibration, units, mags, given_R, opts)
    out = _arm_calibration(opts, la_mm, lf_mm, g_ref, m_ref, segs, mags, reference_unit)
    if tpose:
        _check_heading(out, calibration, npose_convention)
    return out


# ------------------------------------------------------------------- calibrate_arm's steps
@dataclass(frozen=True)
class _Options:
    """:func:`calibrate_arm`'s options that its steps read, checked by :func:`_checked_options`."""

    side: str
    npose_window: Window
    soft_iron: bool
    gyro_bias_from: str
    tpose: bool
    npose_convention: str


def _checked_options(
    side: str,
    la_mm: float,
    lf_mm: float,
    npose_window: Window,
    soft_iron: bool,
    gyro_bias_from: str,
    tpose: bool,
    npose_convention: str,
) -> _Options:
    """Step 1: the side, the gyro-bias source, the lengths and the N-pose convention, checked.

    Raises :class:`~imututorial.errors.ConfigurationError` for the first that is wrong.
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
    return _Options(side, npose_window, soft_iron, gyro_bias_from, tpose, npose_convention)


def _units_of(side: str, segments: Sequence[str]) -> tuple[dict[str, str], dict[str, str]]:
    """Step 2: every unit of the arm (:func:`segment_units`) and those of ``segments``.

    Raises :class:`~imututorial.errors.ConfigurationError` for an unknown segment, or when the
    two arm segments are not among them.
    """
    all_units = segment_units(side)
    unknown = [s for s in segments if s not in all_units]
    if unknown:
        raise ConfigurationError(f"unknown segment(s) {unknown}; known: {list(all_units)}")
    missing_arm = [s for s in ARM_SEGMENTS if s not in segments]
    if missing_arm:
        raise ConfigurationError(f"calibrate_arm needs the segments {list(ARM_SEGMENTS)}")
    return all_units, {seg: all_units[seg] for seg in segments}


def _given_rotations(
    R_segment_sensor: Mapping[str, np.ndarray] | None, segments: Sequence[str]
) -> dict[str, np.ndarray]:
    """Step 3: the user's sensor → segment rotations, as float arrays, checked.

    Each must be of a calibrated segment and a rotation matrix (orthonormal within 1e-6,
    det > 0), else :class:`~imututorial.errors.ConfigurationError`.
    """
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
    return given_R


def _fit_magnetometers(
    fit_session: Session,
    units: Mapping[str, str],
    all_units: Mapping[str, str],
    reference_unit: str,
    given: Mapping[str, MagCalibration],
) -> dict[str, MagCalibration]:
    """Step 4: the magnetometer calibration of every unit of the arm and the reference unit.

    ``given`` ones are kept; a unit of ``units`` or the reference unit missing from
    ``fit_session`` is a :class:`~imututorial.errors.DataFormatError`, another missing unit is
    left out. The upper arm and the forearm get :func:`_fit_arm_unit` (with its fallbacks), the
    others :func:`fit_ellipsoid`, or :meth:`MagCalibration.identity` when it is not determined.
    """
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
    return mags


@dataclass
class _Segments:
    """What :func:`_calibrate_segments` gives, by segment: the fields of an ArmCalibration."""

    units: dict[str, str]
    g_npose: dict[str, np.ndarray] = field(default_factory=dict)
    m_npose: dict[str, np.ndarray] = field(default_factory=dict)
    cov_npose: dict[str, Any] = field(default_factory=dict)
    gyro_bias: dict[str, np.ndarray] = field(default_factory=dict)
    R_segment_sensor: dict[str, np.ndarray] = field(default_factory=dict)


def _segment_statistics(
    static: Session,
    calibration: Session,
    seg: str,
    limb: str,
    mag: MagCalibration,
    given_R: Mapping[str, np.ndarray],
    opts: _Options,
) -> tuple[NPoseStatistics, np.ndarray, np.ndarray | None]:
    """One segment's N-pose statistics, gyro bias and ``R_segment_sensor`` (``None``: none).

    The rotation is the user's if given, else from the N- and T-pose for an abducting segment
    when ``opts.tpose``. Raises what :func:`npose_statistics`, :func:`_good_rows` and
    :func:`sensor_to_segment` raise.
    """
    st = npose_statistics(calibration, limb, opts.npose_window, mag, soft=opts.soft_iron)
    if opts.gyro_bias_from == "npose":
        b = st.gyro_mean
    else:
        s = _good_rows(static, limb, np.arange(static.n_samples), "gyro bias")
        b = gyro_bias_at_rest(s.gyro)
    R = None
    if seg in given_R:
        R = given_R[seg]
    elif opts.tpose and seg in _ABDUCTING:
        tt = npose_statistics(calibration, limb, None, None, pose="T")
        R = sensor_to_segment(st.acc_mean, tt.acc_mean, opts.side, seg)
    return st, b, R


def _calibrate_segments(
    static: Session,
    calibration: Session,
    units: Mapping[str, str],
    mags: Mapping[str, MagCalibration],
    given_R: Mapping[str, np.ndarray],
    opts: _Options,
) -> _Segments:
    """Step 5: every segment's N-pose vectors, covariances, gyro bias and rotation.

    An optional segment whose calibration fails is dropped (a
    :class:`~imututorial.errors.FallbackWarning`, and it is not in the result's ``units``); an
    arm segment's failure is raised. The N-pose vectors are rotated into the zero posture by
    :func:`npose_convention_rotation`.
    """
    out = _Segments(dict(units))
    for seg, limb in units.items():
        try:
            st, b, R = _segment_statistics(
                static, calibration, seg, limb, mags[limb], given_R, opts
            )
        except (ConfigurationError, DataFormatError) as exc:
            if seg in ARM_SEGMENTS:
                raise
            del out.units[seg]
            _fallback(
                f"{calibration.path.name}: the optional {seg} unit {limb} is dropped, its "
                f"calibration failed ({exc}); the methods run without it"
            )
            continue
        if R is not None:
            out.R_segment_sensor[seg] = R
        A = npose_convention_rotation(
            out.R_segment_sensor.get(seg, np.eye(3)), opts.side, seg, opts.npose_convention
        )
        out.g_npose[seg] = A @ st.acc_mean
        out.m_npose[seg] = A @ st.mag_mean
        out.cov_npose[seg] = MappingProxyType(st.covariances)
        out.gyro_bias[seg] = b
    return out


def _arm_calibration(
    opts: _Options,
    la_mm: float,
    lf_mm: float,
    g_ref: np.ndarray,
    m_ref: np.ndarray,
    segs: _Segments,
    mags: Mapping[str, MagCalibration],
    reference_unit: str,
) -> ArmCalibration:
    """Step 6: the steps' results as the read-only :class:`~imututorial.arm.ArmCalibration`."""
    return ArmCalibration(
        side=opts.side,
        upper_arm_length_mm=float(la_mm),
        forearm_length_mm=float(lf_mm),
        g_npose=MappingProxyType(segs.g_npose),
        m_npose=MappingProxyType(segs.m_npose),
        g_ref=g_ref,
        m_ref=m_ref,
        cov_npose=MappingProxyType(segs.cov_npose),
        gyro_bias=MappingProxyType(segs.gyro_bias),
        R_segment_sensor=MappingProxyType(segs.R_segment_sensor),
        mag_calibration=MappingProxyType(mags),
        mag_soft_iron=bool(opts.soft_iron),
        reference_unit=reference_unit,
        units=MappingProxyType(segs.units),
        npose_window=opts.npose_window,
    )


def _check_heading(out: ArmCalibration, calibration: Session, npose_convention: str) -> None:
    """Step 7 (with the T-pose): warn when the two arm segments' N-pose Earth fields are more
    than 45° apart about the vertical (:func:`npose_heading_difference`): the subject may
    not have stood as ``npose_convention`` says, or a magnetometer calibration is off."""
    psi = npose_heading_difference(out)
    if abs(psi) > 45.0:
        _fallback(
            f"{calibration.path.name}: in the N-pose the {out.side} forearm's Earth field is "
            f"turned by {psi:.0f}° about the vertical from the upper arm's (near 0 "
            f"expected): the subject's N-pose may not be npose_convention="
            f"{npose_convention!r} (about ±90° points to the other convention), or a "
            "magnetometer calibration is off"
        )


# ------------------------------------------------------------------------- one run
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
