"""The course kit: student notebooks with hidden tests, per-student parameters, autograding.

Built on nbgrader: :func:`~imututorial.course.build.build` writes a course folder in
nbgrader's layout (``source/``, ``release/``, a copy per student, ``solutions/``) from the
chapters' exercises (:mod:`imututorial.course.catalog`), and
:func:`~imututorial.course.grade.grade` autogrades a folder of submissions offline into one CSV
and one feedback page per student. Each student's parameters are drawn from a hash of their
id (:func:`~imututorial.course.variation.parameters`), and the hidden tests recompute the
expected answers for the id being graded with the chapters' public checks
(:func:`imututorial.exercises.check`).

The notebooks import only :mod:`imututorial.course.variation` (light); building and grading
import nbgrader when they run.
"""

from __future__ import annotations

from imututorial.course.variation import GRADING_STUDENT, grading_student, parameters, student_seed

__all__ = ["GRADING_STUDENT", "grading_student", "parameters", "student_seed"]
