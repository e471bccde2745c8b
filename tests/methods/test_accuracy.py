"""Accuracy bounds of methods 1-3 on the digital twin (generous; the book quotes the values).

``benchmarks/bench_methods.py`` prints the full table (all runs, several seeds) and the speed.
"""

from __future__ import annotations

import dataclasses

import pytest

from imututorial.pipelines.reproduce import reproduce, truth_errors, twin_dataset
from imututorial.twin import TwinConfig

RUNS = ("L_EF", "L_SF", "L_SA")


@pytest.fixture(scope="module")
def noise_free_slow():
    cfg = TwinConfig.noise_free()
    motion = dataclasses.replace(cfg.motion, runs=RUNS, slow_move_s=4.0, fast_move_s=2.0)
    return reproduce(twin_dataset(cfg.replace(motion=motion)), preset="paper", progress=False)


@pytest.fixture(scope="module")
def realistic():
    cfg = TwinConfig(seed=0)
    cfg = cfg.replace(motion=dataclasses.replace(cfg.motion, runs=RUNS))
    return reproduce(twin_dataset(cfg), preset="paper", progress=False)


@pytest.mark.parametrize("label", ["1", "2", "3-perfect"])
def test_noise_free_slow_motion_wrist_error_below_5_mm(noise_free_slow, label):
    t = truth_errors(noise_free_slow).set_index(["method", "run"])
    assert t.loc[(label, "L_EF"), "E_mm"] < 5.0


def test_perfect_beats_pure_when_the_arm_accelerates(realistic):
    t = truth_errors(realistic).set_index(["method", "run"])
    for run in RUNS:
        assert t.loc[("3-perfect", run), "E_mm"] < t.loc[("3-pure", run), "E_mm"]


def test_realistic_indices_are_in_the_range_of_table_1(realistic):
    t1 = realistic.tables.table1.set_index(["method", "trial"])
    for label in ("1", "2", "3-pure", "3-perfect"):
        E, C = t1.loc[(label, "EFE"), "E_mm"], t1.loc[(label, "EFE"), "C"]
        assert 5.0 < E < 150.0, (label, E)  # the paper: 38.8-89.2 mm
        assert 0.6 < C <= 1.0, (label, C)  # the paper: 0.77-0.91
    # every cycle of Table 2 is computed for every method
    from imututorial.methods import METHODS

    assert len(realistic.tables.table2) == len(METHODS) * 9
