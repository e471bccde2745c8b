"""Matplotlib figures of the paper's Section 4 (Figures 7 and 8), and
:func:`~imututorial.viz.plots.figure_png`, the PNG bytes of any figure (for the atomic writers
of :mod:`imututorial.io.files`)."""

from __future__ import annotations

import io
from collections.abc import Mapping

import matplotlib.pyplot as plt
import numpy as np

from imututorial.conventions import DT
from imututorial.evaluation.experiment import WristEvaluation

__all__ = [
    "METHOD_COLORS",
    "figure_png",
    "plot_alignment",
    "plot_cycle_boxplots",
    "plot_error_over_time",
    "plot_wrist_axes",
]

METHOD_COLORS = {
    "1": "tab:blue",
    "2": "tab:orange",
    "3-pure": "tab:green",
    "3-perfect": "tab:olive",
    "4": "tab:red",
    "5": "tab:purple",
}


def plot_error_over_time(evaluations: Mapping[str, WristEvaluation], ax=None):
    """Figure 7: wrist error e_k over time, one line per method (time = k·0.01 s)."""
    if ax is None:
        _, ax = plt.subplots(figsize=(8, 4.6), layout="constrained")
    for label, ev in evaluations.items():
        t = np.arange(ev.evaluation.errors.size) * DT
        ax.plot(
            t, ev.evaluation.errors, color=METHOD_COLORS.get(label), lw=1, label=f"Method {label}"
        )
    ax.set_xlabel("time from the first evaluated sample (s)")
    ax.set_ylabel("wrist error e (mm)")
    ax.set_ylim(bottom=0)
    ax.set_xlim(0, t[-1] if evaluations else None)
    _legend_above(ax, len(evaluations))
    ax.grid(alpha=0.3)
    return ax


def _legend_above(ax, n: int) -> None:
    """The legend in one row (two for many entries) above the axes, never over the data."""
    ax.legend(
        loc="lower left",
        bbox_to_anchor=(0.0, 1.01),
        ncol=max(1, n if n <= 4 else (n + 1) // 2),
        frameon=False,
        borderaxespad=0.0,
        columnspacing=1.5,
    )


def plot_cycle_boxplots(evaluations: Mapping[str, WristEvaluation], ax=None):
    """Figure 8: distribution of e_k per cycle (periods 1-9), methods side by side.

    Boxes show the median and quartiles; whiskers reach 1.5 IQR, as in the paper.
    """
    if ax is None:
        _, ax = plt.subplots(figsize=(8, 4.6), layout="constrained")
    labels = list(evaluations)
    width = 0.8 / max(len(labels), 1)
    for j, label in enumerate(labels):
        ev = evaluations[label].evaluation
        per = ev.periods[ev.periods["period"] >= 1]
        data = [ev.errors[int(r.start) : int(r.stop) + 1] for r in per.itertuples()]
        pos = per["period"].to_numpy() + (j - (len(labels) - 1) / 2) * width
        bp = ax.boxplot(
            data,
            positions=pos,
            widths=width * 0.9,
            whis=1.5,
            patch_artist=True,
            showfliers=True,
            flierprops={"markersize": 2},
            manage_ticks=False,  # one tick per cycle below, not one per box
        )
        for box in bp["boxes"]:
            box.set_facecolor(METHOD_COLORS.get(label, "grey"))
            box.set_alpha(0.6)
        ax.plot([], [], "s", color=METHOD_COLORS.get(label), label=f"Method {label}")
    cycles = range(1, 10)
    ax.set_xticks(list(cycles), [str(c) for c in cycles])
    ax.set_xlim(0.5, 9.5)
    ax.set_xlabel("cycle (1-7 slow, 8-9 fast)")
    ax.set_ylabel("wrist error e (mm)")
    _legend_above(ax, len(labels))
    ax.grid(alpha=0.3, axis="y")
    return ax


def plot_alignment(evaluation: WristEvaluation, estimate_mm: np.ndarray, axes=None):
    """Figure 6: the estimated wrist before and after the alignment of Sec. 4.1.1.

    Three panels (x-y, x-z, y-z projections of the Vicon frame, mm): the Vicon wrist relative
    to its N-pose, the estimate only translated to its N-pose (Eq. 24), and the estimate after
    the best rotation (Eq. 27).
    """
    if axes is None:
        _, axes = plt.subplots(1, 3, figsize=(11, 3.8), layout="constrained")
    al = evaluation.alignment
    translated = estimate_mm - al.estimate_origin
    for ax, (i, j) in zip(axes, ((0, 1), (0, 2), (1, 2)), strict=True):
        ax.plot(
            evaluation.reference_mm[:, i], evaluation.reference_mm[:, j], "k", lw=1, label="Vicon"
        )
        ax.plot(
            translated[:, i], translated[:, j], color="0.6", lw=0.8, label="estimate, translated"
        )
        ax.plot(
            evaluation.aligned_mm[:, i],
            evaluation.aligned_mm[:, j],
            color=METHOD_COLORS.get(evaluation.method),
            lw=1,
            label=f"method {evaluation.method}, aligned",
        )
        ax.set_xlabel(f"{'xyz'[i]} (mm)")
        ax.set_ylabel(f"{'xyz'[j]} (mm)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="best")
    return axes


def plot_wrist_axes(evaluation: WristEvaluation, axes=None):
    """Reference and aligned wrist coordinates over the run, one panel per axis."""
    if axes is None:
        _, axes = plt.subplots(3, 1, figsize=(8, 5), sharex=True, layout="constrained")
    t = np.arange(evaluation.reference_mm.shape[0]) * DT
    for i, (ax, name) in enumerate(zip(axes, "xyz", strict=True)):
        ax.plot(t, evaluation.reference_mm[:, i], color="k", lw=1, label="Vicon")
        ax.plot(
            t,
            evaluation.aligned_mm[:, i],
            color=METHOD_COLORS.get(evaluation.method),
            lw=1,
            label=f"Method {evaluation.method}",
        )
        ax.set_ylabel(f"{name} (mm)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left", ncol=2)
    axes[-1].set_xlabel("time (s)")
    return axes


def figure_png(fig, dpi: int = 110) -> bytes:
    """The PNG bytes of a matplotlib figure, which is then closed (write them with
    :func:`imututorial.io.files.atomic_write_bytes`, so that no half-written image is left
    behind)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return buf.getvalue()
