"""Long recordings in the plain table format (:mod:`imututorial.io.imu_table`), read in pieces.

:func:`read_imu_chunks` yields a recording as consecutive
:class:`~imututorial.io.imu_table.ImuTable` pieces of at most ``chunk_rows`` rows, each with
every check and repair of
:func:`~imututorial.io.imu_table.read_imu_table` (the same code, on the piece's rows), so that a
recording of any length is never in memory at once. HDF5 pieces are read as slices of the
datasets; a CSV is parsed ``chunk_rows`` lines at a time.

What needs the whole recording is done once, on the time column alone (8 bytes a row): the
time checks (NaN, backwards, gaps, jitter) and the sample period ``dt`` (the median step of the
whole file, the same as :func:`~imututorial.io.imu_table.read_imu_table`'s), which every piece
carries. A recording that needs ``resample=True`` or has duplicated rows cannot be read in
pieces (an error says so): read it whole. Rows named in messages and repairs are the file's.
A NaN run or an out-of-range run that spans two pieces is repaired within each piece (the
neighbours across the cut are not used).
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Literal

import numpy as np

from imututorial.errors import ConfigurationError, DataFormatError, DataNotFoundError
from imututorial.io.imu_table import (
    HDF5_SUFFIXES,
    JITTER_TOLERANCE,
    ImuTable,
    RowNames,
    check_options,
    check_separators,
    check_time,
    csv_metadata,
    numeric_columns,
    read_hdf5_columns,
    validated,
)
from imututorial.io.validation import DataRepairWarning, Repair

__all__ = ["count_rows", "read_imu_chunks"]


def count_rows(path: str | Path) -> int:
    """The number of data rows of a table file (HDF5: the ``time`` dataset's length; CSV: its
    lines after the metadata and the header), without reading its values."""
    path = Path(path)
    if not path.is_file():
        raise DataNotFoundError(f"{path}: no such file")
    if path.suffix.lower() in HDF5_SUFFIXES:
        import h5py

        try:
            with h5py.File(path, "r") as fh:
                return int(fh["time"].shape[0]) if "time" in fh else 0
        except OSError as exc:
            raise DataFormatError(path, None, f"not a readable HDF5 file ({exc})") from exc
    _, n_meta = csv_metadata(path)
    lines = 0
    last = b"\n"
    with path.open("rb") as fh:
        while block := fh.read(1 << 20):
            lines += block.count(b"\n")
            last = block[-1:]
    lines += last != b"\n"  # a last line without its newline
    return max(0, lines - n_meta - 1)


def _time_column(path: Path, chunk_rows: int) -> np.ndarray:
    """The whole time column (checked numbers)."""
    if path.suffix.lower() in HDF5_SUFFIXES:
        import h5py

        try:
            fh = h5py.File(path, "r")
        except OSError as exc:
            raise DataFormatError(path, None, f"not a readable HDF5 file ({exc})") from exc
        with fh:
            if "time" not in fh or not isinstance(fh["time"], h5py.Dataset):
                raise DataFormatError(path, "time", "missing: expected a dataset 'time' (n,) in s")
            return np.asarray(fh["time"][()], dtype=float).ravel()
    parts = [cols["time"] for _, cols in _csv_pieces(path, chunk_rows, usecols=("time",))]
    return np.concatenate(parts) if parts else np.zeros(0)


def _csv_pieces(path: Path, chunk_rows: int, usecols=None):
    """``(offset, columns)`` of consecutive pieces of a CSV table."""
    import pandas as pd

    n_meta = csv_metadata(path)[1]
    check_separators(path, n_meta)
    pick = None if usecols is None else (lambda c: str(c).strip() in usecols)
    try:
        reader = pd.read_csv(
            path,
            skiprows=n_meta,
            dtype=str,
            skipinitialspace=True,
            chunksize=chunk_rows,
            usecols=pick,
        )
        offset = 0
        for df in reader:
            yield offset, numeric_columns(path, df, RowNames(n_meta + 2, offset))
            offset += len(df)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, ValueError) as exc:
        raise DataFormatError(path, None, f"not a readable CSV table: {exc}") from exc


def read_imu_chunks(
    path: str | Path,
    *,
    chunk_rows: int,
    nan: Literal["error", "interpolate"] = "error",
    max_nan_run: int = 5,
    jitter_tolerance: float = JITTER_TOLERANCE,
    out_of_range: Literal["interpolate", "error", "keep"] = "interpolate",
) -> Iterator[ImuTable]:
    """The recording at ``path`` as consecutive validated pieces of at most ``chunk_rows`` rows
    (options as :func:`~imututorial.io.imu_table.read_imu_table`; module docstring).

    Each piece is an :class:`~imututorial.io.imu_table.ImuTable` with the whole file's ``dt``;
    its ``repairs`` are the piece's (rows of the file), the time repairs of the whole file on
    the first piece only. The repairs are not announced as warnings (the caller prints them).

    Raises
    ------
    DataNotFoundError, DataFormatError, ConfigurationError
        As :func:`~imututorial.io.imu_table.read_imu_table`; a DataFormatError also for a
        recording that needs resampling or has duplicated rows.
    """
    check_options(nan, max_nan_run, jitter_tolerance, out_of_range)
    if isinstance(chunk_rows, bool) or not isinstance(chunk_rows, int) or chunk_rows < 2:
        raise ConfigurationError(f"chunk_rows must be a whole number ≥ 2, got {chunk_rows!r}")
    path = Path(path)
    if not path.is_file():
        raise DataNotFoundError(f"{path}: no such file")
    dt, time_repairs = _whole_time(path, chunk_rows, jitter_tolerance)
    hdf5 = path.suffix.lower() in HDF5_SUFFIXES
    pieces = _hdf5_pieces(path, chunk_rows) if hdf5 else _csv_pieces(path, chunk_rows)
    meta = read_hdf5_columns(path, slice(0, 0))[0] if hdf5 else csv_metadata(path)[0]
    for offset, cols in _no_short_tail(pieces):
        where = RowNames(None if hdf5 else csv_metadata(path)[1] + 2, offset)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DataRepairWarning)
            piece = validated(
                path, meta, cols, where, nan, max_nan_run, False, jitter_tolerance, out_of_range
            )
        repairs = [
            dataclasses.replace(r, rows=tuple(i + offset for i in r.rows))
            for r in piece.repairs
            if r.kind != "time_regularised"
        ]
        if offset == 0:
            repairs = time_repairs + repairs
        yield dataclasses.replace(piece, dt=dt, repairs=tuple(repairs))


def _no_short_tail(pieces):
    """The pieces, a last piece of one row joined to the one before (a piece needs two rows
    for its time checks)."""
    held = None
    for offset, cols in pieces:
        if held is not None and cols["time"].size < 2:
            held = (held[0], {k: np.concatenate([v, cols[k]]) for k, v in held[1].items()})
            continue
        if held is not None:
            yield held
        held = (offset, cols)
    if held is not None:
        yield held


def _hdf5_pieces(path: Path, chunk_rows: int):
    n = count_rows(path)
    for a in range(0, n, chunk_rows):
        _, cols, _ = read_hdf5_columns(path, slice(a, min(a + chunk_rows, n)))
        yield a, cols


def _whole_time(path: Path, chunk_rows: int, tolerance: float) -> tuple[float, list[Repair]]:
    """The whole file's ``dt`` and time repairs, from its time column alone."""
    t = _time_column(path, chunk_rows)
    repairs: list[Repair] = []
    cols = {"time": t}
    _, n_meta = (None, None) if path.suffix.lower() in HDF5_SUFFIXES else csv_metadata(path)
    where = RowNames(None if n_meta is None else n_meta + 2)
    dt = check_time(path, where, cols, {}, False, tolerance, repairs)
    removed = [r for r in repairs if r.kind == "duplicate_rows_removed"]
    if removed:
        raise DataFormatError(
            path,
            "time",
            f"time repeats at {where.rows(np.asarray(removed[0].rows))}: a recording read in "
            "pieces needs one row per time (read it whole to remove duplicated rows)",
        )
    return dt, repairs
