"""The twin population beside the paper's real subject (Table 1)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from imututorial.errors import ConfigurationError
from imututorial.io.paper import TRIALS, published_table1

from ._evaluate import REFERENCES
from ._stats import prediction_interval


@dataclass(frozen=True, eq=False)
class TwinVsPaper:
    """The twin population against the paper's real subject (:func:`twin_vs_paper`).

    Attributes
    ----------
    table
        One row per cell of the paper's Table 1 (method, trial): ``run``, ``n`` (subjects),
        and for E (mm) and C each: ``paper`` (the published value), ``mean``, ``sd``, the
        prediction interval ``lo``, ``hi`` and ``inside`` (the published value within it).
        Columns ``E_paper``, ``E_mean``, …, ``C_inside``.
    preset, reference
        The preset and the reference of the twin's values (``"vicon"``: the paper's E, C).
    level
        Coverage of the prediction interval.
    subjects
        Subjects of the population.
    """

    table: pd.DataFrame
    preset: str
    reference: str
    level: float
    subjects: int

    @property
    def cells(self) -> int:
        """Table-1 cells (method x run)."""
        return len(self.table)

    @property
    def evaluated(self) -> int:
        """Cells the population has values for (at least two subjects)."""
        return int((self.table.n >= 2).sum())

    @property
    def inside_E(self) -> int:
        """Cells whose published E lies inside the twin's prediction interval."""
        return int(self.table.E_inside.sum())

    @property
    def inside_C(self) -> int:
        """Cells whose published C lies inside the twin's prediction interval."""
        return int(self.table.C_inside.sum())

    def formatted(self) -> pd.DataFrame:
        """The table for reading, indexed by method and trial: subjects, and for E (mm) and C
        the published value, the twin's ``mean (lo to hi)`` and ``inside`` (yes/no)."""
        t = self.table

        def interval(index: str, digits: int) -> list[str]:
            cols = (t[f"{index}_mean"], t[f"{index}_lo"], t[f"{index}_hi"])
            return [
                f"{m:.{digits}f} ({lo:.{digits}f} to {hi:.{digits}f})"
                for m, lo, hi in zip(*cols, strict=True)
            ]

        yes = {True: "yes", False: "no"}
        out = pd.DataFrame(
            {
                "method": t.method,
                "trial": t.trial,
                "subjects": t.n,
                "E paper (mm)": t.E_paper,
                "E twin (mm)": interval("E", 1),
                "E inside": t.E_inside.map(yes),
                "C paper": t.C_paper,
                "C twin": interval("C", 2),
                "C inside": t.C_inside.map(yes),
            }
        )
        return out.set_index(["method", "trial"])

    def outside(self, index: str = "E") -> pd.DataFrame:
        """The evaluated cells whose published ``index`` (``"E"`` or ``"C"``) lies outside
        the interval, with ``side``: ``"above"`` (the real subject's value is higher than
        the interval) or ``"below"``."""
        if index not in ("E", "C"):
            raise ConfigurationError(f"index {index!r}: expected 'E' or 'C'")
        t = self.table[(self.table.n >= 2) & ~self.table[f"{index}_inside"]]
        side = np.where(t[f"{index}_paper"] > t[f"{index}_hi"], "above", "below")
        return t.assign(side=side)


def twin_vs_paper(
    result,
    preset: str = "authors_code",
    reference: str = "vicon",
    level: float = 0.95,
) -> TwinVsPaper:
    """Each cell of the paper's Table 1 (:func:`imututorial.io.paper.published_table1`: the real
    subject's E and C per method and trial) beside the twin population of ``result``: the
    population's mean and its ``level`` prediction interval for one new subject
    (:func:`prediction_interval`: mean ± t · sd · √(1 + 1/n) over the subjects), and whether
    the published value lies inside.

    The real subject is one subject; if the twin's population were the population the real
    subject comes from, each published value would lie inside its interval with probability
    ``level``. A value outside says that the twin, with its profile and protocol, does not
    produce that subject's result for that method and run.

    Parameters
    ----------
    result
        A :class:`PopulationResult` or :class:`MethodComparison` (anything with a
        ``per_subject`` table with ``reference``, ``method``, ``preset``, ``run``, ``E_mm``,
        ``C``, ``subject``) that evaluated the paper's runs.
    preset
        The preset whose rows are compared (default ``"authors_code"``, the code that
        produced the published table).
    reference
        ``"vicon"`` (the paper's indices; default) or ``"truth"``.
    level
        Coverage of the prediction interval.

    A method or run the population did not evaluate keeps its row with ``n`` 0 and NaN
    values (not inside).
    """
    if reference not in REFERENCES:
        raise ConfigurationError(f"reference {reference!r}: expected one of {REFERENCES}")
    ps = result.per_subject
    if "preset" in ps:
        ps = ps[ps.preset == preset]
    ps = ps[ps.reference == reference]
    if ps.empty:
        got = sorted(set(result.per_subject.get("preset", [])))
        raise ConfigurationError(
            f"preset {preset!r} against {reference!r}: no rows in this population (presets: {got})"
        )
    rows = []
    for cell in published_table1().itertuples(index=False):
        run = TRIALS[cell.trial]
        here = ps[(ps.method == cell.method) & (ps.run == run)]
        row = {"method": cell.method, "trial": cell.trial, "run": run, "n": len(here)}
        for index, col, paper_value in (("E", "E_mm", cell.E_mm), ("C", "C", cell.C)):
            mean, sd, lo, hi = prediction_interval(here[col].to_numpy(), level)
            row.update(
                {
                    f"{index}_paper": float(paper_value),
                    f"{index}_mean": mean,
                    f"{index}_sd": sd,
                    f"{index}_lo": lo,
                    f"{index}_hi": hi,
                    f"{index}_inside": bool(lo <= paper_value <= hi),
                }
            )
        rows.append(row)
    subjects = int(ps.subject.nunique()) if "subject" in ps else 0
    return TwinVsPaper(pd.DataFrame(rows), preset, reference, level, subjects)
