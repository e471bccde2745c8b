"""A study's files: its tables, its summary in Markdown and its figure."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from imututorial.errors import ConfigurationError
from imututorial.io.files import markdown_table
from imututorial.io.outputs import OutputFolder

from ._evaluate import REFERENCES, PopulationResult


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

    from imututorial.viz.palette import LIGHT, NEUTRAL, color_for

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
        ax.bar(x, tab.E_mm_mean, yerr=tab.E_mm_sd, color=LIGHT, edgecolor=NEUTRAL, capsize=3)
        for k, method in enumerate(tab.method):
            e = df[(df.run == run) & (df.method == method)].E_mm.to_numpy()
            jitter = np.linspace(-0.15, 0.15, e.size)
            ax.plot(x[k] + jitter, e, ".", ms=4, color=color_for(method))
        ax.set_xticks(x, tab.method, rotation=30, ha="right", rotation_mode="anchor")
        ax.set_xlabel("method")
        ax.set_title(run if preset is None else f"{run} ({preset} preset)")
        ax.set_ylabel(f"E (mm) vs the {'Vicon' if reference == 'vicon' else 'true'} wrist")
    fig.tight_layout()
    return fig


def write_population(
    result: PopulationResult,
    out_dir: str | Path,
    *,
    force: bool = True,
    force_hint: str = "force=True",
) -> list[Path]:
    """``population_per_subject.csv``, ``population_summary.csv``/``.md``, the failures (if
    any) and ``population_E.png``, written all at once through
    :class:`imututorial.io.outputs.OutputFolder` (earlier outputs replaced where ``force``;
    a file imututorial did not write in ``out_dir`` stops it before anything is written)."""

    import matplotlib

    matplotlib.use("Agg")

    # lazy: matplotlib
    from imututorial.viz.plots import figure_png

    fig = plot_population(result)
    png = figure_png(fig, dpi=120)
    with OutputFolder(out_dir, force=force, force_hint=force_hint) as folder:
        folder.write_text("population_per_subject.csv", result.per_subject.to_csv(index=False))
        folder.write_text("population_summary.csv", result.summary.to_csv(index=False))
        folder.write_text("population_summary.md", _markdown(result))
        if len(result.failures):
            folder.write_text("population_failures.csv", result.failures.to_csv(index=False))
        folder.write_bytes("population_E.png", png)
    return folder.written
