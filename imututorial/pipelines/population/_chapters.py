"""The chapters' comparison: every method beside the others on a small population
(:func:`imututorial.pipelines.population.compare_methods`)."""

from __future__ import annotations

import dataclasses
import inspect
import time
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from imututorial.errors import ConfigurationError

from ._cache import (
    _frame_from_json,
    _frame_to_json,
    cache_file,
    cache_key,
    cached_payload,
)
from ._compare import MethodComparison
from ._evaluate import _evaluate_dataset, _run_tasks
from ._stats import summarize
from ._subjects import _base_config, check_runs, memory_dataset, subject_config

# The chapters' settings (documented in ``__init__``, where autodoc reads them).
CHAPTER_SUBJECTS = 10
CHAPTER_REPETITIONS = (2, 1)
CHAPTER_PRESETS = ("paper", "authors_code")
CHAPTER_CACHE_DIR = Path("..") / "_build" / "population-cache"


def _comparison_task(args):
    """One subject of :func:`compare_methods`: simulated once, every step of the plan run on
    it. A step is ``(preset, names, copies)``; ``copies`` maps a method whose parameters under
    this preset equal those of an earlier preset to that preset: its rows are that preset's
    (the same inputs give the same results), relabelled, instead of a second run."""
    # lazy: the methods import numba
    from imututorial.methods import METHODS

    base, seed, index, plan, runs, mode, engine = args
    config = subject_config(base, seed, index)
    dataset = memory_dataset(config)
    rows, failures = [], []
    for preset, names, copies in plan:
        todo = [n for n in names if n not in copies]
        got, failed = (
            _evaluate_dataset(dataset, index, config.seed, todo, runs, preset, mode, engine)
            if todo
            else ([], [])
        )
        for name, source in copies.items():
            label = METHODS[name].label
            got += [
                {**r, "preset": preset}
                for r in rows
                if r["method"] == label and r["preset"] == source
            ]
            failed += [f for f in failures if f["method"] == label and f["preset"] == source]
        rows += got
        failures += [{**f, "preset": preset} for f in failed]
    return index, (rows, failures)


def compare_methods(
    focus: str | Sequence[str] | None = None,
    *,
    profile: str = "realistic",
    subjects: int = CHAPTER_SUBJECTS,
    seed: int = 0,
    methods: Sequence[str] | None = None,
    runs: Sequence[str] | None = None,
    presets: Sequence[str] = CHAPTER_PRESETS,
    oracle: bool = True,
    beyond: bool = True,
    repetitions: tuple[int, int] | None = CHAPTER_REPETITIONS,
    config=None,
    mode: str = "proper",
    engine: str | None = None,
    jobs: int = 2,
    scheduler: str | None = None,
    cache_dir: str | Path | None = None,
    progress: bool = False,
) -> MethodComparison:
    """Every method beside the others on a small population of twin subjects, for a chapter.

    Each subject (:func:`subject_config`, seeds as in :func:`evaluate`) is simulated once and
    every method runs on it with each of ``presets`` (once when two presets are the same
    parameters, as method 4's: its rows are repeated under each name), then, with
    ``oracle``, the methods that have an oracle variant (``Params.oracle``: methods 4 and 5)
    with the preset ``oracle``, kept apart (:meth:`MethodComparison.oracle_table`), and, with
    ``beyond``, the registered methods beyond the paper (``MethodSpec.in_paper`` False:
    method 6) with their own default preset (the first of their presets: ``offline``), also
    kept apart: their rows carry that preset, :meth:`MethodComparison.table` shows them only
    when asked (``beyond=True``) and :meth:`MethodComparison.paired` compares them with a
    paper method subject by subject. To stay
    cheap the subjects perform only the evaluated ``runs``, each with ``repetitions`` =
    (slow, fast) repetitions (``None``: the profile's, 7 and 2 as in the paper), so the
    numbers are those of a shorter protocol than the full study's (``imututorial
    evaluate``), which the chapters say.

    Parameters
    ----------
    focus
        Registry name(s) of the method(s) the caller is about: their rows come first. Not
        part of the evaluation: every caller gets the same numbers.
    profile, subjects, seed, methods, runs, config, mode, jobs, scheduler, progress
        As in :func:`evaluate` (``methods``: default every registered method that has each of
        ``presets``; ``runs``: the paper's three).
    presets
        The presets of the main table (``"paper"``, ``"authors_code"``).
    oracle
        Also run the oracle preset of the methods that have one (the paper's methods; a method
        beyond the paper runs only its default preset).
    beyond
        Also run every registered method beyond the paper with its default preset (not
        limited by ``methods``; ``settings["beyond"]`` maps each to its preset).
    repetitions
        Slow and fast repetitions per run (``None``: the profile's).
    engine
        ``None``: each method's default implementation. Another name is passed on as
        ``reproduce(..., engine=engine)`` and needs a
        :func:`~imututorial.pipelines.reproduce.reproduce` that takes it (a
        :class:`~imututorial.errors.ConfigurationError` otherwise).
    cache_dir
        Folder of the cache (e.g. ``"../_build/population-cache"`` from ``book/``), or None
        for no cache. The evaluation is stored there as JSON (written atomically) under its
        key: profile, the full twin configuration, subjects, seed, methods, runs, presets,
        oracle methods, methods beyond the paper and their presets, alignment mode, engine
        and :func:`code_fingerprint`. A later call with the same key reads it back instead
        of computing (``cached`` is True); a file with another key is never reused (computed
        again and overwritten). ``jobs`` and ``scheduler`` are not in the key: the results do
        not depend on them.
    """
    names, preset_list, focus_names, extra = _compared(focus, subjects, methods, presets, beyond)
    run_list = _chapter_runs(runs, engine)
    base = _chapter_config(profile, config, run_list, repetitions)
    oracle_names = _oracle_methods(names, oracle)
    plan = _plan(names, preset_list, oracle_names, extra)
    settings = {
        "profile": profile if config is None else "custom",
        "subjects": int(subjects),
        "seed": int(seed),
        "methods": names,
        "runs": run_list,
        "presets": preset_list,
        "oracle": oracle_names,
        "beyond": extra,
        "repetitions": [base.motion.slow, base.motion.fast],
        "mode": mode,
        "engine": engine,
    }
    key = cache_key(settings, base)
    labels = _labels(focus_names)
    path = None if cache_dir is None else cache_file(cache_dir, key)

    def compute():
        tasks = [(base, seed, i, plan, run_list, mode, engine) for i in range(subjects)]
        return _compute(tasks, key, jobs=jobs, scheduler=scheduler, progress=progress)

    payload, cached = (compute(), False) if path is None else cached_payload(path, key, compute)
    return _comparison(payload, settings, labels, path, cached)


def _compared(focus, subjects, methods, presets, beyond):
    """The methods of a comparison, checked: ``(names, presets, focus names, beyond)``, where
    ``beyond`` maps each method beyond the paper to its default preset (the first it
    registers)."""
    # lazy: the methods import numba; keeps this module's import light
    from imututorial.methods import METHODS

    if subjects < 2:
        raise ConfigurationError(f"subjects={subjects}: a population needs at least 2 subjects")
    preset_list = list(presets)
    # default: every registered method that has each preset (the paper's methods; method 6,
    # beyond the paper, has its own presets and is compared in its chapter and all-methods)
    names = (
        list(methods)
        if methods
        else [n for n, spec in METHODS.items() if all(p in spec.presets for p in preset_list)]
    )
    if not names or not preset_list:
        raise ConfigurationError(f"presets {preset_list}: no registered method has each of them")
    focus_names = [focus] if isinstance(focus, str) else list(focus or [])
    unknown = [m for m in names + focus_names if m not in METHODS]
    if unknown:
        raise ConfigurationError(f"unknown method(s) {unknown}; known: {list(METHODS)}")
    # beyond the paper: each with its own default preset (the first it registers)
    beyond_presets = {
        n: next(iter(spec.presets))
        for n, spec in METHODS.items()
        if beyond and not spec.in_paper and n not in names
    }
    missing = [m for m in focus_names if m not in names and m not in beyond_presets]
    if missing:
        raise ConfigurationError(
            f"focus {missing} is not among the methods compared {names + list(beyond_presets)}"
        )
    bad = [p for p in preset_list if any(p not in METHODS[n].presets for n in names)]
    if not preset_list or bad:
        raise ConfigurationError(
            f"presets {preset_list}: every method compared must have each of them "
            f"(common: {sorted(set.intersection(*(set(METHODS[n].presets) for n in names)))})"
        )
    return names, preset_list, focus_names, beyond_presets


def _chapter_runs(runs, engine) -> list[str]:
    """The evaluated runs (default: the paper's three), checked, after checking that
    :func:`~imututorial.pipelines.reproduce.reproduce` takes ``engine``."""
    # lazy: keeps this module's import light
    from imututorial.pipelines.reproduce import PAPER_RUNS, reproduce

    run_list = list(runs) if runs else list(PAPER_RUNS)
    check_runs(run_list)
    if engine is not None and "engine" not in inspect.signature(reproduce).parameters:
        raise ConfigurationError(
            f"engine={engine!r}: this imututorial's reproduce() has no engine choice "
            "(use engine=None, the methods' default implementation)"
        )
    return run_list


def _chapter_config(profile, config, run_list, repetitions):
    """The twin configuration of the comparison's subjects: they perform only ``run_list``,
    each with ``repetitions`` = (slow, fast) repetitions (``None``: the profile's)."""
    base = _base_config(profile, config)
    motion = {"runs": tuple(run_list)}
    if repetitions is not None:
        slow, fast = (int(r) for r in repetitions)
        motion.update(slow=slow, fast=fast)

    return base.replace(motion=dataclasses.replace(base.motion, **motion))


def _oracle_methods(names, oracle: bool) -> list[str]:
    """The methods of ``names`` that have an oracle variant (none without ``oracle``)."""
    # lazy: the methods import numba; keeps this module's import light
    from imututorial.methods import METHODS
    from imututorial.pipelines.reproduce import ORACLE

    return [n for n in names if oracle and hasattr(METHODS[n].params, ORACLE)]


def _plan(names, preset_list, oracle_names, beyond_presets) -> list:
    """The steps each subject runs (:func:`_comparison_task`): every preset of the main table
    (a method whose parameters equal those of an earlier preset copies that preset's rows),
    the oracle, then each method beyond the paper with its own preset."""
    # lazy: the methods import numba; keeps this module's import light
    from imututorial.methods import METHODS
    from imututorial.pipelines.reproduce import ORACLE

    plan = []
    for i, p in enumerate(preset_list):
        copies = {}
        for n in names:
            same = [
                q for q in preset_list[:i] if METHODS[n].presets[q]() == METHODS[n].presets[p]()
            ]
            if same:
                copies[n] = same[0]
        plan.append((p, names, copies))
    if oracle_names:
        plan.append((ORACLE, oracle_names, {}))
    for n, p in beyond_presets.items():
        plan.append((p, [n], {}))
    return plan


def _labels(focus_names) -> tuple[str, ...]:
    """The labels of the focus methods."""
    # lazy: the methods import numba; keeps this module's import light
    from imututorial.methods import METHODS

    return tuple(METHODS[n].label for n in focus_names)


def _compute(tasks, key: dict, *, jobs: int, scheduler, progress: bool) -> dict:
    """Every subject of ``tasks`` evaluated (:func:`_comparison_task`): the cache's payload
    (``key``, wall time, the per-subject rows and the failures, as JSON-ready tables)."""
    t0 = time.perf_counter()
    done = _run_tasks(_comparison_task, tasks, jobs=jobs, scheduler=scheduler, progress=progress)
    per_subject = pd.DataFrame([r for i in sorted(done) for r in done[i][0]])
    failures = pd.DataFrame(
        [f for i in sorted(done) for f in done[i][1]],
        columns=["subject", "method", "preset", "error"],
    )
    return {
        "key": key,
        "seconds": time.perf_counter() - t0,
        "per_subject": _frame_to_json(per_subject),
        "failures": _frame_to_json(failures),
    }


def _comparison(payload: dict, settings: dict, labels, path, cached: bool) -> MethodComparison:
    """The :class:`~imututorial.pipelines.population.MethodComparison` of a payload (computed or
    read back from ``path``)."""
    per_subject = _frame_from_json(payload["per_subject"])
    return MethodComparison(
        per_subject=per_subject,
        summary=summarize(per_subject),
        failures=_frame_from_json(payload["failures"]),
        settings=settings,
        focus=labels,
        seconds=float(payload["seconds"]),
        cached=cached,
        cache_file=path,
    )
