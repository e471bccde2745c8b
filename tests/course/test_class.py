"""A sample class of three students, built, submitted and graded by one command each.

``s001`` answers everything right; ``s002`` answers the first exercise and copies the second
from ``s001`` (computed with the neighbour's parameters); ``s003`` has an answer cell that
raises, a wrong answer, and a check cell edited to pass. The grades are asserted exactly.
"""

from __future__ import annotations

import csv

import nbformat
import pytest

from imututorial.cli import main
from imututorial.course.catalog import CHAPTERS

CHAPTER = "assessment"  # the cheapest chapter's checks: the class grades in seconds
ROSTER = "id,name\ns001,Ada\ns002,Ben\ns003,Cleo\n"


def _cell(nb, grade_id):
    return next(c for c in nb.cells if c.metadata.get("nbgrader", {}).get("grade_id") == grade_id)


def _answer(nb, check: str, code: str) -> None:
    cell = _cell(nb, f"{check}-answer")
    assert "# your answer here" in cell.source  # the release's empty answer cell
    cell.source = cell.source.replace("# your answer here", code)


def _submit(course, sid: str, answers: dict[str, str], edit_check: str | None = None) -> None:
    nb = nbformat.read(course / "students" / sid / CHAPTER / f"{CHAPTER}.ipynb", as_version=4)
    for check, code in answers.items():
        _answer(nb, check, code)
    if edit_check:
        _cell(nb, f"{edit_check}-check").source = "assert True  # my check now"
    path = course / "submitted" / sid / CHAPTER / f"{CHAPTER}.ipynb"
    path.parent.mkdir(parents=True)
    nbformat.write(nb, path)


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    root = tmp_path_factory.mktemp("class")
    (root / "students.csv").write_text(ROSTER, encoding="utf-8")
    course = root / "course"
    argv = ["course", "build", str(course), "--roster", str(root / "students.csv")]
    assert main([*argv, "--chapters", CHAPTER]) == 0
    right = {e.check: e.solution for e in CHAPTERS[CHAPTER]}
    first, second = (e.check for e in CHAPTERS[CHAPTER])
    copied = f'p = parameters("{CHAPTER}", "s001")["{second}"]  # the neighbour\'s\n'
    _submit(course, "s001", right)
    _submit(course, "s002", {first: right[first], second: copied + right[second]})
    _submit(
        course,
        "s003",
        {first: "E, C = 1 / 0, 1.0", second: "E_before, E_after = 0.0, 0.0"},
        edit_check=second,
    )
    grades = root / "grades" / "grades.csv"
    argv = ["course", "grade", str(course / "submitted"), "-o", str(grades), "--no-progress"]
    assert main([*argv, "--timeout", "60"]) == 0
    with grades.open(newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    return root, course, grades, rows


def test_the_build_writes_nbgraders_layout_and_a_copy_per_student(graded):
    _, course, _, _ = graded
    for part in ("source", "release"):
        assert (course / part / CHAPTER / f"{CHAPTER}.ipynb").is_file()
    assert (course / "solutions" / f"{CHAPTER}.ipynb").is_file()
    assert (course / "nbgrader_config.py").is_file() and (course / "points.csv").is_file()
    source = (course / "source" / CHAPTER / f"{CHAPTER}.ipynb").read_text(encoding="utf-8")
    assert "BEGIN HIDDEN TESTS" in source and "BEGIN SOLUTION" in source
    solutions = (course / "solutions" / f"{CHAPTER}.ipynb").read_text(encoding="utf-8")
    assert "HIDDEN" not in solutions and "grading_student(" not in solutions
    tasks = []
    for sid in ("s001", "s002", "s003"):
        text = (course / "students" / sid / CHAPTER / f"{CHAPTER}.ipynb").read_text("utf-8")
        assert "HIDDEN" not in text and "grading_student(" not in text  # no hidden test
        assert "BEGIN SOLUTION" not in text and "evaluate(x" not in text  # no solution
        assert f'STUDENT = \\"{sid}\\"' in text
        nb = nbformat.read(course / "students" / sid / CHAPTER / f"{CHAPTER}.ipynb", 4)
        tasks.append([c.source for c in nb.cells if c.cell_type == "markdown"])
    assert tasks[0] != tasks[1] != tasks[2]  # each student's parameters shown in the tasks


def test_the_sample_class_grades(graded):
    _, _, _, rows = graded
    got = {(r["student"], r["check"]): float(r["score"]) for r in rows}
    first, second = (e.check for e in CHAPTERS[CHAPTER])
    assert got == {
        ("s001", first): 3.0,
        ("s001", second): 3.0,
        ("s002", first): 3.0,
        ("s002", second): 0.0,
        ("s003", first): 0.0,
        ("s003", second): 0.0,
    }
    assert {r["max_score"] for r in rows} == {"3"}
    notes = {(r["student"], r["check"]): r["note"] for r in rows}
    assert notes[("s001", first)] == notes[("s001", second)] == "passed"
    # the check's own verdict on a copied answer: how far off, never the expected value
    assert "too high" in notes[("s002", second)] or "too low" in notes[("s002", second)]
    assert notes[("s003", first)].startswith("the answer cell raised ZeroDivisionError")
    assert "edited" in notes[("s003", second)]


def test_each_student_has_one_feedback_page_and_no_absolute_path_leaks(graded):
    root, _, grades, rows = graded
    feedback = grades.parent / "feedback"
    for sid in ("s001", "s002", "s003"):
        page = (feedback / f"{sid}.html").read_text(encoding="utf-8")
        total = sum(float(r["score"]) for r in rows if r["student"] == sid)
        assert f"Total: {total:g} / 6 points." in page
        assert (feedback / sid / f"{CHAPTER}.html").is_file()  # nbgrader's feedback
    text = grades.read_text(encoding="utf-8")
    assert str(root) not in text and "/tmp" not in text
