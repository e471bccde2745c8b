"""Evaluation over a population of twin subjects: E and C as mean, spread and interval.

One subject of a study is the twin profile (``realistic`` by default, see
:data:`imututorial.twin.config.PROFILES`) with a seed of its own: subject ``i`` of a study with
seed ``s`` gets ``numpy.random.SeedSequence(s).spawn(...)[i]``, so its draws (body, placement,
soft tissue, noise) do not depend on how many subjects the study has, which other subjects run,
or on how many workers run them. Each subject goes through the paper's Section-4 pipeline
(:func:`imututorial.pipelines.reproduce.twin_dataset`,
:func:`~imututorial.pipelines.reproduce.reproduce`,
:func:`~imututorial.pipelines.reproduce.truth_errors`): E and C against the Vicon wrist (what the
paper
reports) and against the twin's true wrist joint centre. :func:`evaluate` runs the subjects
serially, in parallel with joblib on one machine, or on a Dask distributed scheduler, and
:func:`summarize` reports mean, standard deviation and the 95 % confidence interval of the mean
(Student t) across subjects, per method and run. The chapters' comparison
(:func:`compare_methods`) judges pairs of methods with paired t tests, Holm-corrected
(:func:`holm`) over a family of comparisons fixed in advance, and :func:`twin_vs_paper` sets
the paper's Table 1 beside the population's prediction interval for one subject
(:func:`prediction_interval`).

>>> from imututorial.pipelines.population import evaluate, write_population
>>> study = evaluate("realistic", subjects=4, methods=["m1"], runs=["L_EF"])  # doctest: +SKIP
>>> write_population(study, "_build/population")                             # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import json
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

import numpy as np
import pandas as pd

import imututorial
from imututorial.errors import ConfigurationError, ImututorialError
from imututorial.io.files import atomic_write_bytes, atomic_write_text, markdown_table
from imututorial.io.paper import TRIALS, published_table1
from imututorial.io.recording import DataSet, session_from_struct

__all__ = [
    "CHAPTER_CACHE_DIR",
    "CHAPTER_PRESETS",
    "CHAPTER_REPETITIONS",
    "CHAPTER_SUBJECTS",
    "REFERENCES",
    "MethodComparison",
    "PopulationResult",
    "Standing",
    "TwinVsPaper",
    "code_fingerprint",
    "compare_methods",
    "evaluate",
    "evaluate_subject",
    "format_p",
    "holm",
    "memory_dataset",
    "prediction_interval",
    "subject_config",
    "subject_seed",
    "summarize",
    "twin_vs_paper",
    "write_population",
]

#: What a wrist estimate is compared with — the Vicon wrist cluster (the paper's E and C, with
#: the cluster's soft-tissue motion, placement and lag) or the twin's true wrist joint centre.
REFERENCES: tuple[str, ...] = ("vicon", "truth")
#: Columns of the per-subject table that describe the subject (from its truth file).
SUBJECT_COLUMNS = (
    "stature_m",
    "upper_arm_m",
    "forearm_m",
    "carrying_angle_deg",
    "vicon_lag_samples",
)


def subject_seed(seed: int, index: int) -> int:
    """The twin seed of subject ``index`` of a study with ``seed`` (``SeedSequence.spawn``)."""
    if index < 0:
        raise ConfigurationError(f"subject index {index} must be >= 0")
    child = np.random.SeedSequence(seed).spawn(index + 1)[index]
    return int(child.generate_state(1, np.uint32)[0])


def subject_config(base, seed: int, index: int):
    """The :class:`~imututorial.twin.TwinConfig` of subject ``index``: ``base`` with the
    subject's seed. The subject performs every run of ``base`` (all ten by default), whichever
    runs are evaluated, so its calibration (whose magnetometer fit uses the analysis session)
    and its results do not depend on the runs asked for."""
    return base.replace(seed=subject_seed(seed, index))


def memory_dataset(config):
    """The twin data set of ``config`` built in memory, through the same readers as the files.

    Equivalent to :func:`imututorial.pipelines.reproduce.twin_dataset` (which writes the ``.mat``,
    truth and ``lengths.csv`` files and reads them back; a test checks that both give the same
    results) without the cost of compressing and writing them; the lengths are the same
    tape-measured ones (:func:`imututorial.twin.writer.measured_lengths`).
    """
    # lazy: a slow import (measured); the twin is slow to import
    from imututorial.calibration.camera import camera_from_struct
    from imututorial.twin import simulate_all
    from imututorial.twin.writer import measured_lengths, session_struct, truth_dict

    sessions = simulate_all(config)
    read, cams = {}, {}
    for kind, s in sessions.items():
        q = session_struct(s)
        for key in ("sensors", "limbs", "labels"):  # cell arrays load as lists of str
            q["imu"][key] = [str(x) for x in q["imu"][key]]
        path = Path(f"<twin seed {config.seed} in memory>") / f"{s.name}.mat"
        read[kind] = session_from_struct(q, path)
        cams[kind] = camera_from_struct(q, path)
    return DataSet(
        "twin",
        read["static"],
        read["calibration"],
        read["analysis"],
        truth=truth_dict(sessions["analysis"]),
        camera={"calibration": cams["calibration"], "analysis": cams["analysis"]},
        lengths=measured_lengths(
            sessions["analysis"], str(Path(f"<twin seed {config.seed} in memory>/lengths.csv"))
        ),
    )


def _base_config(profile, config):
    # lazy: the twin is slow to import
    from imututorial.twin import TwinConfig
    from imututorial.twin.config import profile as named_profile

    if config is not None:
        if not isinstance(config, TwinConfig):
            raise ConfigurationError(f"config must be a TwinConfig, got {type(config).__name__}")
        return config
    return named_profile(profile)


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


def _t975(dof: np.ndarray) -> np.ndarray:
    from scipy.stats import t

    return t.ppf(0.975, dof)


def summarize(per_subject: pd.DataFrame) -> pd.DataFrame:
    """Mean, standard deviation (ddof 1) and 95 % confidence interval of the mean (Student t)
    of E and C across subjects, per reference, method (and ``preset`` when the rows have it)
    and run; ``n`` = subjects in the cell.

    A cell with a single subject (the method failed on all the others, see
    :attr:`PopulationResult.failures`) has no spread: its sd and interval are NaN, and ``n``
    says why.

    Raises
    ------
    ConfigurationError
        No result at all.
    """
    if per_subject.empty:
        raise ConfigurationError("no results to summarize (every method failed on every subject)")
    keys = ["reference", "method", "run"]
    if "preset" in per_subject:  # the preset each method ran (oracle: paper without a variant)
        keys.insert(2, "preset")
    g = per_subject.groupby(keys, sort=False)
    out = g.agg(n=("E_mm", "size"))
    n = out.n.to_numpy()
    for col in ("E_mm", "C"):
        mean, sd = g[col].mean(), g[col].std(ddof=1)
        with np.errstate(invalid="ignore"):
            half = np.where(n > 1, _t975(np.maximum(n - 1, 1)) * sd / np.sqrt(n), np.nan)
        out[f"{col}_mean"] = mean
        out[f"{col}_sd"] = sd
        out[f"{col}_ci95_lo"] = mean - half
        out[f"{col}_ci95_hi"] = mean + half
    return out.reset_index()


def _progress(total: int, enabled: bool):
    from tqdm import tqdm  # the text bar (tqdm.auto warns in kernels without ipywidgets)

    return tqdm(total=total, desc="subjects", disable=not enabled)


#: Seconds to wait for a Dask scheduler to answer before refusing it.
_SCHEDULER_TIMEOUT_S = 10


def _run_tasks(func, tasks, *, jobs: int, scheduler: str | None, progress: bool) -> dict:
    """``func(task)`` for every task, serially, with joblib (``jobs``) or on a Dask scheduler;
    ``func`` returns ``(subject index, result)``. Returns ``{index: result}``."""
    if jobs == 0:
        raise ConfigurationError("jobs must be >= 1 or -1 (every core)")
    results: dict = {}
    with _progress(len(tasks), progress) as bar:
        if scheduler is not None:
            from distributed import Client, as_completed

            try:
                client = Client(scheduler, timeout=f"{_SCHEDULER_TIMEOUT_S}s")
            except (OSError, TimeoutError) as exc:
                raise ConfigurationError(
                    f"--scheduler {scheduler}: cannot reach a Dask scheduler there ({exc})"
                ) from None
            with client:
                futures = client.map(func, tasks, pure=False)
                for fut in as_completed(futures):
                    i, res = fut.result()
                    results[i] = res
                    bar.update()
        elif jobs == 1:
            for t in tasks:
                i, res = func(t)
                results[i] = res
                bar.update()
        else:
            from joblib import Parallel, delayed

            par = Parallel(n_jobs=jobs, return_as="generator_unordered")
            for i, res in par(delayed(func)(t) for t in tasks):
                results[i] = res
                bar.update()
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

    The results are the same for a seed whatever ``jobs`` or the scheduler: every subject is
    computed from its own seed alone, and the rows are sorted by subject.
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
    # lazy: the twin is slow to import
    from imututorial.twin.config import ALL_RUNS

    bad = [r for r in run_list if r not in ALL_RUNS]
    if bad:
        raise ConfigurationError(f"unknown run(s) {bad}; known: {list(ALL_RUNS)}")
    if jobs == 0:
        raise ConfigurationError("jobs must be >= 1 or -1 (every core)")
    tasks = [(base, seed, i, names, run_list, preset, mode) for i in range(subjects)]
    results = _run_tasks(_task, tasks, jobs=jobs, scheduler=scheduler, progress=progress)
    rows = [r for i in sorted(results) for r in results[i][0]]
    fails = [f for i in sorted(results) for f in results[i][1]]
    per_subject = pd.DataFrame(rows)
    failures = pd.DataFrame(fails, columns=["subject", "method", "error"])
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


def _markdown(result: PopulationResult) -> str:
    s = result.settings
    lines = [
        f"# Population study: profile `{s['profile']}`, {s['subjects']} subjects, seed {s['seed']}",
        "",
        f"Methods {', '.join(s['methods'])}; runs {', '.join(s['runs'])}; preset "
        f"`{s['preset']}`; alignment `{s['mode']}`. Mean ± sd across subjects and the 95 % "
        "confidence interval of the mean (Student t).",
        "",
    ]
    for ref in REFERENCES:
        tab = result.summary[result.summary.reference == ref]
        if tab.empty:
            continue
        show = pd.DataFrame(
            {
                "method": tab.method,
                **({"preset": tab.preset} if "preset" in tab else {}),
                "run": tab.run,
                "n": tab.n,
                "E (mm)": [
                    f"{m:.1f} ± {d:.1f}" for m, d in zip(tab.E_mm_mean, tab.E_mm_sd, strict=True)
                ],
                "E 95 % CI": [
                    f"{lo:.1f}–{hi:.1f}"
                    for lo, hi in zip(tab.E_mm_ci95_lo, tab.E_mm_ci95_hi, strict=True)
                ],
                "C": [f"{m:.2f} ± {d:.2f}" for m, d in zip(tab.C_mean, tab.C_sd, strict=True)],
                "C 95 % CI": [
                    f"{lo:.2f}–{hi:.2f}"
                    for lo, hi in zip(tab.C_ci95_lo, tab.C_ci95_hi, strict=True)
                ],
            }
        )
        what = "the Vicon wrist (the paper's E, C)" if ref == "vicon" else "the true wrist"
        lines += [f"## Against {what}", "", markdown_table(show), ""]
    if len(result.failures):
        lines += ["## Failures", "", markdown_table(result.failures), ""]
    return "\n".join(lines)


def plot_population(result, reference: str = "vicon", preset: str | None = None):
    """E per method for every run: each subject a dot, the mean ± sd a bar (one axis per run).

    Parameters
    ----------
    result
        Anything with a ``per_subject`` and a ``summary`` table: a :class:`PopulationResult`
        or a :class:`MethodComparison`.
    reference
        ``"vicon"`` (the paper's E) or ``"truth"`` (the true wrist).
    preset
        Only the rows of this preset (it is named in each axis title). Needed when a method
        has rows of more than one preset (a :class:`MethodComparison`).

    Raises
    ------
    ConfigurationError
        An unknown reference, a preset without rows, or several presets of one method and no
        ``preset``.
    """
    import matplotlib.pyplot as plt

    if reference not in REFERENCES:
        raise ConfigurationError(f"reference {reference!r}: expected one of {REFERENCES}")
    df = result.per_subject[result.per_subject.reference == reference]
    summ = result.summary[result.summary.reference == reference]
    if preset is not None:
        if "preset" not in df or preset not in set(df.preset):
            got = sorted(set(df.preset)) if "preset" in df else []
            raise ConfigurationError(f"preset {preset!r}: no rows of it here (presets: {got})")
        df, summ = df[df.preset == preset], summ[summ.preset == preset]
    elif "preset" in df and (df.groupby("method").preset.nunique() > 1).any():
        raise ConfigurationError(
            f"these results hold several presets per method ({sorted(set(df.preset))}): "
            "choose one with preset=..."
        )
    runs = list(dict.fromkeys(df.run))
    fig, axes = plt.subplots(1, len(runs), figsize=(4.0 * len(runs), 3.6), squeeze=False)
    for ax, run in zip(axes[0], runs, strict=True):
        tab = summ[summ.run == run]
        x = np.arange(len(tab))
        ax.bar(x, tab.E_mm_mean, yerr=tab.E_mm_sd, color="0.85", edgecolor="0.3", capsize=3)
        for k, method in enumerate(tab.method):
            e = df[(df.run == run) & (df.method == method)].E_mm.to_numpy()
            ax.plot(np.full(e.size, x[k]) + np.linspace(-0.15, 0.15, e.size), e, ".", ms=4)
        ax.set_xticks(x, tab.method, rotation=30, ha="right", rotation_mode="anchor")
        ax.set_xlabel("method")
        ax.set_title(run if preset is None else f"{run} ({preset} preset)")
        ax.set_ylabel(f"E (mm) vs the {'Vicon' if reference == 'vicon' else 'true'} wrist")
    fig.tight_layout()
    return fig


def write_population(result: PopulationResult, out_dir: str | Path) -> list[Path]:
    """``population_per_subject.csv``, ``population_summary.csv``/``.md``, the failures (if
    any) and ``population_E.png``; every file written atomically."""

    import matplotlib

    matplotlib.use("Agg")

    # lazy: matplotlib
    from imututorial.viz.plots import figure_png

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = [
        atomic_write_text(
            out / "population_per_subject.csv", result.per_subject.to_csv(index=False)
        ),
        atomic_write_text(out / "population_summary.csv", result.summary.to_csv(index=False)),
        atomic_write_text(out / "population_summary.md", _markdown(result)),
    ]
    if len(result.failures):
        written.append(
            atomic_write_text(out / "population_failures.csv", result.failures.to_csv(index=False))
        )
    fig = plot_population(result)
    written.append(atomic_write_bytes(out / "population_E.png", figure_png(fig, dpi=120)))
    return written


# ---------------------------------------------------------------- the chapters' comparison
#: Subjects of the population every method chapter shows (:func:`compare_methods`): enough
#: for a paired test and a prediction interval to say something (t(0.975, 9) = 2.26 against
#: 4.30 with 3 subjects), few enough that the book computes it once per build within its
#: time budget; the full study is ``imututorial evaluate --subjects 20``.
CHAPTER_SUBJECTS = 10
#: Slow and fast repetitions per run in the chapters' population (the paper has 7 and 2).
CHAPTER_REPETITIONS = (2, 1)
#: Parameter presets of the chapters' comparison; the ``oracle`` preset comes on top, for the
#: methods that have one.
CHAPTER_PRESETS = ("paper", "authors_code")
#: Where the chapters keep the cache of :func:`compare_methods` — ``_build/population-cache``
#: of the checkout, relative to ``book/`` (where the chapters execute). ``make book`` and ``make
#: test`` empty it before building, so that the book computes its population once per build.
CHAPTER_CACHE_DIR = Path("..") / "_build" / "population-cache"
#: Version of the cache file layout of :func:`compare_methods` (part of its key).
CACHE_FORMAT = 1
#: Family-wise error rate of the chapters' pairwise verdicts (Holm over each family).
ALPHA = 0.05


def code_fingerprint() -> str:
    """SHA-256 of every file of the installed ``imututorial`` package (sources and package
    data, ``__pycache__`` left out) and of the versions of the numerical libraries the
    results depend on: a cached evaluation computed by other code is never reused."""
    root = Path(imututorial.__file__).resolve().parent
    h = hashlib.sha256()
    for f in sorted(p for p in root.rglob("*") if p.is_file() and "__pycache__" not in p.parts):
        if f.suffix in (".pyc", ".pyo"):
            continue
        h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    for dist in ("numpy", "scipy", "pandas", "numba"):
        try:
            version = metadata.version(dist)
        except metadata.PackageNotFoundError:
            version = "-"
        h.update(f"{dist} {version}\n".encode())
    return h.hexdigest()


@dataclass(frozen=True)
class Standing:
    """Where one method stands among the methods of one preset, per subject averaged over
    the runs (:meth:`MethodComparison.standing`).

    Attributes
    ----------
    method
        The method's label.
    preset
        The preset compared.
    reference
        The reference of E (``"truth"`` or ``"vicon"``).
    n
        Subjects with every run of the method.
    mean
        The method's run-averaged E (mm), mean across subjects.
    ci95
        The 95 % t interval of that mean.
    rank
        Its rank by mean (1 = lowest E) among ``of`` methods.
    of
        Number of methods ranked.
    best
        The method with the lowest mean.
    best_mean
        That mean (mm).
    lower
        The other methods whose paired difference (theirs minus this method's, per subject)
        is below 0 with a Holm-adjusted p below ``alpha`` (:meth:`MethodComparison.pairwise`).
    higher
        Those whose difference is above 0, likewise.
    unresolved
        Those that the family's Holm correction does not separate from this method.
    table
        Per method: ``n``, ``mean``, ``sd`` of the run-averaged E, and the paired difference
        to this method (``diff_mean``, its 95 % t interval ``diff_lo``, ``diff_hi``, not
        adjusted; ``p`` of the paired t test, ``p_holm`` adjusted over the family;
        ``verdict``).
    family
        Comparisons in the Holm family: every pair of the methods ranked.
    alpha
        The family-wise error rate of the verdicts.
    """

    method: str
    preset: str
    reference: str
    n: int
    mean: float
    ci95: tuple[float, float]
    rank: int
    of: int
    best: str
    best_mean: float
    lower: tuple[str, ...]
    higher: tuple[str, ...]
    unresolved: tuple[str, ...]
    table: pd.DataFrame = field(repr=False, compare=False)
    family: int = 1
    alpha: float = ALPHA

    def describe(self) -> str:
        """The standing as a sentence fragment, computed from the numbers (for ``glue``)."""

        def some(labels):
            if not labels:
                return "no method"
            names = ", ".join(labels[:-1]) + (" and " if len(labels) > 1 else "") + labels[-1]
            return f"method{'s' if len(labels) > 1 else ''} {names}"

        among = f"the {self.of} methods with the {self.preset} preset"
        if self.rank == 1:
            text = f"has the lowest mean of {among} ({self.mean:.1f} mm)"
        else:
            text = (
                f"ranks {self.rank} of {among} by its mean ({self.mean:.1f} mm; the lowest, "
                f"{self.best_mean:.1f} mm, is method {self.best}'s)"
            )
        pairs = f"{self.family} pairwise comparison{'s' if self.family != 1 else ''}"
        text += (
            f"; paired over the same subjects (t test, Holm-corrected over the {pairs} "
            f"of these methods, family-wise error {self.alpha * 100:g} %), "
            f"{some(self.lower)} {'are' if len(self.lower) > 1 else 'is'} below it and "
            f"{some(self.higher)} {'are' if len(self.higher) > 1 else 'is'} above it"
        )
        if self.unresolved:
            text += f", and the test does not separate it from {some(self.unresolved)}"
        return text


def _t_interval(x: np.ndarray) -> tuple[float, float, float, float]:
    """Mean, sd and the 95 % t interval of the mean of ``x`` (NaN spread for one value)."""
    x = np.asarray(x, float)
    mean = float(x.mean())
    if x.size < 2:
        return mean, float("nan"), float("nan"), float("nan")
    sd = float(x.std(ddof=1))
    half = float(_t975(x.size - 1)) * sd / np.sqrt(x.size)
    return mean, sd, mean - half, mean + half


def _t_test_p(d: np.ndarray) -> float:
    """Two-sided p of the one-sample t test of mean 0 on the paired differences ``d`` (NaN
    with fewer than two differences or no spread: the test is not defined)."""
    from scipy.stats import t

    d = np.asarray(d, float)
    if d.size < 2:
        return float("nan")
    sd = float(d.std(ddof=1))
    if not sd > 0:
        return float("nan")
    stat = float(d.mean()) / (sd / np.sqrt(d.size))
    return float(2.0 * t.sf(abs(stat), d.size - 1))


def holm(pvalues) -> np.ndarray:
    """Holm–Bonferroni adjusted p-values of one family of comparisons (Holm, Scand. J.
    Statist. 6:65–70, 1979).

    With the ``m`` defined p-values sorted, p(1) <= ... <= p(m), the adjusted value of the
    ``i``-th is max over j <= i of min(1, (m - j + 1) p(j)); rejecting every comparison whose
    adjusted value is below ``alpha`` keeps the probability of any false rejection in the
    family at most ``alpha``, whatever the dependence between the comparisons. NaN entries (a
    test that is not defined) stay NaN and do not count in ``m``. Returned in the order given.
    """
    p = np.asarray(pvalues, float)
    if p.ndim != 1:
        raise ConfigurationError(f"holm: expected a 1-D sequence of p-values, got shape {p.shape}")
    if np.any((p < 0) | (p > 1)):
        raise ConfigurationError("holm: p-values must lie in [0, 1]")
    out = np.full(p.shape, np.nan)
    ok = np.flatnonzero(~np.isnan(p))
    m = ok.size
    if m == 0:
        return out
    order = ok[np.argsort(p[ok], kind="stable")]
    steps = (m - np.arange(m)) * p[order]
    out[order] = np.minimum(1.0, np.maximum.accumulate(steps))
    return out


def prediction_interval(x, level: float = 0.95) -> tuple[float, float, float, float]:
    """Mean, sd (ddof 1) and the ``level`` prediction interval for one new draw from the
    population that gave the sample ``x``: mean ± t_{(1+level)/2, n−1} · sd · √(1 + 1/n)
    (normal population, unknown mean and variance). Wider than the interval of the mean by
    the spread of a single subject. NaN bounds for fewer than two values.
    """
    from scipy.stats import t

    if not 0 < level < 1:
        raise ConfigurationError(f"level {level}: expected a probability in (0, 1)")
    x = np.asarray(x, float)
    x = x[~np.isnan(x)]
    if x.size == 0:
        return (float("nan"),) * 4
    mean = float(x.mean())
    if x.size < 2:
        return mean, float("nan"), float("nan"), float("nan")
    sd = float(x.std(ddof=1))
    half = float(t.ppf(0.5 + level / 2, x.size - 1)) * sd * np.sqrt(1 + 1 / x.size)
    return mean, sd, mean - half, mean + half


def _describe_difference(
    g: pd.DataFrame,
    difference: str,
    what: str,
    both: str,
    p_adjusted: float,
    family: int,
    alpha: float = ALPHA,
) -> str:
    """The paired table ``g`` (:meth:`MethodComparison.paired`) as a sentence fragment:
    in how many runs ``what`` (the second of the pair) lowers the mean error, the
    run-averaged ``difference`` with its 95 % interval, the paired t test's p adjusted by
    Holm over a family of ``family`` comparisons (``p_adjusted``), and what it says."""
    per_run = g.drop("mean of runs")
    avg = g.loc["mean of runs"]
    text = (
        f"lowers the mean error in {int((per_run.diff_mean > 0).sum())} of {len(per_run)} "
        f"runs; averaged over the runs, the paired difference ({difference}) is "
        f"{avg.diff_mean:.1f} mm, 95 % interval {avg.diff_lo:.1f} to {avg.diff_hi:.1f} mm"
    )
    if family == 1:
        test = f"paired t test p {format_p(p_adjusted)}, one comparison fixed in advance"
    else:
        test = (
            f"paired t test p {format_p(p_adjusted)} after Holm's correction over the "
            f"{family} comparisons of its family"
        )
    text += f" ({test})"
    if p_adjusted < alpha and avg.diff_mean > 0:
        return text + f", so on these subjects {what} lowers the error"
    if p_adjusted < alpha and avg.diff_mean < 0:
        return text + f", so on these subjects {what} raises the error"
    return (
        text
        + f": at a family-wise error of {alpha * 100:g} % these subjects do not separate {both}"
    )


def format_p(p: float) -> str:
    """A p-value for prose: ``= 0.034`` (two significant digits), ``< 0.001`` below that,
    ``n/a`` when the test is not defined (NaN)."""
    if not np.isfinite(p):
        return "n/a"
    return "< 0.001" if p < 0.001 else f"= {p:.2g}"


def _pm(mean: float, sd: float, digits: int) -> str:
    return f"{mean:.{digits}f} ± {sd:.{digits}f}"


@dataclass(frozen=True, eq=False)
class MethodComparison:
    """What :func:`compare_methods` computed (or read back from its cache).

    Attributes
    ----------
    per_subject
        As in :class:`PopulationResult`; every row has the ``preset`` it ran (the oracle's
        rows the preset ``oracle``).
    summary
        :func:`summarize` of ``per_subject``.
    failures
        Methods that could not be evaluated on a subject, with the preset and the error.
    settings
        Profile, subjects, seed, methods, runs, presets, oracle methods, ``beyond`` (each
        method beyond the paper that ran, with its preset), repetitions, alignment mode and
        engine.
    focus
        Labels of the method(s) the chapter is about (shown first).
    seconds
        Wall time of the evaluation when it was computed.
    cached
        True when read from the cache file (computed earlier, with the same key).
    cache_file
        The cache file, or None without a cache.
    """

    per_subject: pd.DataFrame
    summary: pd.DataFrame
    failures: pd.DataFrame
    settings: dict
    focus: tuple[str, ...]
    seconds: float
    cached: bool
    cache_file: Path | None = None

    @property
    def n(self) -> int:
        """Subjects of the study (a cell's own count is the summary's ``n``)."""
        return int(self.settings["subjects"])

    def _registry_order(self, labels) -> list[str]:
        """``labels`` in the order of the methods compared (the registry's)."""
        # lazy: the methods import numba
        from imututorial.methods import METHODS

        names = list(self.settings["methods"]) + list(self.settings.get("beyond", {}))
        place = {METHODS[n].label: i for i, n in enumerate(names)}
        return sorted(set(labels), key=lambda m: place.get(m, len(place)))

    def _order(self, labels) -> list[str]:
        """``labels`` in registry order, the chapter's method(s) first."""
        labels = self._registry_order(labels)
        return [m for m in self.focus if m in labels] + [m for m in labels if m not in self.focus]

    def table(self, reference: str = "vicon", beyond: bool = False) -> pd.DataFrame:
        """E (mm) and C as mean ± sd across subjects, per method and preset (rows, the
        chapter's method first among the paper's methods) and run (columns), against
        ``reference`` (``"vicon"``: the paper's E and C, or ``"truth"``: the true wrist): the
        paper's methods under the main
        presets, and with ``beyond`` the methods beyond the paper after them, each under its
        own preset (e.g. ``6``, ``offline``). The oracle is in :meth:`oracle_table`;
        ``subjects`` is the smallest cell count of the row."""
        if reference not in REFERENCES:
            raise ConfigurationError(f"reference {reference!r}: expected one of {REFERENCES}")
        s = self.summary[(self.summary.reference == reference) & (self.summary.preset != "oracle")]
        runs = list(self.settings["runs"])
        # lazy: the methods import numba
        from imututorial.methods import METHODS

        pairs = [
            (method, preset)
            for method in self._order(METHODS[n].label for n in self.settings["methods"])
            for preset in self.settings["presets"]
        ]
        if beyond:
            extra = self.settings.get("beyond", {})
            pairs += [(METHODS[n].label, p) for n, p in extra.items()]
        rows = []  # every method compared, also one that failed on every subject
        for method, preset in pairs:
            cells = s[(s.method == method) & (s.preset == preset)].set_index("run")
            row = {("", "method"): method, ("", "preset"): preset}
            for run in runs:
                if run in cells.index:
                    c = cells.loc[run]
                    row[(run, "E (mm)")] = _pm(c.E_mm_mean, c.E_mm_sd, 1)
                    row[(run, "C")] = _pm(c.C_mean, c.C_sd, 2)
                else:
                    row[(run, "E (mm)")] = row[(run, "C")] = "failed"
            row[("", "subjects")] = int(cells.n.min()) if len(cells) == len(runs) else 0
            rows.append(row)
        out = pd.DataFrame(rows)
        out.columns = pd.MultiIndex.from_tuples(out.columns)
        return out.set_index([("", "method"), ("", "preset")]).rename_axis(["method", "preset"])

    def _paired(
        self, a: tuple[str, str], b: tuple[str, str], reference: str, names: tuple[str, str]
    ) -> pd.DataFrame:
        """Per subject, E of ``a`` minus E of ``b`` (each a (label, preset)), per run and
        averaged over the runs, as the table of :meth:`paired` (the means of a and b in the
        columns ``names``)."""
        if reference not in REFERENCES:
            raise ConfigurationError(f"reference {reference!r}: expected one of {REFERENCES}")
        ps = self.per_subject[self.per_subject.reference == reference]
        wide = {}
        for label, preset in (a, b):
            rows = ps[(ps.method == label) & (ps.preset == preset)]
            if rows.empty:
                got = sorted(set(zip(ps.method, ps.preset, strict=True)))
                raise ConfigurationError(
                    f"method {label} with preset {preset!r}: no results against {reference!r} "
                    f"in this comparison (method, preset: {got})"
                )
            wide[(label, preset)] = rows.pivot_table(index="subject", columns="run", values="E_mm")
        wa, wb = wide[a], wide[b]
        runs = [r for r in self.settings["runs"] if r in wa and r in wb]
        wa, wb = wa[runs], wb[runs]
        pairs = {r: (wa[r], wb[r]) for r in runs}
        pairs["mean of runs"] = (wa.mean(axis=1, skipna=False), wb.mean(axis=1, skipna=False))
        out = {}
        for name, (x, y) in pairs.items():
            x, y = x.align(y)
            ok = x.notna() & y.notna()
            d = (x - y)[ok].to_numpy()
            mean, sd, lo, hi = _t_interval(d) if d.size else (np.nan,) * 4
            out[name] = {
                "n": int(ok.sum()),
                names[0]: float(x[ok].mean()),
                names[1]: float(y[ok].mean()),
                "diff_mean": mean,
                "diff_sd": sd,
                "diff_lo": lo,
                "diff_hi": hi,
                "p": _t_test_p(d),
            }
        return pd.DataFrame(out).T.rename_axis("run").astype({"n": int})

    def paired(
        self,
        label_a: str,
        preset_a: str,
        label_b: str,
        preset_b: str,
        reference: str = "truth",
    ) -> pd.DataFrame:
        """Paired over the subjects: E of method ``label_a`` with ``preset_a`` minus E of
        method ``label_b`` with ``preset_b`` (e.g. ``paired("4", "paper", "6", "offline")``:
        method 4 minus method 6, whose offline preset smooths method 4's paper filter), per
        run and averaged over the runs (row ``mean of runs``, the subjects with every run of
        both): ``n``, the means ``a`` and ``b``, ``diff_mean``, ``diff_sd``, ``diff_lo``,
        ``diff_hi`` (95 % t interval), ``p`` (paired t test, not adjusted). Positive: b has
        the lower error."""
        return self._paired((label_a, preset_a), (label_b, preset_b), reference, ("a", "b"))

    def describe_paired(
        self,
        label_a: str,
        preset_a: str,
        label_b: str,
        preset_b: str,
        reference: str = "truth",
    ) -> str:
        """What method ``label_b`` with ``preset_b`` changes against method ``label_a`` with
        ``preset_a``, as a sentence fragment computed from :meth:`paired` (for ``glue``).

        The pair is one comparison chosen before the data (e.g. method 6 against method 4,
        whose filter is its forward pass), a family of one: its p is not adjusted. A pair
        picked among several belongs to :meth:`pairwise`'s family instead."""
        g = self.paired(label_a, preset_a, label_b, preset_b, reference)
        b = f"method {label_b} ({preset_b})"
        p = float(g.loc["mean of runs", "p"])
        return _describe_difference(
            g, f"method {label_a} ({preset_a}) − {b}", b, "the two methods", p, 1
        )

    def oracle_gain(self, method: str, reference: str = "truth") -> pd.DataFrame:
        """Paired, per subject: E of the ``paper`` preset minus E of the ``oracle`` preset of
        ``method`` (a label), per run and averaged over the runs (row ``mean of runs``):
        ``n``, ``paper``/``oracle`` means, ``diff_mean``, ``diff_sd``, ``diff_lo``,
        ``diff_hi`` (95 % t interval), ``p`` (paired t test, not adjusted). Positive: the
        true geometry lowers the error."""
        ps = self.per_subject
        if not ((ps.method == method) & (ps.preset == "oracle")).any():
            raise ConfigurationError(f"method {method}: no oracle results in this comparison")
        return self._paired((method, "paper"), (method, "oracle"), reference, ("paper", "oracle"))

    def describe_oracle(self, method: str, reference: str = "truth") -> str:
        """What the oracle preset of ``method`` (a label) changes, as a sentence fragment
        computed from :meth:`oracle_gain` (for ``glue``)."""
        g = self.oracle_gain(method, reference)
        family = self.oracle_family(reference)
        return _describe_difference(
            g,
            "paper − oracle",
            "the true geometry",
            "the two presets",
            float(family.loc[method, "p_holm"]),
            len(family),
        )

    def oracle_family(self, reference: str = "truth") -> pd.DataFrame:
        """The oracle's family of comparisons: for each method with an oracle preset, the
        run-averaged paired difference paper − oracle (:meth:`oracle_gain`), ``n``,
        ``diff_mean``, ``diff_lo``, ``diff_hi``, ``p`` and ``p_holm`` (:func:`holm` over the
        methods)."""
        methods = self._order(self.per_subject.method[self.per_subject.preset == "oracle"])
        if not methods:
            raise ConfigurationError("no method of this comparison ran an oracle preset")
        rows = {
            m: self.oracle_gain(m, reference).loc["mean of runs"][
                ["n", "diff_mean", "diff_lo", "diff_hi", "p"]
            ]
            for m in methods
        }
        out = pd.DataFrame(rows).T.rename_axis("method").astype(float).astype({"n": int})
        out["p_holm"] = holm(out.p.to_numpy())
        return out

    def oracle_table(self, reference: str = "truth") -> pd.DataFrame:
        """The oracle apart: for each method with an oracle variant, E (mm) mean ± sd of the
        ``paper`` and ``oracle`` presets on the same subjects, and their paired difference
        (paper − oracle), per run."""
        methods = self._order(self.per_subject.method[self.per_subject.preset == "oracle"])
        rows = []
        for method in methods:
            g = self.oracle_gain(method, reference)
            s = self.summary[
                (self.summary.reference == reference) & (self.summary.method == method)
            ].set_index(["preset", "run"])
            row = {("", "method"): method}
            for run in g.index.drop("mean of runs"):
                for preset in ("paper", "oracle"):
                    c = s.loc[(preset, run)]
                    row[(run, preset)] = _pm(c.E_mm_mean, c.E_mm_sd, 1)
                row[(run, "paper − oracle")] = _pm(
                    g.loc[run, "diff_mean"], g.loc[run, "diff_sd"], 1
                )
            rows.append(row)
        if not rows:
            raise ConfigurationError("no method of this comparison ran an oracle preset")
        out = pd.DataFrame(rows)
        out.columns = pd.MultiIndex.from_tuples(out.columns)
        return out.set_index(("", "method")).rename_axis("method")

    def _run_averaged(self, preset: str, reference: str) -> pd.DataFrame:
        """Subjects x method labels (registry order): each subject's E averaged over the runs,
        for the subjects with every run of the method under ``preset``."""
        if reference not in REFERENCES:
            raise ConfigurationError(f"reference {reference!r}: expected one of {REFERENCES}")
        ps = self.per_subject
        ps = ps[(ps.reference == reference) & (ps.preset == preset)]
        n_runs = len(self.settings["runs"])
        g = ps.groupby(["method", "subject"]).E_mm
        avg = g.mean()[g.size() == n_runs].unstack("method")  # subjects x methods, all runs
        return avg[self._registry_order([m for m in ps.method.unique() if m in avg])]

    def pairwise(
        self, preset: str = "paper", reference: str = "truth", alpha: float = ALPHA
    ) -> pd.DataFrame:
        """Every pair of the methods of ``preset``, paired over the subjects: the family of
        comparisons fixed before looking at the data (each of the ``k`` methods against each
        other, ``k (k − 1) / 2`` pairs), so that a chapter may pick any pair of it (the two
        lowest means, its own method against the others) without choosing the test from the
        data that decides it.

        One row per pair ``(a, b)`` in registry order: ``n`` (subjects with every run of
        both), ``mean_a``, ``mean_b`` (run-averaged E, mm), ``diff_mean`` (a − b), its 95 % t
        interval ``diff_lo``, ``diff_hi`` (not adjusted), ``p`` (paired t test),
        ``p_holm`` (:func:`holm` over the family) and ``verdict``: ``"a lower"`` or
        ``"b lower"`` when ``p_holm < alpha``, else ``"not separated"``.
        """
        avg = self._run_averaged(preset, reference)
        labels = list(avg.columns)
        rows = []
        for k, a in enumerate(labels):
            for b in labels[k + 1 :]:
                both = avg[[a, b]].dropna()
                d = (both[a] - both[b]).to_numpy()
                dm, _, lo, hi = _t_interval(d) if d.size else (np.nan,) * 4
                rows.append(
                    {
                        "a": a,
                        "b": b,
                        "n": int(d.size),
                        "mean_a": float(both[a].mean()),
                        "mean_b": float(both[b].mean()),
                        "diff_mean": dm,
                        "diff_lo": lo,
                        "diff_hi": hi,
                        "p": _t_test_p(d),
                    }
                )
        cols = ["a", "b", "n", "mean_a", "mean_b", "diff_mean", "diff_lo", "diff_hi", "p"]
        out = pd.DataFrame(rows, columns=cols)
        out["p_holm"] = holm(out.p.to_numpy()) if len(out) else []
        sep = out.p_holm < alpha
        out["verdict"] = np.where(
            sep & (out.diff_mean < 0), "a lower", np.where(sep, "b lower", "not separated")
        )
        return out.set_index(["a", "b"])

    def standing(
        self, method: str, preset: str = "paper", reference: str = "truth", alpha: float = ALPHA
    ) -> Standing:
        """Where ``method`` (a label) stands among the methods of ``preset``: each subject's
        E averaged over the runs, ranked by the mean across subjects, with the paired
        difference to every other method (same subjects), its 95 % t interval and the
        verdict of :meth:`pairwise` (Holm over every pair of the preset's methods)."""
        avg = self._run_averaged(preset, reference)
        if method not in avg:
            ps = self.per_subject
            ps = ps[(ps.reference == reference) & (ps.preset == preset)]
            raise ConfigurationError(
                f"method {method!r} has no {preset!r} results against {reference!r} here; "
                f"methods: {sorted(set(ps.method))}"
            )
        pairs = self.pairwise(preset, reference, alpha)
        labels = self._order(list(avg.columns))
        rows = {}
        for other in labels:
            x = avg[other].dropna()
            mean, sd, _, _ = _t_interval(x.to_numpy())
            row = {"n": int(x.size), "mean": mean, "sd": sd}
            if other == method:
                row.update(diff_mean=0.0, diff_lo=0.0, diff_hi=0.0, p=np.nan, p_holm=np.nan)
                row["verdict"] = "-"
            else:
                flip = (other, method) in pairs.index  # the pair's a is the other method
                pr = pairs.loc[(other, method)] if flip else pairs.loc[(method, other)]
                sign = 1.0 if flip else -1.0  # the table's difference: other − method
                lo, hi = sorted((sign * pr.diff_lo, sign * pr.diff_hi))
                row.update(diff_mean=sign * pr.diff_mean, diff_lo=lo, diff_hi=hi)
                row.update(p=pr.p, p_holm=pr.p_holm)
                other_lower = "a lower" if flip else "b lower"
                row["verdict"] = (
                    "not separated"
                    if pr.verdict == "not separated"
                    else "lower"
                    if pr.verdict == other_lower
                    else "higher"
                )
            rows[other] = row
        table = pd.DataFrame(rows).T.rename_axis("method")
        table = table.astype({"n": int, "mean": float, "sd": float, "diff_mean": float})
        table = table.astype({"diff_lo": float, "diff_hi": float, "p": float, "p_holm": float})
        means = table["mean"]
        own = avg[method].dropna().to_numpy()
        mean, _, lo, hi = _t_interval(own)
        return Standing(
            method=method,
            preset=preset,
            reference=reference,
            n=int(own.size),
            mean=mean,
            ci95=(lo, hi),
            rank=1 + int((means.drop(method) < mean).sum()),
            of=int(means.size),
            best=str(means.idxmin()),
            best_mean=float(means.min()),
            lower=tuple(self._registry_order(table.index[table.verdict == "lower"])),
            higher=tuple(self._registry_order(table.index[table.verdict == "higher"])),
            unresolved=tuple(self._registry_order(table.index[table.verdict == "not separated"])),
            table=table,
            family=len(pairs),
            alpha=alpha,
        )


@dataclass(frozen=True, eq=False)
class TwinVsPaper:
    """The twin population against the paper's real subject (:func:`twin_vs_paper`).

    Attributes
    ----------
    table
        One row per cell of the paper's Table 1 (method, trial): ``run``, ``n`` (subjects),
        and for E (mm) and C each: ``paper`` (the published value), ``mean``, ``sd``, the
        prediction interval ``lo``, ``hi`` and ``inside`` (the published value within it).
        Columns ``E_paper``, ``E_mean``, …, ``C_inside``.
    preset, reference
        The preset and the reference of the twin's values (``"vicon"``: the paper's E, C).
    level
        Coverage of the prediction interval.
    subjects
        Subjects of the population.
    """

    table: pd.DataFrame
    preset: str
    reference: str
    level: float
    subjects: int

    @property
    def cells(self) -> int:
        """Table-1 cells (method x run)."""
        return len(self.table)

    @property
    def evaluated(self) -> int:
        """Cells the population has values for (at least two subjects)."""
        return int((self.table.n >= 2).sum())

    @property
    def inside_E(self) -> int:
        """Cells whose published E lies inside the twin's prediction interval."""
        return int(self.table.E_inside.sum())

    @property
    def inside_C(self) -> int:
        """Cells whose published C lies inside the twin's prediction interval."""
        return int(self.table.C_inside.sum())

    def formatted(self) -> pd.DataFrame:
        """The table for reading, indexed by method and trial: subjects, and for E (mm) and C
        the published value, the twin's ``mean (lo to hi)`` and ``inside`` (yes/no)."""
        t = self.table

        def interval(index: str, digits: int) -> list[str]:
            cols = (t[f"{index}_mean"], t[f"{index}_lo"], t[f"{index}_hi"])
            return [
                f"{m:.{digits}f} ({lo:.{digits}f} to {hi:.{digits}f})"
                for m, lo, hi in zip(*cols, strict=True)
            ]

        yes = {True: "yes", False: "no"}
        out = pd.DataFrame(
            {
                "method": t.method,
                "trial": t.trial,
                "subjects": t.n,
                "E paper (mm)": t.E_paper,
                "E twin (mm)": interval("E", 1),
                "E inside": t.E_inside.map(yes),
                "C paper": t.C_paper,
                "C twin": interval("C", 2),
                "C inside": t.C_inside.map(yes),
            }
        )
        return out.set_index(["method", "trial"])

    def outside(self, index: str = "E") -> pd.DataFrame:
        """The evaluated cells whose published ``index`` (``"E"`` or ``"C"``) lies outside
        the interval, with ``side``: ``"above"`` (the real subject's value is higher than
        the interval) or ``"below"``."""
        if index not in ("E", "C"):
            raise ConfigurationError(f"index {index!r}: expected 'E' or 'C'")
        t = self.table[(self.table.n >= 2) & ~self.table[f"{index}_inside"]]
        side = np.where(t[f"{index}_paper"] > t[f"{index}_hi"], "above", "below")
        return t.assign(side=side)


def twin_vs_paper(
    result,
    preset: str = "authors_code",
    reference: str = "vicon",
    level: float = 0.95,
) -> TwinVsPaper:
    """Each cell of the paper's Table 1 (:func:`imututorial.io.paper.published_table1`: the real
    subject's E and C per method and trial) beside the twin population of ``result``: the
    population's mean and its ``level`` prediction interval for one new subject
    (:func:`prediction_interval`: mean ± t · sd · √(1 + 1/n) over the subjects), and whether
    the published value lies inside.

    The real subject is one subject; if the twin's population were the population the real
    subject comes from, each published value would lie inside its interval with probability
    ``level``. A value outside says that the twin, with its profile and protocol, does not
    produce that subject's result for that method and run.

    Parameters
    ----------
    result
        A :class:`PopulationResult` or :class:`MethodComparison` (anything with a
        ``per_subject`` table with ``reference``, ``method``, ``preset``, ``run``, ``E_mm``,
        ``C``, ``subject``) that evaluated the paper's runs.
    preset
        The preset whose rows are compared (default ``"authors_code"``, the code that
        produced the published table).
    reference
        ``"vicon"`` (the paper's indices; default) or ``"truth"``.
    level
        Coverage of the prediction interval.

    A method or run the population did not evaluate keeps its row with ``n`` 0 and NaN
    values (not inside).
    """
    if reference not in REFERENCES:
        raise ConfigurationError(f"reference {reference!r}: expected one of {REFERENCES}")
    ps = result.per_subject
    if "preset" in ps:
        ps = ps[ps.preset == preset]
    ps = ps[ps.reference == reference]
    if ps.empty:
        got = sorted(set(result.per_subject.get("preset", [])))
        raise ConfigurationError(
            f"preset {preset!r} against {reference!r}: no rows in this population (presets: {got})"
        )
    rows = []
    for cell in published_table1().itertuples(index=False):
        run = TRIALS[cell.trial]
        here = ps[(ps.method == cell.method) & (ps.run == run)]
        row = {"method": cell.method, "trial": cell.trial, "run": run, "n": len(here)}
        for index, col, paper_value in (("E", "E_mm", cell.E_mm), ("C", "C", cell.C)):
            mean, sd, lo, hi = prediction_interval(here[col].to_numpy(), level)
            row.update(
                {
                    f"{index}_paper": float(paper_value),
                    f"{index}_mean": mean,
                    f"{index}_sd": sd,
                    f"{index}_lo": lo,
                    f"{index}_hi": hi,
                    f"{index}_inside": bool(lo <= paper_value <= hi),
                }
            )
        rows.append(row)
    subjects = int(ps.subject.nunique()) if "subject" in ps else 0
    return TwinVsPaper(pd.DataFrame(rows), preset, reference, level, subjects)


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


def _frame_to_json(df: pd.DataFrame) -> dict:
    return {"columns": list(df.columns), "data": {c: df[c].tolist() for c in df.columns}}


def _frame_from_json(obj: dict) -> pd.DataFrame:
    return pd.DataFrame({c: obj["data"][c] for c in obj["columns"]}, columns=obj["columns"])


def _read_cache(path: Path, key: dict):
    """The cached payload at ``path`` if it was computed for exactly ``key``, else None."""
    try:
        payload = json.loads(path.read_text())
    except (OSError, ValueError):
        return None  # absent or unreadable: computed again (and rewritten)
    if not isinstance(payload, dict) or payload.get("key") != key:
        return None  # another key (other code, data or settings): never reused
    return payload


class _FileLock:
    """An exclusive lock on ``path`` while computing (POSIX ``flock``; no lock elsewhere), so
    that two chapters executed at the same time compute one evaluation once."""

    def __init__(self, path: Path):
        self.path, self.fd = path, None

    def __enter__(self):
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX
            return self

        self.fd = os.open(self.path, os.O_CREAT | os.O_RDWR, 0o644)
        fcntl.flock(self.fd, fcntl.LOCK_EX)
        return self

    def __exit__(self, *exc):
        if self.fd is not None:
            import fcntl  # POSIX only: imported where it is used (see __enter__)

            fcntl.flock(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)
        return False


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
    # lazy: the methods import numba; keeps this module's import light
    from imututorial.methods import METHODS
    from imututorial.pipelines.reproduce import ORACLE, PAPER_RUNS, reproduce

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
    run_list = list(runs) if runs else list(PAPER_RUNS)
    # lazy: the twin is slow to import
    from imututorial.twin.config import ALL_RUNS

    bad = [r for r in run_list if r not in ALL_RUNS]
    if bad:
        raise ConfigurationError(f"unknown run(s) {bad}; known: {list(ALL_RUNS)}")
    if engine is not None and "engine" not in inspect.signature(reproduce).parameters:
        raise ConfigurationError(
            f"engine={engine!r}: this imututorial's reproduce() has no engine choice "
            "(use engine=None, the methods' default implementation)"
        )
    base = _base_config(profile, config)
    motion = {"runs": tuple(run_list)}
    if repetitions is not None:
        slow, fast = (int(r) for r in repetitions)
        motion.update(slow=slow, fast=fast)

    base = base.replace(motion=dataclasses.replace(base.motion, **motion))
    oracle_names = [n for n in names if oracle and hasattr(METHODS[n].params, ORACLE)]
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
    settings = {
        "profile": profile if config is None else "custom",
        "subjects": int(subjects),
        "seed": int(seed),
        "methods": names,
        "runs": run_list,
        "presets": preset_list,
        "oracle": oracle_names,
        "beyond": beyond_presets,
        "repetitions": [base.motion.slow, base.motion.fast],
        "mode": mode,
        "engine": engine,
    }
    key = {
        "format": CACHE_FORMAT,
        **settings,
        "config": hashlib.sha256(repr(base).encode()).hexdigest(),
        "code": code_fingerprint(),
    }
    labels = tuple(METHODS[n].label for n in focus_names)
    path = None
    if cache_dir is not None:
        folder = Path(cache_dir)
        folder.mkdir(parents=True, exist_ok=True)
        digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
        path = folder / f"comparison-{digest}.json"

    def result(payload, cached):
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

    def compute():
        t0 = time.perf_counter()
        tasks = [(base, seed, i, plan, run_list, mode, engine) for i in range(subjects)]
        done = _run_tasks(
            _comparison_task, tasks, jobs=jobs, scheduler=scheduler, progress=progress
        )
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

    if path is None:
        return result(compute(), cached=False)
    with _FileLock(path.with_suffix(".lock")):
        payload = _read_cache(path, key)
        if payload is not None:
            return result(payload, cached=True)
        payload = compute()

        atomic_write_text(path, json.dumps(payload, allow_nan=True))
    return result(payload, cached=False)
