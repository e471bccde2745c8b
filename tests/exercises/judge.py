"""The judging tests of every exercise check, instantiated by the test file that computes the
check's answers (:func:`judged`), so that each expected value is computed in one test process.

For each check: its right answer passes; each plausible wrong answer listed next to it fails with
a message that names the mistake and never contains an expected value; and the expected values
it tells apart differ by more than its tolerance. ``tests/exercises/test_judge.py`` asserts that
every registered check is judged by exactly one file.
"""

from __future__ import annotations

import inspect
import math
import re

import pytest

from imututorial import exercises
from imututorial.exercises import base

# a number as written: not part of a name ("L_SF", "m1", "'3-pure'", "1e4" of a key is
# kept) and not a percentage ("10 %" says how far, not where)
_NUMBER = re.compile(
    r"(?<![\w.'\"])(?<!\w-)\d+(?:\.\d+)?(?:e[-+]?\d+)?(?!\.?\w)(?!['\"])(?!-\w)(?!\s?%)"
)


def _answers(name):
    a = base.answers(name)
    if a is None:
        pytest.skip(f"{name}: its data (the authors' files) are not available")
    return a


def _spellings(x: float) -> set[str]:
    """``x`` at 1-6 significant digits, as it is and in the usual other units."""
    out = set()
    for v in {x, x * 1000.0, x / 1000.0, math.radians(x), math.degrees(x), 100.0 * x}:
        if not math.isfinite(v) or abs(v) < 1e-9:
            continue
        for n in range(1, 7):
            s = f"{abs(v):.{n}g}"
            plain = f"{float(s):.12f}".rstrip("0").rstrip(".")
            out |= {s} | ({plain} if float(plain) else set())
    return out


def _numbers(text: str) -> set[str]:
    """The numbers in ``text`` (not parts of names, not percentages), as written."""
    return set(_NUMBER.findall(text))


def _stated(name: str) -> set[str]:
    """Numbers of the exercise's own statement (the check's docstring and defaults)."""
    fn = getattr(exercises, name)
    text = (inspect.getdoc(fn) or "") + str(inspect.signature(fn))
    return _numbers(text)


def judged(names) -> tuple:
    """The three judging tests, parametrised over the checks ``names``: assign them in a test
    module as ``test_judge_right, test_judge_wrong, test_judge_branches = judged(JUDGED)``."""
    names = tuple(names)

    @pytest.mark.parametrize("name", names)
    def test_the_right_answer_passes(name):
        a = _answers(name)
        fb = exercises.check(name, *a.right, **a.kwargs)
        assert fb.ok, f"{name}: the right answer fails: {fb.message}"
        assert a.wrong, f"{name}: no wrong answers listed"

    @pytest.mark.parametrize("name", names)
    def test_every_wrong_answer_fails_and_says_why(name):
        a = _answers(name)
        secrets = set()
        for x in a.expected:
            secrets |= _spellings(float(x))
        stated = _stated(name)
        for mistake, w in a.wrong.items():
            fb = exercises.check(name, *w.args, **{**a.kwargs, **w.kwargs})
            assert not fb.ok, f"{name}: the wrong answer {mistake!r} passes: {fb.message}"
            assert w.says.lower() in fb.message.lower(), (
                f"{name}, {mistake!r}: the message does not say {w.says!r}: {fb.message}"
            )
            leaked = (_numbers(fb.message) - stated) & secrets
            assert not leaked, f"{name}, {mistake!r}: the message gives {leaked} away: {fb.message}"

    @pytest.mark.parametrize("name", names)
    def test_the_branches_differ_by_more_than_the_tolerance(name):
        a = _answers(name)
        for group in a.branches:
            items = list(group.items())
            for i, (ki, (vi, ti)) in enumerate(items):
                for kj, (vj, tj) in items[i + 1 :]:
                    assert abs(vi - vj) > max(ti, tj), (
                        f"{name}: the branches {ki!r} and {kj!r} are within the tolerance "
                        f"({vi:.6g} and {vj:.6g}, tolerance {max(ti, tj):.3g})"
                    )

    return (
        test_the_right_answer_passes,
        test_every_wrong_answer_fails_and_says_why,
        test_the_branches_differ_by_more_than_the_tolerance,
    )
