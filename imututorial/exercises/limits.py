"""Checks for the exercises of the chapter *What limits inertial arm tracking* (the error
budget, :mod:`imututorial.pipelines.budget`)."""

from __future__ import annotations

import dataclasses
import functools

from imututorial.exercises.base import Answers, Feedback, Wrong, how_far, number, register
from imututorial.twin.config import profile

__all__ = ["check_budget_all_row", "check_soft_tissue_doubling"]


def _as_dict(answer, what: str) -> dict | Feedback:
    if not isinstance(answer, dict) or not answer:
        return Feedback(False, f"{what}: expected a dict {{method label: ΔE in mm}}")
    return answer


def _budget_E(result, reference: str):
    e = result.per_subject
    return e[e.reference == reference].set_index(["config", "subject", "method", "run"]).E_mm


def _all_row(result, reference: str = "vicon"):
    """Per method: the mean over subjects and runs of E(realistic) − E(all off)."""
    e = _budget_E(result, reference)
    return (e.xs("realistic") - e.xs("all off")).dropna().groupby(level="method").mean()


@functools.lru_cache(maxsize=1)
def _small_budget():
    """A small budget (one subject, the Vicon lag, method 1 on a short L_EF) for the answers."""
    # lazy: keeps this module's import light
    from imututorial.pipelines import budget as bd

    motion = {**bd.SHORT_RECORDING, "runs": ("L_EF",)}
    return bd.budget(1, ["vicon_lag"], ["m1"], ("L_EF",), motion=motion, progress=False)


def _budget_all_row_answers():
    result = _small_budget()
    want = _all_row(result).to_dict()
    truth = _all_row(result, "truth").to_dict()
    realistic = _budget_E(result, "vicon").xs("realistic").groupby(level="method").mean()
    return Answers(
        right=(result, want),
        wrong={
            "sign": Wrong("sign", (result, {m: -v for m, v in want.items()})),
            "true wrist": Wrong("true wrist", (result, truth)),
            "zero": Wrong("zero", (result, dict.fromkeys(want, 0.0))),
            "E itself": Wrong("E(all off)", (result, realistic.to_dict())),
            "off by 25 %": Wrong("too", (result, {m: 1.25 * v + 0.1 for m, v in want.items()})),
            "a method missing": Wrong("no value", (result, {"2": 1.0})),
            "not a budget": Wrong("BudgetResult", ("not a result", want)),
        },
        expected=tuple(want.values()),
    )


@register(answers=_budget_all_row_answers)
def check_budget_all_row(result, dE_all) -> Feedback:
    """Limits, exercise 1: for every method of a
    :class:`~imututorial.pipelines.budget.BudgetResult`, the mean over subjects and runs of
    E(realistic) − E(all off) against the Vicon wrist (mm),
    computed from ``result.per_subject`` (``{method label: ΔE}``).

    The expected values come from ``result.per_subject`` itself, not from the budget's
    summary: comparing the answer with the ``all`` row is the student's part.
    """
    # lazy: keeps this module's import light
    from imututorial.pipelines.budget import BudgetResult

    if not isinstance(result, BudgetResult):
        return Feedback(
            False, "result: expected the BudgetResult that imututorial.pipelines.budget made"
        )
    answer = _as_dict(dE_all, "dE_all")
    if isinstance(answer, Feedback):
        return answer
    if "all off" not in _budget_E(result, "vicon").index.get_level_values("config"):
        return Feedback(False, "this budget has no 'all off' configuration")
    want, want_truth = _all_row(result), _all_row(result, "truth")
    realistic = _budget_E(result, "vicon").xs("realistic").groupby(level="method").mean()
    missing = sorted(set(want.index) - set(map(str, answer)))
    if missing:
        return Feedback(False, f"no value for method(s) {missing} (keys: the method labels)")
    answer = {str(k): v for k, v in answer.items()}
    for m, exp in want.items():
        got = number(answer.get(m), f"dE_all[{m!r}]")
        if isinstance(got, Feedback):
            return got
        if abs(got - exp) < 0.05:
            continue
        if abs(got + exp) < 0.05:
            return Feedback(False, f"method {m}: the sign is flipped (realistic minus all off)")
        if abs(got - want_truth[m]) < 0.05:
            return Feedback(False, f"method {m}: that is against the true wrist; use 'vicon'")
        if abs(got - realistic[m]) < 0.05:
            return Feedback(False, f"method {m}: that is E(realistic) itself: subtract E(all off)")
        if got == 0:
            return Feedback(False, f"method {m}: ΔE is zero: did both configurations run?")
        return Feedback(False, f"method {m}: ΔE is {how_far(got, exp, 0.05)}")
    return Feedback(
        True,
        "Right: "
        + ", ".join(f"method {m}: {v:+.2f} mm" for m, v in want.items())
        + ". Now compare it with the budget's 'all' row (result.summary).",
    )


#: The setting of exercise 2: subject 0 of seed 0, method 4, L_EF on the short recording,
#: against the true wrist; the forearm's flexion coupling (tilt) doubled. (The upper arm's
#: axial lag acts on humeral axial rotation, which none of the scored runs has: doubling it
#: changed nothing.)
DOUBLING = {
    "method": "m4",
    "run": "L_EF",
    "reference": "truth",
    "field": "forearm_flexion_tilt",
    "doubled": (0.02, 0.06),
}


@functools.lru_cache(maxsize=1)
def _doubling_E() -> dict[str, dict[str, float]]:
    """E (mm) per reference of ``ideal``, the soft tissue on, and on with the coupling doubled."""
    # lazy: keeps this module's import light
    from imututorial.pipelines import budget as bd
    from imututorial.pipelines.population import evaluate_subject

    run = DOUBLING["run"]
    ideal = profile("ideal")
    ideal = ideal.replace(
        motion=dataclasses.replace(ideal.motion, **bd.SHORT_RECORDING, runs=(run,))
    )
    on = bd.switch(ideal, "soft_tissue", True)
    double = on.replace(
        soft_tissue=dataclasses.replace(on.soft_tissue, **{DOUBLING["field"]: DOUBLING["doubled"]})
    )

    def E(cfg) -> dict[str, float]:
        rows, _ = evaluate_subject(cfg, 0, 0, [DOUBLING["method"]], [run], "authors_code")
        return {r["reference"]: r["E_mm"] for r in rows}

    return {"ideal": E(ideal), "normal": E(on), "double": E(double)}


def _doubling(reference: str = DOUBLING["reference"]) -> tuple[float, float]:
    e = _doubling_E()
    base = e["ideal"][reference]
    return e["normal"][reference] - base, e["double"][reference] - base


def _doubling_answers():
    normal, double = _doubling()
    vn, vd = _doubling("vicon")
    e = _doubling_E()
    ref = DOUBLING["reference"]
    return Answers(
        right=({"normal": normal, "double": double},),
        wrong={
            "swapped": Wrong("swapped", ({"normal": double, "double": normal},)),
            "sign": Wrong("sign", ({"normal": -normal, "double": -double},)),
            "zero": Wrong("zero", ({"normal": 0.0, "double": 0.0},)),
            "double as normal": Wrong("double", ({"normal": normal, "double": normal},)),
            "against Vicon": Wrong("Vicon", ({"normal": vn, "double": vd},)),
            "E itself": Wrong(
                "E itself", ({"normal": e["normal"][ref], "double": e["double"][ref]},)
            ),
            "a list": Wrong("expected a dict", ([normal, double],)),
        },
        expected=(normal, double),
        branches=({"normal": (normal, 0.05), "double": (double, 0.05), "zero": (0.0, 0.05)},),
    )


@register(answers=_doubling_answers)
def check_soft_tissue_doubling(dE) -> Feedback:
    """Limits, exercise 2: ΔE (mm, method 4, L_EF, short recording, subject 0 of seed 0,
    against the true wrist) of the soft tissue switched on alone from ``ideal``, as in the
    profile and with the forearm's flexion tilt doubled to (0.02, 0.06):
    ``{"normal": ΔE, "double": ΔE}``."""
    if not isinstance(dE, dict) or set(dE) != {"normal", "double"}:
        return Feedback(False, 'expected a dict {"normal": ΔE, "double": ΔE} in mm')
    got = {}
    for key in ("normal", "double"):
        g = number(dE[key], f"dE[{key!r}]")
        if isinstance(g, Feedback):
            return g
        got[key] = g
    normal, double = _doubling()
    exp = {"normal": normal, "double": double}
    e = _doubling_E()
    ref = DOUBLING["reference"]

    def near(values) -> bool:
        return all(abs(got[k] - values[k]) < 0.05 for k in exp)

    if near(exp):
        ratio = double / normal
        return Feedback(
            True,
            f"Right: {normal:+.2f} mm as in the profile, {double:+.2f} mm doubled "
            f"(a ratio of {ratio:.2f}; compare it with 2).",
        )
    vn, vd = _doubling("vicon")
    for values, message in (
        ({"normal": 0.0, "double": 0.0}, "both are zero: did the soft tissue reach the twin?"),
        ({"normal": double, "double": normal}, "normal and double are swapped"),
        ({"normal": -normal, "double": -double}, "the sign is flipped (with minus without)"),
        ({"normal": vn, "double": vd}, "that is against the Vicon cluster; use the true wrist"),
        ({k: e[k][ref] for k in exp}, "that is E itself: give ΔE, minus E of ideal_short"),
    ):
        if near(values):
            return Feedback(False, message)
    if abs(got["double"] - got["normal"]) < 0.05:
        return Feedback(
            False, "double equals normal: did the doubled tilt reach soft_tissue (replace it)?"
        )
    for key in ("normal", "double"):
        if abs(got[key] - exp[key]) >= 0.05:
            return Feedback(False, f"{key}: ΔE is {how_far(got[key], exp[key], 0.05)}")
    return Feedback(False, "ΔE is off")  # not reached: one entry is off
