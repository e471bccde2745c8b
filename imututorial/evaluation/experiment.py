"""The paper's Section 4 pipeline: align a wrist trajectory, compute E and C, build the tables.

:func:`evaluate_wrist` is the one place where a method's wrist estimate meets the Vicon
reference (Sec. 4.1.1 alignment, then Eq. 28 indices and the Table-2 cycles, with the
authors' index windows of :data:`imututorial.io.paper.RUNS`). :func:`reproduce_stored` applies it
to the authors' stored results; the tables are compared with the published ones cell by cell at
the paper's printed precision by :func:`compare_with_paper`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from imututorial.errors import ConfigurationError
from imututorial.evaluation.alignment import Alignment, Mode, align
from imututorial.evaluation.metrics import Evaluation, evaluate
from imututorial.io.files import markdown_table
from imututorial.io.outputs import OutputFolder
from imututorial.io.paper import TRIALS, RunProtocol, published_table1, published_table2
from imututorial.io.results import StoredResults

__all__ = [
    "PaperTables",
    "WristEvaluation",
    "agreement",
    "compare_with_paper",
    "evaluate_wrist",
    "formatted",
    "reproduce_stored",
    "side_by_side",
    "table1",
    "table2",
]


@dataclass(frozen=True, eq=False)
class WristEvaluation:
    """One method on one run: alignment, aligned trajectories and the indices.

    Attributes
    ----------
    method, run
        Paper method label and run name.
    alignment
        The fitted :class:`~imututorial.evaluation.alignment.Alignment`.
    reference_mm, aligned_mm : (n, 3) mm
        Vicon wrist and aligned estimate, both relative to the Vicon N-pose origin.
    samples : (K,) int
        0-based evaluated samples (``compidxs``).
    evaluation
        E, C, errors and per-period values.
    mode
        The alignment mode asked for (``"proper"``, ``"improper"`` or the authors' ``"best"``).
    wrist
        Which estimated wrist was compared (Table 1's ``wrist`` column), as the caller said:
        ``"shoulder-relative"`` or ``"root-relative"`` (with the shoulder-girdle motion a chain
        method estimates; :func:`imututorial.pipelines.reproduce.wrist_for_vicon`); ``None``: not
        said (the authors' stored results, which have one wrist).
    """

    method: str
    run: str
    alignment: Alignment
    reference_mm: np.ndarray
    aligned_mm: np.ndarray
    samples: np.ndarray
    evaluation: Evaluation
    mode: str = "best"
    wrist: str | None = None

    @property
    def alignment_label(self) -> str:
        """Table 1's ``alignment`` column: the mode, and for ``"best"`` the matrix it chose
        (``"best: proper"`` or ``"best: improper"``)."""
        if self.mode != "best":
            return self.mode
        return f"best: {'proper' if self.alignment.proper else 'improper'}"


def evaluate_wrist(
    method: str,
    wrist_mm: np.ndarray,
    reference_mm: np.ndarray,
    protocol: RunProtocol,
    *,
    mode: Mode = "best",
    wrist: str | None = None,
) -> WristEvaluation:
    """Align an estimated wrist trajectory with the Vicon wrist and compute E, C, cycles.

    Uses the run's windows from ``protocol``: model and reference N-pose, ``compidxs`` (fit
    and evaluation) and ``npidxs`` (periods). ``wrist`` names the wrist passed
    (:attr:`WristEvaluation.wrist`).
    """
    samples = protocol.window("compidxs")
    al = align(
        wrist_mm,
        reference_mm,
        estimate_npose=protocol.window("model_npose"),
        reference_npose=protocol.window("reference_npose"),
        fit=samples,
        mode=mode,
    )
    ref = al.reference(reference_mm)
    est = al.apply(wrist_mm)
    ev = evaluate(
        ref,
        est,
        samples=samples,
        npidxs=protocol.npidxs,
        first_sample=protocol.compidxs[0],
    )
    return WristEvaluation(method, protocol.name, al, ref, est, samples, ev, mode, wrist)


def reproduce_stored(results: StoredResults, *, mode: Mode = "best") -> dict[str, WristEvaluation]:
    """Re-derive the evaluation of every stored method from its raw wrist and the Vicon record.

    Only the stored *raw* model-frame wrist is used: alignment and indices are recomputed.
    """
    out = {}
    for label, m in results.methods.items():
        out[label] = evaluate_wrist(
            label, m.wrist_mm, results.reference_wrist_mm, results.run, mode=mode
        )
    return out


def _trial_of(run: str) -> str:
    inv = {v: k for k, v in TRIALS.items()}
    return inv.get(run, run)


def _values(evaluations) -> list[WristEvaluation]:
    return list(evaluations.values()) if isinstance(evaluations, dict) else list(evaluations)


def table1(evaluations) -> pd.DataFrame:
    """Table 1 rows (method, trial, E_mm, C, alignment and, when the evaluations say it,
    wrist) of whole-trial indices.

    ``evaluations``: a mapping or an iterable of :class:`WristEvaluation` (any runs).
    ``alignment`` is :attr:`WristEvaluation.alignment_label` (``"proper"`` for our methods,
    ``"best: proper"``/``"best: improper"`` for the authors' stored results); ``wrist`` is
    :attr:`WristEvaluation.wrist` (the column is there when any evaluation names its wrist).
    """
    values = _values(evaluations)
    rows = [
        {
            "method": e.method,
            "trial": _trial_of(e.run),
            "E_mm": e.evaluation.E,
            "C": e.evaluation.C,
            "alignment": e.alignment_label,
            "wrist": e.wrist,
        }
        for e in values
    ]
    columns = ["method", "trial", "E_mm", "C", "alignment"]
    if any(e.wrist is not None for e in values):
        columns.append("wrist")
    return pd.DataFrame(rows, columns=columns)


def table2(evaluations) -> pd.DataFrame:
    """Table 2 rows (method, cycle 1-9, E_mm, C): the periods 1-9 of the EFE run (L_EF)."""
    rows = []
    for e in _values(evaluations):
        if e.run != TRIALS["EFE"] or e.evaluation.periods.empty:
            continue
        per = e.evaluation.periods
        for _, r in per[per["period"] >= 1].iterrows():
            rows.append(
                {"method": e.method, "cycle": int(r["period"]), "E_mm": r["E"], "C": r["C"]}
            )
    return pd.DataFrame(rows, columns=["method", "cycle", "E_mm", "C"])


def agreement(value: float, printed: float, decimals: int) -> str:
    """How a computed value relates to a value printed with ``decimals`` decimals.

    ``"rounded"`` if it rounds (half away from zero) to the printed value; ``"truncated"`` if
    it does not but truncation gives the printed value; ``"differs"`` otherwise. Both
    ``"rounded"`` and ``"truncated"`` mean the two agree at the printed precision (the
    difference is below one unit of the last printed digit).
    """
    scale = 10**decimals
    tol = 1e-9
    rounded = math.floor(abs(value) * scale + 0.5 + tol) / scale * math.copysign(1, value)
    if abs(rounded - printed) < 0.5 / scale:
        return "rounded"
    truncated = math.floor(abs(value) * scale + tol) / scale * math.copysign(1, value)
    if abs(truncated - printed) < 0.5 / scale:
        return "truncated"
    return "differs"


def compare_with_paper(ours: pd.DataFrame, which: int) -> pd.DataFrame:
    """Our table beside the paper's Table ``which`` (1 or 2), with an agreement per cell.

    Columns: method, trial/cycle, E_mm, E_paper, E_agreement, C, C_paper, C_agreement (and
    ``alignment`` and ``wrist`` when ``ours`` has them, i.e. Table 1). Only the paper's rows
    that we computed are kept.
    """
    key = "trial" if which == 1 else "cycle"
    paper = published_table1() if which == 1 else published_table2()
    m = ours.merge(paper, on=["method", key], how="left", suffixes=("", "_paper"))
    m["E_agreement"] = [
        agreement(v, p, int(d)) if not pd.isna(p) else "not in paper"
        for v, p, d in zip(m["E_mm"], m["E_mm_paper"], m["E_decimals"].fillna(0), strict=True)
    ]
    m["C_agreement"] = [
        agreement(v, p, int(d)) if not pd.isna(p) else "not in paper"
        for v, p, d in zip(m["C"], m["C_paper"], m["C_decimals"].fillna(0), strict=True)
    ]
    m = m.rename(columns={"E_mm_paper": "E_paper"})
    cols = ["method", key, "E_mm", "E_paper", "E_agreement", "C", "C_paper", "C_agreement"]
    cols += [c for c in ("alignment", "wrist") if c in m.columns]
    return m[[*cols, "E_decimals", "C_decimals"]]


def formatted(table: pd.DataFrame, *, agreement: bool = True) -> pd.DataFrame:
    """A comparison table as text: ours with 2 (E) / 3 (C) decimals, the paper's as printed.

    ``agreement=False`` leaves out the cell-by-cell agreement columns: for results that are not
    the paper's subject (the twin) "differs" on every row says nothing; the paper's values stay
    beside ours for scale. Keep them for the authors' stored results and the real sessions.
    """
    drop = ["E_decimals", "C_decimals"]
    if not agreement:
        drop += [c for c in ("E_agreement", "C_agreement") if c in table.columns]
    out = table.drop(columns=drop).copy()
    out["E_mm"] = table["E_mm"].map(lambda v: f"{v:.2f}")
    out["C"] = table["C"].map(lambda v: f"{v:.3f}")
    for col, dec in (("E_paper", "E_decimals"), ("C_paper", "C_decimals")):
        out[col] = [
            "–" if pd.isna(v) else f"{v:.{int(d)}f}"
            for v, d in zip(table[col], table[dec].fillna(0), strict=True)
        ]
    return out


def side_by_side(table: pd.DataFrame, source: str = "ours") -> pd.DataFrame:
    """A Table 1 or 2 with the methods side by side: trials or cycles as rows, as text.

    For results that are not the paper's subject (the twin), where a cell-by-cell agreement
    with the published values says nothing: compare the methods within one source instead.

    Parameters
    ----------
    table
        A table of :func:`compare_with_paper` (or :attr:`PaperTables.table1` / ``table2``).
    source
        ``"ours"``: our *E* (mm, 1 decimal) and *C* (3 decimals); ``"paper"``: the paper's
        values as printed ("–" where the paper has no value).

    Returns
    -------
    pandas.DataFrame
        Index ``trial`` (Table 1, in the paper's order) or ``cycle`` (Table 2); columns a
        two-level index (``"E (mm)"`` or ``"C"``, method), methods in the table's order.
    """
    if source not in ("ours", "paper"):
        raise ConfigurationError(f"side_by_side: source must be 'ours' or 'paper', not {source!r}")
    key = "trial" if "trial" in table.columns else "cycle"
    out = pd.DataFrame({"method": table["method"], key: table[key]})
    for name, col, dec in (("E (mm)", "E_mm", 1), ("C", "C", 3)):
        if source == "ours":
            out[name] = table[col].map(lambda v, d=dec: f"{v:.{d}f}")
        else:
            values, decimals = table[f"{col[0]}_paper"], table[f"{col[0]}_decimals"].fillna(0)
            out[name] = [
                "–" if pd.isna(v) else f"{v:.{int(d)}f}"
                for v, d in zip(values, decimals, strict=True)
            ]
    methods = list(dict.fromkeys(table["method"]))
    rows = list(dict.fromkeys(table[key]))
    wide = out.pivot(index=key, columns="method", values=["E (mm)", "C"])
    wide = wide.reindex(index=rows, columns=pd.MultiIndex.from_product([["E (mm)", "C"], methods]))
    wide.columns.names = [None, "method"]
    return wide


@dataclass(frozen=True)
class PaperTables:
    """Regenerated Tables 1 and 2 beside the paper's values.

    Attributes
    ----------
    table1 : pandas.DataFrame
        Table 1 (E and C per method and trial) with the paper's values beside ours
        (:func:`compare_with_paper`).
    table2 : pandas.DataFrame
        Table 2 (E and C per method and cycle of the EFE trial), likewise.
    """

    table1: pd.DataFrame
    table2: pd.DataFrame

    @classmethod
    def from_evaluations(cls, evaluations) -> PaperTables:
        return cls(
            compare_with_paper(table1(evaluations), 1),
            compare_with_paper(table2(evaluations), 2),
        )

    @property
    def n_cells(self) -> int:
        """Number of compared cells (E and C of every row)."""
        return 2 * (len(self.table1) + len(self.table2))

    @property
    def mismatches(self) -> pd.DataFrame:
        """Cells that do not round to the printed value (table, method, row, index, ours, paper).

        Empty when every cell rounds to the paper's value. ``agreement`` says whether the
        paper's value is our value truncated (instead of rounded) or differs.
        """
        rows = []
        for name, df, key in (("Table 1", self.table1, "trial"), ("Table 2", self.table2, "cycle")):
            for _, r in df.iterrows():
                for idx, col in (("E", "E_mm"), ("C", "C")):
                    if r[f"{idx}_agreement"] != "rounded":
                        rows.append(
                            {
                                "table": name,
                                "method": r["method"],
                                "row": f"{key} {r[key]}",
                                "index": idx,
                                "ours": r[col],
                                "paper": r[f"{idx}_paper"],
                                "agreement": r[f"{idx}_agreement"],
                            }
                        )
        return pd.DataFrame(rows)

    def files(self) -> dict[str, bytes]:
        """``table1``/``table2`` as CSV and Markdown: file name → content."""
        files = {}
        for name, df in (("table1", self.table1), ("table2", self.table2)):
            df = df.drop(columns=["E_decimals", "C_decimals"])
            files[f"{name}.csv"] = df.to_csv(index=False).encode("utf-8")
            text = markdown_table(formatted(getattr(self, name)))
            files[f"{name}.md"] = (text + "\n").encode("utf-8")
        return files

    def write(
        self, out_dir: str | Path, *, force: bool = True, force_hint: str = "force=True"
    ) -> list[Path]:
        """Write :meth:`files` into ``out_dir``, all at once.

        Through :class:`imututorial.io.outputs.OutputFolder`: earlier outputs in ``out_dir``
        are replaced where ``force`` (the default); any file imututorial did not write there
        stops it before anything is written.
        """
        with OutputFolder(out_dir, force=force, force_hint=force_hint) as folder:
            for name, data in self.files().items():
                folder.write_bytes(name, data)
        return folder.written
