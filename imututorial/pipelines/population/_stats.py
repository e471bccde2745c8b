"""The statistics of a study: summaries across subjects, t intervals, paired t tests, Holm's
correction, prediction intervals, and their wording."""

from __future__ import annotations

import numpy as np
import pandas as pd

from imututorial.errors import ConfigurationError

#: Family-wise error rate of the chapters' pairwise verdicts (Holm over each family).
ALPHA = 0.05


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
