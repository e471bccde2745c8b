"""Matplotlib figures of the paper's Section 4 (Figures 7 and 8), joint angles against the
truth, and :func:`~imututorial.viz.plots.figure_png`, the PNG bytes of any figure (for the
atomic writers of :mod:`imututorial.io.files`).

Every colour comes from the book's palette (:mod:`imututorial.viz.palette`). Importing this
module applies :func:`use_book_style` once: the palette as matplotlib's colour cycle and
images at twice the screen's pixel density (in a notebook, PNGs at 2x shown at their 1x size;
saved files at :data:`SAVE_DPI`)."""

from __future__ import annotations

import io
from collections.abc import Mapping

import matplotlib.pyplot as plt
import numpy as np

from imututorial.conventions import DT
from imututorial.evaluation.experiment import WristEvaluation
from imututorial.viz.palette import CATEGORICAL, NEUTRAL, SERIES, color_for

__all__ = [
    "METHOD_COLORS",
    "SAVE_DPI",
    "figure_png",
    "plot_alignment",
    "plot_cycle_boxplots",
    "plot_error_over_time",
    "plot_joint_angles",
    "plot_wrist_axes",
    "use_book_style",
]

#: The colour of each method label the plots use (:data:`imututorial.viz.palette.SERIES`).
METHOD_COLORS = {
    "1": SERIES["1"],
    "2": SERIES["2"],
    "3-pure": SERIES["3"],
    "3-perfect": SERIES["3-perfect"],
    "4": SERIES["4"],
    "5": SERIES["5"],
    "6": SERIES["6"],
}
#: Screen pixels per inch of the figures (matplotlib's default).
SCREEN_DPI = 100
#: Pixels per inch of saved images (twice the screen's, for high-density screens).
SAVE_DPI = 2 * SCREEN_DPI


def use_book_style() -> None:
    """The book's figure style: the palette's colour cycle, :data:`SAVE_DPI` for saved images
    and, inside IPython, PNGs drawn at twice the pixels and shown at their size ("retina")."""
    from cycler import cycler

    plt.rcParams["axes.prop_cycle"] = cycler(color=list(CATEGORICAL))
    plt.rcParams["figure.dpi"] = SCREEN_DPI
    plt.rcParams["savefig.dpi"] = SAVE_DPI
    try:
        from IPython import get_ipython
    except ImportError:  # pragma: no cover - IPython comes with the book's environment
        return
    shell = get_ipython()
    if shell is not None and hasattr(shell, "display_formatter"):
        from IPython.core.pylabtools import select_figure_formats

        select_figure_formats(shell, {"retina"})


use_book_style()


def plot_error_over_time(evaluations: Mapping[str, WristEvaluation], ax=None):
    """Figure 7: wrist error e_k over time, one line per method (time = k·0.01 s)."""
    if ax is None:
        _, ax = plt.subplots(figsize=(8, 4.6), layout="constrained")
    for label, ev in evaluations.items():
        t = np.arange(ev.evaluation.errors.size) * DT
        ax.plot(t, ev.evaluation.errors, color=color_for(label), lw=1, label=f"Method {label}")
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
            box.set_facecolor(color_for(label))
            box.set_alpha(0.6)
        ax.plot([], [], "s", color=color_for(label), label=f"Method {label}")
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
            evaluation.reference_mm[:, i],
            evaluation.reference_mm[:, j],
            color=SERIES["truth"],
            lw=1,
            label="Vicon",
        )
        ax.plot(
            translated[:, i], translated[:, j], color=NEUTRAL, lw=0.8, label="estimate, translated"
        )
        ax.plot(
            evaluation.aligned_mm[:, i],
            evaluation.aligned_mm[:, j],
            color=color_for(evaluation.method),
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
        ax.plot(t, evaluation.reference_mm[:, i], color=SERIES["truth"], lw=1, label="Vicon")
        ax.plot(
            t,
            evaluation.aligned_mm[:, i],
            color=color_for(evaluation.method),
            lw=1,
            label=f"Method {evaluation.method}",
        )
        ax.set_ylabel(f"{name} (mm)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left", ncol=2)
    axes[-1].set_xlabel("time (s)")
    return axes


def plot_joint_angles(
    estimates: Mapping[str, np.ndarray],
    truth: np.ndarray,
    joints: list[str] | tuple[str, ...],
    t: np.ndarray | None = None,
    axes=None,
):
    """Joint angles against the truth over a run, one panel per joint.

    Parameters
    ----------
    estimates : mapping of str to (n, j) array, degrees
        Each method's joint angles, by label (``"4"``, ``"4 without camera"``: the colour is
        the method's, :func:`imututorial.viz.palette.color_for`; a second series of the same
        method is dashed).
    truth : (n, j) array, degrees
        The true angles (black).
    joints : sequence of str
        The ``j`` joints' names (the panels' labels; underscores shown as spaces).
    t : (n,) array, s, optional
        The time of each row (default: rows at the recordings' rate).
    axes : sequence of matplotlib axes, optional
        ``j`` axes to draw on (default: a new figure, one row per joint).

    Returns
    -------
    sequence of matplotlib axes
    """
    truth = np.asarray(truth, dtype=float)
    n, j = truth.shape
    if axes is None:
        _, axes = plt.subplots(
            j, 1, figsize=(8, 1.3 * j + 1.0), sharex=True, layout="constrained", squeeze=False
        )
        axes = axes[:, 0]
    t = np.arange(n) * DT if t is None else np.asarray(t, dtype=float)
    styles, used = {}, set()
    for label in estimates:  # a second series of a method's colour is dashed
        styles[label] = "--" if color_for(label) in used else "-"
        used.add(color_for(label))
    for i, (ax, name) in enumerate(zip(axes, joints, strict=True)):
        ax.plot(t, truth[:, i], color=SERIES["truth"], lw=1.2, label="truth")
        for label, est in estimates.items():
            est = np.asarray(est, dtype=float)[:, i]
            ax.plot(t, est, color=color_for(label), lw=1, ls=styles[label], label=label)
        ax.set_ylabel(f"{name.replace('_', ' ')}\n(°)")
        ax.grid(alpha=0.3)
    _legend_above(axes[0], len(estimates) + 1)
    axes[-1].set_xlabel("time (s)")
    return axes


def figure_png(fig, dpi: int = SAVE_DPI) -> bytes:
    """The PNG bytes of a matplotlib figure, which is then closed (write them with
    :func:`imututorial.io.files.atomic_write_bytes`, so that no half-written image is left
    behind)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return buf.getvalue()
