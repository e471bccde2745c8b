"""The Zenodo copy of the recordings: the record found through the REST API, its files checked
against Zenodo's MD5 and our git blob SHA-1s.

The public data defined here is documented in the package's ``__init__``, where the API
reference reads it.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from imututorial.errors import (
    ConfigurationError,
    DataNotFoundError,
    DownloadError,
    VerificationError,
)

from ._cache import FetchReport, _dataset_dir, _install, _temp_path
from ._fetch import _DEFAULT_TIMEOUT, _download
from ._registry import COMMIT, FILES, RECORDINGS, RemoteFile, _select
from ._verify import _CHUNK_SIZE, _matches

PAPER_DOI = "10.3390/s17061257"

ZENODO_API = "https://zenodo.org/api"

ZENODO_ENV_VAR = "IMUTUTORIAL_ZENODO_API"


@dataclass(frozen=True)
class ZenodoFile:
    """One file of a Zenodo record, as the API publishes it.

    Parameters
    ----------
    key
        File name in the record.
    size
        Size in bytes, or ``None`` when the API does not give it.
    md5
        The MD5 checksum the API publishes (``"md5:<hex>"`` there), as 32 hex digits.
    url
        Download URL.
    """

    key: str
    size: int | None
    md5: str
    url: str


@dataclass(frozen=True)
class ZenodoRecord:
    """A Zenodo record: identifier, title, landing page and files."""

    id: str
    title: str
    url: str
    files: tuple[ZenodoFile, ...]


def _zenodo_api(api: str | None) -> str:
    base = api or os.environ.get(ZENODO_ENV_VAR) or ZENODO_API
    if not base.startswith(("http://", "https://")):
        raise ConfigurationError(f"Zenodo API {base!r}: expected an http:// or https:// URL")
    return base.rstrip("/")


def _get_json(url: str, params: Mapping[str, str] | None, timeout: float) -> Any:
    import requests  # imported lazily, as pooch does

    try:
        response = requests.get(url, params=params, timeout=timeout)
    except requests.RequestException as exc:
        raise DownloadError(f"could not query {url}: {type(exc).__name__}: {exc}") from exc
    if response.status_code == 404:
        raise DataNotFoundError(f"{response.url}: HTTP 404 (no such Zenodo record)")
    if not response.ok:
        raise DownloadError(f"could not query {response.url}: HTTP {response.status_code}")
    try:
        return response.json()
    except ValueError as exc:
        raise DownloadError(f"{response.url}: the answer is not JSON ({exc})") from exc


def _doi_of(text: str) -> str:
    text = text.strip().lower()
    for prefix in ("https://doi.org/", "http://doi.org/", "https://dx.doi.org/", "doi:"):
        if text.startswith(prefix):
            text = text[len(prefix) :]
    return text


def _bad_answer(where: str, field: str, problem: str) -> DownloadError:
    """The API answered, but not as documented."""
    return DownloadError(f"{where}: unexpected answer, field '{field}': {problem}")


def _parse_record(hit: Mapping[str, Any], where: str) -> ZenodoRecord:
    try:
        record_id = str(hit["id"])
        metadata = hit.get("metadata", {})
        files = []
        for entry in hit.get("files", []) or []:
            checksum = str(entry["checksum"])
            algorithm, _, digest = checksum.partition(":")
            if algorithm.lower() != "md5" or len(digest) != 32:
                raise _bad_answer(
                    where,
                    f"files[{entry.get('key')}].checksum",
                    f"expected md5:<32 hex>, got {checksum!r}",
                )
            links = entry.get("links", {})
            url = links.get("content") or links.get("download") or links.get("self")
            if not url:
                raise _bad_answer(where, f"files[{entry.get('key')}].links", "no download link")
            size = entry.get("size", entry.get("filesize"))
            files.append(
                ZenodoFile(
                    str(entry.get("key", entry.get("filename"))),
                    None if size is None else int(size),
                    digest.lower(),
                    str(url),
                )
            )
        landing = hit.get("links", {}).get("html") or f"record {record_id}"
        return ZenodoRecord(record_id, str(metadata.get("title", "")), str(landing), tuple(files))
    except (KeyError, TypeError, AttributeError, ValueError) as exc:
        raise _bad_answer(where, "hits", f"unexpected record layout ({exc})") from exc


def _zenodo_query(doi: str) -> str:
    """Search for records that reference ``doi``: the field of today's API (InvenioRDM) and
    the legacy one; the answer is filtered on ``metadata.related_identifiers`` anyway."""
    return f'metadata.related_identifiers.identifier:"{doi}" OR related.identifier:"{doi}"'


def _references(hit: Mapping[str, Any], doi: str) -> bool:
    metadata = hit.get("metadata", {}) or {}
    related = metadata.get("related_identifiers", []) or []
    return any(_doi_of(str(r.get("identifier", ""))) == doi for r in related)


def zenodo_record(
    doi: str = PAPER_DOI,
    *,
    api: str | None = None,
    record: str | None = None,
    timeout: float = _DEFAULT_TIMEOUT,
    files: Mapping[str, RemoteFile] | None = None,
) -> ZenodoRecord:
    """Find the Zenodo record of the recordings through the REST API.

    The records that reference ``doi`` (``related.identifier``) and hold at least one file of
    the registry are the candidates; versions of one record (same ``conceptrecid``) count as one,
    the newest is taken.

    Parameters
    ----------
    doi
        The DOI the record references (the paper's, :data:`PAPER_DOI`).
    api
        API base URL; default ``$IMUTUTORIAL_ZENODO_API``, else :data:`ZENODO_API`.
    record
        A record id to use directly (when the search finds several).
    timeout
        Seconds to wait for the server.
    files
        Registry the record's files are matched against (default :data:`FILES`).

    Returns
    -------
    ZenodoRecord
        The one matching record.

    Raises
    ------
    DataNotFoundError
        If no record references the DOI with registry files (or ``record`` does not exist).
    ConfigurationError
        If several different records match; the message lists them (choose with ``record``).
    DownloadError
        If the API cannot be reached.
    """
    base = _zenodo_api(api)
    registry = FILES if files is None else files
    wanted = _doi_of(doi)
    if record is not None:
        url = f"{base}/records/{record}"
        return _parse_record(_get_json(url, None, timeout), url)
    url = f"{base}/records"
    answer = _get_json(url, {"q": _zenodo_query(wanted), "size": "100"}, timeout)
    try:
        hits = list(answer["hits"]["hits"])
    except (KeyError, TypeError) as exc:
        raise _bad_answer(url, "hits.hits", f"expected a search result ({exc})") from exc
    newest: dict[str, Mapping[str, Any]] = {}
    for hit in hits:
        if not _references(hit, wanted):
            continue
        if not any(str(f.get("key")) in registry for f in hit.get("files", []) or []):
            continue
        concept = str(hit.get("conceptrecid", hit.get("id")))
        if concept not in newest or int(hit["id"]) > int(newest[concept]["id"]):
            newest[concept] = hit
    if not newest:
        raise DataNotFoundError(
            f"no Zenodo record at {base} references doi:{wanted} with the recordings "
            f"({len(hits)} search results); use the GitHub copy: `imututorial fetch`"
        )
    if len(newest) > 1:
        listing = "; ".join(
            f"{h['id']}: {h.get('metadata', {}).get('title', '')}" for h in newest.values()
        )
        raise ConfigurationError(
            f"{len(newest)} Zenodo records reference doi:{wanted} ({listing}): choose one with "
            "--record ID"
        )
    return _parse_record(next(iter(newest.values())), url)


def _hash_both(path: Path) -> tuple[str, str]:
    """MD5 and git blob SHA-1 of a file, in one pass."""
    size = path.stat().st_size
    md5 = hashlib.md5(usedforsecurity=False)
    sha1 = hashlib.sha1(b"blob %d\0" % size)
    with path.open("rb") as handle:
        while chunk := handle.read(_CHUNK_SIZE):
            md5.update(chunk)
            sha1.update(chunk)
    return md5.hexdigest(), sha1.hexdigest()


def _check_zenodo_copy(
    tmp: Path, remote: RemoteFile, offered: ZenodoFile, found: ZenodoRecord
) -> str:
    """The git blob SHA-1 of the downloaded ``tmp``, once it matches the size and MD5 Zenodo
    publishes for it (``offered``) and the pinned GitHub copy (``remote``); else
    ``VerificationError``."""
    size = tmp.stat().st_size
    md5, sha1 = _hash_both(tmp)
    label = f"Zenodo record {found.id}"
    if offered.size is not None and size != offered.size:
        raise VerificationError(
            f"{remote.name} ({label}): {size} bytes, Zenodo publishes {offered.size}"
        )
    if md5 != offered.md5:
        raise VerificationError(
            f"{remote.name} ({label}): MD5 {md5}, Zenodo publishes md5:{offered.md5}"
        )
    if sha1 != remote.git_sha1 or (remote.size is not None and size != remote.size):
        raise VerificationError(
            f"{remote.name} ({label}) matches Zenodo's MD5 but is not the GitHub copy "
            f"at {COMMIT[:7]}: git blob SHA-1 {sha1}, expected {remote.git_sha1}"
        )
    return sha1


def fetch_zenodo(
    names: str | Iterable[str] | None = None,
    *,
    cache: str | os.PathLike[str] | None = None,
    api: str | None = None,
    record: str | None = None,
    doi: str = PAPER_DOI,
    retries: int = 3,
    progress: bool = True,
    timeout: float = _DEFAULT_TIMEOUT,
    retry_wait: float = 1.0,
    files: Mapping[str, RemoteFile] | None = None,
) -> FetchReport:
    """Download the recordings from their Zenodo record (see :func:`zenodo_record`).

    Each file is checked against the MD5 checksum (and size) Zenodo publishes and, since the
    record's files carry the names of the GitHub copy, against our git blob SHA-1 of
    :data:`FILES` too: a file that differs from the pinned GitHub copy is rejected. Files of the
    record that are not in the registry are listed in ``.unregistered`` and not fetched. The
    cache, the atomic install and the moving aside of wrong cached files are those of
    :func:`fetch`.

    Parameters
    ----------
    names
        Registry names; ``None``: every registry file the record holds.
    cache, retries, progress, timeout, retry_wait, files
        As for :func:`fetch`.
    api, record, doi
        As for :func:`zenodo_record`.

    Returns
    -------
    FetchReport
        As for :func:`fetch`, with ``.record`` (the :class:`ZenodoRecord`), ``.unregistered`` and
        ``.missing`` (registry files the record does not hold, when ``names`` is ``None``).

    Raises
    ------
    DataNotFoundError
        No matching record, or a file named in ``names`` is not in it.
    VerificationError
        A file does not match Zenodo's MD5 or size, or our git blob SHA-1; nothing is installed
        under its name.
    ConfigurationError, DownloadError
        As for :func:`fetch` and :func:`zenodo_record`.
    """
    registry = FILES if files is None else files
    if retries < 0:
        raise ConfigurationError(f"retries must be >= 0, got {retries}")
    found = zenodo_record(doi, api=api, record=record, timeout=timeout, files=registry)
    by_key = {f.key: f for f in found.files}
    explicit = names is not None
    selected = _select(names, registry)
    directory = _dataset_dir(cache, RECORDINGS)
    report = FetchReport()
    report.root = directory
    report.record = found  # type: ignore[attr-defined]
    report.unregistered = sorted(k for k in by_key if k not in registry)
    transfer = dict(retries=retries, retry_wait=retry_wait, progress=progress, timeout=timeout)
    for remote in selected:
        offered = by_key.get(remote.name)
        if offered is None:
            if explicit:
                raise DataNotFoundError(
                    f"{remote.name} is not in Zenodo record {found.id} (it has: "
                    f"{', '.join(sorted(by_key)) or 'no files'})"
                )
            report.missing.append(remote.name)
            continue
        target = directory / remote.name
        if _matches(target, remote):
            report[remote.name] = target
            report.cached.append(remote.name)
            continue
        tmp = _temp_path(directory, remote.name)
        try:
            _download(remote, offered.url, tmp, **transfer)
            sha1 = _check_zenodo_copy(tmp, remote, offered, found)
            _install(tmp, target, sha1, report, remote.name)
        finally:
            tmp.unlink(missing_ok=True)
        report[remote.name] = target
        report.downloaded.append(remote.name)
    return report
