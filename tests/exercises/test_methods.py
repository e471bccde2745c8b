"""The exercise checks of the method chapters and the comparison chapter.

Every check gets a right answer computed here, the way a student following the chapter
would compute it (not with the private answer module), and at least one plausible wrong
answer — a neighbouring parameter, segment or run, a sign flip, a unit or a constant — that it
must reject with a message that says what went wrong.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from imututorial import exercises
from imututorial.calibration import arm_input
from imututorial.calibration.camera import with_camera
from imututorial.conventions import GRAVITY
from imututorial.evaluation.experiment import evaluate_wrist
from imututorial.methods import m1_kf_quest as m1
from imututorial.methods import m2_quat_ekf as m2
from imututorial.methods import m3_complementary as m3
from imututorial.methods import m4_chain_ekf as m4
from imututorial.methods import m5_dh_ukf as m5
from imututorial.pipelines.reproduce import protocol_for, reproduce
from tests.exercises.judge import judged

#: The checks this file judges (tests.exercises.judge): it computes their answers.
JUDGED = (
    "check_all_disturbance_growth",
    "check_all_seed_spread",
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
    "check_m4_camera_gate",
    "check_m4_camera_heading",
    "check_m4_pinhole_linearisation",
    "check_m5_alpha",
    "check_m5_clavicle",
    "check_m5_peculiarities",
    "check_m6_streaming",
)
test_judge_right, test_judge_wrong, test_judge_branches = judged(JUDGED)

RUNS = ("L_EF", "L_SF", "L_SA")
UNITS = {"upper_arm": "L_upper_arm", "forearm": "L_lower_arm"}


def _angle_deg(q, q_true):
    dot = np.abs(np.sum(np.asarray(q) * np.asarray(q_true), axis=-1))
    return np.degrees(2.0 * np.arccos(np.clip(dot, 0.0, 1.0)))


def err(method, params, run, segment="forearm", tw=None):
    """Mean orientation error (°) after the first 100 samples, as the chapters describe it."""
    tw = tw or exercises.method_twin()
    arm = arm_input(tw.data.analysis, run, tw.cal)
    cov = tw.cal.cov_npose[segment]
    up = np.array([0.0, 0.0, GRAVITY])
    if method == "m1":
        q = m1.orientation(arm.segments[segment], up, tw.field, params, cov_acc=cov["acc"],
                           cov_mag=cov["mag"], dt=arm.dt)[0]  # fmt: skip
    elif method == "m2":
        params = dataclasses.replace(params, quest_reference="world")
        q = m2.orientation(arm.segments[segment], up, tw.field, params, cov_gyro=cov["gyro"],
                           dt=arm.dt)[0]  # fmt: skip
    else:
        from imututorial.rotations import quaternion

        q = quaternion.multiply(tw.q_table, getattr(m3.track(arm, params), f"q_{segment}"))
    q_true = tw.data.truth[f"units/{UNITS[segment]}/q_ws"][tw.data.analysis.segments[run]]
    return float(_angle_deg(q, q_true)[100:].mean())


def truth_E(tw, run, wrist_mm):
    truth, idx = tw.data.truth, tw.data.analysis.segments[run]
    ref = (truth["points/L_wrist_m"][idx] - truth["points/L_shoulder_m"][idx]) * 1000.0
    return evaluate_wrist(
        "x", wrist_mm, ref, protocol_for(tw.data, run), mode="proper"
    ).evaluation.E


def vicon_E(tw, run, wrist_mm):
    ref = tw.data.analysis.segment(run).cluster("L_lower_arm").position_mm
    return evaluate_wrist("x", wrist_mm, ref, protocol_for(tw.data, run)).evaluation.E


def _plus(d, by=5.0):
    return {k: v + by for k, v in d.items()}


def rejects(fb, *words):
    assert not fb.ok, fb.message
    for w in words:
        assert w in fb.message, fb.message


def test_registered():
    from imututorial.exercises import chain

    checks = [n for n in chain.__all__ if n.startswith("check_")]
    assert len(checks) == 9 and set(checks) <= set(exercises.available())


# ------------------------------------------------------------------------------- method 1
def test_m1_gain_scaling():
    p = m1.Params.paper()
    factors = (1e-3, 1.0, 1e3, 1e6)
    both = {f: err("m1", dataclasses.replace(p, kg=p.kg * f, km=p.km * f), "L_SF") for f in factors}
    assert exercises.check_m1_gain_scaling(both).ok
    kg = {f: err("m1", dataclasses.replace(p, kg=p.kg * f), "L_SF") for f in factors}
    rejects(exercises.check_m1_gain_scaling(kg), "kg only")
    rejects(exercises.check_m1_gain_scaling({f: np.radians(v) for f, v in both.items()}), "radians")
    rejects(exercises.check_m1_gain_scaling(_plus(both)))
    rejects(exercises.check_m1_gain_scaling({1.0: 3.0}), "missing")


def test_m1_disturbance():
    def mean_err(tw):
        return {
            p: np.mean([err("m1", getattr(m1.Params, p)(), r, s, tw) for r in RUNS for s in UNITS])
            for p in ("paper", "authors_code")
        }

    assert exercises.check_m1_disturbance(mean_err(exercises.method_twin(disturbance=True))).ok
    clean = mean_err(exercises.method_twin())
    rejects(exercises.check_m1_disturbance(clean), "without the disturbance")


def test_m1_variants_and_held():
    p = m1.Params.paper()
    variants = {
        "paper": {},
        "exact": {"discretization": "exact"},
        "current": {"gyro_sample": "current"},
    }
    errs = {k: err("m1", dataclasses.replace(p, **c), "L_SA") for k, c in variants.items()}
    assert exercises.check_m1_variants(errs).ok
    upper = {
        k: err("m1", dataclasses.replace(p, **c), "L_SA", "upper_arm") for k, c in variants.items()
    }
    rejects(exercises.check_m1_variants(upper), "upper arm")
    rejects(exercises.check_m1_variants(_plus(errs, 1.0)))

    tw = exercises.method_twin()
    arm = arm_input(tw.data.analysis, "L_SA", tw.cal)
    held = {}
    for seg in UNITS:
        c = tw.cal.cov_npose[seg]
        d = m1.orientation(arm.segments[seg], np.array([0, 0, GRAVITY]), tw.field, p,
                           cov_acc=c["acc"], cov_mag=c["mag"], dt=arm.dt)[2]  # fmt: skip
        held[seg] = int(d["held"].sum())
    assert exercises.check_m1_held(held).ok
    if any(held.values()):
        rejects(exercises.check_m1_held({k: 0 for k in held}), "continuity=False")
    rejects(exercises.check_m1_held({k: v + 3 for k, v in held.items()}))


# ------------------------------------------------------------------------------- method 2
def test_m2_full_jacobian():
    p = m2.Params.paper()
    jac = {j: err("m2", dataclasses.replace(p, jacobian=j), "L_SF") for j in ("transition", "full")}
    assert exercises.check_m2_full_jacobian(jac).ok
    upper = {j: err("m2", dataclasses.replace(p, jacobian=j), "L_SF", "upper_arm")
             for j in ("transition", "full")}  # fmt: skip
    rejects(exercises.check_m2_full_jacobian(upper), "upper arm")
    if abs(jac["full"] - jac["transition"]) > 1.0:
        swapped = {"transition": jac["full"], "full": jac["transition"]}
        rejects(exercises.check_m2_full_jacobian(swapped), "swapped")


def test_m2_tau_actually_varies_tau():
    p = m2.Params.paper()
    assert p.omega_decay  # the paper's Eq. 10: τ acts
    taus = (0.05, 0.5, 5.0)

    def sweep(q_factor=1.0, decay=True):
        base = dataclasses.replace(p, q_omega=p.q_omega * q_factor, omega_decay=decay)
        return {t: err("m2", dataclasses.replace(base, tau=t), "L_EF") for t in taus}

    errors, raised = sweep(), sweep(1e2)
    assert max(errors.values()) - min(errors.values()) > 1.0  # τ matters: the check can tell
    assert exercises.check_m2_tau(errors, raised).ok
    # the old, gameable exercise: decay off, so τ has no effect and any equal numbers passed
    no_decay = sweep(decay=False)
    assert max(no_decay.values()) - min(no_decay.values()) < 1e-9
    rejects(exercises.check_m2_tau(no_decay, raised), "omega_decay=False")
    const = dict.fromkeys(taus, float(np.mean(list(errors.values()))))
    rejects(exercises.check_m2_tau(const, raised))
    rejects(exercises.check_m2_tau(raised, raised), "q_omega raised")
    rejects(exercises.check_m2_tau(errors, errors), "multiply q_omega")


def test_m2_r_quat_and_continuity():
    p = m2.Params.paper()
    factors = (1.0, 0.1, 0.01, 0.001)
    r = {f: err("m2", dataclasses.replace(p, r_quat=p.r_quat * f), "L_EF") for f in factors}
    assert exercises.check_m2_r_quat(r).ok
    rejects(exercises.check_m2_r_quat({k: np.radians(v) for k, v in r.items()}), "radians")
    cont = {c: err("m2", dataclasses.replace(p, continuity=c), "L_SF") for c in (True, False)}
    assert exercises.check_m2_continuity(cont).ok
    # the rule acts on L_SF: the two branches differ by far more than the tolerance
    assert abs(cont[True] - cont[False]) > 1.0
    sa = {c: err("m2", dataclasses.replace(p, continuity=c), "L_SA") for c in (True, False)}
    rejects(exercises.check_m2_continuity(sa), "L_SA")
    rejects(exercises.check_m2_continuity(_plus(cont)))


# ------------------------------------------------------------------------------- method 3
def test_m3_k_sweep():
    ks = (10, 25, 50, 100, 200, 400)
    sweep = {(v, k): err("m3", dataclasses.replace(m3.Params.paper(v), k=k), "L_SF")
             for v in ("pure", "perfect") for k in ks}  # fmt: skip
    assert exercises.check_m3_k_sweep(sweep).ok
    swapped = {("perfect" if v == "pure" else "pure", k): e for (v, k), e in sweep.items()}
    rejects(exercises.check_m3_k_sweep(swapped), "swapped")
    rejects(exercises.check_m3_k_sweep(_plus(sweep)))


def test_m3_other_checks():
    from imututorial.twin.sensors import mounts

    a = exercises.method_twin().config.anthropometry
    m = mounts(a)
    frac = (-m["L_lower_arm"].position[2] / a.forearm, -m["L_upper_arm"].position[2] / a.upper_arm)
    assert exercises.check_m3_lever_arm(frac).ok
    rejects(exercises.check_m3_lever_arm([-frac[0], -frac[1]]), "sign")
    rejects(exercises.check_m3_lever_arm(frac[::-1]), "swapped")
    rejects(exercises.check_m3_lever_arm([frac[0] * 265, frac[1] * 280]), "divide")

    tw0 = exercises.method_twin(linear_acceleration=False)
    nolin = {v: err("m3", m3.Params.paper(v), "L_EF", tw=tw0) for v in ("pure", "perfect")}
    assert exercises.check_m3_no_linear_acceleration(nolin).ok
    lin = {v: err("m3", m3.Params.paper(v), "L_EF") for v in ("pure", "perfect")}
    rejects(exercises.check_m3_no_linear_acceleration(lin), "with linear acceleration")

    p = m3.Params.authors_code("perfect")
    causal = {"zero_phase": err("m3", p, "L_EF"),
              "causal": err("m3", dataclasses.replace(p, prefilter="causal"), "L_EF")}  # fmt: skip
    assert exercises.check_m3_causal(causal).ok
    swapped = {"zero_phase": causal["causal"], "causal": causal["zero_phase"]}
    rejects(exercises.check_m3_causal(swapped), "swapped")


# ------------------------------------------------------------------------------- method 4
def _m4_aids(tw, score):
    arm = exercises.method_arm("L_SF", tw)
    p = m4.Params.paper()
    return {
        "camera": score(tw, "L_SF", m4.track(arm, p).wrist_mm),
        "no camera": score(tw, "L_SF", m4.track(with_camera(arm, None), p).wrist_mm),
        "no heading": score(
            tw, "L_SF", m4.track(arm, dataclasses.replace(p, use_heading=False)).wrist_mm
        ),
    }


def test_method_arm_has_the_camera_and_every_unit():
    arm = exercises.method_arm("L_SF")
    assert arm.camera is not None and len(arm.camera["index"]) > 0
    assert {"upper_arm", "forearm", "trunk", "head"} <= set(arm.segments)


def test_m4_camera_heading():
    tw = exercises.method_twin(disturbance=True)
    right = _m4_aids(tw, truth_E)
    assert exercises.check_m4_camera_heading(right).ok
    # the branches differ by more than the check's tolerance (0.2 %), so a swap is caught
    assert abs(right["camera"] - right["no camera"]) > 2 * 0.002 * right["camera"]
    rejects(exercises.check_m4_camera_heading(_m4_aids(exercises.method_twin(), truth_E)),
            "without the disturbance")  # fmt: skip
    rejects(exercises.check_m4_camera_heading(_m4_aids(tw, vicon_E)), "Vicon")
    swapped = {**right, "camera": right["no camera"], "no camera": right["camera"]}
    rejects(exercises.check_m4_camera_heading(swapped), "swapped")


def test_m4_camera_gate():
    arm = exercises.method_arm("L_SF")
    rejected, used = {}, {}
    for gate in (np.inf, 1.0, 0.1):
        d = m4.track(arm, dataclasses.replace(m4.Params.paper(), camera_gate=gate)).diagnostics
        rejected[gate] = int(d["camera_rejected"].sum())
        used[gate] = int((np.isfinite(d["camera_innovation_px"]) & ~d["camera_rejected"]).sum())
    assert rejected[np.inf] == 0 and rejected[0.1] > rejected[1.0] > 0
    fb = exercises.check_m4_camera_gate(rejected)
    assert fb.ok and str(used[1.0]) in fb.message
    rejects(exercises.check_m4_camera_gate(used), "frames used")
    rejects(exercises.check_m4_camera_gate({np.inf: 0, 1.0: 0, 0.1: 0}))


def test_m4_pinhole_linearisation():
    fx, X, dZ = 500.0, 0.1, 0.05

    def u(Z):
        return fx * X / Z + 320.0

    exact = {Z: abs(u(Z + dZ) - u(Z) + fx * X / Z**2 * dZ) for Z in (2.0, 0.5, 0.1)}
    assert exact[0.1] > 1000 * exact[2.0]
    fb = exercises.check_m4_pinhole_linearisation(exact)
    assert fb.ok and "1/Z³" in fb.message
    assert exercises.check_m4_pinhole_linearisation({Z: -e for Z, e in exact.items()}).ok
    second = {Z: fx * X * dZ**2 / Z**3 for Z in exact}
    rejects(exercises.check_m4_pinhole_linearisation(second), "second-order")
    rejects(exercises.check_m4_pinhole_linearisation({2.0: 0.0, 0.5: 0.0, 0.1: 0.0}))


# ------------------------------------------------------------------------------- method 5
def _m5_E(models, score=truth_E, run="L_SF", **changes):
    tw = exercises.method_twin()
    arm = exercises.method_arm(run, tw)
    p = dataclasses.replace(m5.Params.paper(), **changes)
    return {
        m: score(tw, run, m5.track(arm, dataclasses.replace(p, model=m)).wrist_mm) for m in models
    }


def test_m5_clavicle():
    right = _m5_E(("paper_7dof", "paper_5dof"))
    assert right["paper_7dof"] < right["paper_5dof"]
    assert exercises.check_m5_clavicle(right).ok
    authors = _m5_E(("authors_5dof",))["authors_5dof"]
    rejects(exercises.check_m5_clavicle({**right, "paper_5dof": authors}), "authors_5dof")
    rejects(exercises.check_m5_clavicle(_m5_E(("paper_7dof", "paper_5dof"), vicon_E)), "Vicon")


def test_m5_peculiarities():
    switches = {"double_count": {"double_count": True}, "lever_arm": {"lever_arm": "sensor_x"},
                "initial": {"initial": "zero"}, "position_output": {"position_output": "unscented"},
                "angles_output": {"angles_output": "lagged"}}  # fmt: skip

    def E(**change):
        return _m5_E(("paper_7dof",), **change)["paper_7dof"]

    right = {"paper": E(), **{name: E(**change) for name, change in switches.items()}}
    fb = exercises.check_m5_peculiarities(right)
    assert fb.ok and max(switches, key=lambda k: right[k]) in fb.message.split(" costs")[0]
    rejects(exercises.check_m5_peculiarities(dict.fromkeys(right, right["paper"])), "differ")
    worst = max(switches, key=lambda k: right[k])
    # the worst choice reported as costing nothing: rejected (with the honest preset only
    # double counting moves E by more than a few hundredths of a mm, so all entries then agree)
    rejects(exercises.check_m5_peculiarities({**right, worst: right["paper"]}))
    # one wrong entry among right ones is named
    rejects(exercises.check_m5_peculiarities({**right, worst: right[worst] + 2.0}), worst)


def test_m5_alpha():
    from filterpy.kalman import MerweScaledSigmaPoints

    p = m5.Params.paper()
    pts = MerweScaledSigmaPoints(21, alpha=1e-3, beta=p.beta, kappa=p.kappa)
    spread = pts.sigma_points(np.zeros(21), np.eye(21))[1, 0]
    fb = exercises.check_m5_alpha(pts.Wc[0], spread)
    assert fb.ok, fb.message
    rejects(exercises.check_m5_alpha(pts.Wm[0], spread), "W_m0")
    five = MerweScaledSigmaPoints(15, alpha=1e-3, beta=p.beta, kappa=p.kappa)
    rejects(exercises.check_m5_alpha(five.Wc[0], spread), "n = 15")
    rejects(exercises.check_m5_alpha(pts.Wc[0], spread**2), "square root")
    one = MerweScaledSigmaPoints(21, alpha=1.0, beta=p.beta, kappa=p.kappa)
    assert exercises.check_m5_alpha(one.Wc[0], np.sqrt(21 + p.kappa), alpha=1.0).ok
    rejects(exercises.check_m5_alpha(one.Wc[0], spread))  # the α = 1 weight for α = 1e-3


# --------------------------------------------------------------------------- all methods
def _table1_means(data, runs=RUNS):
    t1 = reproduce(data, runs=runs, preset="paper", progress=False).tables.table1
    return t1.groupby("method")["E_mm"].mean().to_dict()


def test_all_disturbance_growth():
    clean = _table1_means(exercises.method_twin().data)
    disturbed = _table1_means(exercises.method_twin(disturbance=True).data)
    growth = {m: disturbed[m] - clean[m] for m in clean}
    fb = exercises.check_all_disturbance_growth(growth)
    assert fb.ok and f"method {max(growth, key=growth.get)} " in fb.message
    rejects(exercises.check_all_disturbance_growth({m: -g for m, g in growth.items()}), "sign")
    rejects(exercises.check_all_disturbance_growth(disturbed), "disturbed E")


@pytest.fixture(scope="module")
def seed_E():
    return [_table1_means(exercises.method_twin(seed=s).data, ("L_EF",)) for s in (0, 1, 2)]


def test_all_seed_spread(seed_E):
    methods = list(seed_E[0])
    values = {m: [e[m] for e in seed_E] for m in methods}
    right = {m: (np.mean(v), np.max(v) - np.min(v)) for m, v in values.items()}
    assert exercises.check_all_seed_spread(right).ok
    rejects(exercises.check_all_seed_spread({m: (seed_E[0][m], 0.0) for m in methods}), "seed 0")
    std = {m: (np.mean(v), np.std(v)) for m, v in values.items()}
    rejects(exercises.check_all_seed_spread(std), "standard deviation")
    rejects(exercises.check_all_seed_spread({m: right[m] for m in methods[:-1]}), "missing")


# ------------------------------------------------------------------------------- method 6
def test_m6_streaming():
    from imututorial.methods import m6_smoother as m6

    arm = exercises.method_arm("L_SF")
    params = m6.Params.sliding(0.25)
    out = np.full((arm.n_samples, 3), np.nan)
    raw = np.full((arm.n_samples, 3), np.nan)
    state = None
    for a in range(0, arm.n_samples, 100):
        t = m6.track(arm.select(slice(a, a + 100)), params, state)
        b = a + t.n_samples
        out[a:b] = raw[a:b] = t.wrist_mm
        rev = t.diagnostics["revised_wrist_mm"]
        out[a - len(rev) : a] = rev
        state = t.final_state
    fb = exercises.check_m6_streaming(out)
    assert fb.ok, fb.message
    rejects(exercises.check_m6_streaming(raw), "provisional")
    rejects(exercises.check_m6_streaming(out[:-1]), "shape")
    rejects(exercises.check_m6_streaming(out + 1.0), "final_state")
