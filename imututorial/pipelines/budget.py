"""The error budget of the paper's Sec. 4.3.4, quantified on the twin population.

The paper lists the error sources it could not separate — sensor-to-segment calibration, soft
tissue, magnetic disturbance, the body model and the Vicon reference. The twin
has a switch for each (:mod:`imututorial.twin.config`); :data:`SOURCES` maps every error
source of the profile ``realistic`` to its switches. For a source *s* and a *background*
profile *b*, the budget compares each subject with *s* on (the values of ``realistic``) and
with *s* off (the values of :data:`SOURCES`), everything else as in *b*:

    ΔE_s(b) = E(b with s on) − E(b with s off)

* background ``realistic``: *s* switched **off alone** — how much E would drop without it;
* background ``ideal``: *s* switched **on alone** — how much E it adds on the subject the
  methods were written for. For a source that ``ideal`` already has (sensor noise and bias,
  the mounting jitter, the Vicon marker noise, the camera), this is E(ideal) − E(ideal
  without it); for the others E(ideal with it) − E(ideal).

The pseudo-source ``"all"`` (background ``realistic`` only) switches every source at once —
with all of them off the configuration is the ``noise-free`` profile with the trunk sway of
the others — so the sum of the single sources can be compared with their joint effect (the
sources interact: the sum need not match).

Each configuration runs through the population pipeline
(:func:`imututorial.pipelines.population.evaluate_subject`: the paper's Section 4 on every subject,
E and C against the Vicon wrist and the true wrist), subject ``i`` with the same seed in every
configuration. The twin draws every random value of a source whether or not the source is on, so the
same subject with and without a source differs in that source only — except for two sources whose
draws the profiles' streams do not allow to pair without changing the profiles themselves: the
N-pose settling (``npose_settle``) re-draws the analysis session's
1° trunk sway, and the marker dropouts (``vicon_dropouts``) re-draw the later clusters'
marker noise and the camera's pixel noise. Both re-draws add zero-mean noise to their ΔE,
not a bias. The budget costs (#configurations × #subjects) subject evaluations of the
chosen methods: pass ``methods=``, ``runs=`` and ``sources=`` to restrict it.

The methods' noise settings (methods 1, 2 and 5 scale the covariances of the N-pose rest,
:class:`~imututorial.calibration.NoiseSettings`) are estimated once per subject, from that
subject's N-pose rest in the ``realistic`` configuration
(:func:`imututorial.pipelines.reproduce.noise_settings`), and given to every configuration of the
subject (``reproduce(..., noise=...)``): switching a source off changes the data, not the
filters' settings (``noise="own"``: each configuration its own, where switching the sensor
noise off also makes method 1 trust its accelerometer almost exactly).

>>> from imututorial.pipelines.budget import budget, write_budget
>>> result = budget(subjects=2, methods=["m1"], runs=["L_EF"], jobs=2)  # doctest: +SKIP
>>> write_budget(result, "_build/budget")                               # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import json
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from imututorial.errors import ConfigurationError, FallbackWarning
from imututorial.io.files import markdown_table
from imututorial.io.outputs import OutputFolder
from imututorial.pipelines.population import (
    SUBJECT_COLUMNS,
    evaluate_subject,
    memory_dataset,
    subject_config,
)
from imututorial.twin.config import ALL_RUNS, ImuErrors, SoftTissue, profile

__all__ = [
    "ALL",
    "BACKGROUNDS",
    "SHORT_RECORDING",
    "SOURCES",
    "BudgetResult",
    "Source",
    "budget",
    "budget_configs",
    "plot_tornado",
    "switch",
    "top_sources",
    "write_budget",
]

#: The two backgrounds — ``realistic`` (a source switched off alone) and ``ideal`` (a source
#: switched on alone).
BACKGROUNDS: tuple[str, ...] = ("realistic", "ideal")
#: The pseudo-source that switches every source of :data:`SOURCES` at once.
ALL = "all"
#: A short recording for a quick budget (``motion=``, with ``runs`` = the evaluated runs): one
#: slow and one fast repetition per run instead of the protocol's seven and two.
SHORT_RECORDING: dict[str, int] = {"slow": 1, "fast": 1}


@dataclass(frozen=True)
class Source:
    """One error source of the profile ``realistic`` and its twin switches.

    Attributes
    ----------
    name
        Short name (``--sources``).
    title
        What the source is, in the paper's words where it has them.
    off
        The switches (``"group.field"``, as ``imututorial twin --set`` spells them) and their
        value with the source off; with the source on they take the value of ``realistic``.
    documented
        Where the source's values and their basis are documented.
    """

    name: str
    title: str
    off: Mapping[str, Any]
    documented: str

    @property
    def switches(self) -> tuple[str, ...]:
        return tuple(self.off)


def _imu_off() -> dict[str, Any]:
    none = ImuErrors.none()
    names = (
        "gyro_noise",
        "gyro_noise_noisy",
        "gyro_bias",
        "gyro_bias_drift",
        "acc_noise",
        "acc_scale_mean",
        "acc_scale_std",
        "mag_noise",
        "hard_iron",
        "soft_iron",
        "drop_probability",
    )
    return {f"imu.{n}": getattr(none, n) for n in names}


def _sta_coupling_fields() -> tuple[str, ...]:
    return tuple(f for fields in SoftTissue.COUPLING.values() for f in fields)


def _imu_sources(cfg: str) -> tuple[Source, ...]:
    """The sensors' own errors: noise and bias, and the magnetic disturbance."""
    return (
        Source(
            "sensor",
            "sensor noise and bias",
            _imu_off(),
            f"{cfg}.ImuErrors (levels of the real units' static recording UpS1)",
        ),
        Source(
            "magnetic",
            "magnetometer disturbance (the steel desk)",
            {"imu.disturbance": None},
            f"{cfg}.DESK",
        ),
    )


def _body_sources(cfg: str) -> tuple[Source, ...]:
    """The body and the units on it: mounting, placement, the N-pose, soft tissue, lengths."""
    return (
        Source(
            "mounting",
            "sensor-to-segment calibration error (mounting off nominal)",
            {"motion.mount_jitter_deg": 0.0},
            f"{cfg}.MotionOptions.mount_jitter_deg",
        ),
        Source(
            "placement",
            "placement of the units by hand (along, around, off the bone)",
            {"subject.along_sd": 0.0, "subject.around_deg": 0.0, "subject.skin_sd_mm": 0.0},
            f"{cfg}.SubjectModel",
        ),
        Source(
            "npose_settle",
            "calibration N-pose not still at its edges",
            {"motion.npose_settle_s": 0.0},
            f"{cfg}.MotionOptions.npose_settle_s",
        ),
        Source(
            "soft_tissue",
            "soft-tissue artefact (axial lag, elevation / flexion coupling, inertial wobble)",
            {
                "soft_tissue.upper_arm_axial": (0.0, 0.0),
                "soft_tissue.forearm_axial": (0.0, 0.0),
                "soft_tissue.compliance_mm_per_ms2": 0.0,
                **{f"soft_tissue.{f}": (0.0, 0.0) for f in _sta_coupling_fields()},
            },
            f"{cfg}.SoftTissue (Hamming et al. 2012; Dumas et al. 2014; Leardini et al. 2005)",
        ),
        Source(
            "body_length",
            "body lengths of a drawn stature (the methods get them tape-measured, ±10 mm)",
            {"subject.from_stature": False, "subject.length_cv": 0.0},
            f"{cfg}.SubjectModel (Winter 2009; ANSUR II)",
        ),
        Source(
            "tape",
            "tape-measure error of the segment lengths the methods get (uniform ±10 mm)",
            {"subject.tape_error_mm": 0.0},
            f"{cfg}.SubjectModel.tape_error_mm",
        ),
        Source(
            "carrying_angle",
            "elbow carrying angle",
            {"subject.carrying_angle_deg": (0.0, 0.0)},
            f"{cfg}.SubjectModel.carrying_angle_deg",
        ),
    )


def _reference_sources(cfg: str) -> tuple[Source, ...]:
    """The references the estimates are compared with or aided by: Vicon and the camera."""
    return (
        Source(
            "vicon_cluster",
            "Vicon cluster placement (cluster origin off the unit)",
            {"vicon.cluster_offset_mm": (0.0, 0.0, 0.0), "vicon.cluster_offset_sd_mm": 0.0},
            f"{cfg}.ViconErrors.cluster_offset_mm",
        ),
        Source(
            "vicon_lag",
            "Vicon lag (0-3 samples, paper Sec. 4.1)",
            {"vicon.lag_samples": 0, "vicon.lag_samples_max": 0},
            f"{cfg}.ViconErrors.lag_samples",
        ),
        Source(
            "vicon_dropouts",
            "Vicon marker dropouts (occlusions)",
            {"vicon.dropout_rate_hz": 0.0},
            f"{cfg}.ViconErrors.dropout_rate_hz",
        ),
        Source(
            "vicon_noise",
            "Vicon marker noise and invalid frames",
            {
                "vicon.position_noise_mm": 0.0,
                "vicon.orientation_noise_rad": 0.0,
                "vicon.invalid_probability": 0.0,
            },
            f"{cfg}.ViconErrors",
        ),
        Source(
            "camera",
            "head camera: pixel noise and calibration error (method 4's aid)",
            {
                "camera.pixel_noise": 0.0,
                "camera.calibration_focal_sd_px": 0.0,
                "camera.calibration_principal_sd_px": 0.0,
                "camera.calibration_rotation_sd_deg": 0.0,
            },
            f"{cfg}.CameraModel",
        ),
    )


def _protocol_sources(cfg: str) -> tuple[Source, ...]:
    """The protocol: the N/T-pose convention and the tempo of the repetitions."""
    return (
        Source(
            "npose_convention",
            "N/T-pose convention drawn per subject (palms forward in N for about half)",
            {"motion.pose_convention": "thighs"},
            f"{cfg}.MotionOptions.pose_convention",
        ),
        Source(
            "tempo",
            "repetition speeds of the authors' recording (slower fast repetitions, spread)",
            {"motion.slow_move_s": 0.8, "motion.fast_move_s": 0.4, "motion.move_sd": 0.0},
            f"{cfg}.TwinConfig.realistic (the stored L_EF Vicon run)",
        ),
    )


def _sources() -> tuple[Source, ...]:
    """Every error source, in the budget's order (that of :data:`SOURCES`)."""
    cfg = "imututorial.twin.config"
    return (
        *_imu_sources(cfg),
        *_body_sources(cfg),
        *_reference_sources(cfg),
        *_protocol_sources(cfg),
    )


#: Every error source of the profile ``realistic`` with its switches (name → :class:`Source`).
SOURCES: dict[str, Source] = {s.name: s for s in _sources()}


def _get(config, key: str):
    group, name = key.split(".")
    return getattr(getattr(config, group), name)


def switch(config, sources: str | Sequence[str], on: bool):
    """``config`` with the switches of ``sources`` at their value in ``realistic`` (``on``) or
    at their off value (:attr:`Source.off`).

    Raises
    ------
    ConfigurationError
        An unknown source name.
    """
    names = [sources] if isinstance(sources, str) else list(sources)
    names = list(SOURCES) if names == [ALL] else names
    _check_sources(names)
    realistic = profile("realistic")
    groups: dict[str, dict[str, Any]] = {}
    for n in names:
        for key, off in SOURCES[n].off.items():
            group, fld = key.split(".")
            groups.setdefault(group, {})[fld] = _get(realistic, key) if on else off
    changes = {g: dataclasses.replace(getattr(config, g), **kv) for g, kv in groups.items()}
    return config.replace(**changes)


def _check_sources(names: Sequence[str]) -> None:
    bad = [n for n in names if n not in SOURCES]
    if bad:
        raise ConfigurationError(
            f"unknown error source(s) {bad}; known: {', '.join(SOURCES)} (or {ALL!r})"
        )


def _state(config, source: str) -> str:
    """``"on"``/``"off"`` when every switch of ``source`` in ``config`` has that state."""
    if source == ALL:
        states = {_state(config, s) for s in SOURCES}
        return states.pop() if len(states) == 1 else "mixed"
    on, off = switch(config, source, True), switch(config, source, False)
    return "on" if config == on else "off" if config == off else "mixed"


def budget_configs(
    sources: Sequence[str] | None = None, motion: Mapping[str, Any] | None = None
) -> tuple[dict[str, Any], pd.DataFrame]:
    """The distinct twin configurations of a budget, and which pair each ΔE compares.

    Returns ``(configs, pairs)``: ``configs`` maps a label (``"realistic"``, ``"realistic
    without soft_tissue"``, ``"ideal with soft_tissue"``, ``"all off"``, …) to a
    :class:`~imututorial.twin.TwinConfig`; ``pairs`` has one row per background and source
    (the listed ones, and ``"all"`` from ``realistic``) with the labels of its ``on`` and
    ``off`` configurations and whether the background already has the source
    (``in_background``). ``motion``
    changes :class:`~imututorial.twin.config.MotionOptions` of both backgrounds (e.g. a short
    recording: ``{"runs": ("L_EF",), "slow": 2, "fast": 1}``).
    """
    names = list(SOURCES) if sources is None else list(sources)
    _check_sources(names)
    if not names:
        raise ConfigurationError("the budget needs at least one error source")
    configs: dict[str, Any] = {}

    def add(label: str, cfg) -> str:
        for known, c in configs.items():
            if c == cfg:
                return known
        configs[label] = cfg
        return label

    bases = {}
    for b in BACKGROUNDS:
        cfg = profile(b)
        if motion:
            try:
                cfg = cfg.replace(motion=dataclasses.replace(cfg.motion, **dict(motion)))
            except TypeError as exc:
                raise ConfigurationError(f"motion changes {dict(motion)}: {exc}") from None
        bases[b] = cfg
        add(b, cfg)
    rows = []
    for b, base in bases.items():
        # "all" from ideal would be the pair (realistic, all off) again: only from realistic
        for s in [*names, ALL] if b == "realistic" else names:
            state = _state(base, s)
            if state == "mixed" and s != ALL:  # not so for the profiles; a guard for edits
                raise ConfigurationError(f"profile {b!r} has the source {s!r} partly on")
            on_cfg, off_cfg = switch(base, s, True), switch(base, s, False)
            if s == ALL:
                on_label = add(f"{b} with all", on_cfg)
                off_label = add("all off", off_cfg)
            else:
                on_label = add(f"{b} with {s}", on_cfg)
                off_label = add(f"{b} without {s}", off_cfg)
            rows.append(
                {
                    "background": b,
                    "source": s,
                    "in_background": state == "on",
                    "on": on_label,
                    "off": off_label,
                }
            )
    return configs, pd.DataFrame(rows)


@dataclass(frozen=True, eq=False)
class BudgetResult:
    """What :func:`budget` computed.

    Attributes
    ----------
    per_subject
        E and C of every configuration (``config``), subject, reference, method and run.
    deltas
        One row per background, source, subject, reference, method and run: ``E_on_mm``,
        ``E_off_mm``, ``dE_mm`` = on − off, ``C_on``, ``C_off``, ``dC``.
    summary
        Mean, sd and 95 % interval (Student t) of ΔE over the subjects, ΔC, the background's
        mean E and ``share`` = mean ΔE / mean E of the background, per background, source,
        reference, method and run.
    pairs
        :func:`budget_configs`'s pairs.
    failures
        Methods that could not be evaluated on a subject of a configuration.
    settings
        Subjects, seed, sources, methods, runs, preset, motion changes, workers, and the
        number of calibration fallbacks (:class:`~imututorial.errors.FallbackWarning`, one
        count per distinct message of a configuration and subject).
    """

    per_subject: pd.DataFrame
    deltas: pd.DataFrame
    summary: pd.DataFrame
    pairs: pd.DataFrame
    failures: pd.DataFrame
    settings: dict = field(default_factory=dict)


def _task(args):
    label, config, seed, index, methods, runs, preset, noise = args
    # the calibration's fallbacks (e.g. a magnetometer fit the short recording does not
    # determine) are counted, not printed once per configuration and subject
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FallbackWarning)
        rows, failures = evaluate_subject(config, seed, index, methods, runs, preset, noise=noise)
    notes = {str(w.message) for w in caught if issubclass(w.category, FallbackWarning)}
    for w in caught:
        if not issubclass(w.category, FallbackWarning):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return label, index, rows, failures, len(notes)


def _noise_task(args):
    """Subject ``index``'s noise settings (run → settings) in the baseline ``config``."""
    # lazy: keeps this module's import light
    from imututorial.pipelines.reproduce import noise_settings

    config, seed, index, runs = args
    return index, noise_settings(memory_dataset(subject_config(config, seed, index)), runs)


def _deltas(per_subject: pd.DataFrame, pairs: pd.DataFrame) -> pd.DataFrame:
    keys = ["subject", "reference", "method", "run"]
    by_config = {c: g.set_index(keys)[["E_mm", "C"]] for c, g in per_subject.groupby("config")}
    parts = []
    for p in pairs.itertuples(index=False):
        on, off = by_config.get(p.on), by_config.get(p.off)
        if on is None or off is None:
            continue
        both = on.merge(off, left_index=True, right_index=True, suffixes=("_on", "_off"))
        both = both.rename(columns={"E_mm_on": "E_on_mm", "E_mm_off": "E_off_mm"})
        both["dE_mm"] = both.E_on_mm - both.E_off_mm
        both["dC"] = both.C_on - both.C_off
        both.insert(0, "in_background", p.in_background)
        both.insert(0, "source", p.source)
        both.insert(0, "background", p.background)
        parts.append(both.reset_index())
    return pd.concat(parts, ignore_index=True)


def _summary(deltas: pd.DataFrame, per_subject: pd.DataFrame) -> pd.DataFrame:
    from scipy.stats import t

    keys = ["background", "source", "reference", "method", "run"]
    g = deltas.groupby(keys, sort=False)
    out = g.agg(
        in_background=("in_background", "first"),
        n=("dE_mm", "size"),
        dE_mean_mm=("dE_mm", "mean"),
        dE_sd_mm=("dE_mm", "std"),
        dC_mean=("dC", "mean"),
        dC_sd=("dC", "std"),
        E_on_mean_mm=("E_on_mm", "mean"),
        E_off_mean_mm=("E_off_mm", "mean"),
    )
    n = out.n.to_numpy()
    with np.errstate(invalid="ignore", divide="ignore"):
        half = np.where(
            n > 1, t.ppf(0.975, np.maximum(n - 1, 1)) * out.dE_sd_mm / np.sqrt(n), np.nan
        )
    out.insert(4, "dE_ci95_lo_mm", out.dE_mean_mm - half)
    out.insert(5, "dE_ci95_hi_mm", out.dE_mean_mm + half)
    base = (
        per_subject[per_subject.config.isin(BACKGROUNDS)]
        .groupby(["config", "reference", "method", "run"])
        .E_mm.mean()
    )
    idx = out.index
    e_bg = [base.get((b, r, m, run), np.nan) for b, _, r, m, run in idx]
    out["E_background_mean_mm"] = e_bg
    out["share"] = out.dE_mean_mm / out.E_background_mean_mm
    out = out.reset_index()
    titles = {**{s.name: s.title for s in SOURCES.values()}, ALL: "every source at once"}
    out.insert(2, "title", out.source.map(titles))
    return out


def budget(
    subjects: int = 10,
    sources: Sequence[str] | None = None,
    methods: Sequence[str] | None = None,
    runs: Sequence[str] | None = None,
    *,
    seed: int = 0,
    jobs: int = 1,
    preset: str = "authors_code",
    motion: Mapping[str, Any] | None = None,
    progress: bool = True,
    noise: str = "baseline",
) -> BudgetResult:
    """The error budget: ΔE of every source, off alone from ``realistic`` and on alone from
    ``ideal``, per method and run, over ``subjects`` subjects.

    Parameters
    ----------
    subjects
        Number of subjects (at least 1; the spread needs 2).
    sources
        Names in :data:`SOURCES` (default: all). ``"all"`` (every source at once) is always
        added.
    methods, runs
        Registry names (default: all) and evaluated runs (default: L_EF, L_SF, L_SA).
    seed
        Study seed: subject ``i`` has :func:`imututorial.pipelines.population.subject_seed` ``(seed,
        i)`` in every configuration.
    jobs
        Worker processes (joblib) over the (configuration, subject) pairs; ``-1``: every core.
    preset
        Parameter preset of every method.
    motion
        Changes of :class:`~imututorial.twin.config.MotionOptions` in both backgrounds (a
        shorter recording for a quick budget).
    noise
        Where the methods' noise settings come from (their noise rules start from N-pose
        rest statistics, :class:`~imututorial.calibration.NoiseSettings`): ``"baseline"``
        (default) — estimated once per subject, from that subject's N-pose rest in the
        ``realistic`` configuration, and given to every configuration of the subject, so that
        switching a source changes the data only; ``"own"`` — each configuration estimates
        its own (switching the sensor noise off then also changes the filters' settings).

    The result for a seed does not depend on ``jobs``.
    """
    names, run_list, configs, pairs = _checked(
        subjects, sources, methods, runs, jobs=jobs, preset=preset, motion=motion, noise=noise
    )
    subject_noise: dict[int, Any] = dict.fromkeys(range(subjects))
    if noise == "baseline":
        baseline = [(configs["realistic"], seed, i, run_list) for i in range(subjects)]
        subject_noise.update(_run_all(_noise_task, baseline, jobs))
    tasks = [
        (label, cfg, seed, i, names, run_list, preset, subject_noise[i])
        for label, cfg in configs.items()
        for i in range(subjects)
    ]
    per_subject, fails, fallbacks = _evaluate_configs(tasks, configs, jobs, progress)
    deltas = _deltas(per_subject, pairs)
    summary = _summary(deltas, per_subject)
    failures = pd.DataFrame(fails, columns=["config", "subject", "method", "error"])
    settings = {
        "subjects": subjects,
        "seed": seed,
        "sources": list(SOURCES) if sources is None else list(sources),
        "methods": names,
        "runs": run_list,
        "preset": preset,
        "motion": dict(motion or {}),
        "configs": len(configs),
        "jobs": jobs,
        "fallback_warnings": fallbacks,
        "noise": noise,
    }
    return BudgetResult(per_subject, deltas, summary, pairs, failures, settings)


def _checked(subjects, sources, methods, runs, *, jobs, preset, motion, noise):
    """The budget's arguments checked: ``(method names, runs, configs, pairs)``, the configs
    and pairs of :func:`budget_configs`."""
    # lazy: the methods import numba; keeps this module's import light
    from imututorial.methods import METHODS
    from imututorial.pipelines.reproduce import ORACLE, PAPER_RUNS

    if subjects < 1:
        raise ConfigurationError(f"--subjects {subjects}: the budget needs at least 1 subject")
    if jobs == 0:
        raise ConfigurationError("jobs must be >= 1 or -1 (every core)")
    names = list(methods) if methods else list(METHODS)
    unknown = [m for m in names if m not in METHODS]
    if unknown:
        raise ConfigurationError(f"unknown method(s) {unknown}; known: {list(METHODS)}")
    known = sorted({p for n in names for p in METHODS[n].presets} | {ORACLE})
    if preset not in known:
        raise ConfigurationError(f"unknown preset {preset!r} for these methods; known: {known}")
    run_list = list(runs) if runs else list(PAPER_RUNS)
    configs, pairs = budget_configs(sources, motion)
    performed = next(iter(configs.values())).motion.runs
    bad = [r for r in run_list if r not in ALL_RUNS or r not in performed]
    if bad:
        raise ConfigurationError(
            f"run(s) {bad} not performed by the budget's subjects (they perform {list(performed)})"
        )
    if noise not in ("baseline", "own"):
        raise ConfigurationError(f"noise must be 'baseline' or 'own', not {noise!r}")
    return names, run_list, configs, pairs


def _run_all(func, items, jobs: int):
    """``func`` over ``items``: serially (lazily, as ``map``) or with joblib, in the order
    the workers finish."""
    if jobs == 1:
        return map(func, items)
    from joblib import Parallel, delayed  # lazy: joblib only for parallel budgets

    par = Parallel(n_jobs=jobs, return_as="generator_unordered")
    return par(delayed(func)(t) for t in items)


def _evaluate_configs(tasks, configs, jobs: int, progress: bool):
    """Every (configuration, subject) task evaluated: ``(per_subject, failures, fallbacks)``,
    the per-subject table in one column and row order whatever the order the workers finished
    in, the failure records, and the number of calibration fallbacks."""
    from tqdm import tqdm

    rows: list[dict] = []
    fails: list[dict] = []
    with tqdm(total=len(tasks), desc="budget (configs × subjects)", disable=not progress) as bar:
        results = _run_all(_task, tasks, jobs)
        fallbacks = 0
        for label, _, r, f, n_notes in results:
            rows += [{"config": label, **x} for x in r]
            fails += [{"config": label, **x} for x in f]
            fallbacks += n_notes
            bar.update()
    per_subject = pd.DataFrame(rows)
    if per_subject.empty:
        raise ConfigurationError("no results: every method failed on every subject")
    # one column order whatever the order the workers finished in (a subject of the ideal
    # background has no stature: pandas would put the column where it first appears)

    lead = ["config", "subject", "seed", *(c for c in SUBJECT_COLUMNS if c in per_subject)]
    per_subject = per_subject[lead + [c for c in per_subject.columns if c not in lead]]
    order = {c: k for k, c in enumerate(configs)}
    per_subject = per_subject.sort_values(
        ["config", "subject"], key=lambda c: c.map(order) if c.name == "config" else c
    ).reset_index(drop=True)
    return per_subject, fails, fallbacks


def _run_averaged(result: BudgetResult, reference: str, background: str) -> pd.DataFrame:
    """ΔE averaged over the runs per subject, then mean and sd over the subjects."""
    d = result.deltas
    d = d[(d.reference == reference) & (d.background == background)]
    per = d.groupby(["source", "method", "subject"], sort=False).dE_mm.mean()
    g = per.groupby(["source", "method"], sort=False)
    return pd.DataFrame({"dE_mean_mm": g.mean(), "dE_sd_mm": g.std(), "n": g.size()})


def top_sources(
    result: BudgetResult, k: int = 3, reference: str = "vicon", background: str = "realistic"
) -> pd.DataFrame:
    """The ``k`` sources with the largest run-averaged mean ΔE per method (``"all"`` left
    out): one row per method and rank."""
    avg = _run_averaged(result, reference, background).reset_index()
    avg = avg[avg.source != ALL]
    out = (
        avg.sort_values(["method", "dE_mean_mm"], ascending=[True, False])
        .groupby("method", sort=False)
        .head(k)
    )
    out = out.assign(rank=out.groupby("method").cumcount() + 1)
    return out[["method", "rank", "source", "dE_mean_mm", "dE_sd_mm", "n"]].reset_index(drop=True)


def plot_tornado(result: BudgetResult, reference: str = "vicon", methods=None):
    """A tornado chart per method: for every source, the change of E (run-averaged, mean ± sd
    over the subjects) when it is removed alone from ``realistic`` (left, −ΔE) and added alone
    to ``ideal`` (right, +ΔE), sorted by the first."""
    import matplotlib.pyplot as plt

    from imututorial.viz.palette import NEUTRAL, color_for

    real = _run_averaged(result, reference, "realistic")
    ideal = _run_averaged(result, reference, "ideal")
    labels = list(dict.fromkeys(result.deltas.method))
    labels = [m for m in labels if methods is None or m in methods]
    fig, axes = plt.subplots(
        1, len(labels), figsize=(3.4 * len(labels) + 1.5, 0.32 * len(SOURCES) + 1.6), squeeze=False
    )
    for ax, m in zip(axes[0], labels, strict=True):
        r = real.xs(m, level="method").drop(index=ALL, errors="ignore")
        i = ideal.xs(m, level="method").reindex(r.index)
        r = r.sort_values("dE_mean_mm")
        i = i.loc[r.index]
        y = np.arange(len(r))
        c = color_for(m)
        ax.barh(y, -r.dE_mean_mm, xerr=r.dE_sd_mm, color=c, label="removed from realistic")
        ax.barh(
            y,
            i.dE_mean_mm,
            xerr=i.dE_sd_mm,
            color=c,
            alpha=0.45,
            hatch="//",
            label="added to ideal",
        )
        ax.axvline(0.0, color=NEUTRAL, lw=0.8)
        ax.set_yticks(y, r.index if ax is axes[0][0] else [""] * len(y))
        ax.set_title(f"method {m}")
        ax.set_xlabel(f"change of E (mm), vs {reference} wrist")
    axes[0][0].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return fig


def _schema(df: pd.DataFrame, descriptions: Mapping[str, str]) -> dict:
    def kind(dtype) -> str:
        if pd.api.types.is_bool_dtype(dtype):
            return "boolean"
        if pd.api.types.is_integer_dtype(dtype):
            return "integer"
        if pd.api.types.is_float_dtype(dtype):
            return "number"
        return "string"

    return {
        "fields": [
            {"name": c, "type": kind(df[c].dtype), "description": descriptions.get(c, "")}
            for c in df.columns
        ]
    }


_DESCRIPTIONS = {
    "config": "twin configuration (a background with one source switched, or 'all off')",
    "background": "realistic (source switched off alone) or ideal (source switched on alone)",
    "source": "error source (imututorial.pipelines.budget.SOURCES), 'all' = every source at once",
    "title": "what the source is",
    "in_background": "the background profile has the source on",
    "reference": "vicon = the Vicon wrist cluster (the paper's E), truth = the true wrist",
    "method": "method label",
    "preset": "parameter preset the method ran",
    "run": "functional run",
    "subject": "subject index of the study",
    "seed": "twin seed of the subject",
    "n": "subjects in the cell",
    "E_mm": "E (paper Eq. 28), mm",
    "C": "C (paper Eq. 29)",
    "E_on_mm": "E with the source on, mm",
    "E_off_mm": "E with the source off, mm",
    "dE_mm": "E with the source on minus E with it off, mm",
    "dC": "C with the source on minus C with it off",
    "dE_mean_mm": "mean of dE over the subjects, mm",
    "dE_sd_mm": "standard deviation (ddof 1) of dE over the subjects, mm",
    "dE_ci95_lo_mm": "95 % confidence interval of the mean dE (Student t), lower end, mm",
    "dE_ci95_hi_mm": "95 % confidence interval of the mean dE (Student t), upper end, mm",
    "dC_mean": "mean of dC over the subjects",
    "dC_sd": "standard deviation of dC over the subjects",
    "E_on_mean_mm": "mean E with the source on, mm",
    "E_off_mean_mm": "mean E with the source off, mm",
    "E_background_mean_mm": "mean E of the background profile, mm",
    "share": "dE_mean_mm / E_background_mean_mm",
}


def _markdown(result: BudgetResult, reference: str = "vicon") -> str:
    s = result.settings
    lines = [
        f"# Error budget: {s['subjects']} subjects, seed {s['seed']}, preset `{s['preset']}`",
        "",
        f"Methods {', '.join(s['methods'])}; runs {', '.join(s['runs'])}; "
        f"{s['configs']} twin configurations. ΔE = E with the source on − E with it off "
        "(mm), mean ± sd over the subjects, run-averaged. Noise settings: "
        + (
            "each subject's realistic N-pose, in every configuration."
            if s.get("noise", "baseline") == "baseline"
            else "each configuration's own N-pose."
        ),
        "",
    ]
    for b, what in (("realistic", "switched off alone"), ("ideal", "switched on alone")):
        avg = _run_averaged(result, reference, b).reset_index()
        avg["cell"] = [
            f"{m:+.1f} ± {d:.1f}" for m, d in zip(avg.dE_mean_mm, avg.dE_sd_mm, strict=True)
        ]
        tab = avg.pivot(index="source", columns="method", values="cell")
        tab = tab.reindex([x for x in [*SOURCES, ALL] if x in tab.index]).reset_index()
        lines += [f"## Background `{b}`: each source {what} (vs {reference})", ""]
        lines += [markdown_table(tab), ""]
    if len(result.failures):
        lines += ["## Failures", "", markdown_table(result.failures), ""]
    return "\n".join(lines)


def write_budget(
    result: BudgetResult,
    out_dir: str | Path,
    *,
    force: bool = True,
    force_hint: str = "force=True",
) -> list[Path]:
    """``budget_per_subject.csv``, ``budget_deltas.csv``, ``budget_summary.csv`` (with a
    Frictionless ``datapackage.json`` describing their columns), ``budget_summary.md``,
    ``budget_tornado.png`` and the failures (if any). Every file is built in memory first and
    written at once through :class:`imututorial.io.outputs.OutputFolder` (earlier outputs
    replaced where ``force``; a file imututorial did not write in ``out_dir`` stops it before
    anything is written)."""
    import matplotlib

    matplotlib.use("Agg")

    # lazy: matplotlib
    from imututorial.viz.plots import figure_png

    tables = {
        "budget_per_subject.csv": result.per_subject,
        "budget_deltas.csv": result.deltas,
        "budget_summary.csv": result.summary,
    }
    if len(result.failures):
        tables["budget_failures.csv"] = result.failures
    files: dict[str, bytes] = {n: t.to_csv(index=False).encode() for n, t in tables.items()}
    package = {
        "profile": "tabular-data-package",
        "name": "imututorial-error-budget",
        "description": "The error budget of imututorial.pipelines.budget: "
        + json.dumps(result.settings, default=str),
        "resources": [
            {
                "name": n.removesuffix(".csv").replace("_", "-"),
                "path": n,
                "profile": "tabular-data-resource",
                "format": "csv",
                "schema": _schema(t, _DESCRIPTIONS),
            }
            for n, t in tables.items()
        ],
    }
    files["datapackage.json"] = json.dumps(package, indent=2).encode()
    files["budget_summary.md"] = _markdown(result).encode()
    fig = plot_tornado(result)
    files["budget_tornado.png"] = figure_png(fig)
    with OutputFolder(out_dir, force=force, force_hint=force_hint) as folder:
        for n, data in files.items():
            folder.write_bytes(n, data)
    return folder.written
