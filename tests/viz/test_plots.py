"""The paper's Figures 7 and 8 (imututorial.viz.plots) on the authors' stored results.

Readable as printed: one tick label per cycle (1-9), the legend outside the axes (never over
the curves or boxes), one line or box series per method.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import pytest

from imututorial.viz.plots import figure_png, plot_cycle_boxplots, plot_error_over_time


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _legend_outside(ax) -> bool:
    fig = ax.figure
    fig.canvas.draw()
    legend = ax.get_legend().get_window_extent()
    axes = ax.get_window_extent()
    return legend.y0 >= axes.y1 and fig.bbox.contains(legend.x1 - 1, legend.y1 - 1)


def test_cycle_boxplots_have_one_label_per_cycle(reproduced) -> None:
    ax = plot_cycle_boxplots(reproduced)
    ax.figure.canvas.draw()
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert labels == [str(c) for c in range(1, 10)]
    assert list(ax.get_xticks()) == list(range(1, 10))
    assert ax.get_xlim() == (0.5, 9.5)
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["Method 4", "Method 5"]
    assert _legend_outside(ax)


def test_error_over_time_is_wide_with_the_legend_above(reproduced) -> None:
    ax = plot_error_over_time(reproduced)
    width, height = ax.figure.get_size_inches()
    assert width >= 8 and height >= 4.5  # the page's width (Jupyter Book scales it down)
    assert len(ax.get_lines()) == 2
    n = reproduced["4"].evaluation.errors.size
    assert ax.get_lines()[0].get_xdata()[-1] == pytest.approx((n - 1) * 0.01)
    assert _legend_outside(ax)


def test_figure_png_gives_the_image_and_closes_the_figure():
    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    data = figure_png(fig, dpi=50)
    assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 100
    assert not plt.fignum_exists(fig.number)
