"""Population evaluation (:mod:`imututorial.pipelines.population`, ``imututorial evaluate``).

Small studies only: two subjects with short runs (two slow and one fast repetition), one fast
method (and method 4 for the oracle of the chapters' comparison), one run. The
reproducibility tests compare exactly: every subject is computed from its own seed, so 1 or
2 workers, joblib or Dask must give bit-identical tables.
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
from imututorial.pipelines.population import (
    MethodComparison,
    compare_methods,
    evaluate,
    evaluate_subject,
    holm,
    prediction_interval,
    subject_config,
    subject_seed,
    summarize,
    twin_vs_paper,
    write_population,
)
from imututorial.twin.config import profile
from tests.conftest import ROOT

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


def test_bad_arguments_are_refused(monkeypatch):
    from imututorial.pipelines import population

    # nothing listens on port 9: refused after the wait, whatever its length (10 s by default)
    monkeypatch.setattr(population._stream, "SCHEDULER_TIMEOUT_S", 1)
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
    # the subjects perform only the run evaluated
    elbow = _small().replace(motion=dataclasses.replace(_small().motion, runs=("L_EF",)))
    kw = dict(subjects=2, methods=["m1", "m4"], runs=["L_EF"], seed=SEED, config=elbow)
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


# ------------------------------------------------------------ the chapters' comparison
CMP = dict(methods=["m1", "m4"], runs=["L_EF"], subjects=2, seed=SEED, repetitions=(2, 1))


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("population-cache")


@pytest.fixture(scope="module")
def comparison(cache_dir):
    """Two subjects, methods 1 and 4 on a short L_EF (and method 6, beyond the paper, by
    default), computed serially into a cache."""
    return compare_methods("m4", jobs=1, cache_dir=cache_dir, **CMP)


def test_compare_methods_evaluates_every_preset_and_the_oracle_apart(comparison):
    c = comparison
    assert not c.cached and c.cache_file is not None and c.cache_file.is_file()
    assert c.n == 2 and c.focus == ("4",) and c.failures.empty
    assert c.settings["repetitions"] == [2, 1] and c.settings["oracle"] == ["m4"]
    assert c.settings["beyond"] == {"m6": "offline"}  # its own default preset, no oracle
    ps = c.per_subject
    got = ps.groupby("method").preset.unique().map(sorted).to_dict()
    assert got == {
        "1": ["authors_code", "paper"],
        "4": ["authors_code", "oracle", "paper"],
        "6": ["offline"],
    }
    assert sorted(ps.subject.unique()) == [0, 1] and set(ps.run) == {"L_EF"}
    # the subjects perform only the evaluated run, with the chapters' repetitions
    assert ps.seed.nunique() == 2
    # method 4's two presets are one parameter set: one run, its rows under both names
    key = ["reference", "subject", "run"]
    m4 = ps[ps.method == "4"]
    a = m4[m4.preset == "paper"].set_index(key)[["E_mm", "C"]].sort_index()
    b = m4[m4.preset == "authors_code"].set_index(key)[["E_mm", "C"]].sort_index()
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    o = m4[m4.preset == "oracle"].set_index(key)[["E_mm", "C"]].sort_index()
    assert not np.allclose(o.E_mm, a.E_mm)  # the true geometry changes the estimate
    m1 = ps[ps.method == "1"]
    assert not np.allclose(
        m1[m1.preset == "paper"].E_mm.to_numpy(), m1[m1.preset == "authors_code"].E_mm.to_numpy()
    )


def test_a_comparison_equals_evaluate_on_the_same_subjects(comparison):
    """The same pipeline as :func:`evaluate`: one preset of the comparison is `evaluate` with
    that preset on the subjects the comparison simulates."""
    cfg = profile("realistic")
    cfg = cfg.replace(motion=dataclasses.replace(cfg.motion, runs=("L_EF",), slow=2, fast=1))
    paper = evaluate(
        subjects=2,
        methods=["m1"],
        runs=["L_EF"],
        seed=SEED,
        config=cfg,
        preset="paper",
        progress=False,
    )
    mine = comparison.per_subject
    mine = mine[(mine.method == "1") & (mine.preset == "paper")].reset_index(drop=True)
    pd.testing.assert_frame_equal(mine, paper.per_subject, check_exact=True)


def test_the_comparison_tables(comparison):
    c = comparison
    vic = c.table("vicon")
    assert list(vic.index) == [
        ("4", "paper"),
        ("4", "authors_code"),
        ("1", "paper"),
        ("1", "authors_code"),
    ]  # the chapter's method first, the oracle apart
    s = c.summary.set_index(["reference", "method", "preset", "run"])
    cell = s.loc[("vicon", "1", "paper", "L_EF")]
    assert vic.loc[("1", "paper"), ("L_EF", "E (mm)")] == (
        f"{cell.E_mm_mean:.1f} ± {cell.E_mm_sd:.1f}"
    )
    assert vic.loc[("1", "paper"), ("L_EF", "C")] == f"{cell.C_mean:.2f} ± {cell.C_sd:.2f}"
    assert (vic[("", "subjects")] == 2).all()
    orc = c.oracle_table("truth")
    assert list(orc.index) == ["4"]
    g = c.oracle_gain("4", "truth")
    ps = c.per_subject.query("reference == 'truth' and method == '4'")
    d = (
        ps[ps.preset == "paper"].set_index("subject").E_mm
        - ps[ps.preset == "oracle"].set_index("subject").E_mm
    )
    assert g.loc["L_EF", "diff_mean"] == pytest.approx(d.mean())
    assert g.loc["L_EF", "diff_sd"] == pytest.approx(d.std(ddof=1))
    lo, hi = stats.t.interval(0.95, 1, loc=d.mean(), scale=stats.sem(d))
    assert (g.loc["L_EF", "diff_lo"], g.loc["L_EF", "diff_hi"]) == pytest.approx((lo, hi))
    assert orc.loc["4", ("L_EF", "paper − oracle")] == f"{d.mean():.1f} ± {d.std(ddof=1):.1f}"
    assert "paired difference (paper − oracle)" in c.describe_oracle("4")
    with pytest.raises(ConfigurationError, match="no oracle"):
        c.oracle_gain("1")
    with pytest.raises(ConfigurationError, match="reference"):
        c.table("camera")


def test_the_standing_agrees_with_the_summary(comparison):
    c = comparison
    st = c.standing("1", preset="paper", reference="truth")
    means = (
        c.summary.query("reference == 'truth' and preset == 'paper'")
        .groupby("method")
        .E_mm_mean.mean()
    )  # one run: the run average is the run
    assert st.mean == pytest.approx(means["1"]) and st.of == 2 and st.n == 2
    assert st.rank == 1 + int((means.drop("1") < means["1"]).sum())
    assert st.best == means.idxmin() and st.best_mean == pytest.approx(means.min())
    ps = c.per_subject.query("reference == 'truth' and preset == 'paper'")
    d = (
        ps[ps.method == "4"].set_index("subject").E_mm
        - ps[ps.method == "1"].set_index("subject").E_mm
    )
    row = st.table.loc["4"]
    assert row.diff_mean == pytest.approx(d.mean())
    lo, hi = stats.t.interval(0.95, 1, loc=d.mean(), scale=stats.sem(d))
    assert (row.diff_lo, row.diff_hi) == pytest.approx((lo, hi))
    p = stats.ttest_1samp(d, 0.0).pvalue
    assert st.family == 1 and row.p == pytest.approx(p) and row.p_holm == pytest.approx(p)
    verdict = "not separated" if p >= 0.05 else "lower" if d.mean() < 0 else "higher"
    assert row.verdict == verdict
    assert {"lower": st.lower, "higher": st.higher, "not separated": st.unresolved}[verdict] == (
        "4",
    )
    text = st.describe()
    assert (f"{st.mean:.1f} mm" in text) and ("lowest" in text)
    with pytest.raises(ConfigurationError, match="has no"):
        c.standing("5")


def test_the_population_figure_shows_one_preset(comparison, study):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from imututorial.pipelines.population import plot_population

    c = comparison
    with pytest.raises(ConfigurationError, match="several presets per method"):
        plot_population(c, reference="truth")  # paper, authors_code and oracle rows of m4
    with pytest.raises(ConfigurationError, match="no rows"):
        plot_population(c, reference="truth", preset="best")
    with pytest.raises(ConfigurationError, match="reference"):
        plot_population(c, reference="camera")
    fig = plot_population(c, reference="truth", preset="paper")
    (ax,) = fig.axes  # one run
    cells = c.summary.query("reference == 'truth' and preset == 'paper' and run == 'L_EF'")
    assert [t.get_text() for t in ax.get_xticklabels()] == list(cells.method)
    heights = [bar.get_height() for bar in ax.patches]
    np.testing.assert_allclose(heights, cells.E_mm_mean)
    assert ax.get_title() == "L_EF (paper preset)" and "true wrist" in ax.get_ylabel()
    plt.close(fig)
    fig = plot_population(study)  # one preset per method: no choice needed
    assert [t.get_text() for t in fig.axes[0].get_xticklabels()] == ["1"]
    plt.close(fig)


def test_the_comparison_is_the_same_with_two_workers(comparison):
    other = compare_methods("m4", jobs=2, **CMP)  # no cache: computed again
    assert not other.cached and other.cache_file is None
    pd.testing.assert_frame_equal(other.per_subject, comparison.per_subject, check_exact=True)
    pd.testing.assert_frame_equal(other.summary, comparison.summary, check_exact=True)


def test_a_cached_comparison_is_reused(comparison, cache_dir, monkeypatch):
    from imututorial.pipelines.population import _chapters

    def boom(args):
        raise AssertionError("computed again")

    # the part whose compare_methods computes the subjects
    monkeypatch.setattr(_chapters, "_comparison_task", boom)
    again = compare_methods("m1", jobs=1, cache_dir=cache_dir, **CMP)  # another focus
    assert again.cached and again.cache_file == comparison.cache_file
    assert again.seconds == comparison.seconds and again.focus == ("1",)
    pd.testing.assert_frame_equal(again.per_subject, comparison.per_subject, check_exact=True)
    pd.testing.assert_frame_equal(again.summary, comparison.summary, check_exact=True)
    pd.testing.assert_frame_equal(again.failures, comparison.failures, check_exact=True)
    assert again.table("truth").index[0] == ("1", "paper")
    # workers are not part of the key: the results do not depend on them
    assert compare_methods(jobs=2, cache_dir=cache_dir, **CMP).cached
    with pytest.raises(AssertionError, match="computed again"):  # other settings: computed
        compare_methods(jobs=1, cache_dir=cache_dir, **{**CMP, "seed": SEED + 1})


def test_a_stale_cache_is_not_reused(comparison, tmp_path, monkeypatch):
    import json
    import shutil

    from imututorial.pipelines.population import _cache, _chapters

    path = tmp_path / comparison.cache_file.name
    shutil.copy(comparison.cache_file, path)
    assert compare_methods(jobs=1, cache_dir=tmp_path, **CMP).cached
    calls, done = [], {}
    real = _chapters._comparison_task

    def counted(args):
        calls.append(args[2])
        done[args[2]] = real(args)
        return done[args[2]]

    def replayed(args):  # what counted computed for this subject: the call is what is tested
        calls.append(args[2])
        return done[args[2]]

    monkeypatch.setattr(_chapters, "_comparison_task", counted)
    # the code changed: the same settings give another key, so another file, computed anew
    monkeypatch.setattr(_cache, "code_fingerprint", lambda: "other code")  # the key's
    fresh = compare_methods(jobs=1, cache_dir=tmp_path, **CMP)
    assert not fresh.cached and calls == [0, 1] and fresh.cache_file != path
    assert json.loads(fresh.cache_file.read_text())["key"]["code"] == "other code"
    pd.testing.assert_frame_equal(fresh.per_subject, comparison.per_subject, check_exact=True)
    monkeypatch.undo()
    monkeypatch.setattr(_chapters, "_comparison_task", replayed)
    # a file at the right place whose stored key differs (e.g. written by other code) is
    # computed again and overwritten, and so is an unreadable one
    payload = json.loads(path.read_text())
    payload["key"]["subjects"] = 3
    path.write_text(json.dumps(payload))
    calls.clear()
    redone = compare_methods(jobs=1, cache_dir=tmp_path, **CMP)
    assert not redone.cached and calls == [0, 1]
    assert json.loads(path.read_text())["key"]["subjects"] == 2
    path.write_text('{"key": ')
    calls.clear()
    assert not compare_methods(jobs=1, cache_dir=tmp_path, **CMP).cached and calls == [0, 1]
    assert compare_methods(jobs=1, cache_dir=tmp_path, **CMP).cached


def test_the_code_fingerprint_follows_the_package_files(tmp_path, monkeypatch):
    import imututorial
    from imututorial.pipelines.population import code_fingerprint

    pkg = tmp_path / "pkg"
    (pkg / "__pycache__").mkdir(parents=True)
    (pkg / "__init__.py").write_text("x = 1\n")
    (pkg / "data.csv").write_text("a,b\n")
    monkeypatch.setattr(imututorial, "__file__", str(pkg / "__init__.py"))
    first = code_fingerprint()
    (pkg / "__pycache__" / "x.cpython-311.pyc").write_bytes(b"compiled")
    assert code_fingerprint() == first  # byte code is not the code
    (pkg / "data.csv").write_text("a,c\n")
    assert code_fingerprint() != first
    monkeypatch.undo()
    assert code_fingerprint() == code_fingerprint()


def test_compare_methods_refuses_bad_arguments():
    import inspect

    from imututorial.pipelines.reproduce import reproduce

    with pytest.raises(ConfigurationError, match="at least 2 subjects"):
        compare_methods(subjects=1)
    with pytest.raises(ConfigurationError, match="unknown method"):
        compare_methods("m9")
    with pytest.raises(ConfigurationError, match="not among the methods"):
        compare_methods("m5", methods=["m1"])
    with pytest.raises(ConfigurationError, match="not among the methods"):
        compare_methods("m6", beyond=False)
    with pytest.raises(ConfigurationError, match="presets"):
        compare_methods(presets=("best",))
    with pytest.raises(ConfigurationError, match="unknown run"):
        compare_methods(runs=["L_XX"])
    if "engine" not in inspect.signature(reproduce).parameters:
        with pytest.raises(ConfigurationError, match="no engine choice"):
            compare_methods(engine="numba")


def test_every_method_chapter_shows_the_population_section():
    """The same section in each method chapter, from the one library function and its cache
    (the chapters execute in ``book/``, the cache is the checkout's ``_build``)."""

    from imututorial.pipelines.population import CHAPTER_CACHE_DIR

    book = ROOT / "book"
    chapters = sorted(book.glob("method[1-5]-*.md"))
    assert len(chapters) == 5
    for path in chapters:
        text = path.read_text()
        assert text.count("\n## Beside the other methods, over a population\n") == 1, path.name
        assert text.count("population_section(") == 1, path.name
        assert "compare_methods(" not in text, path.name
        assert "cache_dir=CHAPTER_CACHE_DIR)" in text, path.name
    # the comparison chapter reads the same population (no focus method), not one of its own
    text = (book / "all-methods.md").read_text()
    assert text.count("compare_methods(None, cache_dir=CHAPTER_CACHE_DIR)") == 1
    assert "evaluate(" not in text
    # method 6 (beyond the paper) reads the same population, beside method 4
    text = (book / "method6-smoother.md").read_text()
    assert text.count("\n## Beside method 4, over a population\n") == 1
    assert text.count('paired_section("m6", ("m4", "paper"), prefix="pm6", cache_dir=') == 1
    assert "cache_dir=CHAPTER_CACHE_DIR)" in text and "compare_methods(" not in text
    assert (book / CHAPTER_CACHE_DIR).resolve() == book.parent / "_build" / "population-cache"


def test_the_chapters_section_shows_and_glues_the_cached_comparison(comparison, cache_dir, capsys):
    """The method chapters' section (imututorial.booktools.population) reads the comparison
    back and glues what it says, from the same library calls a chapter made itself."""
    from imututorial.booktools.population import paired_section, population_section

    c = comparison
    s = population_section("m4", cache_dir=cache_dir, **CMP)
    assert s.comparison.cached and s.comparison.cache_file == c.cache_file
    titles = [t for t, _ in s.tables]
    assert titles[0].startswith("E (mm) and C against the Vicon wrist") and titles[2] is None
    pd.testing.assert_frame_equal(s.tables[0][1], c.table("vicon"))
    pd.testing.assert_frame_equal(s.tables[1][1], c.table("truth"))
    pd.testing.assert_frame_equal(s.tables[3][1], c.oracle_table())
    assert list(s.tables[2][1].index.names) == ["method", "preset", "vs"]
    assert s.glue == {
        "pc_4_paper": c.standing("4", preset="paper").describe(),
        "pc_4_authors_code": c.standing("4", preset="authors_code").describe(),
        "pc_oracle": c.describe_oracle("4"),
        "pc_n": "2",
        "pc_slow": "2",
        "pc_fast": "1",
        "pc_failures": "0",
    }
    assert s.header == (
        "2 subjects, runs L_EF with 2 slow and 1 fast repetitions; read back from this "
        f"build's cache ({c.seconds:.0f} s of computation)"
    )
    # a method without an oracle preset: no oracle table, no pc_oracle
    s1 = population_section("m1", cache_dir=cache_dir, **CMP)
    assert len(s1.tables) == 3 and "pc_oracle" not in s1.glue and "pc_1_paper" in s1.glue
    s1.show()
    shown = capsys.readouterr().out
    assert shown.startswith(s1.header + "\n") and titles[1] in shown
    # method 6 beside method 4's paper preset, subject by subject
    p = paired_section("m6", ("m4", "paper"), prefix="pm6", cache_dir=cache_dir, **CMP)
    pair = c.paired("4", "paper", "6", "offline", reference="truth")
    avg = pair.loc["mean of runs"]
    assert list(p.tables[1][1].columns[:2]) == ["n", "method 4"]
    assert p.comparison.cached and p.comparison.focus == ("6",)
    pd.testing.assert_frame_equal(p.tables[0][1], p.comparison.table("truth", beyond=True))
    assert p.glue == {
        "pm6_n": "2",
        "pm6_slow": "2",
        "pm6_fast": "1",
        "pm6_subjects": f"{int(avg.n)}",
        "pm6_m4": f"{avg.a:.1f}",
        "pm6_m6": f"{avg.b:.1f}",
        "pm6_diff": f"{avg.diff_mean:.1f}",
        "pm6_diff_ci": f"{avg.diff_lo:.1f} to {avg.diff_hi:.1f}",
        "pm6_describe": c.describe_paired("4", "paper", "6", "offline"),
        "pm6_failures": "0",
    }


def test_a_method_that_fails_everywhere_stays_in_the_comparison(monkeypatch):
    from imututorial.methods import base

    spec = METHODS["m1"]

    def boom(arm, params=None):
        raise ConfigurationError("diverged (test)")

    monkeypatch.setitem(base._REGISTRY, "m1", dataclasses.replace(spec, track=boom))
    c = compare_methods(**{**CMP, "methods": ["m1", "m3-pure"]}, beyond=False, jobs=1)
    assert len(c.failures) == 4  # two subjects, two presets
    assert set(c.failures.preset) == {"paper", "authors_code"}
    assert set(c.failures.error) == {"diverged (test)"}
    tab = c.table("truth")
    assert (tab.loc[spec.label] == "failed").drop(columns=("", "subjects")).all().all()
    assert (tab.loc[spec.label][("", "subjects")] == 0).all()
    assert (tab.loc["3-pure"][("", "subjects")] == 2).all()
    assert c.standing("3-pure").of == 1


# ------------------------------------------------------------- beyond the paper (method 6)
def test_method_6_is_in_the_comparison_apart_from_the_main_presets(comparison, cache_dir):
    c = comparison
    vic = c.table("vicon")
    assert "6" not in vic.index.get_level_values("method")  # the paper's methods only
    full = c.table("truth", beyond=True)
    assert list(full.index)[-1] == ("6", "offline")  # after the paper's methods
    pd.testing.assert_frame_equal(full.iloc[:-1], c.table("truth"))
    cell = c.summary.set_index(["reference", "method", "preset", "run"]).loc[
        ("truth", "6", "offline", "L_EF")
    ]
    assert full.loc[("6", "offline"), ("L_EF", "E (mm)")] == (
        f"{cell.E_mm_mean:.1f} ± {cell.E_mm_sd:.1f}"
    )
    assert full.loc[("6", "offline"), ("", "subjects")] == 2
    assert "6" not in c.oracle_table().index
    # method 6 as the focus: the same cached population
    again = compare_methods("m6", jobs=1, cache_dir=cache_dir, **CMP)
    assert again.cached and again.focus == ("6",) and again.cache_file == c.cache_file
    # without it: no method-6 rows, and another key (another file)
    paper_only = compare_methods("m4", jobs=1, cache_dir=cache_dir, beyond=False, **CMP)
    assert not paper_only.cached and paper_only.cache_file != c.cache_file
    assert paper_only.settings["beyond"] == {}
    assert "6" not in set(paper_only.per_subject.method)
    assert list(paper_only.table("truth", beyond=True).index) == list(c.table("truth").index)
    mine = c.per_subject[c.per_subject.method != "6"].reset_index(drop=True)
    pd.testing.assert_frame_equal(paper_only.per_subject, mine, check_exact=True)


def test_method_6_paired_with_method_4_per_subject(comparison):
    """Method 6's offline preset smooths method 4's paper filter: the pair to compare."""
    assert METHODS["m6"].presets["offline"]().filter == METHODS["m4"].presets["paper"]()
    c = comparison
    g = c.paired("4", "paper", "6", "offline", reference="truth")
    ps = c.per_subject.query("reference == 'truth'")
    a = ps[(ps.method == "4") & (ps.preset == "paper")].set_index("subject").E_mm
    b = ps[(ps.method == "6") & (ps.preset == "offline")].set_index("subject").E_mm
    d = a - b
    for run in ("L_EF", "mean of runs"):  # one run: the run average is the run
        row = g.loc[run]
        assert row.n == 2
        assert row.a == pytest.approx(a.mean()) and row.b == pytest.approx(b.mean())
        assert row.diff_mean == pytest.approx(d.mean())
        assert row.diff_sd == pytest.approx(d.std(ddof=1))
        lo, hi = stats.t.interval(0.95, 1, loc=d.mean(), scale=stats.sem(d))
        assert (row.diff_lo, row.diff_hi) == pytest.approx((lo, hi))
    text = c.describe_paired("4", "paper", "6", "offline")
    assert f"{d.mean():.1f} mm, 95 % interval {lo:.1f} to {hi:.1f} mm" in text
    assert "(method 4 (paper) − method 6 (offline))" in text
    assert text.startswith(f"lowers the mean error in {int(d.mean() > 0)} of 1 runs")
    # the oracle gain is the same paired difference, of one method's two presets
    pd.testing.assert_frame_equal(
        c.oracle_gain("4").rename(columns={"paper": "a", "oracle": "b"}),
        c.paired("4", "paper", "4", "oracle"),
    )
    with pytest.raises(ConfigurationError, match="no results"):
        c.paired("6", "paper", "4", "paper")
    with pytest.raises(ConfigurationError, match="reference"):
        c.paired("4", "paper", "6", "offline", reference="camera")


# ------------------------------------------------------- verdicts: Holm, prediction interval
def test_holm_against_a_hand_computed_example():
    # sorted 0.005, 0.01, 0.03, 0.04 -> 4*0.005, 3*0.01, 2*0.03, 1*0.04 = 0.02, 0.03, 0.06,
    # 0.04 -> running maximum 0.02, 0.03, 0.06, 0.06, returned in the order given
    got = holm([0.01, 0.04, 0.03, 0.005])
    np.testing.assert_allclose(got, [0.03, 0.06, 0.06, 0.02])
    np.testing.assert_allclose(holm([0.5, 0.6]), [1.0, 1.0])  # capped at 1
    got = holm([0.01, np.nan, 0.04])  # an undefined test does not count in m
    np.testing.assert_allclose(got[[0, 2]], [0.02, 0.04])
    assert np.isnan(got[1])
    assert holm([]).size == 0
    with pytest.raises(ConfigurationError, match=r"\[0, 1\]"):
        holm([0.2, 1.5])


def test_holm_equals_statsmodels():
    multitest = pytest.importorskip("statsmodels.stats.multitest")
    p = np.random.default_rng(3).uniform(0, 0.2, 12)
    np.testing.assert_allclose(holm(p), multitest.multipletests(p, method="holm")[1])


def test_prediction_interval_against_a_hand_example():
    # x = 1..5: mean 3, sd sqrt(2.5); t(0.975, 4) = 2.776445; sqrt(1 + 1/5) = 1.095445
    mean, sd, lo, hi = prediction_interval([1, 2, 3, 4, 5])
    half = 2.776445 * np.sqrt(2.5) * 1.095445
    assert (mean, sd) == pytest.approx((3.0, np.sqrt(2.5)))
    assert (lo, hi) == pytest.approx((3 - half, 3 + half), abs=1e-5)
    # wider than the interval of the mean by sqrt(n + 1)
    ci = stats.t.interval(0.95, 4, loc=3.0, scale=stats.sem([1, 2, 3, 4, 5]))
    assert (hi - lo) / (ci[1] - ci[0]) == pytest.approx(np.sqrt(6))
    assert np.isnan(prediction_interval([4.0])[2])
    with pytest.raises(ConfigurationError, match="level"):
        prediction_interval([1, 2], level=95)


def _hand_comparison(e: dict) -> MethodComparison:
    """A comparison of the given E per method label (one run, L_EF, against the truth)."""
    names = {"1": "m1", "2": "m2", "4": "m4", "5": "m5"}
    rows = [
        {"subject": i, "method": m, "run": "L_EF", "E_mm": float(v)}
        for m, values in e.items()
        for i, v in enumerate(values)
    ]
    per_subject = pd.DataFrame(rows).assign(reference="truth", preset="paper", C=0.9)
    settings = {
        "subjects": len(next(iter(e.values()))),
        "methods": [names[m] for m in e],
        "runs": ["L_EF"],
        "presets": ["paper"],
    }
    summary = summarize(per_subject)
    return MethodComparison(per_subject, summary, pd.DataFrame(), settings, (), 0.0, False)


def test_pairwise_verdicts_carry_holm_over_every_pair():
    e = {
        "1": [10.0, 12.0, 11.0, 13.0, 12.5, 11.5],
        "2": [20.0, 21.0, 23.5, 22.0, 24.0, 20.5],  # far above 1 and 4
        "4": [10.5, 12.2, 12.8, 13.1, 13.6, 13.4],  # slightly above 1 (raw p 0.034)
        "5": [21.0, 20.0, 23.0, 23.5, 23.0, 21.5],  # beside 2
    }
    c = _hand_comparison(e)
    pw = c.pairwise("paper", "truth")
    pairs = [("1", "2"), ("1", "4"), ("1", "5"), ("2", "4"), ("2", "5"), ("4", "5")]
    assert list(pw.index) == pairs  # the family: every pair, fixed before the data
    p = [stats.ttest_rel(e[a], e[b]).pvalue for a, b in pairs]
    np.testing.assert_allclose(pw.p, p)
    np.testing.assert_allclose(pw.p_holm, holm(p))
    # 1 vs 4: separated without the correction (p < 0.05), not with it (2 p > 0.05)
    assert pw.loc[("1", "4"), "p"] < 0.05 <= pw.loc[("1", "4"), "p_holm"]
    assert pw.loc[("1", "4"), "p_holm"] == pytest.approx(2 * pw.loc[("1", "4"), "p"])
    assert list(pw.verdict) == [
        "a lower",
        "not separated",
        "a lower",
        "b lower",
        "not separated",
        "a lower",
    ]
    st = c.standing("4", preset="paper")
    assert st.family == 6 and st.rank == 2 and st.best == "1"
    assert st.higher == ("2", "5") and st.unresolved == ("1",) and st.lower == ()
    row = st.table.loc["2"]  # the standing's difference is the other method's minus its own
    assert row.diff_mean == pytest.approx(np.mean(np.subtract(e["2"], e["4"])))
    assert row.p_holm == pytest.approx(pw.loc[("2", "4"), "p_holm"])
    assert "Holm-corrected over the 6 pairwise comparisons" in st.describe()
    # the same verdict for the pair whichever method a chapter is about
    assert c.standing("1").table.loc["4", "verdict"] == "not separated"
    assert c.standing("5").lower == ("1", "4")


def test_twin_vs_paper_has_the_18_cells_of_table_1(comparison):
    from imututorial.io.paper import published_table1

    tv = twin_vs_paper(comparison)
    t = tv.table
    pub = published_table1()
    assert tv.cells == len(t) == 18 == len(pub)
    assert list(zip(t.method, t.trial, strict=True)) == list(
        zip(pub.method, pub.trial, strict=True)
    )
    assert tv.inside_E == int(t.E_inside.sum()) and tv.inside_C == int(t.C_inside.sum())
    # methods 1 and 4 on L_EF ran (two subjects); every other cell is empty, never inside
    ran = t[t.n > 0]
    assert sorted(zip(ran.method, ran.run, strict=True)) == [("1", "L_EF"), ("4", "L_EF")]
    assert tv.evaluated == 2 and not t[t.n == 0][["E_inside", "C_inside"]].any().any()
    ps = comparison.per_subject.query(
        "reference == 'vicon' and preset == 'authors_code' and method == '1' and run == 'L_EF'"
    )
    row = t[(t.method == "1") & (t.trial == "EFE")].iloc[0]
    mean, _, lo, hi = prediction_interval(ps.E_mm)
    assert (row.E_mean, row.E_lo, row.E_hi) == pytest.approx((mean, lo, hi))
    assert row.E_inside == (row.E_lo <= row.E_paper <= row.E_hi)
    assert row.E_paper == pub.E_mm.iloc[0]


def test_twin_vs_paper_counts_the_cells_inside():
    from types import SimpleNamespace

    rows = [
        {"subject": i, "run": run, "E_mm": e, "C": c}
        for run, es, cs in (
            ("L_EF", [30.0, 40.0, 50.0], [0.8, 0.9, 0.85]),  # 38.8 / 0.86 inside
            ("L_SF", [10.0, 11.0, 12.0], [0.40, 0.45, 0.50]),  # 108.9 above, 0.46 inside
            ("L_SA", [90.0, 95.0, 100.0], [0.95, 0.96, 0.97]),  # 66.0 below, 0.66 below
        )
        for i, (e, c) in enumerate(zip(es, cs, strict=True))
    ]
    ps = pd.DataFrame(rows).assign(reference="vicon", method="1", preset="authors_code")
    tv = twin_vs_paper(SimpleNamespace(per_subject=ps))
    assert tv.evaluated == 3 and tv.subjects == 3
    assert (tv.inside_E, tv.inside_C) == (1, 2)
    out = tv.outside("E")
    assert list(zip(out.trial, out.side, strict=True)) == [("SFE", "above"), ("SAA", "below")]
    assert list(tv.outside("C").trial) == ["SAA"]
    shown = tv.formatted()
    assert len(shown) == 18 and shown.loc[("1", "SFE"), "E inside"] == "no"
    mean, _, lo, hi = prediction_interval([30.0, 40.0, 50.0])
    assert shown.loc[("1", "EFE"), "E twin (mm)"] == f"{mean:.1f} ({lo:.1f} to {hi:.1f})"
    with pytest.raises(ConfigurationError, match="no rows"):
        twin_vs_paper(SimpleNamespace(per_subject=ps), preset="paper")
