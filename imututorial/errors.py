"""The exception and warning types of imututorial, and how its warnings are shown.

Every error that bad input can cause is raised as a subclass of :class:`ImututorialError`,
so callers (and the command line) can catch one type and show a message without a traceback.
Messages name the file, the field and what was expected.

Every repair and fallback is a subclass of :class:`ImututorialWarning` and shows as one line
``imututorial: warning: <message>``, without the package's source path and line that Python
prints for a warning: :func:`install_warning_format` (run when ``imututorial`` is
imported, so the same in the command line, the book's chapters and your own scripts) makes
``warnings.formatwarning`` print the package's warnings so, and every other warning as
before.
"""

from __future__ import annotations

import warnings
from pathlib import Path

__all__ = [
    "WARNING_PREFIX",
    "ConfigurationError",
    "DataFormatError",
    "DataNotFoundError",
    "DownloadError",
    "FallbackWarning",
    "ImututorialError",
    "ImututorialWarning",
    "VerificationError",
    "format_warning",
    "install_warning_format",
]

#: How every warning of the package starts when shown.
WARNING_PREFIX = "imututorial: warning: "


class ImututorialError(Exception):
    """Base class of every error imututorial raises on purpose."""


class DataFormatError(ImututorialError, ValueError):
    """A data file exists but its content is not what the reader expects.

    Parameters
    ----------
    path
        The file that was read.
    field
        The field (MATLAB struct path such as ``q.imu.L_upper_arm``) or ``None`` for the file
        as a whole.
    problem
        What is wrong and what was expected, as a sentence fragment.
    """

    def __init__(self, path: str | Path, field: str | None, problem: str):
        self.path = Path(path)
        self.field = field
        self.problem = problem
        where = f"{self.path}" if field is None else f"{self.path}, field '{field}'"
        super().__init__(f"{where}: {problem}")


class DataNotFoundError(ImututorialError, FileNotFoundError):
    """A file the user asked for (or a step needs) does not exist."""


class DownloadError(ImututorialError):
    """A file could not be downloaded (network, server or HTTP error)."""


class VerificationError(ImututorialError):
    """A file's content does not match its registered checksum or size."""


class ConfigurationError(ImututorialError, ValueError):
    """An option or parameter value is out of its allowed range."""


class ImututorialWarning(UserWarning):
    """Base class of every warning imututorial issues on purpose (a repair, a fallback); shown
    as one line ``imututorial: warning: ...`` (:func:`format_warning`)."""


class FallbackWarning(ImututorialWarning):
    """A step fell back to a documented, weaker choice because the data did not support the
    default one (e.g. an offset-only magnetometer fit, a dropped optional unit, run indices
    derived from the data), or the data contradict an assumption (the N/T-pose convention).
    The message names the file, the unit or run, and what was done."""


_ORIGINAL_FORMAT = warnings.formatwarning


def format_warning(message, category, filename, lineno, line=None) -> str:
    """``warnings.formatwarning`` that shows an :class:`ImututorialWarning` as one line
    ``imututorial: warning: <message>`` (no source path or line number) and every other
    warning as Python does."""
    if isinstance(category, type) and issubclass(category, ImututorialWarning):
        return f"{WARNING_PREFIX}{message}\n"
    return _ORIGINAL_FORMAT(message, category, filename, lineno, line)


def install_warning_format() -> None:
    """Make ``warnings.formatwarning`` :func:`format_warning` (idempotent; a formatter
    installed by someone else is kept for the other warnings)."""
    global _ORIGINAL_FORMAT
    if warnings.formatwarning is not format_warning:
        _ORIGINAL_FORMAT = warnings.formatwarning
        warnings.formatwarning = format_warning
