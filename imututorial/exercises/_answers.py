"""The expected answers of the method and comparison exercises (private: not for students).

The checks in :mod:`imututorial.exercises.chapters` and :mod:`imututorial.exercises.chain`
compare a student's numbers with the values computed here, with the package, on the small
twin of :func:`~imututorial.exercises.inputs.method_twin`. The chapters describe what to
compute; they do not point here. Every function is cached: a check computes its expected
values once per process.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from imututorial.calibration import arm_input
from imututorial.calibration.camera import with_camera
from imututorial.conventions import GRAVITY
from imututorial.evaluation.experiment import evaluate_wrist
from imututorial.exercises.inputs import METHOD_RUNS, SETTLE, method_arm, method_twin
from imututorial.rotations import quaternion
from imututorial.twin.sensors import mounts

LIMBS = {"upper_arm": "L_upper_arm", "forearm": "L_lower_arm"}


def _twin(disturbance: bool = False, linear_acceleration: bool = True):
    return method_twin(disturbance, linear_acceleration)


def segment_error(method: str, params, run: str, segment: str = "forearm", tw=None) -> float:
    """Mean orientation error (°) of one segment against the truth, after :data:`SETTLE`.

    ``method``: ``"m1"``/``"m2"`` (per segment, true world directions as references; m2 with
    ``quest_reference="world"``) or ``"m3"`` (``m3.track``, rotated by the table pose).
    ``tw``: a ``method_twin`` (default: ``method_twin()``).
    """
    # lazy: the methods import numba
    from imututorial.methods import m1_kf_quest as m1
    from imututorial.methods import m2_quat_ekf as m2
    from imututorial.methods import m3_complementary as m3

    tw = tw or _twin()
    arm = arm_input(tw.data.analysis, run, tw.cal)
    up = np.array([0.0, 0.0, GRAVITY])
    c = tw.cal.cov_npose[segment]
    if method == "m1":
        q = m1.orientation(
            arm.segments[segment], up, tw.field, params,
            cov_acc=c["acc"], cov_mag=c["mag"], dt=arm.dt,
        )[0]  # fmt: skip
    elif method == "m2":
        q = m2.orientation(
            arm.segments[segment], up, tw.field,
            dataclasses.replace(params, quest_reference="world"),
            cov_gyro=c["gyro"], dt=arm.dt,
        )[0]  # fmt: skip
    elif method == "m3":
        traj = m3.track(arm, params)
        q = quaternion.multiply(tw.q_table, getattr(traj, f"q_{segment}"))
    else:
        raise ValueError(f"method is 'm1', 'm2' or 'm3', not {method!r}")
    q_true = tw.data.truth[f"units/{LIMBS[segment]}/q_ws"][tw.data.analysis.segments[run]]
    return float(np.degrees(quaternion.angle_between(q, q_true))[SETTLE:].mean())


# ------------------------------------------------------------------------------- method 1
GAIN_FACTORS = (1e-3, 1.0, 1e3, 1e6)


def _m1():
    # lazy: the methods import numba
    from imututorial.methods import m1_kf_quest as m1

    return m1


def _m2():
    # lazy: the methods import numba
    from imututorial.methods import m2_quat_ekf as m2

    return m2


def _m3():
    # lazy: the methods import numba
    from imututorial.methods import m3_complementary as m3

    return m3


@functools.lru_cache(maxsize=2)
def m1_gain(kg_only: bool = False) -> dict:
    p = _m1().Params.paper()
    out = {}
    for f in GAIN_FACTORS:
        changes = {"kg": p.kg * f} if kg_only else {"kg": p.kg * f, "km": p.km * f}
        out[f] = segment_error("m1", dataclasses.replace(p, **changes), "L_SF")
    return out


@functools.lru_cache(maxsize=2)
def m1_disturbance(disturbance: bool = True) -> dict:
    m1 = _m1()
    tw = _twin(disturbance=disturbance)
    return {
        p: float(np.mean([segment_error("m1", getattr(m1.Params, p)(), r, s, tw)
                          for r in METHOD_RUNS for s in LIMBS]))
        for p in ("paper", "authors_code")
    }  # fmt: skip


_M1_VARIANTS = {
    "paper": {},
    "exact": {"discretization": "exact"},
    "current": {"gyro_sample": "current"},
}


#: the run of the variants exercise: the one where the three variants are told apart best
M1_VARIANTS_RUN = "L_SA"


@functools.lru_cache(maxsize=4)
def m1_variants(segment: str = "forearm", run: str = M1_VARIANTS_RUN) -> dict:
    p = _m1().Params.paper()
    return {
        k: segment_error("m1", dataclasses.replace(p, **c), run, segment)
        for k, c in _M1_VARIANTS.items()
    }


@functools.lru_cache(maxsize=1)
def m1_held() -> tuple[dict, dict]:
    m1 = _m1()
    tw = _twin()
    arm = arm_input(tw.data.analysis, "L_SA", tw.cal)
    up = np.array([0.0, 0.0, GRAVITY])
    out = []
    for cont in (True, False):
        p = dataclasses.replace(m1.Params.paper(), continuity=cont)
        row = {}
        for s in LIMBS:
            c = tw.cal.cov_npose[s]
            d = m1.orientation(
                arm.segments[s], up, tw.field, p, cov_acc=c["acc"], cov_mag=c["mag"], dt=arm.dt
            )[2]
            row[s] = int(np.sum(d["held"]))
        out.append(row)
    return out[0], out[1]


# ------------------------------------------------------------------------------- method 2
@functools.lru_cache(maxsize=2)
def m2_jacobian(segment: str = "forearm") -> dict:
    p = _m2().Params.paper()
    return {
        j: segment_error("m2", dataclasses.replace(p, jacobian=j), "L_SF", segment)
        for j in ("transition", "full")
    }


TAUS = (0.05, 0.5, 5.0)
#: the factor on ``q_omega`` of the second half of the τ exercise (at 1e4 the three τ agree
#: within 0.02°: the exercise could not tell them apart)
Q_OMEGA_RAISED = 1e2


@functools.lru_cache(maxsize=8)
def m2_tau(q_factor: float = 1.0, decay: bool = True, segment: str = "forearm") -> dict:
    p = _m2().Params.paper()
    p = dataclasses.replace(p, q_omega=p.q_omega * q_factor, omega_decay=decay)
    return {t: segment_error("m2", dataclasses.replace(p, tau=t), "L_EF", segment) for t in TAUS}


R_FACTORS = (1.0, 0.1, 0.01, 0.001)


@functools.lru_cache(maxsize=2)
def m2_r_quat(segment: str = "forearm") -> dict:
    p = _m2().Params.paper()
    return {
        f: segment_error("m2", dataclasses.replace(p, r_quat=p.r_quat * f), "L_EF", segment)
        for f in R_FACTORS
    }


#: the run of the continuity exercise: on L_EF and L_SA the rule never acts on the forearm
M2_CONTINUITY_RUN = "L_SF"


@functools.lru_cache(maxsize=4)
def m2_continuity(run: str = M2_CONTINUITY_RUN, segment: str = "forearm") -> dict:
    p = _m2().Params.paper()
    return {
        c: segment_error("m2", dataclasses.replace(p, continuity=c), run, segment)
        for c in (True, False)
    }


# ------------------------------------------------------------------------------- method 3
KS = (10, 25, 50, 100, 200, 400)


@functools.lru_cache(maxsize=2)
def m3_k(run: str = "L_SF") -> dict:
    m3 = _m3()
    return {
        (v, k): segment_error("m3", dataclasses.replace(m3.Params.paper(v), k=k), run)
        for v in ("pure", "perfect")
        for k in KS
    }


def true_fractions() -> tuple[float, float]:
    a = _twin().config.anthropometry
    m = mounts(a)
    return (
        float(-m["L_lower_arm"].position[2] / a.forearm),
        float(-m["L_upper_arm"].position[2] / a.upper_arm),
    )


@functools.lru_cache(maxsize=2)
def m3_linear_acceleration(linear_acceleration: bool = False) -> dict:
    m3 = _m3()
    tw = _twin(linear_acceleration=linear_acceleration)
    return {v: segment_error("m3", m3.Params.paper(v), "L_EF", tw=tw) for v in ("pure", "perfect")}


@functools.lru_cache(maxsize=1)
def m3_causal() -> dict:
    m3 = _m3()
    p = m3.Params.authors_code("perfect")
    return {
        "zero_phase": segment_error("m3", p, "L_EF"),
        "causal": segment_error("m3", dataclasses.replace(p, prefilter="causal"), "L_EF"),
    }


# ----------------------------------------------------------------------- methods 4 and 5
def truth_E(tw, run: str, wrist_mm: np.ndarray) -> float:
    """*E* (mm) of a wrist trajectory against the twin's true wrist, as ``truth_errors``."""
    # lazy: keeps this module's import light
    from imututorial.pipelines.reproduce import protocol_for

    truth = tw.data.truth
    idx = tw.data.analysis.segments[run]
    ref = (truth["points/L_wrist_m"][idx] - truth["points/L_shoulder_m"][idx]) * 1000.0
    return evaluate_wrist("", wrist_mm, ref, protocol_for(tw.data, run), mode="proper").evaluation.E


def vicon_E(tw, run: str, wrist_mm: np.ndarray) -> float:
    """*E* (mm) against the (simulated) Vicon forearm cluster, the paper's Table-1 *E*."""
    # lazy: keeps this module's import light
    from imututorial.pipelines.reproduce import protocol_for

    ref = tw.data.analysis.segment(run).cluster("L_lower_arm").position_mm
    return evaluate_wrist("", wrist_mm, ref, protocol_for(tw.data, run)).evaluation.E


M4_RUN = "L_SF"


@functools.lru_cache(maxsize=4)
def m4_aids(disturbance: bool = True, against: str = "truth") -> dict:
    # lazy: a slow import (measured); the methods import numba
    from imututorial.methods import m4_chain_ekf as m4

    tw = _twin(disturbance=disturbance)
    arm = method_arm(M4_RUN, tw)
    p = m4.Params.paper()
    score = truth_E if against == "truth" else vicon_E
    return {
        "camera": score(tw, M4_RUN, m4.track(arm, p).wrist_mm),
        "no camera": score(tw, M4_RUN, m4.track(with_camera(arm, None), p).wrist_mm),
        "no heading": score(
            tw, M4_RUN, m4.track(arm, dataclasses.replace(p, use_heading=False)).wrist_mm
        ),
    }


CAMERA_GATES = (float("inf"), 1.0, 0.1)


@functools.lru_cache(maxsize=1)
def m4_gate() -> tuple[dict, dict, int]:
    """Frames rejected and frames used per gate, and the frames of the run."""
    # lazy: the methods import numba
    from imututorial.methods import m4_chain_ekf as m4

    arm = method_arm(M4_RUN)
    rejected, used = {}, {}
    for g in CAMERA_GATES:
        d = m4.track(arm, dataclasses.replace(m4.Params.paper(), camera_gate=g)).diagnostics
        used[g] = int(np.sum(np.isfinite(d["camera_innovation_px"]) & ~d["camera_rejected"]))
        rejected[g] = int(np.sum(d["camera_rejected"]))
    return rejected, used, used[CAMERA_GATES[0]] + rejected[CAMERA_GATES[0]]


M6_RUN, M6_LAG_S, M6_PIECE = "L_SF", 0.25, 100


@functools.lru_cache(maxsize=1)
def m6_streaming() -> tuple[np.ndarray, np.ndarray]:
    """Method 6 sliding on ``method_arm(M6_RUN)``: the wrist (mm) of one run, and the pieces'
    own outputs joined without their revisions (the provisional values kept)."""
    # lazy: the methods import numba
    from imututorial.methods import m6_smoother as m6

    arm = method_arm(M6_RUN)
    params = m6.Params.sliding(M6_LAG_S)
    whole = m6.track(arm, params).wrist_mm
    parts, state = [], None
    for a in range(0, arm.n_samples, M6_PIECE):
        t = m6.track(arm.select(slice(a, a + M6_PIECE)), params, state)
        parts.append(t.wrist_mm)
        state = t.final_state
    return whole, np.concatenate(parts)


M5_RUN = "L_SF"
M5_MODELS = ("paper_7dof", "paper_5dof")


@functools.lru_cache(maxsize=4)
def m5_models(models: tuple[str, ...] = M5_MODELS, against: str = "truth") -> dict:
    # lazy: the methods import numba
    from imututorial.methods import m5_dh_ukf as m5

    tw = _twin()
    arm = method_arm(M5_RUN, tw)
    score = truth_E if against == "truth" else vicon_E
    return {
        m: score(
            tw, M5_RUN, m5.track(arm, dataclasses.replace(m5.Params.paper(), model=m)).wrist_mm
        )
        for m in models
    }


#: one of the authors' choices at a time, switched on in ``m5.Params.paper()``
M5_PECULIARITIES = {
    "double_count": {"double_count": True},
    "lever_arm": {"lever_arm": "sensor_x"},
    "initial": {"initial": "zero"},
    "position_output": {"position_output": "unscented"},
    "angles_output": {"angles_output": "lagged"},
}


#: the choices that move the wrist: ``initial`` and ``angles_output`` leave *E* as it is
M5_MOVES_WRIST = ("double_count", "lever_arm", "position_output")


@functools.lru_cache(maxsize=2)
def m5_peculiarities(run: str = M5_RUN) -> dict:
    # lazy: the methods import numba
    from imututorial.methods import m5_dh_ukf as m5

    tw = _twin()
    arm = method_arm(run, tw)
    p = m5.Params.paper()
    out = {"paper": truth_E(tw, run, m5.track(arm, p).wrist_mm)}
    for name, change in M5_PECULIARITIES.items():
        out[name] = truth_E(tw, run, m5.track(arm, dataclasses.replace(p, **change)).wrist_mm)
    return out


def sigma_point_weights(alpha: float, n: int, beta: float, kappa: float) -> tuple[float, float]:
    """``(W_c0, spread)`` of the Merwe scaled sigma points, by filterpy."""
    from filterpy.kalman import MerweScaledSigmaPoints

    pts = MerweScaledSigmaPoints(n, alpha=alpha, beta=beta, kappa=kappa)
    sigmas = pts.sigma_points(np.zeros(n), np.eye(n))
    return float(pts.Wc[0]), float(sigmas[1, 0])


# ------------------------------------------------------------------------ all methods
@functools.lru_cache(maxsize=2)
def table1_E(disturbance: bool) -> dict:
    """Mean Table-1 *E* (mm) over the three trials per method label (paper presets)."""
    # lazy: keeps this module's import light
    from imututorial.pipelines.reproduce import reproduce

    t1 = reproduce(_twin(disturbance=disturbance).data, preset="paper", progress=False)
    t1 = t1.tables.table1
    return {str(k): float(v) for k, v in t1.groupby("method", sort=False)["E_mm"].mean().items()}


def disturbance_growth() -> dict:
    clean, disturbed = table1_E(False), table1_E(True)
    return {m: disturbed[m] - clean[m] for m in clean}


SEEDS = (0, 1, 2)


@functools.lru_cache(maxsize=4)
def seed_E(seed: int) -> dict:
    """Table-1 *E* (mm) of every method on L_EF of the small twin of ``seed``."""
    # lazy: keeps this module's import light
    from imututorial.pipelines.reproduce import reproduce

    r = reproduce(method_twin(seed=seed).data, runs=("L_EF",), preset="paper", progress=False)
    return {str(row.method): float(row.E_mm) for row in r.tables.table1.itertuples()}


def seed_spread(seeds: tuple[int, ...] = SEEDS) -> dict:
    """label → (mean, max − min) of *E* over the seeds."""
    per = [seed_E(s) for s in seeds]
    return {
        m: (float(np.mean([p[m] for p in per])), float(np.ptp([p[m] for p in per]))) for m in per[0]
    }
