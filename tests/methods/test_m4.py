"""Method 4 (Bleser et al.'s kinematic-chain EKF with the head camera) on the digital twin.

* the analytic Jacobians of the measurement model against central differences;
* accuracy on the noise-free and the realistic twin, with and without the camera: wrist E
  against the twin's true wrist (aligned as :func:`imututorial.pipelines.reproduce.truth_errors`
  does) and the RMSE of every joint angle against the truth;
* a long recording (P symmetric positive definite throughout, no NaN, accurate to the end):
  90 s here, 10 minutes in ``make test-slow`` (marker ``slow``); its speed is measured in
  ``benchmarks/bench_methods.py``, never asserted here;
* corrupted inputs (a gyro spike, a wrong sensor-to-segment calibration) that make the filter
  diverge are reported in ``diagnostics["diverged"]``;
* the shoulder's gimbal lock (``q₂ = ±90°``): the co-rotation pseudo-measurement equals a
  filterpy update and keeps an abduction that turns back at the lock on its branch;
* split-run equality with the camera and the trunk/head filters (the registry contract test
  covers the plain input), the camera reader, the options.

The twin's default head camera (focal 900 px, tilted 40° down) never sees the left forearm
unit in L_EF nor in the N-pose; these tests use a wide-angle camera (500 px, 60° down), which
sees it in every L_EF frame.
"""

from __future__ import annotations

import dataclasses
import math
from types import MappingProxyType

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter

from imututorial.calibration import arm_input, calibrate_arm
from imututorial.calibration import camera as cam
from imututorial.errors import ConfigurationError
from imututorial.evaluation.experiment import evaluate_wrist
from imututorial.methods import METHODS
from imututorial.methods import m4_chain_ekf as m4
from imututorial.methods.base import ArmInput, SegmentSignals
from imututorial.pipelines.reproduce import protocol_for, twin_dataset
from imututorial.twin import TwinConfig
from imututorial.twin.body import rotation_about
from imututorial.twin.config import CameraModel

RUNS = ("L_EF", "L_SF", "L_SA")
SEGMENTS = ("upper_arm", "forearm", "trunk", "head")
WIDE = {"focal_px": 500.0, "tilt_deg": 60.0}


def _config(noise_free: bool, **motion) -> TwinConfig:
    if noise_free:
        cfg = TwinConfig.noise_free(camera=CameraModel(pixel_noise=0.0, **WIDE))
    else:
        cfg = TwinConfig(seed=3, camera=CameraModel(**WIDE))
    return cfg.replace(motion=dataclasses.replace(cfg.motion, runs=RUNS, **motion))


class Twin:
    """A twin data set with everything method 4 needs (camera read from the files)."""

    def __init__(self, cfg: TwinConfig, tmp_path):
        self.ds = twin_dataset(cfg, tmp_path)
        self.cal = calibrate_arm(
            self.ds.static, self.ds.calibration, self.ds.analysis, "L", segments=SEGMENTS
        )
        self.camcal = cam.camera_calibration_from_truth(self.ds.truth)
        self.cam_a = cam.read_camera(self.ds.analysis)
        #: what a user has: the session's camera calibration (with its errors)
        self.user_camcal = cam.camera_calibration(self.cam_a)
        self.cam_c = cam.read_camera(self.ds.calibration)

    def arm(self, run: str, camera: bool = True, session=None, user: bool = False) -> ArmInput:
        """One run's input; the camera with the truth's calibration, or with the session's
        (``user=True``, what the honest presets get in the pipeline)."""
        session = session or self.ds.analysis
        arm = arm_input(session, run, self.cal, segments=SEGMENTS)
        if not camera:
            return arm
        c = cam.camera_for_run(
            self.cam_a,
            session.segments[run],
            "L",
            self.user_camcal if user else self.camcal,
            npose_camera=self.cam_c,
            npose_rows=self.ds.calibration.segments["N"],
        )
        return cam.with_camera(arm, c)

    def errors(self, run: str, traj) -> tuple[float, dict[str, float]]:
        """Wrist E (mm, against the true wrist, truth_errors' alignment) and joint RMSE (°)."""
        t = self.ds.truth
        idx = self.ds.analysis.segments[run]
        ref = (t["points/L_wrist_m"][idx] - t["points/L_shoulder_m"][idx]) * 1000.0
        ev = evaluate_wrist(
            "4", traj.wrist_mm, ref, protocol_for(self.ds, run), mode="proper"
        ).evaluation
        rmse = {
            j: math.degrees(
                float(np.sqrt(np.mean((traj.joint_angles[:, i] - t[f"joints/L_{j}"][idx]) ** 2)))
            )
            for i, j in enumerate(m4.JOINTS)
        }
        return float(ev.E), rmse


@pytest.fixture(scope="module")
def ideal(tmp_path_factory):
    return Twin(_config(True), tmp_path_factory.mktemp("twin_ideal"))


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    return Twin(_config(False), tmp_path_factory.mktemp("twin_real"))


# ---------------------------------------------------------------------------- Jacobians
def _numerical(f, x, eps=1e-6):
    h0 = f(x)
    J = np.zeros((h0.size, x.size))
    for i in range(x.size):
        d = np.zeros_like(x)
        d[i] = eps
        J[:, i] = (f(x + d) - f(x - d)) / (2 * eps)
    return J


@pytest.mark.parametrize("side", ["L", "R"])
@pytest.mark.parametrize("camera", [False, True])
@pytest.mark.parametrize("heading", [False, True])
def test_jacobian_matches_numerical_differentiation(ideal, side, camera, heading):
    rng = np.random.default_rng(7)
    cal = dataclasses.replace(ideal.cal, side=side)
    params = m4.Params(shoulder_rhythm=(0.3, 0.2, -0.15, 0.05))  # all coupling terms active
    model = m4.ArmModel.build(cal, params)
    for _ in range(5):
        x = rng.normal(0.0, 0.6, 15)
        x[2::3] *= 10  # angular accelerations, rad/s²
        inp = m4.Inputs(
            rng.normal(0, 0.3, 3),
            m4.GRAVITY * rng.normal(0, 0.2, 3) + np.array([0, 0, m4.GRAVITY]),
            rng.normal(0, 40, 3),
            rng.normal(0, 40, 3),
            rng.normal(0, 40, 3),
            rng.normal(0, 40, 3),
            *(
                (
                    rotation_about(rng.normal(size=3), np.array(0.3)),
                    np.array([1.5, -0.2, 0.2]),
                    np.array([500.0, 510.0, 640.0, 512.0]),
                )
                if camera
                else (None, None, None)
            ),
        )
        h, H = m4.measurement(x, model, inp, heading=heading)
        assert h.shape == (12 + 2 * heading + 2 * camera,)
        Jn = _numerical(lambda xx, inp=inp: m4.measurement(xx, model, inp, heading=heading)[0], x)
        scale = np.maximum(1.0, np.abs(Jn).max(axis=1, keepdims=True))
        np.testing.assert_allclose(H / scale, Jn / scale, atol=1e-6)


def test_process_model_is_eq17():
    F, Q = m4.process_model(0.01, m4.Params())
    blk = F[3:6, 3:6]
    np.testing.assert_allclose(blk, [[1, 0.01, 0.5e-4], [0, 1, 0.01], [0, 0, 1]])
    assert np.allclose(F, np.kron(np.eye(5), blk))
    assert np.allclose(Q, Q.T) and np.linalg.eigvalsh(Q).min() > 0


# ---------------------------------------------------------------------------- accuracy
#: Bounds (mm, °) on the twin; the measured values are printed (pytest -s). The honest
#: defaults (``Params.paper()``: nominal mounting, published anthropometry) measured 0.6-10.4 mm
#: (ideal) and 4.6-10.3 mm (realistic); the oracle (``Params.oracle(truth)``: the twin's own
#: geometry) 0.6-5 mm. Joint angles are bounded for the oracle only: with the nominal 2:1
#: girdle rhythm the model's glenohumeral angles are not the twin's DoFs (another split of the
#: same arm orientation between girdle and shoulder), so their RMSE is no accuracy measure.
E_BOUND = {("ideal", "paper"): 20.0, ("real", "paper"): 20.0}
E_BOUND |= {("ideal", "oracle"): 10.0, ("real", "oracle"): 15.0}
JOINT_BOUND = {"ideal": 2.0, "real": 5.0}


@pytest.mark.parametrize("preset", ["paper", "oracle"])
@pytest.mark.parametrize("run", RUNS)
@pytest.mark.parametrize("which", ["ideal", "real"])
def test_accuracy_against_the_truth(request, which, run, preset):
    twin = request.getfixturevalue(which)
    params = m4.Params.paper() if preset == "paper" else m4.Params.oracle(twin.ds.truth)
    for camera in (True, False):
        traj = m4.track(twin.arm(run, camera, user=preset == "paper"), params)
        assert not traj.diagnostics["diverged"].any()
        E, rmse = twin.errors(run, traj)
        used = np.isfinite(traj.diagnostics["camera_innovation_px"]).sum()
        rejected = traj.diagnostics["camera_rejected"].sum()
        print(
            f"{which} {preset} {run} camera={camera}: E = {E:.2f} mm, camera frames used "
            f"{used} (gated out {rejected}), "
            "joint RMSE (°) " + ", ".join(f"{k} {v:.2f}" for k, v in rmse.items())
        )
        assert E < E_BOUND[(which, preset)], (camera, E)
        if preset == "oracle":
            for joint, value in rmse.items():
                assert value < JOINT_BOUND[which], (camera, joint, value)
        if camera:
            assert used > 0


# ---------------------------------------------------------------------------- long run
def _long_session(twin: Twin):
    """The whole analysis session (all runs and the rests between them) as one run."""
    s = twin.ds.analysis
    seg = dict(s.segments)
    seg["all"] = np.arange(s.n_samples)
    return dataclasses.replace(s, segments=MappingProxyType(seg))


def _check_long_run(twin: Twin) -> float:
    """Method 4 over the whole session of ``twin`` as one run: P SPD, no NaN, accurate.

    Returns the duration of the data in seconds.
    """
    session = _long_session(twin)
    arm = twin.arm("all", camera=True, session=session)
    traj = m4.track(arm)
    duration = arm.n_samples * arm.dt
    d = traj.diagnostics
    print(f"long run: {duration:.0f} s of data")
    assert (d["P_cholesky_min"] > 0).all()  # P SPD after every update
    P = traj.final_state.P
    np.testing.assert_array_equal(P, P.T)
    assert np.linalg.eigvalsh(P).min() > 0
    assert not d["numerical_failure"].any() and not d["diverged"].any()
    for key, value in d.items():
        if key not in ("camera_innovation_px", "camera_gate_d2"):  # NaN: no camera frame
            assert np.isfinite(value).all(), key
    for a in (traj.joint_angles, traj.wrist_mm, traj.elbow_mm, traj.q_forearm):
        assert np.isfinite(a).all()
    # accurate to the end (the truth of the whole session)
    t = twin.ds.truth
    ref = (t["points/L_wrist_m"] - t["points/L_shoulder_m"]) * 1000.0
    err = np.linalg.norm(_best_rotation(traj.wrist_mm, ref) - ref, axis=1)
    assert err.mean() < 15.0 and err[-3000:].mean() < 15.0
    return duration


def test_long_recording_stays_consistent(tmp_path_factory):
    """The whole session with the motion slowed 10x: ≈ 90 s of data."""
    twin = Twin(_config(False, slow=10), tmp_path_factory.mktemp("twin_long"))
    assert _check_long_run(twin) > 80.0


@pytest.mark.slow
def test_ten_minute_recording_stays_consistent(tmp_path_factory):
    """The stability run of ``make test-slow``: the motion slowed 94x, ≈ 10 minutes of data."""
    twin = Twin(_config(False, slow=94), tmp_path_factory.mktemp("twin_10min"))
    assert _check_long_run(twin) > 590.0


def _best_rotation(est, ref):
    """``est`` rotated by the proper rotation that best fits ``ref`` (Kabsch, no centring)."""
    U, _, Vt = np.linalg.svd(est.T @ ref)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    return est @ (Vt.T @ D @ U.T).T


# ---------------------------------------------------------------------------- robustness
def _with_forearm_gyro(arm: ArmInput, gyro: np.ndarray) -> ArmInput:
    s = dict(arm.segments)
    fa = s["forearm"]
    s["forearm"] = SegmentSignals(fa.acc, gyro, fa.mag)
    return ArmInput(arm.side, arm.dt, MappingProxyType(s), arm.calibration, arm.camera)


def test_clean_run_is_not_flagged(real):
    traj = m4.track(real.arm("L_EF", camera=False).select(slice(0, 1200)))
    d = traj.diagnostics
    assert not d["diverged"].any()
    assert d["nis_exceed_fraction"].max() < 0.1


def test_gyro_spike_divergence_is_reported(real):
    arm = real.arm("L_EF", camera=False).select(slice(0, 1200))
    gyro = arm.segments["forearm"].gyro.copy()
    gyro[800:820, 1] += 20.0  # 20 rad/s for 0.2 s: the elbow "turns" 4 rad that never were
    traj = m4.track(_with_forearm_gyro(arm, gyro))
    d = traj.diagnostics
    assert not d["diverged"][:800].any()
    assert d["diverged"][-1] and d["diverged"].argmax() < 900
    assert np.isfinite(traj.wrist_mm).all()  # marked, never NaN
    assert traj.final_state.diverged


def test_wrong_calibration_divergence_is_reported(real):
    arm = real.arm("L_EF", camera=False).select(slice(0, 1200))
    R = dict(arm.calibration.R_segment_sensor)
    R["forearm"] = R["forearm"] @ rotation_about(np.array([0, 1.0, 0]), np.array(np.pi / 4))
    bad = dataclasses.replace(arm.calibration, R_segment_sensor=MappingProxyType(R))
    traj = m4.track(ArmInput(arm.side, arm.dt, arm.segments, bad))
    assert traj.diagnostics["diverged"].any()


def test_numerical_failure_is_marked_not_returned_as_nan(real):
    arm = real.arm("L_EF", camera=False).select(slice(0, 300))
    gyro = arm.segments["forearm"].gyro.copy()
    gyro[100, :] = 1e200  # overflows the update
    traj = m4.track(_with_forearm_gyro(arm, gyro))
    d = traj.diagnostics
    assert d["numerical_failure"][100] and not d["numerical_failure"][:100].any()
    assert d["diverged"][100:].all() and not d["diverged"][:100].any()
    assert np.isfinite(traj.joint_angles).all() and np.isfinite(traj.wrist_mm).all()


# ---------------------------------------------------------------------------- gimbal lock
def _spd(rng, n=15):
    A = rng.normal(size=(n, n))
    return A @ A.T + n * np.eye(n)


def test_lock_update_is_a_kalman_update_of_the_co_rotation_rate():
    rng = np.random.default_rng(5)
    P = _spd(rng)
    x = rng.normal(0.0, 0.3, 15)
    x[3] = math.radians(30.0)  # q₂ 60° from the lock: not applied
    same_x, same_P, w = m4.lock_update(x, P, 0.5)
    assert w == 0.0 and same_x is x and same_P is P
    x[3] = math.radians(95.0)
    x[1], x[7] = 2.0, 1.5  # co-rotating at 3.5 rad/s
    xu, Pu, w = m4.lock_update(x, P, 0.5)
    assert w == pytest.approx(1.0 - (math.cos(x[3]) / 0.5) ** 2)
    # filterpy's EKF update with the same linearisation (the reference implementation)
    H = np.zeros((1, 15))
    H[0, 1], H[0, 3], H[0, 7] = math.sin(x[3]), math.cos(x[3]) * x[1], 1.0
    ref = ExtendedKalmanFilter(dim_x=15, dim_z=1)
    ref.x, ref.P = x.copy(), P.copy()
    h = math.sin(x[3]) * x[1] + x[7]
    ref.update(np.zeros(1), lambda _x: H, lambda _x: np.array([h]), R=np.array([[(0.5 / w) ** 2]]))
    np.testing.assert_allclose(xu, ref.x, atol=1e-12)
    np.testing.assert_allclose(Pu, ref.P, atol=1e-9)
    assert abs(math.sin(xu[3]) * xu[1] + xu[7]) < abs(h)  # the co-rotation is held back
    assert np.linalg.eigvalsh(0.5 * (Pu + Pu.T)).min() > 0
    off = m4.lock_update(x, P, math.inf)
    assert off[0] is x and off[2] == 0.0


def test_abduction_through_the_lock_stays_on_its_branch(real):
    """L_SA with the nominal 2:1 rhythm turns back at q₂ ≈ 90°: without the pseudo-measurement
    flexion and rotation co-rotate there (the girdle branch; on the 10-minute run this ended
    at q₁ ≈ q₃ ≈ −265° and a divergence), with it they stay at the truth's zero."""
    arm = real.arm("L_SA", camera=False)
    free = m4.track(arm, m4.Params(lock_rate_std=math.inf))
    held = m4.track(arm)
    co = {}
    for name, traj in (("free", free), ("held", held)):
        q = np.degrees(traj.joint_angles)
        co[name] = float(np.abs(q[:, [0, 2]]).max())
        print(
            f"{name}: max |q1|, |q3| = {co[name]:.1f}°, E = {real.errors('L_SA', traj)[0]:.1f} mm"
        )
    assert not free.diagnostics["lock_weight"].any()
    assert held.diagnostics["lock_weight"].max() > 0.9  # the run reaches the lock
    assert co["free"] > 15.0 and co["held"] < 10.0
    assert real.errors("L_SA", held)[0] < real.errors("L_SA", free)[0]


# ---------------------------------------------------------------------------- split run
def test_split_run_equals_one_run_with_camera(ideal):
    arm = ideal.arm("L_EF", camera=True).select(slice(0, 700))
    whole = m4.track(arm)
    assert np.isfinite(whole.diagnostics["camera_innovation_px"]).sum() > 50
    cut = 333
    first = m4.track(arm.select(slice(0, cut)))
    second = m4.track(arm.select(slice(cut, 700)), state=first.final_state)
    for name in ("joint_angles", "wrist_mm", "q_forearm"):
        joined = np.concatenate([getattr(first, name), getattr(second, name)])
        np.testing.assert_allclose(joined, getattr(whole, name), atol=1e-9, err_msg=name)
    joined = np.concatenate(
        [first.diagnostics["camera_innovation_px"], second.diagnostics["camera_innovation_px"]]
    )
    np.testing.assert_allclose(joined, whole.diagnostics["camera_innovation_px"], atol=1e-9)


# ---------------------------------------------------------------------------- camera input
def test_read_camera_and_camera_for_run(ideal):
    c = ideal.cam_a
    assert set(c) >= {"sample", "time", "L_wrist", "R_wrist"}
    assert c["sample"][0] == 0 and np.all(np.diff(c["sample"]) == 8)  # 12.5 Hz at 100 Hz
    assert cam.read_camera(ideal.ds.static) is None  # a file without q.cam (as the real ones)
    rows = ideal.ds.analysis.segments["L_EF"]
    run_cam = cam.camera_for_run(c, rows, "L", ideal.camcal)
    assert run_cam["valid"].all() and run_cam["npose_uv"].shape == (0, 2)
    k = 5
    session_row = rows[run_cam["index"][k]]
    j = int(np.flatnonzero(c["sample"] == session_row)[0])
    np.testing.assert_array_equal(run_cam["uv"][k], c["L_wrist"][j, :2])
    npose = cam.camera_for_run(
        c,
        rows,
        "L",
        ideal.camcal,
        npose_camera=ideal.cam_c,
        npose_rows=ideal.ds.calibration.segments["N"],
    )["npose_uv"]
    assert npose.shape[0] > 50


def test_camera_calibration_recovers_the_shoulder_vector(ideal):
    """With the true depth prior (the oracle), the N-pose ray gives the true camera vector;
    with the nominal prior, the error is the prior's error along the ray only."""
    arm = ideal.arm("L_EF", camera=True)
    c = m4.calibrate(arm, m4.Params.oracle(ideal.ds.truth))
    assert c.camera_source == "npose"
    t = ideal.ds.truth
    i = ideal.ds.analysis.segments["L_EF"][0]
    # the true camera position relative to the shoulder, in the trunk frame (N-pose at rest)
    R_head = m4.quat.matrix_from_quat(t["segments/head/q_wb"][i])
    cam_w = t["segments/head/origin_m"][i] + R_head @ t["camera/position_in_head_m"]
    R_trunk = m4.quat.matrix_from_quat(t["segments/trunk/q_wb"][i])
    d_true = R_trunk.T @ (cam_w - t["points/L_shoulder_m"][i])
    np.testing.assert_allclose(c.camera_shoulder_m, d_true, atol=0.01)
    nominal = m4.calibrate(arm)
    prior = np.array(m4.Params().camera_prior_mm) / 1000.0
    assert np.linalg.norm(nominal.camera_shoulder_m - d_true) < np.linalg.norm(prior - d_true)


def test_camera_needs_the_head_unit(ideal):
    arm = ideal.arm("L_EF", camera=True)
    segs = {k: v for k, v in arm.segments.items() if k != "head"}
    arm = ArmInput(arm.side, arm.dt, MappingProxyType(segs), arm.calibration, arm.camera)
    with pytest.raises(ConfigurationError, match="head"):
        m4.track(arm)


# ---------------------------------------------------------------------------- options
def test_registered_with_presets():
    spec = METHODS["m4"]
    assert spec.label == "4" and spec.track is m4.track
    assert spec.presets["authors_code"]().positions == "chain"  # contract: a rigid arm
    assert m4.Params.authors_code(bleser_positions=True).positions == "authors"


def test_authors_positions_reproduce_the_non_orthogonal_rpy(ideal):
    model = m4.ArmModel.build(ideal.cal, m4.Params())
    rng = np.random.default_rng(1)
    q = rng.uniform(-1.5, 1.5, (500, 5))
    elbow, wrist = m4.positions_from_angles(q, model, authors=True)
    np.testing.assert_allclose(np.linalg.norm(elbow, axis=1), 0.28)  # Ry* keeps e_z's norm
    lf = np.linalg.norm(wrist - elbow, axis=1)
    assert lf.min() < 0.2 and lf.max() > 0.3  # the forearm is not rigid
    # the chain keeps both lengths; with zero angles both coincide (the hanging arm)
    e, w = m4.positions_from_angles(q, model)
    np.testing.assert_allclose(np.linalg.norm(w - e, axis=1), 0.265)
    z = np.zeros((1, 5))
    chain0 = m4.positions_from_angles(z, model)
    for a, b in zip(chain0, m4.positions_from_angles(z, model, authors=True), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-12)
    # the option in the tracker: same filter, other positions
    arm = ideal.arm("L_SF", camera=False).select(slice(0, 600))
    chain = m4.track(arm)
    bleser = m4.track(arm, m4.Params.authors_code(bleser_positions=True))
    np.testing.assert_array_equal(chain.joint_angles, bleser.joint_angles)
    assert np.isfinite(bleser.wrist_mm).all()


def test_no_heading_and_no_trunk_still_track(ideal):
    arm = ideal.arm("L_EF", camera=False)
    plain = ArmInput(
        arm.side,
        arm.dt,
        MappingProxyType({k: arm.segments[k] for k in ("upper_arm", "forearm")}),
        arm.calibration,
    )
    traj = m4.track(plain, m4.Params(use_heading=False))
    E, _ = ideal.errors("L_EF", traj)
    assert E < 10.0


@pytest.mark.parametrize(
    "change",
    [
        {"jerk_psd": (1.0, 1.0, 1.0, 1.0)},
        {"gyro_noise": 0.0},
        {"positions": "rpy"},
        {"nis_window": 0},
        {"nis_probability": 1.0},
        {"pixel_noise": float("nan")},
        {"lock_rate_std": 0.0},
    ],
)
def test_params_validate(change):
    with pytest.raises(ConfigurationError):
        m4.Params(**change)


def test_the_sessions_carry_a_camera_calibration_with_realistic_errors(real, tmp_path, monkeypatch):
    """The twin writes what a user's checkerboard and camera-IMU calibration gives (q.cam),
    not the truth; reproduce gives it to the honest presets and the truth only to the oracle."""
    from imututorial.methods import base
    from imututorial.pipelines.reproduce import reproduce

    model = CameraModel(**WIDE)
    user = cam.camera_calibration(real.cam_a)
    exact = cam.camera_calibration_from_truth(real.ds.truth)
    # the same camera in both sessions (one calibration)
    for k in ("intrinsics", "R_unit_camera"):
        np.testing.assert_array_equal(user[k], cam.camera_calibration(real.cam_c)[k])
    dK = user["intrinsics"] - exact["intrinsics"]
    assert np.all(dK != 0.0)
    assert np.abs(dK[:2]).max() < 5 * model.calibration_focal_sd_px
    assert np.abs(dK[2:]).max() < 5 * model.calibration_principal_sd_px
    R = exact["R_unit_camera"].T @ user["R_unit_camera"]
    angle = np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))
    assert 0.0 < angle < 5 * np.sqrt(3) * model.calibration_rotation_sd_deg
    np.testing.assert_allclose(
        user["R_unit_camera"] @ user["R_unit_camera"].T, np.eye(3), atol=1e-9
    )
    # a noise-free camera calibrates exactly
    nf = Twin(
        _config(True, slow=1, fast=1).replace(camera=TwinConfig.noise_free().camera), tmp_path
    )
    exact_nf = cam.camera_calibration_from_truth(nf.ds.truth)
    for k, v in cam.camera_calibration(nf.cam_a).items():
        np.testing.assert_allclose(v, exact_nf[k], atol=1e-12)
    # the pipeline: the user's calibration for the paper preset, the truth's for the oracle
    seen = {}
    orig = m4.track

    def spy(arm, params=None):
        seen.setdefault(params == m4.Params.paper(), arm.camera["intrinsics"])
        return orig(arm, params)

    monkeypatch.setitem(base._REGISTRY, "m4", dataclasses.replace(METHODS["m4"], track=spy))
    for preset in ("paper", "oracle"):
        reproduce(real.ds, ["m4"], ["L_EF"], preset=preset, progress=False)
    np.testing.assert_array_equal(seen[True], user["intrinsics"])
    np.testing.assert_array_equal(seen[False], exact["intrinsics"])
    # a camera read without a calibration is a clear error
    with pytest.raises(ConfigurationError, match="no calibration"):
        cam.camera_calibration({k: v for k, v in real.cam_a.items() if k != "intrinsics"})


# ---------------------------------------------------------------------------- engines
def _same_run(a, b):
    """Two engines' trajectories: outputs, every diagnostic and the final state agree."""
    for name in ("q_upper_arm", "q_forearm", "elbow_mm", "wrist_mm", "joint_angles"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=1e-9, atol=1e-9)
    assert set(a.diagnostics) == set(b.diagnostics)
    for key, value in a.diagnostics.items():
        other = b.diagnostics[key]
        assert np.asarray(other).dtype == np.asarray(value).dtype, key
        np.testing.assert_allclose(other, value, rtol=1e-7, atol=1e-9, err_msg=key)
    fa, fb = a.final_state, b.final_state
    np.testing.assert_allclose(fb.x, fa.x, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fb.P, fa.P, rtol=1e-7, atol=1e-12)
    np.testing.assert_array_equal(fb.exceed, fa.exceed)
    assert (fb.n_samples, fb.diverged) == (fa.n_samples, fa.diverged)
    # the trunk/head sub-filters (method 3) run with the same engine as method 4
    for sa, sb in ((fa.trunk, fb.trunk), (fa.head, fb.head)):
        assert (sa is None) == (sb is None)
        if sa is not None:
            np.testing.assert_allclose(sb.q, sa.q, rtol=0, atol=1e-12)


@pytest.mark.parametrize("preset", ["paper", "oracle", "no_heading"])
def test_fast_engine_equals_filterpy_with_camera_and_lock(real, preset):
    """The camera (gate, pose noise), the gimbal-lock band (L_SA) and the trunk/head filters:
    both engines give the same trajectory, diagnostics and state; a split run continues
    across engines."""
    params = {
        "paper": m4.Params.paper(),
        "oracle": m4.Params.oracle(real.ds.truth),
        "no_heading": m4.Params(use_heading=False),
    }[preset]
    for run in ("L_EF", "L_SA"):
        arm = real.arm(run, camera=True, user=preset != "oracle")
        ref = m4.track(arm, params, engine="filterpy")
        fast = m4.track(arm, params, engine="fast")
        _same_run(ref, fast)
        assert np.isfinite(ref.diagnostics["camera_innovation_px"]).sum() > 20
        if run == "L_SA":
            assert ref.diagnostics["lock_weight"].max() > 0.5
    cut = 333
    first = m4.track(arm.select(slice(0, cut)), params, engine="fast")
    second = m4.track(arm.select(slice(cut, None)), params, first.final_state, engine="filterpy")
    joined = np.concatenate([first.wrist_mm, second.wrist_mm])
    np.testing.assert_allclose(joined, ref.wrist_mm, rtol=1e-9, atol=1e-9)


def test_fast_engine_reports_failures_like_filterpy(real):
    """The numerical failure (an overflowing gyro), the divergence after a gyro spike and a
    wrong calibration: the same flags, re-initialisations and NIS in both engines."""
    arm = real.arm("L_EF", camera=False).select(slice(0, 1000))
    gyro = arm.segments["forearm"].gyro.copy()
    gyro[100, :] = 1e200
    gyro[600:620, 1] += 20.0
    bad = _with_forearm_gyro(arm, gyro)
    ref = m4.track(bad, engine="filterpy")
    fast = m4.track(bad, engine="fast")
    assert ref.diagnostics["numerical_failure"][100] and ref.diagnostics["diverged"][-1]
    _same_run(ref, fast)
    R = dict(arm.calibration.R_segment_sensor)
    R["forearm"] = R["forearm"] @ rotation_about(np.array([0, 1.0, 0]), np.array(np.pi / 4))
    wrong = ArmInput(
        arm.side,
        arm.dt,
        arm.segments,
        dataclasses.replace(arm.calibration, R_segment_sensor=MappingProxyType(R)),
    )
    _same_run(m4.track(wrong, engine="filterpy"), m4.track(wrong, engine="fast"))


def test_both_engines_keep_every_posterior_covariance_on_request(real):
    """The loops' ``keep_P`` option (method 6's forward pass): every sample's posterior P, the
    same in both engines (the camera, the lock band, a re-initialisation), its diagonal the
    ``P_diag`` diagnostic and its last the final P; off by default, and the rest of the loop's
    output does not depend on it."""
    arm = real.arm("L_SA", camera=True, user=True)
    gyro = arm.segments["forearm"].gyro.copy()
    gyro[100, :] = 1e200
    s = m4.engine_setup(_with_forearm_gyro(arm, gyro), m4.Params.paper(), None)
    kept = {}
    for engine in m4.ENGINES:
        plain = m4.engine_loop(s, engine)
        out = kept[engine] = m4.engine_loop(s, engine, keep_P=True)
        assert plain.P_post is None
        assert out.P_post.shape == (s.n, 15, 15)
        np.testing.assert_array_equal(np.diagonal(out.P_post, axis1=1, axis2=2), out.P_diag)
        np.testing.assert_array_equal(out.P_post[-1], out.P)
        for name in m4.Loop._fields[:-1]:
            np.testing.assert_array_equal(getattr(out, name), getattr(plain, name), name)
    ref = kept["filterpy"]
    assert ref.failure[100] and ref.lock_w.max() > 0.5 and np.isfinite(ref.cam_innov).sum() > 20
    np.testing.assert_array_equal(ref.P_post[100], s.P0)  # re-initialised
    np.testing.assert_allclose(kept["fast"].P_post, ref.P_post, rtol=1e-7, atol=1e-12)


@pytest.mark.parametrize("engine", m4.ENGINES)
def test_both_engines_check_the_input(ideal, engine):
    arm = ideal.arm("L_EF", camera=True).select(slice(0, 50))
    with pytest.raises(ConfigurationError, match="Params"):
        m4.track(arm, METHODS["m1"].params(), engine=engine)
    with pytest.raises(ConfigurationError, match="State"):
        m4.track(arm, state=object(), engine=engine)
    segs = {k: v for k, v in arm.segments.items() if k != "forearm"}
    with pytest.raises(ConfigurationError, match="forearm"):
        m4.track(dataclasses.replace(arm, segments=MappingProxyType(segs)), engine=engine)
    first = m4.track(arm, engine=engine)
    with pytest.raises(ConfigurationError, match="nis_window"):
        m4.track(arm, m4.Params(nis_window=10), first.final_state, engine=engine)
    camera = dict(arm.camera)
    del camera["intrinsics"]
    with pytest.raises(ConfigurationError, match="intrinsics"):
        m4.track(cam.with_camera(arm, camera), engine=engine)
    with pytest.raises(ConfigurationError, match="engine"):
        m4.track(arm, engine="numba")


@pytest.mark.parametrize("side", ["L", "R"])
def test_compiled_kinematics_equals_the_original(real, side):
    """The fast engine's outputs go through a compiled copy of the chain's frames and points
    (``_fast.kinematics``): the numpy original's values to rounding, on any angles."""
    from imututorial.methods.m4_chain_ekf import _engine, _fast

    arm = real.arm("L_EF")
    model = m4.engine_setup(arm, m4.Params.paper(), None, "fast").model
    model = dataclasses.replace(model, side=side)
    rng = np.random.default_rng(3)
    X = rng.uniform(-3.0, 3.0, size=(200, 15))
    R_WT = rotation_about(rng.normal(size=3), rng.uniform(-3.0, 3.0, size=200))
    want = _engine.kinematics(X[:, 0::3], model, R_WT)
    got = _fast.kinematics(X[:, 0::3], model, R_WT)
    for w, g in zip(want, got, strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-14)
