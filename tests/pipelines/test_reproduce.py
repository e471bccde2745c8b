"""`imututorial reproduce` end to end on a twin data set, and its errors."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from imututorial.calibration import npose_statistics
from imututorial.cli import main
from imututorial.errors import ConfigurationError, DataNotFoundError, FallbackWarning
from imututorial.io.paper import RUNS
from imututorial.pipelines.reproduce import (
    GIRDLE_MOVED_DEG,
    DataSet,
    authors_code_ablation,
    authors_npose_pronation,
    girdle_tilt_deg,
    load_dataset,
    protocol_for,
    reproduce,
    twin_dataset,
    vicon_wrist,
    wrist_for_vicon,
)


@pytest.fixture(scope="module")
def twin_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("twin")
    rc = main(["twin", "--out", str(out), "--seed", "2", "--runs", "L_EF,L_SF,L_SA"])
    assert rc == 0
    return out


def test_cli_reproduce_writes_tables_and_figures(twin_dir: Path, tmp_path: Path, capsys):
    out = tmp_path / "out"
    rc = main(
        [
            "reproduce",
            "--data",
            str(twin_dir),
            "--methods",
            "m3-pure,m3-perfect",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "Table 1" in text and "Table 2" in text and "twin data set" in text
    assert "The windows of each run" in text and "model_npose" in text
    for name in (
        "table1.csv",
        "windows.csv",
        "table1.md",
        "table2.csv",
        "table2.md",
        "figure7_error_over_time.png",
        "figure8_cycles.png",
    ):
        assert (out / name).stat().st_size > 0, name
    t1 = pd.read_csv(out / "table1.csv", dtype={"method": str})
    assert set(t1["method"]) == {"3-pure", "3-perfect"}
    assert set(t1["trial"]) == {"EFE", "SFE", "SAA"}
    # beside the paper's published values
    assert t1.loc[(t1.method == "3-pure") & (t1.trial == "EFE"), "E_paper"].item() == 45.7
    # which wrist each row compared (methods 1-3 have no girdle)
    assert set(t1["wrist"]) == {"shoulder-relative"}
    t2 = pd.read_csv(out / "table2.csv", dtype={"method": str})
    assert sorted(t2["cycle"].unique()) == list(range(1, 10))


def test_twin_protocol_is_derived_from_its_data(twin_dir: Path):
    ds = load_dataset(twin_dir)
    p = protocol_for(ds, "L_EF")
    assert dict(p.sources)["npidxs"] == "derived"
    assert p.npidxs is not None and len(p.npidxs) == 11  # origin, 9 repetitions, end
    # the derived cycle boundaries are the truth's repetition starts (not read from it)
    truth = [int(i) for i in ds.truth["rest_moments/L_EF"]]
    for t, d in zip(truth[1:-1], p.npidxs[1:-1], strict=True):
        assert abs(t - d) < 30, (truth, p.npidxs)
    assert p.compidxs[0] == p.model_npose[0] and p.compidxs[1] <= ds.analysis.segments["L_EF"].size


def test_missing_data_set(tmp_path: Path, capsys):
    with pytest.raises(DataNotFoundError, match=r"TwinS10\.mat"):
        load_dataset(tmp_path)
    assert main(["reproduce", "--data", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("imututorial: error:") and "imututorial twin" in err


def test_missing_run_and_missing_pose(twin_dir: Path):
    ds = load_dataset(twin_dir)
    with pytest.raises(ConfigurationError, match="R_EF"):
        reproduce(ds, ["m3-pure"], ["R_EF"], progress=False)
    broken = dataclasses.replace(ds, calibration=ds.analysis)  # a session without seg.N/T
    with pytest.raises(ConfigurationError, match=r"q\.seg\.N"):
        reproduce(broken, ["m3-pure"], ["L_EF"], progress=False)
    with pytest.raises(ConfigurationError, match="unknown method"):
        reproduce(ds, ["m9"], ["L_EF"], progress=False)


# ------------------------------------------------------------------ the authors' protocol
# Sessions made to trigger each fallback: twin sessions, modified (kind, runs, rows) or
# simulated with a config that breaks one assumption.


def _twin(runs=("L_EF",), **motion) -> DataSet:
    from imututorial.twin import MotionOptions, TwinConfig

    return twin_dataset(TwinConfig(seed=3, motion=MotionOptions(runs=tuple(runs), **motion)))


@pytest.fixture(scope="module")
def ef_only() -> DataSet:
    """An elbow-only analysis session: the upper arm hardly rotates in it."""
    return _twin(("L_EF",))


def _as_real(ds: DataSet, **runs) -> DataSet:
    """The twin read as a real data set (named so), runs optionally cut."""
    segs = dict(ds.analysis.segments)
    for run, n in runs.items():
        segs[run] = segs[run][:n]
    return dataclasses.replace(
        ds, kind="real", analysis=dataclasses.replace(ds.analysis, segments=segs)
    )


def _recognised(monkeypatch, *stems: str) -> None:
    """Treat the twin's files of ``stems`` (``"TwinS4"``, ``"TwinS10"``) as the authors' own
    (as their content hash would)."""
    names = {"TwinS4": "UpS4.mat", "TwinS10": "UpS10.mat"}
    monkeypatch.setattr(
        "imututorial.io.datasets.known_file",
        lambda path: names[Path(path).stem] if Path(path).stem in stems else None,
    )


def test_npose_rows_are_the_authors_per_run(twin_dir: Path):
    ds = load_dataset(twin_dir)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FallbackWarning)  # the twin's runs are not the authors'
        assert protocol_for(ds, "L_EF", indices="paper").npose_window == slice(149, 300)
        assert protocol_for(ds, "L_SA", indices="paper").npose_window == slice(0, 50)
        res = reproduce(
            ds, ["m3-pure"], ["L_EF", "L_SA"], indices="paper",
            npose_convention="palms_to_thighs", progress=False,
        )  # fmt: skip
    assert RUNS["L_SF"].npose_window == slice(149, 300)
    ef, sa = res.calibrations["L_EF"], res.calibrations["L_SA"]
    assert ef.npose_window == slice(149, 300) and sa.npose_window == slice(0, 50)
    for cal, window in ((ef, slice(149, 300)), (sa, slice(0, 50))):
        st = npose_statistics(
            ds.calibration, "L_upper_arm", window, cal.mag_calibration["L_upper_arm"]
        )
        np.testing.assert_allclose(cal.g_npose["upper_arm"], st.acc_mean)
        np.testing.assert_allclose(cal.cov_npose["upper_arm"]["acc"], st.cov_acc)
    # different rows, different statistics (the twin's N-pose has noise)
    assert not np.allclose(ef.cov_npose["upper_arm"]["acc"], sa.cov_npose["upper_arm"]["acc"])
    # the twin's own protocol: the N-pose's longest rest, the same for every run
    own = {r: protocol_for(ds, r).npose_rows for r in ("L_EF", "L_SA")}
    assert own["L_EF"] == own["L_SA"] and own["L_EF"][1] - own["L_EF"][0] > 100


def test_a_run_shorter_than_the_paper_indices_is_one_clear_error(twin_dir: Path):
    ds = _as_real(load_dataset(twin_dir), L_EF=1200)
    # the paper's indices asked for: today's IndexError inside alignment.align is our error,
    # naming run and index
    with pytest.raises(ConfigurationError, match=r"run L_EF \(1200 samples\).*compidxs = 50:1601"):
        reproduce(ds, ["m3-pure"], ["L_EF"], indices="paper", progress=False)
    with pytest.raises(ConfigurationError, match=r"npose_rows = 150:300"):
        RUNS["L_EF"].check(1601, n_npose=200)
    # an N-pose of the calibration session that is too short is named too
    assert RUNS["L_SA"].problems(1601, 40) == [
        "npose_rows = 1:50 (MATLAB) outside the N-pose's 1:40"
    ]


def test_the_authors_file_cut_short_derives_what_does_not_fit(twin_dir: Path, monkeypatch):
    ds = _as_real(load_dataset(twin_dir), L_EF=1200)
    _recognised(monkeypatch, "TwinS4", "TwinS10")
    with pytest.warns(FallbackWarning, match=r"run L_EF: the paper's compidxs 50:1601 fails"):
        res = reproduce(
            ds, ["m3-pure"], ["L_EF"], npose_convention="palms_to_thighs", progress=False
        )
    p = res.protocols["L_EF"]
    assert p.compidxs[1] <= 1200 and not p.problems(1200, ds.calibration.segments["N"].size)
    assert dict(p.sources)["compidxs"].startswith("derived (the paper's failed")
    # the arm rests in N-pose at the start of the run and between repetitions: the derived
    # boundaries are the truth's (within 0.3 s)
    truth = [int(i) for i in ds.truth["rest_moments/L_EF"] if i <= p.compidxs[1]]
    inner = list(p.npidxs[1:-1])
    for t in truth[1:-1]:
        assert min(abs(t - i) for i in inner) < 30, (t, inner)
    assert any("compidxs 50:1601" in n for n in res.notes)
    assert np.isfinite(res.tables.table1["E_mm"]).all()


def test_cli_exits_2_with_one_line_for_a_short_run(
    twin_dir: Path, tmp_path: Path, capsys, monkeypatch
):
    # a real-format data set whose L_EF run is cut at 1200 samples (the paper's end: 1601)
    short = _as_real(load_dataset(twin_dir), L_EF=1200)
    monkeypatch.setattr("imututorial.pipelines.reproduce.load_dataset", lambda *a, **k: short)
    args = ["reproduce", "--data", str(twin_dir), "--runs", "L_EF", "--methods", "m3-pure"]
    rc = main([*args, "--out", str(tmp_path / "out"), "--no-progress", "--indices", "paper"])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("imututorial: error:")
    assert "run L_EF (1200 samples)" in err[0] and "compidxs = 50:1601" in err[0]
    assert "--indices auto" in err[0]
    assert not (tmp_path / "out").exists()  # nothing half-written
    # by default: the windows from the data, and written beside Table 1
    rc = main([*args, "--out", str(tmp_path / "out"), "--no-progress"])
    assert rc == 0
    windows = pd.read_csv(tmp_path / "out" / "windows.csv")
    assert set(windows["source"]) == {"derived"} and set(windows["run"]) == {"L_EF"}
    compidxs = windows.set_index("window").loc["compidxs", "samples"]
    assert int(compidxs.split(":")[1]) <= 1200


def test_elbow_only_session_gives_a_result_with_magnetometer_warnings(
    ef_only: DataSet, tmp_path: Path, capsys
):
    # before: "magnetometer of L_upper_arm in TwinS10.mat: fit_ellipsoid: implausible
    # ellipsoid" and no result
    with pytest.warns(FallbackWarning, match=r"magnetometer of L_upper_arm in TwinS10\.mat"):
        res = reproduce(ef_only, ["m3-pure", "m4"], ["L_EF"], preset="paper", progress=False)
    cal = res.calibrations["L_EF"]
    ua, fa = cal.mag_calibration["L_upper_arm"], cal.mag_calibration["L_lower_arm"]
    # each arm unit got the authors' offset-only centre or, where that centre makes the field
    # norm less constant than no correction, no correction; never a soft-iron matrix
    for m in (ua, fa):
        assert np.array_equal(m.soft_iron, np.eye(3))
        assert m.note.startswith(("offset only", "not determined"))
    assert any("L_upper_arm" in n for n in res.notes)
    t1 = res.tables.table1
    assert set(t1["method"]) == {"3-pure", "4"} and np.isfinite(t1["E_mm"]).all()


def test_cli_prints_the_warnings_as_lines_and_exits_0(tmp_path: Path, capsys):
    data = tmp_path / "ef"
    assert main(["twin", "--out", str(data), "--seed", "3", "--runs", "L_EF"]) == 0
    capsys.readouterr()
    out = tmp_path / "out"
    rc = main(
        ["reproduce", "--data", str(data), "--runs", "L_EF", "--methods", "m3-pure",
         "--out", str(out), "--no-progress"]
    )  # fmt: skip
    assert rc == 0
    cap = capsys.readouterr()
    lines = [ln for ln in cap.err.splitlines() if ln.startswith("imututorial: warning:")]
    assert lines and all("magnetometer of L_" in ln for ln in lines)
    # the N/T convention the data show is reported, not warned (it is no repair)
    assert "N/T-pose convention 'palms_to_thighs'" in cap.out
    assert "alignment" in cap.out and (out / "table1.csv").is_file()


def test_shoulder_unit_that_does_not_rotate_is_dropped_and_method5_runs_5dof():
    # no scapulohumeral rhythm: the shoulder-girdle unit stays put between N and T, so its
    # sensor-to-segment rotation is not determined (today: the arm aborts for every method)
    ds = _twin(("L_SA",), scapulohumeral_rhythm=0.0)
    with pytest.warns(FallbackWarning, match=r"optional shoulder unit L_Shoulder is dropped"):
        res = reproduce(ds, ["m3-pure", "m5"], ["L_SA"], preset="paper", progress=False)
    assert "shoulder" not in res.calibrations["L_SA"].units
    traj = res.trajectories[("m5", "L_SA")]
    assert traj.final_state.model == "paper_5dof"
    assert set(res.tables.table1["method"]) == {"3-pure", "5"}
    # with the rhythm (the default twin) the unit calibrates and method 5 runs 7 DoF
    ds7 = _twin(("L_SA",))
    res7 = reproduce(ds7, ["m5"], ["L_SA"], preset="paper", progress=False)
    assert res7.trajectories[("m5", "L_SA")].final_state.model == "paper_7dof"


def test_chain_methods_report_the_root_wrist_for_the_vicon(twin_dir: Path):
    ds = load_dataset(twin_dir)
    res = reproduce(ds, ["m4", "m5"], ["L_SA"], preset="paper", progress=False)
    for name in ("m4", "m5"):
        traj = res.trajectories[(name, "L_SA")]
        sh = traj.diagnostics["shoulder_mm"]
        np.testing.assert_allclose(traj.diagnostics["wrist_root_mm"], traj.wrist_mm + sh)
        # the girdle they estimate moves the shoulder during abduction (the twin's rhythm)
        assert np.ptp(np.linalg.norm(sh - sh[0], axis=1)) > 5.0, name
        root = vicon_wrist(traj, "root-relative")
        np.testing.assert_array_equal(root, traj.diagnostics["wrist_root_mm"])
        np.testing.assert_array_equal(vicon_wrist(traj, "shoulder-relative"), traj.wrist_mm)
        ev = next(e for e in res.evaluations if e.method == traj.method[1:] and e.run == "L_SA")
        assert ev.wrist == "root-relative"  # the twin's shoulder unit moved in the abduction
        np.testing.assert_allclose(ev.aligned_mm, ev.alignment.apply(root))
    # methods without a girdle compare their shoulder-relative wrist
    res3 = reproduce(ds, ["m3-pure"], ["L_SA"], progress=False)
    t = res3.trajectories[("m3-pure", "L_SA")]
    assert res3.evaluations[0].wrist == "shoulder-relative"
    assert wrist_for_vicon(t, None) == "shoulder-relative"  # no root wrist: no arm needed
    with pytest.raises(ConfigurationError, match="no root-relative wrist"):
        vicon_wrist(t, "root-relative")
    with pytest.raises(ConfigurationError, match="wrist must be one of"):
        vicon_wrist(t, "root")


def test_girdle_motion_reaches_the_vicon_only_when_the_shoulder_unit_moved(twin_dir: Path):
    """Methods 4 and 6 model the girdle from the humerus (no unit observes it): their girdle
    motion is added to the Vicon-compared wrist only in a run where the calibrated shoulder
    unit tilted; Table 1 says which wrist each row used."""
    from imututorial.calibration import arm_input, calibrate_arm

    ds = load_dataset(twin_dir)
    res = reproduce(ds, ["m4", "m6"], ["L_EF", "L_SA"], preset="paper", progress=False)
    t1 = res.tables.table1.set_index(["method", "trial"])
    assert t1.loc[("4", "EFE"), "wrist"] == "shoulder-relative"  # the girdle stays still
    assert t1.loc[("6", "EFE"), "wrist"] == "shoulder-relative"
    assert t1.loc[("4", "SAA"), "wrist"] == "root-relative"  # it follows the abduction
    assert t1.loc[("6", "SAA"), "wrist"] == "root-relative"
    cal = res.calibrations["L_EF"]
    assert "shoulder" in cal.units
    tilt = {
        run: girdle_tilt_deg(arm_input(ds.analysis, run, cal, segments=tuple(cal.units)))
        for run in ("L_EF", "L_SA")
    }
    assert tilt["L_EF"] < 0.5 * GIRDLE_MOVED_DEG < 3 * GIRDLE_MOVED_DEG < tilt["L_SA"], tilt
    for ev in res.evaluations:  # each row's E is that of the wrist it names
        traj = res.trajectories[("m" + ev.method, ev.run)]
        np.testing.assert_allclose(ev.aligned_mm, ev.alignment.apply(vicon_wrist(traj, ev.wrist)))
    # a session whose shoulder unit does not move at all (no rhythm): the unit is not
    # calibrated and the shoulder-relative wrist is compared even in the abduction, where
    # the rhythm of methods 4 and 6 would have added up to ~100 mm of girdle motion
    ds0 = _twin(("L_SA",), scapulohumeral_rhythm=0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FallbackWarning)
        res0 = reproduce(ds0, ["m4"], ["L_SA"], preset="paper", progress=False)
        cal0 = calibrate_arm(ds0.static, ds0.calibration, ds0.analysis, "L")
    assert res0.evaluations[0].wrist == "shoulder-relative"
    traj0 = res0.trajectories[("m4", "L_SA")]
    girdle = traj0.diagnostics["wrist_root_mm"] - traj0.wrist_mm
    moved = np.linalg.norm(girdle - girdle[0], axis=1).max()
    assert moved > 20.0  # the modelled girdle motion it would have added
    assert girdle_tilt_deg(arm_input(ds0.analysis, "L_SA", cal0)) is None  # no such unit
    root = _evaluate(res0, ds0, "L_SA", vicon_wrist(traj0, "root-relative"))
    assert res0.evaluations[0].evaluation.E < root - 5.0, (res0.evaluations[0].evaluation.E, root)


def _evaluate(res, ds, run, wrist_mm) -> float:
    from imututorial.evaluation.experiment import evaluate_wrist

    ref = ds.analysis.segment(run).cluster(f"{run[0]}_lower_arm").position_mm
    return evaluate_wrist("x", wrist_mm, ref, res.protocols[run], mode="proper").evaluation.E


def test_girdle_tilt_is_the_shoulder_units_largest_tilt():
    """girdle_tilt_deg on synthetic shoulder-unit data: still → 0; a 12° tilt held for 2 s
    of a 10 s run → 12° (after the 0.5 s average), wherever it sits in the run."""
    from types import MappingProxyType

    from imututorial.arm import ArmCalibration, ArmInput, SegmentSignals

    def calibration(units):
        return ArmCalibration(
            "L", 300.0, 250.0, {}, {}, np.zeros(3), np.zeros(3), {}, units={s: s for s in units}
        )

    def arm(acc, units=("upper_arm", "forearm", "shoulder")):
        z = np.zeros_like(acc)
        segs = {s: SegmentSignals(acc, z, z) for s in ("upper_arm", "forearm", "shoulder")}
        return ArmInput("L", 0.01, MappingProxyType(segs), calibration(units))

    g = np.tile([0.0, 0.0, 9.81], (1000, 1))
    assert girdle_tilt_deg(arm(g)) == pytest.approx(0.0, abs=1e-6)
    a = np.radians(12.0)
    for start in (100, 700):
        acc = g.copy()
        acc[start : start + 200] = [0.0, 9.81 * np.sin(a), 9.81 * np.cos(a)]
        assert girdle_tilt_deg(arm(acc)) == pytest.approx(12.0, abs=1e-6)
    # signals of a shoulder unit that did not calibrate: no verdict
    assert girdle_tilt_deg(arm(acc, units=("upper_arm", "forearm"))) is None


def test_table1_says_which_alignment_each_row_used(twin_dir: Path):
    ds = load_dataset(twin_dir)
    res = reproduce(ds, ["m3-pure"], ["L_EF"], progress=False)  # ours: proper by default
    assert res.tables.table1["alignment"].tolist() == ["proper"]
    assert all(e.alignment.proper for e in res.evaluations)
    best = reproduce(ds, ["m3-pure"], ["L_EF"], mode="best", progress=False)
    assert best.tables.table1["alignment"].iloc[0] in ("best: proper", "best: improper")


def test_authors_npose_convention_end_to_end(monkeypatch):
    """A twin subject standing as in pepmodel.m (palms forward in the N-pose, pronating into
    the T-pose): read with the authors' convention, method 4's wrist error drops; methods
    1-3 (absolute orientations, link along gravity) do not depend on it."""
    import importlib

    from imututorial.twin import MotionOptions, TwinConfig
    from imututorial.twin.profiles import MinimumJerk

    sim = importlib.import_module("imututorial.twin.simulate")
    original = sim.calibration_schedule

    def authors(options, rng):
        sched = original(options, rng)
        for side in ("L", "R"):
            t = sched.profiles[f"{side}_shoulder_abduction"].times
            sched.profiles[f"{side}_pronation"] = MinimumJerk(t, (-np.pi / 2, 0, 0, -np.pi / 2))
        return sched

    monkeypatch.setattr(sim, "calibration_schedule", authors)
    ds = twin_dataset(TwinConfig(seed=5, motion=MotionOptions(runs=("L_EF", "L_SA"))))
    E = {}
    for conv in ("palms_to_thighs", "authors"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FallbackWarning)
            r = reproduce(
                ds, ["m3-pure", "m4"], ["L_EF"], preset="paper", npose_convention=conv,
                progress=False,
            )  # fmt: skip
        assert r.npose_convention == conv
        E[conv] = dict(zip(r.tables.table1.method, r.tables.table1.E_mm, strict=True))
    assert E["authors"]["4"] < 0.5 * E["palms_to_thighs"]["4"], E
    assert E["authors"]["3-pure"] == pytest.approx(E["palms_to_thighs"]["3-pure"], rel=0.05)
    # "auto" finds the convention from the data (the two N-pose fields agree under it)
    with pytest.warns(FallbackWarning, match="chosen from the data: 'authors'"):
        r = reproduce(ds, ["m3-pure"], ["L_EF"], npose_convention="auto", progress=False)
    assert r.npose_convention == "authors"


@pytest.mark.parametrize("pose", ["thighs", "authors"])
def test_authors_model_follows_the_npose_convention(pose):
    """pepmodel.m's 5-DoF model assumes palms forward in the N-pose (pronation −π/2); on a
    subject standing palms to the thighs the N-pose pronation is 0. reproduce gives the model
    the convention's pronation: with the model alone (fitted mounting, no other authors'
    peculiarity) the right one halves the error or better, and authors_code gets it too."""
    from imututorial.methods import m5_dh_ukf as m5
    from imututorial.twin import MotionOptions, TwinConfig

    conv = {"thighs": "palms_to_thighs", "authors": "authors"}[pose]
    other = {"palms_to_thighs": "authors", "authors": "palms_to_thighs"}[conv]
    assert authors_npose_pronation("authors") == pytest.approx(-np.pi / 2)
    assert authors_npose_pronation("palms_to_thighs") == 0.0
    config = TwinConfig.noise_free(
        seed=4, motion=MotionOptions(runs=("L_EF",), slow=2, fast=0, pose_convention=pose)
    )
    ds = twin_dataset(config)
    model = m5.Params(model="authors_5dof", sensor_calibration="fit")
    E = {}
    for name, p in (
        ("convention", model),  # npose_pronation None: reproduce sets the convention's
        ("other", dataclasses.replace(model, npose_pronation=authors_npose_pronation(other))),
        ("authors_code", m5.Params.authors_code()),
        (
            "authors_code, pronation set",
            dataclasses.replace(
                m5.Params.authors_code(), npose_pronation=authors_npose_pronation(conv)
            ),
        ),
    ):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FallbackWarning)
            r = reproduce(
                ds, ["m5"], ["L_EF"], npose_convention=conv, progress=False, params={"m5": p}
            )
        assert r.presets["5"] == "custom"
        E[name] = r.evaluations[0].evaluation.E
    assert E["convention"] < 0.5 * E["other"], E
    assert E["convention"] < 30.0, E
    assert E["authors_code"] == E["authors_code, pronation set"], E


def test_authors_code_ablation_switches_one_departure_at_a_time():
    from imututorial.methods import m5_dh_ukf as m5
    from imututorial.twin import MotionOptions, TwinConfig

    departures = m5.authors_code_departures()
    # the presets' differences, including the ones the chapter discusses
    assert {"r_scale", "double_count", "gravity", "initial"} <= set(departures)
    base = m5.Params.authors_code()
    for name, p in m5.authors_code_ablation_params().items():
        changed = [
            f.name
            for f in dataclasses.fields(m5.Params)
            if getattr(p, f.name) != getattr(base, f.name)
        ]
        assert changed == [name]
        assert getattr(p, name) == getattr(m5.Params.paper(), name)
    # one slow and one fast repetition: measured, the authors' preset E = 242 mm and the
    # double count's dE = -135 mm (-282 mm on 2 slow and 1 fast), the largest of the departures
    ds = twin_dataset(TwinConfig(seed=6, motion=MotionOptions(runs=("L_SF",), slow=1, fast=1)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FallbackWarning)
        abl = authors_code_ablation(ds, ["L_SF"])
        ref = reproduce(ds, ["m5"], ["L_SF"], preset="authors_code", progress=False)
    assert list(abl.index) == ["none", *departures]
    E, dE = abl[("E_mm", "L_SF")], abl[("dE_mm", "L_SF")]
    assert np.isfinite(E).all() and (E > 0).all()
    assert E["none"] == ref.evaluations[0].evaluation.E  # the preset itself, as reproduce
    np.testing.assert_allclose(dE, E - E["none"])
    # the divergence test only flags: switching it off cannot move the wrist
    assert dE["nis_probability"] == 0.0
    # palms to the thighs, the model's N-pose is all zeros: the zero start is the N-pose
    assert dE["initial"] == 0.0
    # the double count costs accuracy on a shoulder run, and some departure costs > 50 mm
    assert dE["double_count"] < -20.0, dE.sort_values()
    assert dE.min() < -50.0, dE.sort_values()
    assert abl.loc["double_count", ("value", "authors_code")] == "True"
    assert abl.loc["double_count", ("value", "paper")] == "False"


def test_auto_convention_on_the_ordinary_twin(twin_dir: Path):
    with pytest.warns(FallbackWarning, match="chosen from the data: 'palms_to_thighs'"):
        r = reproduce(
            load_dataset(twin_dir), ["m3-pure"], ["L_EF"], npose_convention="auto",
            progress=False,
        )  # fmt: skip
    assert r.npose_convention == "palms_to_thighs"


def test_a_short_calibration_npose_is_derived_with_a_warning(twin_dir: Path, monkeypatch):
    ds = load_dataset(twin_dir)
    calib = dataclasses.replace(
        ds.calibration,
        segments={**ds.calibration.segments, "N": ds.calibration.segments["N"][:120]},
    )
    short = dataclasses.replace(ds, calibration=calib)
    with pytest.raises(ConfigurationError, match=r"npose_rows = 150:300 .* 1:120"):
        protocol_for(short, "L_EF", indices="paper")
    # the authors' calibration file (by content): its rows are checked, do not fit, and the
    # N-pose rows come from the data, with one warning
    _recognised(monkeypatch, "TwinS4")
    with pytest.warns(FallbackWarning, match=r"npose_rows 150:300 fails its check"):
        p = protocol_for(short, "L_EF")
    assert p.npose_rows is not None and p.npose_rows[1] <= 120
    assert dict(p.sources)["npose_rows"].startswith("derived (the paper's failed")


def test_arm_frames_sit_on_the_true_arm(twin_dir: Path):
    """The units' true frames and the Vicon clusters, relative to the true shoulder, lie on
    the reference arm of aligned_arms (the cluster rides on its unit)."""
    import numpy as np

    from imututorial.pipelines.reproduce import aligned_arms, arm_frames

    result = reproduce(load_dataset(twin_dir), ["m3-pure"], ["L_EF"], progress=False)
    _, (elbow, wrist) = aligned_arms(result, "L_EF")
    frames = arm_frames(result, "L_EF")
    assert {"units/L_upper_arm", "units/L_lower_arm", "vicon/L_upper_arm"} <= set(frames)
    assert not [k for k in frames if "/R_" in k]
    n = elbow.shape[0]
    for name, (pos, q, valid) in frames.items():
        assert pos.shape == (n, 3) and q.shape == (n, 4) and valid.shape == (n,), name
    upper = frames["units/L_upper_arm"][0]
    fore = frames["units/L_lower_arm"][0]

    # The upper-arm unit lies near the shoulder-elbow segment, the forearm unit near the
    # elbow-wrist segment (within 10 cm: units sit on the skin, off the bone line).
    def off_segment(p, a, b):
        ab = b - a
        s = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
        return np.linalg.norm(p - (a + s[:, None] * ab), axis=1)

    assert off_segment(upper, np.zeros_like(elbow), elbow).max() < 100.0
    assert off_segment(fore, elbow, wrist).max() < 100.0
    cluster, _, valid = frames["vicon/L_lower_arm"]
    assert np.linalg.norm(cluster[valid] - fore[valid], axis=1).max() < 100.0


def test_oracle_preset_feeds_methods_4_and_5_the_truth_and_says_so(twin_dir: Path):
    from imututorial.methods import METHODS
    from imututorial.methods.m4_chain_ekf import Params as P4
    from imututorial.methods.m5_dh_ukf import Params as P5
    from imututorial.pipelines.reproduce import ORACLE, preset_params

    ds = load_dataset(twin_dir)
    p4, got4 = preset_params(METHODS["m4"], ORACLE, ds, "L")
    p5, got5 = preset_params(METHODS["m5"], ORACLE, ds, "L")
    p3, got3 = preset_params(METHODS["m3-pure"], ORACLE, ds, "L")
    assert (got4, got5, got3) == ("oracle", "oracle", "paper")
    assert p4 == P4.oracle(ds.truth, "L") and p4 != P4.paper()
    assert p5 == P5.oracle(ds.truth, "L") and p5 != P5.paper()
    assert p3 == METHODS["m3-pure"].presets["paper"]()
    res = reproduce(ds, ["m3-pure", "m4"], ["L_EF"], preset=ORACLE, progress=False)
    m3, m4 = METHODS["m3-pure"].label, METHODS["m4"].label
    assert res.preset == ORACLE and res.presets == {m3: "paper", m4: "oracle"}
    assert any(m3 in n and "'paper' preset" in n for n in res.notes)
    assert not any(m4 in n and "'paper' preset" in n for n in res.notes)
    # the same run with the realistic defaults differs only in method 4's result
    nominal = reproduce(ds, ["m3-pure", "m4"], ["L_EF"], preset="paper", progress=False)
    e = {
        (r.method, p): r.evaluation.E
        for p, x in (("o", res), ("n", nominal))
        for r in x.evaluations
    }
    assert e[(m3, "o")] == pytest.approx(e[(m3, "n")], rel=1e-12)
    assert e[(m4, "o")] != pytest.approx(e[(m4, "n")], rel=1e-6)
    # a real data set has no truth: one clear error, before any computation
    real = dataclasses.replace(ds, kind="real", truth=None)
    with pytest.raises(ConfigurationError, match=r"preset 'oracle'.*real data set has none"):
        reproduce(real, ["m4"], ["L_EF"], preset=ORACLE, progress=False)
    with pytest.raises(ConfigurationError, match="real data set has none"):
        preset_params(METHODS["m4"], ORACLE, real, "L")


def test_cli_reproduce_oracle_says_which_preset_each_method_ran(
    twin_dir: Path, tmp_path: Path, capsys
):
    rc = main(
        [
            "reproduce",
            "--data",
            str(twin_dir),
            "--methods",
            "m3-pure,m4",
            "--runs",
            "L_EF",
            "--preset",
            "oracle",
            "--out",
            str(tmp_path / "out"),
            "--no-progress",
        ]
    )
    assert rc == 0
    captured = capsys.readouterr()
    assert "preset 'oracle'" in captured.out
    assert "3-pure has no 'oracle' variant" in captured.err and "'paper' preset" in captured.err
