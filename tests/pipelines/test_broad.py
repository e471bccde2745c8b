"""BROAD: error metrics, reader, peers' frames, registry and benchmark runner."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io

from imututorial.errors import ConfigurationError, DataFormatError, DataNotFoundError
from imututorial.io import datasets
from imututorial.pipelines import broad
from imututorial.rotations import quaternion as quat
from tests.conftest import ROOT

#: BROAD through the one look-up (the cache first, then the reference copy beside the checkout);
#: these tests read trial 01 as MATLAB and trial 02 as HDF5, as the reference copy holds them.
BROAD_ROOT = datasets.find("broad", trials=[1, 2]) or Path("BROAD-not-available")
HDF5_TRIAL = BROAD_ROOT / "data_hdf5" / "02_undisturbed_slow_rotation_B.hdf5"
MAT_TRIAL = BROAD_ROOT / "data_mat" / "01_undisturbed_slow_rotation_A.mat"
BENCH = ROOT / "benchmarks" / "bench_broad.py"

needs_broad = pytest.mark.skipif(
    not (HDF5_TRIAL.is_file() and MAT_TRIAL.is_file()),
    reason="BROAD trials 01 (MAT) and 02 (HDF5) not available: "
    + datasets.explain_missing("broad", trials=[1, 2]),
)


def q_axis(axis: str, deg: float) -> np.ndarray:
    half = math.radians(deg) / 2
    q = np.zeros(4)
    q[0] = math.cos(half)
    q["xyz".index(axis) + 1] = math.sin(half)
    return q


def random_unit(n: int, seed: int = 0) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def deg(errors):
    return [np.degrees(e) for e in errors]


# ---------------------------------------------------------------- error formulas


def test_pure_heading_error():
    q_opt = random_unit(50)
    q_est = quat.multiply(q_axis("z", 10.0), q_opt)  # earth-frame rotation about up
    total, heading, incl = deg(broad.orientation_errors(q_est, q_opt))
    np.testing.assert_allclose(heading, 10.0, atol=1e-9)
    np.testing.assert_allclose(total, 10.0, atol=1e-9)
    np.testing.assert_allclose(incl, 0.0, atol=1e-5)  # acos near 1: ~1e-6° rounding


@pytest.mark.parametrize("axis", ["x", "y"])
def test_pure_tilt_error(axis):
    q_opt = random_unit(50, seed=1)
    q_est = quat.multiply(q_axis(axis, 7.0), q_opt)
    total, heading, incl = deg(broad.orientation_errors(q_est, q_opt))
    np.testing.assert_allclose(incl, 7.0, atol=1e-9)
    np.testing.assert_allclose(total, 7.0, atol=1e-9)
    np.testing.assert_allclose(heading, 0.0, atol=1e-5)


def test_heading_then_tilt_separates():
    q_opt = random_unit(20, seed=2)
    q_err = quat.multiply(q_axis("z", 30.0), q_axis("x", 12.0))
    total, heading, incl = deg(broad.orientation_errors(quat.multiply(q_err, q_opt), q_opt))
    np.testing.assert_allclose(heading, 30.0, atol=1e-9)
    np.testing.assert_allclose(incl, 12.0, atol=1e-9)
    assert np.all(total > 30.0)


def test_identity_and_sign_flip_give_zero():
    q = random_unit(30, seed=3)
    for q_est in (q, -q):
        for e in broad.orientation_errors(q_est, q):
            np.testing.assert_allclose(e, 0.0, atol=2e-7)  # acos near 1 loses ~1e-8 rad


def test_nan_rows_propagate_quietly():
    q = random_unit(4, seed=4)
    q_opt = q.copy()
    q_opt[1] = np.nan
    with np.errstate(all="raise"):
        errors = broad.orientation_errors(q, q_opt)
    for e in errors:
        assert np.isnan(e[1]) and np.isfinite(e[[0, 2, 3]]).all()


def test_shape_errors():
    with pytest.raises(ValueError, match="shape"):
        broad.orientation_errors(np.ones((3, 4)), np.ones((4, 4)))
    with pytest.raises(ValueError, match=r"\(n, 4\)"):
        broad.orientation_errors(np.ones((3, 3)), np.ones((3, 3)))


def synthetic_trial(n: int = 10) -> broad.BroadTrial:
    rng = np.random.default_rng(5)
    acc = np.tile([0.0, 0.0, 9.81], (n, 1))
    return broad.BroadTrial(
        name="99_synthetic",
        number=99,
        gyr=rng.normal(scale=0.01, size=(n, 3)),
        acc=acc,
        mag=np.tile([0.0, 20.0, -40.0], (n, 1)),
        opt_quat=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
        opt_pos=np.zeros((n, 3)),
        movement=np.zeros(n, dtype=bool),
        rate_hz=100.0,
    )


def test_trial_rmse_mask_and_nan_rows():
    trial = synthetic_trial(10)
    movement = np.zeros(10, dtype=bool)
    movement[2:8] = True
    opt = trial.opt_quat.copy()
    opt[5] = np.nan  # occluded inside the movement phase: skipped
    trial = dataclasses.replace(trial, opt_quat=opt, movement=movement)
    q_est = np.tile(q_axis("z", 90.0), (10, 1))  # outside movement: 90° (must not count)
    q_est[[2, 3, 4]] = q_axis("z", 3.0)
    q_est[[6, 7]] = q_axis("x", 4.0)
    q_est[5] = q_axis("y", 170.0)
    r = broad.trial_rmse(q_est, trial)
    assert r["n_scored"] == 5
    assert r["heading_deg"] == pytest.approx(math.sqrt(3 * 9 / 5), abs=1e-6)
    assert r["inclination_deg"] == pytest.approx(math.sqrt(2 * 16 / 5), abs=1e-6)
    assert r["total_deg"] == pytest.approx(math.sqrt((3 * 9 + 2 * 16) / 5), abs=1e-6)


def test_trial_rmse_rejects_bad_input():
    trial = synthetic_trial(10)
    with pytest.raises(ValueError, match="no movement sample"):
        broad.trial_rmse(trial.opt_quat, trial)
    with pytest.raises(ValueError, match="expected shape"):
        broad.trial_rmse(np.ones((9, 4)), trial)


def test_trial_is_frozen_and_sliceable():
    trial = synthetic_trial(10)
    assert trial.dt == pytest.approx(0.01)
    head = trial.head(4)
    assert head.n_samples == 4 and head.movement.shape == (4,) and head.name == trial.name
    with pytest.raises(AttributeError):
        trial.rate_hz = 1.0  # type: ignore[misc]


# ---------------------------------------------------------------- reader (synthetic files)


def fields(n: int = 20) -> dict[str, np.ndarray]:
    t = synthetic_trial(n)
    movement = np.zeros(n, dtype=bool)
    movement[5:] = True
    return {
        "imu_gyr": t.gyr,
        "imu_acc": t.acc,
        "imu_mag": t.mag,
        "opt_quat": t.opt_quat,
        "opt_pos": t.opt_pos,
        "movement": movement,
    }


def write_h5(path: Path, data: dict, rate=broad.BROAD_RATE_HZ) -> Path:
    with h5py.File(path, "w") as fh:
        for k, v in data.items():
            fh[k] = v
        if rate is not None:
            fh.attrs["sampling_rate"] = rate
    return path


def write_mat(path: Path, data: dict, rate=broad.BROAD_RATE_HZ) -> Path:
    d = dict(data)
    d["movement"] = np.asarray(d["movement"]).astype(np.uint8).reshape(-1, 1)
    if rate is not None:
        d["sampling_rate"] = np.array([[rate]])
    scipy.io.savemat(path, d)
    return path


@pytest.mark.parametrize("writer", [write_h5, write_mat])
def test_synthetic_roundtrip(tmp_path, writer):
    ext = ".hdf5" if writer is write_h5 else ".mat"
    path = writer(tmp_path / f"07_synthetic{ext}", fields())
    t = broad.read_trial(path)
    assert (t.name, t.number, t.n_samples) == ("07_synthetic", 7, 20)
    assert t.movement.dtype == bool and t.movement.shape == (20,) and t.movement.sum() == 15
    assert t.rate_hz == pytest.approx(285.714, abs=1e-3)
    assert not t.gyr.flags.writeable


@pytest.mark.parametrize(
    ("change", "field", "match"),
    [
        (lambda d: d.pop("imu_mag"), "imu_mag", "missing"),
        (lambda d: d.update(imu_acc=np.ones((19, 3))), "imu_acc", "shape"),
        (lambda d: d.update(opt_quat=np.ones((20, 3))), "opt_quat", "shape"),
        (lambda d: d.update(opt_quat=np.full((20, 4), 0.9)), "opt_quat", "unit"),
        (lambda d: d.update(imu_gyr=np.full((20, 3), np.nan)), "imu_gyr", "NaN"),
        (lambda d: d.update(movement=np.full(20, 2)), "movement", "boolean"),
        (lambda d: d.update(movement=np.ones(7, dtype=bool)), "movement", "shape"),
    ],
)
@pytest.mark.parametrize("writer", [write_h5, write_mat])
def test_bad_fields(tmp_path, writer, change, field, match):
    data = fields()
    change(data)
    ext = ".hdf5" if writer is write_h5 else ".mat"
    path = writer(tmp_path / f"01_bad{ext}", data)
    with pytest.raises(DataFormatError, match=match) as info:
        broad.read_trial(path)
    assert info.value.field == field and info.value.path == path


@pytest.mark.parametrize("writer", [write_h5, write_mat])
@pytest.mark.parametrize("rate", [None, -1.0])
def test_bad_rate(tmp_path, writer, rate):
    ext = ".hdf5" if writer is write_h5 else ".mat"
    path = writer(tmp_path / f"01_bad{ext}", fields(), rate=rate)
    with pytest.raises(DataFormatError) as info:
        broad.read_trial(path)
    assert info.value.field == "sampling_rate"


@pytest.mark.parametrize("name", ["x.hdf5", "x.mat", "x.csv"])
def test_not_a_trial_file(tmp_path, name):
    path = tmp_path / name
    path.write_text("not a trial\n")
    with pytest.raises(DataFormatError) as info:
        broad.read_trial(path)
    assert info.value.field is None


def test_missing_file(tmp_path):
    with pytest.raises(DataNotFoundError):
        broad.read_trial(tmp_path / "nope.hdf5")
    with pytest.raises(DataNotFoundError):
        broad.list_trials(tmp_path)


# ---------------------------------------------------------------- runner on a tiny fake root


@pytest.fixture
def fake_root(tmp_path):
    (tmp_path / "data_hdf5").mkdir()
    (tmp_path / "data_mat").mkdir()
    write_h5(tmp_path / "data_hdf5" / "01_fake_rotation.hdf5", fields())
    write_mat(tmp_path / "data_mat" / "02_fake_magnet.mat", fields())
    doc = {
        "trials": {
            "01_fake_rotation": {"groups": ["all_trials", "undisturbed", "rotation"]},
            "02_fake_magnet": {"groups": ["all_trials", "disturbed", "attached_magnet"]},
            "03_fake_missing": {"groups": ["all_trials", "disturbed"]},
        }
    }
    (tmp_path / "data_hdf5" / "trials.json").write_text(json.dumps(doc))
    return tmp_path


def _oracle(trial, params):
    q = trial.opt_quat.copy()
    q[np.isnan(q).any(axis=1)] = [1.0, 0.0, 0.0, 0.0]
    return q


def _yawed(trial, params):
    return quat.multiply(q_axis("z", params.get("deg", 10.0)), _oracle(trial, params))


def test_run_benchmark_and_group_table(fake_root):
    assert [p.stem for p in broad.list_trials(fake_root)] == ["01_fake_rotation", "02_fake_magnet"]
    assert broad.trial_groups(fake_root)["03_fake_missing"] == ("all_trials", "disturbed")
    df = broad.run_benchmark(
        fake_root,
        {"oracle": _oracle, "yawed": _yawed},
        {"yawed": {"deg": 6.0}},
        progress=False,
    )
    assert len(df) == 4
    assert set(df.columns) >= {
        "estimator",
        "trial",
        "groups",
        "total_deg",
        "heading_deg",
        "inclination_deg",
        "runtime_s",
    }
    yawed = df[df["estimator"] == "yawed"]
    np.testing.assert_allclose(yawed["heading_deg"], 6.0, atol=1e-6)
    np.testing.assert_allclose(df[df["estimator"] == "oracle"]["total_deg"], 0.0, atol=1e-5)
    table = broad.group_table(df)
    oracle = table[table["estimator"] == "yawed"].set_index("group")
    assert list(oracle.index) == [
        broad.ALL_AVAILABLE,
        "undisturbed",
        "rotation",
        "disturbed",
        "attached_magnet",
    ]
    assert oracle.loc[broad.ALL_AVAILABLE, "n_trials"] == 2
    assert oracle.loc["disturbed", "heading_deg"] == pytest.approx(6.0, abs=1e-6)
    sub = broad.run_benchmark(fake_root, {"oracle": _oracle}, trials=[2], progress=False)
    assert list(sub["trial"]) == ["02_fake_magnet"]
    with pytest.raises(DataNotFoundError):
        broad.run_benchmark(fake_root, {"oracle": _oracle}, trials=[5], progress=False)
    with pytest.raises(ConfigurationError):
        broad.run_benchmark(fake_root, {"oracle": _oracle}, {"other": {}}, progress=False)


# ---------------------------------------------------------------- registry


def test_registry_hook():
    assert isinstance(broad.ESTIMATORS, dict) and broad.ESTIMATORS is not broad.PEERS
    assert set(broad.PEERS) == {"vqf", "fusion (revised Madgwick)", "madgwick (ahrs)"}
    assert set(broad.PEERS) <= set(broad.ESTIMATORS)
    try:
        assert broad.register_estimator("test-oracle", _oracle) is _oracle
        assert broad.ESTIMATORS["test-oracle"] is _oracle
        with pytest.raises(ConfigurationError, match="twice"):
            broad.register_estimator("test-oracle", _yawed)
        assert list(broad.resolve_estimators(["test-or"])) == ["test-oracle"]
    finally:
        broad.ESTIMATORS.pop("test-oracle", None)
    assert list(broad.resolve_estimators(["fusion"])) == ["fusion (revised Madgwick)"]
    with pytest.raises(ConfigurationError, match="matches none"):
        broad.resolve_estimators(["kalman"])
    with pytest.raises(ConfigurationError, match="unknown parameter"):
        broad.PEERS["madgwick (ahrs)"](synthetic_trial(), {"gain": 1.0})


# ---------------------------------------------------------------- the real dataset


@pytest.fixture(scope="module")
def trial02():
    return broad.read_trial(HDF5_TRIAL)


@needs_broad
def test_read_hdf5_trial(trial02):
    t = trial02
    assert (t.name, t.number) == ("02_undisturbed_slow_rotation_B", 2)
    n = t.n_samples
    assert n == 53240
    assert t.gyr.shape == t.acc.shape == t.mag.shape == t.opt_pos.shape == (n, 3)
    assert t.opt_quat.shape == (n, 4) and t.movement.shape == (n,) and t.movement.dtype == bool
    assert t.rate_hz == pytest.approx(285.714, abs=1e-3)
    assert t.dt == pytest.approx(0.0035)
    rest = slice(0, int(t.rate_hz))  # the first second is at rest (movement starts at ~40 s)
    assert not t.movement[rest].any()
    assert np.linalg.norm(t.acc[rest], axis=1).mean() == pytest.approx(9.81, abs=0.1)
    assert np.abs(t.gyr[rest]).max() < 0.1  # rad/s, not deg/s
    assert 20 < np.linalg.norm(t.mag[rest], axis=1).mean() < 80  # µT
    nan_rows = np.isnan(t.opt_quat).any(axis=1)
    assert 0 < nan_rows.sum() < n // 10
    np.testing.assert_allclose(np.linalg.norm(t.opt_quat[~nan_rows], axis=1), 1.0, atol=1e-9)


@needs_broad
def test_read_mat_trial():
    t = broad.read_trial(MAT_TRIAL)
    assert (t.name, t.number, t.n_samples) == ("01_undisturbed_slow_rotation_A", 1, 56940)
    assert t.movement.dtype == bool and t.movement.shape == (t.n_samples,)
    assert 0 < t.movement.sum() < t.n_samples
    assert t.rate_hz == pytest.approx(285.714, abs=1e-3)
    assert t.opt_quat.shape == (t.n_samples, 4) and t.gyr.dtype == np.float64
    assert np.linalg.norm(t.acc[:200], axis=1).mean() == pytest.approx(9.81, abs=0.1)


@needs_broad
def test_dataset_listing():
    files = broad.list_trials(BROAD_ROOT)
    # the reference copy (and a cache filled from it) holds 30 of the 39 trials; a reader's
    # cache may hold other subsets, whose published results must then match them
    n = len(files)
    assert n >= 2 and len({p.stem[:2] for p in files}) == n
    assert {p.suffix for p in files} == {".hdf5", ".mat"}
    assert [int(p.stem[:2]) for p in files] == sorted(int(p.stem[:2]) for p in files)
    groups = broad.trial_groups(BROAD_ROOT)
    assert len(groups) == 39 and "rotation" in groups["02_undisturbed_slow_rotation_B"]
    published = broad.published_results(BROAD_ROOT)
    assert published.groupby("estimator")["trial"].nunique().to_dict() == {
        "published Madgwick": n,
        "published Mahony": n,
    }
    avg = broad.published_group_averages(BROAD_ROOT).set_index(["estimator", "group"])
    assert avg.loc[("published Madgwick", "all_trials"), "total_deg"] == pytest.approx(4.96, 0.01)


# Short piece of trial 02: rest until sample 11448, then slow rotations. Measured RMSE total
# over its 8551 scored samples: vqf 1.09°, fusion 1.48°; madgwick (ahrs) on 15000 samples 1.51°.
# A wrong earth frame gives ≈ 90° (NWU vs ENU) or more, so 5° separates with a wide margin.
@needs_broad
@pytest.mark.parametrize(
    ("name", "n"),
    [("vqf", 20000), ("fusion (revised Madgwick)", 20000), ("madgwick (ahrs)", 15000)],
)
def test_peer_frames_on_trial02(trial02, name, n):
    t = trial02.head(n)
    r = broad.trial_rmse(broad.PEERS[name](t, {}), t)
    assert r["n_scored"] > 3000
    assert r["total_deg"] < 5.0
    assert r["inclination_deg"] < 3.0


@needs_broad
def test_bench_script_one_trial(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("bench_broad", BENCH)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    assert bench.main(["--root", str(tmp_path / "absent")]) == 2
    assert "not found" in capsys.readouterr().err
    rc = bench.main(
        ["--trials", "2", "--estimators", "vqf", "--no-progress", "--out", str(tmp_path / "out")]
    )
    assert rc == 0
    out = capsys.readouterr().out
    assert "all available" in out and "published Madgwick [39]" in out
    assert {p.name for p in (tmp_path / "out").iterdir()} == {
        "per_trial.csv",
        "groups.csv",
        "summary.json",
    }
