"""Typed, validated views of the recordings: IMU streams, Vicon clusters, UpS sessions.

Schema of the authors' ``UpS*.mat`` files (``q.imu``, ``q.vic``, ``q.seg``) as documented in the
book's *Recordings* page. Conversions to the package conventions happen here and only here:
IMU channels keep the file's SI units (m/s², rad/s); the onboard quaternion is turned into
sensor→world; Vicon quaternions are w-first body→world (see :mod:`imututorial.conventions`).

Checks (shared with :mod:`imututorial.io.imu_table` through :mod:`imututorial.io.validation`):

* rows with NaN or Inf are an error;
* **time order**: the sensor clock of the rows that are not drops must increase; a row whose
  time does not gets, by default (``backwards_time="repair"``), the previous row's time + 1/f
  (the authors' rule for dropped rows), reported as the repair ``backwards_time_replaced``
  with a :class:`~imututorial.io.validation.DataRepairWarning` naming the rows; with
  ``backwards_time="error"`` it is an error. Repair is the default because the authors' real
  sessions could not be inspected here: a reader must still get the paper's pipeline, and the
  warning says what was changed;
* **plausible range**: accelerometer (both) and gyroscope samples beyond the full scale of
  :mod:`imututorial.io.validation` (±16 g, ±2000 °/s) are interpolated from the neighbouring rows
  (``out_of_range="interpolate"``, the default; repair ``out_of_range_interpolated``),
  rejected (``"error"``) or kept and only reported (``"keep"``, repair
  ``out_of_range_kept``);
* the **input contract** of every reader (:mod:`imututorial.io.contract`), on the rows that
  are not drops: an accelerometer in g, a gyroscope in deg/s (checked before the range
  repair, so that deg/s is not taken for thousands of spikes), a gap in the sensor clock
  (rows lost), a magnetometer reading zero, and a channel frozen while the unit turned are
  errors naming the file, the limb, the columns and the likely cause.

Every repair is listed in :attr:`Session.repairs` and announced as a
:class:`~imututorial.io.validation.DataRepairWarning`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from imututorial.conventions import SAMPLE_RATE_HZ, q_ws_from_onboard, wxyz_from_vicon
from imututorial.errors import ConfigurationError, DataFormatError
from imututorial.io import contract
from imututorial.io.matfile import load_mat
from imututorial.io.validation import (
    ACC_LIMIT_M_S2,
    GYRO_LIMIT_RAD_S,
    Repair,
    announce,
    backwards_rows,
    describe_rows,
    interpolate_rows,
    out_of_range_rows,
)

if TYPE_CHECKING:  # pragma: no cover - an annotation only: the readers stay free of pandas
    from imututorial.io.lengths import SegmentLengths

__all__ = [
    "IMU_COLUMNS",
    "LIMB_MATRIX_COLUMNS",
    "UNITS",
    "UPS_LABELS",
    "VICON_COLUMNS",
    "VICON_OBJECTS",
    "DataSet",
    "ImuStream",
    "Session",
    "ViconCluster",
    "read_session",
    "session_from_struct",
    "vicon_cluster_from_matrix",
]

#: Columns of a limb matrix in ``q.imu`` (0-based). Column c carries ``labels[c]`` for
#: c = 0..61; column 62 is an extra, unlabeled host time. (The README's "1 virtual time +
#: labels" means the *last* column: reading ``labels`` with a +1 offset is wrong.)
IMU_COLUMNS: Mapping[str, Any] = MappingProxyType(
    {
        "time": 0,  # s, sensor/driver clock
        "mag": slice(1, 4),  # raw magnetometer, arbitrary units, hard iron included
        "acc": slice(4, 7),  # m/s², specific force (+g up at rest)
        "acc2": slice(7, 10),  # second accelerometer, m/s² (unused by the authors)
        "gyro": slice(10, 13),  # rad/s
        "temperature": 13,  # °C
        "quat": slice(20, 24),  # onboard orientation (w, x, y, z), world→sensor
        "freq": 24,  # Hz
        "hw_dropcount": 25,
        "sw_dropcount": 26,
        "host_time_us": 62,  # µs since the Unix epoch
    }
)
#: The Vicon objects of the authors' files, in their order; the first nine are the IMUs of the
#: same names (:data:`UNITS`), the last two are markers on the back and the pelvis.
VICON_OBJECTS: tuple[str, ...] = (
    "cam_imu",
    "L_lower_arm",
    "Trunk",
    "R_upper_arm",
    "R_lower_arm",
    "R_Shoulder",
    "L_upper_arm",
    "L_Shoulder",
    "Pelvis",
    "Back_vic",
    "Pelvis_vic",
)
#: The nine IMUs of the authors' sessions, in their files' order.
UNITS: tuple[str, ...] = VICON_OBJECTS[:9]

#: Channel names of ``q.imu.labels`` (column c of a limb matrix carries ``UPS_LABELS[c]``).
UPS_LABELS: tuple[str, ...] = (
    "timestamp", "magx", "magy", "magz", "accx", "accy", "accz", "acc2x", "acc2y", "acc2z",
    "gyrox", "gyroy", "gyroz", "temperature", "mix_temp", "mix_bat", "joy_volt1", "joy_volt2",
    "joy_button_mask1", "joy_button_mask2", "quat_w", "quat_x", "quat_y", "quat_z", "freq",
    "hw_dropcount", "sw_dropcount", "sync", "activated_timestamp", "activated_magx",
    "activated_magy", "activated_magz", "activated_accx", "activated_accy", "activated_accz",
    "activated_acc2x", "activated_acc2y", "activated_acc2z", "activated_gyrox",
    "activated_gyroy", "activated_gyroz", "activated_temperature", "activated_mix_temp",
    "activated_mix_bat", "activated_joy_volt1", "activated_joy_volt2",
    "activated_joy_button_mask1", "activated_joy_button_mask2", "activated_quaternion_w",
    "activated_quaternion x", "activated quaternion y", "activated quaternion_z",
    "activated_freq", "activated_hw_dropcount", "activated_sw_dropcount", "activated_sync",
    "valid", "seconds", "raw", "binary", "enabled", "sync_control",
)  # fmt: skip
#: Number of columns of a limb matrix.
LIMB_MATRIX_COLUMNS = 63
#: Columns of a Vicon object matrix (valid flag, position in mm, quaternion (w, x, y, z)).
VICON_COLUMNS: Mapping[str, Any] = MappingProxyType(
    {"valid": 0, "position_mm": slice(1, 4), "quat": slice(4, 8)}
)


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class ImuStream:
    """One magneto-inertial unit's stream, in its own sensor frame.

    Attributes
    ----------
    limb, sensor_id
        Where the unit is worn (e.g. ``"L_upper_arm"``) and its 7-letter id.
    time : (n,) s
        Sensor/driver clock; 0 in dropped rows.
    acc : (n, 3) m/s²
        Specific force: reads +g along the upward axis at rest.
    acc2 : (n, 3) m/s²
        Second accelerometer (better calibrated; unused by the paper's methods).
    gyro : (n, 3) rad/s
        Angular rate of the sensor frame, physical sign, bias not removed.
    mag : (n, 3) arbitrary units
        Raw magnetometer (norm ≈ 82; hard-iron offset not removed).
    q_ws_onboard : (n, 4)
        The unit's own orientation estimate as sensor→world quaternions; its world frame is
        x = magnetic north, y = west, z = up.
    temperature : (n,) °C
    hw_dropcount, sw_dropcount : (n,) int
        The driver's drop counters.
    host_time_us : (n,) int64
        Host clock in µs since the Unix epoch (the same in every unit's row).
    """

    limb: str
    sensor_id: str
    time: np.ndarray
    acc: np.ndarray
    acc2: np.ndarray
    gyro: np.ndarray
    mag: np.ndarray
    q_ws_onboard: np.ndarray
    temperature: np.ndarray
    hw_dropcount: np.ndarray
    sw_dropcount: np.ndarray
    host_time_us: np.ndarray

    @property
    def n_samples(self) -> int:
        return int(self.time.shape[0])

    @property
    def dropped(self) -> np.ndarray:
        """Rows the driver lost (timestamp 0 after the first row)."""
        d = self.time == 0
        if d.size:
            d[0] = False
        return d

    def select(self, index: np.ndarray | slice) -> ImuStream:
        """The stream restricted to ``index`` (0-based rows)."""
        return ImuStream(
            self.limb,
            self.sensor_id,
            **{name: _readonly(getattr(self, name)[index]) for name in _IMU_ARRAYS},
        )

    def with_drops_filled(self) -> ImuStream:
        """Dropped rows replaced by the previous row, their time by ``t_prev + 1/f``.

        This is the authors' repair (``AugDataSetup.m``); the stream is otherwise unchanged.
        """
        dropped = self.dropped
        if not dropped.any():
            return self
        src = np.arange(self.n_samples)
        src[dropped] = 0
        src = np.maximum.accumulate(src)  # index of the last good row
        arrays = {name: getattr(self, name)[src].copy() for name in _IMU_ARRAYS}
        steps = np.arange(self.n_samples) - src
        arrays["time"] = arrays["time"] + steps / SAMPLE_RATE_HZ
        return ImuStream(self.limb, self.sensor_id, **{k: _readonly(v) for k, v in arrays.items()})


_IMU_ARRAYS = (
    "time",
    "acc",
    "acc2",
    "gyro",
    "mag",
    "q_ws_onboard",
    "temperature",
    "hw_dropcount",
    "sw_dropcount",
    "host_time_us",
)


@dataclass(frozen=True, eq=False)
class ViconCluster:
    """One Vicon rigid-body object (marker cluster).

    Attributes
    ----------
    name
    valid : (n,) bool
        Whether Vicon tracked the object in that row; invalid rows hold stale values or zeros.
    position_mm : (n, 3) mm
        Object origin in the ground-fixed Vicon frame (z up). Millimetres as recorded: the
        paper's wrist errors are reported in mm.
    q_wb : (n, 4)
        Object orientation, body→Vicon, scalar first.
    """

    name: str
    valid: np.ndarray
    position_mm: np.ndarray
    q_wb: np.ndarray

    @property
    def n_samples(self) -> int:
        return int(self.valid.shape[0])

    def select(self, index: np.ndarray | slice) -> ViconCluster:
        return ViconCluster(
            self.name,
            _readonly(self.valid[index]),
            _readonly(self.position_mm[index]),
            _readonly(self.q_wb[index]),
        )


@dataclass(frozen=True, eq=False)
class Session:
    """A recording session in the ``UpS*.mat`` format.

    Attributes
    ----------
    path
        The file it was read from.
    imu
        IMU streams by limb name (``"L_upper_arm"``, ...), in the file's order.
    vicon
        Vicon clusters by object name, in the file's order.
    segments
        0-based row indices of the named parts of the session (``q.seg``: ``"N"``, ``"T"``,
        runs such as ``"L_EF"``); empty when the file has none (UpS1).
    labels
        The channel names of ``q.imu.labels``.
    repairs
        What the reader changed (see the module docstring); empty for a clean file.
    """

    path: Path
    imu: Mapping[str, ImuStream]
    vicon: Mapping[str, ViconCluster]
    segments: Mapping[str, np.ndarray] = field(default_factory=dict)
    labels: tuple[str, ...] = ()
    repairs: tuple[Repair, ...] = ()

    @property
    def n_samples(self) -> int:
        return next(iter(self.imu.values())).n_samples

    @property
    def sample_rate(self) -> float:
        """Hz (100 in every recording)."""
        return SAMPLE_RATE_HZ

    def cluster(self, name: str) -> ViconCluster:
        """A Vicon cluster that is usable as a reference (at least one valid row).

        Raises
        ------
        DataFormatError
            The cluster does not exist, or none of its rows is valid.
        """
        if name not in self.vicon:
            raise DataFormatError(
                self.path, f"q.vic.{name}", f"no such Vicon object (have: {', '.join(self.vicon)})"
            )
        c = self.vicon[name]
        if not c.valid.any():
            raise DataFormatError(
                self.path,
                f"q.vic.{name}",
                f"all {c.n_samples} rows are invalid (valid column is 0): the object was never "
                "tracked, so it cannot serve as a reference",
            )
        return c

    def segment(self, name: str) -> Session:
        """The part ``name`` of the session (rows ``q.seg.<name>``), as a session of its own."""
        if name not in self.segments:
            have = ", ".join(self.segments) or "none"
            raise DataFormatError(
                self.path, f"q.seg.{name}", f"no such segment (the file has: {have})"
            )
        idx = self.segments[name]
        return Session(
            self.path,
            MappingProxyType({k: v.select(idx) for k, v in self.imu.items()}),
            MappingProxyType({k: v.select(idx) for k, v in self.vicon.items()}),
            MappingProxyType({}),
            self.labels,
            self.repairs,
        )


@dataclass(frozen=True, eq=False)
class DataSet:
    """The three sessions of one data set, plus the twin's ground truth when there is one.

    :func:`imututorial.pipelines.reproduce.load_dataset` reads one from a folder and
    :func:`imututorial.pipelines.reproduce.twin_dataset` simulates one. It lives here, below
    the pipelines that pass it around; ``imututorial.pipelines.reproduce.DataSet``, where it
    was defined before, is the same class.
    """

    #: ``"real"`` (the authors' sessions) or ``"twin"``
    kind: str
    #: the static session (``UpS1`` or ``TwinS1``)
    static: Session
    #: the calibration session (``UpS4`` or ``TwinS4``)
    calibration: Session
    #: the analysis session (``UpS10`` or ``TwinS10``)
    analysis: Session
    #: the twin's ground truth, the flat ``"group/name" -> array`` mapping of
    #: :func:`imututorial.twin.read_truth` (``None`` without a truth file)
    truth: Mapping[str, np.ndarray] | None = None
    #: the head camera's observations (``q.cam``) of the calibration and analysis sessions
    #: (twin only; :func:`imututorial.calibration.camera.read_camera`)
    camera: Mapping[str, Mapping[str, np.ndarray] | None] = field(default_factory=dict)
    #: the subject's tape-measured segment lengths, the ``lengths.csv`` beside the sessions
    #: (:mod:`imututorial.io.lengths`; the twin writes its subject's with a tape error), or
    #: ``None`` without the file
    #: (:func:`imututorial.pipelines.reproduce.session_lengths` decides then)
    lengths: SegmentLengths | None = None


# ---------------------------------------------------------------------------- reading
OutOfRange = Literal["interpolate", "error", "keep"]
BackwardsTime = Literal["error", "repair"]


def read_session(
    path: str | Path,
    *,
    out_of_range: OutOfRange = "interpolate",
    backwards_time: BackwardsTime = "repair",
) -> Session:
    """Read an ``UpS*.mat`` session (real or digital twin).

    Parameters
    ----------
    out_of_range
        What to do with accelerometer/gyroscope samples beyond the plausible range (see the
        module docstring): ``"interpolate"`` (default), ``"error"`` or ``"keep"``.
    backwards_time
        A sensor time that does not increase: ``"repair"`` (default, with a warning) or
        ``"error"``.

    Raises
    ------
    DataNotFoundError
        No such file.
    DataFormatError
        Not a .mat file, truncated, or a field missing or malformed (the message names the
        field: ``q.imu``, ``q.vic``, ``q.imu.<limb>``, ...). Rows with NaN are an error; so are
        a backwards time and out-of-range samples when the options say so.
    """
    if out_of_range not in ("interpolate", "error", "keep"):
        raise ConfigurationError(
            f"out_of_range must be interpolate, error or keep, not {out_of_range!r}"
        )
    if backwards_time not in ("error", "repair"):
        raise ConfigurationError(f"backwards_time must be error or repair, not {backwards_time!r}")
    path = Path(path)
    tree = load_mat(path)
    if "q" not in tree or not isinstance(tree["q"], dict):
        raise DataFormatError(path, "q", "missing: expected a struct 'q' with fields imu, vic")
    return session_from_struct(
        tree["q"], path, out_of_range=out_of_range, backwards_time=backwards_time
    )


def session_from_struct(
    q: dict[str, Any],
    path: str | Path,
    *,
    out_of_range: OutOfRange = "interpolate",
    backwards_time: BackwardsTime = "repair",
) -> Session:
    """A :class:`Session` from the struct ``q`` of an ``UpS`` file, already in memory (as
    :func:`imututorial.io.matfile.load_mat` returns it, or as the twin's writer builds it);
    ``path`` names the session in error messages. Same checks and options as
    :func:`read_session`."""
    path = Path(path)
    for name in ("imu", "vic"):
        if not isinstance(q.get(name), dict):
            raise DataFormatError(path, f"q.{name}", "missing or not a struct")
    imu = _read_imu(path, q["imu"])
    repairs: list[Repair] = []
    for limb in list(imu):
        imu[limb] = _checked_stream(path, imu[limb], out_of_range, backwards_time, repairs)
    n = next(iter(imu.values())).n_samples
    vicon = {}
    for name, mat in q["vic"].items():
        vicon[name] = vicon_cluster_from_matrix(mat, path=path, field=f"q.vic.{name}")
        if vicon[name].n_samples != n:
            raise DataFormatError(
                path, f"q.vic.{name}", f"has {vicon[name].n_samples} rows, the IMU streams {n}"
            )
    if not vicon:
        raise DataFormatError(path, "q.vic", "holds no Vicon object")
    segments = _read_segments(path, q.get("seg"), n)
    labels = tuple(q["imu"].get("labels", ()))
    announce(path, repairs)
    return Session(
        path,
        MappingProxyType(imu),
        MappingProxyType(vicon),
        MappingProxyType(segments),
        labels,
        tuple(repairs),
    )


#: Channels of a limb matrix with a plausible range: name → limit (m/s², rad/s).
_RANGED = {"acc": ACC_LIMIT_M_S2, "acc2": ACC_LIMIT_M_S2, "gyro": GYRO_LIMIT_RAD_S}


def _checked_stream(
    path: Path, s: ImuStream, out_of_range: str, backwards_time: str, repairs: list[Repair]
) -> ImuStream:
    """The time-order and plausible-range checks of one unit's stream (module docstring)."""
    fname = f"q.imu.{s.limb}"
    live = ~s.dropped
    arrays: dict[str, np.ndarray] = {}
    back = backwards_rows(s.time, live)
    if back.size:
        if backwards_time == "error":
            r = int(back[0])
            prev = int(np.flatnonzero(live[:r])[-1])
            raise DataFormatError(
                path,
                fname,
                f"sensor time goes backwards or repeats at {back.size} row(s) (0-based rows "
                f"{describe_rows(back)}; row {r} has {s.time[r]!r} s after {s.time[prev]!r} s "
                "in row "
                f"{prev}): expected increasing times (read_session(..., backwards_time='repair') "
                "replaces them by the previous time + 1/f)",
            )
        t = np.array(s.time, dtype=float)
        last = -np.inf
        for i in np.flatnonzero(live):
            if t[i] <= last:
                t[i] = last + 1.0 / SAMPLE_RATE_HZ
            last = t[i]
        arrays["time"] = t
        repairs.append(
            Repair(
                "backwards_time_replaced",
                f"{fname} (column 1, time)",
                tuple(int(r) for r in back),
                "time not increasing; replaced by the previous row's time + 1/f "
                f"(f = {SAMPLE_RATE_HZ:g} Hz)",
            )
        )
    rows = np.flatnonzero(live)
    cols = {name: _column(s.limb, name) for name in ("acc", "gyro", "mag")}
    units = contract.check_units(s.limb, s.acc[rows], s.gyro[rows], cols)
    contract.raise_first(path, units, _HINTS)
    for name, limit in _RANGED.items():
        a = getattr(s, name)
        bad = out_of_range_rows(a, limit) & live
        if not bad.any():
            continue
        rows = np.flatnonzero(bad)
        cols = IMU_COLUMNS[name]
        what = f"{fname} (columns {cols.start + 1}-{cols.stop}, {name})"
        peak = float(np.abs(a[bad]).max())
        detail = f"|value| up to {peak:.4g} beyond the plausible ±{limit:.4g} (full scale)"
        if out_of_range == "error":
            raise DataFormatError(
                path,
                what,
                f"{rows.size} sample(s) beyond the plausible range ±{limit:.4g} (0-based rows "
                f"{describe_rows(rows)}, |value| up to {peak:.4g}): expected values within a "
                "unit's full scale (read_session(..., out_of_range='interpolate') repairs them)",
            )
        if out_of_range == "interpolate":
            arrays[name] = interpolate_rows(a, bad, path=path, field=what, usable=live)
            repairs.append(
                Repair(
                    "out_of_range_interpolated",
                    what,
                    tuple(int(r) for r in rows),
                    detail + "; replaced by linear interpolation of the neighbouring rows",
                )
            )
        else:
            repairs.append(
                Repair("out_of_range_kept", what, tuple(int(r) for r in rows), detail + "; kept")
            )
    _contract(path, s, rows, arrays)
    if not arrays:
        return s
    fields = {k: getattr(s, k) for k in _IMU_ARRAYS}
    fields.update({k: _readonly(v) for k, v in arrays.items()})
    return ImuStream(s.limb, s.sensor_id, **fields)


#: What the contract's errors suggest for an UpS session (the format has no unit metadata).
_HINTS = {
    "acc_in_g": "the UpS format stores m/s²: multiply the accelerometer columns by 9.81",
    "gyro_in_deg_s": "the UpS format stores rad/s: convert the gyroscope columns",
}


def _column(limb: str, name: str) -> str:
    cols = IMU_COLUMNS[name]
    if isinstance(cols, int):
        return f"q.imu.{limb} (column {cols + 1}, {name})"
    return f"q.imu.{limb} (columns {cols.start + 1}-{cols.stop}, {name})"


def _contract(path: Path, s: ImuStream, rows: np.ndarray, arrays: dict[str, np.ndarray]) -> None:
    """The input contract's channel and time checks (:mod:`imututorial.io.contract`) on the
    rows that are not drops, after this reader's repairs (``arrays``)."""
    get = {k: arrays.get(k, getattr(s, k)) for k in ("time", "acc", "gyro", "mag")}
    findings = contract.check_unit(
        s.limb,
        time=get["time"][rows],
        acc=get["acc"][rows],
        gyro=get["gyro"][rows],
        mag=get["mag"][rows],
        columns={name: _column(s.limb, name) for name in ("acc", "gyro", "mag")},
        rows=rows,
    )
    contract.raise_first(path, findings)
    gaps = contract.check_time(
        s.limb, get["time"][rows], SAMPLE_RATE_HZ, rows=rows, column=_column(s.limb, "time")
    )
    contract.raise_first(path, gaps)


def _as_names(path: Path, value: Any, field_name: str) -> list[str]:
    if isinstance(value, str):
        return [value]
    if isinstance(value, list) and all(isinstance(v, str) for v in value):
        return value
    raise DataFormatError(path, field_name, "expected a list of names (cell array of char)")


def _numeric_matrix(path: Path, value: Any, field_name: str, ncols: int) -> np.ndarray:
    if not isinstance(value, np.ndarray) or value.dtype.kind not in "fiub":
        raise DataFormatError(path, field_name, f"expected a numeric matrix with {ncols} columns")
    a = np.asarray(value, dtype=float)
    if a.ndim == 1 and a.shape[0] == ncols:  # a single row squeezed by scipy
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != ncols:
        raise DataFormatError(
            path, field_name, f"expected an (n, {ncols}) matrix, got shape {a.shape}"
        )
    if a.shape[0] == 0:
        raise DataFormatError(path, field_name, "has no rows")
    bad = ~np.isfinite(a).all(axis=1)
    if bad.any():
        rows = np.flatnonzero(bad)
        shown = ", ".join(str(r) for r in rows[:5]) + (" ..." if rows.size > 5 else "")
        raise DataFormatError(
            path, field_name, f"{rows.size} row(s) contain NaN or Inf (0-based rows {shown})"
        )
    return a


def _read_imu(path: Path, imu: dict[str, Any]) -> dict[str, ImuStream]:
    for name in ("sensors", "limbs"):
        if name not in imu:
            raise DataFormatError(path, f"q.imu.{name}", "missing")
    limbs = _as_names(path, imu["limbs"], "q.imu.limbs")
    sensors = _as_names(path, imu["sensors"], "q.imu.sensors")
    if len(limbs) != len(sensors):
        raise DataFormatError(
            path, "q.imu.sensors", f"{len(sensors)} ids for {len(limbs)} limbs (expected equal)"
        )
    out: dict[str, ImuStream] = {}
    n = None
    for limb, sid in zip(limbs, sensors, strict=True):
        fname = f"q.imu.{limb}"
        if limb not in imu:
            raise DataFormatError(path, fname, "missing (named in q.imu.limbs)")
        a = _numeric_matrix(path, imu[limb], fname, LIMB_MATRIX_COLUMNS)
        if n is None:
            n = a.shape[0]
        elif a.shape[0] != n:
            raise DataFormatError(path, fname, f"has {a.shape[0]} rows, other limbs {n}")
        c = IMU_COLUMNS
        quat = a[:, c["quat"]]
        norms = np.linalg.norm(quat, axis=1)
        ok = norms > 0
        quat_n = np.where(ok[:, None], quat / np.where(ok, norms, 1.0)[:, None], [1, 0, 0, 0])
        out[limb] = ImuStream(
            limb=limb,
            sensor_id=sid,
            time=_readonly(a[:, c["time"]]),
            acc=_readonly(a[:, c["acc"]]),
            acc2=_readonly(a[:, c["acc2"]]),
            gyro=_readonly(a[:, c["gyro"]]),
            mag=_readonly(a[:, c["mag"]]),
            q_ws_onboard=_readonly(q_ws_from_onboard(quat_n)),
            temperature=_readonly(a[:, c["temperature"]]),
            hw_dropcount=_readonly(a[:, c["hw_dropcount"]].astype(np.int64)),
            sw_dropcount=_readonly(a[:, c["sw_dropcount"]].astype(np.int64)),
            host_time_us=_readonly(np.round(a[:, c["host_time_us"]]).astype(np.int64)),
        )
    if not out:
        raise DataFormatError(path, "q.imu.limbs", "names no limb")
    return out


def vicon_cluster_from_matrix(
    mat: Any, *, name: str | None = None, path: str | Path = "<memory>", field: str = "vic"
) -> ViconCluster:
    """A :class:`ViconCluster` from an (n, 8) matrix [valid, x, y, z (mm), qw, qx, qy, qz]."""
    path = Path(path)
    a = _numeric_matrix(path, mat, field, 8)
    valid = a[:, VICON_COLUMNS["valid"]]
    if not np.isin(valid, (0.0, 1.0)).all():
        raise DataFormatError(path, field, "column 1 (valid flag) must hold only 0 and 1")
    quat = a[:, VICON_COLUMNS["quat"]]
    norms = np.linalg.norm(quat, axis=1)
    good = valid == 1
    if good.any() and np.abs(norms[good] - 1).max() > 1e-3:
        raise DataFormatError(
            path, field, "columns 5-8 of valid rows must be unit quaternions (w, x, y, z)"
        )
    safe = np.where(norms > 0, norms, 1.0)[:, None]
    q = np.where(norms[:, None] > 0, quat / safe, [1.0, 0.0, 0.0, 0.0])
    return ViconCluster(
        name or field.rsplit(".", 1)[-1],
        _readonly(good),
        _readonly(a[:, VICON_COLUMNS["position_mm"]]),
        _readonly(wxyz_from_vicon(q)),
    )


def _read_segments(path: Path, seg: Any, n: int) -> dict[str, np.ndarray]:
    if seg is None:
        return {}
    if not isinstance(seg, dict):
        raise DataFormatError(path, "q.seg", "expected a struct of index vectors")
    out = {}
    for name, idx in seg.items():
        a = np.atleast_1d(np.asarray(idx))
        if a.dtype.kind not in "fiu" or a.ndim != 1 or a.size == 0:
            raise DataFormatError(path, f"q.seg.{name}", "expected a non-empty index vector")
        if not np.all(a == np.round(a)) or a.min() < 1 or a.max() > n:
            raise DataFormatError(path, f"q.seg.{name}", f"expected MATLAB row indices in 1..{n}")
        out[name] = _readonly(a.astype(np.int64) - 1)
    return out
