"""Small output helpers: atomic file writes, paths as a reader should see them, Markdown tables.

Files written through :func:`atomic_write_bytes` (and the other writers of the package, which
create their temporary files with :func:`temp_file_beside`) get the permissions of any new
file of the user, ``0o666 & ~umask``; :func:`tempfile.mkstemp` alone would leave them 0600.

``figure_png`` (a matplotlib figure's PNG bytes) moved to :func:`imututorial.viz.plots.figure_png`
without a re-export here: ``io`` imports neither matplotlib nor ``viz``.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import pandas as pd


__all__ = [
    "atomic_write_bytes",
    "atomic_write_text",
    "current_umask",
    "markdown_table",
    "shown_path",
    "temp_file_beside",
]


def current_umask() -> int:
    """The process's file-creation mask (read without changing it where the OS allows)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)  # elsewhere: set and restore (not thread-safe, but brief)
    os.umask(mask)
    return mask


def temp_file_beside(path: str | Path, suffix: str = ".tmp") -> tuple[int, Path]:
    """A new temporary file in the folder of ``path``, for an atomic replace of ``path``.

    Like :func:`tempfile.mkstemp` (returns an open descriptor and the path; the caller closes
    and removes it), but with the permissions of a new file of the user (``0o666 & ~umask``),
    which the file keeps when it is renamed to ``path``.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~current_umask())
    except BaseException:
        os.close(fd)
        Path(tmp).unlink(missing_ok=True)
        raise
    return fd, Path(tmp)


def shown_path(path: str | Path, start: str | Path | None = None, *, up: int = 0) -> str:
    """``path`` as a message shows it: relative to ``start`` (default: the working folder)
    when that is shorter and climbs at most ``up`` folders out of ``start``, else absolute.

    Messages of the package and the command line use ``up=0``: a path inside the working
    folder prints relative (``data/recordings/UpS1.mat``), anything else absolute, so the
    line means the same wherever the user and the file are. The book's chapters execute in
    ``book/`` and pass ``up=2``, so that a file beside the checkout prints as
    ``../../shared/data`` rather than the build machine's absolute path.
    """
    if up < 0:
        raise ValueError(f"shown_path: up must be >= 0, got {up}")
    path = Path(os.path.abspath(path))
    start = Path(os.path.abspath(start if start is not None else Path.cwd()))
    try:
        rel = Path(os.path.relpath(path, start))
    except ValueError:  # another drive (Windows): no relative form
        return path.as_posix()
    text = rel.as_posix()
    if rel.parts.count("..") <= up and len(text) < len(path.as_posix()):
        return text
    return path.as_posix()


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file and ``os.replace``.

    A reader never sees a half-written file, and an interrupted write leaves the old file.
    The file gets the user's umask (``0o666 & ~umask``), as a plain ``open(path, "wb")`` would.
    """
    path = Path(path)
    fd, tmp = temp_file_beside(path)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def _fmt(v: object) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "–"
        return f"{v:.4g}" if abs(v) < 1 else f"{v:.2f}"
    return str(v)


def markdown_table(df: pd.DataFrame, floatfmt: dict[str, str] | None = None) -> str:
    """A GitHub-flavoured Markdown table of ``df`` (no index)."""
    floatfmt = floatfmt or {}
    cols = list(df.columns)
    lines = ["| " + " | ".join(map(str, cols)) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for _, row in df.iterrows():
        cells = []
        for c in cols:
            v = row[c]
            if c in floatfmt and isinstance(v, float) and not math.isnan(v):
                cells.append(format(v, floatfmt[c]))
            else:
                cells.append(_fmt(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
