"""The error budget (imututorial.pipelines.budget): its switches, its pairing of the subjects,
its signs and its output. Tiny sizes: one subject, one or two sources, method 1, a short
recording."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pandas as pd
import pytest

from imututorial.cli import main
from imututorial.errors import ConfigurationError
from imututorial.pipelines import budget as bd
from imututorial.pipelines.population import evaluate_subject, subject_config
from imututorial.twin import simulate_all
from imututorial.twin.config import profile
from imututorial.twin.subject import draw_subject
from tests.exercises.judge import judged

#: The checks this file judges (tests.exercises.judge): it computes their answers.
JUDGED = (
    "check_budget_all_row",
    "check_soft_tissue_doubling",
)
test_judge_right, test_judge_wrong, test_judge_branches = judged(JUDGED)

RUNS = ("L_EF",)
SHORT = {**bd.SHORT_RECORDING, "runs": RUNS}


def _short(cfg):
    return cfg.replace(motion=dataclasses.replace(cfg.motion, **SHORT))


def _baseline_noise(index: int):
    """Subject ``index``'s noise settings as the budget estimates them (its realistic N-pose)."""
    from imututorial.pipelines.population import memory_dataset
    from imututorial.pipelines.reproduce import noise_settings

    cfg = subject_config(_short(profile("realistic")), 0, index)
    return noise_settings(memory_dataset(cfg), RUNS)


@pytest.fixture(scope="module")
def small():
    """One subject, the Vicon lag alone, method 1 on a short L_EF."""
    return bd.budget(1, ["vicon_lag"], ["m1"], RUNS, motion=SHORT, progress=False)


def test_sources_are_the_differences_of_the_profiles():
    realistic, ideal = profile("realistic"), profile("ideal")
    only_realistic = [s for s in bd.SOURCES if bd._state(ideal, s) == "off"]
    shared = [s for s in bd.SOURCES if bd._state(ideal, s) == "on"]
    assert set(only_realistic) | set(shared) == set(bd.SOURCES)
    assert set(shared) == {"sensor", "mounting", "vicon_noise", "camera", "tape"}
    # switching off every source ideal does not have turns realistic into ideal
    assert bd.switch(realistic, only_realistic, False) == ideal
    # every source off: the noise-free profile with the others' trunk sway (not an error)
    nf = profile("noise-free")
    clean = nf.replace(motion=dataclasses.replace(nf.motion, trunk_sway_deg=1.0))
    assert bd.switch(realistic, bd.ALL, False) == clean == bd.switch(ideal, bd.ALL, False)
    # on: the values of realistic
    assert bd.switch(ideal, bd.ALL, True) == realistic


def test_a_switch_leaves_the_other_sources_draws_unchanged():
    base = _short(subject_config(profile("realistic"), 0, 3))
    ref = draw_subject(base)
    no_carry = draw_subject(bd.switch(base, "carrying_angle", False))
    assert no_carry.anthropometry.carrying_angle_deg == 0.0
    assert no_carry.stature_m == ref.stature_m and no_carry.placement == ref.placement
    assert no_carry.axial_lag == ref.axial_lag
    no_body = draw_subject(bd.switch(base, "body_length", False))
    assert no_body.placement == ref.placement and no_body.vicon_lag_samples == ref.vicon_lag_samples
    for name, off in ref.cluster_offset_m.items():
        np.testing.assert_array_equal(no_body.cluster_offset_m[name], off)
    sessions = simulate_all(base)
    for source, same in (("sensor", "vicon"), ("vicon_noise", "imu"), ("mounting", "vicon")):
        other = simulate_all(bd.switch(base, source, False))["analysis"]
        a = sessions["analysis"]
        if source == "mounting":  # the motion (schedules after the mounting draws) is the same
            for k in ("joints/L_elbow_flexion", "joints/lumbar_flexion"):
                np.testing.assert_array_equal(other.truth[k], a.truth[k])
            continue
        for unit, mat in getattr(a, same).items():
            np.testing.assert_array_equal(getattr(other, same)[unit], mat, err_msg=(source, unit))
        if source == "vicon_noise":  # the camera's pixel noise comes after the Vicon's
            np.testing.assert_array_equal(other.camera["L_wrist"], a.camera["L_wrist"])


def test_pairs_and_their_configurations(small):
    pairs = small.pairs.set_index(["background", "source"])
    assert pairs.loc[("realistic", "vicon_lag")].tolist() == [
        True,
        "realistic",
        "realistic without vicon_lag",
    ]
    # ideal has no lag: on alone = ideal with the lag, compared with ideal itself
    assert pairs.loc[("ideal", "vicon_lag")].tolist() == [False, "ideal with vicon_lag", "ideal"]
    assert pairs.loc[("realistic", "all")].tolist() == [True, "realistic", "all off"]
    assert ("ideal", "all") not in pairs.index
    assert small.settings["configs"] == 5 == small.per_subject.config.nunique()


def test_budget_deltas_are_differences_of_the_runs(small):
    e = small.per_subject.set_index(["config", "reference", "method", "run"]).E_mm
    d = small.deltas.set_index(["background", "source", "reference", "method", "run"])
    for ref in ("vicon", "truth"):
        for bg, on, off in (
            ("realistic", "realistic", "realistic without vicon_lag"),
            ("ideal", "ideal with vicon_lag", "ideal"),
        ):
            want = e[(on, ref, "1", "L_EF")] - e[(off, ref, "1", "L_EF")]
            got = d.loc[(bg, "vicon_lag", ref, "1", "L_EF")]
            assert got.dE_mm == pytest.approx(want, abs=1e-12)
            assert got.E_on_mm == pytest.approx(e[(on, ref, "1", "L_EF")])
    s = small.summary.set_index(["background", "source", "reference", "method", "run"])
    row = s.loc[("realistic", "vicon_lag", "vicon", "1", "L_EF")]
    assert row.n == 1 and np.isnan(row.dE_sd_mm)  # one subject: no spread
    assert row.E_background_mean_mm == pytest.approx(e[("realistic", "vicon", "1", "L_EF")])
    assert row.share == pytest.approx(row.dE_mean_mm / row.E_background_mean_mm)


def test_vicon_lag_adds_error_against_vicon_only(small):
    d = small.deltas.set_index(["background", "source", "reference"]).dE_mm
    for bg in bd.BACKGROUNDS:
        # the lag delays the Vicon record: E against it changes (a filter that lags the arm
        # itself can even agree better with a delayed reference) ...
        assert abs(d[(bg, "vicon_lag", "vicon")]) > 0.01
        # ... and the units' data, so E against the true wrist, do not change at all
        assert d[(bg, "vicon_lag", "truth")] == 0.0


def test_switching_off_what_is_off_changes_nothing(small):
    """A source already off in ideal switched off (and one already on switched on) is the ideal
    run itself: ΔE = 0 exactly."""
    ideal = _short(profile("ideal"))
    assert bd.switch(ideal, "vicon_lag", False) == ideal
    assert bd.switch(ideal, "sensor", True) == ideal
    rows, failures = evaluate_subject(
        bd.switch(ideal, "soft_tissue", False),
        0,
        0,
        ["m1"],
        RUNS,
        "authors_code",
        noise=_baseline_noise(0),
    )
    assert not failures
    got = pd.DataFrame(rows).set_index(["reference", "method", "run"]).E_mm
    ref = small.per_subject[small.per_subject.config == "ideal"]
    want = ref.set_index(["reference", "method", "run"]).E_mm
    pd.testing.assert_series_equal(got.sort_index(), want.sort_index(), check_exact=True)


def test_top_sources_and_tornado(small):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    top = bd.top_sources(small, 3)
    assert top.source.tolist() == ["vicon_lag"] and top["rank"].tolist() == [1]
    fig = bd.plot_tornado(small)
    assert len(fig.axes) == 1 and fig.axes[0].get_title() == "method 1"
    plt.close(fig)


def test_bad_names_are_our_errors():
    with pytest.raises(ConfigurationError, match=r"unknown error source.*'nope'"):
        bd.budget(1, ["nope"], ["m1"], RUNS, motion=SHORT, progress=False)
    with pytest.raises(ConfigurationError, match="unknown error source"):
        bd.switch(profile("ideal"), ["sensor", "nope"], False)
    with pytest.raises(ConfigurationError, match="unknown method"):
        bd.budget(1, ["vicon_lag"], ["m99"], RUNS, progress=False)
    with pytest.raises(ConfigurationError, match="not performed"):
        bd.budget(1, ["vicon_lag"], ["m1"], ["L_SF"], motion=SHORT, progress=False)
    with pytest.raises(ConfigurationError, match="motion changes"):
        bd.budget_configs(["vicon_lag"], {"no_such_field": 1})


def test_cli_writes_the_complete_output(tmp_path, capsys):
    out = tmp_path / "budget"
    argv = ["budget", "--subjects", "1", "--methods", "m1", "--runs", "L_EF", "--short"]
    code = main([*argv, "--sources", "vicon_lag", "--out", str(out), "--no-progress"])
    assert code == 0
    names = {
        "budget_per_subject.csv",
        "budget_deltas.csv",
        "budget_summary.csv",
        "budget_summary.md",
        "budget_tornado.png",
        "datapackage.json",
    }
    # no temporary file left behind; the manifest lists what was written
    assert {p.name for p in out.iterdir()} == {*names, "imututorial-manifest.json"}
    printed = capsys.readouterr().out
    assert "vicon_lag" in printed and "Written:" in printed
    summary = pd.read_csv(out / "budget_summary.csv")
    assert set(summary.background) == {"realistic", "ideal"}
    assert set(summary.source) == {"vicon_lag", "all"}
    package = json.loads((out / "datapackage.json").read_text())
    for res in package["resources"]:
        header = pd.read_csv(out / res["path"], nrows=0).columns.tolist()
        assert header == [f["name"] for f in res["schema"]["fields"]]
    import frictionless

    report = frictionless.validate(str(out / "datapackage.json"))
    assert report.valid, report.flatten(["rowNumber", "fieldName", "type", "note"])
    assert (out / "budget_tornado.png").read_bytes()[:4] == b"\x89PNG"


def test_cli_bad_source_writes_nothing(tmp_path, capsys):
    out = tmp_path / "nothing"
    code = main(["budget", "--subjects", "1", "--sources", "sensor,nope", "--out", str(out)])
    assert code == 2
    assert "unknown error source(s) ['nope']" in capsys.readouterr().err
    assert not out.exists()


def test_exercise_check_budget_all_row(small):
    from imututorial.exercises import check_budget_all_row

    e = small.per_subject[small.per_subject.reference == "vicon"]
    e = e.set_index(["config", "subject", "method", "run"]).E_mm
    right = (e.xs("realistic") - e.xs("all off")).groupby(level="method").mean().to_dict()
    assert right.keys() == {"1"}
    fb = check_budget_all_row(small, right)
    assert fb.ok and "compare it with the budget's 'all' row" in fb.message
    flipped = {m: -v for m, v in right.items()}
    assert "sign is flipped" in check_budget_all_row(small, flipped).message
    assert not check_budget_all_row(small, {"2": 1.0})
    assert not check_budget_all_row("not a result", right)


def test_exercise_check_soft_tissue_doubling():
    from imututorial.exercises import check_soft_tissue_doubling, limits

    ideal = _short(profile("ideal"))
    rows = {}
    for name, cfg in (("ideal", ideal), ("on", bd.switch(ideal, "soft_tissue", True))):
        got, _ = evaluate_subject(cfg, 0, 0, ["m4"], RUNS, "authors_code")
        rows[name] = next(r["E_mm"] for r in got if r["reference"] == "truth")
    normal, double = limits._doubling()
    assert normal == pytest.approx(rows["on"] - rows["ideal"], abs=1e-9)
    assert check_soft_tissue_doubling({"normal": normal, "double": double})
    assert not check_soft_tissue_doubling({"normal": normal + 1.0, "double": double})
    assert not check_soft_tissue_doubling([normal, double])


def test_budget_does_not_depend_on_the_workers(small):
    two = bd.budget(1, ["vicon_lag"], ["m1"], RUNS, motion=SHORT, jobs=2, progress=False)
    pd.testing.assert_frame_equal(two.per_subject, small.per_subject)
    pd.testing.assert_frame_equal(two.summary, small.summary)


def _record_noise(monkeypatch) -> dict[str, list[np.ndarray]]:
    """Record the measurement covariance ``R`` every filter of methods 1, 2 and 5 is run with
    (the matrices handed to their loops, not the calibration they started from)."""
    from imututorial.methods.m1_kf_quest import _fast as fast1
    from imututorial.methods.m2_quat_ekf import _fast as fast2
    from imututorial.methods.m5_dh_ukf import _engine as m5_engine  # where _setup calls _noise

    used: dict[str, list[np.ndarray]] = {"m1": [], "m2": [], "m5": []}
    loop1, loop2, noise5 = fast1.filter_loop, fast2.filter_loop, m5_engine._noise

    def rec1(x, P, A, z, usable, Q, R, *rest):
        used["m1"].append(np.array(R))
        return loop1(x, P, A, z, usable, Q, R, *rest)

    def rec2(loop):
        used["m2"].append(np.array(loop.R))
        return loop2(loop)

    def rec5(*args, **kwargs):
        R = noise5(*args, **kwargs)
        used["m5"].append(np.array(R))
        return R

    monkeypatch.setattr(fast1, "filter_loop", rec1)
    monkeypatch.setattr(fast2, "filter_loop", rec2)
    monkeypatch.setattr(m5_engine, "_noise", rec5)
    return used


def test_noise_off_leaves_every_filters_settings_unchanged(monkeypatch):
    """Switching the sensor noise off changes the data only: each filter of methods 1, 2 and 5
    runs with the noise settings of the subject's realistic N-pose in every configuration
    (one subject, so every call of a method and segment must see the same R)."""
    used = _record_noise(monkeypatch)
    result = bd.budget(1, ["sensor"], ["m1", "m2", "m5"], RUNS, motion=SHORT, progress=False)
    assert result.failures.empty
    n_configs = result.settings["configs"]
    assert n_configs >= 4 and result.settings["noise"] == "baseline"
    for name, per_segment in (("m1", 2), ("m2", 2), ("m5", 1)):
        calls = used[name]
        assert len(calls) == n_configs * per_segment, name
        distinct = {R.tobytes() for R in calls}
        assert len(distinct) == per_segment, f"{name}: {len(distinct)} different R"
    # the rows compared: E changes (the data do) while R does not
    e = result.per_subject.set_index(["config", "reference", "method"]).E_mm
    assert e[("realistic", "truth", "1")] != e[("realistic without sensor", "truth", "1")]
    # the old rule, each configuration its own N-pose statistics, does change them
    for v in used.values():
        v.clear()
    own = bd.budget(1, ["sensor"], ["m1"], RUNS, motion=SHORT, progress=False, noise="own")
    assert own.settings["noise"] == "own"
    assert len({R.tobytes() for R in used["m1"]}) > 2


def test_given_noise_settings_reach_the_methods_and_are_reported():
    from imututorial.calibration import NoiseSettings
    from imututorial.pipelines.population import memory_dataset
    from imututorial.pipelines.reproduce import reproduce

    base = _baseline_noise(0)["L_EF"]
    assert "TwinS4.mat q.seg.N" in base.source
    data = memory_dataset(
        subject_config(_short(bd.switch(profile("realistic"), "sensor", False)), 0, 0)
    )
    with pytest.warns():  # the short session's magnetometer fits fall back (noted)
        own = reproduce(data, ["m1"], RUNS, progress=False)
        given = reproduce(data, ["m1"], RUNS, progress=False, noise=base)
    assert not own.noise["L_EF"].equals(base)  # noise off: its own rest is noise-free
    assert given.noise["L_EF"] is base and given.noise["L_EF"].equals(base)
    cal = given.calibrations["L_EF"]
    assert NoiseSettings.of(cal).equals(base)
    e_own, e_given = (r.evaluations[0].evaluation.E for r in (own, given))
    assert e_own != e_given
    only_upper = NoiseSettings({"upper_arm": base.covariances["upper_arm"]}, "test")
    with pytest.raises(ConfigurationError, match=r"no covariances of segment\(s\) \['forearm'"):
        only_upper.apply(cal)
