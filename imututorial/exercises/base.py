"""The common shape of every exercise check."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["Feedback", "available", "check", "register"]

_CHECKS: dict[str, Callable[..., Feedback]] = {}


@dataclass(frozen=True)
class Feedback:
    """The verdict on an answer: ``ok`` and a message for the student."""

    ok: bool
    message: str

    def __bool__(self) -> bool:
        return self.ok

    def _repr_markdown_(self) -> str:  # shown nicely in a notebook
        return ("✅ " if self.ok else "❌ ") + self.message


def register(fn: Callable[..., Feedback]) -> Callable[..., Feedback]:
    """Decorator: make ``fn`` (named ``check_<name>``) available under its name."""
    if not fn.__name__.startswith("check_"):
        raise ValueError(f"exercise checks are named check_<name>, not {fn.__name__}")
    _CHECKS[fn.__name__] = fn
    return fn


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


def close(answer, expected, *, atol: float, what: str, unit: str = "") -> Feedback:
    """Helper: compare a number (or array) with the expected one within ``atol``."""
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
    err = float(np.max(np.abs(a - e))) if a.size else 0.0
    if err <= atol:
        return Feedback(True, f"Right: {what} agrees within {atol:g}{unit}.")
    return Feedback(False, f"{what} is off by {err:.3g}{unit} (tolerance {atol:g}{unit}).")
