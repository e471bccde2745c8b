"""The exception types of imututorial.

Every error that bad input can cause is raised as a subclass of :class:`ImututorialError`,
so callers (and the command line) can catch one type and show a message without a traceback.
Messages name the file, the field and what was expected.
"""

from __future__ import annotations

from pathlib import Path

__all__ = [
    "ConfigurationError",
    "DataFormatError",
    "DataNotFoundError",
    "DownloadError",
    "FallbackWarning",
    "ImututorialError",
    "VerificationError",
]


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


class FallbackWarning(UserWarning):
    """A step fell back to a documented, weaker choice because the data did not support the
    default one (e.g. an offset-only magnetometer fit, a dropped optional unit, run indices
    derived from the data), or the data contradict an assumption (the N/T-pose convention).
    The message names the file, the unit or run, and what was done."""
