"""The paper's published values and the authors' experimental protocol, as data.

* :func:`published_table1`, :func:`published_table2` read the paper's Tables 1 and 2 from the
  CSV files in ``data/`` (transcribed as printed; the text keeps each cell's printed precision).
* :data:`RUNS` holds, per functional run, the index windows of the authors' code
  (``alignment.m``, ``compute_err.m``): the N-pose windows used to translate both trajectories,
  the samples the errors are computed on, and the rest moments that cut the run into cycles.
  All indices here are **MATLAB 1-based** as in the authors' code; functions that use them say
  so and convert.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from imututorial.errors import DataFormatError

__all__ = [
    "METHOD_LABELS",
    "RUNS",
    "TRIALS",
    "RunProtocol",
    "data_dir",
    "published_table1",
    "published_table2",
]

#: The paper's method labels, in the order of its tables.
METHOD_LABELS: tuple[str, ...] = ("1", "2", "3-pure", "3-perfect", "4", "5")
#: Table 1's trials, the run name of the authors' code by the paper's abbreviation.
TRIALS: dict[str, str] = {"EFE": "L_EF", "SFE": "L_SF", "SAA": "L_SA"}


@dataclass(frozen=True)
class RunProtocol:
    """Index windows of one functional run in the authors' code (MATLAB 1-based, inclusive).

    Attributes
    ----------
    name
        Run name (``q.seg`` field), e.g. ``"L_EF"``.
    movement
        What the subject does.
    reference_npose
        Vicon samples averaged to get the reference origin (the arm hangs in N-pose).
    model_npose
        Estimated-wrist samples averaged to get the estimate's origin (``nsel``; a rest between
        cycles, not the run's start: method 5 starts from q = 0 and needs time to converge).
    compidxs
        First and last sample on which the rotation is fitted and E, C are computed.
    npidxs
        Rest moments bounding the periods (cycles) of Table 2, or ``None``.
    """

    name: str
    movement: str
    reference_npose: tuple[int, int]
    model_npose: tuple[int, int]
    compidxs: tuple[int, int]
    npidxs: tuple[int, ...] | None = None

    def window(self, which: str) -> np.ndarray:
        """0-based sample indices of ``"reference_npose"``, ``"model_npose"`` or ``"compidxs"``."""
        lo, hi = getattr(self, which)
        return np.arange(lo - 1, hi)


#: The protocol of each run of the authors' code (N-pose windows and cycle indices).
RUNS: dict[str, RunProtocol] = {
    "L_EF": RunProtocol(
        "L_EF",
        "left elbow flexion-extension (EFE)",
        reference_npose=(1, 70),
        model_npose=(271, 273),
        compidxs=(50, 1601),
        npidxs=(1, 272, 394, 529, 661, 779, 906, 1034, 1147, 1271, 1601),
    ),
    "L_SA": RunProtocol(
        "L_SA",
        "left shoulder abduction-adduction (SAA)",
        reference_npose=(1, 70),
        model_npose=(721, 725),
        compidxs=(50, 1550),
        npidxs=(1, 70, 242, 408, 560, 723, 886, 1053, 1222, 1422),
    ),
    "L_SF": RunProtocol(
        "L_SF",
        "left shoulder flexion-extension (SFE)",
        reference_npose=(1, 70),
        model_npose=(40, 60),
        compidxs=(60, 2631),
        npidxs=(1, 223, 407, 579, 756, 909, 1085, 1245, 1403, 1585, 1776, 1968, 2144, 2328),
    ),
}


def data_dir() -> Path:
    """The project's ``data/`` folder (published tables and other small committed data)."""
    return Path(__file__).resolve().parent.parent / "data"


def _read_published(name: str, key: str) -> pd.DataFrame:
    path = data_dir() / name
    try:
        raw = pd.read_csv(path, comment="#", dtype=str)
    except FileNotFoundError as exc:
        raise DataFormatError(path, None, "missing: the paper's published values") from exc
    expected = {"method", key, "E_mm", "C"}
    if set(raw.columns) != expected:
        raise DataFormatError(path, None, f"expected the columns {sorted(expected)}")
    out = pd.DataFrame(
        {
            "method": raw["method"],
            key: raw[key].astype(int) if key == "cycle" else raw[key],
            "E_mm": raw["E_mm"].astype(float),
            "C": raw["C"].astype(float),
            # printed precision: number of decimals as printed in the paper
            "E_decimals": raw["E_mm"].map(_decimals),
            "C_decimals": raw["C"].map(_decimals),
        }
    )
    return out


def _decimals(text: str) -> int:
    return len(text.split(".", 1)[1]) if "." in text else 0


def published_table1() -> pd.DataFrame:
    """Table 1 of the paper: columns method, trial, E_mm, C (+ printed decimals)."""
    return _read_published("paper_table1.csv", "trial")


def published_table2() -> pd.DataFrame:
    """Table 2 of the paper (EFE cycles 1-9): method, cycle, E_mm, C (+ printed decimals)."""
    return _read_published("paper_table2.csv", "cycle")
