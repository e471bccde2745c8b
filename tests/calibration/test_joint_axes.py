"""Joint-axis identification from the gyroscopes (Seel et al. 2014) and user-supplied
sensor-to-segment rotations (:mod:`imututorial.calibration`).

The twin's truth is read only here, to score the estimates; :func:`hinge_axes` gets gyro and
accelerometer readings, the at-rest gyro bias and the T-pose calibration's axis for the sign.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from imututorial import calibration as C
from imututorial.errors import ConfigurationError
from imututorial.pipelines.reproduce import twin_dataset
from imututorial.rotations.quaternion import matrix_from_quat
from imututorial.twin import TwinConfig
from imututorial.twin.body import rotation_about

ELBOW_AXIS = np.array([0.0, -1.0, 0.0])  # the twin's elbow-flexion axis, segment frames


def _deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(
        np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))
    )


def _random_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    return matrix_from_quat(q / np.linalg.norm(q))


def test_exact_hinge_is_recovered_with_its_sign():
    """Exact kinematics: ω₂ = Rot(h, θ)ᵀ ω₁ + θ̇ h in segment frames, units mounted at random."""
    rng = np.random.default_rng(4)
    t = np.arange(0.0, 20.0, 0.01)
    w1 = np.column_stack([0.8 * np.sin(1.3 * t), 0.5 * np.cos(0.7 * t + 1), 0.6 * np.sin(0.4 * t)])
    th = 1.0 * np.sin(0.9 * t)
    thd = 0.9 * np.cos(0.9 * t)
    h = np.array([0.3, -0.9, 0.2])
    h /= np.linalg.norm(h)
    w2 = np.einsum("nji,nj->ni", rotation_about(h, th), w1) + thd[:, None] * h
    M1, M2 = _random_rotation(rng), _random_rotation(rng)  # sensor → segment
    g1, g2 = w1 @ M1, w2 @ M2  # ω_sensor = Mᵀ ω_segment
    res = C.hinge_axes(g1, g2, reference1=M1.T @ h)
    assert res.rms < 1e-9 and all(res.determined) and res.sign_determined
    assert res.sign_from == "gyroscopes" and res.absolute_sign == "reference"
    assert _deg(res.j1, M1.T @ h) < 1e-6 and _deg(res.j2, M2.T @ h) < 1e-6
    # without a reference: the documented convention (largest component of j1 positive),
    # the pair still points the same way
    free = C.hinge_axes(g1, g2)
    assert free.absolute_sign == "convention" and free.j1[np.argmax(np.abs(free.j1))] > 0
    s = np.sign(free.j1 @ (M1.T @ h))
    assert _deg(s * free.j1, M1.T @ h) < 1e-6 and _deg(s * free.j2, M2.T @ h) < 1e-6


def test_bad_input_is_refused():
    z = np.zeros((100, 3))
    with pytest.raises(ConfigurationError, match="must move"):
        C.hinge_axes(z, z)
    with pytest.raises(ConfigurationError, match="same n"):
        C.hinge_axes(z, z[:50])
    bad = np.ones((100, 3))
    bad[3, 1] = np.nan
    with pytest.raises(ConfigurationError, match="non-finite"):
        C.hinge_axes(bad, np.ones((100, 3)))


def _elbow_run(cfg):
    cfg = cfg.replace(motion=dataclasses.replace(cfg.motion, runs=("L_EF",)))
    ds = twin_dataset(cfg)
    with pytest.warns(Warning):  # the elbow-only session does not determine the ellipsoids
        cal = C.calibrate_arm(ds.static, ds.calibration, ds.analysis, "L")
    rows = np.asarray(ds.analysis.segments["L_EF"])
    ua = ds.analysis.imu["L_upper_arm"].with_drops_filled().select(rows)
    fa = ds.analysis.imu["L_lower_arm"].with_drops_filled().select(rows)
    tr = ds.truth  # scoring only: the elbow axis in each unit's frame
    u_w = matrix_from_quat(tr["segments/L_upper_arm/q_wb"][rows]) @ ELBOW_AXIS
    truth = []
    for limb in ("L_upper_arm", "L_lower_arm"):
        j = np.einsum("nji,nj->ni", matrix_from_quat(tr[f"units/{limb}/q_ws"][rows]), u_w)
        truth.append(j.mean(axis=0) / np.linalg.norm(j.mean(axis=0)))
    return ds, cal, ua, fa, truth


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_twin_elbow_axis_from_the_gyros(seed):
    """Realistic twin, elbow-flexion run: the forearm unit's axis within 1°, the upper arm's
    (excited only by the postural sway) within 5° (measured 0.09°, 4.5°, 0.7° for seeds
    0, 1, 2; its ``std_deg`` of 5-10° flags it as weakly determined, conservatively), and the
    sign from the T-pose axis agrees with the truth."""
    ds, cal, ua, fa, (j1t, j2t) = _elbow_run(TwinConfig(seed=seed))
    ref = np.asarray(cal.R_segment_sensor["upper_arm"]).T @ ELBOW_AXIS
    res = C.hinge_axes(
        ua.gyro,
        fa.gyro,
        gyro_bias1=cal.gyro_bias["upper_arm"],
        gyro_bias2=cal.gyro_bias["forearm"],
        acc1=ua.acc,
        acc2=fa.acc,
        reference1=ref,
    )
    e1, e2 = _deg(res.j1, j1t), _deg(res.j2, j2t)
    print(
        f"seed {seed}: axis error upper arm {e1:.3f}° (std {res.std_deg[0]:.2f}°), forearm "
        f"{e2:.3f}° (std {res.std_deg[1]:.3f}°), sign score {res.sign_score:.3f}"
    )
    assert res.determined[1] and e2 < 1.0
    assert e1 < 5.0 and e1 < 3.0 * res.std_deg[0]
    assert res.sign_determined and res.sign_from == "accelerometers"
    # the hinge axis and the N-pose replace the T-pose for the forearm
    R = C.sensor_to_segment_from_axis(cal.g_npose["forearm"], res.j2, ELBOW_AXIS)
    Rt = ds.truth["units/L_lower_arm/R_segment_sensor"]
    err = np.degrees(np.arccos(np.clip((np.trace(R.T @ Rt) - 1) / 2, -1, 1)))
    print(f"seed {seed}: forearm R_segment_sensor from the axis: {err:.3f}° from the truth")
    assert err < 1.0


def test_a_still_parent_leaves_its_axis_undetermined():
    """Noise-free twin: the upper arm does not move in the elbow run, so j₁ is not
    determined (and says so). The forearm then turns about the hinge only (ω₂ ∥ j₂), a kink
    of the residual where the first-order measure sees no excitation either, although j₂ is
    the direction of ω₂ and comes out exactly."""
    ua, fa, (_, j2t) = _elbow_run(TwinConfig.noise_free())[2:]
    res = C.hinge_axes(ua.gyro, fa.gyro, acc1=ua.acc, acc2=fa.acc)
    assert not res.determined[0]
    assert res.excitation[0] == 0.0 and np.isinf(res.std_deg[0])
    assert min(_deg(res.j2, j2t), _deg(-res.j2, j2t)) < 1e-3


def test_sensor_to_segment_from_axis_is_exact_and_checks():
    rng = np.random.default_rng(2)
    M = _random_rotation(rng)  # sensor → segment
    g = M.T @ np.array([0.0, 0.0, 9.81])
    j = M.T @ ELBOW_AXIS
    np.testing.assert_allclose(C.sensor_to_segment_from_axis(g, j), M, atol=1e-12)
    with pytest.raises(ConfigurationError, match="vertical"):
        C.sensor_to_segment_from_axis(g, g)


def test_calibrate_arm_takes_user_rotations():
    cfg = TwinConfig.noise_free()
    ds = twin_dataset(cfg.replace(motion=dataclasses.replace(cfg.motion, runs=("L_SA",))))
    truth = {
        seg: ds.truth[f"units/{limb}/R_segment_sensor"]
        for seg, limb in (("upper_arm", "L_upper_arm"), ("forearm", "L_lower_arm"))
    }
    cal = C.calibrate_arm(
        ds.static, ds.calibration, ds.analysis, "L", tpose=False, R_segment_sensor=truth
    )
    for seg, M in truth.items():
        np.testing.assert_array_equal(cal.R_segment_sensor[seg], M)
    with pytest.raises(ConfigurationError, match="rotation matrix"):
        C.calibrate_arm(
            ds.static, ds.calibration, ds.analysis, "L", R_segment_sensor={"forearm": 2 * np.eye(3)}
        )
    with pytest.raises(ConfigurationError, match="not a calibrated segment"):
        C.calibrate_arm(
            ds.static, ds.calibration, ds.analysis, "L", R_segment_sensor={"head": np.eye(3)}
        )
