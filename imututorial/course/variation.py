"""Per-student variation: a seed from the student id, and each exercise's parameters from it.

The seed is a hash of the id (SHA-256, the same on every machine and Python version), so a
student's notebook, the teacher's solutions and the hidden tests all draw the same parameters
without storing them anywhere; two students get different parameters, so an answer copied from
a neighbour fails the hidden tests.
"""

from __future__ import annotations

import hashlib
import os

import numpy as np

from imututorial.course.catalog import CHAPTERS
from imututorial.errors import ConfigurationError

__all__ = ["GRADING_STUDENT", "grading_student", "parameters", "student_seed"]

#: The environment variable through which ``imututorial course grade`` tells the hidden tests
#: whose submission they are grading (the id is the submission's folder, never the notebook's
#: own ``STUDENT`` cell, which a student may edit).
GRADING_STUDENT = "IMUTUTORIAL_COURSE_STUDENT"


def student_seed(student_id: str) -> int:
    """The seed of a student, a 63-bit hash of ``student_id`` (stable across machines).

    Parameters
    ----------
    student_id : str
        The id of the student, as in the roster and the submission folder.

    Returns
    -------
    int
        The first eight bytes of the SHA-256 of the id, as a non-negative integer.
    """
    digest = hashlib.sha256(f"imututorial-course:{student_id}".encode()).digest()
    return int.from_bytes(digest[:8], "big") >> 1


def parameters(chapter: str, student_id: str) -> dict[str, dict]:
    """The parameters of every exercise of ``chapter`` for ``student_id``.

    Parameters
    ----------
    chapter : str
        A chapter of the course kit (a key of :data:`imututorial.course.catalog.CHAPTERS`).
    student_id : str
        The id of the student.

    Returns
    -------
    dict
        Check name → keyword arguments of that check (plain floats, ints, strings, tuples).
    """
    if chapter not in CHAPTERS:
        raise ConfigurationError(f"chapter: expected one of {', '.join(CHAPTERS)}, got {chapter!r}")
    out = {}
    for exercise in CHAPTERS[chapter]:
        key = hashlib.sha256(f"{chapter}/{exercise.check}".encode()).digest()[:4]
        rng = np.random.default_rng([student_seed(student_id), int.from_bytes(key, "big")])
        out[exercise.check] = exercise.draw(rng)
    return out


def grading_student(default: str) -> str:
    """The id of the student being graded, else ``default`` (the notebook's own id).

    Parameters
    ----------
    default : str
        The id written in the notebook, used when no grading run has set
        :data:`imututorial.course.variation.GRADING_STUDENT`.

    Returns
    -------
    str
        The id whose parameters the hidden tests use.
    """
    return os.environ.get(GRADING_STUDENT) or default
