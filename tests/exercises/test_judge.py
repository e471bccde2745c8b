"""Every registered check is judged, by exactly one test file (:func:`tests.exercises.judge.judged`
in the file that computes the check's answers), and the judge's leak test sees a leak."""

from __future__ import annotations

import importlib
import math
from collections import Counter

import numpy as np

from imututorial import exercises
from imututorial.exercises import base
from tests.exercises.judge import _numbers, _spellings

#: The test modules that judge checks (each lists its checks in ``JUDGED``).
JUDGING = (
    "tests.exercises.test_chapters",
    "tests.exercises.test_concepts",
    "tests.exercises.test_exercises",
    "tests.exercises.test_methods",
    "tests.exercises.test_own",
    "tests.exercises.test_survey",
    "tests.pipelines.test_budget",
)


def test_every_check_lists_its_wrong_answers():
    missing = [n for n in exercises.available() if n not in base._ANSWERS]
    assert not missing, f"checks with no wrong answers listed: {missing}"


def test_every_check_is_judged_by_exactly_one_file():
    judged = Counter(n for m in JUDGING for n in importlib.import_module(m).JUDGED)
    assert sorted(judged) == exercises.available(), set(judged) ^ set(exercises.available())
    twice = [n for n, k in judged.items() if k > 1]
    assert not twice, f"judged in more than one file: {twice}"


def test_the_leak_test_sees_a_leak():
    secrets = _spellings(19.5778)
    assert _numbers("off: expected about 19.58°") & secrets
    assert _numbers("expected 0.0195778 m") & secrets
    assert not _numbers("more than 10 % too high, on L_SF") & secrets
    assert _numbers("methods ['1', '3-pure'], E -19.58 mm.") == {"19.58"}
    assert np.isclose(float(next(iter(_numbers("is 0.3417 rad")))), math.radians(19.5778), 1e-3)
