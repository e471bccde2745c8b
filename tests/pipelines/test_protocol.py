"""imututorial.pipelines.protocol: every window of a run checked against the data it lands
on, derived where it fails, and results that do not change when a session is renamed, re-timed or
cut differently."""

from __future__ import annotations

import dataclasses
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

from imututorial.errors import ConfigurationError, FallbackWarning
from imututorial.io.paper import RUNS
from imututorial.pipelines import protocol
from imututorial.pipelines.protocol import (
    check_windows,
    derive_windows,
    run_protocol,
    windows_table,
)
from imututorial.pipelines.reproduce import load_dataset, reproduce, twin_dataset
from imututorial.twin.config import profile

METHODS = ["m1", "m2", "m3-pure", "m3-perfect", "m4", "m5", "m6"]


def _config(name: str = "realistic", seed: int = 5, **motion):
    cfg = profile(name, seed=seed)
    opts = {"runs": ("L_EF", "L_SF", "L_SA"), **motion}
    return cfg.replace(motion=dataclasses.replace(cfg.motion, **opts))


@pytest.fixture(scope="module")
def realistic():
    return twin_dataset(_config())


def _cut(ds, run: str, start_s: float = 0.0, stop_s: float = 0.0):
    """``ds`` with ``run``'s rows moved: ``start_s`` earlier (negative: later) at its start and
    ``stop_s`` later at its end (the twin leaves 1.5 s of N-pose between runs)."""
    rows = np.asarray(ds.analysis.segments[run])
    rate = ds.analysis.sample_rate
    lo, hi = rows[0] - round(start_s * rate), rows[-1] + round(stop_s * rate)
    segs = dict(ds.analysis.segments, **{run: np.arange(lo, hi + 1)})
    return dataclasses.replace(ds, analysis=dataclasses.replace(ds.analysis, segments=segs))


# ----------------------------------------------------------------------------- the checks
def test_derived_windows_pass_their_own_checks(realistic):
    for run in ("L_EF", "L_SF", "L_SA"):
        p = run_protocol(realistic, run)
        assert dict(p.sources) == dict.fromkeys(protocol.WINDOWS, "derived")
        checks = check_windows(realistic, p)
        assert {c.window for c in checks} == set(protocol.WINDOWS)
        assert all(c.ok for c in checks), [c for c in checks if not c.ok]
        # both origins at the N-pose rest (Eq. 24), the range from there
        assert p.reference_npose == p.model_npose and p.compidxs[0] == p.model_npose[0]
        # one cycle per repetition after the static start (7 slow + 2 fast)
        assert len(p.npidxs) == 2 + 9


def _moving_window(ds, run: str) -> tuple[int, int]:
    """A 0.7-s window in the middle of the run's fastest part (MATLAB samples)."""
    side = run.split("_")[0]
    rows = np.asarray(ds.analysis.segments[run])
    gyro = ds.analysis.imu[f"{side}_lower_arm"].gyro[rows]
    i = int(np.argmax(np.linalg.norm(gyro, axis=1)))
    return (i - 34, i + 35)


@pytest.mark.parametrize("window", ["reference_npose", "model_npose"])
def test_an_origin_in_motion_is_rejected(realistic, window):
    p = run_protocol(realistic, "L_EF")
    bad = dataclasses.replace(p, **{window: _moving_window(realistic, "L_EF")})
    c = {c.window: c for c in check_windows(realistic, bad)}[window]
    assert not c.ok and "rad/s" in c.found
    # a window at rest but away from the N-pose posture (shoulder flexed): rejected too
    sf = run_protocol(realistic, "L_SF")
    rows = np.asarray(realistic.analysis.segments["L_SF"])
    acc = realistic.analysis.imu["L_upper_arm"].with_drops_filled().acc[rows]
    g0 = acc[sf.model_npose[0] - 1 : sf.model_npose[1]].mean(axis=0)
    tilt = np.degrees(np.arccos(acc @ g0 / np.linalg.norm(acc, axis=1) / np.linalg.norm(g0)))
    i = int(np.argmax(tilt))
    assert tilt[i] > 60  # the peak of a flexion
    held = dataclasses.replace(sf, **{window: (i + 1, i + 1)})
    c = {c.window: c for c in check_windows(realistic, held)}[window]
    assert not c.ok and "from its N-pose posture" in c.found


def test_a_range_boundary_and_npose_rows_in_the_wrong_place_are_rejected(realistic):
    p = run_protocol(realistic, "L_EF")
    n = realistic.analysis.segments["L_EF"].size
    # a range that leaves out the last repetitions
    cut = dataclasses.replace(p, compidxs=(p.compidxs[0], n // 2))
    c = {c.window: c for c in check_windows(realistic, cut)}["compidxs"]
    assert not c.ok and "samples of motion" in c.found
    # a cycle boundary at the peak of a flexion
    lo, hi = _moving_window(realistic, "L_EF")
    b = sorted({*p.npidxs, (lo + hi) // 2})
    c = {c.window: c for c in check_windows(realistic, dataclasses.replace(p, npidxs=tuple(b)))}
    assert not c["npidxs"].ok and "moving" in c["npidxs"].found
    # N-pose rows over the settling at the start of the realistic N-pose (the subject moves)
    settle = dataclasses.replace(p, npose_rows=(1, 60))
    c = {c.window: c for c in check_windows(realistic, settle)}["npose_rows"]
    assert not c.ok and "rad/s" in c.found


def test_the_authors_indices_are_for_the_authors_files_only(realistic, monkeypatch):
    # any session not recognised by content: every window from its data, whatever its name
    assert protocol.authors_sessions(realistic) == {"calibration": False, "analysis": False}
    # recognised as the authors' files: their indices, each checked; the ones that land in
    # motion on this session are derived, each with one warning naming what was found
    monkeypatch.setattr(
        "imututorial.io.datasets.known_file",
        lambda path: {"TwinS4": "UpS4.mat", "TwinS10": "UpS10.mat"}.get(Path(path).stem),
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FallbackWarning)
        p = run_protocol(realistic, "L_EF")
    src = dict(p.sources)
    assert src["reference_npose"] == "paper, checked"
    assert p.reference_npose == RUNS["L_EF"].reference_npose
    assert src["model_npose"].startswith("derived (the paper's failed")
    assert p.model_npose == derive_windows(realistic, "L_EF").model_npose
    messages = [str(w.message) for w in caught]
    model = [m for m in messages if "model_npose 271:273" in m]
    assert len(model) == 1 and "run L_EF" in model[0] and "rad/s" in model[0]
    assert "derived from the data" in model[0]
    # the authors' N-pose rows 150:300 fall in the settling of this session's N-pose: derived
    assert src["npose_rows"].startswith("derived") or p.npose_rows == (150, 300)
    # the range and its cycles go together (the paper's 50:1601 leaves this run's last
    # repetitions out): both derived, boundaries at the range's ends
    assert src["compidxs"].startswith("derived") and src["npidxs"].startswith("derived")
    assert p.npidxs[0] == p.compidxs[0] and p.npidxs[-1] == p.compidxs[1]


def test_paper_policy_keeps_the_indices_and_warns(realistic):
    with pytest.warns(FallbackWarning, match=r"model_npose 271:273 fails its check"):
        p = run_protocol(realistic, "L_EF", indices="paper")
    assert p.model_npose == (271, 273) and p.compidxs == RUNS["L_EF"].compidxs
    with pytest.raises(ConfigurationError, match="no indices for run L_EP"):
        run_protocol(twin_dataset(_config(runs=("L_EP",))), "L_EP", indices="paper")
    with pytest.raises(ConfigurationError, match="indices must be one of"):
        run_protocol(realistic, "L_EF", indices="sample-numbers")


def test_bad_runs_and_rows_are_one_clear_error(realistic):
    with pytest.raises(ConfigurationError, match="no run 'L_XX'"):
        derive_windows(realistic, "L_XX")
    with pytest.raises(ConfigurationError, match=r"N-pose rows 1:99999 \(MATLAB\) outside"):
        derive_windows(realistic, "L_EF", npose_rows=(1, 99999))
    segs = {**realistic.calibration.segments, "N": np.array([], dtype=int)}
    empty = dataclasses.replace(
        realistic, calibration=dataclasses.replace(realistic.calibration, segments=segs)
    )
    with pytest.raises(ConfigurationError, match=r"q\.seg\.N is empty"):
        run_protocol(empty, "L_EF")


def test_windows_table_says_where_each_window_came_from(realistic):
    protos = {r: run_protocol(realistic, r) for r in ("L_EF", "L_SA")}
    t = windows_table(protos, realistic.analysis.sample_rate)
    assert len(t) == 2 * len(protocol.WINDOWS) and set(t["source"]) == {"derived"}
    row = t[(t.run == "L_EF") & (t.window == "compidxs")].iloc[0]
    lo, hi = protos["L_EF"].compidxs
    assert (
        row.samples == f"{lo}:{hi}" and row.seconds == f"{(lo - 1) / 100:.2f}-{(hi - 1) / 100:.2f}"
    )


# ------------------------------------------------------------- renamed, re-timed, re-cut
def _as_authors_names(directory: Path, to: Path) -> Path:
    """The twin's files copied under the authors' names (UpS1/4/10.mat)."""
    to.mkdir()
    for k in ("1", "4", "10"):
        shutil.copy(directory / f"TwinS{k}.mat", to / f"UpS{k}.mat")
    shutil.copy(directory / "TwinS10_truth.h5", to / "UpS10_truth.h5")
    shutil.copy(directory / "lengths.csv", to / "lengths.csv")  # the subject's tape measure
    return to


def _E(ds, runs=("L_EF",), methods=METHODS) -> dict[tuple[str, str], float]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FallbackWarning)
        res = reproduce(ds, methods, runs, preset="paper", progress=False)
    return {(e.method, e.run): float(e.evaluation.E) for e in res.evaluations}


VARIANTS = {
    "as recorded": {},
    "2x slower": {"slow_move_s": 1.6, "fast_move_s": 0.8},
    "4x slower, more repetitions": {"slow_move_s": 3.2, "fast_move_s": 1.6, "slow": 9},
}


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_renamed_and_retimed_sessions_score_as_read_natively(variant, tmp_path: Path):
    # the session as recorded is scored on the paper's three runs; a retimed one on the elbow
    # run, the only run it performs (the others would be simulated and never read)
    runs = ("L_EF",) if variant != "as recorded" else ("L_EF", "L_SF", "L_SA")
    native_dir = tmp_path / "twin"
    native = twin_dataset(_config(runs=runs, **VARIANTS[variant]), native_dir)
    renamed = load_dataset(_as_authors_names(native_dir, tmp_path / "ups"))
    assert renamed.kind == "real" and renamed.analysis.path.name == "UpS10.mat"
    a, b = _E(native, runs), _E(renamed, runs)
    for key in a:
        assert abs(a[key] - b[key]) <= 2.0, (key, a[key], b[key])
    # the windows follow the tempo: one cycle per repetition
    opts = VARIANTS[variant]
    reps = opts.get("slow", 7) + opts.get("fast", 2)
    assert len(run_protocol(renamed, "L_EF").npidxs) == 2 + reps
    # no method lands in the failure regime of misplaced windows (hundreds of mm on a
    # slow flexion), except method 5's authors' model, which is not run here
    assert max(v for (m, r), v in a.items() if r == "L_EF") < 150


@pytest.mark.parametrize(("start_s", "stop_s"), [(0.0, 1.0), (1.0, 1.0), (-1.0, 0.0)])
def test_runs_cut_differently_land_on_the_same_samples(realistic, start_s, stop_s):
    # a run cut 1 s longer (into the N-pose between runs) or 1 s shorter at its start: the
    # windows land on the same samples of the session
    cut = _cut(_cut(realistic, "L_EF", start_s, stop_s), "L_SA", start_s, stop_s)
    shift = round(start_s * realistic.analysis.sample_rate)
    base = {r: run_protocol(realistic, r) for r in ("L_EF", "L_SA")}
    for run, p in base.items():
        q = run_protocol(cut, run)
        assert all(c.ok for c in check_windows(cut, q))
        assert q.model_npose == tuple(i + shift for i in p.model_npose)
        assert q.reference_npose == q.model_npose and q.npose_rows == p.npose_rows
        assert q.npidxs[:-1] == tuple(i + shift for i in p.npidxs[:-1])
        assert q.compidxs[0] == p.compidxs[0] + shift
        # the range ends 1.5 s into the final rest (or at the run's end)
        assert q.compidxs[1] == p.compidxs[1] + shift
    # E: within 2 mm when only the end moves; a different start also changes how long the
    # filters rest before the movement (they converge there: a second less costs method 5
    # 3.0 mm, 17.9 vs 20.9; a second more changes method 4 by 3.7 mm): within 2 mm or 20 %
    a, b = _E(realistic, ("L_EF", "L_SA")), _E(cut, ("L_EF", "L_SA"))
    for key in a:
        tol = 2.0 if start_s == 0 else max(2.0, 0.2 * a[key])
        assert abs(a[key] - b[key]) <= tol, (key, a[key], b[key])


def test_a_subject_who_never_keeps_still_gets_the_stillest_moments():
    # a trunk swaying by 8°: the arm never rests by the stated thresholds in the run; the
    # origins fall back to its stillest moment in the N-pose posture before the movement,
    # with one warning
    ds = twin_dataset(_config("ideal", seed=0, runs=("L_EF",), trunk_sway_deg=8.0))
    with pytest.warns(FallbackWarning, match=r"run L_EF has no rest of the arm.*stillest 0\.7 s"):
        p = run_protocol(ds, "L_EF")
    assert p.model_npose == p.reference_npose and p.compidxs[0] == p.model_npose[0]
    first_move = int(ds.truth["rest_moments/L_EF"][1])
    assert p.model_npose[1] <= first_move
    lo, hi = p.npose_rows
    assert hi - lo + 1 >= 50  # half a second at least


@pytest.mark.parametrize("preset", ["authors_code", "paper"])
def test_slow_noise_free_sessions_under_the_authors_names_are_tracked_closely(
    preset, tmp_path: Path
):
    # noise-free, 6x slower than the twin's tempo, copied to UpS1/4/10.mat: the windows land
    # at the N-pose rest, and every method but method 5's authors' model follows the true
    # wrist within 5 mm on L_EF (misplaced windows gave hundreds of mm here). Against the
    # Vicon cluster, which sits on the forearm unit 37 mm short of the wrist, every estimate
    # is some 17 mm off whatever the method; the renamed files score as the native ones.
    from imututorial.pipelines.reproduce import truth_errors

    cfg = _config("noise-free", runs=("L_EF",), slow=4, fast=1, slow_move_s=4.8, fast_move_s=2.4)
    native = twin_dataset(cfg, tmp_path / "twin")
    renamed = load_dataset(_as_authors_names(tmp_path / "twin", tmp_path / "ups"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FallbackWarning)
        res = reproduce(renamed, METHODS, ["L_EF"], preset=preset, progress=False)
    truth = dict(zip(truth_errors(res).method, truth_errors(res).E_mm, strict=True))
    for label, e in truth.items():
        if not (label == "5" and preset == "authors_code"):
            assert e < 5.0, (label, e)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FallbackWarning)
        nat = reproduce(native, METHODS, ["L_EF"], preset=preset, progress=False)
    for a, b in zip(nat.evaluations, res.evaluations, strict=True):
        assert a.method == b.method and abs(a.evaluation.E - b.evaluation.E) <= 2.0
        assert 10.0 < b.evaluation.E < 30.0 or (b.method == "5" and preset == "authors_code")
