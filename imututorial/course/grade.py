"""``grade``: autograde a folder of submissions with nbgrader, offline, one line per exercise.

The submissions are in nbgrader's layout, ``SUBMISSIONS/ID/CHAPTER/CHAPTER.ipynb``, and the
course folder (``imututorial course build``) holds the sources and the gradebook. The grading
runs in a temporary copy of the course, so neither the course nor the submissions change; the
grades are one CSV row per student and exercise (``student, chapter, exercise, check, score,
max_score, note``), and each student gets one feedback page ``feedback/ID.html`` beside the CSV
(with nbgrader's feedback of each notebook in ``feedback/ID/``).

Nothing a submission does stops the run: a cell that raises or runs past the timeout (it is
interrupted) costs the parts that need it; a check cell that was edited or deleted is put back
for the grading and its part scores 0; a file that is not a notebook, or a chapter not
submitted, scores 0 with a line that says so.
"""

from __future__ import annotations

import csv
import html
import os
import re
import shutil
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

from imututorial.course.build import nbgrader_api, nbgrader_session, require_nbgrader
from imututorial.course.catalog import CHAPTERS, points
from imututorial.course.variation import GRADING_STUDENT
from imututorial.errors import ConfigurationError, DataNotFoundError

__all__ = ["Grade", "grade"]

_ANSI = re.compile(r"\x1b\[[0-9;]*m")


@dataclass(frozen=True)
class Grade:
    """The grade of one exercise of one student."""

    student: str
    chapter: str
    exercise: int
    check: str
    score: float
    max_score: float
    note: str


def _check_cells(nb) -> dict[str, object]:
    return {
        c.metadata["nbgrader"]["grade_id"]: c
        for c in nb.cells
        if c.get("metadata", {}).get("nbgrader", {}).get("grade")
    }


def _repair(submitted, release) -> set[str]:
    """Put the release's check cells back into ``submitted``; the ids of those that differed."""
    wanted = _check_cells(release)
    found = _check_cells(submitted)
    tampered = set()
    for gid, cell in wanted.items():
        mine = found.get(gid)
        if mine is None:
            tampered.add(gid)
            answer = gid.replace("-check", "-answer")
            at = next(
                (
                    i + 1
                    for i, c in enumerate(submitted.cells)
                    if c.get("metadata", {}).get("nbgrader", {}).get("grade_id") == answer
                ),
                len(submitted.cells),
            )
            submitted.cells.insert(at, cell)
        elif mine.source.strip() != cell.source.strip():
            tampered.add(gid)
            mine.source = cell.source
    return tampered


def _error_line(cell) -> str | None:
    for out in cell.get("outputs", []):
        if out.get("output_type") == "error":
            value = _ANSI.sub("", str(out.get("evalue", ""))).strip().splitlines()
            return f"{out.get('ename', 'Error')}: {value[0] if value else ''}".rstrip(": ")
    return None


def _stopped(line: str | None) -> bool:
    return bool(line) and ("CellTimeoutError" in line or "KeyboardInterrupt" in line)


def _note(autograded, check: str, timeout: int) -> str:
    cells = {c.get("metadata", {}).get("nbgrader", {}).get("grade_id"): c for c in autograded.cells}
    setup = _error_line(cells.get("setup", {}))
    if setup:
        return f"the setup cell raised {setup} (was it run unchanged?)"
    answer = _error_line(cells.get(f"{check}-answer", {}))
    if _stopped(answer):
        return f"the answer cell ran longer than {timeout} s and was stopped"
    if answer:
        return f"the answer cell raised {answer}"
    test = _error_line(cells.get(f"{check}-check", {}))
    if _stopped(test):
        return f"the check ran longer than {timeout} s and was stopped"
    if test and test.startswith("NameError"):
        return f"an answer variable is not defined ({test})"
    return test or "the check failed"


def _failure(result: dict) -> str:
    """The most telling line of a failed nbgrader step (its log's last error, else the trace)."""
    lines = [_ANSI.sub("", x).strip() for x in (result.get("log") or "").splitlines()]
    errors = [x for x in lines if x.startswith("[ERROR]") and "see the the above" not in x]
    trace = [x for x in (result.get("error") or "").strip().splitlines() if x.strip()]
    return (errors[-1].removeprefix("[ERROR]").strip() if errors else "") or (
        trace[-1].strip() if trace else "nbgrader failed"
    )


def _score(work: Path, chapter: str, sid: str, gid: str) -> float:
    from nbgrader.api import Gradebook

    with Gradebook(f"sqlite:///{work / 'gradebook.db'}", "imututorial") as gb:
        return float(gb.find_grade(gid, chapter, chapter, sid).score or 0.0)


def _grade_one(api, work: Path, course: Path, sub: Path, sid: str, chapter: str, timeout: int):
    """Grade one notebook; ``(check → (score, note))`` and the feedback HTML, or None."""
    import nbformat

    release = nbformat.read(course / "release" / chapter / f"{chapter}.ipynb", as_version=4)
    path = sub / sid / chapter / f"{chapter}.ipynb"
    checks = [e.check for e in CHAPTERS[chapter]]
    if not path.is_file():
        return {c: (0.0, f"{chapter}/{chapter}.ipynb was not submitted") for c in checks}, None
    try:
        submitted = nbformat.read(path, as_version=4)
        nbformat.validate(submitted)
    except Exception as exc:  # any unreadable file scores 0, the run goes on
        line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        return {c: (0.0, f"{path.name} is not a readable notebook ({line})") for c in checks}, None
    tampered = _repair(submitted, release)
    target = work / "submitted" / sid / chapter / f"{chapter}.ipynb"
    target.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(submitted, target)
    os.environ[GRADING_STUDENT] = sid
    try:
        result = api.autograde(chapter, sid, force=True, create=True)
        if not result["success"]:  # once more: a kernel that died or started too slowly
            result = api.autograde(chapter, sid, force=True, create=True)
    finally:
        os.environ.pop(GRADING_STUDENT, None)
    if not result["success"]:
        why = _failure(result)
        return {c: (0.0, f"the notebook could not be graded ({why})") for c in checks}, None
    autograded = nbformat.read(work / "autograded" / sid / chapter / f"{chapter}.ipynb", 4)
    out = {}
    for c in checks:
        gid = f"{c}-check"
        if gid in tampered:
            out[c] = (
                0.0,
                "the check cell was edited or deleted: it was put back, this part scores 0",
            )
            continue
        score = _score(work, chapter, sid, gid)
        out[c] = (score, "passed" if score > 0 else _note(autograded, c, timeout))
    api.generate_feedback(chapter, sid, force=True)
    page = work / "feedback" / sid / chapter / f"{chapter}.html"
    return out, page if page.is_file() else None


def _course_timeout(course: Path) -> int:
    config = course / "nbgrader_config.py"
    if not config.is_file():
        return 60
    found = re.search(r"^c\.Execute\.timeout = (\d+)$", config.read_text("utf-8"), re.M)
    return int(found.group(1)) if found else 60


def _prepare(submissions: Path, csv_path: Path, course: Path | None, timeout, overwrite: bool):
    if not submissions.is_dir():
        raise DataNotFoundError(f"{submissions}: no such folder of submissions")
    course = course if course is not None else submissions.resolve().parent
    chapters = [
        c
        for c in CHAPTERS
        if all((course / d / c / f"{c}.ipynb").is_file() for d in ("source", "release"))
    ]
    if not chapters:
        raise DataNotFoundError(
            f"{course}: expected a course folder (imututorial course build) with source/CHAPTER/"
            "CHAPTER.ipynb and release/CHAPTER/CHAPTER.ipynb; give it with --course"
        )
    students = sorted(
        p.name for p in submissions.iterdir() if p.is_dir() and not p.name.startswith(".")
    )  # not .ipynb_checkpoints
    if not students:
        raise DataNotFoundError(
            f"{submissions}: expected one folder per student (ID/CHAPTER/CHAPTER.ipynb), found none"
        )
    require_nbgrader()
    if timeout is None:
        timeout = _course_timeout(course)
    if timeout <= 0:
        raise ConfigurationError(f"--timeout: expected a positive number of seconds, got {timeout}")
    feedback = csv_path.parent / "feedback"
    if not overwrite:
        if csv_path.exists():
            raise ConfigurationError(f"{csv_path}: exists already (give --overwrite to replace it)")
        if feedback.exists() and any(feedback.iterdir()):
            raise ConfigurationError(f"{feedback}: exists already (give --overwrite to replace it)")
    if csv_path.exists() and csv_path.is_dir():
        raise ConfigurationError(f"-o {csv_path}: is a folder, expected a CSV file name")
    return course, chapters, students, feedback, timeout


def grade(
    submissions: str | Path,
    csv_path: str | Path,
    course: str | Path | None = None,
    timeout: int | None = None,
    overwrite: bool = False,
    progress=None,
) -> list[Grade]:
    """Grade every submission in ``submissions``; write ``csv_path`` and the feedback pages.

    Parameters
    ----------
    submissions : str or Path
        ``ID/CHAPTER/CHAPTER.ipynb`` for each student (nbgrader's ``submitted`` layout).
    csv_path : str or Path
        The grades CSV to write; the feedback goes to ``feedback/`` beside it.
    course : str or Path, optional
        The course folder; default: the folder that holds ``submissions``.
    timeout : int, optional
        Seconds a cell may run before it is interrupted (its part then scores 0); default: the
        course's (``c.Execute.timeout`` in its ``nbgrader_config.py``, written at build), else 60.
    overwrite : bool
        Replace an existing CSV and feedback folder.
    progress : callable, optional
        Called with ``(student, chapter)`` before each notebook is graded.

    Returns
    -------
    list of Grade
        One per student and exercise, in the CSV's order.
    """
    submissions, csv_path = Path(submissions), Path(csv_path)
    course, chapters, students, feedback, timeout = _prepare(
        submissions, csv_path, Path(course) if course is not None else None, timeout, overwrite
    )
    pts = points()
    grades: list[Grade] = []
    pages: dict[str, dict[str, Path | None]] = {s: {} for s in students}
    with (
        tempfile.TemporaryDirectory(prefix="imututorial-grade-") as tmp,
        nbgrader_session(),
        warnings.catch_warnings(),
    ):
        warnings.simplefilter("ignore")  # nbgrader's SQLAlchemy session warnings
        work = Path(tmp)
        shutil.copytree(course / "source", work / "source")
        api = nbgrader_api(work, timeout)
        if (course / "gradebook.db").is_file():
            shutil.copyfile(course / "gradebook.db", work / "gradebook.db")
        else:
            for chapter in chapters:
                api.generate_assignment(chapter, force=True, create=True)
        for sid in students:
            for chapter in chapters:
                if progress is not None:
                    progress(sid, chapter)
                result, page = _grade_one(api, work, course, submissions, sid, chapter, timeout)
                for n, exercise in enumerate(CHAPTERS[chapter], start=1):
                    score, note = result[exercise.check]
                    top = pts[(chapter, exercise.check)]
                    grades.append(Grade(sid, chapter, n, exercise.check, score, top, note))
                pages[sid][chapter] = page
        _write(grades, csv_path, feedback, pages, overwrite)
    return grades


def _write(grades, csv_path: Path, feedback: Path, pages, overwrite: bool) -> None:
    csv_path.parent.mkdir(parents=True, exist_ok=True)
    if overwrite and feedback.exists():
        shutil.rmtree(feedback)
    feedback.mkdir(parents=True, exist_ok=True)
    with csv_path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["student", "chapter", "exercise", "check", "score", "max_score", "note"])
        for g in grades:
            w.writerow(
                [
                    g.student,
                    g.chapter,
                    g.exercise,
                    g.check,
                    f"{g.score:g}",
                    f"{g.max_score:g}",
                    g.note,
                ]
            )
    for sid, chapter_pages in pages.items():
        (feedback / sid).mkdir(exist_ok=True)
        for chapter, page in chapter_pages.items():
            if page is not None:
                shutil.copyfile(page, feedback / sid / f"{chapter}.html")
        mine = [g for g in grades if g.student == sid]
        (feedback / f"{sid}.html").write_text(_page(sid, mine, chapter_pages), encoding="utf-8")


def _page(sid: str, grades: list[Grade], pages: dict) -> str:
    rows = "\n".join(
        f"<tr><td>{html.escape(g.chapter)}</td><td>{g.exercise}</td>"
        f"<td>{html.escape(g.check)}</td><td>{g.score:g} / {g.max_score:g}</td>"
        f"<td>{html.escape(g.note)}</td></tr>"
        for g in grades
    )
    links = "".join(
        f'<li><a href="{html.escape(sid)}/{html.escape(c)}.html">{html.escape(c)}</a></li>'
        for c, p in pages.items()
        if p is not None
    )
    total = sum(g.score for g in grades)
    top = sum(g.max_score for g in grades)
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>Feedback for {html.escape(sid)}</title>"
        "<style>body{font-family:sans-serif;max-width:60em;margin:2em auto}"
        "td,th{border-bottom:1px solid #ccc;padding:.3em .6em;text-align:left}</style></head>"
        f"<body><h1>Feedback for {html.escape(sid)}</h1>"
        f"<p>Total: {total:g} / {top:g} points.</p>"
        "<table><tr><th>Chapter</th><th>Exercise</th><th>Check</th><th>Score</th><th>Note</th></tr>"
        f"{rows}</table><h2>Your graded notebooks</h2><ul>{links}</ul></body></html>\n"
    )
