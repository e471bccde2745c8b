"""The exercise checks of the concept chapters accept right answers and explain wrong ones."""

from __future__ import annotations

import numpy as np

from imututorial import exercises
from imututorial.exercises.concepts import exercise_trajectory
from imututorial.rotations import quaternion
from tests.exercises.judge import judged

#: The checks this file judges (tests.exercises.judge): it computes their answers.
JUDGED = (
    "check_alignment_absorbs",
    "check_calibration_wrist_error",
    "check_cluster_offset",
    "check_dh_wrist",
    "check_gimbal_lock_pair",
    "check_gyro_drift",
    "check_hard_iron_offset",
    "check_kf_steady_gain",
    "check_scaled_indices",
    "check_slerp_midpoint",
    "check_unscented_mean",
)
test_judge_right, test_judge_wrong, test_judge_branches = judged(JUDGED)

CONCEPT_CHECKS = (
    "check_alignment_absorbs",
    "check_calibration_wrist_error",
    "check_cluster_offset",
    "check_dh_wrist",
    "check_gimbal_lock_pair",
    "check_gyro_drift",
    "check_hard_iron_offset",
    "check_kf_steady_gain",
    "check_lag_error",
    "check_scaled_indices",
    "check_slerp_midpoint",
    "check_unscented_mean",
)


def test_registered():
    assert set(CONCEPT_CHECKS) <= set(exercises.available())


def test_gimbal_lock_pair():
    assert exercises.check_gimbal_lock_pair([30, -90, 10], [10, -90, 30]).ok  # same yaw + roll
    wrong = exercises.check_gimbal_lock_pair([30, -90, 10], [40, -90, 20])
    assert not wrong.ok and "yaw + roll" in wrong.message
    assert "pitch" in exercises.check_gimbal_lock_pair([30, -80, 10], [10, -80, 30]).message
    assert "same" in exercises.check_gimbal_lock_pair([30, -90, 10], [30, -90, 10]).message
    assert not exercises.check_gimbal_lock_pair([30, -90], [10, -90, 30]).ok


def test_slerp_midpoint():
    half = np.radians(30)
    right = [np.cos(half), np.sin(half), 0, 0]
    assert exercises.check_slerp_midpoint(right).ok
    assert exercises.check_slerp_midpoint(-np.asarray(right)).ok  # same rotation
    naive = quaternion.normalize(quaternion.identity() - quaternion.exp(np.radians([120.0, 0, 0])))
    fb = exercises.check_slerp_midpoint(naive)
    assert not fb.ok and "long way" in fb.message
    assert "unit norm" in exercises.check_slerp_midpoint([1, 1, 0, 0]).message
    assert not exercises.check_slerp_midpoint([1, 0, 0, 0]).ok


def test_dh_wrist():
    assert exercises.check_dh_wrist([280, 0, 265]).ok
    assert exercises.check_dh_wrist([545, 0, 0], 90, 0).ok  # straight arm forward
    assert "millimetres" in exercises.check_dh_wrist([0.28, 0, 0.265]).message
    wrong = exercises.check_dh_wrist([280, 0, -265])
    assert not wrong.ok and "frame" in wrong.message


def test_gyro_drift():
    expected = np.degrees(0.006 * 60)
    assert exercises.check_gyro_drift(expected).ok
    assert "radians" in exercises.check_gyro_drift(0.006 * 60).message
    assert not exercises.check_gyro_drift(expected / 2).ok
    assert not exercises.check_gyro_drift("twenty").ok


def test_kf_steady_gain():
    q, r = np.radians(0.5) ** 2, np.radians(5.0) ** 2
    p_minus = 0.5 * (q + np.sqrt(q * q + 4 * q * r))
    gain = p_minus / (p_minus + r)
    assert exercises.check_kf_steady_gain(gain).ok
    fb = exercises.check_kf_steady_gain(1 / gain)
    assert not fb.ok and "1/K" in fb.message
    assert not exercises.check_kf_steady_gain(q / (q + r)).ok


def test_unscented_mean():
    mu, sigma = np.radians(45), np.radians(30)
    lam = 2.0
    chi = mu + np.array([0.0, 1.0, -1.0]) * np.sqrt((1 + lam) * sigma**2)
    ut = np.array([lam / 3, 1 / 6, 1 / 6]) @ np.cos(chi)
    assert exercises.check_unscented_mean(ut).ok
    fb = exercises.check_unscented_mean(np.cos(mu))
    assert not fb.ok and "linearised" in fb.message
    assert not exercises.check_unscented_mean(0.5).ok


def test_calibration_wrist_error():
    chord = 2 * 265 * np.sin(np.radians(5))
    assert exercises.check_calibration_wrist_error(chord).ok
    whole_arm = exercises.check_calibration_wrist_error(2 * 545 * np.sin(np.radians(5)))
    assert not whole_arm.ok and "whole arm" in whole_arm.message
    assert not exercises.check_calibration_wrist_error(-chord).ok  # a sign flip
    assert exercises.check_calibration_wrist_error(2 * 250 * np.sin(np.radians(10)), 20, 250).ok


def test_hard_iron_offset():
    from imututorial import twin
    from imututorial.calibration import fit_ellipsoid
    from imututorial.io.recording import IMU_COLUMNS

    analysis = twin.simulate(twin.TwinConfig(seed=3), "analysis")
    fit = fit_ellipsoid(analysis.imu["L_lower_arm"][:, IMU_COLUMNS["mag"]])
    assert exercises.check_hard_iron_offset(fit.offset).ok
    wrong = exercises.check_hard_iron_offset(fit.offset + 3.0)
    assert not wrong.ok and "raw readings" in wrong.message
    true = analysis.truth["units/L_lower_arm/hard_iron"]
    assert "true offset" in exercises.check_hard_iron_offset(true).message
    assert not exercises.check_hard_iron_offset([1, 2]).ok


def test_lag_error():
    expected = 2 * 200 * np.sin(np.pi * 1.0 * 0.03)
    assert exercises.check_lag_error(expected).ok
    times_lag = exercises.check_lag_error(200 * 0.03)
    assert not times_lag.ok and "x(t) − x(t − τ)" in times_lag.message
    half = exercises.check_lag_error(expected / 2)
    assert not half.ok and "2A·sin" in half.message
    assert exercises.check_lag_error(2 * 100 * np.sin(np.pi * 2 * 0.01), 100, 2, 1).ok


def test_scaled_indices():
    x = exercise_trajectory()
    z = 0.7 * x + np.array([0.0, 20.0, 0.0])
    E = np.linalg.norm(x - z, axis=1).mean()
    assert exercises.check_scaled_indices(E, 1.0).ok
    scaled_c = exercises.check_scaled_indices(E, 0.7)
    assert not scaled_c.ok and "per-axis correlations" in scaled_c.message
    assert not exercises.check_scaled_indices(20.0, 1.0).ok


def test_alignment_absorbs():
    x = exercise_trajectory()
    z = quaternion.rotate(quaternion.exp(np.radians([0.0, 0.0, 15.0])), x)
    before = np.linalg.norm(x - z, axis=1).mean()
    assert exercises.check_alignment_absorbs(before, 0.0).ok
    fb = exercises.check_alignment_absorbs(before, before)
    assert not fb.ok and "after the alignment" in fb.message
    assert not exercises.check_alignment_absorbs(0.0, 0.0).ok


def test_cluster_offset():
    assert exercises.check_cluster_offset(np.hypot(30.0, 0.08 * 265)).ok
    assert "metres" in exercises.check_cluster_offset(np.hypot(0.030, 0.08 * 0.265)).message
    assert "along the forearm" in exercises.check_cluster_offset(0.08 * 265).message
    assert not exercises.check_cluster_offset(50.0).ok
