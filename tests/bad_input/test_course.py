"""Bad input to ``imututorial course build`` and ``grade``: one line, exit 2, nothing written."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from tests.bad_input.harness import Snapshot, run_cli

ROSTERS = {
    "no id column": ("name\nAda\n", ["students.csv", "column 'id'"]),
    "a duplicate id": ("id\ns1\ns1\n", ["students.csv", "line 3, column id", "twice"]),
    "an id that is no folder name": ("id\na/b\n", ["students.csv", "line 2, column id", "'a/b'"]),
    "no student": ("id\n", ["students.csv", "no student"]),
}


@pytest.mark.parametrize("case", sorted(ROSTERS))
def test_build_a_bad_roster(tmp_path: Path, case: str) -> None:
    text, contains = ROSTERS[case]
    (tmp_path / "students.csv").write_text(text, encoding="utf-8")
    snap = Snapshot(tmp_path)
    result = run_cli(["course", "build", "out", "--roster", "students.csv"], cwd=tmp_path)
    result.assert_error(contains=contains)
    snap.assert_unchanged()
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "argv, contains",
    [
        (["--roster", "missing.csv"], ["missing.csv", "no such roster"]),
        (["--chapters", "assessment,method9"], ["--chapters", "method9"]),
        (["--timeout", "0"], ["--timeout", "positive"]),
    ],
    ids=["missing roster", "unknown chapter", "zero timeout"],
)
def test_build_bad_options(tmp_path: Path, argv: list[str], contains: list[str]) -> None:
    snap = Snapshot(tmp_path)
    result = run_cli(["course", "build", "out", *argv], cwd=tmp_path)
    result.assert_error(contains=contains)
    snap.assert_unchanged()
    assert not (tmp_path / "out").exists()


def test_build_never_writes_into_a_folder_with_files(tmp_path: Path) -> None:
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "mine.txt").write_text("keep", encoding="utf-8")
    snap = Snapshot(tmp_path)
    result = run_cli(["course", "build", "out"], cwd=tmp_path)
    result.assert_error(contains=["out", "empty"])
    snap.assert_unchanged()


def _course(root: Path) -> None:
    """A course folder's shape (grade checks it before any work)."""
    for part in ("source", "release"):
        path = root / "course" / part / "assessment" / "assessment.ipynb"
        path.parent.mkdir(parents=True)
        path.write_text("{}", encoding="utf-8")
    (root / "course" / "submitted" / "s1").mkdir(parents=True)


@pytest.mark.parametrize(
    "argv, contains",
    [
        (["missing"], ["missing", "no such folder"]),
        (["course/submitted", "--course", "elsewhere"], ["elsewhere", "--course"]),
        (["course/submitted/s1"], ["--course"]),
        (["course/submitted", "--timeout", "0"], ["--timeout", "positive"]),
        (["course/submitted", "-o", "grades.csv"], ["grades.csv", "--overwrite"]),
    ],
    ids=["no submissions", "no course", "not a course", "zero timeout", "csv exists"],
)
def test_grade_bad_input(tmp_path: Path, argv: list[str], contains: list[str]) -> None:
    _course(tmp_path)
    (tmp_path / "grades.csv").write_text("mine", encoding="utf-8")
    if "-o" not in argv:
        argv = [*argv, "-o", "out/grades.csv"]
    snap = Snapshot(tmp_path)
    result = run_cli(["course", "grade", *argv, "--no-progress"], cwd=tmp_path)
    result.assert_error(contains=contains)
    snap.assert_unchanged()
    assert not (tmp_path / "out").exists()


def test_grade_a_folder_without_students(tmp_path: Path) -> None:
    _course(tmp_path)
    (tmp_path / "course" / "submitted" / "s1").rmdir()
    snap = Snapshot(tmp_path)
    result = run_cli(["course", "grade", "course/submitted", "-o", "out/g.csv"], cwd=tmp_path)
    result.assert_error(contains=["submitted", "found none"])
    snap.assert_unchanged()


@pytest.mark.parametrize("command", ["build", "grade"])
def test_without_nbgrader_one_line_before_any_work(tmp_path: Path, monkeypatch, command) -> None:
    _course(tmp_path)
    monkeypatch.setitem(sys.modules, "nbgrader.apps", None)  # as if not installed
    snap = Snapshot(tmp_path)
    argv = (
        ["build", "out"] if command == "build" else ["grade", "course/submitted", "-o", "out/g.csv"]
    )
    result = run_cli(["course", *argv], cwd=tmp_path)
    result.assert_error(contains=["nbgrader", "environment.lock"])
    snap.assert_unchanged()
    assert not (tmp_path / "out").exists()
