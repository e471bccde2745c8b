"""The paper's published values and the authors' experimental protocol, as data.

* :func:`published_table1`, :func:`published_table2` read the paper's Tables 1 and 2 from the
  plain CSV files in ``data/`` (transcribed as printed; the text keeps each cell's printed
  precision). Their provenance, units and column meanings are in ``data/datapackage.json``
  (a Frictionless Data Package), which :func:`datapackage` and :func:`field_descriptions` read.
* :data:`RUNS` holds, per functional run, the index windows of the authors' code
  (``alignment.m``, ``compute_err.m``, ``sessionsetup.m``): the N-pose windows used to
  translate both trajectories, the samples the errors are computed on, the rest moments that
  cut the run into cycles, and the calibration N-pose rows the filters get (``par.nidxs``).
  All indices here are **MATLAB 1-based** as in the authors' code; functions that use them say
  so and convert.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from imututorial.errors import ConfigurationError, DataFormatError

__all__ = [
    "METHOD_LABELS",
    "RUNS",
    "TRIALS",
    "RunProtocol",
    "data_dir",
    "datapackage",
    "field_descriptions",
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
    npose_rows
        Rows of the calibration session's N-pose (``q.seg.N`` of ``UpS4``) whose statistics
        the methods get for this run (the authors' ``par.nidxs`` for the analysis sessions
        UpS8/10/12: ``150:300``, but ``1:50`` for L_SA; their UpS20 used ``230:270``, not
        represented here); ``None`` = every N-pose row.
    """

    name: str
    movement: str
    reference_npose: tuple[int, int]
    model_npose: tuple[int, int]
    compidxs: tuple[int, int]
    npidxs: tuple[int, ...] | None = None
    npose_rows: tuple[int, int] | None = None
    #: per window, where it came from (``(window, source)`` pairs, set by
    #: :func:`imututorial.pipelines.protocol.run_protocol`: ``"paper, checked"``, ``"derived"``, …)
    sources: tuple[tuple[str, str], ...] = ()

    def window(self, which: str) -> np.ndarray:
        """0-based sample indices of ``"reference_npose"``, ``"model_npose"`` or ``"compidxs"``."""
        lo, hi = getattr(self, which)
        return np.arange(lo - 1, hi)

    @property
    def npose_window(self) -> slice | None:
        """``npose_rows`` as a 0-based slice into the N-pose rows (``None``: all of them)."""
        if self.npose_rows is None:
            return None
        lo, hi = self.npose_rows
        return slice(lo - 1, hi)

    def problems(self, n_run: int, n_npose: int | None = None) -> list[str]:
        """Every index of this protocol that does not fit a run of ``n_run`` samples (and an
        N-pose of ``n_npose`` rows), as ``"<field> = <value>"`` phrases; empty if all fit."""
        out = []
        for which in ("reference_npose", "model_npose", "compidxs"):
            lo, hi = getattr(self, which)
            if not 1 <= lo <= hi <= n_run:
                out.append(f"{which} = {lo}:{hi} (MATLAB) outside 1:{n_run}")
        if self.npidxs is not None:
            bad = [i for i in self.npidxs if not 1 <= i <= n_run]
            if bad:
                out.append(f"npidxs {bad} (MATLAB) outside 1:{n_run}")
            elif list(self.npidxs) != sorted(self.npidxs):
                out.append(f"npidxs {list(self.npidxs)} not increasing")
        if self.npose_rows is not None and n_npose is not None:
            lo, hi = self.npose_rows
            if not 1 <= lo <= hi <= n_npose:
                out.append(f"npose_rows = {lo}:{hi} (MATLAB) outside the N-pose's 1:{n_npose}")
        return out

    def check(
        self, n_run: int, n_npose: int | None = None, where: str = "", hint: str = ""
    ) -> RunProtocol:
        """This protocol if every index fits the run, else
        :class:`~imututorial.errors.ConfigurationError` naming the file (``where``), the run
        and each index that does not (then ``hint``)."""
        bad = self.problems(n_run, n_npose)
        if bad:
            raise ConfigurationError(
                f"{where + ': ' if where else ''}run {self.name} ({n_run} samples) does not "
                f"fit the paper's indices: {'; '.join(bad)}{'; ' + hint if hint else ''}"
            )
        return self


#: The protocol of each run of the authors' code (N-pose windows and cycle indices).
RUNS: dict[str, RunProtocol] = {
    "L_EF": RunProtocol(
        "L_EF",
        "left elbow flexion-extension (EFE)",
        reference_npose=(1, 70),
        model_npose=(271, 273),
        compidxs=(50, 1601),
        npidxs=(1, 272, 394, 529, 661, 779, 906, 1034, 1147, 1271, 1601),
        npose_rows=(150, 300),
    ),
    "L_SA": RunProtocol(
        "L_SA",
        "left shoulder abduction-adduction (SAA)",
        reference_npose=(1, 70),
        model_npose=(721, 725),
        compidxs=(50, 1550),
        npidxs=(1, 70, 242, 408, 560, 723, 886, 1053, 1222, 1422),
        npose_rows=(1, 50),
    ),
    "L_SF": RunProtocol(
        "L_SF",
        "left shoulder flexion-extension (SFE)",
        reference_npose=(1, 70),
        model_npose=(40, 60),
        compidxs=(60, 2631),
        npidxs=(1, 223, 407, 579, 756, 909, 1085, 1245, 1403, 1585, 1776, 1968, 2144, 2328),
        npose_rows=(150, 300),
    ),
}


def data_dir() -> Path:
    """The project's ``data/`` folder (published tables and other small committed data)."""
    return Path(__file__).resolve().parents[2] / "data"


#: The sidecar describing every file of ``data/`` (Frictionless Data Package, Table Schemas).
DATAPACKAGE_FILE = "datapackage.json"


def datapackage() -> dict:
    """``data/datapackage.json``: provenance, licence and a Table Schema per file of ``data/``."""
    path = data_dir() / DATAPACKAGE_FILE
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise DataFormatError(path, None, "missing: the description of the data files") from exc
    except json.JSONDecodeError as exc:
        raise DataFormatError(path, None, f"not valid JSON ({exc})") from exc


def field_descriptions(name: str) -> dict[str, str]:
    """Column -> meaning (with its unit) of the file ``name`` of ``data/``, from the sidecar.

    Examples
    --------
    >>> field_descriptions("paper_table1.csv")["E_mm"][:24]
    'Mean wrist position erro'
    """
    for resource in datapackage()["resources"]:
        if resource["path"] == name:
            return {
                f["name"]: f["description"] + (f" Unit: {f['unit']}." if "unit" in f else "")
                for f in resource["schema"]["fields"]
            }
    raise DataFormatError(data_dir() / DATAPACKAGE_FILE, "resources", f"no resource for {name}")


def _read_published(name: str, key: str) -> pd.DataFrame:
    path = data_dir() / name
    try:
        # plain CSV, header on the first line; "#" is data, not a comment
        raw = pd.read_csv(path, dtype=str, keep_default_na=False, encoding="utf-8")
    except FileNotFoundError as exc:
        raise DataFormatError(path, None, "missing: the paper's published values") from exc
    expected = ["method", key, "E_mm", "C"]
    if list(raw.columns) != expected:
        raise DataFormatError(
            path, None, f"expected the columns {expected}, found {list(raw.columns)}"
        )
    for column, pattern, what in (
        (key, r"\d+" if key == "cycle" else r"\S+", "an integer" if key == "cycle" else "a name"),
        ("E_mm", r"\d+(\.\d+)?", "a number as printed"),
        ("C", r"-?\d+(\.\d+)?", "a number as printed"),
    ):
        bad = ~raw[column].str.fullmatch(pattern)
        if bad.any():
            i = int(bad.to_numpy().argmax())
            raise DataFormatError(
                path, column, f"row {i + 1}: expected {what}, found {raw[column].iloc[i]!r}"
            )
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
