"""The common shape of every exercise check, and the answers its test feeds it.

Every check is registered with the plausible wrong answers of its exercise
(:func:`register`'s ``answers``): a function that computes, from the same expected values as
the check, the right answer and each :class:`Wrong` answer with the word its message must
contain. One test iterates :func:`available`: the right answer passes, every wrong one fails
with its message, and no message of a wrong answer contains an expected value.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Answers", "Feedback", "Wrong", "answers", "available", "check", "register"]

_CHECKS: dict[str, Callable[..., Feedback]] = {}
_ANSWERS: dict[str, Callable[[], Answers | None]] = {}


@dataclass(frozen=True)
class Feedback:
    """The verdict on an answer: ``ok`` and a message for the student."""

    ok: bool
    message: str

    def __bool__(self) -> bool:
        return self.ok

    def _repr_markdown_(self) -> str:  # shown nicely in a notebook
        return ("✅ " if self.ok else "❌ ") + self.message


@dataclass(frozen=True)
class Wrong:
    """A plausible wrong answer: the check's arguments and a word its message must contain.

    ``says`` is matched case-insensitively; ``args``/``kwargs`` are passed to the check as
    the student would (the check's keyword parameters of :class:`Answers` ``kwargs`` too).
    """

    says: str
    args: tuple = ()
    kwargs: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Answers:
    """The answers of one exercise, computed from the check's own expected values.

    Attributes
    ----------
    right
        The right answer's positional arguments.
    wrong
        Name of the mistake (``"swapped"``, ``"radians"``, ``"other run"``, …) → :class:`Wrong`.
    expected
        Every expected number: no message of a wrong answer may contain one.
    branches
        Groups of the expected values the exercise tells apart (name → (value, tolerance)):
        within a group they must differ pairwise by more than the larger tolerance.
    kwargs
        Keyword arguments of every call (the exercise's settings, if not the defaults).
    """

    right: tuple
    wrong: Mapping[str, Wrong]
    expected: tuple[float, ...] = ()
    branches: tuple[Mapping[Any, tuple[float, float]], ...] = ()
    kwargs: Mapping[str, Any] = field(default_factory=dict)


def register(
    fn: Callable[..., Feedback] | None = None,
    *,
    answers: Callable[[], Answers | None] | None = None,
):
    """Decorator: make ``fn`` (named ``check_<name>``) available under its name.

    ``answers``: a function giving the exercise's :class:`Answers` (``None`` while its data
    are not available), the right and the plausible wrong answers its test feeds the check.
    Used as ``@register`` or ``@register(answers=...)``.
    """

    def add(f: Callable[..., Feedback]) -> Callable[..., Feedback]:
        if not f.__name__.startswith("check_"):
            raise ValueError(f"exercise checks are named check_<name>, not {f.__name__}")
        _CHECKS[f.__name__] = f
        if answers is not None:
            _ANSWERS[f.__name__] = answers
        return f

    return add if fn is None else add(fn)


def answers(name: str) -> Answers | None:
    """The :class:`Answers` registered with the check ``name`` (``None``: data not available).

    For the checks' tests and a course's grading, not for students. ``KeyError`` when the
    check has none.
    """
    key = name if name.startswith("check_") else f"check_{name}"
    if key not in _ANSWERS:
        raise KeyError(f"the check {key} lists no wrong answers")
    return _ANSWERS[key]()


def available() -> list[str]:
    """Names of all registered checks."""
    return sorted(_CHECKS)


def check(name: str, *args, **kwargs) -> Feedback:
    """Run the check ``name`` (with or without the ``check_`` prefix)."""
    key = name if name.startswith("check_") else f"check_{name}"
    if key not in _CHECKS:
        raise KeyError(f"no exercise check {name!r}; available: {', '.join(available())}")
    return _CHECKS[key](*args, **kwargs)


def number(answer, what: str) -> float | Feedback:
    """The answer as a finite float, or the :class:`Feedback` that says why it is not one."""
    try:
        a = float(answer)
    except (TypeError, ValueError):
        return Feedback(False, f"{what}: expected a number, got {answer!r}")
    if not np.isfinite(a):
        return Feedback(False, f"{what}: the answer is NaN or Inf")
    return a


def how_far(got: float, expected: float, tol: float) -> str:
    """How far ``got`` is from ``expected``, in words that do not give ``expected`` away.

    The direction and a bracket of the relative error ("too high by more than 10 %"), or,
    where the expected value is within the tolerance of zero, the direction alone (and
    whether it is more than 10 tolerances away).
    """
    if abs(expected) <= tol:
        k = abs(got - expected) / tol if tol > 0 else float("inf")
        side = "too high" if got > expected else "too low"
        return f"{side}, by more than 10 times the tolerance" if k > 10 else f"{side}"
    if got * expected < 0 and abs(abs(got) - abs(expected)) <= tol:
        return "right magnitude, wrong sign"
    if got * expected < 0:
        return "has the wrong sign"
    r = abs(got - expected) / abs(expected)
    side = "too high" if abs(got) > abs(expected) else "too low"
    for limit, words in ((9.0, "by a factor of 10 or more"), (0.5, "by more than 50 %"),
                         (0.1, "by more than 10 %"), (0.02, "by more than 2 %")):  # fmt: skip
        if r > limit:
            return f"{side} {words}"
    return f"{side}, within 2 % but beyond the tolerance"


def close(answer, expected, *, atol: float, what: str, unit: str = "") -> Feedback:
    """Helper: compare a number (or array) with the expected one within ``atol``.

    A wrong answer's message says how far the worst entry is (``how_far``), never the
    expected value.
    """
    try:
        a = np.asarray(answer, dtype=float)
    except (TypeError, ValueError):
        return Feedback(
            False, f"{what}: expected a number{' in ' + unit if unit else ''}, got {answer!r}"
        )
    e = np.asarray(expected, dtype=float)
    if a.shape != e.shape:
        return Feedback(False, f"{what}: expected shape {e.shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        return Feedback(False, f"{what}: the answer contains NaN or Inf")
    err = np.abs(a - e).ravel()
    if not err.size or err.max() <= atol:
        return Feedback(True, f"Right: {what} agrees within {atol:g}{unit}.")
    i = int(np.argmax(err))
    where = f" (entry {i})" if a.size > 1 else ""
    return Feedback(False, f"{what}{where} is {how_far(a.ravel()[i], e.ravel()[i], atol)}.")
