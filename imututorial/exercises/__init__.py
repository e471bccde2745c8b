"""Checks for the exercises at the end of every chapter (for course use).

Each exercise has a function ``check_<name>(answer, ...)`` that returns a :class:`Feedback`:
``ok`` says whether the answer is right and ``message`` what is wrong (or right) with it, in
words a student can act on. The checks compute the expected values with the package itself
(never with numbers typed in), so they stay true when the data or the library change; the
code that computes the answers of the method exercises is private (``_answers``): the
chapters say what to compute, not where the answer is.

>>> from imututorial.exercises import check_quaternion_rotation_z90
>>> check_quaternion_rotation_z90([0.7071, 0, 0, 0.7071])       # doctest: +SKIP
Feedback(ok=True, message='Right: ...')

Chapter modules register their checks here; :func:`available` lists them.
"""

from __future__ import annotations

from imututorial.exercises.base import Feedback, available, check
from imututorial.exercises.chain import *  # noqa: F403
from imututorial.exercises.chapters import *  # noqa: F403
from imututorial.exercises.concepts import *  # noqa: F403

# chapter modules (each adds its check_* functions to this namespace)
from imututorial.exercises.foundations import *  # noqa: F403
from imututorial.exercises.limits import *  # noqa: F403
from imututorial.exercises.orientation import *  # noqa: F403
from imututorial.exercises.own import *  # noqa: F403
from imututorial.exercises.survey import *  # noqa: F403

__all__ = ["Feedback", "available", "check"]
