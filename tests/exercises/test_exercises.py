"""Every exercise check accepts a right answer and explains a wrong one."""

from __future__ import annotations

import pytest

from imututorial import exercises
from tests.conftest import ROOT
from tests.exercises.judge import judged

#: The checks this file judges (tests.exercises.judge): it computes their answers.
JUDGED = ("check_quaternion_rotation_z90",)
test_judge_right, test_judge_wrong, test_judge_branches = judged(JUDGED)


def test_checks_are_registered():
    assert "check_quaternion_rotation_z90" in exercises.available()
    with pytest.raises(KeyError, match="available"):
        exercises.check("no_such_exercise")


def test_quaternion_rotation_z90():
    s = 0.5**0.5
    assert exercises.check_quaternion_rotation_z90([s, 0, 0, s], rotated=[0, 1, 0]).ok
    assert exercises.check("quaternion_rotation_z90", [-s, 0, 0, -s]).ok  # same rotation
    wrong_order = exercises.check_quaternion_rotation_z90([0, 0, s, s])
    assert not wrong_order.ok and "scalar-LAST" in wrong_order.message
    assert "rotates by" in exercises.check_quaternion_rotation_z90([1, 0, 0, 0]).message
    assert "unit norm" in exercises.check_quaternion_rotation_z90([1, 1, 0, 0]).message
    bad_rot = exercises.check_quaternion_rotation_z90([s, 0, 0, s], rotated=[0, -1, 0])
    assert not bad_rot.ok and "direction" in bad_rot.message


def _exercise_sections() -> dict[str, str]:
    """Chapter file name → text of its ``## Exercises`` section (up to the next ``## ``)."""
    import re

    book = ROOT / "book"
    out = {}
    for path in sorted(book.glob("*.md")):
        m = re.search(r"^## Exercises\n(.*?)(?=^## |\Z)", path.read_text(), re.S | re.M)
        if m:
            out[path.name] = m.group(1)
    return out


def test_every_chapter_with_exercises_names_checks_that_exist():
    import re

    sections = _exercise_sections()
    assert {"method4-chain-ekf.md", "method5-dh-ukf.md", "all-methods.md"} <= set(sections)
    named = set()
    for chapter, text in sections.items():
        checks = set(re.findall(r"\b(check_\w+)\(", text))
        assert checks, f"{chapter}: its exercises name no check"
        unknown = checks - set(exercises.available())
        assert not unknown, f"{chapter} names checks that do not exist: {unknown}"
        # the chapters say what to compute, never where the answer is computed
        assert "own_error" not in text and "_answers" not in text, chapter
        named |= checks
    assert named == set(exercises.available()), "checks no chapter names"


def test_the_answer_module_is_private():
    from imututorial.exercises import _answers

    assert not hasattr(exercises, "own_error")
    assert all(not n.startswith("_") for n in exercises.available())
    assert "_answers" not in exercises.__all__ and hasattr(_answers, "segment_error")
