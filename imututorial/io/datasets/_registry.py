"""The registries: the files of the recordings and of BROAD, the data sets and what the book needs.

Also the look-up of a registry entry by name, path or stem, and the places a local copy may
hold a file (:attr:`RemoteFile.aliases`).

The public data defined here is documented in the package's ``__init__``, where the API
reference reads it.
"""

from __future__ import annotations

import csv
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from imututorial.errors import ConfigurationError

REPOSITORY = "eruffaldi/imu_comparison_data"

COMMIT = "1713319596bbdd99dab850a65a8a24aafe81f228"

DEFAULT_BASE_URL = f"https://github.com/{REPOSITORY}/raw/{COMMIT}/"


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

BROAD_REPOSITORY = "dlaidig/broad"

BROAD_COMMIT = "7e2f8189bb4a3ac91eae32c69b6bc87f08a6e2ad"

BROAD_BOOK_TRIALS: tuple[int, ...] = (2, 7, 16, 30, 31)


def _read_broad_registry() -> dict[str, RemoteFile]:
    """Read the BROAD registry shipped with the package (``registry/broad.csv``).

    Columns: ``name`` (path below the BROAD root in the cache), ``path`` (in the repository),
    ``git_blob_sha1``, ``size`` (bytes; empty when unknown) and ``role``. The rows are the data
    files of BROAD's ``registry.csv`` at :data:`BROAD_COMMIT` (39 trials in HDF5 and MATLAB
    format, both ``trials.json``, the licence) and the dataset authors' published results
    (``example_code/out`` in the repository, ``published_results`` below the root here).
    """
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

DATASETS: dict[str, Dataset] = {d.key: d for d in (RECORDINGS, BROAD)}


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


# --------------------------------------------------------------------------------------------
# registry look-up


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


def _candidates(directory: Path, remote: RemoteFile) -> list[Path]:
    found: list[Path] = []
    names = (remote.name, remote.path, *remote.aliases)
    for candidate in (directory / name for name in names):
        if candidate.is_file() and candidate not in found:
            found.append(candidate)
    return found
