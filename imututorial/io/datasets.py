"""Download, verify and cache the data sets: the authors' recordings and BROAD.

The recordings of Filippeschi et al. (2017) live in the authors' public GitHub repository
``eruffaldi/imu_comparison_data`` (:data:`RECORDINGS`); the BROAD benchmark in
``dlaidig/broad`` (:data:`BROAD`, CC BY 4.0). The project never redistributes them:
:func:`fetch` downloads them (with :mod:`pooch`) into a local cache, :func:`import_from_dir`
copies files the user already has into the same cache, :func:`fetch_zenodo` takes the
recordings from the paper's Zenodo record instead, and :func:`find` is the one look-up every
chapter, benchmark and command uses (the cache, then the reference copies of
:func:`reference_data_dirs`).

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
* :func:`find` never returns a BROAD folder in which a registered file fails verification.
"""

from __future__ import annotations

import ftplib
import hashlib
import logging
import os
import shutil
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

from imututorial.errors import (
    ConfigurationError,
    DataNotFoundError,
    DownloadError,
    VerificationError,
)
from imututorial.io.files import shown_path, temp_file_beside

__all__ = [
    "BOOK_NEEDS",
    "BROAD",
    "BROAD_BOOK_TRIALS",
    "BROAD_COMMIT",
    "BROAD_FILES",
    "BROAD_REPOSITORY",
    "COMMIT",
    "DATASETS",
    "DEFAULT_BASE_URL",
    "ENV_VAR",
    "FILES",
    "NOTICE_FILE",
    "PAPER_DOI",
    "RECORDINGS",
    "REFERENCE_ENV_VAR",
    "REPOSITORY",
    "ZENODO_API",
    "ZENODO_ENV_VAR",
    "BookNeed",
    "Dataset",
    "FetchReport",
    "RemoteFile",
    "ZenodoFile",
    "ZenodoRecord",
    "broad_names",
    "cache_dir",
    "explain_missing",
    "fetch",
    "fetch_zenodo",
    "find",
    "git_blob_sha1",
    "import_from_dir",
    "known_file",
    "locate",
    "reference_data_dirs",
    "verify_file",
    "zenodo_record",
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
        or ``"results"`` (the authors' stored results); for BROAD (:data:`BROAD_FILES`)
        ``"licence"``, ``"groups"`` (``trials.json``), ``"trial-hdf5"``, ``"trial-mat"`` or
        ``"published"`` (the dataset authors' results).
    aliases
        Other relative paths under which a local copy may hold the file (looked at by
        :func:`import_from_dir` and :func:`locate` after ``name`` and ``path``), e.g. the
        licence that a copy names ``LICENSE_CC-BY-4.0.txt`` and the repository ``LICENSE``.
    """

    name: str
    path: str
    git_sha1: str
    size: int | None
    role: str
    aliases: tuple[str, ...] = ()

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


# --------------------------------------------------------------------------------------------
# data sets: the recordings and BROAD


@dataclass(frozen=True)
class Dataset:
    """A data set :func:`fetch` can download: where it comes from, its files and its terms.

    Attributes
    ----------
    key
        Short name used on the command line (``"recordings"``, ``"broad"``).
    title
        One-line description.
    repository
        GitHub repository (``owner/name``) the files come from.
    commit
        The pinned commit of ``repository`` whose files :attr:`files` describes.
    files
        Registry of the files, keyed by local name (a path relative to :attr:`subdir` of the
        cache, e.g. ``"data_hdf5/trials.json"``).
    base_url
        Base of the raw-file URLs at :attr:`commit`; a file's repository ``path`` is appended.
    subdir
        Folder below the cache directory where the files go (``""``: the cache itself).
    reference_subdirs
        Folders below a reference folder (see :func:`reference_data_dirs`) where a copy of the
        data set may be, e.g. ``("data",)`` for ``../shared/data``.
    licence
        Licence of the data, or ``None`` where the source does not state one.
    citation
        How to cite the data set, or ``None``.
    """

    key: str
    title: str
    repository: str
    commit: str
    files: Mapping[str, RemoteFile]
    base_url: str
    subdir: str = ""
    reference_subdirs: tuple[str, ...] = ()
    licence: str | None = None
    citation: str | None = None

    def notice(self) -> str:
        """Return the text printed on download and written beside the files (:data:`NOTICE_FILE`).

        Returns
        -------
        str
            Title, source at the pinned commit, licence and citation, one per line.
        """
        lines = [
            self.title,
            f"Source: https://github.com/{self.repository} at commit {self.commit}",
        ]
        if self.licence:
            lines.append(f"Licence: {self.licence}")
        if self.citation:
            lines.append(f"Cite: {self.citation}")
        return "\n".join(lines) + "\n"


NOTICE_FILE = "SOURCE-AND-LICENCE.txt"
"""Name of the file :func:`fetch` writes beside a data set that has a licence."""

RECORDINGS = Dataset(
    key="recordings",
    title="The recordings of Filippeschi et al. (2017), Sensors 17(6):1257",
    repository=REPOSITORY,
    commit=COMMIT,
    files=FILES,
    base_url=DEFAULT_BASE_URL,
    subdir="",
    reference_subdirs=("data",),
    licence=None,
    citation=(
        "Filippeschi, Schmitz, Haddadin, Ruffaldi, Avizzano, Ragusa, Sabatini, Sidoti, "
        "Frisoli, Sensors 17(6):1257, 2017, doi:10.3390/s17061257"
    ),
)
"""The authors' recordings (:data:`FILES`), cached directly in :func:`cache_dir`."""

BROAD_REPOSITORY = "dlaidig/broad"
"""The BROAD data set's GitHub repository."""

BROAD_COMMIT = "7e2f8189bb4a3ac91eae32c69b6bc87f08a6e2ad"
"""The commit of :data:`BROAD_REPOSITORY` whose files :data:`BROAD_FILES` describes."""

BROAD_BOOK_TRIALS: tuple[int, ...] = (2, 7, 16, 30, 31)
"""The BROAD trials the book's chapters run on (what ``imututorial fetch broad`` fetches)."""


def _read_broad_registry() -> dict[str, RemoteFile]:
    """Read the BROAD registry shipped with the package (``registry/broad.csv``).

    Columns: ``name`` (path below the BROAD root in the cache), ``path`` (in the repository),
    ``git_blob_sha1``, ``size`` (bytes; empty when unknown) and ``role``. The rows are the data
    files of BROAD's ``registry.csv`` at :data:`BROAD_COMMIT` (39 trials in HDF5 and MATLAB
    format, both ``trials.json``, the licence) and the dataset authors' published results
    (``example_code/out`` in the repository, ``published_results`` below the root here).
    """
    import csv
    from importlib import resources

    text = resources.files(__package__).joinpath("registry", "broad.csv").read_text("utf-8")
    entries = []
    for row in csv.DictReader(text.splitlines()):
        aliases = ("LICENSE",) if row["role"] == "licence" else ()
        size = int(row["size"]) if row["size"] else None
        entries.append(
            RemoteFile(row["name"], row["path"], row["git_blob_sha1"], size, row["role"], aliases)
        )
    return _registry(*entries)


BROAD_FILES: dict[str, RemoteFile] = _read_broad_registry()
"""Registry of BROAD (trials in both formats, ``trials.json``, licence, published results)."""

BROAD = Dataset(
    key="broad",
    title="BROAD: Berlin Robust Orientation Estimation Assessment Dataset",
    repository=BROAD_REPOSITORY,
    commit=BROAD_COMMIT,
    files=BROAD_FILES,
    base_url=f"https://raw.githubusercontent.com/{BROAD_REPOSITORY}/{BROAD_COMMIT}/",
    subdir="broad",
    reference_subdirs=("datasets/broad", "broad"),
    licence="CC BY 4.0 (https://creativecommons.org/licenses/by/4.0/); credit the authors",
    citation=(
        "Laidig, Caruso, Cereatti, Seel, BROAD - A Benchmark for Robust Inertial Orientation "
        "Estimation, Data 6(7):72, 2021, doi:10.3390/data6070072"
    ),
)
"""The BROAD benchmark, cached in ``<cache>/broad`` in the repository's own layout."""

DATASETS: dict[str, Dataset] = {d.key: d for d in (RECORDINGS, BROAD)}
"""Every data set :func:`fetch` knows, by key."""


@dataclass(frozen=True)
class BookNeed:
    """Data that sections of the book read (``imututorial fetch --check`` reports on these).

    Parameters
    ----------
    name
        A recordings file name, or ``"broad"``.
    trials
        For ``"broad"``: the trials the sections run on.
    sections
        The chapter sections that are skipped without the data.
    """

    name: str
    trials: tuple[int, ...] | None
    sections: tuple[str, ...]

    @property
    def label(self) -> str:
        """str: e.g. ``"UpS1.mat"`` or ``"BROAD trials 2, 7, 30"``."""
        if self.trials is None:
            return self.name
        return "BROAD trials " + ", ".join(str(t) for t in self.trials)


BOOK_NEEDS: tuple[BookNeed, ...] = (
    BookNeed("UpS1.mat", None, ("Conventions: the real unit", "Recordings and the twin: UpS1")),
    BookNeed("UpS4.mat", None, ("Methods 1, 2 and 3: the real sessions",)),
    BookNeed("UpS10.mat", None, ("Methods 1, 2 and 3: the real sessions",)),
    BookNeed(
        "model_res_290715_1314.mat",
        None,
        (
            "The paper's numbers (Tables 1 and 2 from the stored results)",
            "Recordings and the twin: the stored results",
            "Methods 4 and 5: the authors' stored estimates",
        ),
    ),
    BookNeed("broad", (2, 7, 16, 30), ("Method 1: On BROAD",)),
    BookNeed("broad", (2, 7, 30), ("Method 2: On BROAD",)),
    BookNeed("broad", (2, 7, 16, 31), ("Method 3: One unit on the BROAD benchmark",)),
)
"""What the book's chapters read; :data:`BROAD_BOOK_TRIALS` is the union of their trials."""


def _dataset(dataset: str | Dataset | None) -> Dataset:
    if dataset is None:
        return RECORDINGS
    if isinstance(dataset, Dataset):
        return dataset
    if dataset not in DATASETS:
        raise ConfigurationError(
            f"unknown data set {dataset!r}; known data sets: {', '.join(DATASETS)}"
        )
    return DATASETS[dataset]


def broad_names(
    trials: Iterable[int | str] | None = BROAD_BOOK_TRIALS, *, formats: Iterable[str] = ("hdf5",)
) -> list[str]:
    """Return the :data:`BROAD_FILES` names of some trials, with the files every use needs.

    Parameters
    ----------
    trials
        Trial numbers (``2`` or ``"02"``) or trial names (``"02_undisturbed_slow_rotation_B"``);
        ``None`` means all 39. Default: the trials the book uses, :data:`BROAD_BOOK_TRIALS`.
    formats
        ``"hdf5"`` and/or ``"mat"``: which copy of each trial.

    Returns
    -------
    list of str
        The licence, ``data_hdf5/trials.json``, the published results, then the trial files
        in the order asked.

    Raises
    ------
    ConfigurationError
        For an unknown trial or format.
    """
    formats = tuple(formats)
    bad = [f for f in formats if f not in ("hdf5", "mat")]
    if bad or not formats:
        raise ConfigurationError(f"BROAD formats: expected 'hdf5' and/or 'mat', got {formats}")
    names = [e.name for e in BROAD_FILES.values() if e.role in ("licence", "published")]
    names.insert(1, "data_hdf5/trials.json")
    if "mat" in formats:
        names.insert(2, "data_mat/trials.json")
    by_number: dict[int, dict[str, str]] = {}
    for entry in BROAD_FILES.values():
        if entry.role.startswith("trial-"):
            stem = Path(entry.name).stem
            by_number.setdefault(int(stem[:2]), {})[entry.role[6:]] = entry.name
            by_number[int(stem[:2])]["stem"] = stem
    if trials is None:
        numbers = sorted(by_number)
    else:
        numbers = []
        stems = {v["stem"]: k for k, v in by_number.items()}
        for t in [trials] if isinstance(trials, int | str) else trials:
            text = str(t)
            number = int(text) if text.isdigit() else stems.get(text)
            if number not in by_number:
                raise ConfigurationError(
                    f"unknown BROAD trial {t!r}; trials are 1 to {max(by_number)} or their names"
                )
            numbers.append(number)
    for number in numbers:
        names += [by_number[number][f] for f in formats]
    return names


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


def known_file(path: str | os.PathLike[str]) -> str | None:
    """The registry name of the authors' file that ``path`` is, recognised by its content
    (git blob SHA-1 against :data:`FILES`, remembered per path, size and mtime), whatever the
    file is called; ``None`` for any other file or a path that is not a file."""
    path = Path(path)
    if not path.is_file():
        return None
    by_hash = {f.git_sha1: name for name, f in FILES.items()}
    size = path.stat().st_size
    if not any(f.size in (None, size) for f in FILES.values()):
        return None
    return by_hash.get(_memo_sha1(path))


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
    source = _dataset(dataset)
    registry = source.files if files is None else files
    if retries < 0:
        raise ConfigurationError(f"retries must be >= 0, got {retries}")
    if not timeout > 0:
        raise ConfigurationError(f"timeout must be > 0 seconds, got {timeout}")
    if retry_wait < 0:
        raise ConfigurationError(f"retry_wait must be >= 0 seconds, got {retry_wait}")
    selected = _select(names, registry)
    directory = _dataset_dir(cache, source)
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
    finally:
        if len(report):  # the licence and citation go wherever the data is
            report.notice = _write_notice(directory, source)
    return report


# --------------------------------------------------------------------------------------------
# files the user already has


def _candidates(directory: Path, remote: RemoteFile) -> list[Path]:
    found: list[Path] = []
    names = (remote.name, remote.path, *remote.aliases)
    for candidate in (directory / name for name in names):
        if candidate.is_file() and candidate not in found:
            found.append(candidate)
    return found


def import_from_dir(
    directory: str | os.PathLike[str],
    names: str | Iterable[str] | None = None,
    *,
    cache: str | os.PathLike[str] | None = None,
    files: Mapping[str, RemoteFile] | None = None,
    dataset: str | Dataset | None = None,
) -> FetchReport:
    """Copy files of a data set the user already has into the cache, after verifying them.

    Each file is looked up as ``directory/<name>``, then as ``directory/<path>`` (a copy of
    the repository), then under its aliases. Every file found is verified *before* anything is
    copied; the source files are only read.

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
        if problem is not None:
            raise _verification_error(source, remote, problem)
        plan.append((remote, source))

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


def locate(
    name: str,
    *,
    search: Iterable[str | os.PathLike[str]] = (),
    cache: str | os.PathLike[str] | None = None,
    files: Mapping[str, RemoteFile] | None = None,
    dataset: str | Dataset | None = None,
) -> Path | None:
    """Find an already available, verified copy of one file of a data set.

    The cache is looked at first, then each directory of ``search`` (as ``<dir>/<name>``,
    ``<dir>/<path>`` and the aliases). Nothing is downloaded or copied. A file with the wrong
    content is skipped (and logged). Hashes are remembered in memory per (path, size,
    modification time), so asking again for a big file is cheap.

    Parameters
    ----------
    name
        A registry name (or repository path, or stem), as for :func:`fetch`.
    search
        Extra directories to look in after the cache, e.g. ``["../shared/data"]``.
    cache
        Cache directory; see :func:`cache_dir`. The data set's :attr:`Dataset.subdir` of it is
        searched.
    files
        Registry to use instead of the data set's.
    dataset
        ``"recordings"`` (default), ``"broad"`` or a :class:`Dataset`.

    Returns
    -------
    Path or None
        The first verified file found, or ``None``.

    Raises
    ------
    ConfigurationError
        For a name that is not in the registry.
    """
    source = _dataset(dataset)
    remote = _lookup(name, source.files if files is None else files)
    places = [cache_dir(cache) / source.subdir] + [Path(d).expanduser() for d in search]
    for place in places:
        for candidate in _candidates(place, remote):
            if _matches(candidate, remote):
                return candidate
            logger.info("%s: %s does not match the registry, skipped", remote.name, candidate)
    return None


REFERENCE_ENV_VAR = "IMUTUTORIAL_REFERENCE_DATA"
"""Environment variable naming the reference folders searched after the cache (see
:func:`reference_data_dirs`); an empty value searches the cache only."""


def reference_data_dirs(dataset: str | Dataset | None = None) -> list[Path]:
    """Folders besides the cache where verified copies of a data set may already be.

    The developers' and CI machines have reference copies in ``shared`` beside the project
    checkout: the recordings in ``shared/data``, BROAD in ``shared/datasets/broad``. The
    environment variable ``IMUTUTORIAL_REFERENCE_DATA`` (folders separated by ``os.pathsep``)
    replaces that default: each folder ``D`` in it is searched as ``D`` itself and as ``D/<sub>``
    for the data set's :attr:`Dataset.reference_subdirs` (so ``D`` may be a copy of ``shared``
    or the data set's own folder). Set it to an empty string to use the cache only.

    Parameters
    ----------
    dataset
        ``"recordings"`` (default), ``"broad"`` or a :class:`Dataset`.

    Returns
    -------
    list of Path
        The existing folders, in search order.
    """
    source = _dataset(dataset)
    if REFERENCE_ENV_VAR in os.environ:
        bases = [Path(p).expanduser() for p in os.environ[REFERENCE_ENV_VAR].split(os.pathsep) if p]
        dirs = [d for b in bases for d in (b, *(b / sub for sub in source.reference_subdirs))]
    elif (root := _source_checkout_root()) is not None:
        dirs = [root.parent / "shared" / sub for sub in source.reference_subdirs]
    else:
        dirs = []
    unique: list[Path] = []
    for d in dirs:
        if d.is_dir() and d not in unique:
            unique.append(d)
    return unique


def _broad_problems(place: Path, trials: Iterable[int | str] | None) -> list[str]:
    """Why ``place`` cannot serve as the BROAD root for ``trials`` (empty: it can).

    Every registry file present under ``place`` must verify (a damaged file is never used),
    ``trials.json`` must be there, and each requested trial in at least one format.
    """
    problems: list[str] = []
    present: set[str] = set()
    for remote in BROAD_FILES.values():
        candidates = _candidates(place, remote)
        if not candidates:
            continue
        problem = _problem(candidates[0], remote, full=False)
        if problem is not None:
            problems.append(f"{candidates[0]} does not match the registry ({problem})")
        else:
            present.add(remote.name)
    if not present & {"data_hdf5/trials.json", "data_mat/trials.json"}:
        problems.append(f"no trials.json under {place}")
    trial_files = {n for n in present if BROAD_FILES[n].role.startswith("trial-")}
    if trials is None:
        if not trial_files:
            problems.append(f"no BROAD trial under {place}")
        return problems
    missing = []
    for t in trials:
        copies = broad_names([t], formats=("hdf5", "mat"))[-2:]
        if not trial_files.intersection(copies):
            missing.append(str(t))
    if missing:
        problems.append(f"trial(s) {', '.join(missing)} not under {place}")
    return problems


def _broad_root(
    trials: Iterable[int | str] | None, cache: str | os.PathLike[str] | None
) -> tuple[Path | None, list[str]]:
    places = [cache_dir(cache) / BROAD.subdir, *reference_data_dirs(BROAD)]
    reasons: list[str] = []
    for place in places:
        if not place.is_dir():
            reasons.append(f"{place} does not exist")
            continue
        problems = _broad_problems(place, trials)
        if not problems:
            return place, reasons
        for problem in problems:
            logger.info("BROAD: %s", problem)
        reasons += problems
    return None, reasons


def _fetch_hint(key: str, trials: Iterable[int | str] | None) -> str:
    if key == "broad":
        extra = ""
        if trials is not None and any(
            int(t) not in BROAD_BOOK_TRIALS for t in trials if str(t).isdigit()
        ):
            extra = " --trials " + " ".join(str(t) for t in trials)
        return f"run `imututorial fetch broad{extra}`"
    return "run `imututorial fetch`"


def explain_missing(
    name: str,
    *,
    trials: Iterable[int | str] | None = None,
    cache: str | os.PathLike[str] | None = None,
    up: int = 0,
) -> str:
    """Say where :func:`find` looked for ``name`` and how to get it.

    Parameters
    ----------
    name, trials, cache
        As for :func:`find`.
    up
        How many folders a folder's relative form may climb out of the working folder
        (:func:`~imututorial.io.files.shown_path`); the book passes 2.

    Returns
    -------
    str
        One sentence, e.g. ``"BROAD (trials 2, 7) is not in the cache (...) or the reference
        folders (none): run `imututorial fetch broad`"``.
    """
    trials = None if trials is None else list(trials)
    if name in DATASETS:
        source = DATASETS[name]
        label = "BROAD" if source is BROAD else source.key
        if trials is not None:
            label += f" (trials {', '.join(str(t) for t in trials)})"
        where = cache_dir(cache) / source.subdir
        refs = reference_data_dirs(source)
        hint = _fetch_hint(name, trials)
    else:
        remote = _lookup(name, FILES)
        label, where = remote.name, cache_dir(cache)
        refs = reference_data_dirs()
        hint = f"run `imututorial fetch {remote.name}`"
    ref_text = ", ".join(shown_path(d, up=up) for d in refs) if refs else "none"
    return (
        f"{label} is not in the cache ({shown_path(where, up=up)}) or the reference folders "
        f"({ref_text}): {hint}"
    )


def find(
    name: str,
    *,
    cache: str | os.PathLike[str] | None = None,
    trials: Iterable[int | str] | None = None,
    required: bool = False,
) -> Path | None:
    """The one look-up of every data set: a verified local copy, the cache first.

    Order: the cache (:func:`cache_dir`, or ``IMUTUTORIAL_DATA``), then the reference folders
    of :func:`reference_data_dirs` (``../shared`` beside a checkout, or
    ``IMUTUTORIAL_REFERENCE_DATA``; ``""`` disables them). Nothing is downloaded.

    Parameters
    ----------
    name
        A file of the recordings (``"UpS10.mat"``, as for :func:`fetch`), or ``"broad"`` for the
        root folder of BROAD (holding ``data_hdf5/``, ``data_mat/``, ``published_results/``; what
        :func:`imututorial.pipelines.broad.list_trials` and friends read).
    cache
        Cache directory; see :func:`cache_dir`.
    trials
        For ``"broad"``: the trial numbers (or names) the caller needs; a folder qualifies only
        if it holds each of them in one format. ``None``: at least one trial. Every BROAD
        file present in a folder must verify against :data:`BROAD_FILES`, or the folder is
        passed over (a damaged file is never used).
    required
        Raise instead of returning ``None``.

    Returns
    -------
    Path or None
        The verified file, or the BROAD root; ``None`` when nothing qualifies (see
        :func:`explain_missing` for a message).

    Raises
    ------
    DataNotFoundError
        With ``required``, when nothing qualifies; the message says where it looked and which
        ``imututorial fetch`` command gets the data.
    ConfigurationError
        For an unknown name or trial.
    """
    trials = None if trials is None else list(trials)
    if name == BROAD.key:
        found, reasons = _broad_root(trials, cache)
    else:
        if trials is not None:
            raise ConfigurationError(f"trials only apply to 'broad', not to {name!r}")
        found = locate(name, search=reference_data_dirs(), cache=cache)
        reasons = []
    if found is None and required:
        detail = f" ({'; '.join(reasons)})" if reasons else ""
        raise DataNotFoundError(explain_missing(name, trials=trials, cache=cache) + detail)
    return found


# --------------------------------------------------------------------------------------------
# the Zenodo copy of the recordings

PAPER_DOI = "10.3390/s17061257"
"""DOI of Filippeschi et al. (2017); its Zenodo data record references it."""

ZENODO_API = "https://zenodo.org/api"
"""Base URL of Zenodo's REST API."""

ZENODO_ENV_VAR = "IMUTUTORIAL_ZENODO_API"
"""Environment variable that replaces :data:`ZENODO_API` (e.g. a mirror or a test server)."""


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
    import requests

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
            _download(
                remote,
                offered.url,
                tmp,
                retries=retries,
                retry_wait=retry_wait,
                progress=progress,
                timeout=timeout,
            )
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
            _install(tmp, target, sha1, report, remote.name)
        finally:
            tmp.unlink(missing_ok=True)
        report[remote.name] = target
        report.downloaded.append(remote.name)
    return report
