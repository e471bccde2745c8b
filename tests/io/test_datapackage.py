"""The committed data files (``data/*.csv``) are plain CSV, described by ``data/datapackage.json``.

Every file is validated against its Table Schema with ``frictionless`` (types, constraints,
header); the csv module reads the header as the first row; the loaders read the columns the
sidecar describes; a file with a ``#`` comment line or a wrong value fails validation.
"""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import frictionless
import pytest

from imututorial.errors import DataFormatError
from imututorial.io import paper, survey

DATA = paper.data_dir()
PACKAGE = DATA / paper.DATAPACKAGE_FILE
CSV_FILES = sorted(p.name for p in DATA.glob("*.csv"))


def _resources() -> dict[str, dict]:
    return {r["path"]: r for r in json.loads(PACKAGE.read_text(encoding="utf-8"))["resources"]}


def _errors(report: frictionless.Report) -> list:
    return report.flatten(["taskNumber", "rowNumber", "fieldName", "type", "note"])


def test_every_csv_file_is_a_resource_and_every_resource_a_file() -> None:
    assert CSV_FILES == sorted(_resources())
    assert set(CSV_FILES) >= {"paper_table1.csv", "paper_table2.csv", survey.TABLE_A1_FILE}


def test_datapackage_validates() -> None:
    report = frictionless.validate(str(PACKAGE))
    assert report.valid, _errors(report)
    assert len(report.tasks) == len(CSV_FILES)


def test_package_metadata_names_source_licence_units() -> None:
    package = json.loads(PACKAGE.read_text(encoding="utf-8"))
    assert package["licenses"] and package["sources"]
    for resource in package["resources"]:
        assert "10.3390/s17061257" in resource["sources"][0]["path"]
        assert resource["profile"] == "tabular-data-resource"
        assert resource["schema"]["missingValues"] == [""]
        for field in resource["schema"]["fields"]:
            assert field["type"] in ("string", "integer", "number") and field["description"]
            if field["name"] == "E_mm":
                assert field["unit"] == "mm"


@pytest.mark.parametrize("name", CSV_FILES)
def test_csv_module_reads_the_header_first(name: str) -> None:
    with (DATA / name).open(newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    fields = [f["name"] for f in _resources()[name]["schema"]["fields"]]
    assert rows[0] == fields
    assert not any(row and row[0].lstrip().startswith("#") for row in rows)
    assert all(len(row) == len(fields) for row in rows)


def test_loaders_read_the_described_columns() -> None:
    res = _resources()
    names = {path: [f["name"] for f in r["schema"]["fields"]] for path, r in res.items()}
    assert names[survey.TABLE_A1_FILE] == list(survey.A1_COLUMNS)
    assert names[survey.TABLE_A2_FILE] == list(survey.A2_COLUMNS)
    t1, t2 = paper.published_table1(), paper.published_table2()
    assert list(t1.columns[:4]) == names["paper_table1.csv"]
    assert list(t2.columns[:4]) == names["paper_table2.csv"]
    assert (len(t1), len(t2)) == (18, 54)
    assert len(survey.load_table_a1()) == 70 and len(survey.load_table_a2()) == 77
    meanings = paper.field_descriptions("paper_table1.csv")
    assert "Eq. 50" in meanings["E_mm"] and "Unit: mm." in meanings["E_mm"]
    with pytest.raises(DataFormatError, match=r"no resource for nothing\.csv"):
        paper.field_descriptions("nothing.csv")


@pytest.fixture
def copy_of_data(tmp_path: Path) -> Path:
    out = tmp_path / "data"
    shutil.copytree(DATA, out)
    return out


def test_a_comment_line_fails_validation(copy_of_data: Path) -> None:
    path = copy_of_data / "paper_table1.csv"
    path.write_text("# Table 1\n" + path.read_text(encoding="utf-8"), encoding="utf-8")
    report = frictionless.validate(str(copy_of_data / paper.DATAPACKAGE_FILE))
    assert not report.valid
    assert {"incorrect-label", "missing-label"} <= {e[3] for e in _errors(report)}


def test_a_wrong_value_fails_validation_and_loading(copy_of_data: Path, monkeypatch) -> None:
    path = copy_of_data / "paper_table2.csv"
    text = path.read_text(encoding="utf-8")
    path.write_text(text.replace("\n1,9,23.6,", "\n1,10,23.6,"), encoding="utf-8")
    report = frictionless.validate(str(copy_of_data / paper.DATAPACKAGE_FILE))
    assert [(e[2], e[3]) for e in _errors(report)] == [("cycle", "constraint-error")]
    path.write_text(text.replace("\n1,9,23.6,", "\n1,9,n/a,"), encoding="utf-8")
    monkeypatch.setattr(paper, "data_dir", lambda: copy_of_data)
    with pytest.raises(DataFormatError, match="row 9: expected a number") as info:
        paper.published_table2()
    assert info.value.field == "E_mm" and info.value.path == path
