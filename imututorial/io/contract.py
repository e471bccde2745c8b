"""The input contract every IMU reader applies: units, gaps in time, frozen and zero channels.

The readers of the authors' sessions (:mod:`imututorial.io.recording`), of your own tables
(:mod:`imututorial.io.imu_table`) and of BROAD (:mod:`imututorial.pipelines.broad`) pass each
unit's streams and its sample times to :func:`check_unit` and :func:`check_time`. Each returns
:class:`Finding` objects; a reader turns a finding into one
:class:`~imututorial.errors.DataFormatError` naming the file, the unit, the column and the
likely cause (:meth:`Finding.error`). None of these findings is repaired: each has a cause
that no interpolation can undo (a wrong unit of the whole file, lost samples, a dead sensor),
so a repair would hand a method data that only look right. The repairs that *are* safe stay
where they were (:mod:`imututorial.io.validation`):

===================================  =============  =============================================
finding (``Finding.kind``)           ends in        remarks
===================================  =============  =============================================
accelerometer in g (``acc_in_g``)    error          a table converts a declared ``# acc_unit: g``
                                                    (repair ``units_converted``)
implausible norm (``acc_norm``)      error          neither m/s² nor g: wrong column, dead sensor
gyro in deg/s (``gyro_in_deg_s``)    error          a table converts a declared
                                                    ``# gyro_unit: deg/s`` (``units_converted``)
gap in time (``time_gap``)           error          a table's ``resample=True`` (``track
                                                    --resample``) interpolates (``resampled``)
zero magnetometer (``mag_zero``)     error          the sensor was off or not read
frozen channel                       error          identical rows while the unit turned
                                                    (``mag_frozen``, ``acc_frozen``,
                                                    ``gyro_frozen``)
recording shorter than its rest      error          :func:`check_duration` (``track --rest-s``)
isolated samples beyond full scale   named repair   ``out_of_range_interpolated`` (both readers)
time going backwards (UpS)           named repair   ``backwards_time_replaced``
dropped rows (UpS driver)            named repair   the pipelines' ``with_drops_filled``
duplicated rows, NaN runs, jitter    named repair   :mod:`~imututorial.io.imu_table`
===================================  =============  =============================================

Thresholds (physical, never a value of a subject or a sample number)
    * **accelerometer**: the median norm of a recording of a body-worn unit is within a
      factor 2 of gravity (:data:`~imututorial.conventions.GRAVITY`); a median norm of 0.5-2
      is gravity written in g.
    * **gyroscope**: more than 1 % of the rows beyond the full scale of the widest common
      MEMS gyroscopes (``GYRO_LIMIT_RAD_S``, 2000 °/s) cannot be spikes: the whole column is in
      deg/s (a human arm turning at 100-600 °/s reads 100-600 "rad/s"). A recording that
      never exceeds 35 °/s cannot be told from rad/s by magnitude, and a rest rule cannot
      decide either (a turn about the vertical moves the gyroscope but not the
      accelerometer): declare the unit in the table's metadata.
    * **gaps**: a step of the sensor clock longer, by half a sample period or more, than the
      rows between its ends account for (between consecutive rows: a step of 1.5 periods,
      one sample lost or more).
    * **frozen**: a run of exactly identical rows lasting at least :data:`FROZEN_RUN_S`
      (5 periods of the slowest magnetometer output rates of body-worn units, 10 Hz) while
      another sensor of the unit shows it turned by more than :data:`TURN_DEG` (far above
      the noise of any accelerometer, or a gyroscope's drift over such a run): a frozen
      magnetometer or accelerometer against the gyroscope's turn across the frozen vector
      (its mean over the run, the bias and any steady turn, removed; a turn about the vector
      itself leaves it unchanged), a frozen gyroscope against the accelerometer's direction
      turning more than the frozen rate explains. A turn about the vertical only leaves the
      accelerometer unchanged, so a frozen gyroscope is then not detected.
    * **zero**: a magnetometer row of exactly (0, 0, 0) (a driver's dropped rows of the UpS
      format are not rows of the stream).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from imututorial.conventions import GRAVITY
from imututorial.errors import DataFormatError
from imututorial.io.validation import GYRO_LIMIT_RAD_S, describe_rows

__all__ = [
    "FROZEN_RUN_S",
    "TURN_DEG",
    "Finding",
    "check_duration",
    "check_time",
    "check_unit",
    "check_units",
    "raise_first",
]

#: Shortest run of identical rows, s, that counts as a frozen sensor (with a turn).
FROZEN_RUN_S: float = 0.5
#: A turn, degrees, that a frozen sensor cannot have missed.
TURN_DEG: float = 20.0
#: More than this fraction of rows beyond the gyroscope's full scale is a unit error.
_DEG_S_FRACTION = 0.01
#: A step this many sample periods longer than expected is a gap.
_GAP_PERIODS = 0.5


@dataclass(frozen=True)
class Finding:
    """One breach of the input contract, found in one unit's stream.

    Attributes
    ----------
    kind
        ``"acc_in_g"``, ``"acc_norm"``, ``"gyro_in_deg_s"``, ``"time_gap"``, ``"mag_zero"``,
        ``"mag_frozen"``, ``"acc_frozen"`` or ``"gyro_frozen"`` (the table of the module
        docstring).
    unit
        The unit (limb or column prefix).
    column
        The column or field as the reader names it (e.g. ``"q.imu.L_upper_arm (columns
        2-4, mag)"`` or ``"ua_mag_x..z"``).
    problem
        What was found and its likely cause, a sentence fragment.
    rows
        0-based rows concerned (empty for the column as a whole).
    """

    kind: str
    unit: str
    column: str
    problem: str
    rows: tuple[int, ...] = ()

    def error(self, path: str | Path, hint: str = "") -> DataFormatError:
        """The :class:`~imututorial.errors.DataFormatError` of this finding for file
        ``path``; ``hint`` (e.g. the reader's option that converts) is appended."""
        return DataFormatError(path, self.column, self.problem + (f" ({hint})" if hint else ""))


def raise_first(path: str | Path, findings: list[Finding], hints: dict[str, str] | None = None):
    """Raise the error of the first finding (with its ``hints[kind]``), if there is one."""
    if findings:
        f = findings[0]
        raise f.error(path, (hints or {}).get(f.kind, ""))


# ------------------------------------------------------------------------------------ units
def _acc_units(unit: str, acc: np.ndarray, column: str) -> list[Finding]:
    med = float(np.median(np.linalg.norm(acc, axis=1)))
    if 0.5 * GRAVITY <= med <= 2.0 * GRAVITY:
        return []
    if 0.5 <= med <= 2.0:
        return [
            Finding(
                "acc_in_g",
                unit,
                column,
                f"median |acc| is {med:.4g}: expected about {GRAVITY} (m/s², specific force); "
                "this looks like g",
            )
        ]
    return [
        Finding(
            "acc_norm",
            unit,
            column,
            f"median |acc| is {med:.4g}: expected about {GRAVITY} (m/s², specific force); "
            "neither m/s² nor g (a wrong column, scale or a dead sensor)",
        )
    ]


def _gyro_units(unit: str, gyro: np.ndarray, column: str) -> list[Finding]:
    peak = np.abs(gyro).max(axis=1)
    beyond = peak > GYRO_LIMIT_RAD_S
    if beyond.mean() <= _DEG_S_FRACTION:
        return []
    p99 = float(np.quantile(peak, 0.99))
    return [
        Finding(
            "gyro_in_deg_s",
            unit,
            column,
            f"99th percentile of |gyro| is {p99:.4g} ({int(beyond.sum())} of {beyond.size} "
            f"rows beyond any unit's full scale in rad/s, {GYRO_LIMIT_RAD_S:.4g} = 2000 °/s; "
            "too many to be spikes): this looks like deg/s",
        )
    ]


# ------------------------------------------------------------------------------------ frozen
def _runs(a: np.ndarray, min_rows: int) -> list[tuple[int, int]]:
    """[start, stop) of the runs of at least ``min_rows`` rows equal to their first row."""
    if a.shape[0] < 2:
        return []
    same = np.all(a[1:] == a[:-1], axis=1)
    edges = np.diff(np.r_[0, same.astype(np.int8), 0])
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [
        (int(s), int(e) + 1) for s, e in zip(starts, stops, strict=True) if e + 1 - s >= min_rows
    ]


def _unit_rows(a: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(a, axis=1, keepdims=True)
    return a / np.where(n > 0, n, 1.0)


def _gyro_turn_deg(gyro: np.ndarray, dt: np.ndarray, frozen: np.ndarray) -> float:
    """How far the gyroscope says the unit tilted the vector ``frozen`` (a frozen sensor's
    value, in the sensor frame): the largest excursion of the integrated rate across it (a
    turn about it leaves it unchanged), its mean over the run (the bias, a steady turn)
    removed, degrees."""
    u = _unit_rows(frozen[None, :])[0]
    w = gyro - np.outer(gyro @ u, u)
    w = w - w.mean(axis=0)
    path = np.cumsum(w * dt[:, None], axis=0)
    return float(np.degrees(np.linalg.norm(path - path[0], axis=1).max()))


def _acc_turn_deg(acc: np.ndarray, rate: np.ndarray, t: np.ndarray) -> float:
    """How far the accelerometer's direction turns beyond what the frozen gyroscope value
    ``rate`` (rad/s) explains: the 90th percentile of the angles between each row's
    direction and the first row's turned by the constant rate, degrees."""
    u = _unit_rows(acc)
    angle = -np.linalg.norm(rate) * (t - t[0])  # a vector in the sensor frame turns by -w t
    axis = _unit_rows(rate[None, :])[0]
    u0 = u[0]
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    pred = u0 * c + np.cross(axis, u0) * s + axis * (axis @ u0) * (1 - c)
    dots = np.clip(np.sum(u * pred, axis=1), -1.0, 1.0)
    return float(np.quantile(np.degrees(np.arccos(dots)), 0.9))


def _frozen(unit, name, a, column, evidence, min_rows, t, idx) -> list[Finding]:
    for start, stop in _runs(a, min_rows):
        turn = evidence(start, stop)
        if turn > TURN_DEG:
            rows = tuple(int(r) for r in idx[start:stop])
            return [
                Finding(
                    f"{name}_frozen",
                    unit,
                    column,
                    f"frozen: {stop - start} identical rows (0-based rows {rows[0]} to "
                    f"{rows[-1]}, {float(t[stop - 1] - t[start]):.3g} s) while the unit turned "
                    f"by {turn:.0f}°: a sensor that stopped updating (a stuck driver, a "
                    "logger repeating its last value)",
                    rows,
                )
            ]
    return []


# ------------------------------------------------------------------------------------ checks
def check_units(
    unit: str, acc: np.ndarray, gyro: np.ndarray, columns: dict[str, str] | None = None
) -> list[Finding]:
    """The units of one unit's accelerometer (m/s² vs g) and gyroscope (rad/s vs deg/s).

    Run before a reader's plausible-range repair, so that a gyroscope in deg/s is not taken
    for thousands of spikes. ``acc`` (n, 3), ``gyro`` (n, 3) the unit's rows (drops left
    out); ``columns`` as for :func:`check_unit`. Returns the findings (empty: plausible).
    """
    cols = {ch: f"{unit} {ch}" for ch in ("acc", "gyro")} | dict(columns or {})
    if np.shape(acc)[0] == 0:  # no rows: the readers' own checks say so
        return []
    out = _acc_units(unit, np.asarray(acc, dtype=float), cols["acc"])
    return out or _gyro_units(unit, np.asarray(gyro, dtype=float), cols["gyro"])


def check_unit(
    unit: str,
    *,
    time: np.ndarray,
    acc: np.ndarray,
    gyro: np.ndarray,
    mag: np.ndarray | None = None,
    columns: dict[str, str] | None = None,
    rows: np.ndarray | None = None,
) -> list[Finding]:
    """The contract's checks of one unit's channels: zero and frozen (the module docstring).

    Run after :func:`check_units` and a reader's plausible-range repair (the gyroscope is
    the evidence that a frozen channel missed a turn; rows beyond its full scale are left
    out of it).

    Parameters
    ----------
    unit
        The unit's name, for the findings.
    time : (n,) s
        The sample times of the rows (increasing; rows a driver dropped left out).
    acc : (n, 3) m/s², gyro : (n, 3) rad/s, mag : (n, 3) any unit or None
        The unit's streams, the same rows, in SI units.
    columns
        ``{"acc": ..., "gyro": ..., "mag": ...}``: how the reader names each column in a
        message (default: ``"<unit> acc"``, ...).
    rows : (n,) int or None
        The 0-based rows of the file the streams' rows are (default ``0..n-1``; e.g. the rows
        that are not drops), for the messages and :attr:`Finding.rows`.

    Returns
    -------
    list of Finding
        Empty for a stream that keeps the contract.
    """
    cols = {ch: f"{unit} {ch}" for ch in ("acc", "gyro", "mag")} | dict(columns or {})
    t = np.asarray(time, dtype=float)
    acc = np.asarray(acc, dtype=float)
    gyro = np.asarray(gyro, dtype=float)
    gyro = np.where((np.abs(gyro) > GYRO_LIMIT_RAD_S).any(axis=1)[:, None], 0.0, gyro)
    idx = np.arange(t.size) if rows is None else np.asarray(rows)
    out: list[Finding] = []
    steps = np.diff(t)
    period = float(np.median(steps)) if steps.size else 0.0
    if not (math.isfinite(period) and period > 0):
        return out
    min_rows = max(2, math.ceil(FROZEN_RUN_S / period) + 1)
    dt = np.r_[period, np.clip(steps, 0.0, None)]
    if mag is not None:
        mag = np.asarray(mag, dtype=float)
        zero = idx[np.linalg.norm(mag, axis=1) == 0]
        if zero.size:
            what = (
                f"all {zero.size} rows"
                if zero.size == mag.shape[0]
                else f"{zero.size} row(s) (0-based rows {describe_rows(zero)})"
            )
            out.append(
                Finding(
                    "mag_zero",
                    unit,
                    cols["mag"],
                    f"zero vectors in {what}: a magnetometer that was off or not read; "
                    "expected a field reading in every row",
                    tuple(int(r) for r in zero),
                )
            )
            return out
        out += _frozen(
            unit, "mag", mag, cols["mag"],
            lambda s, e: _gyro_turn_deg(gyro[s:e], dt[s:e], mag[s]), min_rows, t, idx,
        )  # fmt: skip
    out += _frozen(
        unit, "acc", acc, cols["acc"],
        lambda s, e: _gyro_turn_deg(gyro[s:e], dt[s:e], acc[s]), min_rows, t, idx,
    )  # fmt: skip
    out += _frozen(
        unit,
        "gyro",
        gyro,
        cols["gyro"],
        lambda s, e: _acc_turn_deg(acc[s:e], gyro[s], t[s:e]),
        min_rows,
        t,
        idx,
    )
    return out


def check_time(
    unit: str,
    time: np.ndarray,
    rate_hz: float,
    *,
    rows: np.ndarray | None = None,
    column: str = "time",
) -> list[Finding]:
    """Gaps in one unit's sample times: rows lost between two recorded rows.

    Parameters
    ----------
    time : (m,) s
        The times of the recorded rows, increasing.
    rate_hz
        The nominal sample rate (the file's, or the median step's inverse).
    rows : (m,) int or None
        The 0-based rows of the file these times belong to (default ``0..m-1``): rows
        between two of them that the driver marked as dropped account for their time.
    column
        How the reader names the time column.

    Returns
    -------
    list of Finding
        One ``time_gap`` finding naming every gap, or empty.
    """
    t = np.asarray(time, dtype=float)
    idx = np.arange(t.size) if rows is None else np.asarray(rows)
    if t.size < 2:
        return []
    period = 1.0 / rate_hz
    expected = np.diff(idx) * period
    extra = np.diff(t) - expected
    gaps = np.flatnonzero(extra >= _GAP_PERIODS * period)
    if not gaps.size:
        return []
    lost = np.round(extra[gaps] / period).astype(np.int64)
    first = int(gaps[0])
    return [
        Finding(
            "time_gap",
            unit,
            column,
            f"{gaps.size} gap(s) in time, {int(lost.sum())} row(s) missing (the first: a step "
            f"of {float(t[first + 1] - t[first]):.4g} s after 0-based row {int(idx[first])}, "
            f"at {float(t[first]):.6g} s, about {int(lost[0])} row(s) at {rate_hz:.6g} Hz): the "
            "recording lost samples, and a filter would step across the gap as if no time had "
            "passed; expected one row per sample period",
            tuple(int(idx[g + 1]) for g in gaps),
        )
    ]


def check_duration(
    path: str | Path, time: np.ndarray, period_s: float, needed_s: float, what: str
) -> None:
    """Raise a :class:`~imututorial.errors.DataFormatError` naming the recording and its
    length when it lasts less than ``needed_s`` (``what``: e.g. ``"the 1 s rest at its
    start (--rest-s)"``). The length of n rows is n sample periods."""
    n = int(np.asarray(time).shape[0])
    length = n * period_s
    if length + 0.5 * period_s < needed_s:
        raise DataFormatError(
            path,
            None,
            f"the recording lasts {length:.3g} s ({n} rows at {1 / period_s:.6g} Hz), shorter "
            f"than {what}: expected at least {needed_s:g} s",
        )
