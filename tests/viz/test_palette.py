"""The book's one palette (imututorial.viz.palette): a colour per method and one for the truth,
all distinct and colour-blind safe, and every plot of the package draws with it."""

from __future__ import annotations

import ast
import itertools

import matplotlib

matplotlib.use("Agg")

import matplotlib.colors as mcolors
import matplotlib.pyplot as plt
import numpy as np
import pytest

from imututorial.viz import palette
from imututorial.viz.plots import METHOD_COLORS, plot_joint_angles
from tests.conftest import ROOT

#: Keyword arguments of matplotlib and rerun calls that set a colour.
COLOUR_KEYWORDS = {"color", "colors", "c", "facecolor", "edgecolor", "markerfacecolor"}


def _rgb(hex_colour: str) -> np.ndarray:
    return np.array(mcolors.to_rgb(hex_colour)) * 255


def test_seven_series_and_the_variant_have_distinct_colours():
    series = ["truth", "1", "2", "3", "4", "5", "6"]
    assert set(series) <= set(palette.SERIES)
    colours = list(palette.SERIES.values())
    assert len(set(colours)) == len(colours), palette.SERIES
    # all Okabe-Ito colours, which stay apart under the common colour-vision deficiencies
    assert set(colours) <= set(palette.OKABE_ITO.values())
    closest = min(np.linalg.norm(_rgb(a) - _rgb(b)) for a, b in itertools.combinations(colours, 2))
    assert closest > 60, f"two series colours are only {closest:.0f} apart in RGB"


@pytest.mark.parametrize(
    ("label", "key"),
    [
        ("1", "1"),
        ("m1", "1"),
        ("Method 6", "6"),
        ("1-paper", "1"),
        ("3-pure", "3"),
        ("3-perfect", "3-perfect"),
        ("Vicon", "truth"),
        ("reference", "truth"),
    ],
)
def test_labels_map_to_their_method(label, key):
    assert palette.color_for(label) == palette.SERIES[key]
    assert palette.rgb_for(label) == tuple(int(v) for v in np.round(_rgb(palette.SERIES[key])))


def test_other_labels_are_neutral():
    assert palette.color_for("accelerometer") == palette.NEUTRAL
    assert palette.rgb_for("L_arm", (1, 2, 3)) == (1, 2, 3)


def test_the_plots_and_the_viewer_use_the_palette():
    from imututorial.viz.rerun import _COLORS

    assert all(palette.color_for(k) == c for k, c in METHOD_COLORS.items())
    assert {k: palette.rgb_for(k) for k in _COLORS} == _COLORS
    assert plt.rcParams["axes.prop_cycle"].by_key()["color"] == list(palette.CATEGORICAL)


def _colour_literals(path):
    """(line, keyword, value) of each colour keyword given a literal string in ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            for kw in node.keywords:
                if kw.arg in COLOUR_KEYWORDS and isinstance(kw.value, ast.Constant):
                    if isinstance(kw.value.value, str):
                        yield node.lineno, kw.arg, kw.value.value


def test_no_plotting_code_names_a_colour_of_its_own():
    """Every colour the package draws with comes from imututorial.viz.palette."""
    found = [
        f"{p.relative_to(ROOT).as_posix()}:{line}: {kw}={value!r}"
        for p in sorted((ROOT / "imututorial").rglob("*.py"))
        if p.name != "palette.py"
        for line, kw, value in _colour_literals(p)
    ]
    assert not found, "colours not taken from the palette:\n" + "\n".join(found)


def test_joint_angles_against_the_truth():
    n = 50
    truth = np.column_stack([np.linspace(0, 90, n), np.linspace(10, 20, n)])
    axes = plot_joint_angles(
        {"4": truth + 1.0, "4 without camera": truth - 1.0},
        truth,
        ["elbow_flexion", "pronation"],
    )
    assert len(axes) == 2 and axes[0].get_ylabel().startswith("elbow flexion")
    lines = axes[0].get_lines()
    assert [ln.get_label() for ln in lines] == ["truth", "4", "4 without camera"]
    assert mcolors.to_hex(lines[0].get_color()) == palette.SERIES["truth"].lower()
    assert {mcolors.to_hex(ln.get_color()) for ln in lines[1:]} == {palette.SERIES["4"].lower()}
    assert [ln.get_linestyle() for ln in lines[1:]] == ["-", "--"]
    plt.close("all")
