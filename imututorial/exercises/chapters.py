"""Checks for the exercises of the data, twin and method chapters.

Chapters: *Conventions* (exercise 2), *The paper's numbers*, *The recordings and their digital
twin*, and methods 1-3 (those in :mod:`imututorial.exercises.orientation`, listed here too).
Every expected value is computed with the package, never typed in: the data and twin checks
here, the method checks in a private module a student is not pointed to. The data-based
checks answer "not available" when the authors' files are missing; the method exercises use
:func:`method_twin`, a small twin (three left-arm runs with two slow and two fast repetitions
each) so that a check takes a few seconds at most (the expected values are cached).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping

import numpy as np

from imututorial import conventions, twin
from imututorial.evaluation.experiment import evaluate_wrist, reproduce_stored
from imututorial.evaluation.metrics import cycle_windows, evaluate
from imututorial.exercises import inputs
from imututorial.exercises.base import Answers, Feedback, Wrong, close, how_far, register
from imututorial.exercises.base import number as _number
from imututorial.exercises.inputs import (
    MethodTwin,
    compare_dict,
    dict_answers,
    method_arm,
    method_twin,
)
from imututorial.exercises.orientation import (
    check_m1_disturbance,
    check_m1_gain_scaling,
    check_m1_held,
    check_m1_variants,
    check_m2_continuity,
    check_m2_full_jacobian,
    check_m2_r_quat,
    check_m2_tau,
    check_m3_causal,
    check_m3_k_sweep,
    check_m3_lever_arm,
    check_m3_no_linear_acceleration,
)
from imututorial.io import datasets
from imututorial.io.recording import IMU_COLUMNS, VICON_COLUMNS, read_session
from imututorial.io.results import read_stored_results
from imututorial.rotations import quaternion

#: samples skipped at the start of a run (filter start-up), as in the method chapters
SETTLE = inputs.SETTLE

__all__ = [
    "SETTLE",
    "MethodTwin",
    "check_alignment_modes",
    "check_cluster_distance",
    "check_disturbed_units",
    "check_fast_cycles",
    "check_gyro_bias_drift",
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
    "check_npose_sweep",
    "check_vicon_lag_error",
    "check_vicon_xyzw_angles",
    "method_arm",
    "method_twin",
]

RESULTS_FILE = "model_res_290715_1314.mat"
UPS1_FILE = "UpS1.mat"


def _missing(name: str) -> Feedback:
    return Feedback(
        False,
        f"{name} is not available on this machine: run `imututorial fetch {name}` "
        "(or `imututorial fetch --from-dir DIR`) and try again",
    )


def _tol(expected: float, rel: float, floor: float) -> float:
    return max(floor, rel * abs(expected))


# ------------------------------------------------------------------------------ conventions
@functools.lru_cache(maxsize=1)
def _ups1():
    # lazy: requests and the registries

    path = datasets.find(UPS1_FILE)
    return None if path is None else read_session(path)


@functools.lru_cache(maxsize=1)
def _xyzw_angles() -> tuple[dict, dict]:
    """Per Vicon object of UpS1: the angle (°) read as (x, y, z, w), and read rightly."""
    expected, right = {}, {}
    for name, cl in _ups1().vicon.items():
        q = quaternion.normalize(cl.q_wb.mean(axis=0))
        misread = conventions.wxyz_from_xyzw(q)
        expected[name] = float(np.degrees(quaternion.angle_between(misread, quaternion.identity())))
        right[name] = float(np.degrees(quaternion.angle_between(q, quaternion.identity())))
    return expected, right


def _vicon_xyzw_answers():
    if _ups1() is None:
        return None
    expected, right = _xyzw_angles()
    a = dict_answers(expected, rel=0.0, floor=1.0, others={"read rightly": (right, "right order")})
    wrong = {k: w for k, w in a.wrong.items() if k not in ("swapped", "mean of the branches")}
    # the objects lie on the table: their angles are all about the same, not branches
    return dataclasses.replace(a, wrong=wrong, branches=())


@register(answers=_vicon_xyzw_answers)
def check_vicon_xyzw_angles(angles_deg) -> Feedback:
    """Conventions, exercise 2: rotation angle (°) of every Vicon object of UpS1 read as xyzw.

    ``angles_deg``: dict object name → angle of its mean ``q_wb`` (normalised) when the four
    numbers are taken as ``(x, y, z, w)``.
    """
    session = _ups1()
    if session is None:
        return _missing(UPS1_FILE)
    expected, right = _xyzw_angles()
    fb = compare_dict(angles_deg, expected, what="angle", rel=0.0, floor=1.0)
    if fb.ok:
        return Feedback(
            True,
            "Right: read as (x, y, z, w), every object still on the table is turned by about "
            "180°, which is impossible: the files store (w, x, y, z).",
        )
    if isinstance(angles_deg, Mapping) and all(k in angles_deg for k in right):
        try:
            got = np.array([float(angles_deg[k]) for k in right])
        except (TypeError, ValueError):
            return fb
        if np.all(np.abs(got - np.array(list(right.values()))) <= 1.0):
            return Feedback(
                False,
                "those are the angles of the quaternions read in the right order (w, x, y, z); "
                "the exercise asks for the README's order: reorder with wxyz_from_xyzw first",
            )
    return fb


# ---------------------------------------------------------------------------- paper numbers
@functools.lru_cache(maxsize=1)
def _results():
    # lazy: requests and the registries

    path = datasets.find(RESULTS_FILE)
    return None if path is None else read_stored_results(path)


@functools.lru_cache(maxsize=4)
def _stored(mode: str):
    return reproduce_stored(_results(), mode=mode)


def _alignment_modes_answers():
    if _results() is None:
        return None
    ep = _stored("proper")["4"].evaluation.E
    ei = _stored("improper")["4"].evaluation.E
    m5p, m5i = _stored("proper")["5"].evaluation.E, _stored("improper")["5"].evaluation.E
    return Answers(
        right=(ep, ei),
        wrong={
            "swapped": Wrong("swapped", (ei, ep)),
            "method 5": Wrong("method 5", (m5p, m5i)),
            "metres": Wrong("metres", (ep / 1000.0, ei / 1000.0)),
            "µm": Wrong("factor 1000", (ep * 1000.0, ei)),
            "improper for both": Wrong("E_proper", (ei, ei)),
            "zero": Wrong("zero", (0.0, ei)),
        },
        expected=(ep, ei),
        branches=({"proper": (ep, 0.01), "improper": (ei, 0.01)},),
    )


@register(answers=_alignment_modes_answers)
def check_alignment_modes(E_proper, E_improper) -> Feedback:
    """Paper numbers, exercise 1: *E* (mm) of method 4 with ``mode="proper"`` and ``"improper"``."""
    if _results() is None:
        return _missing(RESULTS_FILE)
    ep = _stored("proper")["4"].evaluation.E
    ei = _stored("improper")["4"].evaluation.E
    a = _number(E_proper, "E_proper")
    if isinstance(a, Feedback):
        return a
    b = _number(E_improper, "E_improper")
    if isinstance(b, Feedback):
        return b
    tol = 0.01
    if abs(a - ei) <= tol and abs(b - ep) <= tol and abs(ep - ei) > tol:
        return Feedback(False, "E_proper and E_improper are swapped")
    for got, exp, name in ((a, ep, "E_proper"), (b, ei, "E_improper")):
        if abs(got / 1000.0 - exp) <= tol:
            return Feedback(False, f"{name} looks like µm or a factor 1000 off: E is in mm")
        if abs(got * 1000.0 - exp) <= tol:
            return Feedback(False, f"{name} looks like metres: E is reported in mm")
        if abs(got - exp) > tol:
            other = _stored("proper" if name == "E_proper" else "improper")["5"].evaluation.E
            if abs(got - other) <= tol:
                return Feedback(False, f"{name} is method 5's E: the exercise is on method 4")
            if got == 0:
                return Feedback(False, f"{name} is zero: E is a mean distance, never zero here")
            return Feedback(False, f"{name} is {how_far(got, exp, tol)}")
    return Feedback(
        True, f"Right: E = {ep:.3f} mm (proper) and {ei:.3f} mm (improper) for method 4."
    )


@functools.lru_cache(maxsize=1)
def _fast_cycles() -> tuple[float, float, np.ndarray]:
    results = _results()
    ev = _stored("best")["5"]
    run = results.run
    win = cycle_windows(run.npidxs, run.compidxs[0])
    idx = np.concatenate([win[8], win[9]])
    e = evaluate(ev.reference_mm, ev.aligned_mm, samples=ev.samples[idx])
    return e.E, e.C, idx


@functools.lru_cache(maxsize=1)
def _periods_7_8() -> float:
    ev = _stored("best")["5"]
    run = _results().run
    win = cycle_windows(run.npidxs, run.compidxs[0])
    return evaluate(ev.reference_mm, ev.aligned_mm, samples=ev.samples[np.concatenate(win[7:9])]).E


def _fast_cycles_answers():
    if _results() is None:
        return None
    E, C, _ = _fast_cycles()
    whole = _stored("best")["5"].evaluation
    return Answers(
        right=(E, C),
        wrong={
            "whole run E": Wrong("whole run", (whole.E, C)),
            "whole run C": Wrong("whole run", (E, whole.C)),
            "periods 7 and 8": Wrong("periods 7 and 8", (_periods_7_8(), C)),
            "E off": Wrong("E_fast", (1.25 * E, C)),
            "C off": Wrong("C_fast", (E, C - 0.05)),
        },
        expected=(E, C),
    )


@register(answers=_fast_cycles_answers)
def check_fast_cycles(E_fast, C_fast) -> Feedback:
    """Paper numbers, exercise 2: *E* (mm) and *C* of method 5 on periods 8 and 9 together.

    The samples are ``ev.samples[np.concatenate(windows[8:10])]`` with ``windows =
    cycle_windows(run.npidxs, run.compidxs[0])`` (period 0 is the lead-in, so periods 8 and 9 are
    ``windows[8]`` and ``windows[9]``) and ``ev = reproduce_stored(results)["5"]``.
    """
    if _results() is None:
        return _missing(RESULTS_FILE)

    E, C, _ = _fast_cycles()
    a = _number(E_fast, "E_fast")
    if isinstance(a, Feedback):
        return a
    c = _number(C_fast, "C_fast")
    if isinstance(c, Feedback):
        return c
    ev = _stored("best")["5"]
    if abs(a - E) > 0.05:
        if abs(a - ev.evaluation.E) <= 0.05:
            return Feedback(False, "E_fast is E over the whole run: use only periods 8 and 9")
        if abs(a - _periods_7_8()) <= 0.05:
            return Feedback(
                False,
                "you took periods 7 and 8 (windows[7:9]): period 0 is the lead-in, so periods "
                "8 and 9 are windows[8:10]",
            )
        return Feedback(False, f"E_fast is {how_far(a, E, 0.05)}")
    if abs(c - C) > 1e-3:
        if abs(c - ev.evaluation.C) <= 1e-3:
            return Feedback(False, "C_fast is C over the whole run: use only periods 8 and 9")
        return Feedback(False, f"C_fast is {how_far(c, C, 1e-3)}")
    worse = "worse" if E > ev.evaluation.E else "not worse"
    return Feedback(
        True, f"Right: E = {E:.2f} mm, C = {C:.3f} on the fast cycles ({worse} than the run's)."
    )


def _cluster_vectors() -> np.ndarray:
    v = _results().vicon
    return v["L_upper_arm"].position_mm - v["L_lower_arm"].position_mm


def _cluster_distance_answers():
    if _results() is None:
        return None
    vec = _cluster_vectors()
    d = np.linalg.norm(vec, axis=1)
    return Answers(
        right=(d,),
        wrong={
            "metres": Wrong("metres", (d / 1000.0,)),
            "the vector": Wrong("norm", (vec,)),
            "one axis": Wrong("distance", (np.abs(vec[:, 0]),)),
            "the mean": Wrong("one value per sample", (float(d.mean()),)),
        },
        expected=(float(d.mean()), float(d.min()), float(d.max())),
    )


@register(answers=_cluster_distance_answers)
def check_cluster_distance(distance_mm) -> Feedback:
    """Paper numbers, exercise 3: per-sample distance (mm) of the two arm clusters' origins."""
    if _results() is None:
        return _missing(RESULTS_FILE)
    d = np.linalg.norm(_cluster_vectors(), axis=1)
    try:
        a = np.asarray(distance_mm, dtype=float)
    except (TypeError, ValueError):
        return Feedback(False, f"distance_mm: expected an array of numbers, got {distance_mm!r}")
    if a.shape == (d.size, 3):
        return Feedback(False, "give the distance (the norm of the difference), not the vector")
    if a.shape != d.shape:
        return Feedback(False, f"distance_mm: expected one value per sample, shape {d.shape}")
    if np.allclose(a * 1000.0, d, atol=0.5):
        return Feedback(False, "these look like metres: the Vicon positions are in mm")
    if np.all(a <= d + 0.5) and np.mean(np.abs(a - d)) > 0.5:
        return Feedback(
            False, "too short at some samples: the distance is the norm of the 3-D difference"
        )
    fb = close(a, d, atol=0.5, what="the distance", unit=" mm")
    if fb.ok:
        return Feedback(
            True,
            f"Right: it varies by {d.max() - d.min():.0f} mm ({d.min():.0f}-{d.max():.0f} mm), "
            "so the origins are not at the joint centres.",
        )
    return fb


@functools.lru_cache(maxsize=2)
def _npose_sweep(zero_based: bool = False) -> tuple[np.ndarray, np.ndarray]:
    res = _results()
    m5 = res.methods["5"]
    starts = np.arange(0, 400, 50)
    E = []
    for s in starts:
        lo = int(s) if zero_based else int(s) + 1
        run = dataclasses.replace(res.run, model_npose=(lo, lo + 2))
        E.append(evaluate_wrist("5", m5.wrist_mm, res.reference_wrist_mm, run).evaluation.E)
    return starts, np.array(E)


def _npose_sweep_answers():
    if _results() is None:
        return None
    _, exp = _npose_sweep()
    _, zb = _npose_sweep(True)
    return Answers(
        right=(exp,),
        wrong={
            "0-based": Wrong("0-based", (zb,)),
            "reversed": Wrong("reverse", (exp[::-1],)),
            "one value": Wrong("E (entry", (np.full_like(exp, exp.mean()),)),
            "too few": Wrong("eight values", (exp[:-1],)),
        },
        expected=tuple(exp),
    )


@register(answers=_npose_sweep_answers)
def check_npose_sweep(E) -> Feedback:
    """Paper numbers, exercise 4: *E* (mm) of method 5 for ``model_npose=(s + 1, s + 3)``.

    ``s`` = 0, 50, …, 350 (eight values; the window is 1-based and inclusive, three samples as
    in the authors' ``nsel``).
    """
    if _results() is None:
        return _missing(RESULTS_FILE)
    starts, exp = _npose_sweep()
    try:
        a = np.asarray(E, dtype=float)
    except (TypeError, ValueError):
        return Feedback(False, f"E: expected {starts.size} numbers, got {E!r}")
    if a.shape != exp.shape:
        return Feedback(False, "E: expected eight values (s = 0, 50, …, 350)")
    fb = close(a, exp, atol=0.01, what="E", unit=" mm")
    if fb.ok:
        return Feedback(True, f"Right: E from {exp.max():.1f} down to {exp.min():.1f} mm.")
    _, zb = _npose_sweep(True)
    if np.allclose(a, zb, atol=0.01) and not np.allclose(zb, exp, atol=0.01):
        return Feedback(False, "your windows start at s, 0-based: model_npose is 1-based (s + 1)")
    if np.allclose(a[::-1], exp, atol=0.01):
        return Feedback(False, "the values are in reverse order: s = 0 first")
    return fb


# --------------------------------------------------------------------- recordings and twin
def _small_motion(motion, runs=("L_EF",), **changes):
    return dataclasses.replace(motion, runs=runs, **changes)


@functools.lru_cache(maxsize=2)
def _gyro_bias_truth(seed: int) -> tuple[float, float]:
    nf = twin.TwinConfig.noise_free(seed=seed)
    cfg = nf.replace(
        imu=dataclasses.replace(nf.imu, gyro_bias=twin.ImuErrors().gyro_bias),
        motion=_small_motion(nf.motion),
    )
    s = twin.simulate(cfg)
    rows = s.segments["L_EF"] - 1
    gyro = s.imu["L_lower_arm"][rows, IMU_COLUMNS["gyro"]]
    q_true = s.truth["units/L_lower_arm/q_ws"][rows]
    dt = 1.0 / 100.0
    q = quaternion.integrate_sequence(q_true[0], gyro, dt)
    err = np.degrees(quaternion.angle_between(q, q_true))
    q_id = quaternion.integrate_sequence(quaternion.identity(), gyro, dt)
    err_id = np.degrees(quaternion.angle_between(q_id, q_true))
    return float(err[-1]), float(err_id[-1])


def _gyro_bias_drift_answers():
    exp, from_identity = _gyro_bias_truth(0)
    return Answers(
        right=(exp,),
        wrong={
            "radians": Wrong("radians", (float(np.radians(exp)),)),
            "from the identity": Wrong("identity", (from_identity,)),
            "zero": Wrong("zero", (0.0,)),
            "25 % too high": Wrong("too high", (1.25 * exp,)),
            "other seed": Wrong("final error", (_gyro_bias_truth(1)[0],)),
        },
        expected=(exp,),
    )


@register(answers=_gyro_bias_drift_answers)
def check_gyro_bias_drift(final_error_deg, seed: int = 0) -> Feedback:
    """Twin chapter, exercise 1: orientation error (°) at the end of L_EF, gyroscope bias only.

    Config: ``TwinConfig.noise_free(seed=seed)`` with ``imu.gyro_bias`` at its default and
    ``motion.runs=("L_EF",)``; integrate the ``L_lower_arm`` gyroscope over the run's rows
    (``quaternion.integrate_sequence``) from the true orientation at the run's first row.
    """
    a = _number(final_error_deg, "final_error_deg")
    if isinstance(a, Feedback):
        return a
    exp, from_identity = _gyro_bias_truth(int(seed))
    tol = _tol(exp, 0.05, 0.1)
    if abs(a - exp) <= tol:
        return Feedback(True, f"Right: {exp:.2f}° after the run; a constant bias grows linearly.")
    if abs(np.degrees(a) - exp) <= tol:
        return Feedback(False, "that looks like radians: give degrees")
    if abs(a - from_identity) <= _tol(from_identity, 0.05, 0.1):
        return Feedback(
            False, "you started from the identity: start from the true orientation at row 0"
        )
    if a == 0:
        return Feedback(False, "zero: did the bias reach the config (imu.gyro_bias)?")
    return Feedback(False, f"the final error is {how_far(a, exp, tol)}: is the seed {seed}?")


@functools.lru_cache(maxsize=2)
def _disturbed(seed: int) -> tuple[frozenset, frozenset, frozenset]:
    cfg = twin.TwinConfig(seed=seed)
    dist = twin.MagneticDisturbance()
    s = twin.simulate(cfg)
    strength = float(np.linalg.norm(dist.vector))
    required, allowed = set(), set()
    for unit in s.imu:
        p = s.truth[f"units/{unit}/position_m"]
        d = np.linalg.norm(p - np.asarray(dist.center), axis=1)
        w = np.clip(1.0 - (d / dist.radius) ** 2, 0.0, None) ** 2
        if w.max() > 0:
            allowed.add(unit)
        if w.max() * strength > 1.0:
            required.add(unit)
    return frozenset(required), frozenset(allowed), frozenset(s.imu)


def _disturbed_units_answers():
    required, allowed, every = _disturbed(7)
    never = sorted(every - allowed)
    req = sorted(required)
    wrong = {
        "none": Wrong("also pass", ([],)),
        "one missing": Wrong("also pass", (req[1:],)),
        "every unit": Wrong("never come near", (req + never,)),
    }
    return Answers(right=(req,), wrong=wrong, expected=(float(len(req)),))


@register(answers=_disturbed_units_answers)
def check_disturbed_units(units, seed: int = 7) -> Feedback:
    """Twin chapter, exercise 2: the units whose field changes (by > 1 unit) in the disturbance.

    Analysis session of ``TwinConfig(seed=seed)`` (the chapter's twin) with
    ``imu.disturbance=twin.MagneticDisturbance()``.
    """
    if isinstance(units, str):
        units = [units]
    try:
        got = {str(u) for u in units}
    except TypeError:
        return Feedback(False, f"units: expected a list of unit names, got {units!r}")
    required, allowed, _ = _disturbed(int(seed))
    missing = sorted(required - got)
    extra = sorted(got - allowed)
    if extra:
        return Feedback(False, f"{extra} never come near the disturbance (centre and radius)")
    if missing:
        n = len(missing)
        return Feedback(
            False,
            f"{'one more unit' if n == 1 else f'{n} more units'} also pass through the "
            "disturbed region: compare each unit's path with the centre and the radius",
        )
    return Feedback(True, f"Right: {', '.join(sorted(required)) or 'none'}.")


@functools.lru_cache(maxsize=4)
def _lag_distance(lag: int) -> tuple[float, float]:
    nf = twin.TwinConfig.noise_free()
    cfg = nf.replace(motion=_small_motion(nf.motion))
    lagged = cfg.replace(vicon=dataclasses.replace(cfg.vicon, lag_samples=lag))
    a, b = twin.simulate(cfg), twin.simulate(lagged)
    rows = a.segments["L_EF"] - 1
    pa = a.vicon["L_lower_arm"][rows, VICON_COLUMNS["position_mm"]]
    pb = b.vicon["L_lower_arm"][rows, VICON_COLUMNS["position_mm"]]
    d = np.linalg.norm(pa - pb, axis=1)
    return float(d.mean()), float(d.max())


def _vicon_lag_error_answers():
    exp, peak = _lag_distance(3)
    return Answers(
        right=(exp,),
        wrong={
            "metres": Wrong("metres", (exp / 1000.0,)),
            "the maximum": Wrong("maximum", (peak,)),
            "zero": Wrong("zero", (0.0,)),
            "other lag": Wrong("mean distance", (_lag_distance(1)[0],)),
        },
        expected=(exp, peak),
    )


@register(answers=_vicon_lag_error_answers)
def check_vicon_lag_error(mean_mm, lag_samples: int = 3) -> Feedback:
    """Twin chapter, exercise 3: mean distance (mm) between lagged and exact Vicon wrist.

    Noise-free twin with ``motion.runs=("L_EF",)``; the ``L_lower_arm`` object origin with
    ``vicon.lag_samples=lag_samples`` against the same twin with no lag, over the L_EF rows.
    """
    a = _number(mean_mm, "mean_mm")
    if isinstance(a, Feedback):
        return a
    exp, peak = _lag_distance(int(lag_samples))
    tol = _tol(exp, 0.05, 0.05)
    if abs(a - exp) <= tol:
        return Feedback(True, f"Right: {exp:.2f} mm on average, {peak:.1f} mm at most.")
    if abs(a * 1000.0 - exp) <= tol:
        return Feedback(False, "that looks like metres: the Vicon positions are in mm")
    if abs(a - peak) <= _tol(peak, 0.05, 0.05):
        return Feedback(False, "that is the maximum: give the mean over the run")
    if abs(a) <= 1e-9:
        return Feedback(False, "zero: did the lag reach the config (vicon.lag_samples)?")
    return Feedback(False, f"the mean distance is {how_far(a, exp, tol)}")
