"""The chapters' comparison as read: :class:`~imututorial.pipelines.population.MethodComparison`
(tables, paired differences, the oracle's gain, pairwise verdicts) and
:class:`~imututorial.pipelines.population.Standing`."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from imututorial.errors import ConfigurationError

from ._evaluate import REFERENCES
from ._stats import ALPHA, _describe_difference, _pm, _t_interval, _t_test_p, holm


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
