"""``imututorial course``: build a course kit (``build``) and grade its submissions (``grade``)."""

from __future__ import annotations

import argparse
import time

from imututorial.cli import _args

#: The line under ``imututorial --help``.
HELP = "course kit: student notebooks with hidden tests (build), offline autograding (grade)"
#: The text under the usage of ``imututorial course --help``.
DESCRIPTION = (
    "build OUT [--roster students.csv]: write a course folder in nbgrader's layout (source/ "
    "with hidden tests, release/, solutions/, one copy per student of the roster with "
    "parameters drawn from a hash of their id). grade SUBMISSIONS -o grades.csv: autograde "
    "SUBMISSIONS/ID/CHAPTER/CHAPTER.ipynb offline (nbgrader), one CSV row per student and "
    "exercise and one feedback page per student in feedback/ beside the CSV."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the subcommands ``build`` and ``grade`` of ``imututorial course`` to ``parser``."""
    sub = parser.add_subparsers(dest="course_command", required=True)
    build = sub.add_parser("build", help="write the course folder", description=DESCRIPTION)
    build.add_argument("out", help="a folder that does not exist yet (or is empty)")
    build.add_argument("--roster", help="CSV with a column 'id': one notebook per student")
    build.add_argument(
        "--chapters",
        help="comma-separated chapters (default: sensor-fusion,common-issues,assessment)",
    )
    build.add_argument(
        "--timeout", type=int, default=60, help="seconds a cell may run when graded (default 60)"
    )
    grade = sub.add_parser(
        "grade", help="autograde a folder of submissions", description=DESCRIPTION
    )
    grade.add_argument("submissions", help="folder of ID/CHAPTER/CHAPTER.ipynb")
    grade.add_argument("-o", "--output", required=True, help="grades CSV to write")
    grade.add_argument(
        "--course", help="the course folder (default: the folder holding SUBMISSIONS)"
    )
    grade.add_argument(
        "--timeout", type=int, help="seconds a cell may run (default: the course's, set at build)"
    )
    grade.add_argument("--overwrite", action="store_true", help="replace the CSV and feedback/")
    _args.add_no_progress(grade)


def run(args: argparse.Namespace) -> int:
    """Run ``imututorial course build|grade`` with the parsed ``args``; the exit status."""
    if args.course_command == "build":
        return _build(args)
    return _grade(args)


def _build(args: argparse.Namespace) -> int:
    from imututorial.course.build import build

    chapters = [c.strip() for c in args.chapters.split(",")] if args.chapters else None
    t0 = time.perf_counter()
    written = build(args.out, args.roster, chapters, timeout=args.timeout)
    print(
        f"course written in {time.perf_counter() - t0:.1f} s to {args.out}: "
        + ", ".join(f"{len(v)} {k}" for k, v in written.items())
    )
    for path in written["release"]:
        print(f"  {path}")
    return 0


def _grade(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from imututorial.course.grade import grade

    bar = None

    def progress(student: str, chapter: str) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(desc="grading", unit="notebook", disable=args.no_progress)
        bar.set_postfix_str(f"{student} {chapter}")
        bar.update()

    t0 = time.perf_counter()
    try:
        grades = grade(
            args.submissions,
            args.output,
            course=args.course,
            timeout=args.timeout,
            overwrite=args.overwrite,
            progress=progress,
        )
    finally:
        if bar is not None:
            bar.close()
    students = sorted({g.student for g in grades})
    for sid in students:
        mine = [g for g in grades if g.student == sid]
        total, top = sum(g.score for g in mine), sum(g.max_score for g in mine)
        print(f"{sid}: {total:g} / {top:g}")
        for g in mine:
            if g.score < g.max_score:
                print(f"  {g.chapter} {g.exercise} ({g.check}): {g.note}")
    print(f"graded in {time.perf_counter() - t0:.1f} s: {args.output} and feedback/ beside it")
    return 0
