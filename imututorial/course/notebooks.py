"""The notebooks of a chapter: the instructor's source (nbgrader cells, hidden tests), a
student's copy, and the solutions.

The source follows nbgrader's cell metadata: an answer cell is a *solution* cell (its code
between ``### BEGIN SOLUTION`` and ``### END SOLUTION`` is removed from the release), a check
cell is a locked *autograder test* worth the exercise's points, with the hidden tests between
``### BEGIN HIDDEN TESTS`` and ``### END HIDDEN TESTS``. The visible part of a check cell runs
the chapter's public check with the parameters of the notebook's ``STUDENT``; the hidden part
runs it again with the parameters of the student whose submission is graded
(:func:`imututorial.course.variation.grading_student`), so an answer copied from another
student, or computed for an id typed into the notebook, fails.
"""

from __future__ import annotations

import copy
import re

from imututorial.course.catalog import CHAPTERS, TITLES, Exercise, points
from imututorial.course.variation import parameters

__all__ = ["solutions_notebook", "source_notebook", "student_notebook"]

#: The id written in the shared release and the solutions.
EXAMPLE_STUDENT = "example"

_SETUP = """\
import numpy as np
from IPython.display import display

from imututorial.conventions import DT
from imututorial.course.variation import grading_student, parameters
from imututorial.exercises import check
from imututorial.rotations import quaternion

P = parameters("{chapter}", STUDENT)  # your parameters, drawn from your student id
for name, values in P.items():
    print(f"{{name}}: " + ", ".join(f"{{k}} = {{v}}" for k, v in values.items()))"""

_INTRO = """\
# {title}: exercises

Write your student id in the first code cell (it is already there if your teacher handed you
your own copy) and run the cells from the top. Your parameters are drawn from your id: they are
not your neighbour's. Put your answer in each answer cell, keeping the variable names it asks
for, and run the check cell under it: a ✅ means the self-check passed. The grade also runs
hidden tests with the parameters of the id you are graded under, so an answer computed for
another id scores 0. Do not edit or delete the check cells: an edited check cell scores 0.
Each cell may run for at most a few tens of seconds when it is graded."""


def _nbformat():
    import nbformat  # here: the package imports light

    return nbformat


def _meta(**nbgrader) -> dict:
    base = {"grade": False, "solution": False, "locked": False, "schema_version": 3}
    base.update(nbgrader)
    return {"nbgrader": base}


def _task(chapter: str, i: int, exercise: Exercise, values: dict | None) -> str:
    shown = {k: f"{v}" for k, v in values.items()} if values is not None else _names(exercise)
    pts = points()[(chapter, exercise.check)]
    return (
        f"## Exercise {i}: {exercise.title} ({pts:g} points)\n\n"
        + exercise.task.format(**shown)
        + f"\n\nDefine `{'`, `'.join(exercise.answers)}` in the answer cell."
    )


def _names(exercise: Exercise) -> dict:
    return {name: "*yours*" for name in re.findall(r"\{(\w+)\}", exercise.task)}


def _check_cell(chapter: str, exercise: Exercise) -> str:
    args = ", ".join(exercise.answers)
    return (
        f'feedback = check("{exercise.check}", {args}, **P["{exercise.check}"])\n'
        "display(feedback)\n"
        "assert feedback.ok, feedback.message\n"
        "### BEGIN HIDDEN TESTS\n"
        f'_yours = parameters("{chapter}", grading_student(STUDENT))["{exercise.check}"]\n'
        f'_feedback = check("{exercise.check}", {args}, **_yours)\n'
        "assert _feedback.ok, (\n"
        '    "not the answer for the parameters of the id you are graded under: "\n'
        "    + _feedback.message\n"
        ")\n"
        "### END HIDDEN TESTS"
    )


def source_notebook(chapter: str):
    """The instructor's notebook of ``chapter``: solutions and hidden tests, nbgrader cells.

    Parameters
    ----------
    chapter : str
        A key of :data:`imututorial.course.catalog.CHAPTERS`.

    Returns
    -------
    nbformat.NotebookNode
        The notebook, for ``STUDENT = "example"``.
    """
    nbf = _nbformat().v4
    pts = points()
    cells = [
        nbf.new_markdown_cell(
            _INTRO.format(title=TITLES[chapter]), metadata={"imututorial": {"role": "intro"}}
        ),
        nbf.new_code_cell(
            f'STUDENT = "{EXAMPLE_STUDENT}"  # your student id, as in the roster',
            metadata={"imututorial": {"role": "student"}},
        ),
        nbf.new_code_cell(
            _SETUP.format(chapter=chapter),
            metadata=_meta(locked=True, grade_id="setup") | {"imututorial": {"role": "setup"}},
        ),
    ]
    for i, exercise in enumerate(CHAPTERS[chapter], start=1):
        cells.append(
            nbf.new_markdown_cell(
                _task(chapter, i, exercise, None),
                metadata={"imututorial": {"role": "task", "check": exercise.check, "n": i}},
            )
        )
        cells.append(
            nbf.new_code_cell(
                f'p = P["{exercise.check}"]  # your parameters for this exercise\n'
                f"### BEGIN SOLUTION\n{exercise.solution}\n### END SOLUTION",
                metadata=_meta(solution=True, grade_id=f"{exercise.check}-answer"),
            )
        )
        cells.append(
            nbf.new_code_cell(
                _check_cell(chapter, exercise),
                metadata=_meta(
                    grade=True,
                    locked=True,
                    grade_id=f"{exercise.check}-check",
                    points=pts[(chapter, exercise.check)],
                ),
            )
        )
    return nbf.new_notebook(
        cells=cells,
        metadata={
            "kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"},
            "language_info": {"name": "python"},
        },
    )


def student_notebook(release, chapter: str, student_id: str):
    """A student's copy of the release notebook: their id, their parameters in the tasks.

    Parameters
    ----------
    release : nbformat.NotebookNode
        The release notebook of ``chapter`` (nbgrader's, solutions removed).
    chapter : str
        The chapter.
    student_id : str
        The student's id.

    Returns
    -------
    nbformat.NotebookNode
        A new notebook; ``release`` is not changed.
    """
    nb = copy.deepcopy(release)
    values = parameters(chapter, student_id)
    by_check = {e.check: e for e in CHAPTERS[chapter]}
    for cell in nb.cells:
        role = cell.get("metadata", {}).get("imututorial", {})
        if role.get("role") == "student":
            cell.source = f'STUDENT = "{student_id}"  # your student id, as in the roster'
        elif role.get("role") == "task":
            exercise = by_check[role["check"]]
            cell.source = _task(chapter, role["n"], exercise, values[exercise.check])
    return nb


def solutions_notebook(chapter: str):
    """The solutions of ``chapter``: the source without nbgrader's markers or hidden tests.

    Parameters
    ----------
    chapter : str
        The chapter.

    Returns
    -------
    nbformat.NotebookNode
        The notebook (for ``STUDENT = "example"``; change the id to see another student's).
    """
    nb = source_notebook(chapter)
    for cell in nb.cells:
        cell.metadata.pop("nbgrader", None)
        if cell.cell_type != "code":
            continue
        src = re.sub(
            r"\n?### BEGIN HIDDEN TESTS.*?### END HIDDEN TESTS", "", cell.source, flags=re.S
        )
        cell.source = "\n".join(
            line
            for line in src.splitlines()
            if line.strip() not in ("### BEGIN SOLUTION", "### END SOLUTION")
        )
    return nb
