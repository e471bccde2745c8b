"""The shared inputs of the exercise checks: the small twin of the method exercises and the
comparison of a student's numbers with the expected ones.

:func:`method_twin` (the small twin: three left-arm runs with two slow and two fast repetitions
each) and :func:`method_arm` (the input of methods 4 and 5 for one of its runs) are what the
method chapters' exercises run on; :func:`compare_dict` and :func:`hints` turn a student's
``{key: number}`` answer into a :class:`~imututorial.exercises.base.Feedback`. The chapter
modules (:mod:`imututorial.exercises.chapters`, :mod:`imututorial.exercises.chain`,
:mod:`imututorial.exercises.own`, :mod:`imututorial.exercises.survey`) and the private module
of expected answers import them from here, so that none of them imports another.
"""

from __future__ import annotations

import dataclasses
import functools
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from imututorial import twin
from imututorial.calibration import arm_input, calibrate_arm, segment_units
from imututorial.calibration.camera import camera_calibration, camera_for_run, with_camera
from imututorial.exercises.base import Answers, Feedback, Wrong, how_far, number
from imututorial.twin.sensors import earth_field

__all__ = [
    "METHOD_RUNS",
    "SETTLE",
    "MethodTwin",
    "compare_dict",
    "dict_answers",
    "hints",
    "method_arm",
    "method_twin",
]

#: samples skipped at the start of a run (filter start-up), as in the method chapters
SETTLE = 100
#: the runs of :func:`method_twin`
METHOD_RUNS = ("L_EF", "L_SF", "L_SA")


def compare_dict(
    answer,
    expected: Mapping[Any, float],
    *,
    what: str,
    unit: str = "°",
    rel: float = 0.05,
    floor: float = 0.3,
    radians: bool = True,
) -> Feedback:
    """Compare a mapping key → number with the expected one (names the first wrong entry).

    A wrong answer's message names a likely cause where one fits: radians for degrees, the
    values in reverse order or under the wrong keys, or one value everywhere (the parameter
    varied did not reach the filter). ``rel`` and ``floor`` set the tolerance of every entry,
    ``max(floor, rel * |expected|)``, in ``unit``.
    """
    if not isinstance(answer, Mapping):
        return Feedback(
            False,
            f"{what}: expected a dict with keys {list(expected)}, got {type(answer).__name__}",
        )
    missing = [k for k in expected if k not in answer]
    if missing:
        return Feedback(False, f"{what}: missing entries for {missing} (keys: {list(expected)})")
    keys = list(expected)
    vals = {}
    for k in keys:
        v = number(answer[k], f"{what}[{k!r}]")
        if isinstance(v, Feedback):
            return v
        vals[k] = v
    exp = np.array([expected[k] for k in keys], dtype=float)
    got = np.array([vals[k] for k in keys])
    tol = np.maximum(floor, rel * np.abs(exp))
    bad = np.abs(got - exp) > tol
    if not bad.any():
        return Feedback(True, f"Right: {what} agrees for every entry.")
    why = _likely_mistake(got, exp, tol, radians)
    if why:
        return Feedback(False, f"{what}: {why}")
    i = int(np.argmax(bad))
    return Feedback(False, f"{what}[{keys[i]!r}] is {how_far(got[i], exp[i], tol[i])}")


def _likely_mistake(got: np.ndarray, exp: np.ndarray, tol: np.ndarray, radians: bool) -> str:
    """The likely cause of a wrong answer (entries in key order), or ``""``."""

    def near(values) -> bool:
        return bool(np.all(np.abs(values - exp) <= tol))

    many = len(exp) > 1
    if np.all(got == 0) and np.any(np.abs(exp) > tol):
        return "every entry is zero: did the computation run (and reach the answer)?"
    if radians and near(np.degrees(got)):
        return "these look like radians; give degrees"
    if np.any(np.abs(exp) > tol) and near(-got):
        return "right magnitude, wrong sign (every entry)"
    if many and near(got[::-1]):
        return "the values are in reverse order of the keys (swapped?)"
    order = np.argsort(exp)
    if many and np.all(np.abs(np.sort(got) - exp[order]) <= tol[order]):
        return "the right values, but under the wrong keys (swapped?)"
    if many and np.ptp(exp) > tol.max() and np.ptp(got) <= tol.min():
        return (
            "every entry is the same, but they should differ: does the parameter you vary "
            "reach the filter (dataclasses.replace on the Params)?"
        )
    return ""


def dict_answers(
    expected: Mapping[Any, float],
    *,
    rel: float = 0.05,
    floor: float = 0.3,
    radians: bool = True,
    sign: bool = False,
    others: Mapping[str, tuple[Mapping[Any, float], str]] | None = None,
    **_unused,
) -> Answers:
    """The :class:`~imututorial.exercises.base.Answers` of a check of ``{key: number}``.

    The generic wrong answers (computed from ``expected``): the values in reverse order, the
    mean of the entries everywhere, zero everywhere, every entry 25 % too high, radians for
    degrees (``radians``), the sign flipped (``sign``); ``others``: name → (the values a
    specific mistake gives, a word of its message). The entries are one group of branches,
    each with its tolerance ``max(floor, rel · |value|)``.
    """
    exp = {k: float(v) for k, v in expected.items()}
    keys = list(exp)
    mean = float(np.mean(list(exp.values())))
    wrong = {
        "zero": Wrong("zero", (dict.fromkeys(keys, 0.0),)),
        "25 % too high": Wrong(
            "too high",
            ({k: v + max(0.25 * abs(v), 3 * max(floor, rel * abs(v))) for k, v in exp.items()},),
        ),
    }
    if len(keys) > 1:
        reverse = dict(zip(keys, list(exp.values())[::-1], strict=True))
        wrong["swapped"] = Wrong("swapped", (reverse,))
        wrong["mean of the branches"] = Wrong("differ", (dict.fromkeys(keys, mean),))
    if radians:
        wrong["radians"] = Wrong("radians", ({k: float(np.radians(v)) for k, v in exp.items()},))
    if sign:
        wrong["sign"] = Wrong("sign", ({k: -v for k, v in exp.items()},))
    for name, (values, says) in (others or {}).items():
        wrong[name] = Wrong(says, (dict(values),))
    return Answers(
        right=(exp,),
        wrong=wrong,
        expected=tuple(exp.values()),
        branches=({k: (v, max(floor, rel * abs(v))) for k, v in exp.items()},),
    )


@dataclasses.dataclass(frozen=True, eq=False)
class MethodTwin:
    """The small twin of the method exercises: config, data set, calibration, references."""

    config: Any
    data: Any
    cal: Any
    field: np.ndarray
    q_table: np.ndarray


@functools.lru_cache(maxsize=8)
def method_twin(
    disturbance: bool = False, linear_acceleration: bool = True, seed: int = 3
) -> MethodTwin:
    """A small twin for the method exercises (runs L_EF, L_SF, L_SA, 2 + 2 repetitions).

    ``disturbance`` adds ``twin.MagneticDisturbance()``; ``linear_acceleration=False`` writes
    gravity only into the accelerometers; ``seed`` is the twin's seed (3 in every exercise
    but the comparison chapter's seed study). ``cal`` is the calibration of the two arm segments
    (methods 1-3), ``field`` the true earth field and ``q_table`` the table unit's true
    orientation (the reference frame of method 3). Cached: the same object every call.
    """
    # lazy: keeps this module's import light
    from imututorial.pipelines.reproduce import load_dataset

    cfg = twin.TwinConfig(seed=int(seed))
    cfg = cfg.replace(
        motion=dataclasses.replace(cfg.motion, runs=METHOD_RUNS, slow=2, fast=2),
        imu=dataclasses.replace(
            cfg.imu,
            disturbance=twin.MagneticDisturbance() if disturbance else None,
            linear_acceleration=linear_acceleration,
        ),
    )
    sessions = twin.simulate_all(cfg)
    with tempfile.TemporaryDirectory() as tmp:
        twin.write_sessions(sessions, tmp)
        data = load_dataset(Path(tmp))
    cal = calibrate_arm(data.static, data.calibration, data.analysis, "L")
    field = earth_field(cfg.north_heading, cfg.inclination, cfg.field_norm)
    q_table = sessions["static"].truth["units/cam_imu/q_ws"][0]
    return MethodTwin(cfg, data, cal, field, q_table)


def method_arm(run: str, tw: MethodTwin | None = None):
    """The input of methods 4 and 5 for one run of a :func:`method_twin`.

    What :func:`imututorial.pipelines.reproduce.reproduce` gives every method: every left-arm unit
    the session has (arm, trunk, head, shoulder girdle), calibrated together, and the head camera's
    observations of the run. Cached per run and twin.
    """
    return _method_arm(run, tw or method_twin())


@functools.lru_cache(maxsize=16)
def _method_arm(run: str, tw: MethodTwin):
    # lazy: a slow import (measured); keeps this module's import light
    from imututorial.pipelines.reproduce import SEGMENTS

    d = tw.data
    units = segment_units("L")
    segments = tuple(s for s in SEGMENTS if units[s] in d.analysis.imu)
    cal = calibrate_arm(d.static, d.calibration, d.analysis, "L", segments=segments)
    arm = arm_input(d.analysis, run, cal, segments=segments)
    camera = camera_for_run(
        d.camera["analysis"],
        d.analysis.segments[run],
        "L",
        camera_calibration(d.camera["analysis"]),
        npose_camera=d.camera.get("calibration"),
        npose_rows=d.calibration.segments.get("N"),
    )
    return with_camera(arm, camera)


def hints(answer, fb: Feedback, alternatives, **tol) -> Feedback:
    """``fb``, or the message of the first plausible wrong answer ``answer`` matches.

    ``alternatives``: ``(compute, message)`` pairs; ``compute()`` (called only for a wrong
    answer) gives the values a typical mistake produces, compared with :func:`compare_dict`
    and the tolerances ``tol``.
    """
    if fb.ok or not isinstance(answer, Mapping):
        return fb
    for compute, message in alternatives:
        values = compute()
        if set(values) == set(answer) and compare_dict(answer, values, what="", **tol).ok:
            return Feedback(False, message)
    return fb
