"""How fragile the published numbers are: E and C of the stored results under other analysis
choices.

The paper's Table 1 (EFE column) and Table 2 for methods 4 and 5 follow from the stored wrist
trajectories and the Vicon record through a handful of choices the paper mentions only in
passing (Sec. 4.1.1): where the two N-pose origins are taken, which samples the rotation is
fitted on, which samples are compared, whether a reflection is allowed, and the manual time
synchronisation of the two systems. This module recomputes E and C (whole trial, Eq. 28-29,
and per cycle) while these choices vary, one at a time (:func:`sweep`) and jointly on a grid
(:func:`grid`), and says which of the paper's rankings survive them.

The factors (:func:`default_factors`, MATLAB 1-based inclusive windows like
:class:`~imututorial.io.paper.RunProtocol`):

``lag``
    The estimate is re-timed by −5 … +5 samples: Vicon sample ``k`` is compared with estimate
    sample ``k + lag`` (indices clipped to the record, i.e. the first/last sample is held).
    The paper synchronised the two systems by hand and bounds the error by 3 samples (30 ms,
    Sec. 4); ±5 covers that bound with a margin. The N-pose window of the estimate moves with
    the estimate (it is given in Vicon time).
``reflection``
    ``best`` (the authors' choice: the better of the best proper and the best improper matrix
    by the residual over the whole run), ``proper`` (a rotation, what Eq. 26 says) or
    ``improper`` (a rotation and a reflection, which the authors' code allowed).
``compare_from``
    The first compared sample (``compidxs(1)``; the authors: 50, because method 5's filter
    starts from q = 0 and jumps in the first samples). As in the authors' code, where one
    index vector serves both, the rotation is fitted on the compared samples unless
    ``fit_window`` says otherwise. Levels from 1 (every sample) to 250 (the static start and
    most of the first flexion left out); the cycles' boundaries are shifted by the authors'
    rule (:func:`imututorial.evaluation.metrics.cycle_windows`), so cycles 1-9 keep their samples.
``fit_window``
    The samples the rotation is fitted on: the compared samples (authors); the whole record;
    the first flexion only (compidxs(1) to the first rest); the start through cycle 2; the
    slow part (through cycle 7, the fast cycles held out). The last three fit on part of the
    trial and judge on all of it, which is what an analyst who does not want to fit the
    alignment on the data it is judged on would do.
``npose``
    The N-pose origins: the estimate's window (the authors: samples 271-273, the first rest)
    at the Vicon window 1-70, at the static start once method 5 has settled (compidxs(1) to
    120, before the arm moves at ≈ 130), or at any other rest of the authors' ``npidxs``
    (3 samples, like theirs); the Vicon window either the authors' 1-70 or the same window as
    the estimate's (both origins at the same instant).

The evaluation reuses :func:`imututorial.evaluation.alignment.align` for every alignment and
:func:`imututorial.evaluation.metrics.cycle_windows` for the cycles; E and C of many aligned
trajectories are computed in one vectorised pass that equals
:func:`imututorial.evaluation.metrics.evaluate` (``tests/pipelines/test_fragility.py`` checks it
setting by setting).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from imututorial.errors import ConfigurationError
from imututorial.evaluation.alignment import Mode, align
from imututorial.evaluation.metrics import cycle_windows
from imututorial.io.paper import TRIALS, RunProtocol, published_table1, published_table2
from imututorial.io.results import StoredResults

from ._fragility_indices import _batch_indices, _lagged, _window

__all__ = [
    "FACTORS",
    "FAST_CYCLES",
    "SLOW_CYCLES",
    "SYNC_BOUND_SAMPLES",
    "Factor",
    "FragilityStudy",
    "Level",
    "Ranking",
    "Setting",
    "compute",
    "default_factors",
    "grid",
    "joint_settings",
    "one_at_a_time",
    "paper_level",
    "published_rankings",
    "sweep",
]

#: The factors, in the order of the tables.
FACTORS: tuple[str, ...] = ("fit_window", "compare_from", "reflection", "lag", "npose")
#: The paper's slow and fast cycles of the EFE trial, cycles 1-7 slow and 8-9 fast (Sec. 4.2).
SLOW_CYCLES: tuple[int, ...] = (1, 2, 3, 4, 5, 6, 7)
FAST_CYCLES: tuple[int, ...] = (8, 9)
#: The paper's bound on the manual IMU-Vicon synchronisation error, up to 3 samples (30 ms
#: at 100 Hz; Sec. 4).
SYNC_BOUND_SAMPLES = 3
#: Lags of the grid (samples at 100 Hz): the paper's synchronisation bound, with a margin.
LAGS: tuple[int, ...] = tuple(range(-5, 6))
#: First compared samples (1-based) of the grid.
COMPARE_FROM: tuple[int, ...] = (1, 25, 50, 100, 150, 200, 250)
#: Sample (1-based) before which the arm is still at rest in L_EF (the movement starts ≈ 130).
STATIC_UNTIL = 120


@functools.lru_cache(maxsize=256)
def _short_periods(npidxs: tuple[int, ...], first: int) -> list[int]:
    return [i for i, w in enumerate(cycle_windows(npidxs, first)) if w.size < 2]


@dataclass(frozen=True)
class Setting:
    """One choice of every analysis option (windows MATLAB 1-based and inclusive).

    Attributes
    ----------
    lag
        Samples; Vicon sample ``k`` is compared with estimate sample ``k + lag``.
    reflection
        Alignment mode of :func:`imututorial.evaluation.alignment.align`.
    fit_window
        Samples the rotation is fitted on; ``None``: the compared samples (the authors).
    compare_from
        First compared sample (``compidxs(1)``); the last is the run's ``compidxs(2)``.
    model_npose
        The estimate's N-pose window (in Vicon time).
    reference_npose
        The Vicon N-pose window; ``None``: the same as ``model_npose``.
    """

    lag: int
    reflection: Mode
    fit_window: tuple[int, int] | None
    compare_from: int
    model_npose: tuple[int, int]
    reference_npose: tuple[int, int] | None

    @classmethod
    def paper(cls, run: RunProtocol) -> Setting:
        """The authors' setting for ``run`` (their ``alignment.m`` and ``compute_err.m``)."""
        return cls(
            lag=0,
            reflection="best",
            fit_window=None,
            compare_from=run.compidxs[0],
            model_npose=run.model_npose,
            reference_npose=run.reference_npose,
        )

    @property
    def reference_window(self) -> tuple[int, int]:
        return self.model_npose if self.reference_npose is None else self.reference_npose

    def fit(self, run: RunProtocol) -> tuple[int, int]:
        """The fit window actually used (1-based, inclusive)."""
        return (self.compare_from, run.compidxs[1]) if self.fit_window is None else self.fit_window

    def check(self, run: RunProtocol, n_samples: int) -> None:
        """Raise :class:`~imututorial.errors.ConfigurationError` if the setting is unusable."""
        if self.reflection not in ("best", "proper", "improper"):
            raise ConfigurationError(
                f"{self}: reflection must be 'best', 'proper' or 'improper', "
                f"not {self.reflection!r}"
            )
        if not isinstance(self.lag, int | np.integer) or abs(self.lag) >= n_samples // 10:
            raise ConfigurationError(
                f"{self}: lag must be an integer number of samples below {n_samples // 10}"
            )
        for name, (lo, hi) in (
            ("fit_window", self.fit(run)),
            ("model_npose", self.model_npose),
            ("reference_npose", self.reference_window),
            ("compare_from..compidxs(2)", (self.compare_from, run.compidxs[1])),
        ):
            if not (1 <= lo <= hi <= n_samples):
                raise ConfigurationError(
                    f"{self}: {name} ({lo}, {hi}) must satisfy 1 <= first <= last <= {n_samples}"
                )
        if run.npidxs is not None:
            short = _short_periods(run.npidxs, self.compare_from)
            if short:
                raise ConfigurationError(
                    f"{self}: compare_from={self.compare_from} leaves period(s) {short} with "
                    f"fewer than 2 samples (the first rest is sample {run.npidxs[1]})"
                )


@dataclass(frozen=True)
class Level:
    """One level of a factor: a label and the :class:`Setting` fields it sets."""

    label: str
    changes: Mapping[str, Any]


@dataclass(frozen=True)
class Factor:
    """An analysis choice, its levels (the paper's among them) and why these levels."""

    name: str
    title: str
    levels: tuple[Level, ...]
    justification: str


def _rest_window(r: int) -> tuple[int, int]:
    return (r - 1, r + 1)


def default_factors(run: RunProtocol, n_samples: int) -> tuple[Factor, ...]:
    """The factors and levels of the study for ``run`` (see the module docstring).

    The levels are built from the run's own windows: its ``compidxs``, its rest moments
    ``npidxs`` (the N-pose windows and the cycle-based fit windows) and its length.
    """
    if run.npidxs is None or len(run.npidxs) < 10:
        raise ConfigurationError(
            f"run {run.name}: the fragility study needs the rest moments of at least 9 cycles"
        )
    c0, c1 = run.compidxs
    rests = run.npidxs[1:-1]
    paper = Setting.paper(run)
    fit = Factor(
        "fit_window",
        "alignment (fit) window",
        (
            Level(f"compared samples {c0}-{c1} (paper)", {"fit_window": None}),
            Level(f"whole record (1-{n_samples})", {"fit_window": (1, n_samples)}),
            Level(f"first flexion ({c0}-{rests[0]})", {"fit_window": (c0, rests[0])}),
            Level(f"through cycle 2 ({c0}-{rests[2]})", {"fit_window": (c0, rests[2])}),
            Level(f"slow cycles ({c0}-{rests[7]})", {"fit_window": (c0, rests[7])}),
        ),
        "The authors fit the rotation on the samples they then judge; the whole record is the "
        "simplest alternative; fitting on the first flexion, on the first cycles or on the "
        "slow part only (and judging on everything) keeps the alignment off the data it is "
        "judged on.",
    )
    starts = sorted({s for s in (*COMPARE_FROM, c0) if s <= c1 and run.npidxs[1] - s >= 2})
    compare = Factor(
        "compare_from",
        "first compared sample",
        tuple(Level(f"{s}{' (paper)' if s == c0 else ''}", {"compare_from": s}) for s in starts),
        "From every sample (1) to 250, just before the first rest: the authors start at 50 "
        "because method 5 jumps in its first samples; the static start lasts until ≈ 130.",
    )
    reflection = Factor(
        "reflection",
        "reflection choice",
        tuple(
            Level(f"{m}{' (paper)' if m == paper.reflection else ''}", {"reflection": m})
            for m in ("best", "proper", "improper")
        ),
        "Eq. 26 asks for a rotation (proper); the authors' code also tried the improper "
        "matrix and kept the one with the smaller residual (best).",
    )
    lag = Factor(
        "lag",
        "time lag",
        tuple(Level(f"{k:+d}{' (paper)' if k == 0 else ''}", {"lag": k}) for k in LAGS),
        "The paper synchronised IMU and Vicon by hand and bounds the error by 3 samples "
        "(30 ms); ±5 samples covers that bound with a margin.",
    )
    model_windows = [
        (f"Vicon's {run.reference_npose[0]}-{run.reference_npose[1]}", run.reference_npose),
        (f"static start {c0}-{STATIC_UNTIL}", (c0, STATIC_UNTIL)),
    ] + [
        (
            f"rest {r}"
            + (" (paper)" if _rest_window(r) == run.model_npose else f" ({r - 1}-{r + 1})"),
            _rest_window(r),
        )
        for r in rests
    ]
    npose_levels = []
    for label, win in model_windows:
        npose_levels.append(
            Level(
                f"model {label}, Vicon {run.reference_npose[0]}-{run.reference_npose[1]}",
                {"model_npose": win, "reference_npose": run.reference_npose},
            )
        )
        if win != run.reference_npose:
            npose_levels.append(
                Level(f"model {label}, Vicon same", {"model_npose": win, "reference_npose": None})
            )
    npose = Factor(
        "npose",
        "N-pose windows",
        tuple(npose_levels),
        "The authors take the estimate's origin at the first rest (their rule: a rest between "
        "cycles) and Vicon's at the start; any other rest of their npidxs, the static start "
        "once method 5 has settled, or Vicon's own window are as defensible, and taking both "
        "origins at the same instant is the consistent choice.",
    )
    return (fit, compare, reflection, lag, npose)


def paper_level(factor: Factor, paper: Setting) -> Level:
    """The level of ``factor`` that ``paper`` (normally :meth:`Setting.paper`) has."""
    hits = [
        lv for lv in factor.levels if all(getattr(paper, k) == v for k, v in lv.changes.items())
    ]
    if len(hits) != 1:
        raise ConfigurationError(f"factor {factor.name}: the paper's setting is not one level")
    return hits[0]


def one_at_a_time(run: RunProtocol, factors: Sequence[Factor]) -> pd.DataFrame:
    """Settings varying one factor at a time around the paper's (one row per setting).

    Columns: ``factor``, ``level``, ``is_paper`` and ``setting`` (a :class:`Setting`).
    Every factor's rows include the paper's level.
    """
    paper = Setting.paper(run)
    rows = []
    for f in factors:
        paper_level(f, paper)
        for lv in f.levels:
            s = dataclasses.replace(paper, **lv.changes)
            rows.append({"factor": f.name, "level": lv.label, "is_paper": s == paper, "setting": s})
    return pd.DataFrame(rows)


def joint_settings(
    run: RunProtocol, factors: Sequence[Factor], subset: Mapping[str, Iterable[str]] | None = None
) -> pd.DataFrame:
    """The Cartesian product of the factors' levels (optionally a subset of labels per factor).

    Columns as :func:`one_at_a_time` with ``factor = "joint"`` and ``level`` joining the
    labels; settings that coincide (the same options reached by two labels) are kept once.
    """
    paper = Setting.paper(run)
    chosen = []
    for f in factors:
        keep = None if subset is None or f.name not in subset else set(subset[f.name])
        lv = [x for x in f.levels if keep is None or x.label in keep]
        if keep is not None and len(lv) != len(keep):
            unknown = keep - {x.label for x in f.levels}
            raise ConfigurationError(f"factor {f.name}: unknown level(s) {sorted(unknown)}")
        chosen.append(lv)
    rows, seen = [], set()
    for combo in itertools.product(*chosen):
        changes: dict[str, Any] = {}
        for lv in combo:
            changes.update(lv.changes)
        s = dataclasses.replace(paper, **changes)
        if s in seen:
            continue
        seen.add(s)
        rows.append(
            {
                "factor": "joint",
                "level": " | ".join(lv.label for lv in combo),
                "is_paper": s == paper,
                "setting": s,
            }
        )
    return pd.DataFrame(rows)


def compute(
    results: StoredResults,
    settings: Sequence[Setting],
    *,
    methods: Sequence[str] = ("4", "5"),
    chunk: int = 2048,
    progress: bool = False,
) -> pd.DataFrame:
    """E and C (whole trial and cycles 1-9) of the stored methods under each setting.

    Every alignment is :func:`imututorial.evaluation.alignment.align`'s (one per method, lag,
    windows
    and mode); the indices are those of :func:`imututorial.evaluation.metrics.evaluate` (E, C over
    the
    compared samples, and over the cycles of :func:`imututorial.evaluation.metrics.cycle_windows`),
    computed for many alignments at once (see ``_fragility_indices``).

    Parameters
    ----------
    results
        The authors' stored results (:func:`imututorial.io.results.read_stored_results`).
    settings
        The analysis settings (checked by :meth:`Setting.check`).
    methods
        Stored method labels.
    chunk
        Alignments evaluated per matrix product (memory ≈ chunk · n · 8 bytes).
    progress
        Show tqdm bars over the alignments and batches.

    Returns
    -------
    pandas.DataFrame
        One row per (setting, method), settings in the order given: ``setting`` (position in
        ``settings``), ``method``, ``E``, ``C`` (whole trial, mm / -), ``rms`` (RMS error over
        the compared samples, mm), ``proper`` (the matrix chosen is a rotation), ``E_c1`` …
        and ``C_c1`` … (cycles 1 … P-1 of Table 2).
    """
    from tqdm.auto import tqdm

    settings = list(settings)
    run = _checked(results, settings, methods)
    x = results.reference_wrist_mm
    n_cycles = len(run.npidxs) - 2
    lagged, alignments = _alignments(results, methods, settings, progress)
    windows = _compared_windows(run, settings)
    cols = ["E", "C", "rms"] + [f"E_c{c + 1}" for c in range(n_cycles)]
    cols += [f"C_c{c + 1}" for c in range(n_cycles)]
    out = np.empty((len(settings), len(methods), len(cols)))
    proper = np.empty((len(settings), len(methods)), dtype=bool)
    batches = _batches(settings, len(methods), chunk)
    for mi, lag, c0, idx in tqdm(batches, desc="batches", disable=not progress, leave=False):
        m = methods[mi]
        y = lagged[m, lag]
        als = [alignments[_alignment_key(m, settings[i], run)] for i in idx]
        proper[idx, mi] = [a.proper for a in als]
        out[idx, mi, :] = _batch_indices(x, y, als, windows[c0])
    frames = []
    for mi, m in enumerate(methods):
        f = pd.DataFrame(out[:, mi, :], columns=cols)
        f.insert(0, "method", m)
        f.insert(0, "setting", np.arange(len(settings)))
        f.insert(5, "proper", proper[:, mi])
        frames.append(f)
    return (
        pd.concat(frames, ignore_index=True)
        .sort_values(["setting", "method"], kind="stable")
        .reset_index(drop=True)
    )


def _checked(results: StoredResults, settings: list[Setting], methods: Sequence[str]):
    """The run of ``results``, after checking that it has cycles, that it stores ``methods``
    and that every setting fits it (:meth:`Setting.check`)."""
    run = results.run
    if run.npidxs is None:
        raise ConfigurationError(f"run {run.name}: no rest moments (npidxs), no cycles")
    unknown = [m for m in methods if m not in results.methods]
    if unknown:
        raise ConfigurationError(
            f"methods {unknown} are not in {results.path} (stored: {', '.join(results.methods)})"
        )
    n = results.n_samples
    for s in settings:
        s.check(run, n)
    return run


def _alignment_key(m: str, s: Setting, run: RunProtocol) -> tuple:
    """What the alignment of method ``m`` under setting ``s`` depends on."""
    return (m, s.lag, s.fit(run), s.model_npose, s.reference_window, s.reflection)


def _alignments(results: StoredResults, methods, settings, progress: bool):
    """``(lagged, alignments)``: each method's estimate re-timed by each lag of ``settings``
    (``(method, lag)`` → array), and one alignment per distinct :func:`_alignment_key`."""
    from tqdm.auto import tqdm

    run = results.run
    x = results.reference_wrist_mm
    keys = sorted({_alignment_key(m, s, run) for m in methods for s in settings}, key=repr)
    lagged = {
        (m, lag): _lagged(results.methods[m].wrist_mm, lag)
        for m, lag in {(k[0], k[1]) for k in keys}
    }
    alignments = {}
    for k in tqdm(keys, desc="alignments", disable=not progress, leave=False):
        m, lag, fit, mnp, rnp, mode = k
        alignments[k] = align(
            lagged[m, lag],
            x,
            estimate_npose=_window(mnp),
            reference_npose=_window(rnp),
            fit=_window(fit),
            mode=mode,
        )
    return lagged, alignments


def _compared_windows(run: RunProtocol, settings) -> dict[int, list[slice]]:
    """Per first compared sample of ``settings``: the compared samples, then cycles 1..P-1."""
    windows = {}
    for c0 in sorted({s.compare_from for s in settings}):
        cyc = cycle_windows(run.npidxs, c0)[1:]
        windows[c0] = [slice(c0 - 1, run.compidxs[1])] + [
            slice(c0 - 1 + int(w[0]), c0 + int(w[-1])) for w in cyc
        ]
    return windows


def _batches(settings, n_methods: int, chunk: int) -> list[tuple]:
    """``(method index, lag, first compared sample, setting indices)``: the settings of one
    lag and first compared sample, ``chunk`` at a time, per method."""
    groups: dict[tuple[int, int], list[int]] = {}
    for i, s in enumerate(settings):
        groups.setdefault((s.lag, s.compare_from), []).append(i)
    return [
        (mi, lag, c0, idx[j : j + chunk])
        for mi in range(n_methods)
        for (lag, c0), idx in sorted(groups.items())
        for j in range(0, len(idx), chunk)
    ]


# ------------------------------------------------------------------------------------------
# the paper's rankings


@dataclass(frozen=True)
class Ranking:
    """A ranking the paper's tables state for methods 4 and 5, and how to test it.

    Attributes
    ----------
    key
        Short name (``"T1 E"``, ``"T2 c3 C"``, …).
    statement
        The ranking in words, as the published values have it.
    test
        Function of the wide per-setting table (:meth:`FragilityStudy.wide`) giving a boolean
        Series: the ranking holds under that setting.
    group
        ``"Table 1"``, ``"Table 2 cycle"``, ``"Table 2 order"`` or ``"Sec. 4.3.3"``.
    """

    key: str
    statement: str
    test: Callable[[pd.DataFrame], pd.Series] = field(repr=False, compare=False)
    group: str = "Table 1"


def _better(index: str, a: float, b: float) -> int:
    """+1 if a is better than b on ``index`` (E lower, C higher), −1 if worse, 0 on a tie."""
    d = (b - a) if index == "E" else (a - b)
    return int(np.sign(d))


def published_rankings(methods: tuple[str, str] = ("4", "5")) -> tuple[Ranking, ...]:
    """The paper's rankings between ``methods`` (EFE), derived from the published tables.

    * Table 1: which method has the lower E and the higher C over the trial;
    * Table 2, per cycle: which method has the lower E and the higher C (printed ties are
      skipped), and which method wins the majority of the cycles on E and on C;
    * Table 2 order: each method's worst and best cycle on E;
    * Sec. 4.3.3: whether each method's mean C over the fast cycles (8-9) exceeds its mean C
      over the slow ones (1-7), as the printed values have it.
    """
    a, b = methods
    t1 = published_table1()
    t1 = t1[t1.trial == "EFE"].set_index("method")
    t2 = published_table2().set_index(["method", "cycle"])
    out: list[Ranking] = []

    def pair(index: str, suffix: str, win: str, lose: str) -> Callable[[pd.DataFrame], pd.Series]:
        if index == "E":
            return lambda w: w[f"E_{win}{suffix}"] < w[f"E_{lose}{suffix}"]
        return lambda w: w[f"C_{win}{suffix}"] > w[f"C_{lose}{suffix}"]

    for index, tcol in (("E", "E_mm"), ("C", "C")):
        sign = _better(index, t1.loc[a, tcol], t1.loc[b, tcol])
        if sign:
            win, lose = (a, b) if sign > 0 else (b, a)
            word = "lower" if index == "E" else "higher"
            out.append(
                Ranking(
                    f"T1 {index}",
                    f"Table 1 EFE: method {win} has the {word} {index} "
                    f"({t1.loc[win, tcol]} vs {t1.loc[lose, tcol]})",
                    pair(index, "", win, lose),
                )
            )
    cycles = sorted(int(c) for c in t2.loc[a].index)
    for index, tcol in (("E", "E_mm"), ("C", "C")):
        wins = {}
        for c in cycles:
            va, vb = t2.loc[(a, c), tcol], t2.loc[(b, c), tcol]
            sign = _better(index, va, vb)
            if not sign:
                continue
            win, lose = (a, b) if sign > 0 else (b, a)
            wins[c] = win
            out.append(
                Ranking(
                    f"T2 c{c} {index}",
                    f"Table 2 cycle {c}: method {win} better on {index} "
                    f"({t2.loc[(win, c), tcol]} vs {t2.loc[(lose, c), tcol]})",
                    pair(index, f"_c{c}", win, lose),
                    "Table 2 cycle",
                )
            )
        n_a = sum(1 for w in wins.values() if w == a)
        n_b = sum(1 for w in wins.values() if w == b)
        if n_a != n_b:
            major = a if n_a > n_b else b
            other = b if major == a else a
            out.append(
                Ranking(
                    f"T2 most {index}",
                    f"Table 2: method {major} better on {index} in most cycles "
                    f"({max(n_a, n_b)} of {len(cycles)})",
                    _majority(index, major, other, cycles),
                    "Table 2 order",
                )
            )
    for m in methods:
        e = t2.loc[m, "E_mm"]
        for which, c in (("worst", int(e.idxmax())), ("best", int(e.idxmin()))):
            if (e == e.loc[c]).sum() > 1:
                continue
            out.append(
                Ranking(
                    f"T2 {which} M{m}",
                    f"Table 2: method {m}'s {which} cycle on E is cycle {c} ({e.loc[c]} mm)",
                    _extreme(m, which, c, cycles),
                    "Table 2 order",
                )
            )
    for m in methods:
        cc = t2.loc[m, "C"]
        slow, fast = cc.loc[list(SLOW_CYCLES)].mean(), cc.loc[list(FAST_CYCLES)].mean()
        improves = bool(fast > slow)
        out.append(
            Ranking(
                f"fast C M{m}",
                f"Sec. 4.3.3: method {m}'s C {'improves' if improves else 'does not improve'} "
                f"from the slow to the fast cycles ({slow:.3f} → {fast:.3f})",
                _fast(m, improves),
                "Sec. 4.3.3",
            )
        )
    return tuple(out)


def _majority(index, major, other, cycles):
    def test(w: pd.DataFrame) -> pd.Series:
        a = np.stack([w[f"{index}_{major}_c{c}"] for c in cycles], axis=1)
        b = np.stack([w[f"{index}_{other}_c{c}"] for c in cycles], axis=1)
        wins = (a < b) if index == "E" else (a > b)
        losses = (a > b) if index == "E" else (a < b)
        return pd.Series(wins.sum(axis=1) > losses.sum(axis=1), index=w.index)

    return test


def _extreme(m, which, c, cycles):
    def test(w: pd.DataFrame) -> pd.Series:
        e = np.stack([w[f"E_{m}_c{k}"] for k in cycles], axis=1)
        pick = e.argmax(axis=1) if which == "worst" else e.argmin(axis=1)
        return pd.Series(np.asarray(cycles)[pick] == c, index=w.index)

    return test


def _fast(m, improves):
    def test(w: pd.DataFrame) -> pd.Series:
        slow = np.mean([w[f"C_{m}_c{k}"] for k in SLOW_CYCLES], axis=0)
        fast = np.mean([w[f"C_{m}_c{k}"] for k in FAST_CYCLES], axis=0)
        return pd.Series((fast > slow) == improves, index=w.index)

    return test


# ------------------------------------------------------------------------------------------
# the study


@dataclass(frozen=True, eq=False)
class FragilityStudy:
    """E and C of the stored methods under many analysis settings, and the paper's rankings.

    Attributes
    ----------
    settings
        One row per setting: ``factor`` (a factor name for one-at-a-time rows, ``"joint"`` for
        grid rows), ``level``, ``is_paper``, ``setting`` and its fields (``lag``,
        ``reflection``, ``fit_window``, ``compare_from``, ``model_npose``,
        ``reference_npose``).
    values
        :func:`compute`'s table (one row per setting and method).
    rankings
        :func:`published_rankings`.
    methods
        The two compared methods.
    """

    settings: pd.DataFrame
    values: pd.DataFrame
    rankings: tuple[Ranking, ...]
    methods: tuple[str, str]
    factors: tuple[Factor, ...] = ()
    _cache: dict = field(default_factory=dict, repr=False)

    def wide(self) -> pd.DataFrame:
        """One row per setting; columns ``E_4``, ``C_5``, ``E_4_c3``, … (index = setting)."""
        if "wide" not in self._cache:
            cols = [c for c in self.values.columns if c == "E" or c == "C" or c[:2] in ("E_", "C_")]
            parts = []
            for m in self.methods:
                v = self.values[self.values.method == m].set_index("setting")[cols]
                parts.append(
                    v.rename(columns=lambda c, m=m: f"{c[0]}_{m}{c[1:]}" if c in cols else c)
                )
            self._cache["wide"] = pd.concat(parts, axis=1).loc[self.settings.index]
        return self._cache["wide"]

    def holds(self) -> pd.DataFrame:
        """One row per setting, one boolean column per ranking (its ``key``)."""
        if "holds" not in self._cache:
            w = self.wide()
            self._cache["holds"] = pd.DataFrame({r.key: r.test(w) for r in self.rankings})
        return self._cache["holds"]

    @property
    def paper(self) -> pd.Series:
        """The values (wide row) at the paper's setting."""
        hit = self.settings.index[self.settings.is_paper]
        if len(hit) == 0:
            raise ConfigurationError("the paper's setting is not in this study")
        return self.wide().loc[hit[0]]

    def spread(self, by: str = "factor", index: Sequence[str] = ("E", "C")) -> pd.DataFrame:
        """Min, median, max (and the paper's value) of each index per method and group.

        Rows: (group, method); columns ``{index}_min``, ``{index}_median``, ``{index}_max``,
        ``{index}_paper`` and ``n`` (settings in the group).
        """
        v = self.values.merge(self.settings[[by]], left_on="setting", right_index=True, how="left")
        g = v.groupby([by, "method"], sort=False)
        out = pd.DataFrame({"n": g.size()})
        paper = self.paper
        for ix in index:
            out[f"{ix}_min"] = g[ix].min()
            out[f"{ix}_median"] = g[ix].median()
            out[f"{ix}_max"] = g[ix].max()
            out[f"{ix}_paper"] = [paper[f"{ix[0]}_{m}{ix[1:]}"] for _, m in out.index]
        return out

    def cycle_spread(self) -> pd.DataFrame:
        """Min, median, max (and the paper's value) of E and C per method and cycle over all
        settings of the study: one row per (method, cycle)."""
        rows = []
        paper = self.paper
        for m in self.methods:
            v = self.values[self.values.method == m]
            for c in sorted(int(col[3:]) for col in v.columns if col.startswith("E_c")):
                row: dict[str, Any] = {"method": m, "cycle": c}
                for ix in ("E", "C"):
                    col = v[f"{ix}_c{c}"]
                    row[f"{ix}_min"] = col.min()
                    row[f"{ix}_median"] = col.median()
                    row[f"{ix}_max"] = col.max()
                    row[f"{ix}_paper"] = paper[f"{ix}_{m}_c{c}"]
                rows.append(row)
        return pd.DataFrame(rows)

    def survival(self, by: str = "factor") -> pd.DataFrame:
        """Fraction of the settings of each group under which each ranking holds.

        Rows: rankings (``key``); columns ``statement``, ``at paper`` (holds at the paper's
        setting, recomputed) and one column per group (values in [0, 1]).
        """
        h = self.holds()
        frac = h.groupby(self.settings[by], sort=False).mean().T
        at_paper = h.loc[self.settings.index[self.settings.is_paper][0]]
        out = pd.DataFrame(
            {
                "statement": [r.statement for r in self.rankings],
                "at paper": at_paper.values,
            },
            index=[r.key for r in self.rankings],
        )
        return pd.concat([out, frac], axis=1)

    def flips(self, by: str = "factor") -> pd.DataFrame:
        """Rankings that hold at the paper's setting but fail under some setting of a group:
        one row per (ranking, group) with the fraction of settings keeping it."""
        s = self.survival(by)
        groups = [c for c in s.columns if c not in ("statement", "at paper")]
        rows = [
            {"ranking": k, "statement": s.loc[k, "statement"], by: g, "holds": s.loc[k, g]}
            for k in s.index
            for g in groups
            if s.loc[k, "at paper"] and s.loc[k, g] < 1.0
        ]
        return pd.DataFrame(rows, columns=["ranking", "statement", by, "holds"])


def _study(
    results: StoredResults,
    table: pd.DataFrame,
    methods: tuple[str, str],
    factors: tuple[Factor, ...],
    progress: bool,
) -> FragilityStudy:
    if table.empty:
        raise ConfigurationError("no settings to compute")
    table = table.reset_index(drop=True)
    fields = [f.name for f in dataclasses.fields(Setting)]
    for name in fields:
        table[name] = [getattr(s, name) for s in table["setting"]]
    values = compute(results, list(table["setting"]), methods=methods, progress=progress)
    return FragilityStudy(table, values, published_rankings(methods), methods, factors)


def _check_run(results: StoredResults) -> None:
    if results.run.name != TRIALS["EFE"]:
        raise ConfigurationError(
            f"{results.path}: the fragility study compares with the paper's EFE tables, "
            f"but the results are for run {results.run.name}"
        )


def sweep(
    results: StoredResults,
    factors: Sequence[Factor] | None = None,
    *,
    methods: tuple[str, str] = ("4", "5"),
    progress: bool = False,
) -> FragilityStudy:
    """One factor at a time around the paper's setting (:func:`one_at_a_time`)."""
    _check_run(results)
    factors = tuple(factors or default_factors(results.run, results.n_samples))
    return _study(results, one_at_a_time(results.run, factors), methods, factors, progress)


def grid(
    results: StoredResults,
    factors: Sequence[Factor] | None = None,
    *,
    subset: Mapping[str, Iterable[str]] | None = None,
    methods: tuple[str, str] = ("4", "5"),
    progress: bool = False,
) -> FragilityStudy:
    """All factors jointly: every combination of their levels (or of ``subset``'s labels).

    The paper's setting is always included (added if ``subset`` leaves it out).
    """
    _check_run(results)
    factors = tuple(factors or default_factors(results.run, results.n_samples))
    table = joint_settings(results.run, factors, subset)
    if not table.is_paper.any():
        paper = Setting.paper(results.run)
        row = {"factor": "joint", "level": "paper", "is_paper": True, "setting": paper}
        table = pd.concat([pd.DataFrame([row]), table], ignore_index=True)
    return _study(results, table, methods, factors, progress)
