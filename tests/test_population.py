"""Population evaluation (:mod:`imututorial.population`, ``imututorial evaluate``).

Small studies only: two subjects with short runs (two slow and one fast repetition), one fast
method, one run. The reproducibility tests compare exactly: every subject is computed from its
own seed, so 1 or 2 workers, joblib or Dask must give bit-identical tables.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from imututorial.cli import main
from imututorial.errors import ConfigurationError
from imututorial.methods import METHODS
from imututorial.population import (
    evaluate,
    evaluate_subject,
    subject_config,
    subject_seed,
    summarize,
    write_population,
)
from imututorial.twin.config import profile

SEED = 5
SETS = ["motion.slow=2", "motion.fast=1"]


def _small():
    cfg = profile("realistic")
    return cfg.replace(motion=dataclasses.replace(cfg.motion, slow=2, fast=1))


def _study(**kw):
    return evaluate(
        subjects=2,
        methods=["m1"],
        runs=["L_EF"],
        seed=SEED,
        config=_small(),
        progress=False,
        **kw,
    )


@pytest.fixture(scope="module")
def study():
    return _study(jobs=1)


# --------------------------------------------------------------------------------- seeds
def test_a_subject_seed_does_not_depend_on_the_study_size():
    ref = np.random.SeedSequence(7).spawn(10)[3].generate_state(1, np.uint32)[0]
    assert subject_seed(7, 3) == ref
    assert subject_seed(7, 3) == subject_seed(7, 3)
    assert len({subject_seed(7, i) for i in range(50)}) == 50
    assert subject_seed(8, 3) != subject_seed(7, 3)
    cfg = subject_config(_small(), 7, 3)
    assert cfg.seed == ref and cfg.motion.runs == _small().motion.runs  # every run performed
    with pytest.raises(ConfigurationError):
        subject_seed(7, -1)


# ------------------------------------------------------------------------------- summary
def test_summary_is_mean_sd_and_the_t_interval_of_the_mean():
    rng = np.random.default_rng(0)
    e = rng.normal(50, 10, 6)
    c = rng.uniform(0.5, 1.0, 6)
    df = pd.DataFrame(
        {
            "subject": range(6),
            "reference": "vicon",
            "method": "1",
            "run": "L_EF",
            "E_mm": e,
            "C": c,
        }
    )
    s = summarize(df).iloc[0]
    assert s.n == 6
    assert s.E_mm_mean == pytest.approx(e.mean()) and s.E_mm_sd == pytest.approx(e.std(ddof=1))
    lo, hi = stats.t.interval(0.95, 5, loc=e.mean(), scale=stats.sem(e))
    assert (s.E_mm_ci95_lo, s.E_mm_ci95_hi) == pytest.approx((lo, hi))
    lo, hi = stats.t.interval(0.95, 5, loc=c.mean(), scale=stats.sem(c))
    assert (s.C_ci95_lo, s.C_ci95_hi) == pytest.approx((lo, hi))
    one = summarize(df.iloc[:1]).iloc[0]  # the others failed: no spread, and n says so
    assert one.n == 1 and one.E_mm_mean == e[0]
    assert np.isnan([one.E_mm_sd, one.E_mm_ci95_lo, one.C_ci95_hi]).all()
    with pytest.raises(ConfigurationError, match="no results"):
        summarize(df.iloc[:0])


def test_bad_arguments_are_refused():
    with pytest.raises(ConfigurationError, match="at least 2 subjects"):
        evaluate(subjects=1, progress=False)
    with pytest.raises(ConfigurationError, match="unknown method"):
        evaluate(subjects=2, methods=["m9"], progress=False)
    with pytest.raises(ConfigurationError, match="unknown preset"):
        evaluate(subjects=2, preset="best-guess", progress=False)
    with pytest.raises(ConfigurationError, match="unknown run"):
        evaluate(subjects=2, runs=["L_XX"], progress=False)
    with pytest.raises(ConfigurationError, match="unknown twin profile"):
        evaluate("perfect", subjects=2, progress=False)
    with pytest.raises(ConfigurationError, match="cannot reach a Dask scheduler"):
        evaluate(subjects=2, scheduler="tcp://127.0.0.1:9", progress=False)


# -------------------------------------------------------------------------------- study
def test_the_study_reports_each_subject_against_vicon_and_truth(study):
    ps = study.per_subject
    assert sorted(ps.subject.unique()) == [0, 1]
    assert set(ps.reference) == {"vicon", "truth"} and set(ps.run) == {"L_EF"}
    assert study.failures.empty
    # two different subjects: different bodies, different errors
    bodies = ps.groupby("subject").upper_arm_m.first()
    assert bodies[0] != bodies[1]
    assert ps.E_mm.nunique() == 4
    assert np.isfinite(ps[["E_mm", "C"]].to_numpy()).all()
    s = study.summary
    assert list(s.n) == [2, 2]
    vic = s[s.reference == "vicon"].iloc[0]
    e = ps[ps.reference == "vicon"].E_mm
    assert vic.E_mm_mean == pytest.approx(e.mean())


def test_two_joblib_workers_give_identical_results(study):
    other = _study(jobs=2)
    pd.testing.assert_frame_equal(other.per_subject, study.per_subject, check_exact=True)
    pd.testing.assert_frame_equal(other.summary, study.summary, check_exact=True)


def test_a_dask_local_cluster_gives_identical_results(study):
    from distributed import LocalCluster

    # in-process workers reached over TCP on 127.0.0.1 (processes=False alone would use the
    # inproc:// transport, which does not take a host)
    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=False,
        protocol="tcp://",
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        other = _study(scheduler=cluster.scheduler_address)
    pd.testing.assert_frame_equal(other.per_subject, study.per_subject, check_exact=True)


def test_in_memory_equals_going_through_the_files(study):
    rows, failures = evaluate_subject(_small(), SEED, 1, ["m1"], ["L_EF"], in_memory=False)
    assert not failures
    files = pd.DataFrame(rows)
    mem = study.per_subject[study.per_subject.subject == 1].reset_index(drop=True)
    pd.testing.assert_frame_equal(files, mem, check_exact=True)


def test_a_method_that_fails_on_a_subject_is_recorded_not_hidden(monkeypatch):
    spec = METHODS["m1"]

    def boom(arm, params=None):
        raise ConfigurationError("diverged (test)")

    from imututorial.methods import base

    monkeypatch.setitem(base._REGISTRY, "m1", dataclasses.replace(spec, track=boom))
    rows, failures = evaluate_subject(_small(), SEED, 0, ["m1", "m3-pure"], ["L_EF"])
    assert failures == [{"subject": 0, "method": spec.label, "error": "diverged (test)"}]
    assert {r["method"] for r in rows} == {METHODS["m3-pure"].label}


def test_write_population(study, tmp_path):
    written = write_population(study, tmp_path)
    names = {p.name for p in written}
    assert names == {
        "population_per_subject.csv",
        "population_summary.csv",
        "population_summary.md",
        "population_E.png",
    }
    back = pd.read_csv(tmp_path / "population_summary.csv", dtype={"method": str})
    np.testing.assert_allclose(back.E_mm_mean, study.summary.E_mm_mean, rtol=1e-12)
    md = (tmp_path / "population_summary.md").read_text()
    vic = study.summary[study.summary.reference == "vicon"].iloc[0]
    assert f"{vic.E_mm_mean:.1f} ± {vic.E_mm_sd:.1f}" in md
    assert (tmp_path / "population_E.png").read_bytes()[:4] == b"\x89PNG"


# ---------------------------------------------------------------------------------- CLI
def test_cli_evaluate(study, tmp_path, capsys):
    args = ["evaluate", "--subjects", "2", "--methods", "m1", "--runs", "L_EF"]
    args += ["--seed", str(SEED), "--out", str(tmp_path), "--no-progress"]
    for s in SETS:
        args += ["--set", s]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "2 subjects" in out and "Written:" in out and " preset " in out
    back = pd.read_csv(tmp_path / "population_per_subject.csv", dtype={"method": str})
    np.testing.assert_allclose(back.E_mm, study.per_subject.E_mm, rtol=1e-12)
    assert set(back.preset) == {"authors_code"}
    assert "| method | preset | run |" in (tmp_path / "population_summary.md").read_text()


def test_cli_evaluate_bad_input_is_one_line(tmp_path, capsys):
    assert main(["evaluate", "--subjects", "1", "--out", str(tmp_path), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "at least 2 subjects" in err and "Traceback" not in err
    assert main(["evaluate", "--set", "subject.height=2", "--out", str(tmp_path)]) == 2
    assert "subject has no field 'height'" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # nothing half-written


def test_cli_help_lists_evaluate():
    from imututorial.cli import build_parser

    text = build_parser().format_help()
    assert "evaluate" in text and "95 % CI" in text


def test_oracle_preset_beside_the_defaults_per_subject():
    """``preset="oracle"``: method 4 gets each subject's true geometry, method 1 (no oracle
    variant) its paper preset, and the rows and the Markdown say which each ran."""
    kw = dict(subjects=2, methods=["m1", "m4"], runs=["L_EF"], seed=SEED, config=_small())
    oracle = evaluate(preset="oracle", progress=False, **kw)
    paper = evaluate(preset="paper", progress=False, **kw)
    m1, m4 = METHODS["m1"].label, METHODS["m4"].label
    got = oracle.per_subject.groupby("method").preset.unique()
    assert list(got[m1]) == ["paper"] and list(got[m4]) == ["oracle"]
    assert set(oracle.summary.preset) == {"paper", "oracle"}
    assert oracle.settings["preset"] == "oracle"
    key = ["reference", "method", "run", "subject"]
    o = oracle.per_subject.set_index(key).sort_index()
    p = paper.per_subject.set_index(key).sort_index()
    # method 1 is the same run; method 4's estimate changes with the geometry it is given
    np.testing.assert_array_equal(o.xs(m1, level="method").E_mm, p.xs(m1, level="method").E_mm)
    assert not np.allclose(o.xs(m4, level="method").E_mm, p.xs(m4, level="method").E_mm)
