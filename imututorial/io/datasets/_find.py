"""The look-up: a verified local copy of a file or of BROAD, the cache first, then the
reference folders; and the message that says where it looked.

The public data defined here is documented in the package's ``__init__``, where the API
reference reads it.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterable, Mapping
from pathlib import Path

from imututorial.errors import ConfigurationError, DataNotFoundError
from imututorial.io.files import shown_path

from ._cache import _source_checkout_root, cache_dir
from ._registry import (
    BROAD,
    BROAD_BOOK_TRIALS,
    BROAD_FILES,
    DATASETS,
    FILES,
    Dataset,
    RemoteFile,
    _candidates,
    _dataset,
    _lookup,
    broad_names,
)
from ._verify import _matches, _problem

logger = logging.getLogger(__package__)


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
