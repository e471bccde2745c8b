"""What a reader takes from a page (imututorial.booktools.reader) and the tables' helper
(imututorial.booktools.tables), without building the book."""

from __future__ import annotations

import nbformat
import pandas as pd

from imututorial.booktools.reader import palette_meta, write_notebook
from imututorial.booktools.tables import reader_table
from imututorial.viz.palette import SERIES
from tests.conftest import ROOT


def test_a_chapter_is_written_as_a_valid_notebook(tmp_path):
    source = ROOT / "book" / "conventions.md"
    target = write_notebook(source, tmp_path / "out" / "conventions.ipynb")
    notebook = nbformat.read(target, as_version=4)
    nbformat.validate(notebook)
    code = [c.source for c in notebook.cells if c.cell_type == "code"]
    assert code and all(c.strip() for c in code)
    assert code[0] in source.read_text(encoding="utf-8")
    assert not any(c.get("outputs") for c in notebook.cells if c.cell_type == "code")


def test_the_page_carries_every_series_colour():
    tag = palette_meta()
    assert 'name="imututorial-palette"' in tag
    for key, colour in SERIES.items():
        assert f"{key}:{colour}" in tag


def test_reader_table_names_columns_with_units_and_rounds_by_unit():
    df = pd.DataFrame(
        {"E_mm": [22.6149], "C": [0.912345], "E_truth_mm": [8.04], "spread (°)": [1.2345]},
        index=pd.Index(["L_EF"], name="run"),
    )
    shown = reader_table(df, index={"run": "run of Table 1"})
    assert list(shown.columns) == ["E (mm)", "C", "E vs the true wrist (mm)", "spread (°)"]
    assert shown.iloc[0].tolist() == [22.6, 0.912, 8.0, 1.2]
    assert shown.index.names == ["run of Table 1"]
    assert df.columns[0] == "E_mm"  # the input is left as it was
