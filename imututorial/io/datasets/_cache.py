"""The cache: where it is, the report of a fetch, and the atomic install of a verified file.

The public data defined here is documented in the package's ``__init__``, where the API
reference reads it.
"""

from __future__ import annotations

import logging
import os
import time
import warnings
from pathlib import Path

with warnings.catch_warnings():
    # pooch imports tqdm.auto, which warns inside a Jupyter kernel without ipywidgets; the
    # book's chapters never show a download bar, and the command line uses the text bar.
    warnings.filterwarnings("ignore", message="IProgress not found")
    import pooch

from imututorial.errors import ConfigurationError, ImututorialWarning
from imututorial.io.files import shown_path, temp_file_beside

from ._registry import NOTICE_FILE, Dataset
from ._verify import _remember

logger = logging.getLogger(__package__)

ENV_VAR = "IMUTUTORIAL_DATA"


class FetchReport(dict[str, Path]):
    """Result of :func:`fetch` and :func:`import_from_dir`.

    A ``dict`` mapping each available file name to its verified path in the cache, with the
    outcome per file in extra attributes.

    Attributes
    ----------
    downloaded : list of str
        Files downloaded (by :func:`fetch`) or copied (by :func:`import_from_dir`) this time.
    cached : list of str
        Files that were already in the cache with the right hash, left untouched.
    missing : list of str
        Files not found (only :func:`import_from_dir`, for files that were not named
        explicitly).
    moved_aside : dict[str, pathlib.Path]
        Files that were in the cache with a wrong hash and have been renamed, with their new
        path (``<name>.corrupt-<timestamp>``).
    root : pathlib.Path or None
        The folder the names are relative to (the cache, or ``<cache>/broad`` for BROAD).
    notice : pathlib.Path or None
        The :data:`NOTICE_FILE` written beside a data set with a licence (source, licence and
        citation), else ``None``.
    unregistered : list of str
        Files a Zenodo record offers that are not in the registry (not fetched).
    rejected : dict[str, str]
        Files :func:`import_from_dir` found but did not import (``strict=False``): name → the
        one-line reason (wrong size or hash).
    """

    def __init__(self) -> None:
        super().__init__()
        self.downloaded: list[str] = []
        self.cached: list[str] = []
        self.missing: list[str] = []
        self.moved_aside: dict[str, Path] = {}
        self.root: Path | None = None
        self.notice: Path | None = None
        self.unregistered: list[str] = []
        self.rejected: dict[str, str] = {}

    @property
    def paths(self) -> dict[str, Path]:
        """A plain copy of the name-to-path mapping (a ``dict``, name → ``Path``)."""
        return dict(self)

    def __repr__(self) -> str:
        return (
            f"FetchReport(paths={dict(self)!r}, downloaded={self.downloaded!r}, "
            f"cached={self.cached!r}, missing={self.missing!r}, "
            f"moved_aside={self.moved_aside!r})"
        )


# --------------------------------------------------------------------------------------------
# cache location


def _source_checkout_root(package_dir: Path | None = None) -> Path | None:
    """Return the project root if the package is imported from a source checkout.

    ``package_dir`` is the ``imututorial`` folder (default: the one this module is in, two
    levels up from ``io/datasets/``); the root is the folder above it, when it holds
    ``pyproject.toml``.
    """
    package = Path(__file__).resolve().parents[2] if package_dir is None else package_dir
    root = package.parent
    return root if (root / "pyproject.toml").is_file() else None


def cache_dir(path: str | os.PathLike[str] | None = None) -> Path:
    """Return the directory where the recordings are cached.

    The directory is not created here; :func:`fetch` and :func:`import_from_dir` create it.

    Parameters
    ----------
    path
        Explicit directory. Takes precedence over everything else.

    Returns
    -------
    Path
        In order of precedence: ``path``; the environment variable ``IMUTUTORIAL_DATA`` (when
        set and not empty); ``<project root>/data/recordings`` when the package is imported from
        a source checkout (the directory above the package holds ``pyproject.toml``); otherwise
        ``pooch.os_cache("imututorial")`` (e.g. ``~/.cache/imututorial`` on Linux). ``~`` is
        expanded and the result is absolute.
    """
    if path is not None:
        chosen = Path(path)
    elif os.environ.get(ENV_VAR):
        chosen = Path(os.environ[ENV_VAR])
    elif (root := _source_checkout_root()) is not None:
        chosen = root / "data" / "recordings"
    else:
        chosen = Path(pooch.os_cache("imututorial"))
    return chosen.expanduser().absolute()


def _prepare_cache(cache: str | os.PathLike[str] | None) -> Path:
    directory = cache_dir(cache)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigurationError(f"cannot create the cache directory {directory}: {exc}") from exc
    if not directory.is_dir():
        raise ConfigurationError(f"the cache location {directory} is not a directory")
    return directory


# --------------------------------------------------------------------------------------------
# installing a verified file into the cache


def _aside_name(target: Path) -> Path:
    stamp = time.strftime("%Y%m%dT%H%M%S")
    candidate = target.with_name(f"{target.name}.corrupt-{stamp}")
    counter = 1
    while candidate.exists():
        candidate = target.with_name(f"{target.name}.corrupt-{stamp}-{counter}")
        counter += 1
    return candidate


def _install(tmp: Path, target: Path, sha1: str, report: FetchReport, name: str) -> None:
    """Move the verified ``tmp`` to ``target``, renaming a wrong existing file first."""
    if target.exists() or target.is_symlink():
        aside = _aside_name(target)
        os.rename(target, aside)
        report.moved_aside[name] = aside
        message = (
            f"{shown_path(target)} did not match the registered git blob SHA-1; it was kept as "
            f"{shown_path(aside)} and replaced by a verified copy (delete it if you do not need "
            "it)"
        )
        logger.warning(message)
        warnings.warn(message, ImututorialWarning, stacklevel=3)
    os.replace(tmp, target)
    _remember(target, sha1)


def _temp_path(directory: Path, name: str) -> Path:
    """A new empty temporary file beside ``directory / name`` (same folder, so renaming is atomic;
    the user's umask).

    ``name`` may contain folders (``data_hdf5/02_x.hdf5``); they are created.
    """
    target = directory / name
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = temp_file_beside(target, suffix=".part")
    os.close(fd)
    return tmp


def _dataset_dir(cache: str | os.PathLike[str] | None, dataset: Dataset) -> Path:
    """Create and return the folder of ``dataset`` in the cache."""
    directory = _prepare_cache(cache)
    if dataset.subdir:
        directory = directory / dataset.subdir
        try:
            directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigurationError(f"cannot create the folder {directory}: {exc}") from exc
    return directory


def _write_notice(directory: Path, dataset: Dataset) -> Path | None:
    """Write :meth:`Dataset.notice` to ``directory/NOTICE_FILE`` (atomically; once)."""
    if not dataset.licence:
        return None
    target = directory / NOTICE_FILE
    text = dataset.notice()
    if target.is_file() and target.read_text(encoding="utf-8", errors="replace") == text:
        return target
    tmp = _temp_path(directory, NOTICE_FILE)
    try:
        tmp.write_text(text, encoding="utf-8")
        tmp.chmod(0o666 & ~_umask())
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)
    return target


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
