"""Method 3 (Young's complementary filter, pure and perfect) on the noise-free digital twin.

The twin's units are ideal (no noise, bias, iron, drops, mounting jitter, sway), so every error
left is the method's own: the CF's lag behind QUEST errors and, for the pure variant, the linear
acceleration it neglects. Measured values (paper preset, noise-free L_EF, for the record):
forearm wrist E over the slow repetitions 1.5 mm for 3-perfect (0.05 mm with the true lever
arms) against 14.6 mm for 3-pure; 42.6 mm for 3-pure on the fast repetitions.
"""

from __future__ import annotations

import dataclasses
from types import MappingProxyType

import numpy as np
import pytest

from imututorial.calibration import MagCalibration, arm_input, calibrate_arm
from imututorial.errors import ConfigurationError
from imututorial.evaluation.alignment import align
from imututorial.io.recording import read_session
from imututorial.methods import METHODS
from imututorial.methods import m3_complementary as m3
from imututorial.methods.base import ArmInput, SegmentSignals
from imututorial.rotations import quaternion as quat
from imututorial.twin import TwinConfig, read_truth, simulate_all, write_sessions
from imututorial.twin.sensors import earth_field

RUNS = ("L_EF", "L_SF")
#: Where the twin mounts the units along their links (``twin.sensors.mounts``).
TWIN_LEVER = (0.66, 0.92)
UP = np.array([0.0, 0.0, 1.0])
SOME_FIELD = np.array([1.0, 0.0, -1.0])


@pytest.fixture(scope="module")
def twin(tmp_path_factory):
    """Noise-free twin, runs L_EF and L_SF; sessions read back from the written files."""
    cfg = TwinConfig.noise_free()
    cfg = cfg.replace(motion=dataclasses.replace(cfg.motion, runs=RUNS))
    out = tmp_path_factory.mktemp("twin_m3")
    write_sessions(simulate_all(cfg), out)
    static, calib, analysis = (read_session(out / f"TwinS{k}.mat") for k in (1, 4, 10))
    # ideal magnetometers: no offset to fit (an EF run does not move the upper arm enough)
    mags = {u: MagCalibration.identity("ideal unit") for u in analysis.imu}
    cal = calibrate_arm(static, calib, analysis, "L", mag_calibration=mags)
    truth = read_truth(out / "TwinS10_truth.h5")
    q_table = read_truth(out / "TwinS1_truth.h5")["units/cam_imu/q_ws"][0]
    return {
        "cfg": cfg,
        "analysis": analysis,
        "cal": cal,
        "truth": truth,
        "q_table": q_table,  # reference unit on the table: the methods' world → Vicon frame
        "arms": {r: arm_input(analysis, r, cal) for r in RUNS},
    }


def _rows(twin, run):
    return twin["analysis"].segments[run]


def _windows(twin, run):
    """0-based (slow, fast) sample windows within the run, from the twin's rest moments."""
    marks = np.asarray(twin["truth"][f"rest_moments/{run}"]) - 1
    return slice(marks[1], marks[8]), slice(marks[8], marks[-1])


def _wrist_errors(twin, run, traj):
    """Wrist error (n,) mm: estimate rotated by the known table orientation vs the truth."""
    t, rows = twin["truth"], _rows(twin, run)
    ref = (t["points/L_wrist_m"][rows] - t["points/L_shoulder_m"][rows]) * 1000.0
    est = quat.rotate(twin["q_table"], traj.wrist_mm)
    return np.linalg.norm(est - ref, axis=1), ref


def _inclination_error_deg(q_est_world, q_true):
    """Angle (n,) deg between estimated and true gravity direction in the unit frame."""
    g_est = quat.rotate(quat.conjugate(q_est_world), UP)
    g_true = quat.rotate(quat.conjugate(q_true), UP)
    c = np.clip(np.einsum("ij,ij->i", g_est, g_true), -1.0, 1.0)
    return np.degrees(np.arccos(c))


def _world_refs(twin):
    cfg = twin["cfg"]
    return UP, earth_field(cfg.north_heading, cfg.inclination, cfg.field_norm)


# ----------------------------------------------------------------------------- (a) one unit
def test_orientation_pure_recovers_unit_orientation_at_rest(twin):
    """Pure CF, forearm unit, world references: exact while still; in motion it takes the
    linear acceleration for gravity (tens of degrees in the fast repetitions), an error that
    then decays as (1 − 1/k)ⁿ, time constant k·Δt = 1 s. The run's 2 s final rest is too short
    to get below 1° from ≈ 30°, so the (static, noise-free) last sample is held 6 s longer."""
    run = "L_EF"
    g_ref, m_ref = _world_refs(twin)
    sig = twin["arms"][run].segments["forearm"]
    hold = 600
    longer = SegmentSignals(
        *(np.concatenate([a, np.repeat(a[-1:], hold, 0)]) for a in (sig.acc, sig.gyro, sig.mag))
    )
    p = m3.Params.paper("pure")
    est = m3.orientation(longer, g_ref, m_ref, p, dt=0.01)
    q_true = twin["truth"]["units/L_lower_arm/q_ws"][_rows(twin, run)]
    q_true = np.concatenate([q_true, np.repeat(q_true[-1:], hold, 0)])
    err = np.degrees(quat.angle_between(est.q, q_true))
    n = sig.n_samples
    assert err[:200].max() < 1e-6  # the initial N-pose (first 2 s)
    assert err[:n].max() > 10.0  # in motion the pure variant is far off
    # at rest the error decays with the CF's time constant (small-angle: linear in 1/k) ...
    ratio = err[n + 99] / err[n - 1]
    assert ratio == pytest.approx((1 - p.gain(0.01)) ** 100, rel=0.02)
    # ... and is below 1° once converged
    assert err[-100:].max() < 1.0


def test_orientation_perfect_with_true_linear_acceleration_within_1deg(twin):
    """Perfect CF fed the true linear acceleration of the unit (second difference of its
    position, sensor frame): within 1° over the whole run, motion included."""
    run = "L_EF"
    g_ref, m_ref = _world_refs(twin)
    t, rows = twin["truth"], _rows(twin, run)
    q_true = t["units/L_lower_arm/q_ws"][rows]
    pos = t["units/L_lower_arm/position_m"][rows]
    acc_w = np.zeros_like(pos)
    acc_w[1:-1] = (pos[2:] - 2 * pos[1:-1] + pos[:-2]) / 0.01**2
    a_lin = quat.rotate(quat.conjugate(q_true), acc_w)
    est = m3.orientation(
        twin["arms"][run].segments["forearm"],
        g_ref,
        m_ref,
        m3.Params.paper("perfect"),
        dt=0.01,
        a_lin=a_lin,
    )
    err = np.degrees(quat.angle_between(est.q, q_true))
    assert err.max() < 1.0
    assert np.mean(err) < 0.1


def test_orientation_perfect_with_lever_arm_within_1deg(twin):
    """Perfect CF computing Eq. 16 itself from the gyro, with the unit's true lever arm
    (elbow → unit, sensor frame; the upper arm is still in EF, so a_parent = 0)."""
    run = "L_EF"
    g_ref, m_ref = _world_refs(twin)
    t, rows = twin["truth"], _rows(twin, run)
    R_seg_s = t["units/L_lower_arm/R_segment_sensor"]
    lever = R_seg_s.T @ t["units/L_lower_arm/position_in_segment_m"]
    est = m3.orientation(
        twin["arms"][run].segments["forearm"],
        g_ref,
        m_ref,
        m3.Params.paper("perfect"),
        dt=0.01,
        lever_arm=lever,
    )
    err = np.degrees(quat.angle_between(est.q, t["units/L_lower_arm/q_ws"][rows]))
    assert err.max() < 1.0
    assert est.a_lin is not None and np.abs(est.a_lin).max() > 5.0  # it did correct


# ----------------------------------------------------------------------------- (b) the arm
@pytest.mark.parametrize("compare", ["table_rotation", "alignment"])
def test_track_perfect_slow_wrist_error_below_5mm(twin, compare):
    """The issue's target: noise-free slow repetitions give wrist E < 5 mm for 3-perfect,
    whereas 3-pure, which takes the linear acceleration for gravity, is several times worse."""
    run = "L_EF"
    slow, _ = _windows(twin, run)
    arm = twin["arms"][run]
    errs = {}
    for variant in ("pure", "perfect"):
        traj = METHODS[f"m3-{variant}"].track(arm, m3.Params.paper(variant))
        err, ref = _wrist_errors(twin, run, traj)
        if compare == "alignment":  # as the paper: N-pose origins, best proper rotation
            al = align(
                traj.wrist_mm,
                ref,
                estimate_npose=slice(0, 100),
                reference_npose=slice(0, 100),
                mode="proper",
            )
            err = np.linalg.norm(al.apply(traj.wrist_mm) - al.reference(ref), axis=1)
        errs[variant] = float(err[slow].mean())
    assert errs["perfect"] < 5.0
    assert errs["pure"] > 8.0
    assert errs["pure"] > 4 * errs["perfect"]


def test_track_perfect_with_true_lever_arms_is_near_exact(twin):
    run = "L_EF"
    slow, fast = _windows(twin, run)
    p = dataclasses.replace(m3.Params.paper("perfect"), lever_arm_fraction=TWIN_LEVER)
    err, _ = _wrist_errors(twin, run, m3.track(twin["arms"][run], p))
    assert err[slow].mean() < 0.5
    assert err[fast].mean() < 1.0


def test_track_authors_preset_on_slow_motion(twin):
    """The authors' code (filtfilt pre-filter, Euler, unrotated parent term) also stays below
    5 mm on the slow repetitions of EF (it loses on the fast ones: the 2.7 Hz zero-phase
    low-pass removes part of the gyro signal)."""
    run = "L_EF"
    slow, _ = _windows(twin, run)
    traj = m3.track(twin["arms"][run], m3.Params.authors_code("perfect"))
    err, _ = _wrist_errors(twin, run, traj)
    assert err[slow].mean() < 5.0
    assert traj.final_state is None  # non-causal: cannot be continued


def test_track_shoulder_flexion_perfect_beats_pure(twin):
    """SF moves both segments (the rotated parent term feeds the forearm)."""
    run = "L_SF"
    arm = twin["arms"][run]
    e_pure, _ = _wrist_errors(twin, run, m3.track(arm, m3.Params.paper("pure")))
    p = dataclasses.replace(m3.Params.paper("perfect"), lever_arm_fraction=TWIN_LEVER)
    e_perf, _ = _wrist_errors(twin, run, m3.track(arm, p))
    assert e_perf.mean() < 10.0
    assert e_pure.mean() > 5 * e_perf.mean()


# ----------------------------------------------------------------------------- (c) fast
def test_perfect_has_smaller_inclination_error_on_fast_repetitions(twin):
    run = "L_EF"
    _, fast = _windows(twin, run)
    arm = twin["arms"][run]
    q_true = twin["truth"]["units/L_lower_arm/q_ws"][_rows(twin, run)][fast]
    out = {}
    for variant in ("pure", "perfect"):
        traj = m3.track(arm, m3.Params.paper(variant))
        q_w = quat.multiply(twin["q_table"], traj.q_forearm[fast])
        out[variant] = _inclination_error_deg(q_w, q_true)
        peak_lin = np.abs(traj.diagnostics.get("a_lin_forearm", np.zeros(1))).max()
    assert peak_lin > 10.0  # m/s²: the linear acceleration is large here
    assert out["pure"].max() > 10.0
    assert out["perfect"].max() < 3.0
    assert out["perfect"].mean() < out["pure"].mean() / 5


# ----------------------------------------------------------------------------- (d) split run
CAUSAL = {
    "paper-pure": m3.Params.paper("pure"),
    "paper-perfect": m3.Params.paper("perfect"),
    "causal-perfect-authors-parent": dataclasses.replace(
        m3.Params.authors_code("perfect"), prefilter="causal"
    ),
    "causal-pure-authors": dataclasses.replace(m3.Params.authors_code("pure"), prefilter="causal"),
}


@pytest.mark.parametrize("name", list(CAUSAL))
def test_split_run_equals_one_run(twin, name):
    p = CAUSAL[name]
    arm = twin["arms"]["L_SF"]
    whole = m3.track(arm, p)
    cut = 777
    a = m3.track(arm.select(slice(0, cut)), p)
    b = m3.track(arm.select(slice(cut, None)), p, state=a.final_state)
    for field in ("q_upper_arm", "q_forearm", "elbow_mm", "wrist_mm"):
        joined = np.concatenate([getattr(a, field), getattr(b, field)])
        np.testing.assert_array_equal(joined, getattr(whole, field), err_msg=field)
    assert b.final_state.upper_arm.n_samples == arm.n_samples


def test_non_causal_prefilter_refuses_a_state(twin):
    arm = twin["arms"]["L_EF"]
    state = m3.track(arm.select(slice(0, 300)), m3.Params.paper("perfect")).final_state
    with pytest.raises(ConfigurationError, match="non-causal"):
        m3.track(arm.select(slice(300, None)), m3.Params.authors_code("perfect"), state=state)
    with pytest.raises(ConfigurationError, match="non-causal"):
        m3.orientation(
            arm.segments["upper_arm"],
            UP,
            SOME_FIELD,
            m3.Params.authors_code("pure"),
            dt=0.01,
            state=state.upper_arm,
        )


# ----------------------------------------------------------------------------- (e) contract
def _copy_arm(arm: ArmInput) -> ArmInput:
    segs = {
        k: SegmentSignals(v.acc.copy(), v.gyro.copy(), v.mag.copy())
        for k, v in arm.segments.items()
    }
    return ArmInput(arm.side, arm.dt, MappingProxyType(segs), arm.calibration)


@pytest.mark.parametrize("preset", ["paper", "authors_code"])
@pytest.mark.parametrize("name", ["m3-pure", "m3-perfect"])
def test_inputs_not_mutated_and_deterministic(twin, name, preset):
    spec = METHODS[name]
    arm = _copy_arm(twin["arms"]["L_EF"].select(slice(0, 600)))
    before = {k: (v.acc.copy(), v.gyro.copy(), v.mag.copy()) for k, v in arm.segments.items()}
    g_np = {k: v.copy() for k, v in arm.calibration.g_npose.items()}
    params = spec.presets[preset]()
    assert params.variant == name.split("-")[1]
    t1 = spec.track(arm, params)
    t2 = spec.track(arm, params)
    for k, (acc, gyro, mag) in before.items():
        s = arm.segments[k]
        np.testing.assert_array_equal(s.acc, acc)
        np.testing.assert_array_equal(s.gyro, gyro)
        np.testing.assert_array_equal(s.mag, mag)
    for k, v in g_np.items():
        np.testing.assert_array_equal(arm.calibration.g_npose[k], v)
    for field in ("q_upper_arm", "q_forearm", "elbow_mm", "wrist_mm"):
        np.testing.assert_array_equal(getattr(t1, field), getattr(t2, field))
    assert t1.method == name
    assert t1.wrist_mm.shape == (600, 3)
    np.testing.assert_allclose(np.linalg.norm(t1.q_forearm, axis=1), 1.0, atol=1e-12)


def test_registry_and_presets():
    pure, perfect = METHODS["m3-pure"], METHODS["m3-perfect"]
    assert (pure.label, perfect.label) == ("3-pure", "3-perfect")
    # the authors' k = 100 / 50 at their 100 Hz, kept as time constants
    assert pure.presets["authors_code"]().k_at(0.01) == pytest.approx(100.0, rel=1e-12)
    assert perfect.presets["authors_code"]().k_at(0.01) == pytest.approx(50.0, rel=1e-12)
    assert pure.presets["paper"]().tau == pytest.approx(0.995, abs=1e-3)
    a = m3.Params.authors_code("perfect")
    assert (a.prefilter, a.parent_acceleration, a.integration) == ("authors", "authors", "euler")
    assert m3.Params.paper("perfect").prefilter is None
    with pytest.raises(ConfigurationError, match="m3-perfect"):
        pure.track(None, m3.Params.paper("perfect"))


@pytest.mark.parametrize(
    "change",
    [{"variant": "half"}, {"k": 0.5}, {"prefilter": "fir"}, {"lever_arm_fraction": (1.0,)}],
)
def test_params_validation(change):
    with pytest.raises(ConfigurationError):
        dataclasses.replace(m3.Params(), **change)


def test_perfect_needs_linear_acceleration_input(twin):
    seg = twin["arms"]["L_EF"].segments["forearm"]
    with pytest.raises(ConfigurationError, match="lever_arm"):
        m3.orientation(seg, UP, SOME_FIELD, m3.Params.paper("perfect"), dt=0.01)


def test_euler_prediction_equals_the_authors_conjugate_form():
    """Ours: q⁻ = normalise(q ⊗ (1, ½ω Δt)), i.e. q̇ = ½ q ⊗ (0, ω). The authors': Shuster
    q_S = q*, q̇_S = ½ u ⊗ q_S with u = −ω. Same prediction, conjugated."""
    rng = np.random.default_rng(4)
    q = quat.random(50, rng)
    w = rng.normal(0, 3, (50, 3))
    dt = 0.01
    ours = quat.normalize(quat.multiply(q, np.concatenate([np.ones((50, 1)), 0.5 * dt * w], 1)))
    q_s = quat.conjugate(q)
    u = np.concatenate([np.zeros((50, 1)), -w], 1)
    theirs = quat.normalize(q_s + 0.5 * dt * quat.multiply(u, q_s))
    np.testing.assert_allclose(quat.conjugate(theirs), ours, atol=1e-15)


# ----------------------------------------------------------------------------- (f) engines
_R = dataclasses.replace
#: every loop of :func:`m3.orientation` and each of its options (name → params, perfect input)
ENGINE_CASES = {
    "quest-optimal": (m3.Params.paper("pure"), None),
    "quest-authors": (_R(m3.Params.authors_code("pure"), prefilter="causal"), None),
    "quest-authors-identity-euler": (
        _R(m3.Params.authors_code("pure"), prefilter=None, omega_dot="difference"),
        None,
    ),
    "lever-arm": (m3.Params.paper("perfect"), "lever"),
    "rotated-optimal": (m3.Params.paper("perfect"), "parent"),
    "rotated-authors": (_R(m3.Params.paper("perfect"), quest_selection="authors"), "parent"),
    "aided-6d": (_R(m3.Params.paper("pure"), magnetometer=False), None),
    "aided-decoupled": (_R(m3.Params.paper("pure"), aiding="decoupled"), None),
    "aided-gate-quest": (_R(m3.Params.paper("pure"), mag_rejection=True, mag_norm_tol=0.02), None),
    "aided-robust": (m3.Params.robust("pure"), None),
    # thresholds so wide that the run counts as rest: the bias estimate follows the gyro
    "aided-rest-everywhere": (
        _R(m3.Params.robust("pure"), rest_gyro_th=10.0, rest_acc_th=50.0, rest_min_time=0.2),
        None,
    ),
    "aided-robust-parent": (_R(m3.Params.robust("perfect"), initial="identity"), "parent"),
    "aided-6d-lowpass-rest": (
        _R(m3.Params.paper("pure"), magnetometer=False, acc_lowpass_tau=1.0, rest_bias=True),
        None,
    ),
}


def _engine_run(twin, name, engine, rows=slice(None), state=None):
    p, extra = ENGINE_CASES[name]
    g_ref, m_ref = _world_refs(twin)
    sig = twin["arms"]["L_SF"].segments["forearm"]
    n = sig.n_samples
    kw = {}
    if extra is not None:
        kw["lever_arm"] = np.array([0.0, -0.25, 0.0])
    if extra == "parent":  # a made-up parent term, reference frame, m/s²
        t = np.arange(n) * 0.01
        kw["a_parent"] = (np.stack([np.sin(t), np.cos(2 * t), 0.3 * t / t[-1]], 1) * 2.0)[rows]
    return m3.orientation(
        sig.select(rows), g_ref, m_ref, p, dt=0.01, state=state, engine=engine, **kw
    )


def _assert_states_close(a, b):
    for f in dataclasses.fields(m3.SegmentState):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "gate":
            assert (x is None) == (y is None)
            if x is not None:
                np.testing.assert_allclose(dataclasses.astuple(y), dataclasses.astuple(x))
        elif x is None or y is None:
            assert x is None and y is None, f.name
        else:
            np.testing.assert_allclose(y, x, rtol=1e-9, atol=1e-12, err_msg=f.name)


@pytest.mark.parametrize("name", list(ENGINE_CASES))
def test_engines_agree_on_every_loop(twin, name):
    """The fast engine equals the reference on each loop and option: estimate, QUEST
    attitudes, held flags, diagnostics, final state; a run split between the two engines
    equals one run."""
    ref = _engine_run(twin, name, "filterpy")
    fast = _engine_run(twin, name, "fast")
    for field in ("q", "q_quest", "omega", "omega_dot"):
        np.testing.assert_allclose(getattr(fast, field), getattr(ref, field), atol=1e-12)
    np.testing.assert_array_equal(fast.held, ref.held)
    if ref.a_lin is not None:
        np.testing.assert_allclose(fast.a_lin, ref.a_lin, atol=1e-12)
    _assert_states_close(ref.state, fast.state)
    cut = 555
    for first, second in (("fast", "filterpy"), ("filterpy", "fast")):
        a = _engine_run(twin, name, first, slice(0, cut))
        b = _engine_run(twin, name, second, slice(cut, None), state=a.state)
        np.testing.assert_allclose(np.concatenate([a.q, b.q]), ref.q, atol=1e-12)
        _assert_states_close(ref.state, b.state)


def test_engine_cases_reach_every_branch(twin):
    """The cases above do exercise holds, the field gate and the rest detector."""
    held = {n: _engine_run(twin, n, "fast").held for n in ENGINE_CASES}
    assert held["aided-6d"].all()
    assert 0 < held["aided-gate-quest"].sum() < held["aided-gate-quest"].size
    rest = _engine_run(twin, "aided-rest-everywhere", "fast").state.rest
    assert rest[6] > 1.0  # s at rest at the end of the run
    assert np.abs(rest[7:]).max() > 1e-3  # rad/s: the bias estimate moved


@pytest.mark.parametrize("preset", ["paper", "authors_code"])
def test_track_engines_same_diagnostics_and_state(twin, preset):
    arm = twin["arms"]["L_SF"]
    p = getattr(m3.Params, preset)("perfect")
    ref = m3.track(arm, p, engine="filterpy")
    fast = m3.track(arm, p, engine="fast")
    assert set(fast.diagnostics) == set(ref.diagnostics)
    for key, value in ref.diagnostics.items():
        np.testing.assert_allclose(fast.diagnostics[key], value, atol=1e-12, err_msg=key)
    assert (fast.final_state is None) == (ref.final_state is None)
    if ref.final_state is not None:
        _assert_states_close(ref.final_state.upper_arm, fast.final_state.upper_arm)
        _assert_states_close(ref.final_state.forearm, fast.final_state.forearm)


@pytest.mark.parametrize("engine", ["fast", "filterpy"])
def test_engines_raise_the_same_errors(twin, engine):
    sig = twin["arms"]["L_EF"].segments["forearm"].select(slice(0, 50))
    g_ref, m_ref = _world_refs(twin)
    acc = sig.acc.copy()
    acc[7] = 0.0  # no direction of gravity for QUEST
    zero = SegmentSignals(acc, sig.gyro, sig.mag)
    with pytest.raises(ConfigurationError, match="sample 7"):
        m3.orientation(zero, g_ref, m_ref, m3.Params.paper("pure"), dt=0.01, engine=engine)
    # the rotated loop: the parent term cancels the first sample's specific force
    a_parent = np.zeros((50, 3))
    a_parent[0] = sig.acc[0]
    with pytest.raises(ConfigurationError, match="sample 0: zero or non-finite g"):
        m3.orientation(
            sig,
            g_ref,
            m_ref,
            m3.Params.paper("perfect"),
            dt=0.01,
            lever_arm=np.zeros(3),
            a_parent=a_parent,
            engine=engine,
        )
    with pytest.raises(ConfigurationError, match="lever_arm"):
        m3.orientation(sig, g_ref, m_ref, m3.Params.paper("perfect"), dt=0.01, engine=engine)
    with pytest.raises(ConfigurationError, match="dt must be"):
        m3.orientation(sig, g_ref, m_ref, m3.Params.robust("pure"), dt=0.0, engine=engine)
    with pytest.raises(ConfigurationError, match="SegmentState"):
        m3.orientation(sig, g_ref, m_ref, m3.Params.robust("pure"), dt=0.01, state=1, engine=engine)


def test_unknown_engine_is_refused_by_orientation(twin):
    sig = twin["arms"]["L_EF"].segments["forearm"].select(slice(0, 10))
    with pytest.raises(ConfigurationError, match="engine"):
        m3.orientation(sig, UP, SOME_FIELD, m3.Params.paper("pure"), dt=0.01, engine="numpy")


def test_fast_helpers_equal_the_reference():
    """The compiled copy of the module's own helper (Eq. 14's blend)."""
    from imututorial.methods.m3_complementary import _fast as fast
    from imututorial.methods.m3_complementary import _reference

    rng = np.random.default_rng(3)
    for p, q in zip(quat.random(20, rng), quat.random(20, rng), strict=True):
        ref = _reference._blend(tuple(p), tuple(q), 0.02)
        np.testing.assert_array_equal(fast.blend(*p, *q, 0.02), ref)


def test_prefilter_design_is_cached_and_copied():
    """The Butterworth designs are computed once, and each caller gets its own copy."""
    from scipy.signal import butter

    from imututorial.methods.m3_complementary import _filters

    wn = 2.0 * 2.7 * 0.01  # cut-off / Nyquist, as _butter computes it
    sos = _filters._butter(7, 2.7, 0.01, "sos")
    np.testing.assert_array_equal(sos, butter(7, wn, output="sos"))
    sos[:] = 0.0  # a caller writing to its copy does not change the next one
    again = _filters._butter(7, 2.7, 0.01, "sos")
    np.testing.assert_array_equal(again, butter(7, wn, output="sos"))
    for got, ref in zip(_filters._butter(7, 2.7, 0.01, "ba"), butter(7, wn), strict=True):
        np.testing.assert_array_equal(got, ref)
    assert _filters._butter_design.cache_info().hits >= 1
