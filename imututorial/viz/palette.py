"""The book's one palette: a colour per method and one for the truth, colour-blind safe.

The colours are those of Okabe and Ito's palette (*Color Universal Design*, 2008), which stays
distinguishable under the common colour-vision deficiencies. Every plot of
:mod:`imututorial.viz.plots`, the pipelines' figures and the rerun recordings of
:mod:`imututorial.viz.rerun` take their colours from here, so a method has the same colour
on every page and in the 3-D viewer:

========== ================ =========
series      colour           hex
========== ================ =========
truth       black            #000000
method 1    blue             #0072B2
method 2    orange           #E69F00
method 3    bluish green     #009E73
method 4    vermillion       #D55E00
method 5    reddish purple   #CC79A7
method 6    sky blue         #56B4E9
========== ================ =========

The eighth colour of the palette (yellow, #F0E442) marks method 3 with the perfect
accelerometer ("3-perfect", a variant shown beside the method itself). This module imports
nothing heavy: the browser test and the viewer's writer read it without matplotlib.
"""

from __future__ import annotations

__all__ = [
    "CATEGORICAL",
    "LIGHT",
    "NEUTRAL",
    "OKABE_ITO",
    "SERIES",
    "color_for",
    "rgb_for",
]

#: Okabe and Ito's eight colours, by name.
OKABE_ITO = {
    "black": "#000000",
    "orange": "#E69F00",
    "sky blue": "#56B4E9",
    "bluish green": "#009E73",
    "yellow": "#F0E442",
    "blue": "#0072B2",
    "vermillion": "#D55E00",
    "reddish purple": "#CC79A7",
}

#: One colour per series, by label (the truth, Vicon or the twin's true motion; methods 1 to 6;
#: the perfect-accelerometer variant of method 3).
SERIES = {
    "truth": OKABE_ITO["black"],
    "1": OKABE_ITO["blue"],
    "2": OKABE_ITO["orange"],
    "3": OKABE_ITO["bluish green"],
    "4": OKABE_ITO["vermillion"],
    "5": OKABE_ITO["reddish purple"],
    "6": OKABE_ITO["sky blue"],
    "3-perfect": OKABE_ITO["yellow"],
}

#: The grey of what is neither a method nor the truth (an unaligned estimate, a band, a bound).
NEUTRAL = "#999999"
#: A light grey for what stands behind the data (bars under points, shaded spans).
LIGHT = "#DDDDDD"

#: The colour cycle of figures whose series are not methods (survey counts, error budgets), the
#: palette without black in the order of the methods.
CATEGORICAL = tuple(SERIES[k] for k in ("1", "2", "3", "4", "5", "6", "3-perfect"))

_ALIASES = {"vicon": "truth", "reference": "truth", "true": "truth", "3-pure": "3"}


def _key(label: str) -> str:
    text = str(label).strip().lower()
    for prefix in ("method ", "method", "m"):
        if text.startswith(prefix) and text[len(prefix) :][:1].isdigit():
            text = text[len(prefix) :]
            break
    text = _ALIASES.get(text, text)
    if text in SERIES:
        return text
    # a preset or variant of a method ("1-paper", "4-camera"): the method's colour
    head = text.split("-")[0].split(" ")[0]
    return head if head in SERIES else ""


def color_for(label: str, default: str = NEUTRAL) -> str:
    """The hex colour of a series.

    Parameters
    ----------
    label : str
        A method (``"1"``, ``"m1"``, ``"Method 1"``, a preset such as ``"1-paper"``, the
        variants ``"3-pure"`` and ``"3-perfect"``) or the truth (``"truth"``, ``"Vicon"``,
        ``"reference"``); case is ignored.
    default : str
        The colour of any other label (:data:`NEUTRAL`).

    Returns
    -------
    str
        ``"#rrggbb"``.
    """
    key = _key(label)
    return SERIES[key] if key else default


def rgb_for(label: str, default: tuple[int, int, int] = (153, 153, 153)) -> tuple[int, int, int]:
    """:func:`color_for` as an (r, g, b) tuple of 0-255 integers (rerun's colours)."""
    key = _key(label)
    if not key:
        return default
    h = SERIES[key].lstrip("#")
    return tuple(int(h[i : i + 2], 16) for i in (0, 2, 4))
