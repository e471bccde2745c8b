"""Checks for the exercises of the chapter *What limits inertial arm tracking* (the error
budget, :mod:`imututorial.pipelines.budget`)."""

from __future__ import annotations

import dataclasses
import functools

from imututorial.exercises.base import Feedback, number, register
from imututorial.twin.config import profile

__all__ = ["check_budget_all_row", "check_soft_tissue_doubling"]


def _as_dict(answer, what: str) -> dict | Feedback:
    if not isinstance(answer, dict) or not answer:
        return Feedback(False, f"{what}: expected a dict {{method label: ΔE in mm}}")
    return answer


@register
def check_budget_all_row(result, dE_all) -> Feedback:
    """Limits, exercise 1: for every method of a
    :class:`~imututorial.pipelines.budget.BudgetResult`, the mean over subjects and runs of
    E(realistic) − E(all off) against the Vicon wrist (mm),
    computed from ``result.per_subject`` (``{method label: ΔE}``)."""
    # lazy: keeps this module's import light
    from imututorial.pipelines.budget import BudgetResult

    if not isinstance(result, BudgetResult):
        return Feedback(
            False, "result: expected the BudgetResult that imututorial.pipelines.budget made"
        )
    answer = _as_dict(dE_all, "dE_all")
    if isinstance(answer, Feedback):
        return answer
    e = result.per_subject
    e = e[e.reference == "vicon"].set_index(["config", "subject", "method", "run"]).E_mm
    if "all off" not in e.index.get_level_values("config"):
        return Feedback(False, "this budget has no 'all off' configuration")
    diff = (e.xs("realistic") - e.xs("all off")).dropna()
    want = diff.groupby(level="method").mean()
    truth = result.per_subject[result.per_subject.reference == "truth"]
    truth = truth.set_index(["config", "subject", "method", "run"]).E_mm
    want_truth = (truth.xs("realistic") - truth.xs("all off")).groupby(level="method").mean()
    missing = sorted(set(want.index) - set(map(str, answer)))
    if missing:
        return Feedback(False, f"no value for method(s) {missing} (keys: the method labels)")
    for m, exp in want.items():
        got = number(answer.get(m), f"dE_all[{m!r}]")
        if isinstance(got, Feedback):
            return got
        if abs(got + exp) < 0.05 and abs(exp) > 0.05:
            return Feedback(False, f"method {m}: the sign is flipped (on minus off, not off − on)")
        if abs(got - want_truth[m]) < 0.05 and abs(got - exp) >= 0.05:
            return Feedback(False, f"method {m}: that is against the true wrist; use 'vicon'")
        if abs(got - exp) >= 0.05:
            return Feedback(False, f"method {m}: ΔE = {got:.2f} mm, expected {exp:.2f} mm")
    d = result.summary
    d = d[(d.source == "all") & (d.reference == "vicon")].groupby("method").dE_mean_mm.mean()
    agree = all(abs(d[m] - want[m]) < 1e-9 for m in want.index)
    return Feedback(
        True,
        "Right: "
        + ", ".join(f"method {m}: {v:+.2f} mm" for m, v in want.items())
        + (" — the same as the budget's 'all' row." if agree else "."),
    )


#: The setting of exercise 2: subject 0 of seed 0, method 4, L_EF on the short recording,
#: against the true wrist.
DOUBLING = {"method": "m4", "run": "L_EF", "reference": "truth", "upper_arm_axial": (0.5, 0.7)}


@functools.lru_cache(maxsize=1)
def _doubling() -> tuple[float, float]:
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
        soft_tissue=dataclasses.replace(on.soft_tissue, upper_arm_axial=DOUBLING["upper_arm_axial"])
    )

    def E(cfg) -> float:
        rows, _ = evaluate_subject(cfg, 0, 0, [DOUBLING["method"]], [run], "authors_code")
        return next(r["E_mm"] for r in rows if r["reference"] == DOUBLING["reference"])

    base = E(ideal)
    return E(on) - base, E(double) - base


@register
def check_soft_tissue_doubling(dE) -> Feedback:
    """Limits, exercise 2: ΔE (mm, method 4, L_EF, short recording, subject 0 of seed 0,
    against the true wrist) of the soft tissue switched on alone from ``ideal``, as in the
    profile and with the upper-arm axial lag doubled to (0.5, 0.7):
    ``{"normal": ΔE, "double": ΔE}``."""
    if not isinstance(dE, dict) or set(dE) != {"normal", "double"}:
        return Feedback(False, 'expected a dict {"normal": ΔE, "double": ΔE} in mm')
    normal, double = _doubling()
    for key, exp in (("normal", normal), ("double", double)):
        got = number(dE[key], f"dE[{key!r}]")
        if isinstance(got, Feedback):
            return got
        if abs(got + exp) < 0.05 and abs(exp) > 0.05:
            return Feedback(False, f"{key}: the sign is flipped (with minus without)")
        if abs(got - exp) >= 0.05:
            return Feedback(False, f"{key}: ΔE = {got:.2f} mm, expected {exp:.2f} mm")
    ratio = double / normal if normal else float("nan")
    return Feedback(
        True,
        f"Right: {normal:+.2f} mm as in the profile, {double:+.2f} mm doubled "
        f"(a ratio of {ratio:.2f}; compare it with 2).",
    )
