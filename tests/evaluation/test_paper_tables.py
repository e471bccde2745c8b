"""The paper's Tables 1 (EFE) and 2 for methods 4 and 5, regenerated from the stored results.

Expected values: digest §4.3, §5.2, §5.3 (independent Python decoding of the same file).
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from imututorial.errors import ConfigurationError
from imututorial.evaluation.experiment import PaperTables, formatted, reproduce_stored, side_by_side
from imututorial.io.paper import published_table1, published_table2

#: Digest §5.2, per-cycle values recomputed (cycles 1-9), to the stated digits.
DIGEST_TABLE2 = {
    ("4", "E"): [72.33, 90.73, 98.39, 92.07, 78.98, 85.73, 90.49, 76.05, 59.00],
    ("5", "E"): [51.31, 44.76, 49.36, 47.68, 59.63, 89.58, 101.30, 97.82, 136.89],
    ("4", "C"): [0.945, 0.918, 0.949, 0.956, 0.946, 0.922, 0.915, 0.946, 0.952],
    ("5", "C"): [0.931, 0.846, 0.814, 0.762, 0.872, 0.823, 0.757, 0.712, 0.947],
}


@pytest.fixture(scope="module")
def tables(reproduced) -> PaperTables:
    return PaperTables.from_evaluations(reproduced)


def test_whole_trial_indices(reproduced) -> None:
    m4, m5 = reproduced["4"].evaluation, reproduced["5"].evaluation
    assert m4.E == pytest.approx(75.7188, abs=1e-3)
    assert m4.C == pytest.approx(0.9079, abs=1e-4)
    assert m5.E == pytest.approx(89.2565, abs=1e-3)
    assert m5.C == pytest.approx(0.7745, abs=1e-4)
    assert list(m5.correlation_axes.round(3)) == [0.784, 0.593, 0.946]
    assert list(m4.correlation_axes.round(3)) == [0.955, 0.776, 0.993]
    assert m4.errors.size == m5.errors.size == 1552


def test_period_zero(reproduced) -> None:
    assert reproduced["5"].evaluation.periods["E"].iloc[0] == pytest.approx(118.6, abs=0.05)
    assert reproduced["4"].evaluation.periods["E"].iloc[0] == pytest.approx(53.7, abs=0.05)


def test_table2_matches_digest(tables: PaperTables) -> None:
    t2 = tables.table2
    assert len(t2) == 18
    for (method, index), values in DIGEST_TABLE2.items():
        rows = t2[t2["method"] == method].sort_values("cycle")
        assert list(rows["cycle"]) == list(range(1, 10))
        col = "E_mm" if index == "E" else "C"
        digits = 2 if index == "E" else 3
        ours = [round(float(v), digits) for v in rows[col]]
        assert ours == pytest.approx(values, abs=1e-9), (method, index)


def test_table1_rows(tables: PaperTables) -> None:
    t1 = tables.table1
    assert list(t1["method"]) == ["4", "5"]
    assert list(t1["trial"]) == ["EFE", "EFE"]
    assert list(t1["E_paper"]) == [75.7, 89.2]
    assert list(t1["C_paper"]) == [0.91, 0.77]


def test_all_40_cells_agree_at_printed_precision(tables: PaperTables) -> None:
    assert tables.n_cells == 40
    cols = ["E_agreement", "C_agreement"]
    cells = pd.concat([tables.table1[cols], tables.table2[cols]])
    values = cells.to_numpy().ravel()
    assert values.size == 40
    assert set(values) <= {"rounded", "truncated"}
    assert (values == "rounded").sum() == 36


def test_exactly_four_cells_are_truncated(tables: PaperTables) -> None:
    mism = tables.mismatches
    assert set(mism["agreement"]) == {"truncated"}
    got = {(r.table, r.method, r.row, r.index) for r in mism.itertuples()}
    assert got == {
        ("Table 1", "5", "trial EFE", "E"),
        ("Table 2", "4", "cycle 3", "E"),
        ("Table 2", "4", "cycle 5", "C"),
        ("Table 2", "5", "cycle 9", "C"),
    }
    one = mism.set_index(["table", "method", "row", "index"])
    assert one.loc[("Table 1", "5", "trial EFE", "E"), "paper"] == 89.2
    assert one.loc[("Table 2", "4", "cycle 3", "E"), "ours"] == pytest.approx(98.39, abs=0.005)


def test_sensitivity_improper_alignment(stored_results) -> None:
    """Digest §5.3: forcing the reflection (improper SVD solution) instead."""
    ev = reproduce_stored(stored_results, mode="improper")
    m5, m4 = ev["5"], ev["4"]
    assert not m5.alignment.proper and not m4.alignment.proper
    assert round(m5.evaluation.E, 2) == 94.49
    assert round(m5.evaluation.C, 3) == 0.564
    assert round(m4.evaluation.E, 2) == 82.26
    assert round(m4.evaluation.C, 3) == 0.727
    proper = reproduce_stored(stored_results, mode="proper")
    assert round(proper["5"].evaluation.E, 2) == 89.26
    assert round(proper["4"].evaluation.E, 2) == 75.72


def test_published_tables() -> None:
    t1, t2 = published_table1(), published_table2()
    assert len(t1) == 18 and len(t2) == 54
    assert set(t1["trial"]) == {"EFE", "SFE", "SAA"}
    assert list(t2["cycle"].unique()) == list(range(1, 10))
    assert t2["cycle"].dtype.kind == "i"
    row = t1[(t1["method"] == "3-pure") & (t1["trial"] == "SFE")].iloc[0]
    assert row["E_mm"] == 122.86 and row["E_decimals"] == 2  # printed with 2 decimals
    row = t1[(t1["method"] == "1") & (t1["trial"] == "SAA")].iloc[0]
    assert row["E_mm"] == 66.0 and row["E_decimals"] == 1  # '66.0' keeps its decimal
    row = t1[(t1["method"] == "3-perfect") & (t1["trial"] == "SFE")].iloc[0]
    assert row["C"] == 0.5 and row["C_decimals"] == 2  # '0.50'
    assert set(t1["E_decimals"]) == {1, 2} and set(t1["C_decimals"]) == {2}
    assert set(t2["E_decimals"]) == {1} and set(t2["C_decimals"]) == {2}
    m5 = t2[t2["method"] == "5"].sort_values("cycle")
    assert list(m5["E_mm"]) == [51.3, 44.8, 49.4, 47.7, 59.6, 89.6, 101.3, 97.8, 136.9]


def test_write_four_files_atomically(tables: PaperTables, tmp_path: Path) -> None:
    out = tmp_path / "paper-tables"
    written = tables.write(out)
    names = ["table1.csv", "table1.md", "table2.csv", "table2.md"]
    assert [p.name for p in written] == names
    # no temp files left; the manifest lists what was written
    assert sorted(p.name for p in out.iterdir()) == sorted([*names, "imututorial-manifest.json"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["paper-tables"]
    t1 = pd.read_csv(out / "table1.csv", dtype={"method": str})
    assert list(t1.columns) == [
        "method",
        "trial",
        "E_mm",
        "E_paper",
        "E_agreement",
        "C",
        "C_paper",
        "C_agreement",
        "alignment",
    ]
    assert set(t1["alignment"]) == {"best: proper"}  # the authors' stored results keep "best"
    assert t1["E_mm"].tolist() == pytest.approx(tables.table1["E_mm"].tolist(), rel=1e-12)
    assert t1["E_agreement"].tolist() == ["rounded", "truncated"]
    t2 = pd.read_csv(out / "table2.csv", dtype={"method": str})
    assert len(t2) == 18
    assert t2["C"].tolist() == pytest.approx(tables.table2["C"].tolist(), rel=1e-12)
    md = (out / "table1.md").read_text().splitlines()
    assert md[0] == (
        "| method | trial | E_mm | E_paper | E_agreement | C | C_paper | C_agreement | alignment |"
    )
    assert md[2] == "| 4 | EFE | 75.72 | 75.7 | rounded | 0.908 | 0.91 | rounded | best: proper |"
    assert md[3] == (
        "| 5 | EFE | 89.26 | 89.2 | truncated | 0.774 | 0.77 | rounded | best: proper |"
    )
    md2 = (out / "table2.md").read_text().splitlines()
    assert len(md2) == 2 + 18
    assert "| 5 | 9 | 136.89 | 136.9 | rounded | 0.947 | 0.94 | truncated |" in md2
    # rewriting replaces the files in place, still without leftovers
    tables.write(out)
    assert sorted(p.name for p in out.iterdir()) == sorted([*names, "imututorial-manifest.json"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["paper-tables"]


def test_formatted_without_agreement_keeps_the_values(tables: PaperTables) -> None:
    full, bare = formatted(tables.table1), formatted(tables.table1, agreement=False)
    assert {"E_agreement", "C_agreement"} <= set(full.columns)
    assert not {"E_agreement", "C_agreement"} & set(bare.columns)
    pd.testing.assert_frame_equal(bare, full.drop(columns=["E_agreement", "C_agreement"]))


def test_formatted_keeps_printed_precision(tables: PaperTables) -> None:
    f = formatted(tables.table2)
    assert "E_decimals" not in f.columns
    row = f[(f["method"] == "4") & (f["cycle"] == 9)].iloc[0]
    assert (row["E_mm"], row["E_paper"], row["C"], row["C_paper"]) == (
        "59.00",
        "59.0",
        "0.952",
        "0.95",
    )


def test_side_by_side_methods_as_columns(tables: PaperTables) -> None:
    ours = side_by_side(tables.table2)
    assert list(ours.index) == list(range(1, 10)) and ours.index.name == "cycle"
    assert list(ours.columns) == [("E (mm)", "4"), ("E (mm)", "5"), ("C", "4"), ("C", "5")]
    # digest §5.2 to the shown precision (E 1 decimal, C 3)
    assert ours.loc[3, ("E (mm)", "4")] == "98.4" and ours.loc[9, ("E (mm)", "5")] == "136.9"
    assert ours.loc[1, ("C", "5")] == "0.931" and ours.loc[8, ("C", "5")] == "0.712"
    paper = side_by_side(tables.table2, source="paper")
    assert paper.loc[3, ("E (mm)", "4")] == "98.3"  # as printed (the paper truncated it)
    assert paper.loc[9, ("C", "5")] == "0.94"
    t1 = side_by_side(tables.table1)
    assert list(t1.index) == ["EFE"] and t1.loc["EFE", ("E (mm)", "5")] == "89.3"
    assert side_by_side(tables.table1, "paper").loc["EFE", ("C", "4")] == "0.91"
    with pytest.raises(ConfigurationError, match="source must be"):
        side_by_side(tables.table2, source="twin")
