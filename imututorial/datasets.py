"""Download, verify and cache the authors' recordings.

The recordings of Filippeschi et al. (2017) live in the authors' public GitHub repository
``eruffaldi/imu_comparison_data``. The project never redistributes them: :func:`fetch`
downloads them (with :mod:`pooch`) into a local cache, :func:`import_from_dir` copies files the
user already has into the same cache, and :func:`locate` finds an already available copy.

Every file is identified by its **git blob SHA-1** at a pinned commit (:data:`COMMIT`), i.e.
``sha1(b"blob %d\\0" % len(data) + data)``, which is the identifier git itself shows for the
file. A download is therefore verified against a value stored in this module, without trusting
the server or the mirror. (pooch's ``known_hash`` cannot express a git blob hash, so pooch is used
for the transfer only and the verification is done here.)

Where the cache is
------------------
:func:`cache_dir` decides: an explicit argument, else the environment variable
``IMUTUTORIAL_DATA``, else ``<project root>/data/recordings`` when the package is imported from
a source checkout (a directory holding ``pyproject.toml`` above the package), else the user's
cache directory ``pooch.os_cache("imututorial")``.

Safety rules
------------
* A download is written to a temporary file *in the cache directory*, verified (size when known,
  then git blob SHA-1) and only then moved to its real name with :func:`os.replace`. A bad
  download raises :class:`~imututorial.errors.VerificationError` and leaves nothing under the
  real name.
* A file already in the cache with the right hash is used as it is (reported as ``cached``).
* A file in the cache with a **wrong** hash (for instance a file the user put there by hand) is
  never overwritten or deleted: once a verified replacement is ready, the old file is renamed to
  ``<name>.corrupt-<YYYYmmddTHHMMSS>`` beside it, a :class:`UserWarning` is issued and the new
  location is listed in :attr:`FetchReport.moved_aside`. If the replacement cannot be obtained,
  the old file stays where it was.
* Files found by :func:`import_from_dir` are read, never modified.
"""

from __future__ import annotations

import ftplib
import hashlib
import logging
import os
import shutil
import tempfile
import threading
import time
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

with warnings.catch_warnings():
    # pooch imports tqdm.auto, which warns inside a Jupyter kernel without ipywidgets; the
    # book's chapters never show a download bar, and the command line uses the text bar.
    warnings.filterwarnings("ignore", message="IProgress not found")
    import pooch

from .errors import ConfigurationError, DataNotFoundError, DownloadError, VerificationError

__all__ = [
    "COMMIT",
    "DEFAULT_BASE_URL",
    "ENV_VAR",
    "FILES",
    "REPOSITORY",
    "FetchReport",
    "RemoteFile",
    "cache_dir",
    "fetch",
    "git_blob_sha1",
    "import_from_dir",
    "locate",
    "verify_file",
]

logger = logging.getLogger(__name__)

REPOSITORY = "eruffaldi/imu_comparison_data"
"""The authors' GitHub data repository (``owner/name``)."""

COMMIT = "1713319596bbdd99dab850a65a8a24aafe81f228"
"""The commit of :data:`REPOSITORY` whose files :data:`FILES` describes."""

DEFAULT_BASE_URL = f"https://github.com/{REPOSITORY}/raw/{COMMIT}/"
"""Base of the raw-file URLs; a file's repository ``path`` is appended to it."""

ENV_VAR = "IMUTUTORIAL_DATA"
"""Environment variable that overrides the default cache directory."""

_CHUNK_SIZE = 1 << 20  # bytes read at a time when hashing or copying
_DEFAULT_TIMEOUT = 60.0  # seconds, per HTTP request (connect and between bytes)
_MAX_RETRY_WAIT = 10.0  # seconds, upper bound of the wait between two attempts


@dataclass(frozen=True)
class RemoteFile:
    """One file of the authors' data repository.

    Parameters
    ----------
    name
        Local file name in the cache, e.g. ``"UpS10.mat"``. Unique within a registry.
    path
        Path of the file in the repository, e.g. ``"data/UpS10.mat"``; appended to the base URL.
    git_sha1
        Git blob SHA-1 of the file at :data:`COMMIT` (40 lowercase hex digits).
    size
        Size in bytes, or ``None`` where it is not known (then only the hash is checked).
    role
        Short tag of what the file is for: ``"static"`` (sensors lying still), ``"calibration"``
        (N-pose and T-pose), ``"session"``, ``"analysis"`` (the session analysed in the paper)
        or ``"results"`` (the authors' stored results).
    """

    name: str
    path: str
    git_sha1: str
    size: int | None
    role: str

    def url(self, base_url: str | None = None) -> str:
        """Return the download URL of the file.

        Parameters
        ----------
        base_url
            Base of the URL (a mirror laid out like the repository); :data:`DEFAULT_BASE_URL`
            when ``None``. A missing trailing ``/`` is added.

        Returns
        -------
        str
            ``base_url`` followed by ``path``.
        """
        base = DEFAULT_BASE_URL if base_url is None else str(base_url)
        if not base.endswith("/"):
            base += "/"
        return base + self.path


def _registry(*entries: RemoteFile) -> dict[str, RemoteFile]:
    return {entry.name: entry for entry in entries}


FILES: dict[str, RemoteFile] = _registry(
    RemoteFile(
        "UpS1.mat", "data/UpS1.mat", "b6ec1d07e04fd99051468b0bd3eec2ee105c3744", 135549, "static"
    ),
    RemoteFile(
        "UpS4.mat",
        "data/UpS4.mat",
        "e1370c05002c5bce9a0a51a0a0f4bbfc2ea11186",
        None,
        "calibration",
    ),
    RemoteFile(
        "UpS8.mat", "data/UpS8.mat", "a7ac56123015713a5da58deac26a972fcbbe097a", None, "session"
    ),
    RemoteFile(
        "UpS10.mat",
        "data/UpS10.mat",
        "29fa5702510d45a897ff48ca87fe198c15703b1b",
        None,
        "analysis",
    ),
    RemoteFile(
        "UpS12.mat",
        "data/UpS12.mat",
        "296f01101c83958bd055bba163b63754e1db4f5c",
        None,
        "session",
    ),
    RemoteFile(
        "UpS20.mat",
        "data/UpS20.mat",
        "77dc4ab9f8fc3afcd57b1dfca22290c25566e454",
        None,
        "session",
    ),
    RemoteFile(
        "model_res_290715_1314.mat",
        "matlab/model_res_290715_1314.mat",
        "02da2c74f303609765c96c7e279fd6d9d2d05800",
        2463754,
        "results",
    ),
)
"""Registry of the recordings (six sessions and the stored results), keyed by local name."""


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
    """

    def __init__(self) -> None:
        super().__init__()
        self.downloaded: list[str] = []
        self.cached: list[str] = []
        self.missing: list[str] = []
        self.moved_aside: dict[str, Path] = {}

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
# hashing and verification


def git_blob_sha1(path_or_bytes: str | os.PathLike[str] | bytes | bytearray | memoryview) -> str:
    """Compute the git blob SHA-1 of a file or of bytes.

    This is ``sha1(b"blob %d\\0" % len(data) + data)``, the identifier ``git hash-object``
    prints. Files are read in chunks, so large files are never held in memory.

    Parameters
    ----------
    path_or_bytes
        A path to a file, or the content itself as a bytes-like object.

    Returns
    -------
    str
        The hash as 40 lowercase hexadecimal digits.

    Raises
    ------
    DataNotFoundError
        If the path does not exist or is not a regular file.
    VerificationError
        If the file changed size while it was being read.
    """
    if isinstance(path_or_bytes, bytes | bytearray | memoryview):
        data = memoryview(path_or_bytes).cast("B")
        digest = hashlib.sha1(b"blob %d\0" % data.nbytes)
        digest.update(data)
        return digest.hexdigest()
    path = Path(path_or_bytes)
    try:
        handle = path.open("rb")
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError) as exc:
        raise DataNotFoundError(f"{path}: no such file") from exc
    with handle:
        return _hash_stream(handle, os.fstat(handle.fileno()).st_size, path)


def _hash_stream(handle: IO[bytes], size: int, label: Path, out: IO[bytes] | None = None) -> str:
    """Hash ``size`` bytes of ``handle`` as a git blob, optionally copying them to ``out``."""
    digest = hashlib.sha1(b"blob %d\0" % size)
    read = 0
    while chunk := handle.read(_CHUNK_SIZE):
        digest.update(chunk)
        read += len(chunk)
        if out is not None:
            out.write(chunk)
    if read != size:
        raise VerificationError(
            f"{label}: the file changed while it was read ({size} bytes expected, {read} read)"
        )
    return digest.hexdigest()


_memo_lock = threading.Lock()
_hash_memo: dict[tuple[str, int, int], str] = {}


def _stat_key(path: Path) -> tuple[str, int, int]:
    st = path.stat()
    return (str(path.resolve()), st.st_size, st.st_mtime_ns)


def _memo_sha1(path: Path) -> str:
    """Return the git blob SHA-1 of ``path``, remembered per (path, size, mtime)."""
    key = _stat_key(path)
    with _memo_lock:
        known = _hash_memo.get(key)
    if known is not None:
        return known
    sha1 = git_blob_sha1(path)
    with _memo_lock:
        _hash_memo[key] = sha1
    return sha1


def _remember(path: Path, sha1: str) -> None:
    with _memo_lock:
        _hash_memo[_stat_key(path)] = sha1


def _problem(path: Path, remote: RemoteFile, *, full: bool) -> str | None:
    """Describe how ``path`` differs from ``remote``, or return ``None`` if it matches.

    With ``full`` the hash is computed even when the size already differs, so the message can
    name the actual hash.
    """
    size = path.stat().st_size
    size_ok = remote.size is None or size == remote.size
    if not size_ok and not full:
        return f"size {size} bytes instead of {remote.size}"
    actual = _memo_sha1(path)
    if size_ok and actual == remote.git_sha1:
        return None
    expected_size = "" if remote.size is None else f", {remote.size} bytes"
    return f"expected git blob SHA-1 {remote.git_sha1}{expected_size}; got {actual}, {size} bytes"


def _verification_error(label: str | Path, remote: RemoteFile, problem: str) -> VerificationError:
    return VerificationError(f"{remote.name} ({label}) does not match the registry: {problem}")


def verify_file(path: str | os.PathLike[str], remote: RemoteFile | str) -> Path:
    """Check that a file has the registered size and git blob SHA-1.

    Parameters
    ----------
    path
        The file to check.
    remote
        Its registry entry, or a name of :data:`FILES`.

    Returns
    -------
    Path
        ``path``, when it matches.

    Raises
    ------
    DataNotFoundError
        If ``path`` is not a file.
    VerificationError
        If the size or the hash differs; the message names the expected and the actual hash.
    """
    entry = _lookup(remote, FILES) if isinstance(remote, str) else remote
    file = Path(path)
    if not file.is_file():
        raise DataNotFoundError(f"{file}: no such file")
    problem = _problem(file, entry, full=True)
    if problem is not None:
        raise _verification_error(file, entry, problem)
    return file


def _matches(path: Path, remote: RemoteFile) -> bool:
    return path.is_file() and _problem(path, remote, full=False) is None


# --------------------------------------------------------------------------------------------
# registry look-up and cache location


def _lookup(name: str, files: Mapping[str, RemoteFile]) -> RemoteFile:
    """Find a registry entry by local name, repository path or name without suffix."""
    if name in files:
        return files[name]
    for entry in files.values():
        if name in (entry.path, Path(entry.name).stem):
            return entry
    known = ", ".join(sorted(files))
    raise ConfigurationError(f"unknown data file {name!r}; known files: {known}")


def _select(names: str | Iterable[str] | None, files: Mapping[str, RemoteFile]) -> list[RemoteFile]:
    if names is None:
        return list(files.values())
    if isinstance(names, str):
        names = [names]
    selected: list[RemoteFile] = []
    for name in names:
        entry = _lookup(name, files)
        if entry not in selected:
            selected.append(entry)
    return selected


def _source_checkout_root(package_dir: Path | None = None) -> Path | None:
    """Return the project root if the package is imported from a source checkout."""
    package = Path(__file__).resolve().parent if package_dir is None else package_dir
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
            f"{target} did not match the registered git blob SHA-1; it was kept as {aside} "
            "and replaced by a verified copy (delete it if you do not need it)"
        )
        logger.warning(message)
        warnings.warn(message, UserWarning, stacklevel=3)
    os.replace(tmp, target)
    _remember(target, sha1)


def _temp_path(directory: Path, name: str) -> Path:
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{name}.", suffix=".part")
    os.close(fd)
    return Path(tmp)


# --------------------------------------------------------------------------------------------
# download


def _downloader(url: str, progress: bool, timeout: float) -> Any:
    scheme = url.split("://", 1)[0].lower() if "://" in url else ""
    if scheme in ("http", "https"):
        return pooch.HTTPDownloader(progressbar=progress, timeout=timeout)
    if scheme == "ftp":
        return pooch.FTPDownloader(progressbar=progress, timeout=timeout)
    raise ConfigurationError(
        f"unsupported URL {url!r}: base_url must start with http://, https:// or ftp:// "
        "(use import_from_dir for files on disk)"
    )


def _transfer_error(exc: BaseException, url: str, attempts: int) -> DownloadError:
    import requests  # imported lazily, as pooch does

    tries = f"{attempts} attempt{'s' if attempts != 1 else ''}"
    status: int | None = None
    if isinstance(exc, requests.HTTPError) and exc.response is not None:
        status = exc.response.status_code
        reason = exc.response.reason or ""
        detail = f"HTTP {status} {reason}".rstrip()
        if status == 404:
            detail += " (the file does not exist at this address; check base_url)"
    else:
        detail = f"{type(exc).__name__}: {exc}"
    error = DownloadError(f"could not download {url}: {detail}, after {tries}")
    error.url = url  # type: ignore[attr-defined]
    error.status = status  # type: ignore[attr-defined]
    return error


def _download(
    remote: RemoteFile,
    url: str,
    tmp: Path,
    *,
    retries: int,
    retry_wait: float,
    progress: bool,
    timeout: float,
) -> None:
    """Download ``url`` into ``tmp`` with pooch, retrying on connection and HTTP errors."""
    import requests  # imported lazily, as pooch does

    downloader = _downloader(url, progress, timeout)
    attempts = 1 + retries
    for attempt in range(1, attempts + 1):
        try:
            logger.info(
                "downloading %s from %s (attempt %d/%d)", remote.name, url, attempt, attempts
            )
            downloader(url, str(tmp), None)
            return
        # Connection and HTTP errors are retried; other OSErrors (disk full, permissions)
        # are local problems and propagate at once.
        except (
            requests.RequestException,
            ConnectionError,
            TimeoutError,
            EOFError,
            ftplib.Error,
        ) as exc:
            if attempt == attempts:
                raise _transfer_error(exc, url, attempts) from exc
            wait = min(retry_wait * 2 ** (attempt - 1), _MAX_RETRY_WAIT)
            logger.info("download of %s failed (%s); retrying in %.1f s", url, exc, wait)
            time.sleep(wait)


def fetch(
    names: str | Iterable[str] | None = None,
    *,
    cache: str | os.PathLike[str] | None = None,
    base_url: str | None = None,
    retries: int = 3,
    progress: bool = True,
    timeout: float = _DEFAULT_TIMEOUT,
    retry_wait: float = 1.0,
    files: Mapping[str, RemoteFile] | None = None,
) -> FetchReport:
    """Download recordings into the cache and verify them.

    Parameters
    ----------
    names
        File names of the registry (``"UpS10.mat"``; the repository path ``"data/UpS10.mat"``
        and the bare stem ``"UpS10"`` are accepted too). A single string is one name. ``None``
        means every file of the registry.
    cache
        Cache directory; see :func:`cache_dir` for the default. Created if needed.
    base_url
        Base URL of a mirror laid out like the repository (each file's ``path`` is appended);
        :data:`DEFAULT_BASE_URL` when ``None``.
    retries
        Extra attempts after a connection error or an HTTP error status (so ``1 + retries``
        attempts in all), with a wait of ``retry_wait``, ``2 * retry_wait``, ... seconds (at most
        10 s) in between. A file that arrives but fails verification is not retried.
    progress
        Show a tqdm progress bar per download.
    timeout
        Seconds to wait for the server (to connect, and between two received bytes).
    retry_wait
        Wait in seconds before the first retry.
    files
        Registry to use instead of :data:`FILES` (for mirrors with other files and for tests).

    Returns
    -------
    FetchReport
        Mapping of each requested name to its verified path in the cache; ``.downloaded`` and
        ``.cached`` say which files were transferred and which were already there, and
        ``.moved_aside`` lists wrong cached files that were renamed (see the module docstring).

    Raises
    ------
    ConfigurationError
        For an unknown name, a negative ``retries`` or ``timeout``, an unsupported URL scheme or
        a cache location that cannot be created.
    DownloadError
        If a file cannot be downloaded after the retries; the message names the URL and, for an
        HTTP error, the status (e.g. ``HTTP 404``).
    VerificationError
        If a downloaded file has the wrong size or hash; the message names the file and the
        expected and actual hashes. Nothing is left under the file's name in the cache.

    Notes
    -----
    Files are processed in order; those obtained before an error stay in the cache (verified).
    A file in the cache with a wrong hash is renamed to ``<name>.corrupt-<timestamp>`` only
    once a verified replacement has been downloaded; a :class:`UserWarning` says so.
    """
    registry = FILES if files is None else files
    if retries < 0:
        raise ConfigurationError(f"retries must be >= 0, got {retries}")
    if not timeout > 0:
        raise ConfigurationError(f"timeout must be > 0 seconds, got {timeout}")
    if retry_wait < 0:
        raise ConfigurationError(f"retry_wait must be >= 0 seconds, got {retry_wait}")
    selected = _select(names, registry)
    directory = _prepare_cache(cache)
    report = FetchReport()
    for remote in selected:
        target = directory / remote.name
        if _matches(target, remote):
            logger.info("%s: already in the cache (%s)", remote.name, target)
            report[remote.name] = target
            report.cached.append(remote.name)
            continue
        url = remote.url(base_url)
        tmp = _temp_path(directory, remote.name)
        try:
            _download(
                remote,
                url,
                tmp,
                retries=retries,
                retry_wait=retry_wait,
                progress=progress,
                timeout=timeout,
            )
            problem = _problem(tmp, remote, full=True)
            if problem is not None:
                raise _verification_error(url, remote, problem)
            _install(tmp, target, remote.git_sha1, report, remote.name)
        finally:
            tmp.unlink(missing_ok=True)
        report[remote.name] = target
        report.downloaded.append(remote.name)
    return report


# --------------------------------------------------------------------------------------------
# files the user already has


def _candidates(directory: Path, remote: RemoteFile) -> list[Path]:
    found: list[Path] = []
    for candidate in (directory / remote.name, directory / remote.path):
        if candidate.is_file() and candidate not in found:
            found.append(candidate)
    return found


def import_from_dir(
    directory: str | os.PathLike[str],
    names: str | Iterable[str] | None = None,
    *,
    cache: str | os.PathLike[str] | None = None,
    files: Mapping[str, RemoteFile] | None = None,
) -> FetchReport:
    """Copy recordings the user already has into the cache, after verifying them.

    Each file is looked up as ``directory/<name>`` and then as ``directory/<path>`` (a copy of
    the repository). Every file found is verified *before* anything is copied; the source files
    are only read.

    Parameters
    ----------
    directory
        Directory holding the files.
    names
        Names to import (as for :func:`fetch`); ``None`` means every registry file that is
        present.
    cache
        Cache directory; see :func:`cache_dir`.
    files
        Registry to use instead of :data:`FILES`.

    Returns
    -------
    FetchReport
        Mapping of each available name to its path in the cache; ``.downloaded`` lists the files
        copied, ``.cached`` those already in the cache with the right hash and ``.missing`` the
        registry files not found in ``directory`` (only when ``names`` is ``None``).

    Raises
    ------
    DataNotFoundError
        If ``directory`` does not exist, or a file named explicitly in ``names`` is not in it.
    VerificationError
        If a file found has the wrong size or hash; nothing is copied at all then.
    ConfigurationError
        For an unknown name or a cache location that cannot be created.
    """
    source_dir = Path(directory).expanduser()
    if not source_dir.is_dir():
        raise DataNotFoundError(f"{source_dir}: no such directory")
    registry = FILES if files is None else files
    explicit = names is not None
    selected = _select(names, registry)
    report = FetchReport()

    plan: list[tuple[RemoteFile, Path]] = []
    for remote in selected:
        found = _candidates(source_dir, remote)
        if not found:
            if explicit:
                raise DataNotFoundError(
                    f"{remote.name} is not in {source_dir} (looked for {remote.name} and "
                    f"{remote.path})"
                )
            report.missing.append(remote.name)
            continue
        source = found[0]
        problem = _problem(source, remote, full=True)
        if problem is not None:
            raise _verification_error(source, remote, problem)
        plan.append((remote, source))

    target_dir = _prepare_cache(cache)
    for remote, source in plan:
        target = target_dir / remote.name
        if _matches(target, remote):
            report[remote.name] = target
            report.cached.append(remote.name)
            continue
        tmp = _temp_path(target_dir, remote.name)
        try:
            with source.open("rb") as src, tmp.open("wb") as dst:
                sha1 = _hash_stream(src, os.fstat(src.fileno()).st_size, source, out=dst)
            if sha1 != remote.git_sha1:  # the source changed after it was verified
                raise _verification_error(
                    source, remote, f"expected git blob SHA-1 {remote.git_sha1}; got {sha1}"
                )
            shutil.copystat(source, tmp)
            _install(tmp, target, sha1, report, remote.name)
        finally:
            tmp.unlink(missing_ok=True)
        report[remote.name] = target
        report.downloaded.append(remote.name)
    return report


def locate(
    name: str,
    *,
    search: Iterable[str | os.PathLike[str]] = (),
    cache: str | os.PathLike[str] | None = None,
    files: Mapping[str, RemoteFile] | None = None,
) -> Path | None:
    """Find an already available, verified copy of a recording.

    The cache is looked at first, then each directory of ``search`` (as ``<dir>/<name>`` and
    ``<dir>/<path>``). Nothing is downloaded or copied. A file with the wrong content is
    skipped (and logged). Hashes are remembered in memory per (path, size, modification time),
    so asking again for a big file is cheap.

    Parameters
    ----------
    name
        A registry name (or repository path, or stem), as for :func:`fetch`.
    search
        Extra directories to look in after the cache, e.g. ``["../shared/data"]``.
    cache
        Cache directory; see :func:`cache_dir`.
    files
        Registry to use instead of :data:`FILES`.

    Returns
    -------
    Path or None
        The first verified file found, or ``None``.

    Raises
    ------
    ConfigurationError
        For a name that is not in the registry.
    """
    remote = _lookup(name, FILES if files is None else files)
    places = [cache_dir(cache)] + [Path(d).expanduser() for d in search]
    for place in places:
        for candidate in _candidates(place, remote):
            if _matches(candidate, remote):
                return candidate
            logger.info("%s: %s does not match the registry, skipped", remote.name, candidate)
    return None


def reference_data_dirs() -> list[Path]:
    """Folders besides the cache where verified copies of the recordings may already be.

    The developers' and CI machines have the authors' small files in ``shared/data`` beside the
    project checkout. The environment variable ``IMUTUTORIAL_REFERENCE_DATA`` (folders separated
    by ``os.pathsep``) replaces that default; set it to an empty string to use the cache only.
    Only existing folders are returned.
    """
    if "IMUTUTORIAL_REFERENCE_DATA" in os.environ:
        dirs = [Path(p) for p in os.environ["IMUTUTORIAL_REFERENCE_DATA"].split(os.pathsep) if p]
    elif (root := _source_checkout_root()) is not None:
        dirs = [root.parent / "shared" / "data"]
    else:
        dirs = []
    return [d for d in dirs if d.is_dir()]


def find(name: str, *, cache: str | os.PathLike[str] | None = None) -> Path | None:
    """A verified local copy of ``name``: the cache, then :func:`reference_data_dirs`."""
    return locate(name, search=reference_data_dirs(), cache=cache)
