"""Checks for the exercises of the survey chapters ("The survey in numbers", "Glossary").

Every expected answer is computed here from the paper's Tables A1 and A2 as loaded by
:mod:`imututorial.io.survey`, never typed in.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Iterable

import numpy as np
import pandas as pd

from imututorial.exercises.base import Answers, Feedback, Wrong, close, register
from imututorial.exercises.inputs import compare_dict, dict_answers
from imututorial.io import survey
from imututorial.io.survey import load_table_a1

__all__ = [
    "check_glossary_validation_abbreviations",
    "check_scope_lower_limb_medical",
    "check_scope_upper_limb_share",
    "check_survey_kalman_upper_limb",
    "check_survey_rmse_by_reference",
    "check_survey_two_unit_upper_limb",
]

#: The Kalman-filter variants of Table A1's Sensor Fusion Technique column.
KALMAN_TERMS = frozenset({"KF", "EKF", "UKF"})


def _upper(a1: pd.DataFrame) -> pd.Series:
    return a1["body"].map(lambda b: "upper limbs" in b)


def _as_int(answer) -> int | None:
    try:
        value = float(answer)
    except (TypeError, ValueError):
        return None
    return int(value) if math.isfinite(value) and value == int(value) else None


def _refs(answer) -> set[int] | None:
    """Reference numbers from ints or strings such as ``"[49]"``; None when unreadable."""
    if isinstance(answer, str | int) or not isinstance(answer, Iterable):
        answer = [answer]
    out = set()
    for item in answer:
        m = re.fullmatch(r"\s*\[?\s*(\d+)\s*\]?\s*", str(item))
        if m is None:
            return None
        out.add(int(m.group(1)))
    return out


def _listing(refs: Iterable[int]) -> str:
    return ", ".join(f"[{r}]" for r in sorted(refs))


def _kalman_counts() -> tuple[int, dict[int, str]]:
    """The count of upper-limb Kalman methods, and the counts of the usual mistakes."""
    a1 = survey.load_table_a1()
    upper = _upper(a1)
    uses = a1["sensor_fusion"].map(lambda c: bool(KALMAN_TERMS & set(c)))
    expected = int((upper & uses).sum())
    hints = {
        int((upper & a1["sensor_fusion"].map(lambda c: "KF" in c)).sum()): (
            "you counted only the plain 'KF'; EKF and UKF are Kalman filters too"
        ),
        int(uses.sum()): "that is the count over all body parts; keep the 'upper limbs' rows",
        int(upper.sum()): "that is the number of all upper-limb methods, whatever their fusion",
        int((upper & a1["sensor_fusion"].map(lambda c: "UKF" in c)).sum()): (
            "you counted only the UKF; KF and EKF count as well"
        ),
    }
    hints.pop(expected, None)
    return expected, hints


def _kalman_answers():
    expected, hints = _kalman_counts()
    wrong = {f"count {k}": Wrong(v[:20], (k,)) for k, v in hints.items()}
    wrong["one more"] = Wrong("is not it", (expected + 1,))
    wrong["not a whole number"] = Wrong("whole number", (expected + 0.5,))
    return Answers(right=(expected,), wrong=wrong, expected=(float(expected),))


@register(answers=_kalman_answers)
def check_survey_kalman_upper_limb(n) -> Feedback:
    """The survey in numbers, exercise 1: the number of upper-limb methods of Table A1 whose
    sensor fusion uses a Kalman filter of any kind (KF, EKF or UKF).

    Parameters
    ----------
    n
        Your count.
    """
    expected, hints = _kalman_counts()
    answer = _as_int(n)
    if answer is None:
        return Feedback(False, f"expected a whole number of methods, got {n!r}")
    if answer == expected:
        n_upper = int(_upper(survey.load_table_a1()).sum())
        return Feedback(
            True, f"Right: {expected} of the {n_upper} upper-limb methods use a KF, EKF or UKF."
        )
    if answer in hints:
        return Feedback(False, f"{answer} is not it: {hints[answer]}.")
    return Feedback(
        False,
        f"{answer} is not it. Select the rows whose 'body' list contains 'upper limbs', then "
        "those whose 'sensor_fusion' list contains 'KF', 'EKF' or 'UKF' (compare whole "
        "values, not substrings: the cell is a list).",
    )


def _rmse_medians() -> tuple[tuple[float, float], tuple[float, float]]:
    a1 = survey.load_table_a1()
    omc = a1["validation"].map(lambda v: "OMC" in v)
    deg = a1["rmse_deg"]
    with_deg = deg.notna()
    return (
        (float(deg[omc & with_deg].median()), float(deg[~omc & with_deg].median())),
        (float(deg[omc & with_deg].mean()), float(deg[~omc & with_deg].mean())),
    )


def _rmse_answers():
    (a, b), (ma, mb) = _rmse_medians()
    return Answers(
        right=(a, b),
        wrong={
            "swapped": Wrong("swapped", (b, a)),
            "the means": Wrong("means", (ma, mb)),
            "the other median off": Wrong("other median", (a, 1.25 * b + 0.1)),
            "radians": Wrong("OMC median", (float(np.radians(a)), float(np.radians(b)))),
        },
        expected=(a, b),
        branches=({"OMC": (a, 0.01), "other": (b, 0.01)},),
    )


@register(answers=_rmse_answers)
def check_survey_rmse_by_reference(omc_median, other_median) -> Feedback:
    """The survey in numbers, exercise 2: the median ``rmse_deg`` of the methods validated
    against optical motion capture (``"OMC"`` in the Validation list) and of the other
    methods with an angular RMSE.

    Parameters
    ----------
    omc_median, other_median
        Your two medians, in degrees.
    """
    a1 = survey.load_table_a1()
    omc = a1["validation"].map(lambda v: "OMC" in v)
    deg = a1["rmse_deg"]
    with_deg = deg.notna()
    want = (float(deg[omc & with_deg].median()), float(deg[~omc & with_deg].median()))
    answer = (omc_median, other_median)
    result = close(answer, want, atol=0.01, what="the two medians", unit=" deg")
    if result.ok:
        return Feedback(
            True,
            f"Right: {want[0]:.2f} deg with optical motion capture "
            f"({int((omc & with_deg).sum())} methods), {want[1]:.2f} deg with other references "
            f"({int((~omc & with_deg).sum())} methods).",
        )
    if close(answer, want[::-1], atol=0.01, what="").ok:
        return Feedback(False, "the two values are swapped: OMC first, then the others.")
    means = (float(deg[omc & with_deg].mean()), float(deg[~omc & with_deg].mean()))
    if close(answer, means, atol=0.01, what="").ok:
        return Feedback(False, "these are the means; the exercise asks for the medians.")
    for i, (name, value) in enumerate((("OMC", omc_median), ("other", other_median))):
        single = close(value, want[i], atol=0.01, what=f"the {name} median", unit=" deg")
        if not single.ok:
            return Feedback(
                False,
                f"{single.message} Use the rows with a non-NaN rmse_deg, split by whether "
                "'OMC' is one of the values of the 'validation' list.",
            )
    return result


def _two_unit_sets() -> tuple[set[int], set[int], dict[int, int]]:
    """The answer, the upper-limb references and every reference's unit count."""
    a1 = survey.load_table_a1()
    counts = {int(r["ref"]): survey.sensor_count(r) for _, r in a1.iterrows()}
    upper = {int(r) for r in a1.loc[_upper(a1), "ref"]}
    return {r for r in upper if counts[r] == 2}, upper, counts


def _two_unit_answers():
    expected, upper, counts = _two_unit_sets()
    right = sorted(expected)
    not_upper = min(r for r, c in counts.items() if c == 2 and r not in upper)
    three = min(r for r in upper if counts[r] != 2)
    return Answers(
        right=([f"[{r}]" for r in right],),
        wrong={
            "one missing": Wrong("missing", (right[1:],)),
            "a lower-limb method": Wrong("not upper-limb", ([*right, not_upper],)),
            "another count": Wrong("units", ([*right, three],)),
            "not in the table": Wrong("not references", ([*right, max(counts) + 1],)),
            "unreadable": Wrong("expected reference numbers", ("two units",)),
        },
    )


@register(answers=_two_unit_answers)
def check_survey_two_unit_upper_limb(refs) -> Feedback:
    """The survey in numbers, exercise 3: the reference numbers of the upper-limb methods of
    Table A1 that use exactly two inertial units (:func:`imututorial.io.survey.sensor_count`).

    Parameters
    ----------
    refs
        Your reference numbers (ints, or strings such as ``"[49]"``), in any order.
    """
    expected, upper, counts = _two_unit_sets()
    answer = _refs(refs)
    if answer is None:
        return Feedback(False, f"expected reference numbers such as 49 or '[49]', got {refs!r}")
    if answer == expected:
        return Feedback(True, f"Right: {len(expected)} methods, {_listing(expected)}.")
    unknown = answer - set(counts)
    if unknown:
        return Feedback(False, f"{_listing(unknown)} are not references of Table A1.")
    problems = []
    not_upper = answer - upper
    if not_upper:
        problems.append(f"{_listing(not_upper)} are not upper-limb methods")
    other_count = (answer & upper) - expected
    if other_count:
        problems.append("; ".join(f"[{r}] uses {counts[r]} units" for r in sorted(other_count)))
    missing = expected - answer
    if missing:
        problems.append(f"{len(missing)} upper-limb methods with two units are missing")
    return Feedback(False, "Not yet: " + "; ".join(problems) + ".")


def _validation_abbreviations() -> set[str]:
    a2 = survey.load_table_a2()
    listed = a2[a2["category"].map(lambda c: "validation" in c)]
    return {s.strip() for a in listed["abbreviation"] for s in a.split("/") if s.strip()}


def _glossary_answers():
    expected = sorted(_validation_abbreviations())
    upper = next(a for a in expected if a.upper() != a and a.upper() not in expected)
    return Answers(
        right=(expected,),
        wrong={
            "one missing": Wrong("missing", (expected[1:],)),
            "wrong case": Wrong("case", ([a for a in expected if a != upper] + [upper.upper()],)),
            "an extra one": Wrong("not listed", ([*expected, "IMU"],)),
            "one string": Wrong("missing", (", ".join(expected),)),
        },
    )


@register(answers=_glossary_answers)
def check_glossary_validation_abbreviations(abbreviations) -> Feedback:
    """Glossary, exercise: the abbreviations that Table A2 lists under the category
    Validation (case sensitive, one entry per spelling: ``"opt/OPT"`` counts as two).

    Parameters
    ----------
    abbreviations
        Your abbreviations, in any order.
    """
    expected = _validation_abbreviations()
    if isinstance(abbreviations, str):
        abbreviations = [abbreviations]
    try:
        answer = {str(a).strip() for a in abbreviations}
    except TypeError:
        return Feedback(False, f"expected a list of abbreviations, got {abbreviations!r}")
    if answer == expected:
        return Feedback(
            True, f"Right: {len(expected)} abbreviations, {', '.join(sorted(expected))}."
        )
    lower = {a.lower() for a in expected}
    wrong_case = sorted(a for a in answer - expected if a.lower() in lower)
    if wrong_case:
        return Feedback(
            False,
            f"check the case of {', '.join(wrong_case)}: abbreviations are case sensitive "
            "(mag is the magnetometer, MAG a magnetic tracking system)",
        )
    problems = []
    extra = sorted(answer - expected)
    if extra:
        problems.append(f"not listed under Validation: {', '.join(extra)}")
    missing = expected - answer
    if missing:
        problems.append(f"{len(missing)} of the {len(expected)} abbreviations are missing")
    return Feedback(False, "Not yet: " + "; ".join(problems) + ".")


def _lower_medical() -> tuple[int, int, int]:
    """The count, the count of every lower-limb method, and of the exact word "medical"."""
    a1 = load_table_a1()
    lower = a1.body.map(lambda b: "lower limbs" in b)
    medical = a1.application.map(lambda a: any(x.startswith("medical") for x in a))
    exact = int((lower & a1.application.map(lambda a: "medical" in a)).sum())
    return int((lower & medical).sum()), int(lower.sum()), exact


def _lower_medical_answers():
    want, every, exact = _lower_medical()
    wrong = {
        "every lower-limb method": Wrong("every lower-limb", (every,)),
        "one more": Wrong("not the count", (want + 1,)),
        "not a number": Wrong("expected a count", ("many",)),
    }
    if exact != want:
        wrong["the exact word"] = Wrong("prefix", (exact,))
    return Answers(right=(want,), wrong=wrong, expected=(float(want),))


@register(answers=_lower_medical_answers)
def check_scope_lower_limb_medical(n) -> Feedback:
    """What the survey covers, exercise 1: methods of Table A1 that track the lower limbs
    and name a medical application."""
    want, every, exact = _lower_medical()
    try:
        n = int(n)
    except (TypeError, ValueError):
        return Feedback(False, f"expected a count (an integer), got {n!r}")
    if n == want:
        return Feedback(True, f"Right: {want} methods.")
    if n == every:
        return Feedback(
            False,
            "that counts every lower-limb method: keep only those whose "
            "application starts with 'medical'",
        )
    if n == exact:
        return Feedback(
            False,
            "some applications read 'medical: gait' etc.: match the prefix, not the exact word",
        )
    return Feedback(
        False,
        f"{n} is not the count; filter `body` for 'lower limbs' and "
        "`application` for entries starting with 'medical'",
    )


def _upper_share_by_period(a1: pd.DataFrame) -> tuple[dict, dict, dict]:
    """Per four-year period (start year from Table A1's first year): share, count, of-all."""
    first = int(a1["year"].min())
    start = first + 4 * ((a1["year"].astype(int) - first) // 4)
    upper = _upper(a1)
    share = upper.groupby(start).mean()
    count = upper.groupby(start).sum()
    of_all = count / int(upper.sum())
    as_dict = lambda s: {int(k): float(v) for k, v in s.items()}  # noqa: E731
    return as_dict(share), as_dict(count), as_dict(of_all)


def _upper_share_answers():
    share, count, of_all = _upper_share_by_period(survey.load_table_a1())
    tol = {"rel": 0.0, "floor": 0.005, "radians": False}
    a = dict_answers(
        share,
        **tol,
        others={
            "percentages": ({k: 100 * v for k, v in share.items()}, "percentages"),
            "counts": (count, "counts"),
            "shares of all": (of_all, "shares of all"),
        },
    )
    wrong = dict(a.wrong)
    wrong["other periods"] = Wrong("the periods start", ({k + 1: v for k, v in share.items()},))
    # the periods are not alternatives the exercise tells apart: two of them have the same
    # share (0.4), as with periods of three or five years; confusing them changes nothing
    return dataclasses.replace(a, wrong=wrong, branches=())


@register(answers=_upper_share_answers)
def check_scope_upper_limb_share(shares) -> Feedback:
    """What the survey covers, exercise 2: the share of upper-limb methods per four-year period.

    Parameters
    ----------
    shares
        dict first year of the period → fraction (0-1) of that period's methods of Table A1
        that track the upper limbs; the periods start at the table's first year and are four
        years long (the last one may be shorter).
    """
    share, count, of_all = _upper_share_by_period(survey.load_table_a1())
    if isinstance(shares, dict):
        try:
            shares = {int(k): v for k, v in shares.items()}
        except (TypeError, ValueError):
            return Feedback(False, f"the keys are the periods' first years, got {list(shares)}")
        if set(shares) != set(share):
            return Feedback(
                False,
                f"the periods start at {sorted(share)} (four years from the first year of "
                f"Table A1), got {sorted(shares)}",
            )
    tol = {"unit": "", "rel": 0.0, "floor": 0.005, "radians": False}
    fb = compare_dict(shares, share, what="share", **tol)
    if fb.ok:
        first, last = min(share), max(share)
        return Feedback(
            True,
            f"Right: {share[first]:.0%} in {first}-{first + 3}, {share[last]:.0%} from {last}.",
        )
    for values, message in (
        ({k: 100 * v for k, v in share.items()}, "these are percentages: give fractions (0-1)"),
        (count, "these are counts: divide by the number of methods of each period"),
        (of_all, "these are shares of all upper-limb methods; divide by the period's methods"),
    ):
        if compare_dict(shares, values, what="", **tol).ok:
            return Feedback(False, message)
    return fb
