"""The subject's segment lengths: the ``lengths.csv`` file beside the sessions.

Every method needs the subject's upper-arm and forearm lengths
(``ArmCalibration.upper_arm_length_mm``, ``forearm_length_mm``). A user
measures them with a tape on the subject and writes them beside the sessions, as a plain CSV
file named ``lengths.csv`` (:data:`LENGTHS_FILE`) with a header row and one row per measured
segment::

    side,segment,length_mm
    L,upper_arm,312
    L,forearm,251
    R,upper_arm,309
    R,forearm,252

* ``side``: ``L``, ``R`` or ``both`` (one measurement for both arms);
* ``segment``: ``upper_arm`` (shoulder joint centre to elbow: acromion to the lateral
  epicondyle, less the few mm from the acromion down to the joint centre) or ``forearm``
  (elbow to wrist: lateral epicondyle to the radial styloid);
* ``length_mm``: the length in mm, within :data:`PLAUSIBLE_MM` (an adult's upper arm is about
  280-370 mm, the forearm 220-290 mm).

Further columns (e.g. ``note``), blank lines and lines starting with ``#`` are ignored; a
side that is given needs both segments. :func:`read_lengths` reads the file (each problem is
one :class:`~imututorial.errors.DataFormatError` naming the file, the row and what was
expected), :func:`write_lengths` writes it (the digital twin writes its subject's lengths
with a drawn tape error), :func:`parse_lengths` reads the command line's ``--lengths UA,FA``.

Which lengths a run gets (:func:`imututorial.pipelines.reproduce.session_lengths`): the lengths
passed in (``reproduce(..., lengths_mm=...)``, ``--lengths``), else the session folder's file, else,
for the authors' own recordings recognised by content (:func:`is_authors_recording`), the authors'
:data:`AUTHORS_MM`, else :func:`anthropometric_lengths` of
:data:`FALLBACK_STATURE_M` with a :class:`~imututorial.errors.FallbackWarning`.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from imututorial.errors import ConfigurationError, DataFormatError, DataNotFoundError
from imututorial.io import datasets  # known_file looked up at call time (tests patch it)
from imututorial.io.files import temp_file_beside

__all__ = [
    "AUTHORS_MM",
    "FALLBACK_STATURE_M",
    "FOREARM_FRACTION",
    "LENGTHS_FILE",
    "PLAUSIBLE_MM",
    "SEGMENTS",
    "UPPER_ARM_FRACTION",
    "SegmentLengths",
    "anthropometric_lengths",
    "check_lengths",
    "is_authors_recording",
    "parse_lengths",
    "read_lengths",
    "write_lengths",
]

#: The file name of the lengths beside the sessions.
LENGTHS_FILE = "lengths.csv"
#: The segments of the file, in the order of ``(upper arm, forearm)``.
SEGMENTS: tuple[str, str] = ("upper_arm", "forearm")
#: Lengths accepted as a human upper arm or forearm (mm); a value outside is a typing error
#: (metres or cm for mm, a swapped column), not a subject.
PLAUSIBLE_MM: tuple[float, float] = (150.0, 500.0)
#: The authors' subject (``par.la``, ``par.lf`` of their code, mm); used only for their own
#: recordings (:func:`is_authors_recording`).
AUTHORS_MM: tuple[float, float] = (280.0, 265.0)
#: Upper arm (shoulder joint centre to elbow) and forearm (elbow to wrist) as fractions of the
#: stature H: the segment-length fractions of Drillis & Contini (1966) as tabulated by Winter
#: (2009, *Biomechanics and Motor Control of Human Movement*, 4th ed., Fig. 4.1).
UPPER_ARM_FRACTION, FOREARM_FRACTION = 0.186, 0.146
#: The stature of the fallback (m), the mean of the men's 1.756 m and the women's 1.629 m of
#: the anthropometric survey ANSUR II (Gordon et al. 2014, NATICK/TR-15/007). A subject of
#: unknown sex and stature is best guessed by the middle of the population; an adult's own
#: segment lengths differ from it by a few cm, which is why the fallback warns.
FALLBACK_STATURE_M = 1.69

_SIDES = {"L": ("L",), "R": ("R",), "both": ("L", "R")}


@dataclass(frozen=True)
class SegmentLengths:
    """Upper-arm and forearm lengths (mm) by side (``"L"``, ``"R"``) and where they come from
    (``source``: the file, or how they were made)."""

    by_side: Mapping[str, tuple[float, float]]
    source: str

    def of(self, side: str) -> tuple[float, float] | None:
        """``(upper arm, forearm)`` in mm of ``side``, or ``None`` when it was not measured."""
        return self.by_side.get(side)


def check_lengths(upper_arm_mm: float, forearm_mm: float, what: str) -> tuple[float, float]:
    """``(upper arm, forearm)`` as floats if both are plausible human lengths in mm
    (:data:`PLAUSIBLE_MM`), else a :class:`~imututorial.errors.ConfigurationError` naming
    ``what`` was given."""
    lo, hi = PLAUSIBLE_MM
    out = []
    for name, v in zip(("upper arm", "forearm"), (upper_arm_mm, forearm_mm), strict=True):
        try:
            x = float(v)
        except (TypeError, ValueError):
            x = math.nan
        if not (lo <= x <= hi):
            raise ConfigurationError(
                f"{what}: {name} length {v!r}: expected a length in mm within {lo:g}-{hi:g} "
                "(upper arm, forearm, e.g. 300,250)"
            )
        out.append(x)
    return out[0], out[1]


def parse_lengths(text: str, what: str = "--lengths") -> tuple[float, float]:
    """``"UA,FA"`` (mm, e.g. ``"312,251"``) as ``(upper arm, forearm)``, checked
    (:func:`check_lengths`)."""
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) != 2 or not all(parts):
        raise ConfigurationError(
            f"{what} {text!r}: expected two lengths in mm, upper arm and forearm, separated by "
            "a comma (e.g. 300,250)"
        )
    return check_lengths(parts[0], parts[1], f"{what} {text!r}")


def read_lengths(path: str | os.PathLike[str]) -> SegmentLengths:
    """The segment lengths of a ``lengths.csv`` file (the format: the module doc).

    Raises
    ------
    DataNotFoundError
        No such file.
    DataFormatError
        A missing column, an unknown side or segment, a length that is not a plausible number
        of mm, a segment given twice, or a side with only one of its segments.
    """
    path = Path(path)
    if not path.is_file():
        raise DataNotFoundError(f"{path}: no such file")
    with path.open(newline="", encoding="utf-8-sig") as fh:
        lines = [(i, ln) for i, ln in enumerate(fh, 1) if ln.strip() and not ln.startswith("#")]
    if not lines:
        raise DataFormatError(path, None, "empty: expected a header side,segment,length_mm")
    rows = list(csv.reader([ln for _, ln in lines]))
    header = [h.strip() for h in rows[0]]
    missing = [c for c in ("side", "segment", "length_mm") if c not in header]
    if missing:
        raise DataFormatError(
            path, None, f"header {header}: missing column(s) {missing} (side,segment,length_mm)"
        )
    col = {c: header.index(c) for c in ("side", "segment", "length_mm")}
    got: dict[tuple[str, str], float] = {}
    for (lineno, _), row in zip(lines[1:], rows[1:], strict=True):
        where = f"line {lineno}"
        cells = [c.strip() for c in row] + [""] * len(header)
        side, seg, text = (cells[col[c]] for c in ("side", "segment", "length_mm"))
        if side not in _SIDES:
            raise DataFormatError(path, f"{where}: side", f"{side!r}: expected L, R or both")
        if seg not in SEGMENTS:
            raise DataFormatError(
                path, f"{where}: segment", f"{seg!r}: expected upper_arm or forearm"
            )
        lo, hi = PLAUSIBLE_MM
        try:
            mm = float(text)
        except ValueError:
            mm = math.nan
        if not (lo <= mm <= hi):
            raise DataFormatError(
                path,
                f"{where}: length_mm",
                f"{text!r}: expected a length in mm within {lo:g}-{hi:g}",
            )
        for s in _SIDES[side]:
            if (s, seg) in got:
                raise DataFormatError(path, f"{where}", f"{s} {seg} is given twice")
            got[(s, seg)] = mm
    by_side = {}
    for s in ("L", "R"):
        have = [seg for seg in SEGMENTS if (s, seg) in got]
        if len(have) == 1:
            lack = next(seg for seg in SEGMENTS if seg not in have)
            raise DataFormatError(path, None, f"side {s} has {have[0]} but no {lack}")
        if have:
            by_side[s] = (got[(s, "upper_arm")], got[(s, "forearm")])
    if not by_side:
        raise DataFormatError(path, None, "no lengths: expected rows side,segment,length_mm")
    return SegmentLengths(by_side, str(path))


def write_lengths(path: str | os.PathLike[str], lengths: SegmentLengths) -> Path:
    """Write ``lengths`` as a ``lengths.csv`` file (lengths to 0.1 mm; replaced atomically)."""

    path = Path(path)
    fd, tmp = temp_file_beside(path)
    try:
        with os.fdopen(fd, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(["side", "segment", "length_mm"])
            for side, pair in lengths.by_side.items():
                for seg, mm in zip(SEGMENTS, pair, strict=True):
                    w.writerow([side, seg, f"{mm:.1f}"])
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)
    return path


def anthropometric_lengths(stature_m: float = FALLBACK_STATURE_M) -> tuple[float, float]:
    """``(upper arm, forearm)`` in mm of a subject of stature ``stature_m`` (Winter's
    fractions :data:`UPPER_ARM_FRACTION`, :data:`FOREARM_FRACTION`)."""
    return 1000.0 * UPPER_ARM_FRACTION * stature_m, 1000.0 * FOREARM_FRACTION * stature_m


def is_authors_recording(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is the authors' analysis recording ``UpS10.mat``, by content: its git
    blob SHA-1 equals the registry's (:data:`imututorial.io.datasets.FILES`), whatever the file's
    name. A path that is not a file is not."""

    return datasets.known_file(path) == "UpS10.mat"
