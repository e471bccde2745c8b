"""Calibration step and arm kinematics, checked against the digital twin's ground truth.

Three small twins (runs L_EF, L_SA, L_SF), written to .mat files and read back through
:func:`imututorial.io.recording.read_session` so the real reader path is exercised:

* ``ideal``: every error source off (``TwinConfig.noise_free()``);
* ``jitter``: ideal, but the units are mounted with 4° random jitter and carry hard and soft
  iron (noise-free magnetometers, so the ellipsoid must be recovered exactly);
* ``real``: the default error levels (seed 3): noise, biases, scale errors, iron, drops, sway.

L_SF is included because the upper-arm unit rotates about a single axis in L_EF + L_SA
(abduction), which traces a circle of magnetometer readings and does not determine an ellipsoid.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from types import MappingProxyType

import numpy as np
import pytest

from imututorial import calibration as C
from imututorial.conventions import GRAVITY
from imututorial.errors import ConfigurationError, DataFormatError, FallbackWarning
from imututorial.io.recording import Session, read_session
from imututorial.methods import kinematics as K
from imututorial.rotations.quaternion import matrix_from_quat
from imututorial.twin import ImuErrors, TwinConfig, read_truth, simulate_all, write_sessions
from imututorial.twin.body import rotation_about
from imututorial.twin.sensors import earth_field, mounts

RUNS = ("L_EF", "L_SA", "L_SF")
KINDS = ("static", "calibration", "analysis")
UNITS_L = {"upper_arm": "L_upper_arm", "forearm": "L_lower_arm"}


@dataclasses.dataclass
class Twin:
    config: TwinConfig
    sessions: dict[str, Session]
    truth: dict[str, dict]


def _build(tmp_path_factory, name: str, config: TwinConfig) -> Twin:
    config = config.replace(motion=dataclasses.replace(config.motion, runs=RUNS))
    directory = tmp_path_factory.mktemp(name)
    write_sessions(simulate_all(config), directory)
    names = {"static": "TwinS1", "calibration": "TwinS4", "analysis": "TwinS10"}
    return Twin(
        config,
        {k: read_session(directory / f"{v}.mat") for k, v in names.items()},
        {k: read_truth(directory / f"{v}_truth.h5") for k, v in names.items()},
    )


@pytest.fixture(scope="module")
def ideal(tmp_path_factory) -> Twin:
    return _build(tmp_path_factory, "ideal", TwinConfig.noise_free())


@pytest.fixture(scope="module")
def jitter(tmp_path_factory) -> Twin:
    base = TwinConfig.noise_free()
    return _build(
        tmp_path_factory,
        "jitter",
        base.replace(
            motion=dataclasses.replace(base.motion, mount_jitter_deg=4.0),
            imu=dataclasses.replace(ImuErrors.none(), hard_iron=3.0, soft_iron=0.03),
        ),
    )


@pytest.fixture(scope="module")
def real(tmp_path_factory) -> Twin:
    return _build(tmp_path_factory, "real", TwinConfig(seed=3))


@pytest.fixture(scope="module")
def twins(ideal, jitter, real) -> dict[str, Twin]:
    return {"ideal": ideal, "jitter": jitter, "real": real}


def _calibrate(t: Twin, side="L", **kw):
    s = t.sessions
    return C.calibrate_arm(s["static"], s["calibration"], s["analysis"], side, **kw)


def _angle_deg(R1: np.ndarray, R2: np.ndarray) -> float:
    """Rotation angle between two rotation matrices (‖R1 − R2‖_F = 2√2 sin(θ/2), exact near 0)."""
    d = np.linalg.norm(np.asarray(R1) - np.asarray(R2)) / (2.0 * np.sqrt(2.0))
    return float(np.degrees(2.0 * np.arcsin(min(d, 1.0))))


def _det1(S: np.ndarray) -> np.ndarray:
    return S / np.linalg.det(S) ** (1.0 / 3.0)


def _up_in_sensor(q_ws: np.ndarray) -> np.ndarray:
    """Gravity as the accelerometer reads it (+g up), in the sensor frame, per row."""
    return np.einsum("nji,j->ni", matrix_from_quat(q_ws), [0.0, 0.0, GRAVITY])


# ----------------------------------------------------------------------------- ellipsoid
@pytest.mark.parametrize("limb", ["L_upper_arm", "L_lower_arm"])
def test_ellipsoid_recovers_hard_and_soft_iron_exactly(jitter, limb):
    """Noise-free readings on an ellipsoid: centre and shape come back to rounding error."""
    s = jitter.sessions["analysis"].imu[limb]
    tr = jitter.truth["analysis"]
    cal = C.fit_ellipsoid(s.mag)
    assert np.linalg.norm(tr[f"units/{limb}/hard_iron"]) > 0.5  # there is something to find
    np.testing.assert_allclose(cal.offset, tr[f"units/{limb}/hard_iron"], atol=1e-6)
    np.testing.assert_allclose(cal.distortion, _det1(tr[f"units/{limb}/soft_iron"]), atol=1e-6)
    assert np.linalg.det(cal.soft_iron) == pytest.approx(1.0)
    np.testing.assert_allclose(cal.soft_iron, cal.soft_iron.T, atol=1e-12)
    norms = np.linalg.norm(cal.apply(s.mag), axis=1)
    np.testing.assert_allclose(norms, cal.radius, rtol=1e-8)
    assert cal.residual < 1e-8 and cal.determined
    np.testing.assert_allclose(cal.apply(s.mag, soft=False), s.mag - cal.offset)


@pytest.mark.parametrize(
    ("limb", "max_offset_err", "max_soft_err"),
    [("L_upper_arm", 4.0, 0.05), ("L_lower_arm", 1.5, 0.02)],
)
def test_ellipsoid_on_realistic_twin(real, limb, max_offset_err, max_soft_err):
    """With 0.23-unit noise and partial coverage of the sphere the general (9-parameter)
    algebraic fit is only approximately right: seed 3 gives offset errors of 2.4 (upper arm,
    readings span ratios 0.17 : 0.43 : 1) and 0.63 units (forearm, 0.21 : 0.54 : 1) on a field
    of 81 units, soft-iron errors 0.032 and 0.004. (Noise-free: 1e-13; noise 0.05: 0.19.)"""
    s = real.sessions["analysis"].imu[limb]
    tr = real.truth["analysis"]
    cal = C.fit_ellipsoid(s.mag[~s.dropped])  # drops are zero rows, ignored anyway
    offset_err = np.linalg.norm(cal.offset - tr[f"units/{limb}/hard_iron"])
    soft_err = np.abs(cal.distortion - _det1(tr[f"units/{limb}/soft_iron"])).max()
    print(f"{limb}: offset error {offset_err:.3f}, soft-iron error {soft_err:.4f}")
    assert offset_err < max_offset_err
    assert soft_err < max_soft_err
    assert cal.residual < 0.005  # 0.23 / 81 noise
    assert cal.radius == pytest.approx(real.config.field_norm, rel=0.06)


def test_ellipsoid_rejects_data_that_do_not_determine_it(ideal, real):
    rng = np.random.default_rng(0)
    with pytest.raises(ConfigurationError, match="need at least"):
        C.fit_ellipsoid(rng.normal(size=(8, 3)) * 80)
    with pytest.raises(ConfigurationError, match=r"expected \(n, 3\)"):
        C.fit_ellipsoid(np.zeros((100, 2)))
    with pytest.raises(ConfigurationError, match="NaN"):
        C.fit_ellipsoid(np.full((100, 3), np.nan))
    # a unit that never moved (noise-free): one reading repeated
    with pytest.raises(ConfigurationError, match="identical"):
        C.fit_ellipsoid(ideal.sessions["analysis"].imu["cam_imu"].mag)
    # rotation about one axis: a circle of readings (the upper arm in L_EF + L_SA only)
    th = np.linspace(0, 2.5, 500)
    circle = np.column_stack([50 * np.cos(th), 50 * np.sin(th), np.full_like(th, -60.0)])
    with pytest.raises(ConfigurationError, match=r"planar|linear"):
        C.fit_ellipsoid(circle + rng.normal(0, 0.2, circle.shape))
    # a unit at rest with noise: a ball of noise, "fitted" by a tiny ellipsoid
    s = real.sessions["analysis"].imu["Pelvis"]
    with pytest.raises(ConfigurationError, match=r"far from the fitted|implausible"):
        C.fit_ellipsoid(s.mag[~s.dropped])


# ----------------------------------------------------------------------------- references
def test_static_reference_equals_cam_imu_truth(jitter):
    tr = jitter.truth["static"]
    cfg = jitter.config
    q = tr["units/cam_imu/q_ws"]
    b, S = tr["units/cam_imu/hard_iron"], tr["units/cam_imu/soft_iron"]
    h = np.einsum(
        "nji,j->ni",
        matrix_from_quat(q),
        earth_field(cfg.north_heading, cfg.inclination, cfg.field_norm),
    )
    g_raw, m_raw = C.static_reference(jitter.sessions["static"])
    np.testing.assert_allclose(g_raw, _up_in_sensor(q).mean(0), atol=1e-9)
    np.testing.assert_allclose(m_raw, (h @ S.T + b).mean(0), atol=1e-9)
    exact = C.MagCalibration(b, np.linalg.inv(S), cfg.field_norm)
    g, m = C.static_reference(jitter.sessions["static"], mag_cal=exact)
    np.testing.assert_allclose(m, (h @ S.T).mean(0), atol=1e-9)  # offset only (authors)
    _, m_soft = C.static_reference(jitter.sessions["static"], mag_cal=exact, soft=True)
    np.testing.assert_allclose(m_soft, h.mean(0), atol=1e-9)
    assert np.linalg.norm(g) == pytest.approx(GRAVITY)


def test_static_reference_of_the_real_ups1(ups1):
    """The authors' statref on UpS1: the cam_imu accelerometer reads |g| ≈ 9.73 m/s² (scale
    error of the real unit), mostly along its z axis (lying on the table)."""
    g_ref, m_ref = C.static_reference(ups1, "cam_imu")
    assert np.linalg.norm(g_ref) == pytest.approx(9.73, abs=0.01)
    assert g_ref[2] > 9.5
    assert 70 < np.linalg.norm(m_ref) < 95
    bias = C.gyro_bias_at_rest(ups1.imu["cam_imu"].gyro)
    assert np.abs(bias).max() < 0.02


def test_npose_statistics(ideal, real):
    tr = ideal.truth["calibration"]
    cal_ses = ideal.sessions["calibration"]
    n_rows = cal_ses.segments["N"]
    for limb in UNITS_L.values():
        st = C.npose_statistics(cal_ses, limb)
        assert st.n_samples == n_rows.size
        np.testing.assert_allclose(
            st.acc_mean, _up_in_sensor(tr[f"units/{limb}/q_ws"][n_rows]).mean(0), atol=1e-9
        )
        np.testing.assert_allclose(st.cov_acc, 0, atol=1e-12)
        np.testing.assert_allclose(st.gyro_mean, 0, atol=1e-12)
        assert set(st.covariances) == {"acc", "mag", "gyro"}
    sub = C.npose_statistics(cal_ses, "L_upper_arm", C.AUTHORS_NPOSE_WINDOW)
    assert sub.n_samples == 151
    # realistic: the N-pose covariance is the white noise plus the postural sway (the arm
    # tilts with the trunk by ~1°: g·sin 1° ≈ 0.17 m/s², 81·sin 1° ≈ 1.4 units)
    st = C.npose_statistics(real.sessions["calibration"], "L_upper_arm")
    sd_acc, sd_mag = np.sqrt(np.diag(st.cov_acc)), np.sqrt(np.diag(st.cov_mag))
    print("N-pose sd: acc", sd_acc.round(3), "mag", sd_mag.round(3))
    assert np.all(sd_acc > 0.8 * np.asarray(real.config.imu.acc_noise))
    assert np.all(sd_acc < np.asarray(real.config.imu.acc_noise) + 0.2)
    assert np.all(sd_mag > 0.8 * real.config.imu.mag_noise)
    assert np.all(sd_mag < real.config.imu.mag_noise + 2.0)
    with pytest.raises(DataFormatError, match=r"q\.seg\.N"):
        C.npose_statistics(ideal.sessions["static"], "L_upper_arm")
    with pytest.raises(DataFormatError, match=r"q\.imu\.L_elbow"):
        C.npose_statistics(cal_ses, "L_elbow")
    with pytest.raises(ConfigurationError, match="selects no row"):
        C.npose_statistics(cal_ses, "L_upper_arm", slice(5000, 6000))


def test_gyro_bias_and_rest(real):
    static = real.sessions["static"]
    for limb in UNITS_L.values():
        s = static.imu[limb]
        est = C.gyro_bias_at_rest(s.gyro[~s.dropped])
        true = real.truth["static"][f"units/{limb}/gyro_bias"].mean(0)
        np.testing.assert_allclose(est, true, atol=2e-3)  # noise 0.0037/√100, drift
        assert C.detect_rest(s.gyro, s.acc).all()
    a = real.sessions["analysis"].imu["L_lower_arm"]
    rest = C.detect_rest(a.gyro, a.acc)
    assert 0.1 < rest.mean() < 0.9  # the runs alternate movement and rest
    with pytest.raises(ConfigurationError):
        C.gyro_bias_at_rest(np.zeros((10, 3)), window=slice(20, 30))


# ----------------------------------------------------------------------------- sensor to segment
@pytest.mark.parametrize("name", ["ideal", "jitter"])
@pytest.mark.parametrize("segment", ["upper_arm", "forearm", "shoulder"])
def test_sensor_to_segment_recovers_truth(twins, name, segment):
    """N- and T-pose gravity give R_segment_sensor exactly in the noise-free twin, including
    the random mounting jitter (which is several degrees away from the nominal mounting)."""
    t = twins[name]
    limb = C.segment_units("L")[segment]
    cal_ses = t.sessions["calibration"]
    gn = C.npose_statistics(cal_ses, limb).acc_mean
    gt = C.npose_statistics(cal_ses, limb, pose="T").acc_mean
    R = C.sensor_to_segment(gn, gt, "L", segment)
    truth = t.truth["calibration"][f"units/{limb}/R_segment_sensor"]
    assert _angle_deg(R, truth) < 1e-6
    nominal = mounts(t.config.anthropometry)[limb].R_segment_sensor
    jitter_deg = _angle_deg(truth, nominal)
    assert (jitter_deg > 0.3) if name == "jitter" else (jitter_deg < 1e-9)


def test_sensor_to_segment_realistic_and_right_arm(real, ideal):
    cal = _calibrate(real, segments=("upper_arm", "forearm", "shoulder"))
    tr = real.truth["calibration"]
    errors = {
        seg: _angle_deg(R, tr[f"units/{cal.units[seg]}/R_segment_sensor"])
        for seg, R in cal.R_segment_sensor.items()
    }
    print("sensor-to-segment errors (deg), realistic twin:", errors)
    assert errors["upper_arm"] < 1.0 and errors["forearm"] < 1.0  # 0.36°, 0.39° (seed 3)
    assert errors["shoulder"] < 3.0  # the clavicle only elevates 22.5° in the T-pose: 1.06°
    # the right arm (mirror axes)
    cs = ideal.sessions["calibration"]
    for seg in ("upper_arm", "forearm"):
        limb = C.segment_units("R")[seg]
        R = C.sensor_to_segment(
            C.npose_statistics(cs, limb).acc_mean,
            C.npose_statistics(cs, limb, pose="T").acc_mean,
            "R",
            seg,
        )
        assert _angle_deg(R, ideal.truth["calibration"][f"units/{limb}/R_segment_sensor"]) < 1e-6
    with pytest.raises(ConfigurationError, match="does not abduct"):
        C.sensor_to_segment([0, 0, 1], [0, 1, 0], "L", "trunk")
    with pytest.raises(ConfigurationError, match="apart"):
        C.sensor_to_segment([0, 0, 1], [0, 0.01, 1], "L", "upper_arm")
    with pytest.raises(ConfigurationError, match="side"):
        C.sensor_to_segment([0, 0, 1], [0, 1, 0], "X", "upper_arm")


# ----------------------------------------------------------------------------- calibrate_arm
def test_calibrate_arm_fills_every_field(jitter):
    cal = _calibrate(jitter, npose_window=C.AUTHORS_NPOSE_WINDOW)
    s = jitter.sessions
    assert cal.side == "L"
    assert (cal.upper_arm_length_mm, cal.forearm_length_mm) == (280.0, 265.0)
    assert dict(cal.units) == UNITS_L
    for field in ("g_npose", "m_npose", "cov_npose", "gyro_bias", "R_segment_sensor"):
        assert set(getattr(cal, field)) == {"upper_arm", "forearm"}, field
    for seg, limb in UNITS_L.items():
        mc = cal.mag_calibration[limb]
        assert mc.determined
        st = C.npose_statistics(s["calibration"], limb, C.AUTHORS_NPOSE_WINDOW, mc)
        np.testing.assert_allclose(cal.g_npose[seg], st.acc_mean)
        np.testing.assert_allclose(cal.m_npose[seg], st.mag_mean)
        for k in ("acc", "mag", "gyro"):
            assert cal.cov_npose[seg][k].shape == (3, 3)
        assert cal.gyro_bias[seg].shape == (3,)
        assert cal.R_segment_sensor[seg].shape == (3, 3)
        # hard iron fitted on the analysis session (the authors' choice)
        np.testing.assert_allclose(
            mc.offset, jitter.truth["analysis"][f"units/{limb}/hard_iron"], atol=1e-6
        )
    # the head barely moves: its ellipsoid is not determined, so no correction is applied
    ref = cal.mag_calibration["cam_imu"]
    assert not ref.determined and "not determined" in ref.note
    g_ref, m_ref = C.static_reference(s["static"], "cam_imu", ref)
    np.testing.assert_allclose(cal.g_ref, g_ref)
    np.testing.assert_allclose(cal.m_ref, m_ref)
    assert cal.reference_unit == "cam_imu" and not cal.mag_soft_iron
    # a precomputed calibration is used as given
    given = C.MagCalibration(np.array([1.0, 2.0, 3.0]), np.eye(3), 80.0)
    cal2 = _calibrate(jitter, mag_calibration={"cam_imu": given})
    np.testing.assert_allclose(cal2.m_ref, m_ref - [1, 2, 3])


def test_calibrate_arm_errors(ideal):
    s = ideal.sessions
    # without the analysis session only the calibration session is left: the arm just
    # abducts there (one axis), which does not determine the upper arm's ellipsoid: a
    # warning naming unit and file, and a calibration (offset-only, or no correction)
    with pytest.warns(FallbackWarning, match=r"L_upper_arm in TwinS4\.mat"):
        cal = C.calibrate_arm(s["static"], s["calibration"], None, "L")
    assert not np.any(cal.mag_calibration["L_upper_arm"].soft_iron - np.eye(3))
    # the right arm never moves in a left-arm analysis session
    with pytest.warns(FallbackWarning, match="R_upper_arm"):
        C.calibrate_arm(s["static"], s["calibration"], s["analysis"], "R")
    with pytest.raises(ConfigurationError, match="side"):
        C.calibrate_arm(s["static"], s["calibration"], s["analysis"], "left")
    with pytest.raises(ConfigurationError, match="unknown segment"):
        _calibrate(ideal, segments=("upper_arm", "forearm", "hand"))
    with pytest.raises(DataFormatError, match=r"q\.seg\.N"):
        C.calibrate_arm(s["static"], s["static"], s["analysis"], "L")


# ----------------------------------------------------------------------------- arm_input
def test_arm_input_shapes_mapping_and_corrections(real):
    cal = _calibrate(real, soft_iron=True)
    an = real.sessions["analysis"]
    rows = an.segments["L_SA"]
    segs = ("upper_arm", "forearm", "shoulder", "trunk", "head")
    arm = C.arm_input(an, "L_SA", cal, segments=segs)
    assert arm.side == "L" and arm.dt == 0.01 and arm.n_samples == rows.size
    assert set(arm.segments) == set(segs)
    mapping = C.segment_units("L")
    for seg in segs:
        stream = an.imu[mapping[seg]].with_drops_filled()
        sig = arm.segments[seg]
        assert sig.acc.shape == sig.gyro.shape == sig.mag.shape == (rows.size, 3)
        np.testing.assert_array_equal(sig.acc, stream.acc[rows])
        np.testing.assert_array_equal(sig.gyro, stream.gyro[rows])
        mc = cal.mag_calibration[mapping[seg]]
        np.testing.assert_allclose(sig.mag, mc.apply(stream.mag[rows], soft=True))
        assert np.all(np.linalg.norm(sig.acc, axis=1) > 1.0)  # no dropped (zero) rows left
    assert an.imu["L_upper_arm"].dropped[rows].any() or an.imu["L_lower_arm"].dropped.any()
    assert arm.calibration is cal
    default = C.arm_input(an, "L_EF", cal)
    assert set(default.segments) == {"upper_arm", "forearm"}


def test_arm_input_errors(ideal):
    cal = _calibrate(ideal)
    an = ideal.sessions["analysis"]
    with pytest.raises(DataFormatError, match=r"q\.seg\.L_EP") as e:
        C.arm_input(an, "L_EP", cal)
    assert e.value.path == an.path and e.value.field == "q.seg.L_EP"
    no_forearm = Session(
        an.path,
        MappingProxyType({k: v for k, v in an.imu.items() if k != "L_lower_arm"}),
        an.vicon,
        an.segments,
        an.labels,
    )
    with pytest.raises(DataFormatError, match=r"q\.imu\.L_lower_arm") as e:
        C.arm_input(no_forearm, "L_EF", cal)
    assert isinstance(e.value.path, Path) and e.value.path.name == "TwinS10.mat"
    with pytest.raises(ConfigurationError, match="unknown segment"):
        C.arm_input(an, "L_EF", cal, segments=("upper_arm", "hand"))
    bare = dataclasses.replace(cal, mag_calibration={})
    with pytest.raises(ConfigurationError, match="no magnetometer calibration"):
        C.arm_input(an, "L_EF", bare)


# ----------------------------------------------------------------------------- kinematics
@pytest.mark.parametrize("name", ["ideal", "jitter"])
def test_link_vectors_have_the_lengths_and_hang_down(twins, name):
    t = twins[name]
    cal = _calibrate(t)
    p_ua, p_fa = K.link_vectors(cal)
    assert np.linalg.norm(p_ua) == pytest.approx(280.0)
    assert np.linalg.norm(p_fa) == pytest.approx(265.0)
    n_rows = t.sessions["calibration"].segments["N"]
    tr = t.truth["calibration"]
    for limb, p, length in (("L_upper_arm", p_ua, 280.0), ("L_lower_arm", p_fa, 265.0)):
        world = matrix_from_quat(tr[f"units/{limb}/q_ws"][n_rows]) @ p
        np.testing.assert_allclose(world, np.broadcast_to([0, 0, -length], world.shape), atol=1e-6)
    a_ua, a_fa = K.link_vectors(cal, authors_sign=True)
    np.testing.assert_allclose(a_ua, -p_ua)
    np.testing.assert_allclose(a_fa, -p_fa)


@pytest.mark.parametrize(("name", "tol_mm"), [("ideal", 1e-6), ("jitter", 1e-6), ("real", 3.0)])
def test_forward_kinematics_with_true_orientations(twins, name, tol_mm):
    """Eq. 7 with the twin's true unit orientations and the link vectors from the N-pose gives
    the true elbow and wrist joint centres relative to the shoulder.

    The link vector is the N-pose accelerometer direction, which lies along the segment only
    if the segment hangs exactly vertically. In the twin the N-pose is the zero posture (arm
    vertical), so with ideal units (with or without mount jitter: the accelerometer sees the
    actual mounting) the positions agree to rounding. In the realistic twin the trunk sways by
    ~1° and the accelerometers are noisy with per-axis scale errors; averaged over the 5-s
    N-pose the direction is still within ~0.3°: 1.4 mm at the wrist (seed 3)."""
    t = twins[name]
    cal = _calibrate(t)
    tr = t.truth["analysis"]
    p_ua, p_fa = K.link_vectors(cal)
    elbow, wrist = K.forward_kinematics(
        tr["units/L_upper_arm/q_ws"], tr["units/L_lower_arm/q_ws"], p_ua, p_fa
    )
    shoulder = tr["points/L_shoulder_m"] * 1000.0
    e_elbow = np.linalg.norm(elbow - (tr["points/L_elbow_m"] * 1000.0 - shoulder), axis=1)
    e_wrist = np.linalg.norm(wrist - (tr["points/L_wrist_m"] * 1000.0 - shoulder), axis=1)
    print(f"{name}: max elbow error {e_elbow.max():.3g} mm, wrist {e_wrist.max():.3g} mm")
    assert e_elbow.max() < tol_mm and e_wrist.max() < tol_mm
    angle = K.joint_angles_from_orientations(
        tr["units/L_upper_arm/q_ws"], tr["units/L_lower_arm/q_ws"], p_ua, p_fa
    )
    np.testing.assert_allclose(angle, tr["joints/L_elbow_flexion"], atol=1e-6 + tol_mm / 265)
    # the authors' sign builds the point reflection of the arm
    a_elbow, a_wrist = K.forward_kinematics(
        tr["units/L_upper_arm/q_ws"],
        tr["units/L_lower_arm/q_ws"],
        *K.link_vectors(cal, authors_sign=True),
    )
    np.testing.assert_allclose(a_elbow, -elbow)
    np.testing.assert_allclose(a_wrist, -wrist)


def test_forward_kinematics_input_checks():
    q = np.tile([1.0, 0, 0, 0], (5, 1))
    with pytest.raises(ConfigurationError):
        K.forward_kinematics(q, q[:4], [0, 0, -1], [0, 0, -1])
    with pytest.raises(ConfigurationError):
        K.forward_kinematics(q[:, :3], q[:, :3], [0, 0, -1], [0, 0, -1])
    elbow, wrist = K.forward_kinematics(q, q, [0, 0, -280], [0, 0, -265])
    np.testing.assert_allclose(elbow[0], [0, 0, -280])
    np.testing.assert_allclose(wrist[0], [0, 0, -545])


def test_linear_acceleration_analytic():
    """A point on a body spinning about a fixed axis through the origin, θ(t) = A sin(ft), and
    a child frame rotated by a constant 90° (so the rotated and unrotated parent terms differ)."""
    t = np.linspace(0, 2, 201)
    A, f = 1.3, 2.0
    th, thd, thdd = A * np.sin(f * t), A * f * np.cos(f * t), -A * f * f * np.sin(f * t)
    axis = np.array([0.0, 0.0, 1.0])
    o = np.array([0.3, 0.1, -0.2])
    R = rotation_about(axis, th)  # body → world
    # world acceleration of the point, analytic
    r_w = R @ o
    w_w = thd[:, None] * axis
    al_w = thdd[:, None] * axis
    a_w = np.cross(al_w, r_w) + np.cross(w_w, np.cross(w_w, r_w))
    a_b = np.einsum("nji,nj->ni", R, a_w)
    omega_b = np.einsum("nji,nj->ni", R, w_w)
    omega_dot_b = np.einsum("nji,nj->ni", R, al_w)
    np.testing.assert_allclose(K.linear_acceleration(omega_b, omega_dot_b, o), a_b, atol=1e-12)
    # parent term: a constant parent acceleration, child frame rotated 90° about x
    a_par = np.tile([1.0, 2.0, 3.0], (t.size, 1))
    R_pc = rotation_about(np.array([1.0, 0, 0]), np.array(np.pi / 2))
    zero = np.zeros_like(a_par)
    rot = K.linear_acceleration(zero, zero, o, a_par, R_pc)
    np.testing.assert_allclose(rot, np.tile(R_pc.T @ [1.0, 2.0, 3.0], (t.size, 1)))
    authors = K.linear_acceleration(zero, zero, o, a_par, R_pc, rotate_parent=False)
    np.testing.assert_allclose(authors, a_par)
    with pytest.raises(ConfigurationError, match="R_parent_child"):
        K.linear_acceleration(zero, zero, o, a_par)
    np.testing.assert_allclose(K.skew([1.0, 2.0, 3.0]) @ o, np.cross([1.0, 2.0, 3.0], o))


def test_linear_acceleration_tree_matches_the_twin_accelerometer(ideal):
    """Noise-free twin: accelerometer − gravity (rotated into the sensor frame) = the tree's
    linear acceleration at the unit, with ω = gyro, ω̇ = its central difference, the true lever
    arms, and the shoulder joint's acceleration (it moves with the clavicle: scapulohumeral
    rhythm) from the second difference of the true shoulder position.

    The finite differences are the only error: ω̇ has kinks where the minimum-jerk moves join
    (the jerk jumps), and a central difference there is off by h·Δjerk/4 (≈ 5 rad/s² in the
    fast repetitions). So the check is statistical: median error < 0.01 m/s², RMS < 2 % of the
    RMS signal. Leaving out the shoulder's acceleration (the authors' tree: fixed shoulder) is
    4-10x worse."""
    an, tr, dt = ideal.sessions["analysis"], ideal.truth["analysis"], 0.01
    la, lf = ideal.config.anthropometry.upper_arm, ideal.config.anthropometry.forearm
    omega = {k: np.asarray(an.imu[v].gyro) for k, v in UNITS_L.items()}
    omega_dot = {k: np.gradient(w, dt, axis=0) for k, w in omega.items()}
    q = {k: tr[f"units/{v}/q_ws"] for k, v in UNITS_L.items()}
    Rs = {k: tr[f"units/{v}/R_segment_sensor"] for k, v in UNITS_L.items()}
    pos = {k: tr[f"units/{v}/position_in_segment_m"] for k, v in UNITS_L.items()}
    tree = K.LinkTree(
        (
            K.Link(
                "upper_arm",
                None,
                tuple(Rs["upper_arm"].T @ pos["upper_arm"]),
                tuple(Rs["upper_arm"].T @ [0, 0, -la]),
            ),
            K.Link(
                "forearm",
                "upper_arm",
                tuple(Rs["forearm"].T @ pos["forearm"]),
                tuple(Rs["forearm"].T @ [0, 0, -lf]),
            ),
        )
    )
    a_shoulder_w = np.gradient(np.gradient(tr["points/L_shoulder_m"], dt, axis=0), dt, axis=0)
    a_root = np.einsum("nji,nj->ni", matrix_from_quat(q["upper_arm"]), a_shoulder_w)
    at_unit, _ = tree.accelerations(omega, omega_dot, q, root_acceleration=a_root)
    fixed_shoulder, _ = tree.accelerations(omega, omega_dot, q)
    for seg, limb in UNITS_L.items():
        measured = np.asarray(an.imu[limb].acc) - _up_in_sensor(q[seg])
        err = np.linalg.norm(measured - at_unit[seg], axis=1)
        err_fixed = np.linalg.norm(measured - fixed_shoulder[seg], axis=1)
        rms = lambda x: float(np.sqrt(np.mean(x**2)))  # noqa: E731
        signal = rms(np.linalg.norm(measured, axis=1))
        print(
            f"{seg}: median {np.median(err):.2g}, RMS {rms(err):.3g} m/s² of {signal:.3g}; "
            f"fixed shoulder RMS {rms(err_fixed):.3g}"
        )
        assert np.median(err) < 0.01
        assert rms(err) < 0.02 * signal
        assert rms(err_fixed) > 3 * rms(err)
    with pytest.raises(ConfigurationError, match="orientations"):
        tree.accelerations(omega, omega_dot)
    # the authors' unrotated sum needs no orientations
    unrot, _ = tree.accelerations(omega, omega_dot, root_acceleration=a_root, rotate_parent=False)
    assert unrot["forearm"].shape == at_unit["forearm"].shape


def test_arm_link_tree_from_calibration(ideal):
    cal = _calibrate(ideal)
    p_ua, p_fa = K.link_vectors(cal)
    tree = K.arm_link_tree(cal, sensor_fraction=(0.66, 0.92))
    ua, fa = tree.links
    np.testing.assert_allclose(ua.distal_offset, p_ua / 1000)
    np.testing.assert_allclose(ua.sensor_offset, 0.66 * p_ua / 1000)
    np.testing.assert_allclose(fa.sensor_offset, 0.92 * p_fa / 1000)
    assert fa.parent == "upper_arm"
    authors = K.arm_link_tree(cal, authors=True)
    np.testing.assert_allclose(authors.links[0].sensor_offset, -p_ua / 1000)
    np.testing.assert_allclose(authors.links[1].distal_offset, -p_fa / 1000)


# ---------------------------------------------------------------- fallbacks, N/T convention
def test_fit_offset_is_the_authors_centre_and_refuses_a_worse_one():
    rng = np.random.default_rng(0)
    h = rng.normal(size=(400, 3))
    h = 80.0 * h / np.linalg.norm(h, axis=1, keepdims=True)
    offset = np.array([5.0, -3.0, 12.0])
    cal = C.fit_offset(h + offset + rng.normal(0, 0.2, h.shape))
    np.testing.assert_allclose(cal.offset, offset, atol=0.1)
    assert np.array_equal(cal.soft_iron, np.eye(3)) and cal.note == "offset only"
    assert cal.residual < 0.01 and abs(cal.radius - 80.0) < 0.2
    # a unit that hardly moved: a centre far off makes the norm less constant -> refused
    still = offset + np.array([80.0, 0.0, 0.0]) + rng.normal(0, 0.3, (400, 3))
    with pytest.raises(ConfigurationError, match="fit_offset"):
        C.fit_offset(still)


def test_a_shoulder_unit_that_does_not_rotate_is_dropped_with_a_warning(real):
    s = real.sessions
    calib = s["calibration"]
    # the shoulder unit's T-pose rows replaced by its N-pose readings (it did not rotate)
    unit = calib.imu["L_Shoulder"]
    n_rows, t_rows = calib.segments["N"], calib.segments["T"]
    acc = np.array(unit.acc)
    acc[t_rows] = acc[n_rows].mean(axis=0)
    frozen = dataclasses.replace(
        calib, imu={**calib.imu, "L_Shoulder": dataclasses.replace(unit, acc=acc)}
    )
    segs = ("upper_arm", "forearm", "shoulder")
    with pytest.warns(FallbackWarning, match=r"optional shoulder unit L_Shoulder is dropped"):
        cal = C.calibrate_arm(s["static"], frozen, s["analysis"], "L", segments=segs)
    assert set(cal.units) == {"upper_arm", "forearm"}
    assert "shoulder" not in cal.R_segment_sensor and "shoulder" not in cal.g_npose
    # the arm's own units are not optional
    fa = calib.imu["L_lower_arm"]
    acc = np.array(fa.acc)
    acc[t_rows] = acc[n_rows].mean(axis=0)
    broken = dataclasses.replace(
        calib, imu={**calib.imu, "L_lower_arm": dataclasses.replace(fa, acc=acc)}
    )
    with pytest.raises(ConfigurationError, match="forearm did not rotate"):
        C.calibrate_arm(s["static"], broken, s["analysis"], "L", segments=segs)


@pytest.fixture(scope="module")
def authors_pose(tmp_path_factory) -> tuple[Twin, Twin]:
    """The same twin subject twice: N-pose with the palms to the thighs, and the authors'
    N-pose (palms forward: the forearm supinated by 90°, pronating into the T-pose)."""
    import importlib

    sim = importlib.import_module("imututorial.twin.simulate")
    from imututorial.twin.profiles import MinimumJerk

    original = sim.calibration_schedule

    def authors(options, rng):
        sched = original(options, rng)
        for side in ("L", "R"):
            t = sched.profiles[f"{side}_shoulder_abduction"].times
            half = np.pi / 2
            sched.profiles[f"{side}_pronation"] = MinimumJerk(t, (-half, 0.0, 0.0, -half))
        return sched

    config = TwinConfig(seed=5)
    ours = _build(tmp_path_factory, "palms_to_thighs", config)
    sim.calibration_schedule = authors
    try:
        theirs = _build(tmp_path_factory, "authors_pose", config)
    finally:
        sim.calibration_schedule = original
    return ours, theirs


def test_authors_npose_convention(authors_pose):
    ours, theirs = authors_pose
    ref = _calibrate(ours)
    # read as if the palms faced the thighs: the data say otherwise (a warning)
    with pytest.warns(FallbackWarning, match=r"forearm's Earth field is turned by -?9\d°"):
        naive = _calibrate(theirs)
    fixed = _calibrate(theirs, npose_convention="authors")
    assert abs(C.npose_heading_difference(fixed)) < 5.0
    assert abs(C.npose_heading_difference(ref)) < 5.0
    assert 80.0 < abs(C.npose_heading_difference(naive)) < 100.0
    R_true = ours.truth["calibration"]["units/L_lower_arm/R_segment_sensor"]
    # the T-pose is the same in both conventions: the forearm's axes come out right anyway
    for cal in (ref, naive, fixed):
        assert _angle_deg(cal.R_segment_sensor["forearm"], R_true) < 5.0

    def heading_deg(a, b):
        return np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))

    m_ref = ref.m_npose["forearm"]
    # read naively, the forearm's N-pose field is that of a forearm turned by 90° about the
    # vertical; the authors' convention turns it back to the zero posture
    assert heading_deg(naive.m_npose["forearm"], m_ref) > 30.0  # 42° measured
    assert heading_deg(fixed.m_npose["forearm"], m_ref) < 3.0
    assert heading_deg(fixed.g_npose["forearm"], ref.g_npose["forearm"]) < 1.0
    # the upper arm does not rotate between N and T in either convention
    np.testing.assert_allclose(fixed.m_npose["upper_arm"], naive.m_npose["upper_arm"])
    with pytest.raises(ConfigurationError, match="npose_convention"):
        _calibrate(ours, npose_convention="palms_up")
