"""Execute every chapter of the book and check what it reports.

The chapters are MyST text notebooks listed in ``_toc.yml``; each is executed with nbclient in
``book/`` (as the book build does). The reproduction chapter must regenerate the paper's
tables from the authors' stored results; without the data it must say so and still run.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import jupytext
import nbformat
import pandas as pd
import pytest
import yaml
from nbclient import NotebookClient

from imututorial import datasets
from imututorial.experiment import PaperTables, reproduce_stored
from imututorial.results import read_stored_results

pytestmark = pytest.mark.notebooks

ROOT = Path(__file__).resolve().parents[1]
BOOK = ROOT / "book"


def _toc_files() -> list[Path]:
    toc = yaml.safe_load((ROOT / "_toc.yml").read_text())
    files = [toc["root"]]
    for part in toc.get("parts", []):
        files += [c["file"] for c in part["chapters"]]
    return [ROOT / f"{f}.md" for f in files]


def _is_notebook(path: Path) -> bool:
    return "kernelspec:" in path.read_text().split("\n---", 2)[0]


CHAPTERS = [p for p in _toc_files() if _is_notebook(p)]


def execute(path: Path, env: dict[str, str] | None = None) -> nbformat.NotebookNode:
    nb = jupytext.read(path)
    old = os.environ.copy()
    os.environ.update(env or {})
    try:
        NotebookClient(
            nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(BOOK)}}
        ).execute()
    finally:
        os.environ.clear()
        os.environ.update(old)
    return nb


def glued(nb: nbformat.NotebookNode) -> dict[str, str]:
    """The values a notebook glued into its prose (myst-nb's scrapbook outputs)."""
    out = {}
    for cell in nb.cells:
        for o in cell.get("outputs", []):
            book = o.get("metadata", {}).get("scrapbook", {})
            if "name" in book:
                text = o["data"][book.get("mime_prefix", "") + "text/plain"]
                out[book["name"]] = text.strip("'\"")
    return out


def test_every_toc_entry_exists_and_chapters_found():
    assert all(p.is_file() for p in _toc_files())
    assert {p.name for p in CHAPTERS} >= {"conventions.md", "paper-numbers.md"}


@pytest.mark.parametrize("path", CHAPTERS, ids=lambda p: p.stem)
def test_chapter_follows_template(path: Path):
    text = path.read_text()
    headings = re.findall(r"^## (.+)$", text, flags=re.M)
    for required in ("Overview", "Prerequisites", "Imports", "Summary", "Exercises", "References"):
        assert required in headings, f"{path.name} lacks the section '## {required}'"
    assert headings[:3] == ["Overview", "Prerequisites", "Imports"]
    assert headings[-3:] == ["Summary", "Exercises", "References"]


@pytest.mark.parametrize(
    "path", [p for p in CHAPTERS if p.name != "paper-numbers.md"], ids=lambda p: p.stem
)
def test_chapter_executes(path: Path):
    execute(path)


@pytest.fixture(scope="module")
def results_path() -> Path:
    path = datasets.find("model_res_290715_1314.mat")
    if path is None:
        pytest.skip("model_res_290715_1314.mat not available (imututorial fetch, or ../shared)")
    return path


def test_reproduction_chapter_regenerates_the_tables(results_path: Path):
    nb = execute(BOOK / "paper-numbers.md")
    values = glued(nb)
    # the prose quotes the regenerated whole-trial indices...
    assert values["m4_E"] == "75.72" and values["m4_C"] == "0.908"
    assert values["m5_E"] == "89.26" and values["m5_C"] == "0.774"
    # ...beside the paper's printed values; the headline counts the cells that *round* to the
    # printed value, the truncation hypothesis is counted apart
    assert (values["m4_E_paper"], values["m4_C_paper"]) == ("75.7", "0.91")
    assert (values["m5_E_paper"], values["m5_C_paper"]) == ("89.2", "0.77")
    assert values["n_cells"] == "40" and values["n_rounded"] == "36"
    assert values["n_not_rounded"] == "4"
    assert values["n_differs"] == "0" and values["n_truncated"] == "4"
    # the tables the chapter wrote equal the library's, computed here independently
    expected = PaperTables.from_evaluations(reproduce_stored(read_stored_results(results_path)))
    out = BOOK / "_generated" / "paper-tables"
    for name in ("table1", "table2"):
        ours = pd.read_csv(out / f"{name}.csv", dtype={"method": str})
        exp = expected.__getattribute__(name).drop(columns=["E_decimals", "C_decimals"])
        pd.testing.assert_frame_equal(ours, exp.reset_index(drop=True), check_dtype=False)
        assert set(ours["E_agreement"]) | set(ours["C_agreement"]) <= {"rounded", "truncated"}
    t2 = pd.read_csv(out / "table2.csv", dtype={"method": str}).set_index(["method", "cycle"])
    assert t2.loc[("4", 3), "E_mm"] == pytest.approx(98.39, abs=0.005)
    assert t2.loc[("5", 9), "E_mm"] == pytest.approx(136.89, abs=0.005)
    assert (BOOK / "_generated" / "paper-numbers.rrd").stat().st_size > 10_000


def test_reproduction_chapter_without_data_says_so(tmp_path: Path):
    nb = execute(
        BOOK / "paper-numbers.md",
        env={"IMUTUTORIAL_DATA": str(tmp_path), "IMUTUTORIAL_REFERENCE_DATA": ""},
    )
    text = "".join(o.get("text", "") for c in nb.cells for o in c.get("outputs", []))
    assert "is not available on this machine" in text
    assert glued(nb)["m4_E"] == "n/a"
