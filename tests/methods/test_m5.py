"""Method 5 (Peppoloni et al.'s UKF on a DH arm model): kinematics, measurement model,
calibration, accuracy on the twin, robustness.

Joint mapping to the twin: the paper models' joints *are* the twin's DoFs (same order, axes
and signs; ``ArmModel.twin_dofs``), checked exactly by ``test_paper_chain_is_the_twin_body``
(given the twin's clavicle vector).
The authors' 5 DoF (abduction → rotation → flexion → elbow flexion → pronation) correspond to
the twin's shoulder_abduction, shoulder_rotation, shoulder_flexion, elbow_flexion, pronation
only for movements of one DoF at a time; their accuracy is reported, not bounded.
"""

from __future__ import annotations

import dataclasses
from types import MappingProxyType

import numpy as np
import pytest

from imututorial.calibration import arm_input, calibrate_arm
from imututorial.conventions import GRAVITY
from imututorial.errors import ConfigurationError
from imututorial.evaluation.experiment import evaluate_wrist
from imututorial.methods import METHODS
from imututorial.methods import m5_dh_ukf as m5
from imututorial.methods.base import ArmInput, SegmentSignals
from imututorial.methods.m5_dh_ukf import _engine as m5_engine
from imututorial.methods.m5_dh_ukf import _model as m5_model
from imututorial.methods.m5_dh_ukf import _ukf as m5_ukf
from imututorial.pipelines.reproduce import protocol_for, twin_dataset
from imututorial.rotations.so3 import vee
from imututorial.twin import TwinConfig
from imututorial.twin.body import Body, forward
from tests.conftest import ROOT

RESULTS = ROOT.parent / "shared" / "data" / "model_res_290715_1314.mat"
RUNS = ("L_EF", "L_SF", "L_SA")
SEG = ("upper_arm", "forearm", "shoulder")
HP = np.pi / 2
LA, LF = 0.28, 0.265


# ---------------------------------------------------------------------------- kinematics
def test_authors_dh_table_joint_meanings():
    m = m5.arm_model("authors_5dof", LA, LF)
    np.testing.assert_allclose(m.chain.table()[:, 0], [0, -HP, HP, HP, HP])

    def points(q):
        _, el, wr = m.positions(np.asarray(q, dtype=float))
        return el, wr

    el, wr = points([0, 0, 0, 0, 0])  # hanging along −z
    np.testing.assert_allclose(el, [0, 0, -LA], atol=1e-12)
    np.testing.assert_allclose(wr, [0, 0, -LA - LF], atol=1e-12)
    _, wr = points([HP, 0, 0, 0, 0])  # q1 abduction: arm lateral (−x for the left arm)
    np.testing.assert_allclose(wr, [-LA - LF, 0, 0], atol=1e-12)
    _, wr = points([0, 0, HP, 0, 0])  # q3 flexion: forward (+y)
    np.testing.assert_allclose(wr, [0, LA + LF, 0], atol=1e-12)
    el, wr = points([0, 0, 0, HP, 0])  # q4 elbow flexion: forearm forward
    np.testing.assert_allclose(wr - el, [0, LF, 0], atol=1e-12)


@pytest.mark.parametrize("side", ["L", "R"])
def test_paper_chain_is_the_twin_body(side):
    """The 7-DoF DH chain, given the twin's clavicle vector (the method's default is the
    nominal one, not the twin's), = the twin's clavicle/arm kinematics (positions and link
    frames)."""
    body = Body.standard()
    c = body.segment("L_upper_arm").offset  # SC joint → shoulder centre, segment frame
    model = m5.arm_model("paper_7dof", LA, LF, side, (-c[1], c[0], c[2]))
    rng = np.random.default_rng(1)
    q = rng.uniform(-1.2, 1.2, (25, 7))
    zero = np.zeros(25)
    angles = {d: (zero, zero, zero) for d in body.dofs}
    for i, name in enumerate(model.joints):
        twin, sign = model.twin_dofs[name]
        angles[f"{side}_{twin}"] = (sign * q[:, i], zero, zero)
    st = forward(body, angles)
    R_trunk = st["trunk"].R
    sc = st[f"{side}_clavicle"].p
    R_bs = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # segment → base

    def base(v):
        return np.einsum("ij,nkj,nk->ni", R_bs, R_trunk, v - sc)

    sh, el, wr = model.positions(q)
    np.testing.assert_allclose(sh, base(st[f"{side}_upper_arm"].p), atol=1e-12)
    np.testing.assert_allclose(el, base(st[f"{side}_forearm"].p), atol=1e-12)
    np.testing.assert_allclose(wr, base(st[f"{side}_forearm"].point((0, 0, -LF))[0]), atol=1e-12)
    R, _, _ = model.chain.forward(q)
    for seg, (link, _, _) in model.links.items():
        twin_seg = {"shoulder": "clavicle", "upper_arm": "upper_arm", "forearm": "forearm"}[seg]
        R_seg = R_bs @ np.einsum("nji,njk->nik", R_trunk, st[f"{side}_{twin_seg}"].R)
        rel = np.einsum("nji,njk->nik", R[:, link], R_seg)  # link frame → segment frame
        np.testing.assert_allclose(rel, np.broadcast_to(rel[0], rel.shape), atol=1e-12)
    # the 5-DoF paper chain is the 7-DoF one with the clavicle at rest, rooted at the shoulder
    m5d = m5.arm_model("paper_5dof", LA, LF, side)
    q7 = np.column_stack([np.zeros((25, 2)), q[:, 2:]])
    s7, e7, w7 = model.positions(q7)
    _, e5, w5 = m5d.positions(q[:, 2:])
    np.testing.assert_allclose(e5, e7 - s7, atol=1e-12)
    np.testing.assert_allclose(w5, w7 - s7, atol=1e-12)


def test_stored_authors_angles_give_their_stored_wrist():
    """Their stored L_EF angles through our FK give their stored raw wrist.

    The stored angle row k+1 is the state before step k+1 = the posterior of sample k; the
    stored wrist k is the unscented mean of the FK over sigma points of that posterior.
    Residual: max 0.02 mm (the unscented mean vs the FK of the mean); without the one-sample
    shift the mean distance is ≈ 7 mm (300 mm in the first samples, where the filter jumps).
    """
    if not RESULTS.is_file():
        pytest.skip(f"the authors' results file is not available: {RESULTS}")
    from imututorial.io.results import read_stored_results

    stored = read_stored_results(RESULTS).methods["5"]
    model = m5.arm_model("authors_5dof", LA, LF)
    _, el, wr = model.positions(stored.joint_angles)
    d = np.linalg.norm(wr[1:] * 1000 - stored.wrist_mm[:-1], axis=1)
    de = np.linalg.norm(el[1:] * 1000 - stored.elbow_mm[:-1], axis=1)
    assert d.max() < 0.1 and de.max() < 0.1, (d.max(), de.max())
    unshifted = np.linalg.norm(wr * 1000 - stored.wrist_mm, axis=1)
    assert 3.0 < unshifted.mean() < 15.0


@pytest.mark.parametrize("name", ["authors_5dof", "paper_7dof"])
@pytest.mark.parametrize("side", ["L", "R"])
def test_newton_euler_matches_finite_differences(name, side):
    """Gyro and accelerometer of Eq. 22 = derivatives of the FK of the unit's frame/point."""
    model = m5.arm_model(name, LA, LF, side)
    nj = model.n_joints
    rng = np.random.default_rng(2)
    amp, freq, ph = rng.uniform(0.3, 1.0, nj), rng.uniform(0.3, 1.2, nj), rng.uniform(0, 6, nj)
    h = 1e-4
    t = 0.7 + h * np.arange(-2, 3)
    w = 2 * np.pi * freq
    q = amp * np.sin(w * t[:, None] + ph)
    qd = amp * w * np.cos(w * t[:, None] + ph)
    qdd = -amp * w**2 * np.sin(w * t[:, None] + ph)
    sensors = []
    for k, seg in enumerate(s for s in ("shoulder", "upper_arm", "forearm") if s in model.links):
        link, prox, dist = model.links[seg]
        mount = m5.euler_zyx(*rng.uniform(-3, 3, 3))
        mode = "sensor_x" if k % 2 else "link"
        lever = np.array([0.2, 0.0, 0.04]) if mode == "sensor_x" else np.array([0.7, 0.0, 0.04])
        sensors.append(m5.SensorModel(seg, link, prox, dist, mount, False, mode, lever, np.ones(3)))
    sensors = tuple(sensors)
    x = np.stack([q, qd, qdd], axis=-1).reshape(len(t), 3 * nj)
    z = m5.measurement(model, sensors, x, gravity_sign=1.0)
    R, o, _ = model.chain.forward(q)
    for i, s in enumerate(sensors):
        R0s = R[:, s.link] @ s.R_mount
        if s.lever_mode == "sensor_x":
            p = o[:, s.proximal] + R0s @ s.lever
        else:
            p = o[:, s.proximal] + s.lever[0] * (o[:, s.distal] - o[:, s.proximal])
            p = p + s.lever[2] * R0s[:, :, 2]
        Rdot = (R0s[3] - R0s[1]) / (2 * h)
        omega_s = vee(R0s[2].T @ Rdot)
        acc = (p[3] - 2 * p[2] + p[1]) / h**2 + np.array([0, 0, 9.81])
        np.testing.assert_allclose(z[2, 9 * i : 9 * i + 3], omega_s, atol=1e-6)
        np.testing.assert_allclose(z[2, 9 * i + 3 : 9 * i + 6], R0s[2].T @ acc / 9.81, atol=2e-4)


def test_sigma_point_weights_are_the_authors():
    """filterpy's κ convention: λ = α²(n + κ) − n = 1 for α = 1, κ = 1, so c = n + λ = 16."""
    from filterpy.kalman import MerweScaledSigmaPoints

    sp = MerweScaledSigmaPoints(15, alpha=1.0, beta=2.0, kappa=1.0)
    assert sp.Wm[0] == pytest.approx(1 / 16) and sp.Wc[0] == pytest.approx(2.0625)
    np.testing.assert_allclose(sp.Wm[1:], 1 / 32)
    P = np.diag(np.arange(1.0, 16.0))
    pts = sp.sigma_points(np.zeros(15), P)
    np.testing.assert_allclose(pts[1], 4 * np.sqrt(P[0, 0]) * np.eye(15)[0])


@pytest.mark.parametrize("gravity", ["physical", "authors"])
def test_mounting_fit_recovers_or_flips_the_true_mounting(gravity):
    """With the physical gravity the fit returns the true mounting; with the authors'
    ``g₀ = (0, 0, −9.81)`` it absorbs the sign by a 180° flip (zero residual either way)."""
    model = m5.arm_model("authors_5dof", LA, LF)
    true = m5.euler_zyx(0.4, -0.3, 1.1)
    poses = []
    for q in (model.q_npose, model.q_tpose):
        R, _, _ = model.chain.forward(q)
        poses.append((q, 9.81 * (R[3] @ true).T @ np.array([0.0, 0.0, 1.0])))
    sign = 1.0 if gravity == "physical" else -1.0
    fitted, rms = m5.fit_mounting(model, "upper_arm", poses, gravity_sign=sign)
    assert rms < 1e-6
    angle = np.degrees(np.arccos(np.clip((np.trace(true.T @ fitted) - 1) / 2, -1, 1)))
    assert angle == pytest.approx(0.0 if gravity == "physical" else 180.0, abs=1e-3)


# ---------------------------------------------------------------------------- twin
def _dataset(cfg):
    cfg = cfg.replace(motion=dataclasses.replace(cfg.motion, runs=RUNS))
    ds = twin_dataset(cfg)
    return ds, calibrate_arm(ds.static, ds.calibration, ds.analysis, "L", segments=SEG)


@pytest.fixture(scope="module")
def ideal():
    return _dataset(TwinConfig.noise_free())


@pytest.fixture(scope="module")
def realistic():
    return _dataset(TwinConfig(seed=0))


def _evaluate(ds, cal, run, params, segments=SEG):
    arm = arm_input(ds.analysis, run, cal, segments=segments)
    traj = m5.track(arm, params)
    idx = ds.analysis.segments[run]
    truth = ds.truth
    ref = (truth["points/L_wrist_m"][idx] - truth["points/L_shoulder_m"][idx]) * 1000.0
    ev = evaluate_wrist("5", traj.wrist_mm, ref, protocol_for(ds, run), mode="proper")
    model = m5.arm_model(traj.final_state.model, LA, LF)
    rmse = {}
    for i, name in enumerate(model.joints):
        twin, sign = model.twin_dofs[name]
        est = sign * (traj.joint_angles[50:, i] - model.q_npose[i])
        err = np.angle(np.exp(1j * (est - truth[f"joints/L_{twin}"][idx][50:])))
        rmse[name] = float(np.degrees(np.sqrt(np.mean(err**2))))
    return traj, ev.evaluation.E, rmse


#: Bounds (mm, °), measured first (pytest -s prints them): the honest paper preset (nominal
#: mounting and clavicle) measured E 0.5-6.1 mm noise-free and 1.9-7.7 mm realistic, joint
#: RMSE ≤ 1.2° / 2.6°; the oracle (the twin's true geometry), bounded separately, measured
#: 0.3-5.8 mm and 1.5-7.7 mm (≤ 1.1° / 2.5°).
NOISE_FREE_BOUND = {"paper": (10.0, 2.0), "oracle": (10.0, 2.0)}
REALISTIC_BOUND = {"paper": (20.0, 6.0), "oracle": (20.0, 6.0)}


def _params(ds, preset):
    return m5.Params.paper() if preset == "paper" else m5.Params.oracle(ds.truth)


@pytest.mark.parametrize("preset", ["paper", "oracle"])
@pytest.mark.parametrize("run", RUNS)
def test_noise_free_twin_wrist_and_joint_angles(ideal, run, preset):
    ds, cal = ideal
    traj, E, rmse = _evaluate(ds, cal, run, _params(ds, preset))
    print(preset, run, f"E = {E:.2f} mm", {k: round(v, 3) for k, v in rmse.items()})
    assert traj.final_state.model == "paper_7dof"
    e_bound, j_bound = NOISE_FREE_BOUND[preset]
    assert E < e_bound
    assert all(v < j_bound for v in rmse.values()), rmse
    assert not traj.diagnostics["diverged"].any()


@pytest.mark.parametrize("preset", ["paper", "oracle"])
@pytest.mark.parametrize("run", RUNS)
def test_realistic_twin_paper_preset(realistic, run, preset):
    ds, cal = realistic
    traj, E, rmse = _evaluate(ds, cal, run, _params(ds, preset))
    print(preset, run, f"E = {E:.2f} mm", {k: round(v, 2) for k, v in rmse.items()})
    e_bound, j_bound = REALISTIC_BOUND[preset]
    assert E < e_bound
    assert all(v < j_bound for v in rmse.values()), rmse
    d = traj.diagnostics
    assert not d["diverged"].any() and not d["rejected"].any()
    assert np.isfinite(traj.wrist_mm).all() and np.isfinite(d["P_diag"]).all()


def test_without_the_clavicle_unit_the_paper_preset_runs_5_dof(realistic):
    ds, cal = realistic
    traj, E, _ = _evaluate(ds, cal, "L_EF", m5.Params.paper(), segments=SEG[:2])
    assert traj.final_state.model == "paper_5dof" and traj.joint_angles.shape[1] == 5
    assert E < 30.0
    with pytest.raises(ConfigurationError, match="clavicle"):
        m5.track(
            arm_input(ds.analysis, "L_EF", cal),
            dataclasses.replace(m5.Params.paper(), clavicle_fallback=False),
        )


def test_authors_preset_runs_and_reports(realistic):
    """The authors' variant on the twin (its peculiarities make it much worse than the paper
    preset; the value is reported, only sanity is checked)."""
    ds, cal = realistic
    traj, E, rmse = _evaluate(ds, cal, "L_EF", m5.Params.authors_code(), segments=SEG[:2])
    print("authors L_EF", f"E = {E:.1f} mm", {k: round(v, 1) for k, v in rmse.items()})
    d = traj.diagnostics
    assert np.isfinite(traj.wrist_mm).all() and np.isfinite(traj.joint_angles).all()
    # the unscented mean is put back on the arm's lengths: the shift is tiny
    shift = np.linalg.norm(d["wrist_unscented_mm"] - traj.wrist_mm, axis=1)
    assert shift[50:].max() < 0.5
    assert d["wrist_cov_mm2"].shape == (traj.n_samples, 3, 3)


def _whole_session(ds, cal, segments=SEG, repeat=1) -> ArmInput:
    """The whole analysis session (every run and the rests between) as one input."""
    segs = {}
    for seg in segments:
        limb = cal.units[seg]
        s = ds.analysis.imu[limb].with_drops_filled()
        mag = cal.mag_calibration[limb].apply(s.mag, soft=cal.mag_soft_iron)
        segs[seg] = SegmentSignals(
            np.tile(np.asarray(s.acc, float), (repeat, 1)),
            np.tile(np.asarray(s.gyro, float), (repeat, 1)),
            np.tile(mag, (repeat, 1)),
        )
    return ArmInput("L", 0.01, MappingProxyType(segs), cal)


def test_long_recording_stays_positive_definite_without_nans(realistic):
    """Three times the whole realistic analysis session (≈ 3.4 min, the run boundaries are
    jumps of the signals; the 10-minute result is in the report of the script run)."""
    ds, cal = realistic
    arm = _whole_session(ds, cal, repeat=3)
    traj = m5.track(arm, m5.Params.paper())
    d = traj.diagnostics
    assert np.isfinite(traj.wrist_mm).all() and np.isfinite(d["P_diag"]).all()
    assert (d["P_diag"] > 0).all()
    assert np.linalg.eigvalsh(traj.final_state.P).min() > 0
    assert not d["rejected"].any()


def test_divergence_is_detected_and_reported(realistic):
    ds, cal = realistic
    arm = arm_input(ds.analysis, "L_EF", cal, segments=SEG).select(slice(0, 600))
    fa = arm.segments["forearm"]
    gyro = fa.gyro.copy()
    gyro[300:400] += 40.0  # a broken gyro (rad/s) for one second
    segs = dict(arm.segments)
    segs["forearm"] = SegmentSignals(fa.acc, gyro, fa.mag)
    bad = ArmInput(arm.side, arm.dt, MappingProxyType(segs), arm.calibration)
    good = m5.track(arm, m5.Params.paper())
    traj = m5.track(bad, m5.Params.paper())
    assert not good.diagnostics["diverged"].any()
    div = traj.diagnostics["diverged"]
    assert not div[:300].any() and div[-1]
    assert traj.final_state.diverged
    assert np.isfinite(traj.wrist_mm).all()


@pytest.mark.parametrize("preset", ["paper", "authors_code"])
def test_split_run_with_the_clavicle_unit(realistic, preset):
    ds, cal = realistic
    arm = arm_input(ds.analysis, "L_SF", cal, segments=SEG).select(slice(0, 500))
    params = METHODS["m5"].presets[preset]()
    whole = m5.track(arm, params)
    first = m5.track(arm.select(slice(0, 217)), params)
    second = m5.track(arm.select(slice(217, 500)), params, first.final_state)
    for field in ("wrist_mm", "elbow_mm", "joint_angles", "q_upper_arm"):
        joined = np.concatenate([getattr(first, field), getattr(second, field)])
        np.testing.assert_allclose(joined, getattr(whole, field), atol=1e-9, err_msg=field)
    with pytest.raises(ConfigurationError, match="model"):
        m5.track(
            arm.select(slice(0, 10)).select(slice(0, 10)),
            dataclasses.replace(params, model="paper_5dof"),
            first.final_state,
        )


def test_linear_and_sigma_point_predictions_agree(realistic):
    """The authors' linear Kalman prediction = filterpy's sigma-point prediction (Eq. 17 is
    linear; only the circular mean of the angles differs, at O(σ²))."""
    ds, cal = realistic
    arm = arm_input(ds.analysis, "L_SF", cal, segments=SEG).select(slice(0, 400))
    lin = m5.track(arm, m5.Params.paper())
    uns = m5.track(arm, dataclasses.replace(m5.Params.paper(), prediction="unscented"))
    np.testing.assert_allclose(uns.wrist_mm, lin.wrist_mm, atol=1e-3)
    np.testing.assert_allclose(uns.joint_angles, lin.joint_angles, atol=1e-6)


# ---------------------------------------------------------------------------- fast engine
@pytest.mark.parametrize("model_name", ["paper_7dof", "authors_5dof", "paper_5dof"])
@pytest.mark.parametrize("side", ["L", "R"])
@pytest.mark.parametrize("authors_options", [False, True])
def test_fast_measurement_equals_measurement(model_name, side, authors_options):
    """The fast engine's Eq. 22 on sigma points equals :func:`m5.measurement`; sharing the
    frames of the unchanged joints with the wrapped mean changes no bit."""
    from imututorial.methods.m5_dh_ukf import _fast as fast

    rng = np.random.default_rng(5)
    model = m5.arm_model(model_name, LA, LF, side)
    mode = "sensor_x" if authors_options else "link"
    sensors = tuple(
        m5.SensorModel(
            seg,
            *model.links[seg],
            m5.euler_zyx(*rng.normal(size=3)),
            authors_options,
            mode,
            rng.normal(size=3) * 0.3,
            rng.normal(size=3),
        )
        for seg in ("shoulder", "upper_arm", "forearm")
        if seg in model.links
    )
    n = 3 * model.n_joints
    angles = np.arange(0, n, 3)
    x = rng.normal(size=n)
    A = rng.normal(size=(n, n))
    U = np.linalg.cholesky(0.01 * A @ A.T + 1e-3 * np.eye(n)).T
    sig = np.concatenate([x[None], x[None] + U, x[None] - U])
    sig[1:, angles] = m5_model._wrap(sig[1:, angles])
    base = x.copy()
    base[angles] = m5_model._wrap(base[angles])
    gsign = -1.0 if authors_options else 1.0
    ref = m5.measurement(model, sensors, sig, gsign)
    ch = model.chain
    args = (
        ch.offset, ch.d, ch.a, np.cos(ch.alpha), np.sin(ch.alpha), ch.T0, ch.mirror,
        np.array([s.link for s in sensors]), np.array([s.proximal for s in sensors]),
        np.array([s.distal for s in sensors]), np.stack([s.R_mount for s in sensors]),
        np.array([s.double_count for s in sensors]),
        np.array([0 if s.lever_mode == "sensor_x" else 1 for s in sensors]),
        np.stack([s.lever for s in sensors]), np.stack([s.m0 for s in sensors]), gsign,
        GRAVITY, fast.measure_workspace(model.n_joints, ref.shape[1], ch.mirror),
    )  # fmt: skip
    shared, alone = np.empty_like(ref), np.empty_like(ref)
    fast._measure(sig, base, *args, shared)
    fast._measure(sig, np.zeros(0), *args, alone)
    np.testing.assert_allclose(shared, ref, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(shared, alone)


def _arm(realistic, run="L_SF", segments=SEG, n=400):
    ds, cal = realistic
    return arm_input(ds.analysis, run, cal, segments=segments).select(slice(0, n))


FAST_CASES = {
    "paper_7dof": (SEG, m5.Params.paper()),
    "unscented_prediction": (SEG, dataclasses.replace(m5.Params.paper(), prediction="unscented")),
    "authors": (SEG[:2], m5.Params.authors_code()),
}


@pytest.mark.parametrize("case", list(FAST_CASES))
def test_fast_engine_diagnostics_and_final_state(realistic, case):
    segments, params = FAST_CASES[case]
    arm = _arm(realistic, segments=segments)
    ref = m5.track(arm, params, engine="filterpy")
    fast = m5.track(arm, params, engine="fast")
    assert set(fast.diagnostics) == set(ref.diagnostics)
    for key, value in ref.diagnostics.items():
        value, other = np.asarray(value), np.asarray(fast.diagnostics[key])
        assert other.shape == value.shape and other.dtype == value.dtype, key
        if value.dtype == bool or value.dtype.kind == "i":
            np.testing.assert_array_equal(other, value, err_msg=key)
        else:
            scale = max(1.0, float(np.nanmax(np.abs(value))))
            np.testing.assert_allclose(other, value, rtol=1e-9, atol=1e-9 * scale, err_msg=key)
    np.testing.assert_allclose(fast.joint_angles, ref.joint_angles, rtol=0, atol=1e-8)
    a, b = ref.final_state, fast.final_state
    assert (b.model, b.n_samples, b.diverged) == (a.model, a.n_samples, a.diverged)
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.P, a.P, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(b.nis_window, a.nis_window, rtol=1e-9)


@pytest.mark.parametrize("engine", m5.ENGINES)
def test_both_engines_check_the_input(realistic, engine):
    arm = _arm(realistic, n=20)
    first = m5.track(arm, m5.Params.paper(), engine=engine)
    with pytest.raises(ConfigurationError, match="state must be"):
        m5.track(arm, m5.Params.paper(), state=first.final_state.x, engine=engine)
    with pytest.raises(ConfigurationError, match="model"):
        m5.track(arm, m5.Params.authors_code(), first.final_state, engine=engine)
    no_clavicle = dataclasses.replace(m5.Params.paper(), clavicle_fallback=False)
    with pytest.raises(ConfigurationError, match="clavicle"):
        m5.track(_arm(realistic, segments=SEG[:2], n=20), no_clavicle, engine=engine)
    segs = {k: v for k, v in arm.segments.items() if k != "forearm"}
    no_forearm = ArmInput(arm.side, arm.dt, MappingProxyType(segs), arm.calibration)
    with pytest.raises(ConfigurationError, match="forearm"):
        m5.track(no_forearm, m5.Params.paper(), engine=engine)


def test_engines_undo_the_same_updates(realistic):
    """Updates that overflow: both engines undo them (keep the prior) alike."""
    arm = _arm(realistic, n=300)
    fa = arm.segments["forearm"]
    gyro = fa.gyro.copy()
    gyro[100:103] = 1e308  # K y overflows
    segs = dict(arm.segments)
    segs["forearm"] = SegmentSignals(fa.acc, gyro, fa.mag)
    bad = ArmInput(arm.side, arm.dt, MappingProxyType(segs), arm.calibration)
    ref = m5.track(bad, m5.Params.paper(), engine="filterpy")
    fast = m5.track(bad, m5.Params.paper(), engine="fast")
    rejected = ref.diagnostics["rejected"]
    assert rejected[100:103].all() and rejected.sum() == 3
    np.testing.assert_array_equal(fast.diagnostics["rejected"], rejected)
    np.testing.assert_array_equal(fast.diagnostics["diverged"], ref.diagnostics["diverged"])
    np.testing.assert_allclose(fast.wrist_mm, ref.wrist_mm, rtol=1e-9, atol=1e-6)


def _divergence_loop(nis, P_diag, rejected, angle_idx, p, dim_z, diverged, window):
    """The per-sample bookkeeping :func:`m5_engine._divergence` replaces (as the loops had it)."""
    buf = list(window)
    bound = None if p.nis_probability is None else p.nis_factor * m5_engine._chi2(
        p.divergence_window * dim_z, p.nis_probability
    )  # fmt: skip
    div = np.zeros(len(nis), dtype=bool)
    for j in range(len(nis)):
        if rejected[j]:
            diverged = True
        if np.any(P_diag[j][angle_idx] > p.divergence_angle_std**2):
            diverged = True
        if bound is not None and np.isfinite(nis[j]):
            buf.append(nis[j])
            if len(buf) > p.divergence_window:
                buf.pop(0)
            if len(buf) == p.divergence_window and sum(buf) > bound:
                diverged = True
        div[j] = diverged
    return div, diverged, np.asarray(buf, dtype=float)


@pytest.mark.parametrize(
    ("window_size", "prob", "start"), [(0, 0.999, False), (7, 0.999, False), (12, 0.999, True),
                                       (3, None, False)]
)  # fmt: skip
def test_divergence_bookkeeping_equals_the_per_sample_loop(window_size, prob, start):
    rng = np.random.default_rng(2)
    p = dataclasses.replace(
        m5.Params.paper(), divergence_window=10, nis_probability=prob, nis_factor=0.05
    )
    n, dim_z = 200, 3
    nis = rng.chisquare(dim_z, n) * np.where(np.arange(n) > 120, 3.0, 1.0)
    nis[rng.random(n) < 0.1] = np.nan
    P_diag = rng.random((n, 6)) * 0.5
    P_diag[150, 3] = 2.0
    rejected = np.zeros(n, dtype=bool)
    rejected[170] = True
    window = rng.chisquare(dim_z, window_size)
    angle_idx = np.array([0, 3])
    got = m5_engine._divergence(nis, P_diag, rejected, angle_idx, p, dim_z, start, window)
    want = _divergence_loop(nis, P_diag, rejected, angle_idx, p, dim_z, start, window)
    np.testing.assert_array_equal(got[0], want[0])
    assert got[1] == want[1]
    np.testing.assert_array_equal(got[2], want[2])


@pytest.mark.parametrize("model_name", ["authors_5dof", "paper_7dof"])
@pytest.mark.parametrize("side", ["L", "R"])
def test_fast_unscented_positions_equal_the_reference(model_name, side):
    from imututorial.methods.m5_dh_ukf import _fast as fast

    rng = np.random.default_rng(9)
    model = m5.arm_model(model_name, LA, LF, side)
    n, k = 3 * model.n_joints, 6
    xs = rng.normal(size=(k, n))
    A = rng.normal(size=(k, n, n))
    Ps = 1e-3 * A @ np.swapaxes(A, -1, -2) + 1e-4 * np.eye(n)
    points = m5_ukf._SigmaPoints(n, alpha=1.0, beta=2.0, kappa=1.0)
    el, wr, cov = m5_engine._unscented_positions(model, xs, Ps, points, m5_ukf._RobustSqrt(), None)
    ch = model.chain
    out = np.empty((k, 3)), np.empty((k, 3)), np.empty((k, 3, 3))
    frames = np.array([model.shoulder_frame, model.elbow_frame, model.wrist_frame])
    lam = points.alpha**2 * (n + points.kappa) - n
    assert fast.positions_unscented(
        xs, Ps, lam + n, points.Wm, points.Wc, fast._JITTER, ch.offset, ch.d, ch.a,
        np.cos(ch.alpha), np.sin(ch.alpha), ch.T0, ch.mirror, frames, *out,
    )  # fmt: skip
    np.testing.assert_allclose(out[0], el, rtol=0, atol=1e-14)
    np.testing.assert_allclose(out[1], wr, rtol=0, atol=1e-14)
    np.testing.assert_allclose(out[2], cov, rtol=1e-12, atol=1e-18)


# ---------------------------------------------------------------------------- noise floor
#: E vs the Vicon wrist (mm) of method 5 on the short twins of ``short_ideal_pair`` (seed 0),
#: (L_EF, L_SF), with the accelerometer's two-level floor. Without it the authors' preset gave
#: 286.0/414.0 noise-free (R = its numerical floor); the paper preset's model errors dwarf
#: the floor (unchanged, 9.7/12.3). With the magnetometer's floor too the authors' noise-free
#: L_SF was 237.3 (why no preset sets it: ``Params.mag_noise_floor``).
M5_NOISE_FREE_VS_IDEAL = {
    "paper": {"noise-free": (9.7, 12.3), "ideal": (12.0, 18.6)},
    "authors_code": {"noise-free": (9.3, 100.8), "ideal": (21.3, 207.4)},
}


@pytest.mark.parametrize("preset", ["paper", "authors_code"])
def test_m5_noise_free_not_worse_than_with_the_units_noise(short_ideal_pair, preset):
    """Method 5 sets R from the recording's own N-pose rest; below the datasheet density the
    accelerometer's floor substitutes the authors' units' typical noise, so a noise-free
    recording is not worse than the same body with the units' noise (L_EF and L_SF)."""
    import warnings

    from imututorial.pipelines.reproduce import reproduce

    E = {}
    for name, data in short_ideal_pair.items():
        with warnings.catch_warnings():  # a short session's fits may warn
            warnings.simplefilter("ignore")
            res = reproduce(data, ["m5"], ["L_EF", "L_SF"], preset=preset, progress=False)
        t1 = res.tables.table1.set_index("trial")["E_mm"]
        E[name] = (t1["EFE"], t1["SFE"])
        if name == "noise-free":
            assert np.abs(res.noise["L_EF"].covariances["upper_arm"]["acc"]).max() < 1e-20
    want = M5_NOISE_FREE_VS_IDEAL[preset]
    np.testing.assert_allclose(E["noise-free"], want["noise-free"], atol=0.1)
    np.testing.assert_allclose(E["ideal"], want["ideal"], atol=0.1)
    assert all(f <= i for f, i in zip(E["noise-free"], E["ideal"], strict=True))


#: UpS1's units of the arms, the ones method 5 uses (shoulder, upper arm, forearm per side).
_M5_UPS1_UNITS = (
    "L_Shoulder",
    "L_upper_arm",
    "L_lower_arm",
    "R_Shoulder",
    "R_upper_arm",
    "R_lower_arm",
)


def test_m5_noise_floor_leaves_the_real_units_unchanged(ups1):
    """On the authors' units at rest (UpS1, 100 Hz) the accelerometer's test never fails for
    an arm unit, so every preset's R is the authors' rule bit for bit; the magnetometer's
    test (method 1's, off in every preset) would pass them too (it binds on Trunk only); the
    MTx gyroscope density fails on every one of them but R_upper_arm, whose gyroscope is 4×
    noisier (why no preset has a gyro floor)."""
    from imututorial.methods import nominal

    dt = 1.0 / ups1.sample_rate
    assert dt == pytest.approx(0.01)
    mag_on = m5.Params(
        mag_noise_floor=nominal.MAG_NOISE_RELATIVE, mag_noise_typical=nominal.MAG_TYPICAL_RELATIVE
    )
    gyro_test = nominal.white_noise_variance(nominal.GYRO_NOISE_DENSITY, dt)
    gyro_fails = []
    for limb in _M5_UPS1_UNITS:
        unit = ups1.imu[limb]
        cov = {k: np.cov(np.asarray(getattr(unit, k)).T) for k in ("gyro", "acc", "mag")}
        norm = float(np.median(np.linalg.norm(unit.mag, axis=1)))
        for p in (m5.Params.paper(), m5.Params.authors_code(), mag_on):
            out = m5_engine._floored_covariances(cov, dt, norm, p)
            for got, k in zip(out, ("gyro", "acc", "mag"), strict=True):
                np.testing.assert_array_equal(got, cov[k])
        if np.linalg.eigvalsh(cov["gyro"]).min() < gyro_test:
            gyro_fails.append(limb)
    assert gyro_fails == [u for u in _M5_UPS1_UNITS if u != "R_upper_arm"]


def test_m5_noise_floor_binds_only_below_the_test():
    from imututorial.methods import nominal

    dt = 0.01
    typ = nominal.white_noise_variance(nominal.ACC_TYPICAL_DENSITY, dt)
    zero = {k: np.zeros((3, 3)) for k in ("gyro", "acc", "mag")}
    gyro, acc, mag = m5_engine._floored_covariances(zero, dt, 80.0, m5.Params.authors_code())
    np.testing.assert_allclose(acc, typ * np.eye(3), atol=1e-18)
    assert not gyro.any() and not mag.any()  # no gyro or magnetometer floor in the presets
    one = dict(zero, acc=np.diag([1e-30, 2e-3, 3e-3]))
    _, acc, _ = m5_engine._floored_covariances(one, dt, 80.0, m5.Params.paper())
    np.testing.assert_allclose(acc, np.diag([typ, 2e-3, 3e-3]), atol=1e-18)
    on = m5.Params(mag_noise_floor=1e-3, mag_noise_typical=3e-3)
    _, _, mag = m5_engine._floored_covariances(zero, dt, 80.0, on)
    np.testing.assert_allclose(np.diag(mag), (3e-3 * 80.0) ** 2)
    with pytest.raises(ConfigurationError, match="acc_noise_typical"):
        m5.Params(acc_noise_typical=0.001)
    with pytest.raises(ConfigurationError, match="gyro_noise_floor"):
        m5.Params(gyro_noise_floor=-1.0)
