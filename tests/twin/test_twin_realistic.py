"""The realistic twin subject: each error source does what its documentation says.

Expected values are derived here from the truth file and from scipy rotations, independently of
the generator's formulas (as in ``tests/twin/test_twin.py``); the twin's code only produces data.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imututorial.errors import ConfigurationError
from imututorial.io.recording import UPS_LABELS
from imututorial.twin import TwinConfig, simulate_all
from imututorial.twin.config import (
    PROFILES,
    MotionOptions,
    SoftTissue,
    SubjectModel,
    ViconErrors,
    profile,
)
from imututorial.twin.subject import draw_subject

H = 0.01
G = 9.81
DEG = np.pi / 180
ACC = slice(UPS_LABELS.index("accx"), UPS_LABELS.index("accz") + 1)
GYRO = slice(UPS_LABELS.index("gyrox"), UPS_LABELS.index("gyroz") + 1)


def _rot(q) -> Rotation:
    return Rotation.from_quat(np.asarray(q), scalar_first=True)


def _nf(runs=("L_EF",), seed=0, **groups) -> TwinConfig:
    """Noise-free, no sway, short runs; ``groups`` replace whole config groups."""
    cfg = TwinConfig.noise_free(seed=seed)
    motion = dataclasses.replace(cfg.motion, runs=runs, slow=2, fast=1)
    if "motion" in groups:
        motion = dataclasses.replace(motion, **groups.pop("motion"))
    return cfg.replace(motion=motion, **groups)


def _rows(session, name):
    return np.asarray(session.segments[name]) - 1


# ------------------------------------------------------------------------------ profiles
def test_profiles_are_named_and_realistic_switches_the_sources_on():
    assert set(PROFILES) >= {"ideal", "realistic"}
    ideal, real = profile("ideal"), profile("realistic", seed=3)
    assert ideal == TwinConfig()
    assert real.seed == 3
    assert real.imu.disturbance is not None  # the desk's field, on by default
    assert real.subject.from_stature and real.subject.carrying_angle_deg == (5.0, 15.0)
    assert real.soft_tissue.active
    assert (real.vicon.lag_samples, real.vicon.lag_samples_max) == (0, 3)
    assert real.vicon.dropout_rate_hz > 0
    assert real.motion.npose_settle_s > 0
    with pytest.raises(ConfigurationError, match="unknown twin profile"):
        profile("perfect")


def test_bad_settings_are_refused_with_the_field_named():
    with pytest.raises(ConfigurationError, match="carrying_angle_deg"):
        SubjectModel(carrying_angle_deg=(15.0, 5.0))
    with pytest.raises(ConfigurationError, match="upper_arm_axial"):
        SoftTissue(upper_arm_axial=(0.2, 1.5))
    with pytest.raises(ConfigurationError, match="pose_convention"):
        MotionOptions(pose_convention="palms-up")
    with pytest.raises(ConfigurationError, match="lag_samples"):
        ViconErrors(lag_samples=-1)


def test_the_ideal_subject_is_the_fixed_body_with_the_nominal_mounting():
    s = draw_subject(TwinConfig(seed=4))
    assert s.anthropometry == TwinConfig().anthropometry
    assert s.vicon_lag_samples == 0 and s.stature_m is None
    assert all(k == 0 for k in s.axial_lag.values())
    assert {(p.along, p.around_rad, p.radius_m) for limb, p in s.placement.items()} == {
        (0.66, 0.0, 0.045),
        (0.92, 0.0, 0.030),
    }


# -------------------------------------------------------------------------- anthropometry
def test_anthropometry_follows_the_stature_fractions_with_their_spread():
    cfg = profile("realistic")
    subjects = [draw_subject(cfg.replace(seed=i)) for i in range(400)]
    H_ = np.array([s.stature_m for s in subjects])
    female = np.array([s.female for s in subjects])
    ua = np.array([s.anthropometry.upper_arm for s in subjects]) / H_
    fa = np.array([s.anthropometry.forearm for s in subjects]) / H_
    # Drillis & Contini fractions 0.186 H and 0.146 H, spread 4 %
    assert abs(ua.mean() - 0.186) < 0.002 and abs(fa.mean() - 0.146) < 0.002
    assert 0.03 < ua.std() / ua.mean() < 0.05
    # ANSUR II statures: men 1.756 ± 0.069 m, women 1.629 ± 0.064 m
    assert abs(H_[~female].mean() - 1.756) < 0.015 and abs(H_[female].mean() - 1.629) < 0.015
    assert 0.35 < female.mean() < 0.65
    carrying = np.array([s.anthropometry.carrying_angle_deg for s in subjects])
    assert carrying.min() >= 5.0 and carrying.max() <= 15.0 and abs(carrying.mean() - 10) < 0.6
    lags = np.array([s.vicon_lag_samples for s in subjects])
    assert set(lags) == {0, 1, 2, 3}


def test_the_same_seed_draws_the_same_subject():
    a, b = draw_subject(profile("realistic", seed=11)), draw_subject(profile("realistic", seed=11))
    assert a.anthropometry == b.anthropometry and a.placement == b.placement
    assert a.anthropometry != draw_subject(profile("realistic", seed=12)).anthropometry


# ------------------------------------------------------------------------- carrying angle
@pytest.fixture(scope="module")
def carrying():
    cfg = _nf(
        runs=("L_EF", "R_EF"),
        anthropometry=dataclasses.replace(TwinConfig().anthropometry, carrying_angle_deg=12.0),
    )
    return simulate_all(cfg)["analysis"], simulate_all(_nf(runs=("L_EF", "R_EF")))["analysis"]


def test_carrying_angle_turns_the_extended_forearm_laterally(carrying):
    s, straight = carrying
    for side, lateral in (("L", 1.0), ("R", -1.0)):
        i = 10  # N-pose at the start of the session
        sh, el, wr = (s.truth[f"points/{side}_{p}_m"][i] for p in ("shoulder", "elbow", "wrist"))
        ua, fa = el - sh, wr - el
        cosang = ua @ fa / np.linalg.norm(ua) / np.linalg.norm(fa)
        assert np.rad2deg(np.arccos(cosang)) == pytest.approx(12.0, abs=1e-6)
        # lateral = away from the trunk: the body's +y (pelvis frame) on the left
        R_pelvis = _rot(s.truth["segments/pelvis/q_wb"][i]).as_matrix()
        assert lateral * (R_pelvis.T @ fa)[1] > 0
        # a straight arm has none
        sh0, el0, wr0 = (
            straight.truth[f"points/{side}_{p}_m"][i] for p in ("shoulder", "elbow", "wrist")
        )
        assert np.cross(el0 - sh0, wr0 - el0) == pytest.approx(np.zeros(3), abs=1e-12)


def test_carrying_angle_vanishes_in_full_flexion():
    from imututorial.twin.body import Anthropometry, Body, forward

    body = Body.standard(Anthropometry(carrying_angle_deg=12.0))
    z = np.zeros(1)
    angles = {d: (z, z, z) for d in body.dofs}
    for d, v in body.constant_dofs.items():
        angles[d] = (np.full(1, v), z, z)
    angles["L_elbow_flexion"] = (np.full(1, np.pi), z, z)
    st = forward(body, angles)
    ua = st["L_upper_arm"].R[0][:, 2]
    fa = st["L_forearm"].R[0][:, 2]
    # the forearm folds onto the humerus: its distal direction (−z) is the humerus' proximal
    assert ua @ fa == pytest.approx(-1.0, abs=1e-12)


# -------------------------------------------------------------------- soft-tissue artefact
@pytest.fixture(scope="module")
def sta():
    cfg = _nf(
        runs=("L_SR", "L_EF", "L_EP"),
        soft_tissue=SoftTissue(
            upper_arm_axial=(0.3, 0.3), forearm_axial=(0.1, 0.1), compliance_mm_per_ms2=0.5
        ),
    )
    return simulate_all(cfg)["analysis"]


def test_sta_rotates_the_unit_about_the_bone_by_the_documented_fraction(sta):
    s = sta
    for unit, segment, dof, k, run in (
        ("L_upper_arm", "L_upper_arm", "L_shoulder_rotation", 0.3, "L_SR"),
        ("L_lower_arm", "L_forearm", "L_pronation", 0.1, "L_EP"),
    ):
        rows = _rows(s, run)
        R_bone = _rot(s.truth[f"segments/{segment}/q_wb"])
        R_unit = _rot(s.truth[f"units/{unit}/q_ws"])
        R_nominal = Rotation.from_matrix(s.truth[f"units/{unit}/R_segment_sensor"])
        rel = R_bone.inv() * R_unit * R_nominal.inv()  # the unit's motion on the bone
        theta = s.truth[f"joints/{dof}"]
        np.testing.assert_allclose(rel.magnitude()[rows], k * np.abs(theta[rows]), atol=1e-9)
        # about the bone's long axis
        rv = rel.as_rotvec()[rows]
        moving = np.abs(theta[rows]) > 10 * DEG
        assert np.abs(rv[moving, :2]).max() < 1e-9
        assert np.rad2deg(np.abs(rv[:, 2]).max()) == pytest.approx(
            np.rad2deg(k * np.abs(theta[rows]).max()), rel=1e-9
        )
    # the upper arm's axial lag at the run's peak (60° of humeral rotation): 18°
    rows = _rows(s, "L_SR")
    assert np.rad2deg(0.3 * s.truth["joints/L_shoulder_rotation"][rows].max()) == pytest.approx(
        18.0, abs=0.01
    )


def test_sta_displacement_follows_the_acceleration(sta):
    """d̈ + 2ζω ḋ + ω² d = −a⊥, ω² = 1/compliance: a damped spring of 0.5 mm per m/s²."""
    s = sta
    rows = _rows(s, "L_EF")
    d = s.truth["units/L_lower_arm/sta_displacement_m"]
    R = _rot(s.truth["segments/L_forearm/q_wb"]).as_matrix()
    c0 = np.asarray(s.truth["units/L_lower_arm/position_in_segment_m"])
    pt = s.truth["segments/L_forearm/origin_m"] + np.einsum("nij,j->ni", R, c0)
    a = (pt[2:] - 2 * pt[1:-1] + pt[:-2]) / H**2  # the bone point's acceleration
    a_seg = np.einsum("nji,nj->ni", R[1:-1], a)
    w2, zeta = 1 / 5e-4, 0.5
    d1 = (d[2:] - d[:-2]) / (2 * H)
    d2 = (d[2:] - 2 * d[1:-1] + d[:-2]) / H**2
    residual = d2 + 2 * zeta * np.sqrt(w2) * d1 + w2 * d[1:-1] + a_seg * [1, 1, 0]
    inner = rows[5:-5] - 1
    scale = np.abs(a_seg[inner, :2]).max()
    assert scale > 5.0  # m/s², the fast repetitions
    assert np.sqrt(np.mean(residual[inner, :2] ** 2)) < 0.03 * scale
    assert np.abs(d[:, 2]).max() < 1e-12  # across the segment only
    # static compliance: peaks of d of the order of 0.5 mm per m/s² of the peak a⊥
    assert 0.3 < np.abs(d[rows, :2]).max() / (5e-4 * scale) < 2.0


def test_sta_unit_kinematics_are_consistent(sta):
    """The moving unit's gyroscope and accelerometer match differences of its own pose."""
    s = sta
    for u in ("L_upper_arm", "L_lower_arm"):
        R = _rot(s.truth[f"units/{u}/q_ws"])
        p = s.truth[f"units/{u}/position_m"]
        w_fd = (R[:-2].inv() * R[2:]).as_rotvec() / (2 * H)
        e_gyro = np.linalg.norm(w_fd - s.imu[u][1:-1, GYRO], axis=1)
        assert np.sqrt(np.mean(e_gyro**2)) < 0.005 and e_gyro.max() < 0.05, u
        a_fd = (p[2:] - 2 * p[1:-1] + p[:-2]) / H**2
        f = R[1:-1].inv().apply(a_fd + np.array([0.0, 0.0, G]))
        e_acc = np.linalg.norm(f - s.imu[u][1:-1, ACC], axis=1)
        assert np.sqrt(np.mean(e_acc**2)) < 0.1, (u, np.sqrt(np.mean(e_acc**2)))


@pytest.fixture(scope="module")
def coupled():
    cfg = _nf(
        runs=("L_EF", "L_SF", "L_SA"),
        soft_tissue=SoftTissue(
            upper_arm_elevation_axial=(0.08, 0.08),
            upper_arm_elevation_tilt=(0.03, 0.03),
            upper_arm_elevation_slide_mm=(5.0, 5.0),
            forearm_flexion_axial=(0.05, 0.05),
            forearm_flexion_tilt=(0.02, 0.02),
            forearm_flexion_slide_mm=(4.0, 4.0),
        ),
    )
    return simulate_all(cfg)["analysis"]


def _on_bone(s, unit, segment):
    """The unit's rotation relative to its nominal mounting on the bone, and its position in
    the segment frame, from the truth file."""
    R_bone = _rot(s.truth[f"segments/{segment}/q_wb"])
    R_unit = _rot(s.truth[f"units/{unit}/q_ws"])
    R_nominal = Rotation.from_matrix(s.truth[f"units/{unit}/R_segment_sensor"])
    p = s.truth[f"units/{unit}/position_m"] - s.truth[f"segments/{segment}/origin_m"]
    return R_bone.inv() * R_unit * R_nominal.inv(), R_bone.inv().apply(p)


def test_sta_coupling_turns_tilts_and_slides_the_unit_with_the_scored_joint(coupled):
    """Elevation drives the upper-arm unit, elbow flexion the forearm unit (SoftTissue): per
    radian, an axial turn about the bone, a tilt back about the joint's axis, a slide up."""
    s = coupled
    for unit, segment, runs, driver, (axial, tilt, slide) in (
        ("L_upper_arm", "L_upper_arm", ("L_SF", "L_SA"), None, (0.08, 0.03, 5e-3)),
        ("L_lower_arm", "L_forearm", ("L_EF",), "L_elbow_flexion", (0.05, 0.02, 4e-3)),
    ):
        rel, pos = _on_bone(s, unit, segment)
        c0 = np.asarray(s.truth[f"units/{unit}/position_in_segment_m"])
        for run in runs:
            rows = _rows(s, run)
            if driver is None:
                flex = s.truth["joints/L_shoulder_flexion"][rows]
                abd = s.truth["joints/L_shoulder_abduction"][rows]
                eps = flex + abd
                tilt_axis = np.array([0, -1.0, 0]) if run == "L_SF" else np.array([1.0, 0, 0])
            else:
                eps = s.truth[f"joints/{driver}"][rows]
                tilt_axis = np.array([0, -1.0, 0])
            assert eps.max() > 100 * DEG
            expected = Rotation.from_rotvec(np.outer(axial * eps, [0, 0, -1.0])) * (
                Rotation.from_rotvec(np.outer(-tilt * eps, tilt_axis))
            )
            err = (expected.inv() * rel[rows]).magnitude()
            assert err.max() < 1e-6, (unit, run)
            # at the peak of the movement: the documented degrees and millimetres
            peak = np.argmax(eps)
            assert np.rad2deg(rel[rows][peak].magnitude()) == pytest.approx(
                np.rad2deg(np.hypot(axial, tilt) * eps[peak]), rel=0.02
            )
            # turned and tilted about the bone's axis at the unit's level, slid along the bone
            # towards the proximal joint
            pivot = np.array([0.0, 0.0, c0[2]])
            want = pivot + expected.apply(c0 - pivot) + np.outer(slide * eps, [0, 0, 1.0])
            np.testing.assert_allclose(pos[rows], want, atol=1e-9)
    # no coupling where the driving joint does not move: the forearm unit in SF
    rel, _ = _on_bone(s, "L_lower_arm", "L_forearm")
    assert rel[_rows(s, "L_SF")].magnitude().max() < 1e-9


def _kinematic_residuals(s, u):
    """RMS of the unit's gyroscope and accelerometer minus differences of its own pose."""
    R = _rot(s.truth[f"units/{u}/q_ws"])
    p = s.truth[f"units/{u}/position_m"]
    w_fd = (R[:-2].inv() * R[2:]).as_rotvec() / (2 * H)
    e_gyro = np.linalg.norm(w_fd - s.imu[u][1:-1, GYRO], axis=1)
    a_fd = (p[2:] - 2 * p[1:-1] + p[:-2]) / H**2
    f = R[1:-1].inv().apply(a_fd + np.array([0.0, 0.0, G]))
    e_acc = np.linalg.norm(f - s.imu[u][1:-1, ACC], axis=1)
    return np.sqrt(np.mean(e_gyro**2)), e_gyro.max(), np.sqrt(np.mean(e_acc**2))


def test_sta_coupled_unit_kinematics_are_consistent(coupled):
    """The coupled unit's gyroscope and accelerometer match differences of its own pose as
    closely as a unit without the coupling does (the differences' own error is that of the
    fast SF/SA repetitions)."""
    plain = simulate_all(_nf(runs=("L_EF", "L_SF", "L_SA")))["analysis"]
    for u in ("L_upper_arm", "L_lower_arm"):
        gyro_rms, gyro_max, acc_rms = _kinematic_residuals(coupled, u)
        _, _, acc_rms_plain = _kinematic_residuals(plain, u)
        assert gyro_rms < 0.005 and gyro_max < 0.05, u
        assert acc_rms < acc_rms_plain + 0.005, (u, acc_rms, acc_rms_plain)
        # and the coupling moved the unit: its gyroscope differs from the plain unit's
        assert np.abs(coupled.imu[u][:, GYRO] - plain.imu[u][:, GYRO]).max() > 0.1, u


# -------------------------------------------------------------------------------- Vicon
def test_a_drawn_vicon_lag_shifts_the_record_by_that_many_samples():
    cfg = _nf(vicon=dataclasses.replace(ViconErrors.none(), lag_samples=1, lag_samples_max=3))
    seen = set()
    for seed in range(6):
        s = simulate_all(cfg.replace(seed=seed))["analysis"]
        k = int(s.truth["subject/vicon_lag_samples"])
        seen.add(k)
        truth = s.truth["clusters/L_lower_arm/position_mm"]
        rec = s.vicon["L_lower_arm"][:, 1:4]
        np.testing.assert_allclose(rec[k:], truth[: len(truth) - k], atol=1e-9)
        if k:
            assert np.abs(rec[k - 1 :] - truth[: len(truth) - k + 1]).max() > 0.01
    assert seen <= {1, 2, 3} and len(seen) > 1


def test_cluster_offset_puts_the_wrist_reference_off_the_unit():
    v = dataclasses.replace(
        ViconErrors.none(), cluster_offset_mm=(0, 0, 15), cluster_offset_sd_mm=5
    )
    s = simulate_all(_nf(vicon=v))["analysis"]
    off = s.truth["clusters/L_lower_arm/offset_in_sensor_m"]
    R = _rot(s.truth["units/L_lower_arm/q_ws"])
    unit_mm = s.truth["units/L_lower_arm/position_m"] * 1000
    cluster_mm = s.truth["clusters/L_lower_arm/position_mm"]
    np.testing.assert_allclose(cluster_mm, unit_mm + R.apply(off) * 1000, atol=1e-9)
    assert 5 < np.linalg.norm(off) * 1000 < 35


def test_marker_dropouts_are_bursts_that_repeat_the_last_valid_frame():
    v = dataclasses.replace(ViconErrors.none(), dropout_rate_hz=0.5, dropout_s=(0.1, 0.3))
    s = simulate_all(_nf(vicon=v))["analysis"]
    mat = s.vicon["L_lower_arm"]
    valid = mat[:, 0] == 1
    assert (~valid).sum() >= 10
    starts = np.flatnonzero(np.diff(valid.astype(int)) == -1) + 1
    assert len(starts) >= 1
    for i in starts:
        j = i
        while j < len(valid) and not valid[j]:
            np.testing.assert_array_equal(mat[j, 1:], mat[i - 1, 1:])
            j += 1
    # bursts, not isolated frames: most invalid frames have an invalid neighbour
    inv = np.flatnonzero(~valid)
    assert np.mean(np.diff(inv) == 1) > 0.8


# ---------------------------------------------------------------------- poses and windows
def test_settling_n_pose_moves_at_its_edges_and_is_still_in_between():
    still = simulate_all(_nf())["calibration"]
    settle = simulate_all(_nf(motion={"npose_settle_s": 1.0}))["calibration"]
    for s, moves in ((still, False), (settle, True)):
        rows = _rows(s, "N")
        w = np.linalg.norm(s.truth["segments/L_forearm/omega_w"][rows], axis=1)
        head, mid, tail = w[:100], w[150:350], w[-40:]
        assert mid.max() < 1e-9
        assert bool(head.max() > 0.1) is moves
        assert bool(tail.max() > 0.05) is moves


def test_authors_convention_palms_forward_in_n_and_pronated_in_t():
    thighs = simulate_all(_nf())["calibration"]
    authors = simulate_all(_nf(motion={"pose_convention": "authors"}))["calibration"]
    for s, n_deg in ((thighs, 0.0), (authors, -90.0)):
        pron = np.rad2deg(s.truth["joints/L_pronation"])
        np.testing.assert_allclose(pron[_rows(s, "N")], n_deg, atol=1e-9)
        np.testing.assert_allclose(pron[_rows(s, "T")], 0.0, atol=1e-9)
    # the forearm unit turns by 90° about the forearm between N and T only in the authors'
    for s, turn in ((thighs, 0.0), (authors, 90.0)):
        iN, iT = _rows(s, "N")[100], _rows(s, "T")[100]
        rel = []
        for i in (iN, iT):
            R_bone = _rot(s.truth["segments/L_forearm/q_wb"][i])
            rel.append(R_bone.inv() * _rot(s.truth["segments/L_upper_arm/q_wb"][i]))
        # forearm relative to the upper arm: in T abduction is in the shoulder, not here
        assert np.rad2deg((rel[0].inv() * rel[1]).magnitude()) == pytest.approx(turn, abs=1e-6)


@pytest.fixture(scope="module")
def realistic():
    cfg = profile("realistic", seed=2)
    return cfg, simulate_all(cfg.replace(motion=dataclasses.replace(cfg.motion, runs=("L_SF",))))


def test_the_desk_disturbs_the_field_when_the_forearm_reaches_forward(realistic):
    from imututorial.twin.sensors import earth_field

    cfg, s = realistic
    m0 = earth_field(cfg.north_heading, cfg.inclination, cfg.field_norm)

    def deviation(session, rows):
        f = session.truth["units/L_lower_arm/field"][rows]
        return np.linalg.norm(f - m0, axis=1).max() / cfg.field_norm

    in_n = deviation(s["calibration"], _rows(s["calibration"], "N"))
    in_sf = deviation(s["analysis"], _rows(s["analysis"], "L_SF"))
    assert in_sf > 0.08 and in_sf > 2 * in_n


def test_placement_is_drawn_per_unit_within_its_spread(realistic):
    cfg, s = realistic
    subj = draw_subject(cfg)
    truth = s["analysis"].truth
    ua = truth["subject/upper_arm_m"]
    pos = np.asarray(truth["units/L_upper_arm/position_in_segment_m"])
    pl = subj.placement["L_upper_arm"]
    assert -pos[2] / ua == pytest.approx(pl.along, abs=1e-12)
    assert np.hypot(pos[0], pos[1]) == pytest.approx(pl.radius_m, abs=1e-12)
    assert np.arctan2(pos[0], pos[1]) == pytest.approx(-pl.around_rad, abs=1e-9)
    alongs = [p.along for p in subj.placement.values()]
    assert len(set(alongs)) == 4  # one draw per unit


def test_the_static_table_lies_outside_the_desk_and_shows_the_earth_field():
    """The static session's units (the calibration's reference unit among them) read the
    configured Earth field: magnetic dip = the configured inclination, as in the real UpS1."""
    from imututorial.twin.config import DESK, ImuErrors
    from imututorial.twin.sensors import earth_field

    cfg = _nf(runs=("L_SF",), imu=dataclasses.replace(ImuErrors.none(), disturbance=DESK))
    s = simulate_all(cfg)
    static = s["static"]
    acc = slice(UPS_LABELS.index("accx"), UPS_LABELS.index("accz") + 1)
    mag = slice(UPS_LABELS.index("magx"), UPS_LABELS.index("magz") + 1)
    for unit in ("cam_imu", "L_lower_arm", "L_upper_arm", "Pelvis"):
        a = static.imu[unit][:, acc].mean(0)
        m = static.imu[unit][:, mag].mean(0)
        dip = -np.rad2deg(np.arcsin(a @ m / np.linalg.norm(a) / np.linalg.norm(m)))
        assert dip == pytest.approx(np.rad2deg(cfg.inclination), abs=0.05), unit
        assert np.linalg.norm(m) == pytest.approx(cfg.field_norm, rel=1e-3), unit
    # the desk is still there: the forearm unit feels it when the arm works in front
    m0 = earth_field(cfg.north_heading, cfg.inclination, cfg.field_norm)
    f = s["analysis"].truth["units/L_lower_arm/field"]
    assert np.linalg.norm(f - m0, axis=1).max() > 0.05 * cfg.field_norm


def test_realistic_draws_the_n_t_convention_per_subject_and_only_the_truth_says_which(tmp_path):
    from imututorial.twin import read_truth, write_sessions

    drawn = {s: draw_subject(profile("realistic", seed=s)).pose_convention for s in range(16)}
    assert set(drawn.values()) == {"thighs", "authors"}  # both occur in a small population
    assert 3 <= sum(c == "authors" for c in drawn.values()) <= 13  # probability 0.5
    # a switched source does not change the draw (a stream of its own)
    quiet = profile("realistic", seed=0).replace(soft_tissue=SoftTissue())
    assert draw_subject(quiet).pose_convention == drawn[0]
    for conv, pron_deg, name in (("authors", -90.0, "authors"), ("thighs", 0.0, "palms_to_thighs")):
        seed = next(s for s, c in drawn.items() if c == conv)
        cfg = profile("realistic", seed=seed)
        cfg = cfg.replace(motion=dataclasses.replace(cfg.motion, runs=("L_EF",), slow=1, fast=1))
        sessions = simulate_all(cfg)
        cal = sessions["calibration"]
        pron = np.rad2deg(cal.truth["joints/L_pronation"][_rows(cal, "N")][150:250])
        np.testing.assert_allclose(pron, pron_deg, atol=1e-9)
        paths = write_sessions(sessions, tmp_path / conv)
        truth = read_truth(next(p for p in paths if "truth" in p.name))
        recorded = truth["subject/npose_convention"]
        assert (recorded.decode() if isinstance(recorded, bytes) else str(recorded)) == name


def test_repetition_speeds_match_the_authors_recorded_elbow(stored_results):
    """The realistic subjects' elbow peak rates in L_EF against the authors' stored Vicon run
    (the elbow angle between the upper-arm and forearm clusters): median and maximum."""
    from scipy.signal import savgol_filter

    from imututorial.twin.protocol import way_peak_rates as _way_peaks

    ua = _rot(stored_results.vicon["L_upper_arm"].q_wb)
    fa = _rot(stored_results.vicon["L_lower_arm"].q_wb)
    rel = ua.inv() * fa
    angle = (rel[:70].mean().inv() * rel).magnitude()
    real_rate = savgol_filter(angle, 15, 3, deriv=1, delta=H)
    real = _way_peaks(real_rate)
    assert 18 <= real.size <= 22  # ten flexions, each two ways
    assert 5.5 < real.max() < 7.0 and 4.0 < np.median(real) < 5.5  # rad/s, as documented
    twin = []
    for seed in range(3):
        cfg = profile("realistic", seed=seed)
        s = simulate_all(cfg.replace(motion=dataclasses.replace(cfg.motion, runs=("L_EF",))))
        rows = _rows(s["analysis"], "L_EF")
        twin.append(_way_peaks(s["analysis"].truth["joint_rates/L_elbow_flexion"][rows]))
    twin = np.concatenate(twin)
    assert twin.size == 3 * 2 * 9  # 7 slow and 2 fast repetitions per subject
    assert np.median(twin) == pytest.approx(np.median(real), rel=0.15)
    assert 0.85 < twin.max() / real.max() < 1.25  # the fast ways: were 9.4 rad/s
    assert twin.min() > 0.8 * real.min()


def test_soft_tissue_changes_e_on_the_scored_runs():
    """Switching the soft-tissue artefact off (the budget's switch: every component) changes
    E against the Vicon wrist on EF, SF and SA, which move neither humeral rotation nor
    pronation: the elevation / flexion coupling acts there. Subject 4 of study seed 0
    (measured: Σ|ΔE| over the three runs 8.5 mm for method 1, 12.0 mm for method 4; with the
    axial lag and the wobble alone 3.6 and 4.3 mm)."""
    import warnings

    from imututorial.pipelines.budget import switch
    from imututorial.pipelines.population import evaluate_subject

    base = profile("realistic")
    e = {}
    for label, cfg in (("on", base), ("off", switch(base, "soft_tissue", on=False))):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rows, failures = evaluate_subject(cfg, 0, 4, ["m1", "m4"], ["L_EF", "L_SF", "L_SA"])
        assert not failures
        e[label] = {(r["method"], r["run"]): r["E_mm"] for r in rows if r["reference"] == "vicon"}
    assert set(e["on"]) == set(e["off"]) and len(e["on"]) == 6
    for method in ("1", "4"):
        delta = [
            abs(e["on"][method, run] - e["off"][method, run]) for run in ("L_EF", "L_SF", "L_SA")
        ]
        assert sum(delta) > 6.0, (method, delta)
        assert max(delta) > 2.5, (method, delta)
