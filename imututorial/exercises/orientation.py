"""Checks for the exercises of methods 1-3 (the orientation filters).

The exercises run on :func:`~imututorial.exercises.inputs.method_twin`, a small twin (three
left-arm runs with two slow and two fast repetitions each), so that a check takes a few
seconds at most; the expected values come from a private module a student is not pointed to
(cached). :mod:`imututorial.exercises.chapters` lists these checks too.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from imututorial.exercises import _answers, inputs
from imututorial.exercises.base import Answers, Feedback, Wrong, how_far, register
from imututorial.exercises.inputs import compare_dict, dict_answers, hints

__all__ = [
    "check_m1_disturbance",
    "check_m1_gain_scaling",
    "check_m1_held",
    "check_m1_variants",
    "check_m2_continuity",
    "check_m2_full_jacobian",
    "check_m2_r_quat",
    "check_m2_tau",
    "check_m3_causal",
    "check_m3_k_sweep",
    "check_m3_lever_arm",
    "check_m3_no_linear_acceleration",
]


# ------------------------------------------------------------------------------- methods 1-3
def _upper_arm(message_of: str = "forearm"):
    return (
        f"these are the upper arm's errors: the exercise asks for the {message_of}"
        " (units/L_lower_arm)"
    )


_FA = {"rel": 0.02, "floor": 0.05}
#: the same library call on the same twin: a tight tolerance tells the variants apart
_TIGHT = {"rel": 0.001, "floor": 0.005}


def _m1_gain_answers():
    return dict_answers(_answers.m1_gain(), others={"kg only": (_answers.m1_gain(True), "kg only")})


@register(answers=_m1_gain_answers)
def check_m1_gain_scaling(errors) -> Feedback:
    """Method 1, exercise 1: mean forearm error (°) on L_SF of ``method_twin()`` per factor.

    ``errors``: dict factor → error, factors 1e-3, 1, 1e3, 1e6 multiplying both ``kg`` and
    ``km`` of ``m1.Params.paper()``.
    """
    fb = compare_dict(errors, _answers.m1_gain(), what="forearm error")
    if fb.ok:
        return Feedback(
            True,
            "Right: small gains follow the measurements (linear acceleration), large ones "
            "trust the gyroscope and drift.",
        )
    return hints(errors, fb, [(lambda: _answers.m1_gain(True), "you scaled kg only: multiply "
                                "kg and km together")])  # fmt: skip


def _m1_disturbance_answers():
    clean = _answers.m1_disturbance(False)
    return dict_answers(
        _answers.m1_disturbance(),
        **_TIGHT,
        others={"no disturbance": (clean, "without the disturbance")},
    )


@register(answers=_m1_disturbance_answers)
def check_m1_disturbance(errors) -> Feedback:
    """Method 1, exercise 2: mean error (°) per preset with the magnetic disturbance.

    ``errors``: dict ``"paper"``/``"authors_code"`` → mean error over the three runs and both
    segments of ``method_twin(disturbance=True)``.
    """
    fb = compare_dict(errors, _answers.m1_disturbance(), what="mean error", **_TIGHT)
    if fb.ok:
        return Feedback(
            True, "Right: now compare with method_twin() (no disturbance) for each preset."
        )
    return hints(
        errors,
        fb,
        [
            (
                lambda: _answers.m1_disturbance(False),
                "these are the errors without the disturbance: use disturbance=True",
            )
        ],
        **_TIGHT,
    )


def _m1_variants_answers():
    other = "L_SF" if _answers.M1_VARIANTS_RUN != "L_SF" else "L_EF"
    return dict_answers(
        _answers.m1_variants(),
        **_TIGHT,
        others={
            "upper arm": (_answers.m1_variants("upper_arm"), "upper arm"),
            "other run": (_answers.m1_variants(run=other), f"{other} run"),
        },
    )


@register(answers=_m1_variants_answers)
def check_m1_variants(errors) -> Feedback:
    """Method 1, exercise 3: mean forearm error (°) on L_SA of ``method_twin()``.

    ``errors``: dict ``"paper"`` (the preset), ``"exact"`` (``discretization="exact"``),
    ``"current"`` (``gyro_sample="current"``) → forearm error.
    """
    exp = _answers.m1_variants()
    fb = compare_dict(errors, exp, what="forearm error", **_TIGHT)
    if fb.ok:
        spread = max(exp.values()) - min(exp.values())
        return Feedback(True, f"Right: the variants differ by {spread:.2f}° at most.")
    run = _answers.M1_VARIANTS_RUN
    return hints(
        errors,
        fb,
        [
            (lambda: _answers.m1_variants("upper_arm"), _upper_arm()),
            *(
                (lambda r=r: _answers.m1_variants(run=r), f"that is the {r} run: use {run}")
                for r in inputs.METHOD_RUNS
                if r != run
            ),
        ],
        **_TIGHT,
    )


def _m1_held_answers():
    on, off = _answers.m1_held()
    a = dict_answers(
        on,
        rel=0.0,
        floor=0.5,
        radians=False,
        others={"continuity off": (off, "continuity=False")},
    )
    wrong = dict(a.wrong)
    if not any(off.values()):  # nothing is held with the rule off: zero is that mistake
        wrong.pop("zero")
    return dataclasses.replace(a, wrong=wrong)


@register(answers=_m1_held_answers)
def check_m1_held(held) -> Feedback:
    """Method 1, exercise 4: samples held per segment (``diag["held"].sum()``) on L_SA.

    ``held``: dict ``"upper_arm"``/``"forearm"`` → count, ``m1.Params.paper()`` with
    ``continuity=True`` on ``method_twin()`` (true world directions as references).
    """
    on, off = _answers.m1_held()
    tol = {"unit": "", "rel": 0.0, "floor": 0.5, "radians": False}
    fb = compare_dict(held, on, what="held samples", **tol)
    if fb.ok:
        return Feedback(True, f"Right: {on} samples held.")
    if isinstance(held, Mapping) and compare_dict(held, off, what="h", **tol).ok:
        return Feedback(False, "these are the counts with continuity=False (nothing is held)")
    return fb


def _m2_jacobian_answers():
    return dict_answers(
        _answers.m2_jacobian(),
        **_TIGHT,
        others={"upper arm": (_answers.m2_jacobian("upper_arm"), "upper arm")},
    )


@register(answers=_m2_jacobian_answers)
def check_m2_full_jacobian(errors) -> Feedback:
    """Method 2, exercise 1: forearm error (°) on L_SF with ``jacobian="transition"``/``"full"``.

    ``errors``: dict ``"transition"``/``"full"`` → forearm error with ``m2.Params.paper()``.
    """
    exp = _answers.m2_jacobian()
    fb = compare_dict(errors, exp, what="forearm error", **_TIGHT)
    if fb.ok:
        return Feedback(True, f"Right: the cross term changes the error by "
                        f"{abs(exp['full'] - exp['transition']):.2f}°.")  # fmt: skip
    return hints(errors, fb, [(lambda: _answers.m2_jacobian("upper_arm"), _upper_arm())], **_TIGHT)


def _m2_tau_answers():
    exp, raised = _answers.m2_tau(), _answers.m2_tau(_answers.Q_OMEGA_RAISED)
    first = dict_answers(
        exp,
        **_TIGHT,
        others={
            "decay off": (_answers.m2_tau(1.0, False), "omega_decay=False"),
            "raised for the preset": (raised, "q_omega raised"),
            "upper arm": (_answers.m2_tau(segment="upper_arm"), "upper arm"),
        },
    )
    wrong = {f"errors: {k}": Wrong(w.says, (*w.args, raised)) for k, w in first.wrong.items()}
    wrong["raised: the preset's"] = Wrong("multiply q_omega", (exp, exp))
    wrong["raised: decay off"] = Wrong(
        "omega_decay=False", (exp, _answers.m2_tau(_answers.Q_OMEGA_RAISED, False))
    )
    reversed_raised = dict(zip(raised, list(raised.values())[::-1], strict=True))
    wrong["raised: swapped"] = Wrong("swapped", (exp, reversed_raised))
    tol = {k: max(_TIGHT["floor"], _TIGHT["rel"] * abs(v)) for k, v in raised.items()}
    return Answers(
        right=(exp, raised),
        wrong=wrong,
        expected=(*exp.values(), *raised.values()),
        branches=(*first.branches, {k: (v, tol[k]) for k, v in raised.items()}),
    )


@register(answers=_m2_tau_answers)
def check_m2_tau(errors, raised) -> Feedback:
    """Method 2, exercise 2: forearm error (°) on L_EF per ``tau`` (0.05, 0.5, 5 s).

    ``errors``: dict τ → error with ``m2.Params.paper()`` (the decay of Eq. 10 on) and
    ``tau=τ``; ``raised``: the same with ``q_omega`` multiplied by 100.
    """
    exp = _answers.m2_tau()
    fb = compare_dict(errors, exp, what="forearm error (errors)", **_TIGHT)
    fb = hints(
        errors,
        fb,
        [
            (
                lambda: _answers.m2_tau(1.0, False),
                "errors: with omega_decay=False τ has no effect (ω is a random walk); keep the "
                "paper's decay on and vary only tau",
            ),
            (
                lambda: _answers.m2_tau(_answers.Q_OMEGA_RAISED),
                "errors: these are with q_omega raised; errors is with the preset's q_omega",
            ),
            (lambda: _answers.m2_tau(segment="upper_arm"), _upper_arm()),
        ],
        **_TIGHT,
    )
    if not fb.ok:
        return fb
    exp_r = _answers.m2_tau(_answers.Q_OMEGA_RAISED)
    fb = compare_dict(raised, exp_r, what="forearm error (raised)", **_TIGHT)
    fb = hints(
        raised,
        fb,
        [
            (
                lambda: _answers.m2_tau(_answers.Q_OMEGA_RAISED, False),
                "raised: with omega_decay=False τ has no effect; keep the decay on",
            ),
            (
                lambda: _answers.m2_tau(),
                "raised: these are with the preset's q_omega: multiply q_omega by 100",
            ),
        ],
        **_TIGHT,
    )
    if not fb.ok:
        return fb
    spread = max(exp.values()) - min(exp.values())
    spread_r = max(exp_r.values()) - min(exp_r.values())
    return Feedback(
        True,
        f"Right: τ moves the error by {spread:.2f}° with the preset's q_omega and by "
        f"{spread_r:.2f}° once q_omega is raised: the rate model matters only while the "
        "filter leans on its prediction.",
    )


def _m2_r_quat_answers():
    return dict_answers(
        _answers.m2_r_quat(),
        **_TIGHT,
        others={"upper arm": (_answers.m2_r_quat("upper_arm"), "upper arm")},
    )


@register(answers=_m2_r_quat_answers)
def check_m2_r_quat(errors) -> Feedback:
    """Method 2, exercise 3: forearm error (°) on L_EF with ``r_quat`` × 1, 0.1, 0.01, 0.001."""
    fb = compare_dict(errors, _answers.m2_r_quat(), what="forearm error", **_TIGHT)
    return hints(errors, fb, [(lambda: _answers.m2_r_quat("upper_arm"), _upper_arm())], **_TIGHT)


def _m2_continuity_answers():
    run = _answers.M2_CONTINUITY_RUN
    others = {
        f"{r} run": (_answers.m2_continuity(r), f"the {r} run")
        for r in inputs.METHOD_RUNS
        if r != run
    }
    others["upper arm"] = (_answers.m2_continuity(segment="upper_arm"), "upper arm")
    return dict_answers(_answers.m2_continuity(), **_FA, others=others)


@register(answers=_m2_continuity_answers)
def check_m2_continuity(errors) -> Feedback:
    """Method 2, exercise 4 (twin part): forearm error (°) on L_SF, ``continuity`` True/False."""
    run = _answers.M2_CONTINUITY_RUN
    fb = compare_dict(errors, _answers.m2_continuity(), what="forearm error", **_FA)
    return hints(
        errors,
        fb,
        [
            *(
                (lambda r=r: _answers.m2_continuity(r), f"that is the {r} run: use {run}")
                for r in inputs.METHOD_RUNS
                if r != run
            ),
            (lambda: _answers.m2_continuity(segment="upper_arm"), _upper_arm()),
        ],
        **_FA,
    )


def _swap_variants(errors: Mapping) -> dict:
    return {(("perfect" if v == "pure" else "pure"), k): e for (v, k), e in errors.items()}


def _m3_k_answers():
    exp = _answers.m3_k()
    a = dict_answers(
        exp,
        **_TIGHT,
        others={
            "pure and perfect swapped": (_swap_variants(exp), "pure and perfect are swapped"),
            "L_EF run": (_answers.m3_k("L_EF"), "L_EF run"),
        },
    )
    # the branches the exercise compares: the two variants at every k, the k of each variant
    tol = {key: max(_TIGHT["floor"], _TIGHT["rel"] * abs(v)) for key, v in exp.items()}
    at_k = tuple({v: (exp[(v, k)], tol[(v, k)]) for v in ("pure", "perfect")} for k in _answers.KS)
    per_variant = tuple(
        {k: (exp[(v, k)], tol[(v, k)]) for k in _answers.KS} for v in ("pure", "perfect")
    )
    return dataclasses.replace(a, branches=at_k + per_variant)


@register(answers=_m3_k_answers)
def check_m3_k_sweep(errors) -> Feedback:
    """Method 3, exercise 1: forearm error (°) on L_SF per ``(variant, k)``.

    ``errors``: dict ``(variant, k)`` → forearm error of ``m3.track``, variants ``"pure"``,
    ``"perfect"`` and k in 10, 25, 50, 100, 200, 400.
    """
    exp = _answers.m3_k()
    fb = compare_dict(errors, exp, what="forearm error", **_TIGHT)
    if fb.ok:
        best = {v: min(_answers.KS, key=lambda k, v=v: exp[(v, k)]) for v in ("pure", "perfect")}
        return Feedback(
            True, f"Right: best k is {best['pure']} (pure), {best['perfect']} (perfect)."
        )
    if isinstance(errors, Mapping) and set(errors) == set(exp):
        swapped = {(("perfect" if v == "pure" else "pure"), k): e for (v, k), e in errors.items()}
        if compare_dict(swapped, exp, what="", **_TIGHT).ok:
            return Feedback(False, "pure and perfect are swapped")
    return hints(errors, fb, [(lambda: _answers.m3_k("L_EF"), "that is the L_EF run: use L_SF")],
                  **_TIGHT)  # fmt: skip


def _m3_lever_arm_answers():
    exp = np.array(_answers.true_fractions())
    a = _answers._twin().config.anthropometry
    return Answers(
        right=(tuple(exp),),
        wrong={
            "sign": Wrong("wrong sign", (tuple(-exp),)),
            "swapped": Wrong("swapped", (tuple(exp[::-1]),)),
            "not divided": Wrong(
                "divide", ((exp[0] * a.forearm * 1000, exp[1] * a.upper_arm * 1000),)
            ),
            "complement": Wrong("distance", (tuple(1.0 - exp),)),
            "zero": Wrong("off", ((0.0, 0.0),)),
        },
        expected=tuple(exp),
        branches=({"forearm": (exp[0], 0.01), "upper arm": (exp[1], 0.01)},),
    )


@register(answers=_m3_lever_arm_answers)
def check_m3_lever_arm(lever_arm_fraction) -> Feedback:
    """Method 3, exercise 2: the twin's true ``lever_arm_fraction`` ``(forearm, upper arm)``.

    From ``twin.sensors.mounts(config.anthropometry)``: the distance of each unit from its
    segment's proximal joint along the segment, as a fraction of the segment length.
    """
    try:
        a = np.asarray(lever_arm_fraction, dtype=float)
    except (TypeError, ValueError):
        return Feedback(False, f"expected two fractions, got {lever_arm_fraction!r}")
    if a.shape != (2,):
        return Feedback(False, "expected two fractions: (forearm, upper arm)")
    exp = np.array(_answers.true_fractions())
    if np.allclose(a, exp, atol=0.01):
        return Feedback(True, f"Right: {exp[0]:.2f} of the forearm, {exp[1]:.2f} of the upper arm.")
    if np.allclose(-a, exp, atol=0.01):
        return Feedback(False, "wrong sign: the fraction is a positive distance down the segment")
    if np.allclose(a[::-1], exp, atol=0.01):
        return Feedback(False, "swapped: the order is (forearm, upper arm)")
    if np.any(a > 1.5):
        return Feedback(False, "a fraction of the segment length is below 1: divide by the length")
    if np.allclose(1.0 - a, exp, atol=0.01):
        return Feedback(
            False, "that is the distance from the distal joint: measure from the proximal one"
        )
    worst = int(np.argmax(np.abs(a - exp)))
    name = ("the forearm's", "the upper arm's")[worst]
    return Feedback(False, f"{name} fraction is off: it is {how_far(a[worst], exp[worst], 0.01)}")


def _m3_no_linear_acceleration_answers():
    return dict_answers(
        _answers.m3_linear_acceleration(),
        **_TIGHT,
        others={
            "with linear acceleration": (
                _answers.m3_linear_acceleration(True),
                "with linear acceleration",
            )
        },
    )


@register(answers=_m3_no_linear_acceleration_answers)
def check_m3_no_linear_acceleration(errors) -> Feedback:
    """Method 3, exercise 3: forearm error (°) on L_EF per variant, no linear acceleration.

    ``errors``: dict ``"pure"``/``"perfect"`` → forearm error on
    ``method_twin(linear_acceleration=False)`` with ``m3.Params.paper(variant)``.
    """
    without = _answers.m3_linear_acceleration()
    fb = compare_dict(errors, without, what="forearm error", **_TIGHT)
    if fb.ok:
        gap = abs(without["pure"] - without["perfect"])
        return Feedback(True, f"Right: pure and perfect are {gap:.2f}° apart now.")
    return hints(
        errors,
        fb,
        [
            (
                lambda: _answers.m3_linear_acceleration(True),
                "these are with linear acceleration: use linear_acceleration=False",
            )
        ],
        **_TIGHT,
    )


def _m3_causal_answers():
    return dict_answers(_answers.m3_causal(), **_FA)


@register(answers=_m3_causal_answers)
def check_m3_causal(errors) -> Feedback:
    """Method 3, exercise 4: forearm error (°) on L_EF, authors' perfect, zero-phase vs causal.

    ``errors``: dict ``"zero_phase"`` (``Params.authors_code("perfect")``) and ``"causal"``
    (with ``prefilter="causal"``) → forearm error.
    """
    exp = _answers.m3_causal()
    fb = compare_dict(errors, exp, what="forearm error", **_FA)
    if fb.ok:
        d = exp["causal"] - exp["zero_phase"]
        return Feedback(True, f"Right: the causal filter costs {d:+.2f}°.")
    return fb
