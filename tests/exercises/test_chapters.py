"""The exercise checks of the data and twin chapters accept right answers and explain wrong
ones (expected answers computed here with the library). The method checks are tested in
tests/exercises/test_methods.py."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from imututorial import conventions, exercises, twin
from imututorial.exercises import chapters
from imututorial.io import datasets
from imututorial.rotations import quaternion
from tests.conftest import ROOT
from tests.exercises.judge import judged

#: The checks this file judges (tests.exercises.judge): it computes their answers.
JUDGED = (
    "check_alignment_modes",
    "check_cluster_distance",
    "check_disturbed_units",
    "check_fast_cycles",
    "check_gyro_bias_drift",
    "check_lag_error",
    "check_npose_sweep",
    "check_vicon_lag_error",
    "check_vicon_xyzw_angles",
)
test_judge_right, test_judge_wrong, test_judge_branches = judged(JUDGED)

DATA = ROOT.parent / "shared" / "data"

CHAPTER_CHECKS = tuple(n for n in chapters.__all__ if n.startswith("check_"))


def _need(name: str) -> Path:
    path = datasets.find(name)
    if path is None and (DATA / name).is_file():
        path = DATA / name
    if path is None:
        pytest.skip(f"{name} is not available (imututorial fetch {name}, or put it in {DATA})")
    return path


@pytest.fixture(scope="module")
def results():
    from imututorial.io.results import read_stored_results

    _need(chapters.RESULTS_FILE)
    if chapters._results() is None:
        pytest.skip(f"{chapters.RESULTS_FILE} is not found by datasets.find")
    return read_stored_results(datasets.find(chapters.RESULTS_FILE))


def test_registered():
    assert len(CHAPTER_CHECKS) == 20
    assert set(CHAPTER_CHECKS) <= set(exercises.available())
    assert not hasattr(exercises, "own_error")  # the answer generator is private


# ------------------------------------------------------------------------------ conventions
def test_vicon_xyzw_angles():
    from imututorial.io.recording import read_session

    _need(chapters.UPS1_FILE)
    if chapters._ups1() is None:
        pytest.skip("UpS1.mat is not found by datasets.find")
    session = read_session(datasets.find(chapters.UPS1_FILE))
    right, misread = {}, {}
    for name, cl in session.vicon.items():
        q = quaternion.normalize(cl.q_wb.mean(axis=0))
        right[name] = np.degrees(quaternion.angle_between(q, quaternion.identity()))
        misread[name] = np.degrees(
            quaternion.angle_between(conventions.wxyz_from_xyzw(q), quaternion.identity())
        )
    assert exercises.check_vicon_xyzw_angles(misread).ok
    fb = exercises.check_vicon_xyzw_angles(right)
    assert not fb.ok and "right order" in fb.message
    fb = exercises.check_vicon_xyzw_angles({k: np.radians(v) for k, v in misread.items()})
    assert not fb.ok and "radians" in fb.message
    assert "missing" in exercises.check_vicon_xyzw_angles({}).message


# ---------------------------------------------------------------------------- paper numbers
def test_alignment_modes(results):
    from imututorial.evaluation.experiment import reproduce_stored

    ep = reproduce_stored(results, mode="proper")["4"].evaluation.E
    ei = reproduce_stored(results, mode="improper")["4"].evaluation.E
    assert exercises.check_alignment_modes(ep, ei).ok
    if abs(ep - ei) > 0.01:
        assert "swapped" in exercises.check_alignment_modes(ei, ep).message
    assert "metres" in exercises.check_alignment_modes(ep / 1000, ei).message
    assert not exercises.check_alignment_modes(ep + 5, ei).ok
    assert not exercises.check_alignment_modes("x", ei).ok


def test_fast_cycles(results):
    from imututorial.evaluation.experiment import reproduce_stored
    from imututorial.evaluation.metrics import cycle_windows, evaluate

    ev = reproduce_stored(results)["5"]
    run = results.run
    win = cycle_windows(run.npidxs, run.compidxs[0])
    fast = evaluate(ev.reference_mm, ev.aligned_mm, samples=ev.samples[np.concatenate(win[8:10])])
    assert exercises.check_fast_cycles(fast.E, fast.C).ok
    off = evaluate(ev.reference_mm, ev.aligned_mm, samples=ev.samples[np.concatenate(win[7:9])])
    assert "period 0" in exercises.check_fast_cycles(off.E, off.C).message
    fb = exercises.check_fast_cycles(ev.evaluation.E, ev.evaluation.C)
    assert not fb.ok and "whole run" in fb.message
    assert not exercises.check_fast_cycles(fast.E, fast.C - 0.1).ok


def test_cluster_distance(results):
    v = results.vicon
    diff = v["L_upper_arm"].position_mm - v["L_lower_arm"].position_mm
    d = np.linalg.norm(diff, axis=1)
    assert exercises.check_cluster_distance(d).ok
    assert "metres" in exercises.check_cluster_distance(d / 1000).message
    assert "norm" in exercises.check_cluster_distance(diff).message
    assert not exercises.check_cluster_distance(d + 10).ok
    assert not exercises.check_cluster_distance(d[:-1]).ok


def test_npose_sweep(results):
    from imututorial.evaluation.experiment import evaluate_wrist

    m5 = results.methods["5"]

    def sweep(offset):
        return [
            evaluate_wrist(
                "5",
                m5.wrist_mm,
                results.reference_wrist_mm,
                dataclasses.replace(results.run, model_npose=(s + offset, s + offset + 2)),
            ).evaluation.E
            for s in range(0, 400, 50)
        ]

    assert exercises.check_npose_sweep(sweep(1)).ok
    zero_based = sweep(0)
    fb = exercises.check_npose_sweep(zero_based)
    assert not fb.ok
    if not np.allclose(zero_based, sweep(1), atol=0.01):
        assert "1-based" in fb.message
    assert not exercises.check_npose_sweep(sweep(1)[:-1]).ok


def test_missing_data_message(monkeypatch):
    monkeypatch.setattr(chapters, "_results", lambda: None)
    fb = exercises.check_alignment_modes(1.0, 2.0)
    assert not fb.ok and "imututorial fetch" in fb.message


# --------------------------------------------------------------------- recordings and twin
def test_gyro_bias_drift():
    from imututorial.io.recording import IMU_COLUMNS

    nf = twin.TwinConfig.noise_free()
    cfg = nf.replace(
        imu=dataclasses.replace(nf.imu, gyro_bias=twin.ImuErrors().gyro_bias),
        motion=dataclasses.replace(nf.motion, runs=("L_EF",)),
    )
    s = twin.simulate(cfg)
    rows = s.segments["L_EF"] - 1
    q_true = s.truth["units/L_lower_arm/q_ws"][rows]
    q = quaternion.integrate_sequence(
        q_true[0], s.imu["L_lower_arm"][rows, IMU_COLUMNS["gyro"]], 0.01
    )
    err = np.degrees(quaternion.angle_between(q, q_true))
    assert exercises.check_gyro_bias_drift(err[-1]).ok
    assert "radians" in exercises.check_gyro_bias_drift(np.radians(err[-1])).message
    assert not exercises.check_gyro_bias_drift(err[-1] * 2).ok


def test_disturbed_units():
    cfg = twin.TwinConfig(seed=7)
    dist = twin.MagneticDisturbance()
    s = twin.simulate(cfg)
    near = []
    for unit in s.imu:
        d = np.linalg.norm(s.truth[f"units/{unit}/position_m"] - np.asarray(dist.center), axis=1)
        weight = np.clip(1 - (d / dist.radius) ** 2, 0, None) ** 2  # the twin's fall-off
        if weight.max() * np.linalg.norm(dist.vector) > 1.0:  # adds more than 1 unit
            near.append(unit)
    assert near
    assert exercises.check_disturbed_units(near).ok
    assert "also pass" in exercises.check_disturbed_units(near[1:]).message
    far = next(u for u in s.imu if u not in near)
    assert "never" in exercises.check_disturbed_units([*near, far]).message


def test_vicon_lag_error():
    from imututorial.io.recording import VICON_COLUMNS

    nf = twin.TwinConfig.noise_free()
    cfg = nf.replace(motion=dataclasses.replace(nf.motion, runs=("L_EF",)))
    a = twin.simulate(cfg)
    b = twin.simulate(cfg.replace(vicon=dataclasses.replace(cfg.vicon, lag_samples=3)))
    rows = a.segments["L_EF"] - 1
    cols = VICON_COLUMNS["position_mm"]
    d = np.linalg.norm(
        a.vicon["L_lower_arm"][rows, cols] - b.vicon["L_lower_arm"][rows, cols], axis=1
    )
    assert exercises.check_vicon_lag_error(d.mean()).ok
    assert "metres" in exercises.check_vicon_lag_error(d.mean() / 1000).message
    assert "maximum" in exercises.check_vicon_lag_error(d.max()).message
    assert not exercises.check_vicon_lag_error(0.0).ok
