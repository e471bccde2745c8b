"""Checks that every IMU reader applies: time order, plausible ranges, and the named repairs.

Used by :mod:`imututorial.io.recording` (the authors' UpS sessions) and
:mod:`imututorial.io.imu_table` (your own files). A check either raises
:class:`~imututorial.errors.DataFormatError` (naming the file, the field or column, the rows and
what was expected) or makes a **named repair**: a :class:`Repair` that the reader returns in
its ``repairs`` list and announces as a :class:`DataRepairWarning`, so a repaired file is never
silently different from the one on disk.

Plausible ranges
    A sample whose magnitude on any axis exceeds a unit's full scale cannot be a measurement:
    it is a transmission or parsing error, and a single such sample spoils a whole run of a
    filter that integrates the gyroscope (one 10⁶ rad/s sample raised method 3's wrist error
    on the twin's EFE run from 26 to 86 mm, unannounced). The limits are
    the largest full scales in common use for body-worn MEMS units, so they flag only what no
    such unit can report (the paper does not name the model of its units, so no datasheet of
    theirs gives a narrower range):

    * gyroscope ``GYRO_LIMIT_RAD_S`` = 2000 °/s = 34.9 rad/s: the widest range of the common
      MEMS gyroscopes (InvenSense MPU-6000/9250, Bosch BMI160: ±2000 °/s) and of units built
      on them such as the Xsens MTw Awinda; the older Xsens MTx's standard range is 1200 °/s;
    * accelerometer ``ACC_LIMIT_M_S2`` = 16 g = 156.9 m/s²: the widest range of the same parts
      (±16 g).

    The magnetometer has no range check (its unit is arbitrary in both formats).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from imututorial.conventions import GRAVITY
from imututorial.errors import DataFormatError, ImututorialWarning
from imututorial.io.files import shown_path

__all__ = [
    "ACC_LIMIT_M_S2",
    "GYRO_LIMIT_RAD_S",
    "DataRepairWarning",
    "Repair",
    "announce",
    "backwards_rows",
    "describe_rows",
    "interpolate_rows",
    "out_of_range_rows",
]

#: Gyroscope full scale used as the plausible range, rad/s (2000 °/s).
GYRO_LIMIT_RAD_S: float = math.radians(2000.0)
#: Accelerometer full scale used as the plausible range, m/s² (16 g).
ACC_LIMIT_M_S2: float = 16.0 * GRAVITY


class DataRepairWarning(ImututorialWarning):
    """A reader changed the data it read (a named :class:`Repair`; see ``repairs``); shown as
    one line ``imututorial: warning: ...`` (:func:`imututorial.errors.format_warning`)."""


@dataclass(frozen=True)
class Repair:
    """One named change a reader made to the data of a file.

    Attributes
    ----------
    kind
        The repair's name, e.g. ``"out_of_range_interpolated"``, ``"duplicate_rows_removed"``,
        ``"nan_interpolated"``, ``"time_regularised"``, ``"resampled"``,
        ``"backwards_time_replaced"``, ``"units_converted"``.
    field
        The field or column it applies to (e.g. ``"q.imu.L_upper_arm"``, ``"ua_gyro"``).
    rows
        0-based rows of the file as read (empty when the repair applies to the whole column).
    detail
        What was done, as a sentence fragment.
    """

    kind: str
    field: str
    rows: tuple[int, ...]
    detail: str

    def __str__(self) -> str:
        where = f" (rows {describe_rows(self.rows)})" if self.rows else ""
        return f"{self.kind}: {self.field}{where}: {self.detail}"


def describe_rows(rows: Sequence[int] | np.ndarray, shown: int = 5) -> str:
    """``"3, 17, 18"`` or ``"3, 17, 18, 40, 41 ... (12 rows)"`` (0-based rows)."""
    rows = [int(r) for r in np.asarray(rows).ravel()]
    text = ", ".join(str(r) for r in rows[:shown])
    if len(rows) > shown:
        text += f" ... ({len(rows)} rows)"
    return text


def announce(path: str | Path, repairs: Sequence[Repair], *, stacklevel: int = 3) -> None:
    """Issue one :class:`DataRepairWarning` per repair, naming the file (as
    :func:`~imututorial.io.files.shown_path` shows it)."""
    for r in repairs:
        warnings.warn(f"{shown_path(path)}: {r}", DataRepairWarning, stacklevel=stacklevel)


def out_of_range_rows(a: np.ndarray, limit: float) -> np.ndarray:
    """Rows (n,) bool of ``a`` (n, 3) with any axis beyond ``±limit``."""
    a = np.asarray(a, dtype=float)
    return (np.abs(a) > limit).any(axis=1)


def backwards_rows(time: np.ndarray, considered: np.ndarray | None = None) -> np.ndarray:
    """0-based rows whose time is not later than the previous considered row's time.

    ``considered`` (n,) bool restricts the check (e.g. to rows that are not drops); rows outside
    it are neither checked nor used as the previous row.
    """
    t = np.asarray(time, dtype=float)
    idx = np.arange(t.size) if considered is None else np.flatnonzero(considered)
    if idx.size < 2:
        return np.zeros(0, dtype=np.int64)
    bad = np.diff(t[idx]) <= 0
    return idx[1:][bad]


def interpolate_rows(
    a: np.ndarray,
    bad: np.ndarray,
    *,
    path: str | Path,
    field: str,
    x: np.ndarray | None = None,
    usable: np.ndarray | None = None,
) -> np.ndarray:
    """``a`` (n, k) with the ``bad`` rows replaced by linear interpolation over ``x``.

    ``x`` is the sample time (default: the row index); ``usable`` (n,) bool the rows that may
    serve as interpolation nodes (default: every row that is not bad; e.g. exclude drops).
    Rows before the first or after the last node take the nearest node. Raises
    :class:`~imututorial.errors.DataFormatError` if there is no node.
    """
    a = np.array(a, dtype=float)
    bad = np.asarray(bad, dtype=bool)
    if not bad.any():
        return a
    good = ~bad if usable is None else (~bad & np.asarray(usable, dtype=bool))
    if not good.any():
        raise DataFormatError(path, field, "no usable row to interpolate from (every row is bad)")
    x = np.arange(a.shape[0], dtype=float) if x is None else np.asarray(x, dtype=float)
    for j in range(a.shape[1]):
        a[bad, j] = np.interp(x[bad], x[good], a[good, j])
    return a
