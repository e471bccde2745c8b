"""Checks for the exercises of methods 4, 5 and 6 and of the comparison chapter.

The inputs are public: :func:`~imututorial.exercises.inputs.method_twin` (the small twin of
the method exercises, also with other seeds) and
:func:`~imututorial.exercises.inputs.method_arm` (the input of methods 4 and 5 for one of its
runs, camera included). The expected values are computed with the
package in a private module; the pinhole and sigma-point checks compute theirs here, in a
few lines. *E against the truth* is the paper's *E* (Eq. 28) of the wrist against the twin's
true wrist relative to the true shoulder, aligned with ``mode="proper"``, as
:func:`imututorial.pipelines.reproduce.truth_errors` computes it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from imututorial.exercises import _answers
from imututorial.exercises.base import Answers, Feedback, Wrong, how_far, register
from imututorial.exercises.base import number as _number
from imututorial.exercises.inputs import compare_dict, dict_answers, hints

__all__ = [
    "check_all_disturbance_growth",
    "check_all_seed_spread",
    "check_m4_camera_gate",
    "check_m4_camera_heading",
    "check_m4_pinhole_linearisation",
    "check_m5_alpha",
    "check_m5_clavicle",
    "check_m5_peculiarities",
    "check_m6_streaming",
]

_MM = {"unit": " mm", "rel": 0.02, "floor": 0.05, "radians": False}
_CAMERA_MM = {**_MM, "rel": 0.002, "floor": 0.01}
#: the seed study's means are the same library calls on the same twins: close methods (a
#: few hundredths of a mm apart) are told apart
_SEED_MM = {**_MM, "rel": 1e-4, "floor": 1e-3}


# ------------------------------------------------------------------------------- method 4
def _m4_camera_heading_answers():
    return dict_answers(
        _answers.m4_aids(),
        **_CAMERA_MM,
        others={
            "no disturbance": (_answers.m4_aids(disturbance=False), "without the disturbance"),
            "against Vicon": (_answers.m4_aids(against="vicon"), "Vicon"),
        },
    )


@register(answers=_m4_camera_heading_answers)
def check_m4_camera_heading(errors) -> Feedback:
    """Method 4, exercise 1: *E* (mm) against the truth on L_SF with the magnetic disturbance.

    ``errors``: dict ``"camera"`` (``m4.Params.paper()`` on ``method_arm("L_SF", tw)``),
    ``"no camera"`` (``with_camera(arm, None)``) and ``"no heading"`` (with the camera,
    ``use_heading=False``) → *E*, for ``tw = method_twin(disturbance=True)``.
    """
    exp = _answers.m4_aids()
    # the camera changes E by a few tenths of a millimetre here, and the answer is the same
    # library call on the same twin: a tolerance of 0.2 % tells the entries apart
    fb = compare_dict(errors, exp, what="E against the truth", **_CAMERA_MM)
    if fb.ok:
        clean = _answers.m4_aids(disturbance=False)
        return Feedback(
            True,
            f"Right: without the camera the disturbance costs "
            f"{exp['no camera'] - clean['no camera']:+.2f} mm, with it "
            f"{exp['camera'] - clean['camera']:+.2f} mm; dropping the heading instead gives "
            f"{exp['no heading']:.2f} mm.",
        )
    return hints(
        errors,
        fb,
        [
            (
                lambda: _answers.m4_aids(disturbance=False),
                "these are the errors without the disturbance: use method_twin(disturbance=True)",
            ),
            (
                lambda: _answers.m4_aids(against="vicon"),
                "this is E against the Vicon cluster (Table 1); the exercise asks for E "
                "against the twin's true wrist (relative to the true shoulder)",
            ),
        ],
        rel=0.02,
        floor=0.05,
    )


def _m4_camera_gate_answers():
    rej, used, _ = _answers.m4_gate()
    return dict_answers(
        rej, rel=0.0, floor=0.5, radians=False, others={"frames used": (used, "frames used")}
    )


@register(answers=_m4_camera_gate_answers)
def check_m4_camera_gate(rejected) -> Feedback:
    """Method 4, exercise 2: camera frames rejected on L_SF of ``method_twin()`` per gate.

    ``rejected``: dict ``camera_gate`` → ``diagnostics["camera_rejected"].sum()`` for gates
    ``np.inf``, 1 and 0.1 (``m4.Params.paper()`` otherwise) on ``method_arm("L_SF")``.
    """
    rej, used, frames = _answers.m4_gate()
    if isinstance(rejected, Mapping):
        rejected = {float(k): v for k, v in rejected.items()}
    fb = compare_dict(
        rejected, rej, what="rejected frames", unit="", rel=0.0, floor=0.5, radians=False
    )
    if fb.ok:
        return Feedback(
            True,
            f"Right: of the {frames} frames, the gate of 1 keeps {used[1.0]} and the gate of "
            f"0.1 keeps {used[0.1]}; with no gate every frame is used.",
        )
    if isinstance(rejected, Mapping) and set(rejected) == set(used):
        if compare_dict(rejected, used, what="", rel=0.0, floor=0.5).ok:
            return Feedback(
                False, "these are the frames used; the exercise asks for the frames rejected"
            )
    return fb


# ------------------------------------------------------------------------------- method 6
def _m6_streaming_answers():
    whole, provisional = _answers.m6_streaming()
    return Answers(
        right=(whole,),
        wrong={
            "provisional": Wrong("provisional", (provisional,)),
            "a sample short": Wrong("shape", (whole[:-1],)),
            "state not passed": Wrong("final_state", (whole + 1.0,)),
            "metres": Wrong("metres", (whole / 1000.0,)),
        },
    )


@register(answers=_m6_streaming_answers)
def check_m6_streaming(wrist_mm) -> Feedback:
    """Method 6, exercise 4: the wrist (n, 3) mm of ``Params.sliding(0.25)`` on
    ``method_arm("L_SF")`` run in pieces of 100 samples, each continued with the last one's
    ``final_state``, rebuilt from the final outputs and each next piece's
    ``diagnostics["revised_wrist_mm"]``.
    """
    whole, provisional = _answers.m6_streaming()
    try:
        got = np.asarray(wrist_mm, dtype=float)
    except (TypeError, ValueError):
        return Feedback(False, f"expected an array of shape {whole.shape}, got {wrist_mm!r}")
    if got.shape != whole.shape:
        return Feedback(False, f"expected shape {whole.shape} (every sample), got {got.shape}")
    if np.allclose(got, whole, atol=1e-6):
        diff = np.abs(provisional - whole).max()
        return Feedback(
            True,
            f"Right: the pieces equal one run. Kept as they first came, the provisional "
            f"outputs would differ from the final ones by up to {diff:.1f} mm.",
        )
    if np.allclose(got, provisional, atol=1e-6):
        return Feedback(
            False,
            "these are the pieces' first outputs: the last samples of each piece are "
            "provisional; replace them with the next piece's diagnostics['revised_wrist_mm']",
        )
    if np.allclose(got * 1000.0, whole, atol=1e-3):
        return Feedback(False, "these look like metres: the wrist is in mm")
    return Feedback(
        False,
        "differs from one run: pass each piece the previous piece's final_state, with the "
        "same Params",
    )


def _pinhole_error(Z: float, X: float, dZ: float, fx: float) -> float:
    """|u(Z + dZ) − (u(Z) + ∂u/∂Z · dZ)| of ``u = fx X / Z + cx`` (Eq. 19), in pixels."""
    return abs(fx * X / (Z + dZ) - (fx * X / Z - fx * X / Z**2 * dZ))


def _pinhole_expected(X_m=0.1, dZ_m=0.05, fx=500.0) -> tuple[dict, dict]:
    depths = (2.0, 0.5, 0.1)
    exact = {Z: _pinhole_error(Z, X_m, dZ_m, fx) for Z in depths}
    return exact, {Z: fx * X_m * dZ_m**2 / Z**3 for Z in depths}


def _m4_pinhole_answers():
    exact, second = _pinhole_expected()
    a = dict_answers(
        exact, rel=0.01, floor=1e-4, radians=False,
        others={"second order": (second, "second-order")},
    )  # fmt: skip
    # the sign of the error is not a mistake: the size is asked for
    return dataclasses.replace(a, right=({Z: -e for Z, e in exact.items()},))


@register(answers=_m4_pinhole_answers)
def check_m4_pinhole_linearisation(
    errors_px, X_m: float = 0.1, dZ_m: float = 0.05, fx: float = 500.0
) -> Feedback:
    """Method 4, exercise 3: the error (px) of the linearised pinhole model of Eq. 19.

    ``errors_px``: dict depth ``Z`` (m) → ``|u(Z + dZ) − u(Z) − ∂u/∂Z · dZ|`` for a point at
    ``X = X_m`` in the camera frame, ``u = fx · X / Z + cx``, depths 2, 0.5 and 0.1 m.
    """
    exp, second_order = _pinhole_expected(X_m, dZ_m, fx)
    if isinstance(errors_px, Mapping):
        try:
            errors_px = {float(k): v for k, v in errors_px.items()}
        except (TypeError, ValueError):
            return Feedback(False, f"errors_px: expected depths (m) as keys, got {list(errors_px)}")
        signed = {}
        for k, v in errors_px.items():
            n = _number(v, f"errors_px[{k}]")
            if isinstance(n, Feedback):
                return n
            signed[k] = abs(n)
        if set(signed) == set(exp) and signed != errors_px:
            errors_px = signed  # the size of the error: a negative sign is not a mistake
    fb = compare_dict(
        errors_px, exp, what="linearisation error", unit=" px", rel=0.01, floor=1e-4, radians=False
    )
    if fb.ok:
        return Feedback(
            True,
            f"Right: {exp[2.0]:.3g} px at 2 m but {exp[0.1]:.3g} px at 0.1 m: the error grows "
            "like 1/Z³, so Eq. 19's linearisation fails as the unit approaches the camera plane.",
        )
    return hints(
        errors_px,
        fb,
        [
            (
                lambda: second_order,
                "that is the second-order estimate fx·X·dZ²/Z³; the exercise asks for the "
                "exact difference (it is close only while dZ ≪ Z)",
            )
        ],
        rel=0.01,
        floor=1e-4,
    )


# ------------------------------------------------------------------------------- method 5
def _m5_clavicle_answers():
    exp = _answers.m5_models()
    authors = _answers.m5_models(("paper_7dof", "authors_5dof"))
    return dict_answers(
        exp,
        **_MM,
        others={
            "authors' 5-DoF": (dict(zip(M5_KEYS, authors.values(), strict=True)), "authors_5dof"),
            "against Vicon": (_answers.m5_models(against="vicon"), "Vicon"),
        },
    )


@register(answers=_m5_clavicle_answers)
def check_m5_clavicle(errors) -> Feedback:
    """Method 5, exercise 1: *E* (mm) against the truth on L_SF per model.

    ``errors``: dict ``"paper_7dof"``/``"paper_5dof"`` → *E* of ``m5.Params.paper()`` with
    that ``model`` on ``method_arm("L_SF")``.
    """
    exp = _answers.m5_models()
    fb = compare_dict(errors, exp, what="E against the truth", **_MM)
    if fb.ok:
        return Feedback(
            True,
            f"Right: the shoulder girdle takes E from {exp['paper_5dof']:.1f} mm down to "
            f"{exp['paper_7dof']:.1f} mm on the shoulder flexion.",
        )
    return hints(
        errors,
        fb,
        [
            (
                lambda: dict(
                    zip(
                        M5_KEYS,
                        _answers.m5_models(("paper_7dof", "authors_5dof")).values(),
                        strict=True,
                    )
                ),
                "your 5-DoF value is the authors' chain (authors_5dof); the exercise compares "
                "the paper's two models: model='paper_5dof'",
            ),
            (
                lambda: _answers.m5_models(against="vicon"),
                "this is E against the Vicon cluster; the exercise asks for E against the "
                "twin's true wrist",
            ),
        ],
        rel=0.02,
        floor=0.05,
    )


M5_KEYS = _answers.M5_MODELS


#: the same library call on the same twin: the small effects of lever_arm and
#: position_output (thousandths of a mm) are told apart
_M5_TIGHT = {**_MM, "rel": 1e-6, "floor": 1e-4}


def _moving(values: dict) -> dict:
    """``paper`` and the authors' choices that move the wrist (the others leave E as it is)."""
    return {k: values[k] for k in ("paper", *_answers.M5_MOVES_WRIST)}


def _m5_peculiarities_answers():
    return dict_answers(
        _moving(_answers.m5_peculiarities()),
        **_M5_TIGHT,
        others={"L_SA run": (_moving(_answers.m5_peculiarities("L_SA")), "L_SA run")},
    )


@register(answers=_m5_peculiarities_answers)
def check_m5_peculiarities(errors) -> Feedback:
    """Method 5, exercise 2: *E* (mm) against the truth on L_SF, one authors' choice at a time.

    ``errors``: dict ``"paper"`` (``m5.Params.paper()``) and, each switched on alone in it,
    ``"double_count"`` (``double_count=True``), ``"lever_arm"`` (``"sensor_x"``),
    ``"position_output"`` (``"unscented"``) → *E* on ``method_arm("L_SF")``
    (``"initial"``, ``"zero"``, and ``"angles_output"``, ``"lagged"``, leave *E* as it is:
    entries for them are not judged).
    """
    exp = _moving(_answers.m5_peculiarities())
    fb = compare_dict(errors, exp, what="E against the truth", **_M5_TIGHT)
    if fb.ok:
        costs = {k: v - exp["paper"] for k, v in exp.items() if k != "paper"}
        worst = max(costs, key=costs.get)
        listing = ", ".join(f"{k} {v:+.2f} mm" for k, v in costs.items())
        return Feedback(True, f"Right: {worst} costs most ({listing}).")
    return hints(
        errors,
        fb,
        [
            (
                lambda: _moving(_answers.m5_peculiarities("L_SA")),
                "that is the L_SA run: use L_SF (then compare the two runs)",
            )
        ],
        **_M5_TIGHT,
    )


def _sigma_weights(alpha: float, n: int) -> tuple[float, float, float]:
    """``(W_c0, W_m0, sqrt(n + λ))`` of the scaled sigma points, ``m5.Params.paper()``'s β, κ."""
    # lazy: the methods import numba
    from imututorial.methods import m5_dh_ukf as m5

    p = m5.Params.paper()
    lam = alpha**2 * (n + p.kappa) - n
    return lam / (n + lam) + 1.0 - alpha**2 + p.beta, lam / (n + lam), float(np.sqrt(n + lam))


def _m5_alpha_answers():
    wc, wm, spread = _sigma_weights(1e-3, 21)
    wc15 = _sigma_weights(1e-3, 15)[0]
    wc1 = _sigma_weights(1.0, 21)[0]
    return Answers(
        right=(wc, spread),
        wrong={
            "W_m0": Wrong("W_m0", (wm, spread)),
            "n = 15": Wrong("n = 15", (wc15, spread)),
            "spread squared": Wrong("square root", (wc, spread**2)),
            "the weight of alpha = 1": Wrong("W_c0 is", (wc1, spread)),
            "spread off": Wrong("spread is", (wc, 1.25 * spread)),
        },
        expected=(wc, spread, wm),
    )


@register(answers=_m5_alpha_answers)
def check_m5_alpha(Wc0, spread, alpha: float = 1e-3, n_joints: int = 7) -> Feedback:
    """Method 5, exercise 3: the centre weight ``W_c0`` and the sigma-point spread for ``alpha``.

    The state has three entries per joint (angle, rate, acceleration): ``n = 3 · n_joints``
    (the 7-DoF model: 21); ``beta`` and ``kappa`` of ``m5.Params.paper()``. ``spread`` is the
    distance of the first sigma point from the mean along an axis with unit variance,
    ``sqrt(n + λ)``.
    """
    # lazy: the methods import numba
    from imututorial.methods import m5_dh_ukf as m5

    w = _number(Wc0, "Wc0")
    if isinstance(w, Feedback):
        return w
    s = _number(spread, "spread")
    if isinstance(s, Feedback):
        return s
    p = m5.Params.paper()
    n = 3 * int(n_joints)
    exp_w, exp_m, exp_s = _sigma_weights(alpha, n)
    if not np.isclose(w, exp_w, rtol=1e-6, atol=1e-9):
        if np.isclose(w, exp_m, rtol=1e-6, atol=1e-9):
            return Feedback(False, "that is W_m0, the mean weight; W_c0 adds 1 − α² + β")
        for other in {15, int(n_joints)} - {n}:
            if np.isclose(w, _sigma_weights(alpha, other)[0], rtol=1e-6):
                return Feedback(
                    False,
                    f"that is W_c0 for n = {other}: the 7-DoF state has three entries per "
                    f"joint, n = {n}",
                )
        if np.isclose(w, _sigma_weights(1.0, n)[0], rtol=1e-6) and alpha != 1.0:
            return Feedback(False, "W_c0 is the weight for α = 1: use the exercise's α")
        return Feedback(False, f"W_c0 is {how_far(w, exp_w, 1e-6 * abs(exp_w) + 1e-9)}")
    if not np.isclose(s, exp_s, rtol=1e-4):
        if np.isclose(s, exp_s**2, rtol=1e-4):
            return Feedback(False, "that is n + λ: the spread is its square root")
        return Feedback(False, f"the spread is {how_far(s, exp_s, 1e-4 * exp_s)}")
    w1 = (1.0 * (n + p.kappa) - n) / (n + p.kappa) + p.beta
    return Feedback(
        True,
        f"Right: W_c0 = {exp_w:.4g} and the points sit {exp_s:.3g} σ from the mean (α = 1: "
        f"W_c0 = {w1:.3g}, {np.sqrt(n + p.kappa):.3g} σ).",
    )


# --------------------------------------------------------------------------- all methods
def _all_disturbance_growth_answers():
    return dict_answers(
        _answers.disturbance_growth(),
        rel=0.05,
        floor=0.05,
        radians=False,
        sign=True,
        others={"the disturbed E": (_answers.table1_E(True), "disturbed E")},
    )


@register(answers=_all_disturbance_growth_answers)
def check_all_disturbance_growth(growth) -> Feedback:
    """All methods, exercise 1: growth of the mean Table-1 *E* (mm) with the disturbance.

    ``growth``: dict method label (``"1"``, ``"2"``, ``"3-pure"``, ``"3-perfect"``, ``"4"``,
    ``"5"``) → mean over the three trials of *E* of ``reproduce(method_twin(disturbance=True)
    .data, preset="paper")`` minus the same for ``method_twin().data``.
    """
    exp = _answers.disturbance_growth()
    if isinstance(growth, Mapping):
        growth = {str(k): v for k, v in growth.items()}
    fb = compare_dict(growth, exp, what="growth of E", unit=" mm", rel=0.05, floor=0.05,
                       radians=False)  # fmt: skip
    if fb.ok:
        most = max(exp, key=exp.get)
        return Feedback(True, f"Right: method {most} grows most ({exp[most]:+.2f} mm).")
    flipped = {k: -v for k, v in exp.items()}
    return hints(
        growth,
        fb,
        [
            (lambda: flipped, "wrong sign: growth is E with the disturbance minus E without"),
            (
                lambda: _answers.table1_E(True),
                "these are the disturbed E themselves; give the difference to the clean twin",
            ),
        ],
        rel=0.05,
        floor=0.05,
    )


def _all_seed_spread_answers():
    exp = _answers.seed_spread()
    seed0 = _answers.seed_E(0)
    std = {
        k: float(np.std([_answers.seed_E(s)[k] for s in _answers.SEEDS])) for k in exp
    }  # fmt: skip
    first = next(iter(exp))
    tol = {k: max(_SEED_MM["floor"], _SEED_MM["rel"] * abs(v[0])) for k, v in exp.items()}
    return Answers(
        right=(exp,),
        wrong={
            "seed 0 alone": Wrong("seed 0", ({k: (seed0[k], 0.0) for k in exp},)),
            "standard deviation": Wrong(
                "standard deviation", ({k: (v[0], std[k]) for k, v in exp.items()},)
            ),
            "a method missing": Wrong("missing", ({k: v for k, v in exp.items() if k != first},)),
            "mean and range swapped": Wrong("mean E", ({k: (v[1], v[0]) for k, v in exp.items()},)),
            "the range off": Wrong(
                "range of E", ({k: (v[0], 2 * v[1] + 1.0) for k, v in exp.items()},)
            ),
        },
        expected=tuple(x for v in exp.values() for x in v),
        branches=({k: (v[0], tol[k]) for k, v in exp.items()},),
    )


@register(answers=_all_seed_spread_answers)
def check_all_seed_spread(stats) -> Feedback:
    """All methods, exercise 2: mean and range of *E* (mm) over three seeds, per method.

    ``stats``: dict method label → ``(mean, max − min)`` of the L_EF *E* of
    ``reproduce(method_twin(seed=seed).data, runs=("L_EF",), preset="paper")`` over seeds 0,
    1 and 2.
    """
    exp = _answers.seed_spread()
    if not isinstance(stats, Mapping):
        return Feedback(False, f"expected a dict label → (mean, range), got {type(stats).__name__}")
    stats = {str(k): v for k, v in stats.items()}
    missing = [k for k in exp if k not in stats]
    if missing:
        return Feedback(False, f"missing methods {missing} (labels: {list(exp)})")
    try:
        pairs = {k: tuple(float(x) for x in stats[k]) for k in exp}
    except (TypeError, ValueError):
        return Feedback(False, "each entry is a pair (mean, max − min) of numbers")
    if any(len(v) != 2 for v in pairs.values()):
        return Feedback(False, "each entry is a pair (mean, max − min)")
    means = {k: v[0] for k, v in pairs.items()}
    ranges = {k: v[1] for k, v in pairs.items()}
    fb = compare_dict(means, {k: v[0] for k, v in exp.items()}, what="mean E", **_SEED_MM)
    if not fb.ok:
        single = _answers.seed_E(0)
        if compare_dict(means, single, what="", rel=0.02, floor=0.05).ok:
            return Feedback(False, "these are the E of seed 0 alone: average over seeds 0, 1, 2")
        return fb
    fb = compare_dict(ranges, {k: v[1] for k, v in exp.items()}, what="range of E", **_SEED_MM)
    if not fb.ok:
        std = {
            k: float(np.std([_answers.seed_E(s)[k] for s in _answers.SEEDS])) for k in exp
        }  # fmt: skip
        if compare_dict(ranges, std, what="", rel=0.02, floor=0.05).ok:
            return Feedback(False, "that is the standard deviation; give max − min over seeds")
        return fb
    order = sorted(exp, key=lambda k: exp[k][0])
    return Feedback(
        True,
        f"Right: mean ranking {' < '.join(order)}; compare each gap with the ranges to see "
        "which places three seeds settle.",
    )
