"""imututorial.pipelines.fragility: E and C of the stored results under other analysis choices.

Needs the authors' ``model_res_290715_1314.mat`` (skips with a reason when absent, see
conftest). Expected paper values: digest §5.2 (M4 E 75.7188 mm / C 0.9079, M5 89.2565 / 0.7745).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from imututorial.errors import ConfigurationError
from imututorial.evaluation.alignment import align
from imututorial.evaluation.metrics import evaluate
from imututorial.io.paper import RUNS
from imututorial.pipelines import fragility as fr


@pytest.fixture(scope="module")
def study(stored_results) -> fr.FragilityStudy:
    return fr.sweep(stored_results)


def _library(results, setting: fr.Setting, method: str):
    """E, C and cycles of one setting the slow way: align + evaluate on a re-timed estimate."""
    run = results.run
    n = results.n_samples
    y = results.methods[method].wrist_mm
    y = y[np.clip(np.arange(n) + setting.lag, 0, n - 1)]
    x = results.reference_wrist_mm
    win = fr._window
    al = align(
        y,
        x,
        estimate_npose=win(setting.model_npose),
        reference_npose=win(setting.reference_window),
        fit=win(setting.fit(run)),
        mode=setting.reflection,
    )
    return evaluate(
        al.reference(x),
        al.apply(y),
        samples=win((setting.compare_from, run.compidxs[1])),
        npidxs=run.npidxs,
        first_sample=setting.compare_from,
    )


def test_paper_setting_gives_the_paper_numbers(study, reproduced) -> None:
    p = study.paper
    assert p["E_4"] == pytest.approx(75.72, abs=0.005)
    assert p["C_4"] == pytest.approx(0.908, abs=0.0005)
    assert p["E_5"] == pytest.approx(89.26, abs=0.005)
    assert p["C_5"] == pytest.approx(0.774, abs=0.0005)
    for m, ev in reproduced.items():
        per = ev.evaluation.periods.set_index("period")
        assert p[f"E_{m}"] == pytest.approx(ev.evaluation.E, abs=1e-9)
        assert p[f"C_{m}"] == pytest.approx(ev.evaluation.C, abs=1e-12)
        for c in range(1, 10):
            assert p[f"E_{m}_c{c}"] == pytest.approx(per.loc[c, "E"], abs=1e-9)
            assert p[f"C_{m}_c{c}"] == pytest.approx(per.loc[c, "C"], abs=1e-12)


def test_every_factor_holds_the_paper_setting_once(study, reproduced) -> None:
    """Lag 0 with the paper's windows (and each factor's paper level) is reproduce_stored."""
    s, w = study.settings, study.wide()
    assert set(s.factor) == set(fr.FACTORS)
    for f in fr.FACTORS:
        rows = s[(s.factor == f) & s.is_paper]
        assert len(rows) == 1, f
        for m, ev in reproduced.items():
            assert w.loc[rows.index[0], f"E_{m}"] == pytest.approx(ev.evaluation.E, abs=1e-9)
            assert w.loc[rows.index[0], f"C_{m}"] == pytest.approx(ev.evaluation.C, abs=1e-12)
    lag0 = s[(s.factor == "lag") & (s.lag == 0)]
    assert len(lag0) == 1 and bool(lag0.is_paper.iloc[0])


@pytest.mark.parametrize(
    "changes",
    [
        {"lag": -4},
        {"lag": 5, "reflection": "proper"},
        {"reflection": "improper", "compare_from": 1},
        {"fit_window": (50, 529), "compare_from": 150},
        {"model_npose": (778, 780), "reference_npose": None, "lag": 2},
        {"model_npose": (1, 70), "fit_window": (1, 1601), "compare_from": 250, "lag": -5},
    ],
)
def test_vectorised_indices_equal_align_and_evaluate(stored_results, changes) -> None:
    setting = dataclasses.replace(fr.Setting.paper(stored_results.run), **changes)
    got = fr.compute(stored_results, [setting]).set_index("method")
    for m in ("4", "5"):
        ev = _library(stored_results, setting, m)
        per = ev.periods.set_index("period")
        assert got.loc[m, "E"] == pytest.approx(ev.E, rel=1e-10)
        assert got.loc[m, "C"] == pytest.approx(ev.C, abs=1e-10)
        assert got.loc[m, "rms"] == pytest.approx(np.sqrt(np.mean(ev.errors**2)), rel=1e-10)
        for c in range(1, 10):
            assert got.loc[m, f"E_c{c}"] == pytest.approx(per.loc[c, "E"], rel=1e-10)
            assert got.loc[m, f"C_c{c}"] == pytest.approx(per.loc[c, "C"], abs=1e-10)


@pytest.fixture(scope="module")
def small_grid(stored_results) -> fr.FragilityStudy:
    factors = fr.default_factors(stored_results.run, stored_results.n_samples)
    labels = {f.name: [lv.label for lv in f.levels] for f in factors}
    subset = {
        "lag": ["-3", "+0 (paper)", "+4"],
        "compare_from": ["1", "50 (paper)", "250"],
        "npose": labels["npose"][:1] + labels["npose"][3::4],  # [3]: the paper's
    }
    return fr.grid(stored_results, factors, subset=subset)


def _as_text(settings: pd.DataFrame) -> pd.DataFrame:
    """The settings table with the window columns as text (``None`` kept as "None")."""
    s = settings.drop(columns=["setting"]).copy()
    for c in ("fit_window", "model_npose", "reference_npose"):
        s[c] = s[c].map(repr)
    return s


def _others(study: fr.FragilityStudy, exclude: tuple[str, ...]) -> list[str]:
    return [
        c
        for c in (
            "lag",
            "reflection",
            "fit_window",
            "compare_from",
            "model_npose",
            "reference_npose",
        )
        if c not in exclude
    ]


def test_best_is_the_proper_or_the_improper_fit(small_grid) -> None:
    """'best' is by construction one of the two fits: the one with the smaller residual."""
    s = _as_text(small_grid.settings)
    v = small_grid.values.merge(s, left_on="setting", right_index=True)
    keys = [*_others(small_grid, ("reflection",)), "method"]
    piv = v.pivot_table(index=keys, columns="reflection", values=["E", "C", "proper"])
    assert len(piv) > 50
    chosen_proper = piv[("proper", "best")].astype(bool)
    for ix in ("E", "C"):
        expect = np.where(chosen_proper, piv[(ix, "proper")], piv[(ix, "improper")])
        np.testing.assert_allclose(piv[(ix, "best")], expect, rtol=0, atol=1e-12)
    # and the 'proper' mode never picks a reflection, the 'improper' always does
    assert piv[("proper", "proper")].all() and not piv[("proper", "improper")].any()


def test_fitting_on_the_compared_samples_minimises_their_rms(small_grid) -> None:
    """Least squares: for a proper rotation with given origins, the fit on the compared
    samples has the smallest RMS error on them of all fit windows."""
    s = _as_text(small_grid.settings)
    v = small_grid.values.merge(s, left_on="setting", right_index=True)
    v = v[v.reflection == "proper"]
    keys = [*_others(small_grid, ("fit_window",)), "method"]
    n_groups = 0
    for _, g in v.groupby(keys):
        own = g.loc[g.fit_window == "None", "rms"]
        assert len(own) == 1
        assert own.iloc[0] <= g.rms.min() + 1e-9
        n_groups += 1
    assert n_groups > 50


def test_survival_fractions_come_from_the_table(study, small_grid) -> None:
    for st, by in ((study, "factor"), (small_grid, "factor")):
        surv = st.survival(by)
        groups = [c for c in surv.columns if c not in ("statement", "at paper")]
        frac = surv[groups].to_numpy(dtype=float)
        assert np.all((frac >= 0) & (frac <= 1))
        w = st.wide()
        # one ranking by hand: Table 1, method 4 has the lower E
        hand = (w["E_4"] < w["E_5"]).groupby(st.settings[by]).mean()
        for g in groups:
            assert surv.loc["T1 E", g] == pytest.approx(hand[g])
    # at the paper's setting the recomputed Table 1 rankings hold
    assert study.survival().loc["T1 E", "at paper"]
    assert study.survival().loc["T1 C", "at paper"]


def test_published_rankings_follow_the_tables() -> None:
    rk = {r.key: r for r in fr.published_rankings()}
    assert "method 4 has the lower E" in rk["T1 E"].statement
    assert "method 5 better on E" in rk["T2 c1 E"].statement
    assert "method 4 better on E" in rk["T2 c9 E"].statement
    assert "cycle 9" in rk["T2 worst M5"].statement
    assert sum(r.group == "Table 2 cycle" for r in rk.values()) == 18
    # the test of a ranking reads the wide table's columns
    w = pd.DataFrame({"E_4": [70.0, 95.0], "E_5": [80.0, 90.0]})
    assert list(rk["T1 E"].test(w)) == [True, False]


def test_only_the_fast_cycle_statement_on_method5_fails_at_the_paper_setting(study) -> None:
    """Sec. 4.3.3 says method 5's C does not improve from slow to fast cycles; unrounded, its
    mean C is 0.82930 (cycles 1-7) against 0.82941 (8-9): a hair of an improvement, which the
    printed 0.71 / 0.94 (for 0.712 / 0.947) turn into 0.829 -> 0.825."""
    at_paper = study.survival()["at paper"].astype(bool)
    assert list(at_paper.index[~at_paper]) == ["fast C M5"]
    p = study.paper
    slow = np.mean([p[f"C_5_c{c}"] for c in fr.SLOW_CYCLES])
    fast = np.mean([p[f"C_5_c{c}"] for c in fr.FAST_CYCLES])
    assert 0 < fast - slow < 5e-4


def test_flips_list_only_rankings_that_fail_somewhere(study) -> None:
    fl = study.flips()
    surv = study.survival()
    assert set(fl.ranking) <= set(surv.index[surv["at paper"].astype(bool)])
    assert (fl.holds < 1).all()
    # the time lag alone flips Table 1's E ranking at +5 samples (M5 78.0 vs M4 78.6 mm)
    assert ((fl.ranking == "T1 E") & (fl.factor == "lag")).any()


def test_spread_contains_the_paper_value(study) -> None:
    sp = study.spread()
    assert (sp.E_min <= sp.E_paper + 1e-9).all() and (sp.E_paper <= sp.E_max + 1e-9).all()
    assert (sp.C_min <= sp.C_paper + 1e-12).all() and (sp.C_paper <= sp.C_max + 1e-12).all()
    cyc = study.cycle_spread()
    assert len(cyc) == 18 and (cyc.E_min <= cyc.E_paper + 1e-9).all()
    assert (cyc.E_paper <= cyc.E_max + 1e-9).all()
    assert list(sp.n.xs("4", level="method")) == [len(f.levels) for f in study.factors]


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"compare_from": 271}, "fewer than 2 samples"),
        ({"lag": 500}, "lag must be"),
        ({"fit_window": (0, 100)}, "fit_window"),
        ({"model_npose": (1600, 1700)}, "model_npose"),
        ({"reflection": "mirror"}, "reflection"),
    ],
)
def test_bad_settings_are_refused(changes, match) -> None:
    run = RUNS["L_EF"]
    s = dataclasses.replace(fr.Setting.paper(run), **changes)
    with pytest.raises(ConfigurationError, match=match):
        s.check(run, 1601)
