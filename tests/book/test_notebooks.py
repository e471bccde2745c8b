"""Execute every chapter of the book and check what it reports.

The chapters are MyST text notebooks listed in ``_toc.yml``. ``make test`` builds the book
strictly first; the build executes every chapter once and leaves the executed notebooks (and
the values they glued) in ``_build/jupyter_execute/``. These tests read those executions when
they are newer than every input of the chapter (the chapter, ``_config.yml``, the package and
``data/``); otherwise (``pytest`` alone, or after an edit) they execute the chapter here with
nbclient in ``book/``, as the build does. The reproduction chapter must regenerate the paper's
tables from the authors' stored results; without the data it must say so and still run (that
variant always executes here, with the data hidden).
"""

from __future__ import annotations

import functools
import json
import os
import re
from pathlib import Path

import jupytext
import nbformat
import pandas as pd
import pytest
from nbclient import NotebookClient

from imututorial.booktools.execute import chapters
from imututorial.evaluation.experiment import PaperTables, reproduce_stored
from imututorial.io import datasets
from imututorial.io.results import read_stored_results
from tests.conftest import ROOT

pytestmark = pytest.mark.notebooks

BOOK = ROOT / "book"
#: Where Jupyter Book 1 (myst-nb) writes the notebooks it executed: ``<docname>.ipynb`` and the
#: glued values as ``<docname>.glue.json``.
BUILD_EXECUTED = ROOT / "_build" / "jupyter_execute"


CHAPTERS = chapters(ROOT)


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


def _inputs_mtime(path: Path) -> float:
    """The newest modification time of what a chapter's execution depends on."""
    inputs = [path, ROOT / "_config.yml", *(ROOT / "imututorial").rglob("*.py")]
    inputs += [p for p in (ROOT / "data").iterdir() if p.is_file()]
    return max(p.stat().st_mtime for p in inputs)


def built_execution(path: Path) -> tuple[nbformat.NotebookNode, dict[str, str]] | None:
    """The book build's execution of chapter ``path`` and its glued values, if still fresh.

    ``None`` when the build has not executed the chapter, or when an input of the chapter is
    newer than the executed notebook (a stale build is never reused).
    """
    ipynb = BUILD_EXECUTED / path.relative_to(ROOT).with_suffix(".ipynb")
    if not ipynb.is_file() or ipynb.stat().st_mtime <= _inputs_mtime(path):
        return None
    nb = nbformat.read(ipynb, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code" and c.source.strip()]
    if any(c.get("execution_count") is None for c in code):
        return None  # written but not executed (myst-nb's cache mode, before its restore)
    glue_file = ipynb.with_name(ipynb.stem + ".glue.json")
    values = {}
    if glue_file.is_file():
        # myst-nb moves the glued outputs out of the notebook into this file (MIME prefix removed)
        for name, output in json.loads(glue_file.read_text()).items():
            values[name] = output["data"]["text/plain"].strip("'\"")
    return nb, values


@functools.cache
def executed(path: Path) -> tuple[nbformat.NotebookNode, dict[str, str]]:
    """Chapter ``path`` executed once per session: the build's execution, else run here."""
    reused = built_execution(path)
    if reused is not None:
        return reused
    nb = execute(path)
    return nb, glued(nb)


def _absolute_paths(nb: nbformat.NotebookNode) -> list[str]:
    """Output lines that show where the checkout lives on the build machine (its parent folder).

    Chapters print file names and folders relative to the book instead.
    """
    if len(ROOT.parent.parts) < 2:  # a checkout at /repo: nothing specific to look for
        return []
    return [line for line in _output_text(nb).splitlines() if str(ROOT.parent) + os.sep in line]


def _output_text(nb: nbformat.NotebookNode) -> str:
    """Every text output of ``nb`` (streams and text/* data), one after the other."""
    parts = []
    for cell in nb.cells:
        for o in cell.get("outputs", []):
            parts.append(o.get("text", ""))
            parts += [v for k, v in o.get("data", {}).items() if k.startswith("text/")]
    return "\n".join(p for p in parts if isinstance(p, str))


def _errors(nb: nbformat.NotebookNode) -> list[str]:
    return [
        f"{o.get('ename')}: {o.get('evalue')}"
        for c in nb.cells
        for o in c.get("outputs", [])
        if o.get("output_type") == "error"
    ]


def test_a_fresh_build_is_reused_and_a_stale_one_is_not(tmp_path: Path, monkeypatch):
    monkeypatch.setitem(globals(), "BUILD_EXECUTED", tmp_path)
    chapter = BOOK / "conventions.md"
    ipynb = tmp_path / "book" / "conventions.ipynb"
    ipynb.parent.mkdir()
    cell = nbformat.v4.new_code_cell("1", execution_count=1)
    nbformat.write(nbformat.v4.new_notebook(cells=[cell]), ipynb)
    glue = {"x": {"output_type": "display_data", "data": {"text/plain": "'1.5'"}, "metadata": {}}}
    ipynb.with_name("conventions.glue.json").write_text(json.dumps(glue))
    newest = _inputs_mtime(chapter)
    os.utime(ipynb, (newest - 1, newest - 1))  # built before an input changed
    assert built_execution(chapter) is None
    os.utime(ipynb, (newest + 1, newest + 1))
    nb, values = built_execution(chapter)
    assert values == {"x": "1.5"} and nb.cells[0].source == "1"
    assert built_execution(BOOK / "glossary.md") is None  # not built
    cell.execution_count = None  # written, never executed: not a build's execution
    nbformat.write(nbformat.v4.new_notebook(cells=[cell]), ipynb)
    os.utime(ipynb, (newest + 1, newest + 1))
    assert built_execution(chapter) is None


def test_every_toc_entry_exists_and_chapters_found():
    # chapters() refuses a table of contents with a missing file (tests/book/test_execute.py)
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
    nb, _ = executed(path)
    assert not _errors(nb), f"{path.name}: {_errors(nb)}"
    code = [c for c in nb.cells if c.cell_type == "code" and c.source.strip()]
    n_code, n_run = len(code), sum(bool(c.get("execution_count")) for c in code)
    assert n_run == n_code, f"{path.name}: {n_run} of {n_code} code cells executed"
    assert not _absolute_paths(nb), f"{path.name} prints absolute paths: {_absolute_paths(nb)}"


@pytest.fixture(scope="module")
def results_path() -> Path:
    path = datasets.find("model_res_290715_1314.mat")
    if path is None:
        pytest.skip("model_res_290715_1314.mat not available (imututorial fetch, or ../shared)")
    return path


def test_reproduction_chapter_regenerates_the_tables(results_path: Path):
    nb, values = executed(BOOK / "paper-numbers.md")
    assert not _absolute_paths(nb), _absolute_paths(nb)
    # the file read is named, with its folder relative to the book
    assert f"read {results_path.name} from " in _output_text(nb)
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


#: The chapters that read BROAD, with the trials each needs (as :data:`datasets.BOOK_NEEDS`).
BROAD_CHAPTERS = {
    need.sections[0].split(":")[0]: need.trials
    for need in datasets.BOOK_NEEDS
    if need.name == "broad"
}


@pytest.mark.parametrize(
    "stem", ["method1-kf-quest", "method2-quaternion-ekf", "method3-complementary"]
)
def test_broad_sections_run_when_broad_is_available(stem: str):
    """Wherever the look-up finds BROAD (in CI: the cache, filled from ../shared by
    `make data-from-shared`, with the fallback to ../shared switched off), the chapters' BROAD
    sections run: the book tested is the book a reader with the fetched trials gets."""
    label = {"method1-kf-quest": "Method 1", "method2-quaternion-ekf": "Method 2"}.get(
        stem, "Method 3"
    )
    trials = BROAD_CHAPTERS[label]
    if datasets.find("broad", trials=trials) is None:
        pytest.skip(datasets.explain_missing("broad", trials=trials))
    nb, values = executed(BOOK / f"{stem}.md")
    text = _output_text(nb)
    # the look-up's message when BROAD is missing (datasets.explain_missing)
    assert "BROAD (trials" not in text, f"{stem}: its BROAD section was skipped"
    broad_values = {k: v for k, v in values.items() if k.startswith("broad_")}
    assert broad_values and "n/a" not in broad_values.values(), broad_values
