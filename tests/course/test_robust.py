"""Grading goes on whatever a submission does: a loop, a deleted check cell, a file that is not
a notebook, a chapter not handed in (each costs its part, with a line that says why)."""

from __future__ import annotations

import csv

import nbformat
import pytest

from imututorial.cli import main
from imututorial.course.catalog import CHAPTERS

CHAPTER = "assessment"


@pytest.mark.slow  # a loop waits out the cell timeout
def test_a_loop_a_deleted_check_and_a_broken_file_cost_their_parts(tmp_path):
    (tmp_path / "students.csv").write_text("id\nloop\ndeleted\nbroken\nabsent\n", "utf-8")
    course = tmp_path / "course"
    argv = ["course", "build", str(course), "--roster", str(tmp_path / "students.csv")]
    assert main([*argv, "--chapters", CHAPTER]) == 0
    first, second = CHAPTERS[CHAPTER]
    for sid in ("loop", "deleted", "broken"):
        nb = nbformat.read(course / "students" / sid / CHAPTER / f"{CHAPTER}.ipynb", 4)
        keep = []
        for cell in nb.cells:
            gid = cell.metadata.get("nbgrader", {}).get("grade_id", "")
            if gid == f"{first.check}-answer":
                code = "while True:\n    pass" if sid == "loop" else first.solution
                cell.source = cell.source.replace("# your answer here", code)
            if gid == f"{second.check}-answer":
                cell.source = cell.source.replace("# your answer here", second.solution)
            if not (sid == "deleted" and gid == f"{first.check}-check"):
                keep.append(cell)
        nb.cells = keep
        path = course / "submitted" / sid / CHAPTER / f"{CHAPTER}.ipynb"
        path.parent.mkdir(parents=True)
        if sid == "broken":
            path.write_text("not a notebook", encoding="utf-8")
        else:
            nbformat.write(nb, path)
    (course / "submitted" / "absent").mkdir()
    grades = tmp_path / "grades.csv"
    argv = ["course", "grade", str(course / "submitted"), "-o", str(grades), "--no-progress"]
    assert main([*argv, "--timeout", "20"]) == 0
    with grades.open(newline="", encoding="utf-8") as f:
        rows = {
            (r["student"], r["check"]): (float(r["score"]), r["note"]) for r in csv.DictReader(f)
        }
    assert rows[("loop", first.check)] == (
        0.0,
        "the answer cell ran longer than 20 s and was stopped",
    )
    assert rows[("loop", second.check)] == (3.0, "passed")
    assert (
        rows[("deleted", first.check)][0] == 0.0 and "deleted" in rows[("deleted", first.check)][1]
    )
    assert rows[("deleted", second.check)] == (3.0, "passed")
    for check in (first.check, second.check):
        assert rows[("broken", check)][0] == 0.0
        assert "not a readable notebook" in rows[("broken", check)][1]
        assert rows[("absent", check)] == (0.0, f"{CHAPTER}/{CHAPTER}.ipynb was not submitted")
