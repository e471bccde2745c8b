"""The methods know only what a real user knows (issue 9, items 1 and 6).

* nothing under ``imututorial/methods`` imports the digital twin (AST over every module);
* no default of methods 4 and 5 equals the twin's value of the same quantity (the twin's
  constants are read here, in the test, which may import the twin) - the ``oracle`` preset,
  built from a truth file, is the only way those values reach a method, and it recovers them;
* a subject whose body differs from the defaults (segment lengths ±10 %, other unit
  placements) and whose segment lengths the user knows only to ±10 mm (tape measure) is still
  tracked within the bounds below, measured first and set with a margin; the oracle's bound is
  kept separately.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import math
from pathlib import Path

import numpy as np
import pytest

from imututorial.calibration import arm_input, calibrate_arm
from imututorial.calibration import camera as cam
from imututorial.evaluation.experiment import evaluate_wrist
from imututorial.methods import METHODS, nominal
from imututorial.methods import m4_chain_ekf as m4
from imututorial.methods import m5_dh_ukf as m5
from imututorial.methods.m5_dh_ukf import _engine as m5_engine
from imututorial.pipelines.reproduce import protocol_for, twin_dataset
from imututorial.twin import TwinConfig
from imututorial.twin import sensors as twin_sensors
from imututorial.twin.body import Anthropometry, Body
from imututorial.twin.config import CameraModel, ImuErrors, MotionOptions
from tests.conftest import ROOT

METHODS_DIR = ROOT / "imututorial" / "methods"
SEGMENTS = ("upper_arm", "forearm", "shoulder", "trunk", "head")
WIDE = {"focal_px": 500.0, "tilt_deg": 60.0}  # a camera that sees the left forearm unit


# ---------------------------------------------------------------------------- no twin inside
def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            names.append(mod)
            names += [f"{mod}.{a.name}" for a in node.names]
    return names


def test_no_method_module_imports_the_twin():
    files = sorted(METHODS_DIR.rglob("*.py"))
    assert len(files) >= 7
    for path in files:
        name = path.relative_to(METHODS_DIR).as_posix()  # the packages' parts: m3_complementary/...
        bad = [n for n in _imports(path) if n.startswith("imututorial.twin") or ".twin." in n]
        assert not bad, (name, bad)
        assert "importlib" not in path.read_text(encoding="utf-8"), name


# ---------------------------------------------------------------------------- defaults ≠ twin
@pytest.fixture(scope="module")
def noise_free():
    cfg = TwinConfig.noise_free(camera=CameraModel(pixel_noise=0.0, **WIDE))
    motion = dataclasses.replace(cfg.motion, runs=("L_SF", "L_SA"), slow=1, fast=1)
    return twin_dataset(cfg.replace(motion=motion))


def _twin_constants() -> dict[str, np.ndarray]:
    """The twin's own values of the quantities methods 4 and 5 assume (left arm)."""
    a = Anthropometry()
    mt = twin_sensors.mounts(a)
    ua, fa, sh = (np.asarray(mt[k].position) for k in ("L_upper_arm", "L_lower_arm", "L_Shoulder"))
    c = np.asarray(Body.standard(a).segment("L_upper_arm").offset)
    k = MotionOptions().scapulohumeral_rhythm
    f_sh = float(sh @ c / (c @ c))
    return {
        "fraction": np.array([-ua[2] / a.upper_arm, -fa[2] / a.forearm]),
        "fraction_shoulder": np.array([f_sh]),
        "skin_mm": 1000.0 * np.array([np.hypot(*ua[:2]), np.hypot(*fa[:2])]),
        "skin_shoulder_mm": 1000.0 * np.array([np.linalg.norm(sh - f_sh * c)]),
        "clavicle_mm": 1000.0 * c,
        "rhythm": np.array([k, k, -0.15, 0.0]),
    }


def _differs(default, twin, rtol=0.02) -> bool:
    d, t = np.atleast_1d(np.asarray(default, float)), np.atleast_1d(np.asarray(twin, float))
    return not np.allclose(d, t, rtol=rtol, atol=1e-9)


def test_no_default_of_methods_4_and_5_is_a_twin_constant(noise_free):
    t = _twin_constants()
    p4, p5 = m4.Params(), m5.Params()
    # the oracle (from the truth file) recovers the twin's values: they are the right ones
    o4 = m4.Params.oracle(noise_free.truth)
    np.testing.assert_allclose(o4.lever_arm_fraction, t["fraction"], atol=1e-9)
    np.testing.assert_allclose(o4.skin_offset_mm, t["skin_mm"], atol=1e-6)
    np.testing.assert_allclose(o4.clavicle_mm, t["clavicle_mm"], atol=1e-6)
    np.testing.assert_allclose(o4.shoulder_rhythm, t["rhythm"], atol=1e-3)
    o5 = m5.Params.oracle(noise_free.truth)
    np.testing.assert_allclose(o5.lever_arm_fraction[0], t["fraction_shoulder"][0], atol=1e-9)
    # every default differs from the twin's value, component by component for the lengths
    for i in range(2):
        assert _differs(p4.lever_arm_fraction[i], t["fraction"][i])
        assert _differs(p4.skin_offset_mm[i], t["skin_mm"][i])
        assert _differs(p5.lever_arm_fraction[i + 1], t["fraction"][i])
        assert _differs(1000.0 * p5.lever_arm_offset_m[i + 1], t["skin_mm"][i])
    assert _differs(p5.lever_arm_fraction[0], t["fraction_shoulder"])
    assert _differs(1000.0 * p5.lever_arm_offset_m[0], t["skin_shoulder_mm"])
    assert _differs(p4.shoulder_rhythm, t["rhythm"])
    assert _differs(p4.clavicle_mm, t["clavicle_mm"])
    c5 = np.array([p5.clavicle_offset_m[1], -p5.clavicle_offset_m[0], p5.clavicle_offset_m[2]])
    assert _differs(1000.0 * c5, t["clavicle_mm"])
    assert _differs(p4.camera_prior_mm, o4.camera_prior_mm, rtol=0.1)
    # noise values are budgets, not the twin's sensor noise
    imu, camera = ImuErrors(), CameraModel()
    assert _differs(p4.gyro_noise, imu.gyro_noise) and _differs(p4.gyro_noise, imu.gyro_noise_noisy)
    assert all(_differs(p4.acc_noise, v) for v in imu.acc_noise)
    assert _differs(p4.pixel_noise, camera.pixel_noise)
    assert p5.model_error is not None and _differs(p5.model_error[1], max(imu.acc_noise))
    # and come from the documented budgets
    assert p4.gyro_noise == pytest.approx(nominal.rss(nominal.GYRO_BUDGET), abs=1e-3)
    assert p4.acc_noise == pytest.approx(nominal.rss(nominal.ACC_BUDGET), abs=0.01)


def test_oracle_is_not_a_registered_preset():
    """Truth reaches a method only through an explicit ``oracle(truth)`` call."""
    for spec in METHODS.values():
        assert "oracle" not in spec.presets


def test_m5_paper_divergence_test_can_fire():
    """The paper preset's NIS bound is a χ² bound over a window, not 1e4 · dim."""
    p = m5.Params.paper()
    dim_z = 27
    bound = p.nis_factor * m5_engine._chi2(p.divergence_window * dim_z, p.nis_probability)
    assert bound / (p.divergence_window * dim_z) < 50.0
    assert m5.Params.authors_code().nis_probability is None


# ---------------------------------------------------------------------------- another body
#: Where this subject's units sit (fraction along the segment, lateral distance, m): neither
#: the twin's default mounting nor the methods' nominal one.
OTHER_MOUNTING = {"L_upper_arm": (0.58, 0.052), "L_lower_arm": (0.86, 0.033)}
#: Segment lengths +10 % and −10 % of the twin's defaults, and a longer clavicle.
OTHER_BODY = Anthropometry(upper_arm=0.308, forearm=0.2385, clavicle=0.18)
#: The user's tape measure: 10 mm off on both segments (mm).
TAPE_ERROR_MM = (+10.0, -10.0)


def _other_mounts(a, placement=None):
    out = dict(_TWIN_MOUNTS(a, placement))
    for limb, (f, r) in OTHER_MOUNTING.items():
        length = a.upper_arm if limb == "L_upper_arm" else a.forearm
        old = out[limb]
        out[limb] = dataclasses.replace(old, position=(0.0, r, -f * length))
    return out


_TWIN_MOUNTS = twin_sensors.mounts


@pytest.fixture(scope="module")
def other_subject(tmp_path_factory):
    """A twin subject with another body and a fixed, other unit placement (the realistic
    profile draws placements at random; this test wants these exact ones, so it moves the
    units itself)."""
    mp = pytest.MonkeyPatch()
    # the module (``imututorial.twin.simulate`` the attribute is the function of that name)
    mp.setattr(importlib.import_module("imututorial.twin.simulate"), "mounts", _other_mounts)
    try:
        cfg = TwinConfig(seed=5, anthropometry=OTHER_BODY, camera=CameraModel(**WIDE))
        motion = dataclasses.replace(cfg.motion, runs=("L_EF", "L_SF", "L_SA"), slow=3, fast=2)
        ds = twin_dataset(cfg.replace(motion=motion), tmp_path_factory.mktemp("other"))
    finally:
        mp.undo()
    la = 1000.0 * OTHER_BODY.upper_arm + TAPE_ERROR_MM[0]
    lf = 1000.0 * OTHER_BODY.forearm + TAPE_ERROR_MM[1]
    cal = calibrate_arm(
        ds.static, ds.calibration, ds.analysis, "L", la_mm=la, lf_mm=lf, segments=SEGMENTS
    )
    return ds, cal


def _wrist_error(ds, run, traj) -> float:
    t = ds.truth
    idx = ds.analysis.segments[run]
    ref = (t["points/L_wrist_m"][idx] - t["points/L_shoulder_m"][idx]) * 1000.0
    ev = evaluate_wrist("x", traj.wrist_mm, ref, protocol_for(ds, run), mode="proper")
    return float(ev.evaluation.E)


def _arm(ds, cal, run, camera: bool, oracle: bool = False):
    arm = arm_input(ds.analysis, run, cal, segments=SEGMENTS)
    if not camera:
        return arm
    observed = cam.read_camera(ds.analysis)
    c = cam.camera_for_run(
        observed,
        ds.analysis.segments[run],
        "L",
        # the user's camera calibration (with its errors); the exact one only for the oracle
        cam.camera_calibration_from_truth(ds.truth) if oracle else cam.camera_calibration(observed),
        npose_camera=cam.read_camera(ds.calibration),
        npose_rows=ds.calibration.segments["N"],
    )
    return cam.with_camera(arm, c)


#: Wrist error E bounds (mm) on the other subject, measured first (printed with ``pytest -s``)
#: and set with a margin. Measured (seed 5): method 4 honest defaults 11.4 / 24.2 / 5.1 mm
#: (L_EF / L_SF / L_SA, with the camera and the session's camera calibration), oracle (the
#: exact camera calibration) 11.6 / 15.2 / 7.5 mm; method 5 honest 6.2 /
#: 15.1 / 3.0 mm, oracle 6.2 / 15.0 / 2.4 mm. The oracle knows the mounting, rhythm and camera
#: but not the lengths (the tape's ±10 mm stay), hence its errors of the same order.
BOUNDS = {
    ("m4", "paper"): 35.0,
    ("m4", "oracle"): 25.0,
    ("m5", "paper"): 25.0,
    ("m5", "oracle"): 25.0,
}


@pytest.mark.parametrize("run", ["L_EF", "L_SF", "L_SA"])
@pytest.mark.parametrize("method", ["m4", "m5"])
def test_another_body_is_tracked_within_the_bounds(other_subject, method, run):
    ds, cal = other_subject
    mod = m4 if method == "m4" else m5
    out = {}
    for preset in ("paper", "oracle"):
        params = mod.Params.paper() if preset == "paper" else mod.Params.oracle(ds.truth)
        traj = mod.track(
            _arm(ds, cal, run, camera=method == "m4", oracle=preset == "oracle"), params
        )
        E = _wrist_error(ds, run, traj)
        out[preset] = E
        print(f"{method} {preset} {run}: E = {E:.2f} mm")
        assert math.isfinite(E) and np.isfinite(traj.wrist_mm).all()
        assert not traj.diagnostics["diverged"].any()
        assert E < BOUNDS[(method, preset)], (method, preset, run, E)
