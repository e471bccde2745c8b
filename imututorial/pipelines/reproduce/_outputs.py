"""Writing the outputs of a reproduction: Tables 1 and 2, the windows, Figures 6, 7 and 8."""

from __future__ import annotations

from pathlib import Path

from imututorial.io.outputs import OutputFolder
from imututorial.io.paper import TRIALS
from imututorial.pipelines.protocol import windows_table

from ._result import Reproduction
from ._wrist import vicon_wrist


def write_outputs(
    result: Reproduction,
    out_dir: str | Path,
    *,
    force: bool = True,
    force_hint: str = "force=True",
) -> list[Path]:
    """Tables 1 and 2 (CSV + Markdown, beside the paper), the windows and Figures 6, 7 and 8
    (PNG), written all at once through :class:`imututorial.io.outputs.OutputFolder` (earlier
    outputs replaced where ``force``; a file imututorial did not write in ``out_dir`` stops it
    before anything is written)."""
    import matplotlib

    matplotlib.use("Agg")

    # lazy: the methods import numba; matplotlib
    from imututorial.methods import METHODS
    from imututorial.viz.plots import (
        figure_png,
        plot_alignment,
        plot_cycle_boxplots,
        plot_error_over_time,
    )

    files = result.tables.files()
    # the windows every number above rests on, beside Table 1
    windows = windows_table(result.protocols, result.dataset.analysis.sample_rate)
    files["windows.csv"] = windows.to_csv(index=False).encode("utf-8")
    efe = {e.method: e for e in result.evaluations if e.run == TRIALS["EFE"]}
    if efe:
        # Figure 6: the alignment, for the last method (method 5 in the authors' main.m)
        label, ev = list(efe.items())[-1]
        name = next(
            n for (n, r) in result.trajectories if r == ev.run and METHODS[n].label == label
        )
        axes = plot_alignment(ev, vicon_wrist(result.trajectories[(name, ev.run)], ev.wrist))
        png = figure_png(axes[0].figure, dpi=120)
        files["figure6_alignment.png"] = png

        for name, fn in (
            ("figure7_error_over_time", plot_error_over_time),
            ("figure8_cycles", plot_cycle_boxplots),
        ):
            if name == "figure8_cycles" and any(e.evaluation.periods.empty for e in efe.values()):
                continue
            png = figure_png(fn(efe).figure, dpi=120)
            files[f"{name}.png"] = png
    with OutputFolder(out_dir, force=force, force_hint=force_hint) as folder:
        for name, data in files.items():
            folder.write_bytes(name, data)
    return folder.written
