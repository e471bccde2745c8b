"""Methods 5 and 4 on any chain: three segments with a moving (free) root, and the arm.

The readings are made by the twin's own kinematics (:func:`imututorial.twin.body.forward`, an
independent Newton–Euler implementation): gyro = the unit's body rate, accelerometer = the
specific force of the unit's point, magnetometer = the Earth field in the unit's frame, plus
white noise. The filter gets the chain description (lengths, joints, placements), the readings
and the rest covariances; the truth only scores it.
"""

from __future__ import annotations

import numpy as np
import pytest

from imututorial.errors import ConfigurationError
from imututorial.io.chain import chain_from_dict
from imututorial.methods import m5_dh_ukf as m5
from imututorial.rotations import quaternion as quat
from imututorial.twin.body import Body, Segment
from imututorial.twin.three_segment import BODY, CHAIN, DT, M_WORLD, X
from imututorial.twin.three_segment import placement as _placement
from imututorial.twin.three_segment import readings as _readings


def _inputs(units, chain, mag=True):
    return {
        s: m5.ChainUnit(
            acc=u[0],
            gyro=u[1],
            mag=u[2] if mag else None,
            R_segment_sensor=chain.segments[s].R_segment_sensor,
            position_m=chain.segments[s].position_m,
            cov=u[5],
        )
        for s, u in units.items()
    }


def _deg(q1, q2):
    return np.degrees(quat.angle_between(q1, q2))


@pytest.mark.parametrize("mag", [True, False])
def test_three_segment_chain_with_a_moving_root(mag):
    chain = chain_from_dict(CHAIN, "three.yaml")
    units, truth = _readings()
    res = m5.track_chain(
        chain, _inputs(units, chain, mag), DT, m5.Params.paper(), m_world=M_WORLD if mag else None
    )
    assert res.dofs[:3] == ("base_heading", "base_pitch", "base_roll")
    assert not res.diagnostics["diverged"].any() and not res.diagnostics["rejected"].any()
    late = slice(200, None)
    err = {s: _deg(res.q_world_segment[s], truth[s])[late] for s in ("base", "mid", "tip")}
    rms = {s: float(np.sqrt(np.mean(e**2))) for s, e in err.items()}
    joints = np.degrees(np.abs(res.values[late, 3:] - truth["values"][late, 3:]))
    jrms = np.sqrt(np.mean(joints**2, axis=0))
    tip = np.linalg.norm(res.joints_m["tip"][1] - truth["tip_distal"], axis=1)[late] * 1000
    print(
        f"mag={mag}: orientation RMS (deg) "
        + ", ".join(f"{s} {v:.2f}" for s, v in rms.items())
        + f"; joint RMS (deg) {np.round(jrms, 2)}; tip RMS {np.sqrt(np.mean(tip**2)):.1f} mm"
    )
    # the inclination of every segment and the joint angles do not need the magnetometer;
    # without it the root's heading follows the gyros (the test's run is 20 s)
    assert all(v < 3.0 for v in rms.values()), rms
    assert jrms.max() < 3.0, jrms
    assert np.sqrt(np.mean(tip**2)) < 20.0


def test_root_position_and_continued_run():
    """With the root's position estimated too (three prismatic DoFs): the orientations and
    joints stay as accurate; the position, observed only through the accelerometers' double
    integral, drifts (reported; the bound only catches a blow-up)."""
    chain = chain_from_dict(CHAIN, "three.yaml")
    units, truth = _readings(seconds=6.0)
    inputs = _inputs(units, chain)
    res = m5.track_chain(chain, inputs, DT, m_world=M_WORLD, root_position=True)
    assert res.values.shape == (600, 9) and res.dofs[0] == "base_position_x"
    assert np.isfinite(res.values).all() and not res.diagnostics["diverged"].any()
    e = np.sqrt(np.mean(_deg(res.q_world_segment["tip"], truth["tip"])[200:] ** 2))
    drift = np.linalg.norm(res.values[:, :3], axis=1).max()
    print(f"root position: tip orientation RMS {e:.2f} deg, drift over 6 s {1000 * drift:.1f} mm")
    assert e < 3.0
    assert drift < 1.0
    # a split run continues from the state
    half = {
        s: m5.ChainUnit(
            u.acc[:300], u.gyro[:300], u.mag[:300], u.R_segment_sensor, u.cov, u.position_m
        )
        for s, u in inputs.items()
    }
    rest = {
        s: m5.ChainUnit(
            u.acc[300:], u.gyro[300:], u.mag[300:], u.R_segment_sensor, u.cov, u.position_m
        )
        for s, u in inputs.items()
    }
    a = m5.track_chain(chain, half, DT, m_world=M_WORLD, root_position=True)
    b = m5.track_chain(chain, rest, DT, m_world=M_WORLD, root_position=True, state=a.final_state)
    np.testing.assert_allclose(b.values, res.values[300:], atol=1e-9)


def test_track_chain_errors():
    chain = chain_from_dict(CHAIN, "three.yaml")
    units, _ = _readings(seconds=1.0, noise=False)
    inputs = _inputs(units, chain)
    with pytest.raises(ConfigurationError, match="free root"):
        m5.track_chain(chain, {k: v for k, v in inputs.items() if k != "base"}, DT)
    with pytest.raises(ConfigurationError, match="unknown segment"):
        m5.track_chain(chain, {**inputs, "hand": inputs["tip"]}, DT)
    with pytest.raises(ConfigurationError, match="mag must be"):
        m5.track_chain(chain, _inputs(units, chain, mag=False), DT, m_world=M_WORLD)


def test_the_arm_through_the_chain_path_equals_the_dh_path():
    """The paper preset on the realistic twin's elbow run: the arm as a chain description
    (:func:`m5.arm_chain`) through :func:`m5.track_chain` gives the DH model's joint angles
    and wrist (:func:`m5.track`); method 4's chain EKF runs on it too."""
    import dataclasses

    from imututorial.calibration import arm_input, calibrate_arm
    from imututorial.evaluation.experiment import evaluate_wrist
    from imututorial.pipelines.reproduce import protocol_for, twin_dataset
    from imututorial.twin import TwinConfig

    cfg = TwinConfig(seed=0)
    ds = twin_dataset(cfg.replace(motion=dataclasses.replace(cfg.motion, runs=("L_EF",))))
    segs = ("upper_arm", "forearm", "shoulder")
    with pytest.warns(Warning):  # an elbow-only session does not determine the ellipsoids
        cal = calibrate_arm(ds.static, ds.calibration, ds.analysis, "L", segments=segs)
    arm = arm_input(ds.analysis, "L_EF", cal, segments=segs)
    p = m5.Params.paper()
    dh = m5.track(arm, p)
    chain, units, m_world = m5.arm_chain_units(arm, p)
    res = m5.track_chain(chain, units, arm.dt, p, m_world=m_world)
    R_bs = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    wrist = (res.joints_m["forearm"][1] - res.joints_m["upper_arm"][0]) @ R_bs.T * 1000.0
    np.testing.assert_allclose(res.values, dh.joint_angles, atol=1e-7)
    np.testing.assert_allclose(wrist, dh.wrist_mm, atol=1e-4)
    idx = ds.analysis.segments["L_EF"]
    ref = (ds.truth["points/L_wrist_m"][idx] - ds.truth["points/L_shoulder_m"][idx]) * 1000.0
    E = [
        evaluate_wrist("5", w, ref, protocol_for(ds, "L_EF"), mode="proper").evaluation.E
        for w in (dh.wrist_mm, wrist)
    ]
    # method 4's EKF on the same chain description (7 DoF with the clavicle unit; not the
    # arm method's trunk filter, girdle rhythm and camera): bounded, measured first
    from imututorial.methods import m4_chain_ekf as m4

    r4 = m4.track_chain(chain, units, arm.dt, m4.Params.paper(), m_world=m_world)
    w4 = (r4.joints_m["forearm"][1] - r4.joints_m["upper_arm"][0]) @ R_bs.T * 1000.0
    E.append(evaluate_wrist("4", w4, ref, protocol_for(ds, "L_EF"), mode="proper").evaluation.E)
    print(f"L_EF E: DH {E[0]:.3f} mm, chain {E[1]:.3f} mm, method 4 on the chain {E[2]:.2f} mm")
    assert E[1] == pytest.approx(E[0], abs=1e-3)
    assert E[2] < 15.0 and not r4.diagnostics["diverged"].any()
    with pytest.raises(ConfigurationError, match="authors"):
        m5.arm_chain_units(arm, m5.Params.authors_code())


@pytest.mark.parametrize("mag", [True, False])
def test_method4_on_the_three_segment_chain(mag):
    """Method 4's EKF on the same chain and readings (analytic Jacobians; magnetometer as
    heading only)."""
    from imututorial.methods import m4_chain_ekf as m4

    chain = chain_from_dict(CHAIN, "three.yaml")
    units, truth = _readings()
    res = m4.track_chain(
        chain, _inputs(units, chain, mag), DT, m4.Params.paper(), m_world=M_WORLD if mag else None
    )
    assert res.method == "m4" and res.dofs[:3] == ("base_heading", "base_pitch", "base_roll")
    assert not res.diagnostics["rejected"].any() and not res.diagnostics["diverged"].any()
    late = slice(200, None)
    rms = {
        s: float(np.sqrt(np.mean(_deg(res.q_world_segment[s], truth[s])[late] ** 2)))
        for s in ("base", "mid", "tip")
    }
    jrms = np.degrees(np.sqrt(np.mean((res.values[late, 3:] - truth["values"][late, 3:]) ** 2, 0)))
    tip = np.linalg.norm(res.joints_m["tip"][1] - truth["tip_distal"], axis=1)[late] * 1000
    print(
        f"m4 mag={mag}: orientation RMS (deg) "
        + ", ".join(f"{s} {v:.2f}" for s, v in rms.items())
        + f"; joint RMS (deg) {np.round(jrms, 2)}; tip RMS {np.sqrt(np.mean(tip**2)):.1f} mm; "
        f"diverged {res.diagnostics['diverged'].any()}"
    )
    assert all(v < 3.0 for v in rms.values()), rms
    assert jrms.max() < 3.0, jrms


def test_the_arm_with_a_moving_trunk_as_a_free_root():
    """A twin subject whose trunk sways by ±10° (lumbar DoFs) in the elbow run: the arm chain
    with the trunk unit as a free root (``trunk="free"``) against the fixed-chest chain;
    both chain methods run, bounds measured first (pytest -s prints the E values; on 3 slow
    and 1 fast repetitions, fixed/free: method 4 14.9/4.0 mm, method 5 10.1/9.6 mm; on the
    full 7 and 2: 14.9/3.4 and 11.0/10.9)."""
    import dataclasses
    import warnings

    from imututorial.calibration import arm_input, calibrate_arm
    from imututorial.evaluation.experiment import evaluate_wrist
    from imututorial.methods import m4_chain_ekf as m4
    from imututorial.pipelines.reproduce import protocol_for, twin_dataset
    from imututorial.twin import TwinConfig

    cfg = TwinConfig(seed=0)
    motion = dataclasses.replace(cfg.motion, runs=("L_EF",), slow=3, fast=1, trunk_sway_deg=10.0)
    ds = twin_dataset(cfg.replace(motion=motion))
    segs = ("upper_arm", "forearm", "shoulder", "trunk")
    with warnings.catch_warnings():  # the elbow-only session's ellipsoid fallbacks
        warnings.simplefilter("ignore")
        cal = calibrate_arm(ds.static, ds.calibration, ds.analysis, "L", segments=segs)
    arm = arm_input(ds.analysis, "L_EF", cal, segments=segs)
    idx = ds.analysis.segments["L_EF"]
    ref = (ds.truth["points/L_wrist_m"][idx] - ds.truth["points/L_shoulder_m"][idx]) * 1000.0
    R_bs = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    E = {}
    for trunk in ("fixed", "free"):
        chain, units, m_world = m5.arm_chain_units(arm, m5.Params.paper(), trunk=trunk)
        for name, fn, p in (
            ("m5", m5.track_chain, m5.Params.paper()),
            ("m4", m4.track_chain, m4.Params.paper()),
        ):
            res = fn(chain, units, arm.dt, p, m_world=m_world)
            w = (res.joints_m["forearm"][1] - res.joints_m["upper_arm"][0]) @ R_bs.T * 1000.0
            ev = evaluate_wrist(name[1], w, ref, protocol_for(ds, "L_EF"), mode="proper")
            E[name, trunk] = ev.evaluation.E
            assert np.isfinite(w).all() and not res.diagnostics["rejected"].any()
    print({f"{m} {t}": round(v, 2) for (m, t), v in E.items()})
    assert E["m4", "free"] < 10.0 and E["m5", "free"] < 20.0
    with pytest.raises(ConfigurationError, match="trunk unit"):
        m5.arm_chain_units(arm_input(ds.analysis, "L_EF", cal), m5.Params.paper(), trunk="free")


def test_hinge_placement_from_the_gyros(tmp_path):
    """``calibrate_chain(hinge_placement=True)``: the middle unit's rotation (a hinge below the
    moving root, placement not given) from Seel et al.'s axis and the rest's vertical."""
    import copy

    from imututorial.io.imu_table import read_imu_table, write_imu_table
    from imututorial.pipelines.tracking import calibrate_chain

    # the hinge about the base's x (horizontal at the rest; a vertical one would leave the
    # rotation about the vertical open: an error)
    segs = list(BODY.segments)
    segs[2] = Segment("mid", "base", (0.3, 0.0, 0.0), ("hinge",), (X,))
    units, _ = _readings(seconds=20.0, body=Body(tuple(segs), (0.0, 0.0, 0.0), 0.0))
    path = write_imu_table(
        tmp_path / "three.csv",
        np.arange(units["base"][0].shape[0]) * DT,
        {
            u: {"acc": units[s][0], "gyro": units[s][1], "mag": units[s][2]}
            for s, u in (("base", "b"), ("mid", "m"), ("tip", "t"))
        },
    )
    table = read_imu_table(path)
    doc = copy.deepcopy(CHAIN)
    del doc["segments"][1]["placement"]["q_segment_sensor"]
    doc["segments"][1]["joint"]["axis"] = [1, 0, 0]
    chain = chain_from_dict(doc, "three.yaml")
    assert calibrate_chain(table, chain).R_segment_sensor.keys() == {"base", "tip"}
    cal = calibrate_chain(table, chain, hinge_placement=True)
    true = quat.matrix_from_quat(np.asarray(_placement("mid")[0]))
    err = np.degrees(
        np.arccos(np.clip((np.trace(cal.R_segment_sensor["mid"].T @ true) - 1) / 2, -1, 1))
    )
    print(f"mid unit's rotation from the hinge axis: {err:.3f}° from the truth")
    assert err < 1.0
    # and the command line, method 5 on the whole chain with it
    import yaml

    from imututorial import cli

    chain_file = tmp_path / "CHAIN.yaml"
    chain_file.write_text(yaml.safe_dump(doc))
    out = tmp_path / "out"
    args = ["track", "--data", str(path), "--chain", str(chain_file), "--out", str(out)]
    assert cli.main([*args, "--method", "m5", "--hinge-placement"]) == 0
    assert (out / "orientations.csv").is_file() and (out / "positions.csv").is_file()
    vertical = copy.deepcopy(doc)
    vertical["segments"][1]["joint"]["axis"] = [0, 0, 1]
    with pytest.raises(ConfigurationError, match="vertical"):
        calibrate_chain(table, chain_from_dict(vertical, "v.yaml"), hinge_placement=True)
