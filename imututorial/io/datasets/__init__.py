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
  ``<name>.corrupt-<YYYYmmddTHHMMSS>`` beside it, an
  :class:`~imututorial.errors.ImututorialWarning` (a UserWarning) is issued and the new location
  is listed in :attr:`FetchReport.moved_aside`. If the replacement cannot be obtained,
  the old file stays where it was.
* Files found by :func:`import_from_dir` are read, never modified.
* :func:`find` never returns a BROAD folder in which a registered file fails verification.
"""

from __future__ import annotations

from . import _cache, _find, _registry, _zenodo
from ._cache import FetchReport, cache_dir
from ._fetch import fetch, import_from_dir
from ._find import explain_missing, find, locate, reference_data_dirs
from ._registry import BookNeed, Dataset, RemoteFile, broad_names
from ._verify import git_blob_sha1, known_file, verify_file
from ._zenodo import ZenodoFile, ZenodoRecord, fetch_zenodo, zenodo_record

# The public data: the parts define it, its documentation is here (autodoc reads the docs of
# a module's data from that module's own source).

REPOSITORY = _registry.REPOSITORY
"""The authors' GitHub data repository (``owner/name``)."""

COMMIT = _registry.COMMIT
"""The commit of :data:`REPOSITORY` whose files :data:`FILES` describes."""

DEFAULT_BASE_URL = _registry.DEFAULT_BASE_URL
"""Base of the raw-file URLs; a file's repository ``path`` is appended to it."""

ENV_VAR = _cache.ENV_VAR
"""Environment variable that overrides the default cache directory."""

FILES: dict[str, RemoteFile] = _registry.FILES
"""Registry of the recordings (six sessions and the stored results), keyed by local name."""

NOTICE_FILE = _registry.NOTICE_FILE
"""Name of the file :func:`fetch` writes beside a data set that has a licence."""

RECORDINGS = _registry.RECORDINGS
"""The authors' recordings (:data:`FILES`), cached directly in :func:`cache_dir`."""

BROAD_REPOSITORY = _registry.BROAD_REPOSITORY
"""The BROAD data set's GitHub repository."""

BROAD_COMMIT = _registry.BROAD_COMMIT
"""The commit of :data:`BROAD_REPOSITORY` whose files :data:`BROAD_FILES` describes."""

BROAD_BOOK_TRIALS: tuple[int, ...] = _registry.BROAD_BOOK_TRIALS
"""The BROAD trials the book's chapters run on (what ``imututorial fetch broad`` fetches)."""

BROAD_FILES: dict[str, RemoteFile] = _registry.BROAD_FILES
"""Registry of BROAD (trials in both formats, ``trials.json``, licence, published results)."""

BROAD = _registry.BROAD
"""The BROAD benchmark, cached in ``<cache>/broad`` in the repository's own layout."""

DATASETS: dict[str, Dataset] = _registry.DATASETS
"""Every data set :func:`fetch` knows, by key."""

BOOK_NEEDS: tuple[BookNeed, ...] = _registry.BOOK_NEEDS
"""What the book's chapters read; :data:`BROAD_BOOK_TRIALS` is the union of their trials."""

REFERENCE_ENV_VAR = _find.REFERENCE_ENV_VAR
"""Environment variable naming the reference folders searched after the cache (see
:func:`reference_data_dirs`); an empty value searches the cache only."""

PAPER_DOI = _zenodo.PAPER_DOI
"""DOI of Filippeschi et al. (2017); its Zenodo data record references it."""

ZENODO_API = _zenodo.ZENODO_API
"""Base URL of Zenodo's REST API."""

ZENODO_ENV_VAR = _zenodo.ZENODO_ENV_VAR
"""Environment variable that replaces :data:`ZENODO_API` (e.g. a mirror or a test server)."""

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
