"""Tests of imututorial.io.results on the authors' stored results (model_res_290715_1314.mat).

Cross-checked against the exports in ../shared/data (digest §5.5) and against the raw HDF5
datasets the reader does not use (``alig.pos_nob``, ``alig.ref``, ``alig.RotMatExp``).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import pytest

from imututorial.errors import ConfigurationError, DataFormatError, DataNotFoundError
from imututorial.io import recording
from imututorial.io.paper import RUNS
from imututorial.io.results import STORED_METHODS, StoredResults, read_stored_results

N = 1601
NPIDXS = [1, 272, 394, 529, 661, 779, 906, 1034, 1147, 1271, 1601]
VICON_OBJECTS = list(recording.VICON_OBJECTS)  # the real files' order
#: CSV prefix of each method in L_EF_wrist_trajectories.csv
CSV_PREFIX = {"5": "method5", "4": "method4"}
H5_BASE = {"5": "resdata2/pep/Pep_or", "4": "resdata2/Bleser/or"}


@pytest.fixture(scope="module")
def trajectories(shared_csv) -> pd.DataFrame:
    return pd.read_csv(shared_csv("L_EF_wrist_trajectories.csv"))


@pytest.fixture(scope="module")
def clusters(shared_csv) -> pd.DataFrame:
    return pd.read_csv(shared_csv("L_EF_vicon_clusters.csv"))


def _tol(decimals: int) -> float:
    """Half a unit of the last printed digit (plus float noise)."""
    return 0.5 * 10.0**-decimals + 1e-9


def test_both_methods_and_shapes(stored_results: StoredResults) -> None:
    r = stored_results
    assert r.run is RUNS["L_EF"]
    assert r.n_samples == N
    assert list(r.methods) == ["4", "5"]
    assert {k: m.code_id for k, m in r.methods.items()} == dict(STORED_METHODS)
    for m in r.methods.values():
        assert m.wrist_mm.shape == (N, 3)
        assert m.elbow_mm.shape == (N, 3)
        assert m.stored_aligned_mm.shape == (N, 3)
        assert m.stored_errors_mm.shape == (1552,)
        assert m.stored_period_E_mm.shape == (10,)
    m5, m4 = r.methods["5"], r.methods["4"]
    assert m5.joint_angles is not None and m5.joint_angles.shape == (N, 5)
    assert m5.wrist_cov_mm2 is not None and m5.wrist_cov_mm2.shape == (N, 3, 3)
    assert m4.joint_angles is None
    assert m4.wrist_cov_mm2 is None
    # a covariance: symmetric, positive semi-definite (after the UKF's first steps)
    cov = m5.wrist_cov_mm2
    np.testing.assert_allclose(cov, np.swapaxes(cov, 1, 2), rtol=1e-6, atol=1e-6)
    assert np.linalg.eigvalsh(cov[50:]).min() > -1e-6


def test_index_vectors(stored_results: StoredResults) -> None:
    for m in stored_results.methods.values():
        np.testing.assert_array_equal(m.compidxs, np.arange(49, 1601))  # 0-based 49..1600
        assert m.compidxs.size == 1552
        np.testing.assert_array_equal(m.npidxs, NPIDXS)  # MATLAB 1-based
        assert tuple(m.npidxs) == RUNS["L_EF"].npidxs
        np.testing.assert_array_equal(m.compidxs, RUNS["L_EF"].window("compidxs"))


def test_stored_indices(stored_results: StoredResults) -> None:
    m5, m4 = stored_results.methods["5"], stored_results.methods["4"]
    assert m5.stored_E_mm == pytest.approx(89.2565, abs=1e-4)
    assert m4.stored_E_mm == pytest.approx(75.7188, abs=1e-4)
    assert m5.stored_errors_mm.mean() == pytest.approx(m5.stored_E_mm, rel=1e-12)
    # period 0 of the stored per-period errors (digest §5.2)
    assert m5.stored_period_E_mm[0] == pytest.approx(118.6, abs=0.05)
    assert m4.stored_period_E_mm[0] == pytest.approx(53.7, abs=0.05)


def test_vicon_objects_in_matlab_field_order(stored_results: StoredResults) -> None:
    """The v7.3 reader keeps MATLAB's field order (attribute MATLAB_fields), not HDF5's."""
    assert list(stored_results.vicon) == VICON_OBJECTS
    for c in stored_results.vicon.values():
        assert c.n_samples == N
    assert stored_results.vicon["L_lower_arm"].valid.all()


def test_wrist_trajectories_csv(stored_results: StoredResults, trajectories: pd.DataFrame) -> None:
    t = trajectories
    assert len(t) == N
    np.testing.assert_array_equal(t["sample_matlab"], np.arange(1, N + 1))
    np.testing.assert_array_equal(
        np.flatnonzero(t["in_compidxs"].to_numpy()), stored_results.methods["5"].compidxs
    )
    tol = _tol(4)  # the CSV has 4 decimals
    ref = stored_results.reference_wrist_mm
    for i, ax in enumerate("xyz"):
        np.testing.assert_allclose(ref[:, i], t[f"vicon_LLA_{ax}_mm"], rtol=0, atol=tol)
        rel = ref[:, i] - ref[:70, i].mean()  # minus the Vicon N-pose (samples 1-70)
        np.testing.assert_allclose(rel, t[f"vicon_rel_{ax}_mm"], rtol=0, atol=tol)
    for label, prefix in CSV_PREFIX.items():
        m = stored_results.methods[label]
        for i, ax in enumerate("xyz"):
            for arr, what in (
                (m.wrist_mm, "wrist_raw"),
                (m.elbow_mm, "elbow_raw"),
                (m.stored_aligned_mm, "wrist_aligned"),
            ):
                col = f"{prefix}_{what}_{ax}_mm"
                np.testing.assert_allclose(arr[:, i], t[col], rtol=0, atol=tol, err_msg=col)
    q = stored_results.methods["5"].joint_angles
    for j in range(5):
        np.testing.assert_allclose(q[:, j], t[f"method5_q{j + 1}_rad"], rtol=0, atol=tol)
    # real values, not zeros: the first flexions lift the wrist by 30 cm
    assert np.ptp(t["vicon_rel_z_mm"]) > 300


def test_vicon_clusters_csv(stored_results: StoredResults, clusters: pd.DataFrame) -> None:
    assert len(clusters) == N
    columns = ["valid", "x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz"]
    assert len(clusters.columns) == 1 + 11 * 8
    tol = _tol(5)  # the CSV has 5 decimals
    for name in VICON_OBJECTS:
        c = stored_results.vicon[name]
        np.testing.assert_array_equal(c.valid, clusters[f"{name}_valid"].to_numpy() == 1)
        for i, col in enumerate(columns[1:4]):
            np.testing.assert_allclose(
                c.position_mm[:, i], clusters[f"{name}_{col}"], rtol=0, atol=tol, err_msg=name
            )
        # the reader normalises valid quaternions (norm error < 1e-3) and sets invalid ones
        # to the identity; compare the valid rows
        for i, col in enumerate(columns[4:]):
            stored = clusters[f"{name}_{col}"].to_numpy()[c.valid]
            np.testing.assert_allclose(c.q_wb[c.valid, i], stored, rtol=0, atol=2e-5, err_msg=name)
    # every object is tracked throughout the run except Pelvis_vic (47 of 1601 rows)
    assert stored_results.vicon["Pelvis_vic"].valid.sum() == 47
    assert all(stored_results.vicon[n].valid.all() for n in VICON_OBJECTS[:10])


def test_stored_aligned_wrist_equals_ours(stored_results: StoredResults, reproduced) -> None:
    for label, m in stored_results.methods.items():
        ours = reproduced[label]
        assert np.abs(ours.aligned_mm - m.stored_aligned_mm).max() < 1e-3  # mm
        assert np.abs(ours.evaluation.errors - m.stored_errors_mm).max() < 1e-3
        np.testing.assert_allclose(
            ours.evaluation.periods["E"], m.stored_period_E_mm, rtol=0, atol=1e-4
        )
        assert ours.evaluation.E == pytest.approx(m.stored_E_mm, abs=1e-5)


def test_model_npose_window_is_the_authors(results_path: Path, stored_results) -> None:
    """``alig.pos_nob`` = wrist − mean(samples 271..273), the model N-pose of paper.RUNS."""
    lo, hi = RUNS["L_EF"].model_npose
    assert (lo, hi) == (271, 273)
    window = RUNS["L_EF"].window("model_npose")
    np.testing.assert_array_equal(window, [270, 271, 272])
    with h5py.File(results_path, "r") as f:
        for label, base in H5_BASE.items():
            pos_nob = f[f"{base}/alig/pos_nob"][()].T  # h5py is MATLAB transposed
            ref = f[f"{base}/alig/ref"][()].T
            wrist = stored_results.methods[label].wrist_mm
            assert pos_nob.shape == (N, 3)
            np.testing.assert_allclose(
                pos_nob, wrist - wrist[270:273].mean(axis=0), rtol=0, atol=1e-9
            )
            np.testing.assert_allclose(
                pos_nob, wrist - wrist[window].mean(axis=0), rtol=0, atol=1e-9
            )
            # the Vicon N-pose window (1..70) would not give it (M5 is still converging)
            assert np.abs(pos_nob - (wrist - wrist[:70].mean(axis=0))).max() > 30.0
            # alig.ref = whole Vicon row minus its mean over rows 1..70 (valid column -> 0)
            vic = stored_results.reference_wrist_mm
            np.testing.assert_allclose(ref[:, 1:4], vic - vic[:70].mean(axis=0), atol=1e-9)
            np.testing.assert_array_equal(ref[:, 0], 0.0)


def test_our_rotation_matches_stored_exp_map_fit(results_path: Path, reproduced) -> None:
    """The SVD rotation equals the authors' fminunc exp-map solution to < 1e-3 degrees."""
    with h5py.File(results_path, "r") as f:
        for label, base in H5_BASE.items():
            stored = f[f"{base}/alig/RotMatExp"][()].T
            e_exp = float(f[f"{base}/alig/eExp"][()].squeeze())
            ours = reproduced[label].alignment
            cos = (np.trace(stored.T @ ours.rotation) - 1) / 2
            assert np.degrees(np.arccos(min(cos, 1.0))) < 1e-3
            assert ours.proper
            assert ours.residual_rms == pytest.approx(e_exp, rel=1e-8)
    # Bleser: fmincon was stuck at 4320.7 vs the exp-map 3493.2 (digest §4.2)
    assert reproduced["4"].alignment.residual_rms == pytest.approx(3493.15, abs=0.01)


# --------------------------------------------------------------------------------------------
# bad input


def test_results_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "model_res_290715_1314.mat"
    with pytest.raises(DataNotFoundError) as exc:
        read_stored_results(path)
    assert str(path) in str(exc.value)


def test_results_not_a_results_file(tmp_path: Path, ups1_path: Path) -> None:
    """A valid .mat file of another layout names the first missing field."""
    with pytest.raises(DataFormatError) as exc:
        read_stored_results(ups1_path)
    assert exc.value.field == "resdata2"
    assert str(ups1_path) in str(exc.value) and "'resdata2'" in str(exc.value)


def _modified_copy(tmp_path: Path, results_path: Path, edit) -> Path:
    path = tmp_path / "model_res_modified.mat"
    shutil.copyfile(results_path, path)
    with h5py.File(path, "r+") as f:
        edit(f)
    return path


def test_results_wrist_reference_never_valid(tmp_path: Path, results_path: Path) -> None:
    def zero_valid(f: h5py.File) -> None:
        ds = f["resdata2/ref/vic/L_lower_arm"]
        assert ds.shape == (8, N)
        ds[0, :] = 0.0  # MATLAB column 1 = valid

    path = _modified_copy(tmp_path, results_path, zero_valid)
    with pytest.raises(DataFormatError) as exc:
        read_stored_results(path)
    assert exc.value.field == "resdata2.ref.vic.L_lower_arm"
    assert str(path) in str(exc.value) and "'resdata2.ref.vic.L_lower_arm'" in str(exc.value)
    assert "all rows are invalid" in str(exc.value)


def test_results_nan_in_wrist(tmp_path: Path, results_path: Path) -> None:
    def nan_wrist(f: h5py.File) -> None:
        ds = f["resdata2/pep/Pep_or/pos/Lwrist"]
        ds[100, 1] = np.nan

    path = _modified_copy(tmp_path, results_path, nan_wrist)
    with pytest.raises(DataFormatError) as exc:
        read_stored_results(path)
    assert exc.value.field == "resdata2.pep.Pep_or.pos.Lwrist"
    assert "NaN" in str(exc.value) and str(path) in str(exc.value)


def test_results_method_missing(tmp_path: Path, results_path: Path) -> None:
    path = _modified_copy(tmp_path, results_path, lambda f: f.__delitem__("resdata2/Bleser"))
    with pytest.raises(DataFormatError) as exc:
        read_stored_results(path)
    assert exc.value.field == "resdata2.Bleser"
    assert str(path) in str(exc.value)


def test_results_truncated(tmp_path: Path, results_path: Path) -> None:
    data = results_path.read_bytes()
    path = tmp_path / "model_res_half.mat"
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DataFormatError) as exc:
        read_stored_results(path)
    assert exc.value.field is None
    assert str(path) in str(exc.value) and "truncated or corrupt" in str(exc.value)


def test_results_unknown_run(results_path: Path) -> None:
    with pytest.raises(ConfigurationError, match=r"unknown run 'L_XX'.*L_EF, L_SA, L_SF"):
        read_stored_results(results_path, run="L_XX")
