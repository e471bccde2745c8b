"""The exercise checks of the survey chapters accept right answers and explain wrong ones."""

from __future__ import annotations

import pandas as pd
import pytest

from imututorial import exercises
from imututorial.io import survey
from tests.exercises.judge import judged

#: The checks this file judges (tests.exercises.judge): it computes their answers.
JUDGED = (
    "check_glossary_validation_abbreviations",
    "check_scope_lower_limb_medical",
    "check_scope_upper_limb_share",
    "check_survey_kalman_upper_limb",
    "check_survey_rmse_by_reference",
    "check_survey_two_unit_upper_limb",
)
test_judge_right, test_judge_wrong, test_judge_branches = judged(JUDGED)

# Counted by hand in the paper's Table A1 (see tests/io/test_survey.py for the transcription).
UPPER_LIMB_KALMAN = 16  # KF: 32 95 50 54 87; EKF: 45 66 108 51; UKF: 49 53 77 47 78 110 90
UPPER_LIMB_TWO_UNITS = {32, 54, 87, 49, 39, 53, 77, 44, 70, 78}


@pytest.fixture(scope="module")
def a1() -> pd.DataFrame:
    return survey.load_table_a1()


def test_checks_are_registered() -> None:
    names = set(exercises.available())
    assert {
        "check_survey_kalman_upper_limb",
        "check_survey_rmse_by_reference",
        "check_survey_two_unit_upper_limb",
        "check_glossary_validation_abbreviations",
    } <= names


def test_kalman_upper_limb(a1: pd.DataFrame) -> None:
    right = exercises.check_survey_kalman_upper_limb(UPPER_LIMB_KALMAN)
    assert right.ok and str(UPPER_LIMB_KALMAN) in right.message
    assert exercises.check("survey_kalman_upper_limb", float(UPPER_LIMB_KALMAN)).ok
    kf_only = exercises.check_survey_kalman_upper_limb(5)
    assert not kf_only.ok and "plain 'KF'" in kf_only.message
    all_bodies = exercises.check_survey_kalman_upper_limb(38)
    assert not all_bodies.ok and "all body parts" in all_bodies.message
    assert "upper limbs" in exercises.check_survey_kalman_upper_limb(3).message
    assert "whole number" in exercises.check_survey_kalman_upper_limb("many").message
    assert not exercises.check_survey_kalman_upper_limb(16.5).ok


def test_rmse_by_reference(a1: pd.DataFrame) -> None:
    omc = a1.validation.map(lambda v: "OMC" in v)
    deg = a1.rmse_deg.dropna()
    want_omc = deg[omc[deg.index]].median()
    want_other = deg[~omc[deg.index]].median()
    assert want_omc > want_other  # the chapter's question makes sense
    right = exercises.check_survey_rmse_by_reference(round(want_omc, 2), round(want_other, 2))
    assert right.ok, right.message
    swapped = exercises.check_survey_rmse_by_reference(want_other, want_omc)
    assert not swapped.ok and "swapped" in swapped.message
    means = exercises.check_survey_rmse_by_reference(
        deg[omc[deg.index]].mean(), deg[~omc[deg.index]].mean()
    )
    assert not means.ok and "means" in means.message
    off = exercises.check_survey_rmse_by_reference(want_omc, want_other + 1)
    assert not off.ok and "other median is too high" in off.message
    assert not exercises.check_survey_rmse_by_reference("a", "b").ok


def test_two_unit_upper_limb() -> None:
    right = exercises.check_survey_two_unit_upper_limb(sorted(UPPER_LIMB_TWO_UNITS))
    assert right.ok and "[49]" in right.message
    as_text = [f"[{r}]" for r in UPPER_LIMB_TWO_UNITS]
    assert exercises.check_survey_two_unit_upper_limb(as_text).ok
    lower = exercises.check_survey_two_unit_upper_limb(UPPER_LIMB_TWO_UNITS | {96})
    assert not lower.ok and "[96] are not upper-limb methods" in lower.message
    three = exercises.check_survey_two_unit_upper_limb(UPPER_LIMB_TWO_UNITS | {47})
    assert not three.ok and "[47] uses 3 units" in three.message
    missing = exercises.check_survey_two_unit_upper_limb([49])
    assert not missing.ok and "9 upper-limb methods with two units are missing" in missing.message
    assert "not references" in exercises.check_survey_two_unit_upper_limb([1]).message
    assert "expected reference numbers" in exercises.check_survey_two_unit_upper_limb(["x"]).message


def test_glossary_validation_abbreviations() -> None:
    a2 = survey.load_table_a2()
    listed = a2[a2.category.map(lambda c: "validation" in c)].abbreviation.tolist()
    assert {"OMC", "GNSS", "EE", "sim"} <= set(listed) and len(listed) == 11
    right = exercises.check_glossary_validation_abbreviations(listed[::-1])
    assert right.ok and "11 abbreviations" in right.message
    case = exercises.check_glossary_validation_abbreviations([*listed[1:], "omc"])
    assert not case.ok and "case" in case.message
    extra = exercises.check_glossary_validation_abbreviations([*listed, "MAG"])
    assert not extra.ok and "not listed under Validation: MAG" in extra.message
    few = exercises.check_glossary_validation_abbreviations("OMC")
    assert not few.ok and "10 of the 11" in few.message
    assert not exercises.check_glossary_validation_abbreviations(3).ok


def test_scope_lower_limb_medical():
    from imututorial.exercises import check_scope_lower_limb_medical
    from imututorial.io.survey import load_table_a1

    a1 = load_table_a1()
    lower = a1.body.map(lambda b: "lower limbs" in b)
    medical = a1.application.map(lambda a: any(x.startswith("medical") for x in a))
    right = int((lower & medical).sum())
    assert check_scope_lower_limb_medical(right).ok
    wrong = check_scope_lower_limb_medical(int(lower.sum()))
    assert not wrong.ok and "medical" in wrong.message
    assert not check_scope_lower_limb_medical("many").ok


def test_scope_upper_limb_share(a1: pd.DataFrame) -> None:
    first = int(a1.year.min())
    period = first + 4 * ((a1.year.astype(int) - first) // 4)
    upper = a1.body.map(lambda b: "upper limbs" in b)
    right = {int(k): float(v) for k, v in upper.groupby(period).mean().items()}
    assert len(right) >= 3 and all(0 <= v <= 1 for v in right.values())
    assert exercises.check_scope_upper_limb_share(right).ok
    percent = exercises.check_scope_upper_limb_share({k: 100 * v for k, v in right.items()})
    assert not percent.ok and "percentages" in percent.message
    counts = {int(k): int(v) for k, v in upper.groupby(period).sum().items()}
    fb = exercises.check_scope_upper_limb_share(counts)
    assert not fb.ok and "counts" in fb.message
    shifted = exercises.check_scope_upper_limb_share({k + 1: v for k, v in right.items()})
    assert not shifted.ok and "periods start at" in shifted.message
