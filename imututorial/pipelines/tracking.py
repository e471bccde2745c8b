"""Tracking your own recordings: calibration from a rest, the per-segment methods on any chain.

The pipeline of ``imututorial track``: a recording in the plain table format
(:mod:`imututorial.io.imu_table`), a chain description (:mod:`imututorial.io.chain`), then

1. :func:`calibrate_chain`: per unit, from the **static rest at the start** (the first
   ``rest_s`` seconds, checked with :func:`imututorial.calibration.detect_rest`): the gyro bias
   (:func:`~imututorial.calibration.gyro_bias_at_rest`), the mean accelerometer and
   magnetometer (the reference vectors, the role of the authors' N-pose) and their
   covariances; optionally the magnetometer hard-iron offset
   (:func:`~imututorial.calibration.fit_ellipsoid`). The world is **ENU** with y = magnetic
   north: ``g_ref = (0, 0, 1)``, ``m_ref = (0, cos δ, −sin δ)`` with the dip δ from the rest
   (the mean angle between ĝ and m̂ of the units) or given;
2. :func:`track_chain`: a per-segment method of the registry (:data:`imututorial.methods.METHODS
   <imututorial.methods.base.METHODS>`: ``m1``, ``m2``, ``m3-pure``, ``m3-perfect``) with a
   preset of its ``Params``, run through the method's own ``track`` on (parent, child) pairs of
   units as (upper arm, forearm), so that method 3-perfect gets its parent term; methods 1, 2
   and 3-pure estimate each unit on its own, whatever the pairing. Or a chain method (``m4``,
   ``m5``: their ``track_chain`` on the whole chain, joints and a free root's orientation
   estimated together, :mod:`imututorial.methods.joint_chain`); these need every unit's
   ``placement`` rotation and the initial rest in the chain's zero configuration (every segment
   frame aligned with its root's);
3. positions from the chain (root's proximal joint at the origin, m), and, where the file has
   reference orientations, the BROAD-style errors
   (:func:`imututorial.pipelines.broad.orientation_errors`: total, heading, inclination; RMSE in
   degrees over the scored rows, no heading offset removed);
4. :func:`write_outputs`: ``orientations.csv``, ``positions.csv``, ``errors.csv`` and
   ``track.rrd`` in one folder, written through :class:`imututorial.io.outputs.OutputFolder`
   (staged beside it, moved into place when complete, with a manifest of what was written).

Method 3-perfect's lever arms follow the method's own rule (the link along −ĝ at the rest, as
its N-pose): use it only for segments that hang at the initial rest.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal

import numpy as np

from imututorial.arm import ArmCalibration, ArmInput, SegmentSignals
from imututorial.calibration import (
    MagCalibration,
    detect_rest,
    fit_ellipsoid,
    gyro_bias_at_rest,
    hinge_axes,
    sensor_to_segment_from_axis,
)
from imututorial.conventions import MM_PER_M
from imututorial.errors import ConfigurationError, DataFormatError
from imututorial.io import contract
from imututorial.io.chain import Chain
from imututorial.io.imu_table import ImuTable
from imututorial.io.outputs import OutputFolder
from imututorial.rotations import quaternion as quat

__all__ = [
    "CHAIN_METHODS",
    "PER_SEGMENT_METHODS",
    "ChainCalibration",
    "ChainTrack",
    "UnitCalibration",
    "calibrate_chain",
    "method_params",
    "six_d_units",
    "track_chain",
    "write_outputs",
]

#: The registry's methods that run on any chain (each unit estimated by itself).
PER_SEGMENT_METHODS: tuple[str, ...] = ("m1", "m2", "m3-pure", "m3-perfect")
#: The registry's methods that estimate a whole chain (their ``track_chain``).
CHAIN_METHODS: tuple[str, ...] = ("m4", "m5")
#: Fraction of the rest rows :func:`calibration.detect_rest` must call at rest.
REST_FRACTION = 0.9
#: Fewest rows a rest may have (covariances).
MIN_REST_ROWS = 10


@dataclass(frozen=True, eq=False)
class UnitCalibration:
    """What the initial rest gives one unit (sensor frame)."""

    unit: str
    g_rest: np.ndarray
    m_rest: np.ndarray | None
    gyro_bias: np.ndarray
    cov: Mapping[str, np.ndarray]
    mag_calibration: MagCalibration


@dataclass(frozen=True, eq=False)
class ChainCalibration:
    """:func:`calibrate_chain`'s result.

    Attributes
    ----------
    g_ref, m_ref
        World (ENU) gravity direction (up) and field direction (``m_ref`` None without a
        magnetometer).
    dip_deg
        Magnetic dip used for ``m_ref`` (deg, positive downwards), or NaN.
    rest
        The rest rows.
    units
        Unit → :class:`UnitCalibration`.
    R_segment_sensor
        Segment → (3, 3) sensor → segment rotation, where the chain gives one.
    link_sensor
        Segment → (3,) m, proximal → distal joint in the unit's frame (segments with a length).
    """

    g_ref: np.ndarray
    m_ref: np.ndarray | None
    dip_deg: float
    rest: slice
    units: Mapping[str, UnitCalibration]
    R_segment_sensor: Mapping[str, np.ndarray] = field(default_factory=dict)
    link_sensor: Mapping[str, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class ChainTrack:
    """:func:`track_chain`'s result (world ENU, z up, y magnetic north; SI units).

    Attributes
    ----------
    method, params
        Registry name and the ``Params`` used.
    time : (n,) s
    q_world_sensor
        Segment → (n, 4) unit → world orientation (w, x, y, z).
    q_world_segment
        Segment → (n, 4), for segments whose chain entry gives the sensor → segment rotation.
    joints
        Segment → ``(proximal, distal)`` (n, 3) m, for segments with a length whose ancestors
        all have one.
    errors
        Segment → per-sample ``{"total", "heading", "inclination"}`` (n,) rad, NaN where the
        file has no reference.
    rmse
        Segment → ``{"total_deg", "heading_deg", "inclination_deg", "n_scored"}``.
    reference
        Segment → (n, 4) the file's reference orientation (ENU; NaN rows: none).
    six_d
        Run without the magnetometer: the heading is relative to the start (y is then not
        magnetic north), only the inclination errors are meaningful.
    final_state
        The method's state after the last row, to continue the run (``state=`` of
        :func:`track_chain`): per-segment methods, ``(segment a, segment b)`` → the state of
        that pair's run; chain methods, the chain filter's state.
    """

    method: str
    params: Any
    time: np.ndarray
    q_world_sensor: Mapping[str, np.ndarray]
    q_world_segment: Mapping[str, np.ndarray]
    joints: Mapping[str, tuple[np.ndarray, np.ndarray]]
    errors: Mapping[str, Mapping[str, np.ndarray]]
    rmse: Mapping[str, Mapping[str, float]]
    reference: Mapping[str, np.ndarray] = field(default_factory=dict)
    six_d: bool = False
    final_state: Any = None


#: What a 6D run's outputs say about its heading.
SIX_D_NOTE = (
    "6D (no magnetometer): the heading is the gyroscopes' alone, relative to the start (y is "
    "not magnetic north); only the inclination errors are meaningful"
)


# --------------------------------------------------------------------------------------------
# calibration
# --------------------------------------------------------------------------------------------
def calibrate_chain(
    table: ImuTable,
    chain: Chain,
    *,
    rest_s: float = 1.0,
    dip_deg: float | None = None,
    mag_offset: Literal["none", "fit"] = "none",
    check_rest: bool = True,
    hinge_placement: bool = False,
) -> ChainCalibration:
    """Calibrate every unit of ``chain`` from the static rest at the start of ``table``.

    Parameters
    ----------
    rest_s
        Length of the initial rest, s (every unit must be still then).
    dip_deg
        Magnetic dip (deg, positive downwards) of ``m_ref``; ``None``: from the rest.
    mag_offset
        ``"none"``: the file's magnetometer as is (e.g. already calibrated, like BROAD's);
        ``"fit"``: remove the hard-iron offset of an ellipsoid fitted to all of the unit's rows
        (:func:`imututorial.calibration.fit_ellipsoid`; needs varied orientations).
    check_rest
        Check with :func:`~imututorial.calibration.detect_rest` that the rest is one.
    hinge_placement
        Find the sensor → segment rotation of a unit on a ``hinge`` segment whose chain entry
        gives none, when its parent's unit has one: the hinge axis in the child unit's frame
        from the gyros of the whole recording (:func:`imututorial.calibration.hinge_axes`,
        Seel et al. 2014; the common sign from the parent's placement, the relative sign from
        the accelerometers), and the vertical at the rest (the chain's zero configuration:
        the child's segment frame is then the parent's), by
        :func:`~imututorial.calibration.sensor_to_segment_from_axis`. A hinge whose axis the
        data do not determine is an error.

    Raises
    ------
    DataFormatError
        A unit of the chain is not in the file, or is not at rest during the rest, or the
        recording is shorter than the rest.
    ConfigurationError
        A bad option, or too short a rest.
    """
    if not (math.isfinite(rest_s) and rest_s > 0):
        raise ConfigurationError(f"rest_s must be a positive duration in s, got {rest_s!r}")
    if mag_offset not in ("none", "fit"):
        raise ConfigurationError(f"mag_offset must be 'none' or 'fit', not {mag_offset!r}")
    contract.check_duration(
        table.path,
        table.time,
        table.dt,
        rest_s,
        f"the {rest_s:g} s rest at its start that the calibration needs (rest_s, track --rest-s)",
    )
    n_rest = min(table.n_samples, round(rest_s / table.dt))
    if n_rest < MIN_REST_ROWS:
        raise ConfigurationError(
            f"a rest of {rest_s} s is {n_rest} row(s) at {table.rate_hz:.4g} Hz; need at least "
            f"{MIN_REST_ROWS}"
        )
    rest = slice(0, n_rest)
    units = {
        unit: _unit_at_rest(table, chain, seg, unit, rest, rest_s, mag_offset, check_rest)
        for seg, unit in chain.units.items()
    }
    if not units:
        raise DataFormatError(chain.path, "segments", "no segment names a unit")
    if dip_deg is None:
        dip_deg = _dip_at_rest(units)
    m_ref = None
    if dip_deg is not None:
        d = math.radians(dip_deg)
        m_ref = np.array([0.0, math.cos(d), -math.sin(d)])
    R, link = _placements(table, chain, units, hinge_placement)
    return ChainCalibration(
        g_ref=np.array([0.0, 0.0, 1.0]),
        m_ref=m_ref,
        dip_deg=float("nan") if dip_deg is None else float(dip_deg),
        rest=rest,
        units=MappingProxyType(units),
        R_segment_sensor=MappingProxyType(R),
        link_sensor=MappingProxyType(link),
    )


def _unit_at_rest(
    table: ImuTable,
    chain: Chain,
    seg: str,
    unit: str,
    rest: slice,
    rest_s: float,
    mag_offset: str,
    check_rest: bool,
) -> UnitCalibration:
    """The :class:`UnitCalibration` of the unit on segment ``seg`` from the ``rest`` rows (see
    :func:`calibrate_chain`): checked to be at rest, its magnetometer calibrated as
    ``mag_offset`` says."""
    if unit not in table.units:
        raise DataFormatError(
            table.path,
            f"{unit}_acc_x",
            f"unit {unit!r} of segment {seg!r} ({chain.path.name}) is not in the file "
            f"(units: {', '.join(table.units)})",
        )
    u = table.units[unit]
    acc, gyro = np.asarray(u.acc[rest]), np.asarray(u.gyro[rest])
    if check_rest:
        still = detect_rest(gyro, acc, dt=table.dt)
        if still.mean() < REST_FRACTION:
            raise DataFormatError(
                table.path,
                f"{unit}_gyro",
                f"unit {unit!r} is not at rest during the first {rest_s:g} s (only "
                f"{100 * still.mean():.0f} % of rows at rest by calibration.detect_rest): "
                "expected a static rest at the start (or give a shorter rest_s)",
            )
    if u.mag is None:
        mag_cal = MagCalibration.identity("no magnetometer in the file")
        m_rest, cov_mag = None, np.full((3, 3), np.nan)
    else:
        if mag_offset == "fit":
            try:
                mag_cal = fit_ellipsoid(np.asarray(u.mag))
            except ConfigurationError as exc:
                raise ConfigurationError(f"magnetometer of unit {unit!r}: {exc}") from exc
        else:
            mag_cal = MagCalibration.identity("mag_offset='none': the file's field as is")
        m = mag_cal.apply(np.asarray(u.mag[rest]), soft=False)
        m_rest, cov_mag = m.mean(axis=0), np.cov(m, rowvar=False)
    return UnitCalibration(
        unit=unit,
        g_rest=acc.mean(axis=0),
        m_rest=m_rest,
        gyro_bias=gyro_bias_at_rest(gyro),
        cov=MappingProxyType(
            {
                "acc": np.cov(acc, rowvar=False),
                "mag": cov_mag,
                "gyro": np.cov(gyro, rowvar=False),
            }
        ),
        mag_calibration=mag_cal,
    )


def _dip_at_rest(units: Mapping[str, UnitCalibration]) -> float | None:
    """The magnetic dip (deg, positive downwards): the mean angle between the rest's gravity and
    field of every unit with a magnetometer, minus 90°; ``None`` when no unit has one."""
    with_mag = [u for u in units.values() if u.m_rest is not None]
    if not with_mag:
        return None
    angles = [
        math.degrees(
            math.acos(
                np.clip(
                    u.g_rest @ u.m_rest / (np.linalg.norm(u.g_rest) * np.linalg.norm(u.m_rest)),
                    -1.0,
                    1.0,
                )
            )
        )
        for u in with_mag
    ]
    return float(np.mean(angles)) - 90.0


def _placements(
    table: ImuTable, chain: Chain, units: Mapping[str, UnitCalibration], hinge_placement: bool
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Segment → ``R_segment_sensor`` (the chain's, or from the gyros on a hinge with
    ``hinge_placement``) and segment → the link vector in its unit's frame (m): the chain's
    ``axis_sensor``, else the segment axis through the placement, else hanging at the rest."""
    R, link = {}, {}
    for name, seg in chain.segments.items():
        if seg.R_segment_sensor is not None:
            R[name] = seg.R_segment_sensor
        elif hinge_placement:
            found = _hinge_placement(table, chain, name, units, R)
            if found is not None:
                R[name] = found
        if seg.length_m is None or seg.unit is None:
            continue
        if seg.axis_sensor is not None:
            direction = seg.axis_sensor
        elif name in R:
            direction = R[name].T @ seg.axis_segment
        else:
            g = units[seg.unit].g_rest
            direction = -g / np.linalg.norm(g)  # hangs at the rest
        link[name] = seg.length_m * direction
    return R, link


def _hinge_placement(table, chain, name, units, R) -> np.ndarray | None:
    """``R_segment_sensor`` of the unit on hinge segment ``name`` from the gyros (see
    :func:`calibrate_chain`), or None when the segment is not such a case."""
    seg = chain.segments[name]
    parent = chain.segments[seg.parent] if seg.parent is not None else None
    if seg.joint.type != "hinge" or seg.unit is None or parent is None:
        return None
    if parent.unit is None or parent.name not in R:
        return None
    axis = np.asarray(seg.joint.axes[0], dtype=float)  # parent frame = child frame at zero
    Rp = np.asarray(R[parent.name])
    a, b = table.units[parent.unit], table.units[seg.unit]
    res = hinge_axes(
        a.gyro,
        b.gyro,
        gyro_bias1=units[parent.unit].gyro_bias,
        gyro_bias2=units[seg.unit].gyro_bias,
        acc1=a.acc,
        acc2=b.acc,
        reference1=Rp.T @ axis,
    )
    if not (res.determined[1] and res.sign_determined):
        raise ConfigurationError(
            f"{chain.path.name}: segment {name!r}: the hinge axis is not determined by the "
            f"recording (std {res.std_deg[1]:.1f}°, sign score {res.sign_score:.2f}): give "
            "its placement rotation"
        )
    g_p = units[parent.unit].g_rest
    up = Rp @ (g_p / np.linalg.norm(g_p))  # the vertical in the parent's = child's frame
    return sensor_to_segment_from_axis(units[seg.unit].g_rest, res.j2, axis, up_segment=up)


# --------------------------------------------------------------------------------------------
# tracking
# --------------------------------------------------------------------------------------------
def _spec(method: str):
    """The registry entry of a per-segment method (a clear error for any other name)."""
    # lazy: the methods import numba
    from imututorial.methods import METHODS

    if method not in METHODS:
        raise ConfigurationError(f"unknown method {method!r} (have: {', '.join(METHODS)})")
    if method not in PER_SEGMENT_METHODS + CHAIN_METHODS:
        raise ConfigurationError(
            f"{method} runs on the authors' arm only; on a chain of your own use one of "
            f"{', '.join(PER_SEGMENT_METHODS + CHAIN_METHODS)}"
        )
    return METHODS[method]


def method_params(method: str, preset: str = "paper", overrides: Mapping[str, Any] | None = None):
    """``METHODS[method].presets[preset]()`` with ``overrides`` replaced (checked names)."""
    spec = _spec(method)
    if preset not in spec.presets:
        raise ConfigurationError(
            f"{method} has no preset {preset!r} (have: {', '.join(spec.presets)})"
        )
    p = spec.presets[preset]()
    if overrides:
        names = {f.name for f in dataclasses.fields(p)}
        unknown = sorted(set(overrides) - names)
        if unknown:
            raise ConfigurationError(
                f"{method}: unknown parameter(s) {unknown} (have: {', '.join(sorted(names))})"
            )
        p = dataclasses.replace(p, **dict(overrides))
    return p


def _signals(table: ImuTable, cal: ChainCalibration, unit: str, six_d: bool) -> SegmentSignals:
    u = table.units[unit]
    if six_d:
        return SegmentSignals(np.array(u.acc), np.array(u.gyro), None)
    mag = cal.units[unit].mag_calibration.apply(np.asarray(u.mag), soft=False)
    return SegmentSignals(np.array(u.acc), np.array(u.gyro), mag)


def six_d_units(table: ImuTable, chain: Chain, calibration: ChainCalibration) -> list[str]:
    """The chain's units without a magnetometer in ``table`` (all of them if the calibration
    has no field reference): any of them makes a per-segment run 6D (:func:`track_chain`)."""
    units = [s.unit for s in chain.segments.values() if s.unit is not None]
    if calibration.m_ref is None:
        return units
    return [u for u in units if table.units[u].mag is None]


def _pair_calibration(
    cal: ChainCalibration, chain: Chain, a: str, b: str, six_d: bool = False
) -> ArmCalibration:
    """The ArmCalibration of units on segments ``a`` (as upper arm) and ``b`` (as forearm);
    ``six_d``: without the field (``m_npose``, ``m_ref`` None)."""
    segs = {"upper_arm": chain.segments[a], "forearm": chain.segments[b]}
    uc = {k: cal.units[s.unit] for k, s in segs.items()}
    return ArmCalibration(
        side="L",  # methods 1-3 do not use the side
        upper_arm_length_mm=(segs["upper_arm"].length_m or 0.0) * MM_PER_M,
        forearm_length_mm=(segs["forearm"].length_m or 0.0) * MM_PER_M,
        g_npose=MappingProxyType({k: u.g_rest for k, u in uc.items()}),
        m_npose=MappingProxyType({k: None if six_d else u.m_rest for k, u in uc.items()}),
        g_ref=cal.g_ref,
        m_ref=None if six_d else cal.m_ref,
        cov_npose=MappingProxyType({k: u.cov for k, u in uc.items()}),
        gyro_bias=MappingProxyType({k: u.gyro_bias for k, u in uc.items()}),
        mag_calibration=MappingProxyType({u.unit: u.mag_calibration for u in uc.values()}),
        reference_unit=uc["upper_arm"].unit,
        units=MappingProxyType({k: u.unit for k, u in uc.items()}),
        npose_window=cal.rest,
    )


def _rmse(errors: Mapping[str, np.ndarray], scored: np.ndarray) -> dict[str, float]:
    """RMSE (deg) of each error over ``scored`` rows with a reference (as broad.trial_rmse)."""
    ok = scored & np.isfinite(errors["total"])
    out: dict[str, float] = {
        f"{k}_deg": math.degrees(math.sqrt(float(np.mean(errors[k][ok] ** 2))))
        if ok.any()
        else float("nan")
        for k in ("total", "heading", "inclination")
    }
    out["n_scored"] = int(ok.sum())
    return out


def track_chain(
    table: ImuTable,
    chain: Chain,
    calibration: ChainCalibration,
    method: str = "m3-pure",
    params: Any = None,
    *,
    scored: np.ndarray | None = None,
    state: Any = None,
) -> ChainTrack:
    """Run a per-segment method on every unit of ``chain``, or a chain method on the whole
    chain (module docstring).

    Parameters
    ----------
    params
        The method's ``Params`` (default: :func:`method_params` ``(method, "paper")``).
        A per-segment method (``m1``-``m3``) runs **6D** (``magnetometer=False``, recorded in
        the result's ``params`` and ``six_d``) when a unit of the chain has no magnetometer
        in the file (:func:`six_d_units`) or ``params.magnetometer`` is False: the heading is
        then the gyroscopes' alone, relative to the start, so only the inclination errors
        against a reference are meaningful (the heading and total errors include the
        arbitrary initial heading).
    scored
        (n,) bool rows that count in the RMSE (default: every row with a reference).
    state
        The ``final_state`` of a previous call on the rows before ``table``'s (same chain,
        calibration, method and params), to continue that run: a run split into pieces gives
        the rows of one run.

    Raises
    ------
    DataFormatError
        A chain method and a unit without its placement rotation in the chain.
    """
    spec = _spec(method)
    p = method_params(method) if params is None else params
    if not isinstance(p, spec.params):
        raise ConfigurationError(f"{method} takes {spec.params.__module__}.Params, got {type(p)}")
    if method in CHAIN_METHODS:
        q_ws, q_wseg, joints, final = _track_whole_chain(
            table, chain, calibration, method, p, state
        )
        six_d = any(table.units[u].mag is None for u in calibration.units)
        six_d = six_d or calibration.m_ref is None
    else:
        six_d = bool(six_d_units(table, chain, calibration)) or not p.magnetometer
        if six_d and p.magnetometer:
            p = dataclasses.replace(p, magnetometer=False)
        q_ws, q_wseg, joints, final = _track_per_segment(
            table, chain, calibration, method, p, spec, state
        )
    out = _with_errors(table, chain, method, p, q_ws, q_wseg, joints, scored)
    return dataclasses.replace(out, six_d=six_d, final_state=final)


def _track_whole_chain(table, chain, calibration, method, p, state=None):
    """A chain method (m4, m5) on the whole chain: orientations and joint centres."""
    # lazy: the methods import numba
    from imututorial.methods import m4_chain_ekf, m5_dh_ukf
    from imututorial.methods.joint_chain import ChainUnit

    units, m_world = {}, {}
    for i, (name, seg) in enumerate(chain.segments.items()):
        if seg.unit is None:
            continue
        if name not in calibration.R_segment_sensor:
            raise DataFormatError(
                chain.path,
                f"segments[{i}].placement",
                f"method {method} needs the unit's rotation on segment {name!r} "
                "(q_segment_sensor or R_segment_sensor)",
            )
        uc = calibration.units[seg.unit]
        u = table.units[seg.unit]
        units[name] = ChainUnit(
            np.asarray(u.acc, dtype=float),
            np.asarray(u.gyro, dtype=float),
            None if u.mag is None else uc.mag_calibration.apply(np.asarray(u.mag), soft=False),
            calibration.R_segment_sensor[name],
            uc.cov,
            seg.position_m,
            uc.gyro_bias,
        )
        if uc.m_rest is not None and calibration.m_ref is not None:
            m_world[name] = float(np.linalg.norm(uc.m_rest)) * calibration.m_ref
    use_mag = len(m_world) == len(units)  # 6D unless every unit has a magnetometer
    fn = m5_dh_ukf.track_chain if method == "m5" else m4_chain_ekf.track_chain
    n_rest = calibration.rest.stop
    m_world = m_world if use_mag else None
    res = fn(chain, units, table.dt, p, m_world=m_world, rest_samples=n_rest, state=state)
    joints = {
        name: res.joints_m[name]
        for name, seg in chain.segments.items()
        if seg.length_m is not None and name in res.joints_m
    }
    return dict(res.q_world_sensor), dict(res.q_world_segment), joints, res.final_state


def _track_per_segment(table, chain, calibration, method, p, spec, states=None):
    """A per-segment method (m1-m3) on (parent, child) pairs: orientations, joint centres."""
    n = table.n_samples
    six_d = not p.magnetometer
    q_ws: dict[str, np.ndarray] = {}
    final: dict[tuple[str, str], Any] = {}
    with_unit = [s for s in chain.segments.values() if s.unit is not None]
    for seg in with_unit:
        if seg.name in q_ws:
            continue
        parent = chain.segments[seg.parent] if seg.parent is not None else None
        if parent is not None and parent.unit is not None:
            a, b = parent.name, seg.name
        else:
            a, b = seg.name, seg.name
        arm = ArmInput(
            "L",
            table.dt,
            MappingProxyType(
                {
                    "upper_arm": _signals(table, calibration, chain.segments[a].unit, six_d),
                    "forearm": _signals(table, calibration, chain.segments[b].unit, six_d),
                }
            ),
            _pair_calibration(calibration, chain, a, b, six_d),
        )
        traj = spec.track(arm, p, None if states is None else states[(a, b)])
        final[(a, b)] = traj.final_state
        q_ws[b] = np.asarray(traj.q_forearm if a != b else traj.q_upper_arm)
        if a != b and parent.parent is None and a not in q_ws:
            q_ws[a] = np.asarray(traj.q_upper_arm)  # a root: no parent term either way
    q_ws = {s.name: q_ws[s.name] for s in with_unit}  # the chain's order
    q_wseg = {
        name: quat.multiply(q, quat.from_matrix(calibration.R_segment_sensor[name].T))
        for name, q in q_ws.items()
        if name in calibration.R_segment_sensor
    }
    joints: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name, seg in chain.segments.items():
        if name not in calibration.link_sensor:
            continue
        if seg.parent is None:
            prox = np.zeros((n, 3))
        elif seg.parent in joints:
            prox = joints[seg.parent][1]
        else:
            continue
        joints[name] = (prox, prox + quat.rotate(q_ws[name], calibration.link_sensor[name]))
    return q_ws, q_wseg, joints, final


def _with_errors(table, chain, method, p, q_ws, q_wseg, joints, scored) -> ChainTrack:
    """The :class:`ChainTrack`, with the errors against the file's references."""
    # lazy: pandas (kept out of this module's import)
    from imututorial.pipelines.broad import orientation_errors

    n = table.n_samples
    errors: dict[str, Mapping[str, np.ndarray]] = {}
    rmse: dict[str, Mapping[str, float]] = {}
    refs: dict[str, np.ndarray] = {}
    mask = np.ones(n, dtype=bool) if scored is None else np.asarray(scored, dtype=bool)
    if mask.shape != (n,):
        raise ConfigurationError(f"scored: expected ({n},) bool, got shape {mask.shape}")
    for name, q in q_ws.items():
        ref = table.units[chain.segments[name].unit].quat
        if ref is None:
            continue
        ok = np.isfinite(ref).all(axis=1)
        safe = np.where(ok[:, None], ref, [1.0, 0.0, 0.0, 0.0])
        total, heading, incl = orientation_errors(q, safe)
        e = {
            k: np.where(ok, v, np.nan)
            for k, v in (("total", total), ("heading", heading), ("inclination", incl))
        }
        errors[name] = MappingProxyType(e)
        refs[name] = np.asarray(ref)
        rmse[name] = MappingProxyType(_rmse(e, mask))
    return ChainTrack(
        method=method,
        params=p,
        time=np.asarray(table.time),
        q_world_sensor=MappingProxyType(q_ws),
        q_world_segment=MappingProxyType(q_wseg),
        joints=MappingProxyType(joints),
        errors=MappingProxyType(errors),
        rmse=MappingProxyType(rmse),
        reference=MappingProxyType(refs),
    )


# --------------------------------------------------------------------------------------------
# outputs
# --------------------------------------------------------------------------------------------
def _csv(header: Mapping[str, str], cols: Mapping[str, np.ndarray]) -> str:
    import pandas as pd

    head = "".join(f"# {k}: {v}\n" for k, v in header.items())
    return head + pd.DataFrame(dict(cols)).to_csv(index=False)


def write_outputs(
    track: ChainTrack,
    out: str | Path,
    *,
    source: str = "",
    force: bool = False,
    force_hint: str = "force=True",
) -> list[Path]:
    """Write ``track`` into the folder ``out`` (module docstring), all at once.

    Through :class:`imututorial.io.outputs.OutputFolder`: ``out`` must be missing or empty,
    or, with ``force``, hold only earlier outputs (its manifest's files), which are replaced
    once the new files are complete; any other file in ``out`` stops it before anything is
    written. Returns the files written.
    """
    # lazy: pandas (kept out of this module's import)
    from imututorial.viz.rerun import save_chain_recording

    header = output_header(track, source)
    with OutputFolder(out, force=force, force_hint=force_hint) as folder:
        orient, pos = output_columns(track)
        orient_head = {**header, "columns": ORIENTATION_COLUMNS}
        folder.write_text("orientations.csv", _csv(orient_head, {"time": track.time, **orient}))
        if track.joints:
            pos_head = {**header, "columns": POSITION_COLUMNS}
            folder.write_text("positions.csv", _csv(pos_head, {"time": track.time, **pos}))
        if track.rmse:
            write_errors(folder.file("errors.csv"), header, track.rmse)
        errs = {k: np.degrees(v["total"]) for k, v in track.errors.items()}
        save_chain_recording(
            folder.file("track.rrd"),
            track.time,
            track.q_world_sensor,
            joints=track.joints,
            reference=track.reference,
            errors_deg=errs,
            recording_name=f"track-{track.method}",
        )
    return sorted(folder.written)


#: The ``columns`` header line of ``orientations.csv`` (and of ``track.h5``'s orientations).
ORIENTATION_COLUMNS = (
    "<segment>_q*: unit -> world (w, x, y, z); <segment>_segment_q*: segment -> world"
)
#: The ``columns`` header line of ``positions.csv``.
POSITION_COLUMNS = "distal joint of each segment, m, root at origin"


def output_header(track: ChainTrack, source: str) -> dict[str, str]:
    """The ``# key: value`` lines every output file of ``track`` starts with."""
    header = {
        "method": track.method,
        "params": repr(track.params),
        "source": source,
        "world": "ENU (x east, y magnetic north, z up)",
    }
    if track.six_d:
        header["world"] = "z up; heading relative to the start"
        header["mode"] = SIX_D_NOTE
    return header


def output_columns(track: ChainTrack) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The columns of ``orientations.csv`` and ``positions.csv`` (without ``time``)."""
    orient: dict[str, np.ndarray] = {}
    for name, q in track.q_world_sensor.items():
        for j, ax in enumerate("wxyz"):
            orient[f"{name}_q{ax}"] = q[:, j]
    for name, q in track.q_world_segment.items():
        for j, ax in enumerate("wxyz"):
            orient[f"{name}_segment_q{ax}"] = q[:, j]
    pos: dict[str, np.ndarray] = {}
    for name, (_, distal) in track.joints.items():
        for j, ax in enumerate("xyz"):
            pos[f"{name}_distal_{ax}_m"] = distal[:, j]
    return orient, pos


def write_errors(
    path: Path, header: Mapping[str, str], rmse: Mapping[str, Mapping[str, float]]
) -> None:
    """``errors.csv``: the RMSE per segment under ``header``."""
    import pandas as pd

    err_head = {
        **header,
        "errors": "BROAD-style: q_err = q_est * conj(q_ref), RMSE over rows with a "
        "reference, deg, no heading offset removed",
    }
    text = "".join(f"# {k}: {v}\n" for k, v in err_head.items())
    rows = [{"segment": k, **dict(v)} for k, v in rmse.items()]
    text += pd.DataFrame(rows).to_csv(index=False)
    path.write_text(text, encoding="utf-8")
