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
from imututorial.exercises.base import Feedback, number
from imututorial.twin.sensors import earth_field

__all__ = [
    "METHOD_RUNS",
    "SETTLE",
    "MethodTwin",
    "compare_dict",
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
    if radians and np.all(np.abs(np.degrees(got) - exp) <= tol):
        return Feedback(False, f"{what}: these look like radians; give degrees")
    if len(keys) > 1 and np.all(np.abs(got[::-1] - exp) <= tol):
        return Feedback(False, f"{what}: the values are in reverse order of the keys (swapped?)")
    order = np.argsort(exp)
    if len(keys) > 1 and np.all(np.abs(np.sort(got) - exp[order]) <= tol[order]):
        return Feedback(False, f"{what}: the right values, but under the wrong keys (swapped?)")
    if len(keys) > 1 and np.ptp(exp) > 2 * tol.max() and np.ptp(got) <= tol.min():
        return Feedback(
            False,
            f"{what}: every entry is {got[0]:.3g}{unit}, but they should differ: does the "
            "parameter you vary reach the filter (dataclasses.replace on the Params)?",
        )
    i = int(np.argmax(bad))
    return Feedback(
        False,
        f"{what}[{keys[i]!r}] is {got[i]:.3g}{unit}, expected about {exp[i]:.3g}{unit} "
        f"(tolerance {tol[i]:.2g}{unit})",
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
