"""Per-student parameters, the points table and the solutions, without nbgrader."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from imututorial.conventions import DT
from imututorial.course import parameters, student_seed
from imututorial.course.catalog import CHAPTERS, POINTS_CSV, points
from imututorial.errors import ConfigurationError
from imututorial.exercises import available, check
from imututorial.rotations import quaternion

IDS = ("s001", "s002")


def test_the_seed_is_a_stable_hash_of_the_id():
    # the value on every machine and Python: SHA-256, not Python's salted hash()
    assert student_seed("s001") == student_seed("s001") != student_seed("s002")
    assert student_seed("s001") == 1396516299596615622  # pinned: a change re-deals every class
    assert 0 <= student_seed("anyone") < 2**63


def test_parameters_differ_between_students_and_repeat_for_one():
    for chapter in CHAPTERS:
        assert parameters(chapter, "s001") == parameters(chapter, "s001")
        assert parameters(chapter, "s001") != parameters(chapter, "s002")


def test_an_unknown_chapter_is_one_clear_error():
    with pytest.raises(ConfigurationError, match="chapter: expected one of"):
        parameters("method9", "s001")


def test_the_points_table_lists_every_exercise_once_with_a_check_that_exists():
    with POINTS_CSV.open(newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    keys = [(r["chapter"], r["check"]) for r in rows]
    assert len(keys) == len(set(keys))
    assert set(keys) == {(c, e.check) for c, ex in CHAPTERS.items() for e in ex}
    assert all(v > 0 for v in points().values())
    assert {f"check_{e.check}" for ex in CHAPTERS.values() for e in ex} <= set(available())


def _solve(exercise, p):
    namespace = {"np": np, "DT": DT, "quaternion": quaternion, "p": p}
    exec(exercise.solution, namespace)  # the teacher's solution, as in the notebook
    return [namespace[name] for name in exercise.answers]


@pytest.mark.parametrize(
    "chapter, exercise",
    [(c, e) for c, ex in CHAPTERS.items() for e in ex],
    ids=lambda v: v if isinstance(v, str) else v.check,
)
def test_a_solution_passes_for_its_student_and_fails_for_another(chapter, exercise):
    mine, other = (parameters(chapter, sid)[exercise.check] for sid in IDS)
    answers = _solve(exercise, mine)
    assert check(exercise.check, *answers, **mine).ok
    copied = check(exercise.check, *answers, **other)
    assert not copied.ok, "a copied answer must fail for another student's parameters"


def test_the_in_process_schema_revision_is_nbgraders_own():
    pytest.importorskip("nbgrader")
    import nbgrader.api

    from imututorial.course.build import alembic_head, nbgrader_session

    by_subprocess = nbgrader.api.get_alembic_version
    with nbgrader_session():  # PATH holds this environment's alembic script
        assert nbgrader.api.get_alembic_version is alembic_head
        assert alembic_head() == by_subprocess()  # the copy kept for speed equals nbgrader's
    assert nbgrader.api.get_alembic_version is by_subprocess  # restored
