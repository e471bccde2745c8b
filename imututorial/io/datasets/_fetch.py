"""Getting the files: download from the pinned repository, or copy from a folder the user has."""

from __future__ import annotations

import ftplib
import http.client
import logging
import os
import shutil
import time
import warnings
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

with warnings.catch_warnings():
    # pooch imports tqdm.auto, which warns inside a Jupyter kernel without ipywidgets; the
    # book's chapters never show a download bar, and the command line uses the text bar.
    warnings.filterwarnings("ignore", message="IProgress not found")
    import pooch

from imututorial.errors import ConfigurationError, DataNotFoundError, DownloadError

from ._cache import FetchReport, _dataset_dir, _install, _temp_path, _write_notice
from ._registry import Dataset, RemoteFile, _candidates, _dataset, _select
from ._verify import _hash_stream, _matches, _problem, _verification_error

logger = logging.getLogger(__package__)

_DEFAULT_TIMEOUT = 60.0  # seconds, per HTTP request (connect and between bytes)
_MAX_RETRY_WAIT = 10.0  # seconds, upper bound of the wait between two attempts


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


def _causes(exc: BaseException) -> Iterator[BaseException]:
    """``exc``, the exceptions in its ``args`` and its causes, depth first, each once."""
    seen: set[int] = set()
    todo = [exc]
    while todo:
        e = todo.pop()
        if id(e) in seen:
            continue
        seen.add(id(e))
        yield e
        todo += [a for a in e.args if isinstance(a, BaseException)]
        todo += [c for c in (e.__cause__, e.__context__) if c is not None]


def _what_happened(exc: BaseException, timeout: float | None) -> str:
    """What a failed transfer saw, in words: the bytes received before the connection closed,
    or how long the server sent nothing; else the exception itself."""
    import requests  # imported lazily, as pooch does

    for e in _causes(exc):
        if isinstance(e, http.client.IncompleteRead):  # urllib3's: counts; http.client's: bytes
            got = e.partial if isinstance(e.partial, int) else len(e.partial)
            total = f" of {got + e.expected:,}" if isinstance(e.expected, int) else ""
            return f"the connection closed after {got:,}{total} bytes"
    if isinstance(exc, requests.ConnectTimeout) and timeout is not None:
        return f"no answer to the connection within {timeout:g} s (timeout={timeout:g})"
    timed_out = isinstance(exc, requests.Timeout | TimeoutError) or any(
        "timed out" in str(e).lower() for e in _causes(exc)
    )
    if timed_out and timeout is not None:
        return f"no data for {timeout:g} s (the server stalled; timeout={timeout:g})"
    return f"{type(exc).__name__}: {exc}"


def _transfer_error(
    exc: BaseException, url: str, attempts: int, timeout: float | None = None
) -> DownloadError:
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
        detail = " ".join(_what_happened(exc, timeout).split())  # one line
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
                raise _transfer_error(exc, url, attempts, timeout) from exc
            wait = min(retry_wait * 2 ** (attempt - 1), _MAX_RETRY_WAIT)
            logger.info("download of %s failed (%s); retrying in %.1f s", url, exc, wait)
            time.sleep(wait)


def _check_transfer(retries: int, timeout: float, retry_wait: float) -> None:
    """Refuse a negative ``retries``, a ``timeout`` that is not positive, a negative wait."""
    if retries < 0:
        raise ConfigurationError(f"retries must be >= 0, got {retries}")
    if not timeout > 0:
        raise ConfigurationError(f"timeout must be > 0 seconds, got {timeout}")
    if retry_wait < 0:
        raise ConfigurationError(f"retry_wait must be >= 0 seconds, got {retry_wait}")


def _download_verified(remote: RemoteFile, url: str, tmp: Path, **transfer: Any) -> None:
    """Download ``url`` into ``tmp`` (:func:`_download`, with its ``transfer`` options) and check
    it against the registry entry ``remote``; a mismatch raises ``VerificationError``."""
    _download(remote, url, tmp, **transfer)
    problem = _problem(tmp, remote, full=True)
    if problem is not None:
        raise _verification_error(url, remote, problem)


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
    dataset: str | Dataset | None = None,
) -> FetchReport:
    """Download files of a data set (by default the recordings) into the cache and verify them.

    Parameters
    ----------
    names
        File names of the registry (``"UpS10.mat"``; the repository path ``"data/UpS10.mat"``
        and the bare stem ``"UpS10"`` are accepted too). A single string is one name. ``None``
        means every file of the registry. For BROAD, :func:`broad_names` gives the names of
        chosen trials.
    cache
        Cache directory; see :func:`cache_dir` for the default. Created if needed. A data set
        with a :attr:`Dataset.subdir` goes into that folder of the cache.
    base_url
        Base URL of a mirror laid out like the repository (each file's ``path`` is appended);
        the data set's :attr:`Dataset.base_url` (:data:`DEFAULT_BASE_URL` for the recordings)
        when ``None``.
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
        Registry to use instead of the data set's (for mirrors with other files and for tests).
    dataset
        ``"recordings"`` (default), ``"broad"`` or a :class:`Dataset`. A data set with a
        licence gets its :data:`NOTICE_FILE` (source, licence, citation) written beside the
        files.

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
        If a file cannot be downloaded after the retries; the one-line message names the URL
        and what happened: the HTTP status (e.g. ``HTTP 404``), the bytes received before the
        connection closed, or the seconds without data (``timeout``); no partial file is kept.
    VerificationError
        If a downloaded file has the wrong size or hash; the message names the file and the
        expected and actual hashes. Nothing is left under the file's name in the cache.

    Notes
    -----
    Files are processed in order; those obtained before an error stay in the cache (verified).
    A cached file with a wrong hash is renamed to ``<name>.corrupt-<timestamp>`` only once a
    verified replacement is in; an :class:`~imututorial.errors.ImututorialWarning` says so.
    """
    source = _dataset(dataset)
    registry = source.files if files is None else files
    _check_transfer(retries, timeout, retry_wait)
    selected = _select(names, registry)
    directory = _dataset_dir(cache, source)
    transfer = dict(retries=retries, retry_wait=retry_wait, progress=progress, timeout=timeout)
    report = FetchReport()
    report.root = directory
    try:
        for remote in selected:
            target = directory / remote.name
            if _matches(target, remote):
                logger.info("%s: already in the cache (%s)", remote.name, target)
                report[remote.name] = target
                report.cached.append(remote.name)
                continue
            url = remote.url(source.base_url if base_url is None else base_url)
            tmp = _temp_path(directory, remote.name)
            try:
                _download_verified(remote, url, tmp, **transfer)
                _install(tmp, target, remote.git_sha1, report, remote.name)
            finally:
                tmp.unlink(missing_ok=True)
            report[remote.name] = target
            report.downloaded.append(remote.name)
    finally:
        if len(report):  # the licence and citation go wherever the data is
            report.notice = _write_notice(directory, source)
    return report


# --------------------------------------------------------------------------------------------
# files the user already has


def import_from_dir(
    directory: str | os.PathLike[str],
    names: str | Iterable[str] | None = None,
    *,
    cache: str | os.PathLike[str] | None = None,
    files: Mapping[str, RemoteFile] | None = None,
    dataset: str | Dataset | None = None,
    strict: bool = True,
) -> FetchReport:
    """Copy files of a data set the user already has into the cache, after verifying them.

    Each file is looked up as ``directory/<name>``, ``directory/<path>`` (a copy of the
    repository), then its aliases; every one is verified before any is copied (read only).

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
        Registry to use instead of the data set's.
    dataset
        ``"recordings"`` (default), ``"broad"`` or a :class:`Dataset`, as for :func:`fetch`.
    strict
        ``True`` (default): a file that does not verify stops the import before anything is
        copied. ``False``: every good file is imported, the others listed in ``.rejected``.

    Returns
    -------
    FetchReport
        Mapping of each available name to its path in the cache; ``.downloaded`` lists the files
        copied, ``.cached`` those already in the cache with the right hash, ``.missing`` the
        registry files not in ``directory`` (``names`` ``None``), ``.rejected`` (not ``strict``).

    Raises
    ------
    DataNotFoundError
        If ``directory`` does not exist, or a file named explicitly in ``names`` is not in it.
    VerificationError
        If a file found has the wrong size or hash (``strict``); nothing is copied at all then.
    ConfigurationError
        For an unknown name or a cache location that cannot be created.
    """
    source_dir = Path(directory).expanduser()
    if not source_dir.is_dir():
        raise DataNotFoundError(f"{source_dir}: no such directory")
    source_set = _dataset(dataset)
    registry = source_set.files if files is None else files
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
        if problem is None:
            plan.append((remote, source))
        elif strict:
            raise _verification_error(source, remote, problem)
        else:
            report.rejected[remote.name] = str(_verification_error(source, remote, problem))
    target_dir = _dataset_dir(cache, source_set)
    report.root = target_dir
    if plan:
        report.notice = _write_notice(target_dir, source_set)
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
