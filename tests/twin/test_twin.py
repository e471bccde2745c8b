"""Physics tests of the digital twin (:mod:`imututorial.twin`).

Every expected value is derived here, independently of the generator's formulas: rotations and
forward kinematics with scipy ``Rotation``, derivatives by finite differences of the Vicon
record and of the truth joint angles, orientations by integrating the gyroscope with our own
integrator. The twin's code is only used to produce the data (``simulate_all``), to write and
read it, and as a source of *data* (segment offsets and axes of ``Body.standard()``, mounting
positions of ``twin.sensors.mounts``).

Channel columns of a limb matrix are located through ``recording.UPS_LABELS`` (the file's
``q.imu.labels``), not through the reader's column table.
"""

from __future__ import annotations

import dataclasses
import os
import stat

import h5py
import numpy as np
import pytest
from scipy.signal import find_peaks
from scipy.spatial.transform import Rotation

from imututorial.errors import ConfigurationError, DataFormatError, DataNotFoundError
from imututorial.io.recording import UPS_LABELS, read_session
from imututorial.twin import (
    ALL_RUNS,
    Body,
    MagneticDisturbance,
    TwinConfig,
    ViconErrors,
    read_truth,
    simulate_all,
    write_sessions,
)
from imututorial.twin.sensors import mounts
from tests.conftest import ROOT

G = 9.81
H = 0.01  # s, 100 Hz
DEG = np.pi / 180
SHARED_DATA = ROOT.parent / "shared" / "data"
SMALL_RUNS = ("L_EF", "L_SA")
ARM_UNITS = ("L_upper_arm", "L_lower_arm", "R_upper_arm", "R_lower_arm")
ALL_UNITS = (
    "R_Shoulder",
    "Pelvis",
    "R_lower_arm",
    "L_upper_arm",
    "Trunk",
    "cam_imu",
    "R_upper_arm",
    "L_lower_arm",
    "L_Shoulder",
)
#: Units that move in the noise-free analysis session (no sway: trunk, pelvis, head are still).
MOVING_UNITS = (*ARM_UNITS, "L_Shoulder", "R_Shoulder")
#: The DoF each movement of the protocol moves (paper Sec. 4.2).
MOVING_DOF = {
    "EF": "elbow_flexion",
    "EP": "pronation",
    "SF": "shoulder_flexion",
    "SA": "shoulder_abduction",
    "SR": "shoulder_rotation",
}


def _col(label: str) -> int:
    return UPS_LABELS.index(label)


TIME = _col("timestamp")
MAG = slice(_col("magx"), _col("magz") + 1)
ACC = slice(_col("accx"), _col("accz") + 1)
GYRO = slice(_col("gyrox"), _col("gyroz") + 1)


def _rot(q: np.ndarray) -> Rotation:
    return Rotation.from_quat(np.asarray(q), scalar_first=True)


def _config(runs=SMALL_RUNS, *, imu=None, vicon=None, seed=0, **motion) -> TwinConfig:
    """A noise-free config with the given runs, optionally one error source switched on."""
    cfg = TwinConfig.noise_free(seed=seed)
    return cfg.replace(
        motion=dataclasses.replace(cfg.motion, runs=runs, **motion),
        imu=cfg.imu if imu is None else imu,
        vicon=cfg.vicon if vicon is None else vicon,
    )


def _with_imu(**changes) -> TwinConfig:
    return _config(imu=dataclasses.replace(TwinConfig.noise_free().imu, **changes))


def _rows(session, window: str) -> np.ndarray:
    """0-based rows of a window of ``session.segments`` (stored 1-based, as in MATLAB)."""
    return np.asarray(session.segments[window]) - 1


# ------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="session")
def nf():
    """Noise-free twin with every functional run (all movements, both arms)."""
    return simulate_all(_config(ALL_RUNS))


@pytest.fixture(scope="session")
def small():
    """Noise-free twin with two runs (L_EF, L_SA): the reference of the one-source configs."""
    return simulate_all(_config())


@pytest.fixture(scope="session")
def nf_analysis(nf):
    return nf["analysis"]


# ------------------------------------------------------------------------------- 1 static
def test_static_table_accelerometer_reads_g(nf):
    s = nf["static"]
    for limb in ALL_UNITS:
        m = s.imu[limb]
        np.testing.assert_allclose(np.linalg.norm(m[:, ACC], axis=1), G, atol=1e-6, err_msg=limb)
        np.testing.assert_allclose(m[:, GYRO], 0.0, atol=1e-12, err_msg=limb)
        # the units lie flat: +g along the sensor z axis (the real UpS1 reads the same)
        np.testing.assert_allclose(m[:, ACC], [[0, 0, G]] * len(m), atol=1e-9, err_msg=limb)


def test_n_pose_accelerometer_reads_g_along_world_up(nf):
    s = nf["calibration"]
    rows = _rows(s, "N")
    assert len(rows) >= 400  # 5 s of N-pose
    for limb in ALL_UNITS:
        acc = s.imu[limb][rows, ACC]
        # trunk sway is off in noise_free: the subject is perfectly still, so exactly g
        np.testing.assert_allclose(np.linalg.norm(acc, axis=1), G, atol=1e-6, err_msg=limb)
        np.testing.assert_allclose(s.imu[limb][rows, GYRO], 0.0, atol=1e-12, err_msg=limb)
        up_s = _rot(s.truth[f"units/{limb}/q_ws"][rows]).inv().apply([0.0, 0.0, G])
        np.testing.assert_allclose(acc, up_s, atol=1e-9, err_msg=limb)


# ------------------------------------------------------------------------ 2 gyro integration
def _integrate_gyro(q0: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Orientations q_ws (n, u, 4) from q_ws(0) (u, 4) and body-frame rates w (n, u, 3).

    Our own integrator: q_{k+1} = q_k ⊗ exp(φ_k / 2) with the rotation-vector increment
    φ_k = ∫ω dt + (h²/12) ω_k × ω_{k+1} (Bortz coning term for a linearly varying rate);
    ∫ω dt over [t_k, t_k+1] by the 4-point cubic quadrature
    h/24 (−ω_{k−1} + 13 ω_k + 13 ω_{k+1} − ω_{k+2}) (trapezoid in the first and last step).
    """
    n = w.shape[0]
    inc = 0.5 * H * (w[:-1] + w[1:])
    inc[1:-1] = H / 24 * (-w[:-3] + 13 * w[1:-2] + 13 * w[2:-1] - w[3:])
    inc += H**2 / 12 * np.cross(w[:-1], w[1:])
    dq = _rot_vec_quats(inc)
    out = np.empty((n, *q0.shape))
    out[0] = q0
    q = q0
    for k in range(n - 1):
        q = _hamilton(q, dq[k])
        out[k + 1] = q
    return out


def _rot_vec_quats(phi: np.ndarray) -> np.ndarray:
    angle = np.linalg.norm(phi, axis=-1, keepdims=True)
    sinc = np.sinc(angle / (2 * np.pi)) * 0.5  # sin(a/2)/a, well defined at 0
    return np.concatenate([np.cos(angle / 2), sinc * phi], axis=-1)


def _hamilton(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    pw, pv = p[..., :1], p[..., 1:]
    qw, qv = q[..., :1], q[..., 1:]
    return np.concatenate(
        [pw * qw - np.sum(pv * qv, -1, keepdims=True), pw * qv + qw * pv + np.cross(pv, qv)], -1
    )


def test_gyro_integrates_to_truth_orientation(nf_analysis):
    s = nf_analysis
    q0 = np.array([s.truth[f"units/{u}/q_ws"][0] for u in ALL_UNITS])
    w = np.stack([s.imu[u][:, GYRO] for u in ALL_UNITS], axis=1)
    q = _integrate_gyro(q0, w)
    errors = {}
    for i, u in enumerate(ALL_UNITS):
        err = (_rot(q[:, i]).inv() * _rot(s.truth[f"units/{u}/q_ws"])).magnitude()
        errors[u] = np.rad2deg(err.max())
    # Measured over the whole noise-free analysis session (all 10 runs, 231 s, 23151 samples):
    # max error 0.0026° on the arm units, 0.0006° on the shoulders, 0 on the still units, and
    # < 4e-9° at the end of the session (our integrator above). The plain q ⊗ exp(ω̄h/2), ω̄
    # the mean of consecutive samples, gives 0.050°: its O(h²·θ̈) error during the fast moves.
    assert max(errors.values()) < 0.01, errors


# ----------------------------------------------------------- 3 accelerometer, gyro vs Vicon
@pytest.fixture(scope="session")
def vicon_vs_imu(nf_analysis):
    """Per moving unit: errors of the IMU against finite differences of the Vicon record."""
    s = nf_analysis
    out = {}
    for u in MOVING_UNITS:
        vic = s.vicon[u]
        assert np.all(vic[:, 0] == 1)
        R_wc = _rot(vic[:, 4:8])
        R_ws_truth = _rot(s.truth[f"units/{u}/q_ws"])
        R_sc = R_ws_truth.inv() * R_wc
        drift = (R_sc[0].inv() * R_sc).magnitude().max()
        R_ws = R_wc * R_sc[0].inv()  # the sensor orientation seen by Vicon
        p = vic[:, 1:4] / 1000.0
        a_fd = (p[2:] - 2 * p[1:-1] + p[:-2]) / H**2
        f_s = R_ws[1:-1].inv().apply(a_fd - [0.0, 0.0, -G])
        e_acc = np.linalg.norm(f_s - s.imu[u][1:-1, ACC], axis=1)
        # 5-point stencil: O(h⁴) away from the knots of the minimum-jerk profiles
        a5 = (-p[4:] + 16 * p[3:-1] - 30 * p[2:-2] + 16 * p[1:-3] - p[:-4]) / (12 * H**2)
        f5 = R_ws[2:-2].inv().apply(a5 - [0.0, 0.0, -G])
        e_acc5 = np.linalg.norm(f5 - s.imu[u][2:-2, ACC], axis=1)
        moving5 = np.linalg.norm(s.imu[u][2:-2, GYRO], axis=1) > 0.5  # rad/s
        w_fd = (R_ws[:-2].inv() * R_ws[2:]).as_rotvec() / (2 * H)
        e_gyro = np.linalg.norm(w_fd - s.imu[u][1:-1, GYRO], axis=1)
        out[u] = {
            "drift": drift,
            "R_sc": R_sc[0],
            "acc": e_acc,
            "acc5": e_acc5,
            "acc5_moving": e_acc5[moving5],
            "acc_max": np.linalg.norm(s.imu[u][:, ACC], axis=1).max(),
            "gyro": e_gyro,
        }
    return out


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2)))


def test_vicon_cluster_frame_is_a_constant_rotation_of_the_sensor_frame(nf, vicon_vs_imu):
    static = nf["static"]
    for u, r in vicon_vs_imu.items():
        assert r["drift"] < 1e-9, u
        # the cluster frames were defined on the table with the Vicon axes: R_sc = R_ws(table)ᵀ
        R_ws_table = _rot(static.truth[f"units/{u}/q_ws"][0])
        assert (R_ws_table * r["R_sc"]).magnitude() < 1e-9, u
        np.testing.assert_allclose(static.vicon[u][:, 4:8], [[1, 0, 0, 0]] * 100, atol=1e-12)


def test_accelerometer_matches_second_difference_of_vicon(vicon_vs_imu):
    # Central second difference at h = 10 ms. Its error is h²/12·p'''' on smooth stretches
    # and h·Δp'''/6 at the knots of the minimum-jerk profiles, which are C² but whose jerk
    # jumps by 60·A·r/T³ (A ≈ 2 rad, T = 0.4 s in the fast repetitions, r ≈ 0.5 m from the
    # shoulder to the forearm unit: ≈ 1000 m/s³ → 1.7 m/s²). So the suggested "max < 0.3"
    # cannot hold at 100 Hz on the fast repetitions. Measured (all runs, 231 s):
    # lower arms RMS 0.057, max 2.00 m/s² (max |f| 72.8); upper arms 0.021 / 0.78 (32.3);
    # shoulders 0.003 / 0.12 (12.1). Tolerances: RMS < 0.1 m/s², max < 4 % of the largest
    # reading. That the residual is discretisation, not model error: with the 5-point
    # stencil (O(h⁴) between knots) the error while the unit moves (|ω| > 0.5 rad/s) has a
    # median of 1e-5 and a 90th percentile of 1e-4 m/s² (a wrong frame, a missing
    # centripetal or tangential term would leave errors of m/s² there).
    for u, r in vicon_vs_imu.items():
        assert _rms(r["acc"]) < 0.1, (u, _rms(r["acc"]))
        assert r["acc"].max() < 0.04 * r["acc_max"], (u, r["acc"].max(), r["acc_max"])
        assert len(r["acc5_moving"]) > 1000, u
        assert np.percentile(r["acc5_moving"], 50) < 1e-4, u
        assert np.percentile(r["acc5_moving"], 90) < 1e-3, u


def test_gyroscope_matches_difference_of_vicon_orientation(vicon_vs_imu):
    # ω(t_k) ≈ log(R_{k−1}ᵀ R_{k+1}) / 2h: error ≈ h²/6·|ω''| (≈ 0.03 rad/s at the jerk of the
    # fast repetitions). Measured: arms RMS 0.0025, max 0.032 rad/s (max |ω| 11.3 rad/s).
    for u, r in vicon_vs_imu.items():
        assert _rms(r["gyro"]) < 0.005, (u, _rms(r["gyro"]))
        assert r["gyro"].max() < 0.05, (u, r["gyro"].max())


# --------------------------------------------------------------------------- 4 magnetometer
def _earth_field(cfg: TwinConfig) -> np.ndarray:
    """The documented field: magnetic north at ``north_heading`` from +x, dipping down."""
    horizontal = Rotation.from_euler("z", cfg.north_heading).apply([1.0, 0.0, 0.0])
    down = np.array([0.0, 0.0, -1.0])
    d = np.cos(cfg.inclination) * horizontal + np.sin(cfg.inclination) * down
    return cfg.field_norm * d


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    c = np.sum(a * b, -1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.rad2deg(np.arccos(np.clip(c, -1, 1)))


def test_magnetometer_norm_and_dip_without_disturbance(nf):
    cfg = _config(ALL_RUNS)
    for kind, s in nf.items():
        for u in ALL_UNITS:
            mag = s.imu[u][:, MAG]
            np.testing.assert_allclose(
                np.linalg.norm(mag, axis=1), cfg.field_norm, atol=1e-9, err_msg=(kind, u)
            )
            # the field seen by the unit is the documented earth field rotated into the sensor
            expected = _rot(s.truth[f"units/{u}/q_ws"]).inv().apply(_earth_field(cfg))
            np.testing.assert_allclose(mag, expected, atol=1e-9, err_msg=(kind, u))
    dip = 90.0 - np.rad2deg(cfg.inclination)  # 32.0°
    rest = [(nf["static"], np.arange(100)), (nf["calibration"], _rows(nf["calibration"], "N"))]
    for s, rows in rest:
        for u in ALL_UNITS:
            m = s.imu[u][rows]
            np.testing.assert_allclose(_angle_deg(-m[:, ACC], m[:, MAG]), dip, atol=1e-6)


@pytest.fixture(scope="session")
def disturbed_sessions():
    cfg = _with_imu(disturbance=MagneticDisturbance())
    return cfg, simulate_all(cfg)


def test_magnetic_disturbance_changes_the_field_near_the_region(disturbed_sessions):
    cfg, sessions = disturbed_sessions
    d = cfg.imu.disturbance
    earth = _earth_field(cfg)
    changed = set()
    for kind, s in sessions.items():
        for u in ALL_UNITS:
            fld = s.truth[f"units/{u}/field"]
            mag = s.imu[u][:, MAG]
            R_ws = _rot(s.truth[f"units/{u}/q_ws"])
            np.testing.assert_allclose(mag, R_ws.inv().apply(fld), atol=1e-9, err_msg=(kind, u))
            np.testing.assert_allclose(
                np.linalg.norm(mag, axis=1), np.linalg.norm(fld, axis=1), atol=1e-9
            )
            # the documented disturbance: vector · (1 − (r/radius)²)² inside the sphere
            pos = s.truth[f"units/{u}/position_m"]
            r = np.linalg.norm(pos - np.asarray(d.center), axis=1) / d.radius
            weight = np.where(r < 1, (1 - r**2) ** 2, 0.0)
            expected = earth + weight[:, None] * np.asarray(d.vector)
            np.testing.assert_allclose(fld, expected, atol=1e-9, err_msg=(kind, u))
            outside = r >= 1
            np.testing.assert_allclose(fld[outside], np.broadcast_to(earth, fld[outside].shape))
            if np.ptp(np.linalg.norm(mag, axis=1)) > 0.01 or (~outside).all():
                changed.add((kind, u))
    # the default region (a desk beside the subject) is passed by the left forearm while the
    # arm is abducted, and holds the pelvis unit
    assert ("analysis", "L_lower_arm") in changed, changed
    assert ("analysis", "Pelvis") in changed, changed
    pelvis = np.linalg.norm(sessions["analysis"].imu["Pelvis"][:, MAG], axis=1)
    assert abs(pelvis[0] - cfg.field_norm) > 0.5


# ---------------------------------------------------------------------- 5 forward kinematics
def _my_forward(body: Body, joints: dict[str, np.ndarray]) -> dict[str, tuple]:
    """World orientation (Rotation) and origin (n, 3) of every segment from joint angles.

    Our own chain: R_w,child = R_w,parent · Π_i Rot(axis_i, θ_i) (intrinsic rotations about
    the segment's listed axes, in order), joint centre = p_parent + R_w,parent · offset.
    """
    n = len(next(iter(joints.values())))
    out: dict[str, tuple] = {}
    for seg in body.segments:
        if seg.parent is None:
            R = Rotation.from_rotvec(np.tile([0.0, 0.0, body.root_heading], (n, 1)))
            p = np.tile(np.asarray(body.root_position, float), (n, 1))
        else:
            R_parent, p_parent = out[seg.parent]
            p = p_parent + R_parent.apply(seg.offset)
            R = R_parent
        for dof, axis in zip(seg.dofs, seg.axes, strict=True):
            R = R * Rotation.from_rotvec(np.outer(joints[dof], axis))
        out[seg.name] = (R, p)
    return out


@pytest.fixture(scope="session")
def my_fk(nf_analysis):
    s = nf_analysis
    body = Body.standard()
    joints = {d: s.truth[f"joints/{d}"] for d in body.dofs}
    return body, _my_forward(body, joints)


def test_vicon_wrist_equals_own_forward_kinematics(nf_analysis, my_fk):
    s = nf_analysis
    body, fk = my_fk
    mts = mounts(body.anthropometry)
    for u in ALL_UNITS:
        mt = mts[u]
        R, p = fk[mt.segment]
        expected_mm = (p + R.apply(mt.position)) * 1000.0
        np.testing.assert_allclose(s.vicon[u][:, 1:4], expected_mm, atol=1e-6, err_msg=u)
        np.testing.assert_allclose(s.truth[f"units/{u}/position_m"], expected_mm / 1000, atol=1e-9)
        # and the orientation: segment frame times the nominal mounting (no jitter here)
        R_ws = R * Rotation.from_matrix(mt.R_segment_sensor)
        err = (R_ws.inv() * _rot(s.truth[f"units/{u}/q_ws"])).magnitude()
        assert err.max() < 1e-9, u


def test_truth_points_and_segment_lengths(nf_analysis, my_fk):
    s = nf_analysis
    body, fk = my_fk
    la, lf = body.anthropometry.upper_arm, body.anthropometry.forearm
    assert (la, lf) == (0.280, 0.265)
    for side in ("L", "R"):
        R_fa, elbow = fk[f"{side}_forearm"]
        _, shoulder = fk[f"{side}_upper_arm"]
        wrist = elbow + R_fa.apply([0.0, 0.0, -lf])
        np.testing.assert_allclose(s.truth[f"points/{side}_shoulder_m"], shoulder, atol=1e-12)
        np.testing.assert_allclose(s.truth[f"points/{side}_elbow_m"], elbow, atol=1e-12)
        np.testing.assert_allclose(s.truth[f"points/{side}_wrist_m"], wrist, atol=1e-12)
        el, wr, sh = (s.truth[f"points/{side}_{p}_m"] for p in ("elbow", "wrist", "shoulder"))
        np.testing.assert_allclose(np.linalg.norm(el - sh, axis=1), la, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(wr - el, axis=1), lf, atol=1e-12)


def test_joint_angle_signs_are_anatomical(nf_analysis):
    """At the peak of each movement the limb points where anatomy says it should."""
    s = nf_analysis
    heading = Body.standard().root_heading
    to_body = Rotation.from_euler("z", heading).inv()  # world → pelvis axes (x fwd, y left, z up)
    for run in ALL_RUNS:
        side, mv = run.split("_")
        lateral = 1.0 if side == "L" else -1.0
        rows = _rows(s, run)
        k = rows[np.argmax(s.truth[f"joints/{side}_{MOVING_DOF[mv]}"][rows])]
        sh, el, wr = (
            to_body.apply(s.truth[f"points/{side}_{p}_m"][k])
            for p in ("shoulder", "elbow", "wrist")
        )
        upper, fore = el - sh, wr - el
        if mv == "EF":  # elbow flexion: forearm forward and up
            assert fore[0] > 0.1 and fore[2] > 0.05, (run, fore)
        elif mv == "SF":  # shoulder flexion 120°: elbow in front and above the shoulder
            assert upper[0] > 0.1 and upper[2] > 0.05, (run, upper)
        elif mv == "SA":  # abduction 110°: elbow out to the side and above the shoulder
            assert lateral * upper[1] > 0.15 and upper[2] > 0.15, (run, upper)
        elif mv == "SR":  # internal rotation, elbow at 90°: the hand swings to the midline
            assert -lateral * fore[1] > 0.15, (run, fore)
        elif mv == "EP":  # pronation, elbow at 90°: forearm still forward and horizontal
            assert fore[0] > 0.25 and abs(fore[2]) < 0.01, (run, fore)


# ------------------------------------------------------------------------ 6 reader round trip
@pytest.fixture(scope="session")
def written(tmp_path_factory, small):
    out = tmp_path_factory.mktemp("twin")
    paths = write_sessions(small, out)
    return out, paths


def test_written_files_get_the_users_umask(small, tmp_path):
    old = os.umask(0o027)
    try:
        paths = write_sessions({"static": small["static"]}, tmp_path / "new" / "folder")
    finally:
        os.umask(old)
    assert [p.suffix for p in paths] == [".mat", ".h5"]
    assert {stat.S_IMODE(p.stat().st_mode) for p in paths} == {0o640}  # not mkstemp's 0600
    assert sorted(p.name for p in (tmp_path / "new" / "folder").iterdir()) == sorted(
        [*(p.name for p in paths), "imututorial-manifest.json"]
    )  # no temporary file left; the manifest lists what was written


def test_writing_into_a_file_is_a_clear_error(small, tmp_path):
    existing = tmp_path / "twin.mat"
    existing.write_bytes(b"mine")
    with pytest.raises(ConfigurationError, match="is a file"):
        write_sessions(small, existing)
    assert existing.read_bytes() == b"mine"


def test_write_then_read_gives_the_same_arrays(small, written):
    out, paths = written
    assert sorted(p.name for p in paths) == sorted(
        [f"{s.name}{ext}" for s in small.values() for ext in (".mat", "_truth.h5")]
        + ["lengths.csv"]  # the subject's tape-measured lengths (test_lengths.py)
    )
    for s in small.values():
        rs = read_session(out / f"{s.name}.mat")
        assert rs.labels == UPS_LABELS
        assert list(rs.imu) == list(ALL_UNITS)
        assert rs.n_samples == s.n_samples
        for limb, m in s.imu.items():
            st = rs.imu[limb]
            np.testing.assert_array_equal(st.time, m[:, TIME])
            np.testing.assert_array_equal(st.acc, m[:, ACC])
            np.testing.assert_array_equal(st.gyro, m[:, GYRO])
            np.testing.assert_array_equal(st.mag, m[:, MAG])
        assert list(rs.vicon) == list(s.vicon)
        for name, mat in s.vicon.items():
            c = rs.vicon[name]
            np.testing.assert_array_equal(c.valid, mat[:, 0] == 1)
            np.testing.assert_array_equal(c.position_mm, mat[:, 1:4])
            np.testing.assert_allclose(c.q_wb, mat[:, 4:8], atol=1e-15)
        assert set(rs.segments) == set(s.segments)
        for name, idx in s.segments.items():
            np.testing.assert_array_equal(rs.segments[name], idx - 1)
        truth = read_truth(out / f"{s.name}_truth.h5")
        assert set(truth) - {"attrs"} == set(s.truth)
        for key, value in s.truth.items():
            if isinstance(value, bytes):
                assert truth[key] == value.decode(), key
            else:
                np.testing.assert_array_equal(truth[key], value, err_msg=key)
        assert truth["attrs"]["session"] == s.name


def test_onboard_quaternion_is_the_sensor_orientation_in_nwu(small, written):
    # the units' own filter works in x = magnetic north, y = west, z = up: in that frame the
    # ideal magnetometer reads (cos I, 0, −sin I)·|B| and the accelerometer at rest (0, 0, g)
    out, _ = written
    cfg = _config()
    s = small["analysis"]
    rs = read_session(out / f"{s.name}.mat")
    b_nwu = cfg.field_norm * np.array([np.cos(cfg.inclination), 0.0, -np.sin(cfg.inclination)])
    for u in ALL_UNITS:
        R_nwu_s = _rot(rs.imu[u].q_ws_onboard)
        mag_nwu = R_nwu_s.apply(s.imu[u][:, MAG])
        np.testing.assert_allclose(mag_nwu, np.broadcast_to(b_nwu, mag_nwu.shape), atol=1e-9)
        expected = Rotation.from_euler("z", -cfg.north_heading) * _rot(s.truth[f"units/{u}/q_ws"])
        assert (expected.inv() * R_nwu_s).magnitude().max() < 1e-9, u


def test_twin_file_has_the_layout_of_the_real_ups1(written):
    real_path = SHARED_DATA / "UpS1.mat"
    if not real_path.is_file():
        pytest.skip(f"{real_path} not available (the authors' files are not redistributed)")
    out, _ = written
    real, twin = read_session(real_path), read_session(out / "TwinS1.mat")
    assert list(twin.imu) == list(real.imu)
    assert [st.sensor_id for st in twin.imu.values()] == [st.sensor_id for st in real.imu.values()]
    assert list(twin.vicon) == list(real.vicon)
    assert twin.labels == real.labels
    import scipy.io

    q_real = scipy.io.loadmat(real_path, simplify_cells=True)["q"]["imu"]
    q_twin = scipy.io.loadmat(out / "TwinS1.mat", simplify_cells=True)["q"]["imu"]
    for limb in real.imu:
        assert q_twin[limb].shape[1] == q_real[limb].shape[1] == 63


# ------------------------------------------------------------- 7 determinism, error sources
def test_same_seed_same_data_different_seed_different_noise():
    cfg = TwinConfig(seed=3).replace(
        motion=dataclasses.replace(TwinConfig().motion, runs=("L_EF",))
    )
    a, b = simulate_all(cfg), simulate_all(cfg)
    c = simulate_all(cfg.replace(seed=4))
    for kind in a:
        for limb in ALL_UNITS:
            np.testing.assert_array_equal(a[kind].imu[limb], b[kind].imu[limb])
        for name in a[kind].vicon:
            np.testing.assert_array_equal(a[kind].vicon[name], b[kind].vicon[name])
        for key in a[kind].truth:
            np.testing.assert_array_equal(a[kind].truth[key], b[kind].truth[key], err_msg=key)
        for limb in ALL_UNITS:
            assert not np.array_equal(a[kind].imu[limb][:, GYRO], c[kind].imu[limb][:, GYRO])
            assert not np.array_equal(a[kind].imu[limb][:, ACC], c[kind].imu[limb][:, ACC])


def test_only_gyro_noise(small):
    sigma, sigma_noisy = 0.004, 0.02
    s = simulate_all(_with_imu(gyro_noise=sigma, gyro_noise_noisy=sigma_noisy))["analysis"]
    ref = small["analysis"]
    noisy_units = TwinConfig().imu.noisy_units
    for u in ALL_UNITS:
        seg = s.truth[f"units/{u}/segment"]
        seg = seg.decode() if isinstance(seg, bytes) else str(seg)
        omega_s = _rot(s.truth[f"units/{u}/q_ws"]).inv().apply(s.truth[f"segments/{seg}/omega_w"])
        e = s.imu[u][:, GYRO] - omega_s
        expected = sigma_noisy if u in noisy_units else sigma
        n = e.shape[0]
        # n ≈ 4550 per axis: the std of the sample std is σ/√(2n) ≈ 1 %; allow 5 %
        np.testing.assert_allclose(e.std(axis=0), expected, rtol=0.05, err_msg=u)
        assert np.all(np.abs(e.mean(axis=0)) < 5 * expected / np.sqrt(n)), u
        np.testing.assert_array_equal(s.imu[u][:, ACC], ref.imu[u][:, ACC])
        np.testing.assert_array_equal(s.imu[u][:, MAG], ref.imu[u][:, MAG])
    for name in s.vicon:
        np.testing.assert_array_equal(s.vicon[name], ref.vicon[name])


CHANNELS = {"acc": ACC, "gyro": GYRO, "mag": MAG}


@pytest.mark.parametrize(
    ("changes", "changed"),
    [
        ({"gyro_bias": 0.01}, "gyro"),
        ({"gyro_bias_drift": 1e-3}, "gyro"),
        ({"acc_noise": (0.05, 0.05, 0.09)}, "acc"),
        ({"acc_scale_mean": -0.01, "acc_scale_std": 0.007}, "acc"),
        ({"mag_noise": 0.2}, "mag"),
        ({"hard_iron": 3.0}, "mag"),
        ({"soft_iron": 0.03}, "mag"),
    ],
    ids=lambda v: "+".join(v) if isinstance(v, dict) else v,
)
def test_each_imu_error_source_alone(small, changes, changed):
    s = simulate_all(_with_imu(**changes))["analysis"]
    ref = small["analysis"]
    for u in ALL_UNITS:
        m, mref = s.imu[u], ref.imu[u]
        for ch, cols in CHANNELS.items():
            if ch == changed:
                assert not np.array_equal(m[:, cols], mref[:, cols]), (u, ch)
            else:
                np.testing.assert_array_equal(m[:, cols], mref[:, cols], err_msg=(u, ch))
        np.testing.assert_array_equal(m[:, TIME], mref[:, TIME])
        d = m[:, CHANNELS[changed]] - mref[:, CHANNELS[changed]]
        if "gyro_bias" in changes or "gyro_bias_drift" in changes:
            np.testing.assert_allclose(d, s.truth[f"units/{u}/gyro_bias"], atol=1e-12)
        elif "acc_scale_std" in changes:
            scale = s.truth[f"units/{u}/acc_scale"]
            np.testing.assert_allclose(m[:, ACC], mref[:, ACC] * scale, atol=1e-12)
            assert np.all(np.abs(scale - 0.99) < 0.05)
        elif "hard_iron" in changes:
            np.testing.assert_allclose(d, np.tile(s.truth[f"units/{u}/hard_iron"], (len(d), 1)))
        elif "soft_iron" in changes:
            soft = s.truth[f"units/{u}/soft_iron"]
            np.testing.assert_allclose(soft, soft.T)
            np.testing.assert_allclose(m[:, MAG], mref[:, MAG] @ soft.T, atol=1e-9)
        else:  # white noise: zero mean, the configured standard deviation
            sigma = np.broadcast_to(changes.get("acc_noise", changes.get("mag_noise")), 3)
            np.testing.assert_allclose(d.std(axis=0), sigma, rtol=0.05, err_msg=u)
            assert np.all(np.abs(d.mean(axis=0)) < 5 * sigma / np.sqrt(len(d)))


def test_vicon_noise_and_invalid_frames(small):
    v = ViconErrors(position_noise_mm=0.06, orientation_noise_rad=2e-4, invalid_probability=0.01)
    s = simulate_all(_config(vicon=v))["analysis"]
    ref = small["analysis"]
    for u in ALL_UNITS:
        mat, mref = s.vicon[u], ref.vicon[u]
        np.testing.assert_array_equal(s.imu[u], ref.imu[u])
        valid = mat[:, 0] == 1
        assert 0.003 < 1 - valid.mean() < 0.02, u
        # an invalid frame repeats the last valid one, as the real recorder does
        bad = np.flatnonzero(~valid)
        bad = bad[bad > 0]
        np.testing.assert_array_equal(mat[bad, 1:], mat[bad - 1, 1:])
        d_mm = (mat[valid, 1:4] - mref[valid, 1:4]).ravel()
        np.testing.assert_allclose(d_mm.std(), v.position_noise_mm, rtol=0.05)
        ang = (_rot(mref[valid, 4:8]).inv() * _rot(mat[valid, 4:8])).magnitude()
        # the angle of a 3-D Gaussian rotation vector: RMS = √3 σ
        np.testing.assert_allclose(np.sqrt(np.mean(ang**2)), np.sqrt(3) * 2e-4, rtol=0.05)


def test_vicon_lag(small):
    s = simulate_all(_config(vicon=dataclasses.replace(ViconErrors.none(), lag_samples=3)))
    for kind, sess in s.items():
        ref = small[kind]
        for u in ALL_UNITS:
            pos_true_mm = sess.truth[f"units/{u}/position_m"] * 1000
            vic = sess.vicon[u]
            np.testing.assert_allclose(vic[3:, 1:4], pos_true_mm[:-3], atol=1e-9)
            np.testing.assert_allclose(vic[:3, 1:4], np.tile(pos_true_mm[0], (3, 1)), atol=1e-9)
            np.testing.assert_array_equal(vic[3:], ref.vicon[u][:-3])
            np.testing.assert_array_equal(sess.imu[u], ref.imu[u])
        for name in sess.vicon:  # the truth is the clusters' actual pose, without the lag
            pos_truth = sess.truth[f"clusters/{name}/position_mm"]
            np.testing.assert_array_equal(pos_truth, ref.vicon[name][:, 1:4])
            np.testing.assert_array_equal(sess.vicon[name][3:, 1:4], pos_truth[:-3])
        if kind == "analysis":  # the lag is visible: the arm moves
            moved = np.abs(sess.vicon["L_lower_arm"][:, 1:4] - ref.vicon["L_lower_arm"][:, 1:4])
            assert moved.max() > 10.0  # mm


def test_drops_are_zero_rows_and_are_repaired(small, tmp_path):
    p = 0.01
    sessions = simulate_all(_with_imu(drop_probability=p))
    s, ref = sessions["analysis"], small["analysis"]
    write_sessions({"analysis": s}, tmp_path)
    rs = read_session(tmp_path / f"{s.name}.mat")
    total = 0
    for u in ALL_UNITS:
        m, mref = s.imu[u], ref.imu[u]
        dropped = s.truth[f"units/{u}/dropped"].astype(bool)
        total += dropped.sum()
        assert not dropped[0]
        np.testing.assert_array_equal(m[:, TIME] == 0, dropped)
        np.testing.assert_array_equal(m[dropped, :62], 0.0)
        hw = _col("hw_dropcount")
        keep = np.ones(m.shape[1], bool)
        keep[hw] = False
        np.testing.assert_array_equal(m[~dropped][:, keep], mref[~dropped][:, keep])
        # the driver's drop counter counts the lost rows so far
        np.testing.assert_array_equal(m[~dropped, hw], np.cumsum(dropped)[~dropped])
        stream = rs.imu[u]
        np.testing.assert_array_equal(stream.dropped, dropped)
        filled = stream.with_drops_filled()
        assert not filled.dropped.any()
        np.testing.assert_allclose(filled.time, mref[:, TIME], atol=1e-9)
        last_good = np.maximum.accumulate(np.where(dropped, 0, np.arange(len(m))))
        np.testing.assert_array_equal(filled.acc, mref[last_good, ACC])
        np.testing.assert_array_equal(filled.gyro, mref[last_good, GYRO])
    n = s.n_samples * len(ALL_UNITS)
    assert abs(total - p * n) < 5 * np.sqrt(p * n), (total, p * n)


def test_without_linear_acceleration_the_accelerometer_reads_gravity_only(small):
    s = simulate_all(_with_imu(linear_acceleration=False))["analysis"]
    ref = small["analysis"]
    for u in ALL_UNITS:
        acc = s.imu[u][:, ACC]
        np.testing.assert_allclose(np.linalg.norm(acc, axis=1), G, atol=1e-9, err_msg=u)
        up_s = _rot(s.truth[f"units/{u}/q_ws"]).inv().apply([0.0, 0.0, G])
        np.testing.assert_allclose(acc, up_s, atol=1e-9, err_msg=u)
        np.testing.assert_array_equal(s.imu[u][:, GYRO], ref.imu[u][:, GYRO])
    # with it (the reference), the forearm reads much more than g during the moves
    assert np.linalg.norm(ref.imu["L_lower_arm"][:, ACC], axis=1).max() > 2 * G


# ------------------------------------------------------------------------------ 8 protocol
def test_runs_have_nine_repetitions_seven_slow_two_fast(nf_analysis):
    s = nf_analysis
    assert list(s.segments) == list(ALL_RUNS)
    for run in ALL_RUNS:
        side, mv = run.split("_")
        rows = _rows(s, run)
        assert np.all(np.diff(rows) == 1)
        assert len(rows) * H >= 10.0, run
        theta = s.truth[f"joints/{side}_{MOVING_DOF[mv]}"][rows]
        assert theta.max() > 45 * DEG, run
        peaks, props = find_peaks(theta, prominence=0.5 * theta.max(), width=0)
        assert len(peaks) == 9, (run, peaks)
        widths = props["widths"] * H  # s, at half prominence
        assert widths[:7].min() > 1.5 * widths[7:].max(), (run, widths)
        np.testing.assert_allclose(widths[:7], widths[0], rtol=1e-3)
        # the authors' npidxs analogue: one repetition between consecutive rest moments
        rests = s.truth[f"rest_moments/{run}"] - 1
        assert rests[0] == 0 and rests[-1] == len(rows) - 1
        assert np.all(np.histogram(peaks, bins=rests)[0] <= 1)


def test_runs_start_and_end_in_n_pose(nf_analysis):
    s = nf_analysis
    dofs = Body.standard().dofs
    half = round(0.5 / H)
    for run in ALL_RUNS:
        rows = _rows(s, run)
        for d in dofs:
            th = s.truth[f"joints/{d}"][rows]
            np.testing.assert_allclose(th[:half], 0.0, atol=1e-9, err_msg=(run, d))
            np.testing.assert_allclose(th[-half:], 0.0, atol=1e-9, err_msg=(run, d))
    # and the N-pose between runs: the arm units read exactly g
    for u in ARM_UNITS:
        acc = s.imu[u][_rows(s, ALL_RUNS[0])[:half], ACC]
        np.testing.assert_allclose(np.linalg.norm(acc, axis=1), G, atol=1e-9)


def _max_third_difference(theta: np.ndarray, step: int) -> float:
    """max |Δ³θ| / (step·h)² over the series subsampled every ``step`` (every phase)."""
    return max(np.abs(np.diff(theta[i::step], 3)).max() / (step * H) ** 2 for i in range(step))


def test_joint_profiles_are_twice_differentiable(nf_analysis):
    # For a C² profile with bounded (possibly jumping) third derivative, the increments of the
    # second difference, |Δ(Δ²θ)|/h², scale like h·max|θ'''|: they double when the step
    # doubles (a little less: the window averages the jerk over 3 vs 6 steps). A jump of the
    # acceleration ΔA would make them ≈ ΔA, independent of the step (ratio 0.92 for a
    # synthetic 10 rad/s² jump). Measured ratios (2h vs h): 1.78 for every moving DoF;
    # max |Δ³θ|/h² 2.3-15.4 rad/s² per step (≤ h·1540 rad/s³).
    s = nf_analysis
    for d in Body.standard().dofs:
        th = s.truth[f"joints/{d}"]
        if np.abs(th).max() == 0:
            continue
        m1, m2 = _max_third_difference(th, 1), _max_third_difference(th, 2)
        assert m2 > 1.5 * m1, (d, m1, m2)
        # and the rates in the truth file are the derivative of the angles (error h²/6·θ''',
        # measured max 0.028 rad/s)
        rate = s.truth[f"joint_rates/{d}"]
        fd = (th[2:] - th[:-2]) / (2 * H)
        assert np.abs(fd - rate[1:-1]).max() < 0.05, d


def test_scapulohumeral_rhythm(nf_analysis):
    s = nf_analysis
    k = TwinConfig().motion.scapulohumeral_rhythm
    rows = _rows(s, "L_SA")
    abd = s.truth["joints/L_shoulder_abduction"][rows]
    elev = s.truth["joints/L_sc_elevation"][rows]
    assert np.corrcoef(abd, elev)[0, 1] > 0.999
    d_abd, d_elev = np.diff(abd), np.diff(elev)
    moving = np.abs(d_abd) > 1e-6
    assert np.all(np.sign(d_elev[moving]) == np.sign(d_abd[moving]))  # rises with abduction
    slope = np.polyfit(abd, elev, 1)[0]
    np.testing.assert_allclose(slope, k, rtol=1e-6)
    assert elev.max() > 20 * DEG
    # the clavicle unit (L_Shoulder) rises with the arm
    z = s.truth["units/L_Shoulder/position_m"][rows, 2]
    assert z[np.argmax(abd)] - z[0] > 0.02


# ------------------------------------------------------------------ 9 real-driven left elbow
def test_real_driven_left_elbow():
    results = SHARED_DATA / "model_res_290715_1314.mat"
    if not results.is_file():
        pytest.skip(f"{results} not available (the authors' files are not redistributed)")
    s = simulate_all(_config(("L_EF",), real_left_elbow=results))["analysis"]
    rows = _rows(s, "L_EF")
    assert len(rows) == 1601
    rests = s.truth["rest_moments/L_EF"]
    np.testing.assert_array_equal(rests, [1, 272, 394, 529, 661, 779, 906, 1034, 1147, 1271, 1601])
    theta = s.truth["joints/L_elbow_flexion"][rows]
    assert theta[0] == 0.0 and abs(theta[-1]) < 1e-12  # faded in and out: starts at rest
    peaks, _ = find_peaks(theta, prominence=0.3)
    assert len(peaks) == 10, peaks
    assert np.rad2deg(theta[peaks]).min() > 80
    # exactly one repetition between consecutive rest moments of the authors' segmentation
    np.testing.assert_array_equal(np.histogram(peaks, bins=rests - 1)[0], 1)
    # the physics of the real-driven run are as consistent as the synthetic ones
    u = "L_lower_arm"
    p = s.vicon[u][rows, 1:4] / 1000
    R_ws = _rot(s.truth[f"units/{u}/q_ws"][rows])
    a_fd = (p[2:] - 2 * p[1:-1] + p[:-2]) / H**2
    f_s = R_ws[1:-1].inv().apply(a_fd - [0.0, 0.0, -G])
    err = np.linalg.norm(f_s - s.imu[u][rows[1:-1], ACC], axis=1)
    assert _rms(err) < 0.05 and err.max() < 0.3, (_rms(err), err.max())


# ----------------------------------------------------------------------------- 10 bad input
def test_write_sessions_refuses_to_overwrite(small, written):
    out, paths = written
    before = {p: (p.read_bytes(), os.stat(p).st_mtime_ns) for p in paths}
    with pytest.raises(ConfigurationError, match=r"earlier run.*overwrite=True"):
        write_sessions(small, out)
    for p, (content, mtime) in before.items():
        assert p.read_bytes() == content and os.stat(p).st_mtime_ns == mtime
    # no temporary file left behind; the manifest lists what was written
    assert sorted(out.iterdir()) == sorted([*paths, out / "imututorial-manifest.json"])


def test_write_sessions_checks_every_target_before_writing(small, tmp_path):
    last = list(small.values())[-1]
    blocker = tmp_path / f"{last.name}_truth.h5"
    blocker.write_bytes(b"keep me")
    with pytest.raises(ConfigurationError):
        write_sessions(small, tmp_path)
    assert list(tmp_path.iterdir()) == [blocker]
    assert blocker.read_bytes() == b"keep me"


def test_read_truth_bad_input(tmp_path):
    with pytest.raises(DataNotFoundError):
        read_truth(tmp_path / "missing_truth.h5")
    junk = tmp_path / "junk_truth.h5"
    junk.write_text("this is not HDF5\n")
    with pytest.raises(DataFormatError):
        read_truth(junk)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = np.arange(3)
    with pytest.raises(DataFormatError, match="time"):
        read_truth(other)


def test_unit_errors_are_the_same_in_every_session() -> None:
    """A unit keeps its constant errors (bias, scale, hard and soft iron) across sessions."""
    from imututorial.twin import TwinConfig, simulate_all

    cfg = TwinConfig(seed=3)
    sessions = simulate_all(
        dataclasses.replace(cfg, motion=dataclasses.replace(cfg.motion, runs=("L_EF",)))
    )
    for limb in ("L_upper_arm", "L_lower_arm", "cam_imu"):
        ref = sessions["static"].truth
        for kind in ("calibration", "analysis"):
            tr = sessions[kind].truth
            for key in ("hard_iron", "soft_iron", "acc_scale"):
                np.testing.assert_array_equal(tr[f"units/{limb}/{key}"], ref[f"units/{limb}/{key}"])
