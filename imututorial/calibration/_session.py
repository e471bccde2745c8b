"""What every part reads a session with: the arm's units, and checked rows and streams.

Private part of :mod:`imututorial.calibration`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from imututorial.errors import ConfigurationError, DataFormatError
from imututorial.io.recording import ImuStream, Session

# The two segments every method tracks (documented where the package re-exports it).
ARM_SEGMENTS: tuple[str, ...] = ("upper_arm", "forearm")

# Rows of a session: a slice, 0-based positions or a boolean mask; None: every row.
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
