"""Evaluation over a population of twin subjects: E and C as mean, spread and interval.

One subject of a study is the twin profile (``realistic`` by default, see
:data:`imututorial.twin.config.PROFILES`) with a seed of its own: subject ``i`` of a study with
seed ``s`` gets ``numpy.random.SeedSequence(s).spawn(...)[i]``, so its draws (body, placement,
soft tissue, noise) do not depend on how many subjects the study has, which other subjects run,
or on how many workers run them. Each subject goes through the paper's Section-4 pipeline
(:func:`imututorial.reproduce.twin_dataset`, :func:`~imututorial.reproduce.reproduce`,
:func:`~imututorial.reproduce.truth_errors`): E and C against the Vicon wrist (what the paper
reports) and against the twin's true wrist joint centre. :func:`evaluate` runs the subjects
serially, in parallel with joblib on one machine, or on a Dask distributed scheduler, and
:func:`summarize` reports mean, standard deviation and the 95 % confidence interval of the mean
(Student t) across subjects, per method and run.

>>> from imututorial.population import evaluate, write_population
>>> study = evaluate("realistic", subjects=4, methods=["m1"], runs=["L_EF"])  # doctest: +SKIP
>>> write_population(study, "_build/population")                             # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from imututorial.errors import ConfigurationError, ImututorialError

__all__ = [
    "REFERENCES",
    "PopulationResult",
    "evaluate",
    "evaluate_subject",
    "memory_dataset",
    "subject_config",
    "subject_seed",
    "summarize",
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

    Equivalent to :func:`imututorial.reproduce.twin_dataset` (which writes the ``.mat`` and
    truth files and reads them back; a test checks that both give the same results) without
    the cost of compressing and writing them.
    """
    from imututorial.camera import camera_from_struct
    from imututorial.recording import session_from_struct
    from imututorial.reproduce import DataSet
    from imututorial.twin import simulate_all
    from imututorial.twin.writer import session_struct, truth_dict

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
    )


def _base_config(profile, config):
    from imututorial.twin import TwinConfig
    from imututorial.twin.config import profile as named_profile

    if config is not None:
        if not isinstance(config, TwinConfig):
            raise ConfigurationError(f"config must be a TwinConfig, got {type(config).__name__}")
        return config
    return named_profile(profile)


def _rows_of(result, index: int, seed: int) -> list[dict]:
    from imututorial.reproduce import truth_errors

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
) -> tuple[list[dict], list[dict]]:
    """Simulate subject ``index`` and evaluate ``methods`` on ``runs``.

    Returns ``(rows, failures)``: one row per reference, method and run (``subject``,
    ``seed``, the subject's body, ``reference``, ``method``, ``preset`` (the one the method
    ran: with ``"oracle"``, ``"paper"`` for methods without an oracle variant), ``run``,
    ``E_mm``, ``C``), and
    one record per method that could not be evaluated on this subject (``subject``,
    ``method``, ``error``) — kept, not hidden: the summary counts the subjects of each cell.
    ``in_memory=False`` goes through the files (:func:`imututorial.reproduce.twin_dataset`).
    """
    from imututorial.methods import METHODS
    from imututorial.reproduce import reproduce, twin_dataset

    config = subject_config(base, seed, index)
    dataset = memory_dataset(config) if in_memory else twin_dataset(config)
    try:
        result = reproduce(dataset, methods, runs, preset=preset, mode=mode, progress=False)
        return _rows_of(result, index, config.seed), []
    except _FAILURES:
        pass  # one method (or the calibration) failed: try them one at a time
    rows, failures = [], []
    for name in methods:
        try:
            result = reproduce(dataset, [name], runs, preset=preset, mode=mode, progress=False)
        except _FAILURES as exc:
            failures.append({"subject": index, "method": METHODS[name].label, "error": str(exc)})
            continue
        rows += _rows_of(result, index, config.seed)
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
    from imututorial.methods import METHODS
    from imututorial.reproduce import PAPER_RUNS

    if subjects < 2:
        raise ConfigurationError(f"--subjects {subjects}: a population needs at least 2 subjects")
    names = list(methods) if methods else list(METHODS)
    unknown = [m for m in names if m not in METHODS]
    if unknown:
        raise ConfigurationError(f"unknown method(s) {unknown}; known: {list(METHODS)}")
    from imututorial.reproduce import ORACLE

    known = sorted({p for n in names for p in METHODS[n].presets} | {ORACLE})
    if preset not in known:
        raise ConfigurationError(f"unknown preset {preset!r} for these methods; known: {known}")
    run_list = list(runs) if runs else list(PAPER_RUNS)
    base = _base_config(profile, config)
    from imututorial.twin.config import ALL_RUNS

    bad = [r for r in run_list if r not in ALL_RUNS]
    if bad:
        raise ConfigurationError(f"unknown run(s) {bad}; known: {list(ALL_RUNS)}")
    if jobs == 0:
        raise ConfigurationError("jobs must be >= 1 or -1 (every core)")
    tasks = [(base, seed, i, names, run_list, preset, mode) for i in range(subjects)]
    results: dict[int, tuple[list[dict], list[dict]]] = {}
    with _progress(subjects, progress) as bar:
        if scheduler is not None:
            from distributed import Client, as_completed

            try:
                client = Client(scheduler, timeout="10s")
            except (OSError, TimeoutError) as exc:
                raise ConfigurationError(
                    f"--scheduler {scheduler}: cannot reach a Dask scheduler there ({exc})"
                ) from None
            with client:
                futures = client.map(_task, tasks, pure=False)
                for fut in as_completed(futures):
                    i, res = fut.result()
                    results[i] = res
                    bar.update()
        elif jobs == 1:
            for t in tasks:
                i, res = _task(t)
                results[i] = res
                bar.update()
        else:
            from joblib import Parallel, delayed

            par = Parallel(n_jobs=jobs, return_as="generator_unordered")
            for i, res in par(delayed(_task)(t) for t in tasks):
                results[i] = res
                bar.update()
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
    from imututorial.io_utils import markdown_table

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


def plot_population(result: PopulationResult, reference: str = "vicon"):
    """E per method for every run: each subject a dot, the mean ± sd a bar (one axis per run)."""
    import matplotlib.pyplot as plt

    df = result.per_subject[result.per_subject.reference == reference]
    runs = list(dict.fromkeys(df.run))
    fig, axes = plt.subplots(1, len(runs), figsize=(4.0 * len(runs), 3.6), squeeze=False)
    summ = result.summary[result.summary.reference == reference]
    for ax, run in zip(axes[0], runs, strict=True):
        tab = summ[summ.run == run]
        x = np.arange(len(tab))
        ax.bar(x, tab.E_mm_mean, yerr=tab.E_mm_sd, color="0.85", edgecolor="0.3", capsize=3)
        for k, method in enumerate(tab.method):
            e = df[(df.run == run) & (df.method == method)].E_mm.to_numpy()
            ax.plot(np.full(e.size, x[k]) + np.linspace(-0.15, 0.15, e.size), e, ".", ms=4)
        ax.set_xticks(x, tab.method, rotation=30)
        ax.set_title(run)
        ax.set_ylabel(f"E (mm) vs {reference} wrist")
    fig.tight_layout()
    return fig


def write_population(result: PopulationResult, out_dir: str | Path) -> list[Path]:
    """``population_per_subject.csv``, ``population_summary.csv``/``.md``, the failures (if
    any) and ``population_E.png``; every file written atomically."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from imututorial.io_utils import atomic_write_bytes, atomic_write_text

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
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    written.append(atomic_write_bytes(out / "population_E.png", buf.getvalue()))
    return written
