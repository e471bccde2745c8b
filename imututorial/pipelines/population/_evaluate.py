"""Evaluating the subjects: the paper's Section-4 pipeline on each, serially, with joblib or on
a Dask scheduler (:func:`imututorial.pipelines.population.evaluate`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from imututorial.errors import ConfigurationError, ImututorialError

from ._stats import summarize
from ._stream import CHUNK_MAX, Collect, run_tasks
from ._subjects import (
    SUBJECT_COLUMNS,
    _base_config,
    check_runs,
    memory_dataset,
    subject_config,
)

# What a wrist estimate is compared with (documented in ``__init__``).
REFERENCES: tuple[str, ...] = ("vicon", "truth")


def _rows_of(result, index: int, seed: int) -> list[dict]:
    # lazy: keeps this module's import light
    from imututorial.pipelines.reproduce import truth_errors

    truth = result.dataset.truth
    info = {
        "subject": index,
        "seed": seed,
        **{c: float(truth[f"subject/{c}"]) for c in SUBJECT_COLUMNS if f"subject/{c}" in truth},
    }
    got = result.presets
    rows = []
    for ev in result.evaluations:
        rows.append(
            {
                **info,
                "reference": "vicon",
                "method": ev.method,
                "preset": got.get(ev.method, result.preset),
                "run": ev.run,
                "E_mm": float(ev.evaluation.E),
                "C": float(ev.evaluation.C),
            }
        )
    for r in truth_errors(result).itertuples(index=False):
        rows.append(
            {
                **info,
                "reference": "truth",
                "method": r.method,
                "preset": got.get(r.method, result.preset),
                "run": r.run,
                "E_mm": float(r.E_mm),
                "C": float(r.C),
            }
        )
    return rows


def evaluate_subject(
    base,
    seed: int,
    index: int,
    methods: Sequence[str],
    runs: Sequence[str],
    preset: str = "authors_code",
    mode: str = "proper",
    in_memory: bool = True,
    noise=None,
) -> tuple[list[dict], list[dict]]:
    """Simulate subject ``index`` and evaluate ``methods`` on ``runs``.

    Returns ``(rows, failures)``: one row per reference, method and run (``subject``,
    ``seed``, the subject's body, ``reference``, ``method``, ``preset`` (the one the method
    ran: with ``"oracle"``, ``"paper"`` for methods without an oracle variant), ``run``,
    ``E_mm``, ``C``), and
    one record per method that could not be evaluated on this subject (``subject``,
    ``method``, ``error``) — kept, not hidden: the summary counts the subjects of each cell.
    ``in_memory=False`` goes through the files
    (:func:`imututorial.pipelines.reproduce.twin_dataset`). ``noise``: the noise settings the
    methods get (``reproduce(..., noise=...)``; ``None``: the subject's own).
    """
    # lazy: keeps this module's import light
    from imututorial.pipelines.reproduce import twin_dataset

    config = subject_config(base, seed, index)
    dataset = memory_dataset(config) if in_memory else twin_dataset(config)
    return _evaluate_dataset(dataset, index, config.seed, methods, runs, preset, mode, noise=noise)


def _evaluate_dataset(dataset, index, seed, methods, runs, preset, mode, engine=None, noise=None):
    """:func:`evaluate_subject` on a simulated ``dataset`` (subject ``index``, twin ``seed``);
    ``engine`` and ``noise``, when given, are passed on to
    :func:`~imututorial.pipelines.reproduce.reproduce`. The N/T convention is found from the data,
    as
    :func:`~imututorial.pipelines.reproduce.reproduce` does for every session but the authors' own:
    the
    profile ``realistic`` draws it per subject, and only the truth file says which."""
    # lazy: the methods import numba; keeps this module's import light
    from imututorial.methods import METHODS
    from imututorial.pipelines.reproduce import reproduce

    opts = {} if engine is None else {"engine": engine}
    if noise is not None:
        opts["noise"] = noise
    try:
        result = reproduce(dataset, methods, runs, preset=preset, mode=mode, progress=False, **opts)
        return _rows_of(result, index, seed), []
    except _FAILURES:
        pass  # one method (or the calibration) failed: try them one at a time
    rows, failures = [], []
    for name in methods:
        try:
            result = reproduce(
                dataset, [name], runs, preset=preset, mode=mode, progress=False, **opts
            )
        except _FAILURES as exc:
            failures.append({"subject": index, "method": METHODS[name].label, "error": str(exc)})
            continue
        rows += _rows_of(result, index, seed)
    return rows, failures


#: What counts as a method failing on a subject (recorded, not raised): our own errors and a
#: filter whose covariance lost positive definiteness.
_FAILURES = (ImututorialError, np.linalg.LinAlgError)


def _task(args):
    return args[2], evaluate_subject(*args)


@dataclass(frozen=True, eq=False)
class PopulationResult:
    """What :func:`evaluate` computed.

    Attributes
    ----------
    per_subject
        One row per subject, reference, method and run (see :func:`evaluate_subject`).
    summary
        :func:`summarize` of ``per_subject``.
    failures
        Methods that could not be evaluated on a subject, with the error.
    settings
        Profile, number of subjects, seed, methods, runs, preset, alignment mode.
    """

    per_subject: pd.DataFrame
    summary: pd.DataFrame
    failures: pd.DataFrame
    settings: dict = field(default_factory=dict)


def _progress(total: int, enabled: bool):
    from tqdm import tqdm  # the text bar (tqdm.auto warns in kernels without ipywidgets)

    return tqdm(total=total, desc="subjects", disable=not enabled)


def _run_tasks(func, tasks, *, jobs: int, scheduler: str | None, progress: bool, keep=None):
    """``func(task)`` for every task, serially, with joblib (``jobs``) or on a Dask scheduler
    in balanced chunks (:func:`~imututorial.pipelines.population._stream.run_tasks`); ``func``
    returns ``(subject index, result)``. Each finished batch of pairs goes to ``keep``; without
    one, the results are returned as ``{index: result}``."""
    results: dict = {}
    with _progress(len(tasks), progress) as bar:
        run_tasks(
            func,
            tasks,
            jobs=jobs,
            scheduler=scheduler,
            keep=results.update if keep is None else keep,
            bar=bar,
        )
    return results


def evaluate(
    profile: str = "realistic",
    subjects: int = 20,
    methods: Sequence[str] | None = None,
    runs: Sequence[str] | None = None,
    *,
    seed: int = 0,
    jobs: int = 1,
    scheduler: str | None = None,
    config=None,
    preset: str = "authors_code",
    mode: str = "proper",
    progress: bool = True,
    stream_to: str | Path | None = None,
) -> PopulationResult:
    """Evaluate ``methods`` on ``runs`` over ``subjects`` twin subjects of ``profile``.

    Parameters
    ----------
    profile
        Twin profile name (``realistic``, ``ideal``, ``noise-free``); ignored when
        ``config`` is given.
    subjects
        Number of subjects (at least 2).
    methods, runs
        Registry names (default: all) and runs (default: the paper's L_EF, L_SF, L_SA).
    seed
        Study seed; subject ``i`` gets :func:`subject_seed` ``(seed, i)``.
    jobs
        Worker processes on this machine (joblib); ``-1`` = every core.
    scheduler
        Address of a Dask distributed scheduler (``tcp://HOST:PORT``); overrides ``jobs``.
    config
        A :class:`~imututorial.twin.TwinConfig` to use instead of the named profile (its seed
        and runs are replaced per subject), e.g. a profile with ``--set`` changes.
    preset, mode
        Parameter preset of every method, and the rotation the alignment may use
        (``"proper"``: our methods are aligned with a rotation, not a reflection).
    progress
        Show a progress bar of the subjects.
    stream_to
        A folder to write the finished subjects' rows to as they arrive
        (``subjects-FIRST-LAST.csv``, ``failures-FIRST-LAST.csv`` when a method failed), so
        that the study holds no more than a batch of subjects until the end, and a study cut
        short keeps those it finished; the tables returned are read back from these files (the
        same bit for bit as without them). ``None``: kept in memory.

    The results are the same for a seed whatever ``jobs`` or the scheduler: every subject is
    computed from its own seed alone, and the rows are sorted by subject. On a scheduler the
    subjects go in balanced chunks of a few subjects each, two chunks per worker thread in
    flight; a chunk whose worker dies is computed again on another.
    """
    # lazy: the methods import numba; keeps this module's import light
    from imututorial.methods import METHODS
    from imututorial.pipelines.reproduce import PAPER_RUNS

    if subjects < 2:
        raise ConfigurationError(f"--subjects {subjects}: a population needs at least 2 subjects")
    names = list(methods) if methods else list(METHODS)
    unknown = [m for m in names if m not in METHODS]
    if unknown:
        raise ConfigurationError(f"unknown method(s) {unknown}; known: {list(METHODS)}")
    # lazy: keeps this module's import light
    from imututorial.pipelines.reproduce import ORACLE

    known = sorted({p for n in names for p in METHODS[n].presets} | {ORACLE})
    if preset not in known:
        raise ConfigurationError(f"unknown preset {preset!r} for these methods; known: {known}")
    run_list = list(runs) if runs else list(PAPER_RUNS)
    base = _base_config(profile, config)
    check_runs(run_list)
    if jobs == 0:
        raise ConfigurationError("jobs must be >= 1 or -1 (every core)")
    tasks = [(base, seed, i, names, run_list, preset, mode) for i in range(subjects)]
    # on Dask every finished chunk is written at once; here, batches of CHUNK_MAX subjects
    keep = Collect(stream_to, flush_at=1 if scheduler is not None else CHUNK_MAX)
    _run_tasks(_task, tasks, jobs=jobs, scheduler=scheduler, progress=progress, keep=keep)
    per_subject, failures = keep.tables(["subject", "method", "error"])
    settings = {
        "profile": profile if config is None else "custom",
        "subjects": subjects,
        "seed": seed,
        "methods": names,
        "runs": run_list,
        "preset": preset,
        "mode": mode,
    }
    return PopulationResult(per_subject, summarize(per_subject), failures, settings)
