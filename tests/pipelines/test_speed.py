"""imututorial.pipelines.speed: the timing table of the book and of benchmarks/bench_speed.py.

Tiny inputs; the tests check the table's shape, its columns and that the derived columns come
from the same run. Nothing here asserts a speed.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import warnings
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from imututorial.errors import ConfigurationError
from imututorial.methods import METHODS
from imututorial.pipelines import speed
from tests.conftest import ROOT


def _still_unit(n: int = 400, dt: float = 0.01, seed: int = 0):
    """A BROAD-like trial of a unit lying still (gravity up, a dipping field), with noise."""
    rng = np.random.default_rng(seed)
    acc = np.array([0.0, 0.0, 9.81]) + 0.02 * rng.standard_normal((n, 3))
    mag = np.array([0.0, 20.0, -40.0]) + 0.2 * rng.standard_normal((n, 3))
    gyr = 0.003 * rng.standard_normal((n, 3))
    movement = np.zeros(n, bool)
    movement[n // 4 :] = True
    return SimpleNamespace(acc=acc, gyr=gyr, mag=mag, dt=dt, movement=movement, n_samples=n)


@pytest.fixture(scope="module")
def arm():
    return speed.broad_arm(_still_unit())


def test_broad_arm_uses_the_unit_for_both_segments(arm):
    trial = _still_unit()
    assert set(arm.segments) == set(speed.ARM_SEGMENTS)
    for seg in speed.ARM_SEGMENTS:
        np.testing.assert_array_equal(arm.segments[seg].acc, trial.acc)
        np.testing.assert_array_equal(arm.segments[seg].mag, trial.mag)
    rest = slice(0, 100)  # the samples before the first movement sample
    np.testing.assert_allclose(arm.calibration.g_ref, trial.acc[rest].mean(axis=0))
    np.testing.assert_allclose(
        arm.calibration.cov_npose["forearm"]["mag"], np.cov(trial.mag[rest].T)
    )
    assert speed.broad_arm(trial, samples=50).n_samples == 50


def test_tile_arm_repeats_the_signals(arm):
    long = speed.tile_arm(arm, 1000)
    assert long.n_samples == 1000
    acc = arm.segments["upper_arm"].acc
    np.testing.assert_array_equal(long.segments["upper_arm"].acc[400:800], acc)
    np.testing.assert_array_equal(
        long.segments["forearm"].gyro[800:], arm.segments["forearm"].gyro[:200]
    )
    assert speed.tile_arm(arm, 10).n_samples == 10
    with pytest.raises(ConfigurationError):
        speed.tile_arm(arm, 0)


def test_is_per_segment():
    assert speed.is_per_segment("m1") and speed.is_per_segment("m3-pure")
    assert not speed.is_per_segment("m4") and not speed.is_per_segment("m5")
    assert not speed.is_per_segment("m6")  # it has a per-unit orientation() too, for BROAD


def test_speed_table_rows_columns_and_derived_columns(arm):
    methods = ["m1", "m3-pure"]
    peers = ["vqf (offline)", "filterpy KF 6x6"]
    table = speed.speed_table(
        arm, methods=methods, presets=None, peers=peers, data="still", repeat=1
    )
    assert tuple(table.columns) == speed.COLUMNS
    expected = [(p, "", "sample") for p in peers] + [
        (n, e, "segment-sample") for n in methods for e in METHODS[n].engines
    ]
    # every method x every engine it offers x every preset
    got = table[["estimator", "preset"]].value_counts()
    for n in methods:
        for p in METHODS[n].presets:
            assert got[(n, p)] == len(METHODS[n].engines)
    assert len(table) == len(peers) + sum(
        len(METHODS[n].engines) * len(METHODS[n].presets) for n in methods
    )
    assert [tuple(r) for r in table[["estimator", "per"]].drop_duplicates().to_numpy()] == [
        *dict.fromkeys((e[0], e[2]) for e in expected)
    ]
    assert (table.data == "still").all() and (table.repeat == 1).all()
    assert (table.clock == "cpu").all()
    assert (table.samples == arm.n_samples).all()  # the default budget never slices 400 samples
    # derived columns from the same run
    segs = np.where(table.per == "segment-sample", 2, 1)
    np.testing.assert_allclose(table.us_per_sample, 1e6 * table.seconds / (table.samples * segs))
    np.testing.assert_allclose(table.x_real_time, table.samples * arm.dt / table.seconds)
    vqf = table.loc[table.estimator == "vqf (offline)", "us_per_sample"].iloc[0]
    np.testing.assert_allclose(table.ratio_to_vqf, table.us_per_sample / vqf)
    assert table.loc[table.estimator == "vqf (offline)", "ratio_to_vqf"].iloc[0] == 1.0


def test_speed_table_without_vqf_has_no_ratio(arm):
    table = speed.speed_table(arm, methods=["m3-pure"], peers=["filterpy KF 6x6"], repeat=1)
    assert table.ratio_to_vqf.isna().all()
    assert list(table.preset) == ["", *(["paper"] * len(METHODS["m3-pure"].engines))]


def test_a_slow_estimator_is_timed_on_a_prefix(arm):
    row = speed.time_peer(
        "filterpy KF 6x6", arm.segments["upper_arm"], arm.dt, budget_s=1e-9, probe=50
    )
    assert row["samples"] == 50  # the probe's length: the budget allows no more
    row = speed.time_method("m3-pure", arm, budget_s=1e-9, probe=60, repeat=2)
    assert row["samples"] == 60 and row["repeat"] == 2


def test_bad_requests_raise_our_error(arm):
    with pytest.raises(ConfigurationError, match="unknown method"):
        speed.speed_table(arm, methods=["m9"])
    with pytest.raises(ConfigurationError, match="no engine"):
        speed.time_method("m1", arm, engine="gpu")
    with pytest.raises(ConfigurationError, match="no preset"):
        speed.time_method("m1", arm, preset="nope")
    with pytest.raises(ConfigurationError, match="unknown peer"):
        speed.time_peer("kalman9000", arm.segments["upper_arm"], arm.dt)
    with pytest.raises(ConfigurationError, match="no segment"):
        speed.speed_table(arm, methods=[], peer_segment="head")
    with pytest.raises(ConfigurationError, match="repeat"):
        speed.best_time(lambda: None, 0)
    with pytest.raises(ConfigurationError, match="clock"):
        speed.best_time(lambda: None, 1, clock="sundial")
    row = speed.time_peer("vqf (offline)", arm.segments["upper_arm"], arm.dt, clock="wall")
    assert row["clock"] == "wall"
    six_d = dataclasses.replace(arm.segments["upper_arm"], mag=None)
    with pytest.raises(ConfigurationError, match="magnetometer"):
        speed.time_peer("vqf (offline)", six_d, arm.dt)


def test_jit_times_checks_its_cache_folder(tmp_path):
    (tmp_path / "stale.nbi").write_text("x")
    with pytest.raises(ConfigurationError, match="empty folder"):
        speed.jit_times(cache_dir=tmp_path)
    with pytest.raises(ConfigurationError, match="unknown method"):
        speed.jit_times(["m9"], cache_dir=tmp_path / "new")
    empty = speed.jit_times([], cache_dir=tmp_path / "new")
    assert empty.empty and "compile_s" in empty.columns


def test_warm_engines_runs_each_fast_engine(monkeypatch):
    calls = []
    spec = METHODS["m3-pure"]
    real = spec.track

    def track(arm, params, engine):
        calls.append((type(params).__name__, engine, arm.n_samples))
        return real(arm, params, engine=engine)

    import imututorial.methods

    patched = {**METHODS, "m3-pure": dataclasses.replace(spec, track=track)}
    monkeypatch.setattr(imututorial.methods, "METHODS", patched)
    took = speed.warm_engines(["m3-pure"], seconds=0.5)
    assert list(took) == ["m3-pure"] and took["m3-pure"] > 0
    assert len(calls) == len(spec.presets) and {c[1] for c in calls} == {"fast"}
    with pytest.raises(ConfigurationError, match="unknown method"):
        speed.warm_engines(["m9"])


def test_time_methods_uses_the_same_timing_arm():
    from imututorial.errors import FallbackWarning
    from imututorial.pipelines.reproduce import twin_dataset
    from imututorial.twin import TwinConfig

    cfg = TwinConfig(seed=0)
    cfg = cfg.replace(motion=dataclasses.replace(cfg.motion, runs=("L_SF",)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FallbackWarning)
        ds = twin_dataset(cfg)
        arm = speed.timing_arm(ds, seconds=1.0)
        t = speed.time_methods(ds, seconds=1.0, methods=["m3-pure"])
    assert arm.n_samples == round(1.0 / arm.dt)
    assert {"upper_arm", "forearm"} <= set(arm.segments)
    assert list(t.columns) == ["method", "preset", "seconds", "x_real_time"]
    assert list(t.preset) == list(METHODS["m3-pure"].presets)
    np.testing.assert_allclose(t.x_real_time, arm.n_samples * arm.dt / t.seconds)


@pytest.mark.slow
def test_jit_times_in_fresh_processes(tmp_path):
    """The two-process measurement, on the reference engine (no compilation to measure)."""
    t = speed.jit_times(["m3-pure"], cache_dir=tmp_path / "cache", engine="filterpy")
    assert list(t.estimator) == ["m3-pure"]
    assert (t[["first_call_s", "second_process_first_s", "import_s"]] > 0).all(axis=None)


@pytest.mark.slow
def test_bench_speed_quick_smoke(tmp_path):
    done = subprocess.run(
        [
            sys.executable,
            str(ROOT / "benchmarks" / "bench_speed.py"),
            "--quick",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
        cwd=ROOT,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    table = pd.read_csv(tmp_path / "speed.csv")
    assert tuple(table.columns) == (*speed.COLUMNS, speed.MEMORY_COLUMN)
    summary = pd.read_csv(tmp_path / "speed_summary.csv")
    assert tuple(summary.columns) == speed.SUMMARY_COLUMNS
    for name, spec in METHODS.items():
        assert set(table.loc[table.estimator == name, "engine"]) == set(spec.engines)
    assert set(speed.PEERS) <= set(table.estimator)
    assert (tmp_path / "speed.png").stat().st_size > 0
    assert (tmp_path / "speed_jit.csv").is_file()


def test_state_size(arm):
    sizes = {}
    for name in ("m1", "m2", "m3-pure"):
        spec = METHODS[name]
        traj = spec.track(arm.select(slice(0, 50)), spec.presets["paper"]())
        sizes[name] = speed.state_size(traj.final_state)
    assert sizes == {"m1": 6, "m2": 7, "m3-pure": None}
    assert speed.state_size(SimpleNamespace(x=np.zeros(15), P=np.eye(15))) == 15
