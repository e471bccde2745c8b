"""The one table of cost, memory and compile time (pipelines.speed.speed_summary) and the
all-methods chapter's helper (booktools.speed.cost_table): shapes, columns and where each
value comes from. Nothing here asserts a speed."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from imututorial.booktools.speed import cost_table
from imututorial.errors import ConfigurationError
from imututorial.pipelines import speed
from tests.pipelines.test_speed import _still_unit


@pytest.fixture(scope="module")
def arm():
    return speed.broad_arm(_still_unit(n=300))


def test_peak_bytes_sees_the_arrays_a_call_allocates():
    n = 200_000
    got = speed.peak_bytes(lambda: np.ones(n).sum())
    assert got >= 8 * n
    assert speed.peak_bytes(lambda: None) < 8 * n


def test_speed_table_with_memory_adds_its_column(arm):
    table = speed.speed_table(
        arm, methods=["m3-pure"], peers=["vqf (offline)"], repeat=1, memory=True
    )
    assert tuple(table.columns) == (*speed.COLUMNS, speed.MEMORY_COLUMN)
    assert (table[speed.MEMORY_COLUMN] > 0).all()
    plain = speed.speed_table(arm, methods=["m3-pure"], peers=["vqf (offline)"], repeat=1)
    assert tuple(plain.columns) == speed.COLUMNS


def test_speed_summary_joins_the_compile_time_to_the_fast_rows(arm):
    table = speed.speed_table(arm, methods=["m3-pure"], peers=["vqf (offline)"], repeat=1)
    jit = pd.DataFrame({"estimator": ["m3-pure"], "compile_cpu_s": [1.5]})
    out = speed.speed_summary(table, jit)
    assert tuple(out.columns) == speed.SUMMARY_COLUMNS
    fast = out.engine == "fast"
    assert fast.any() and (out.loc[fast, "compile_cpu_s"] == 1.5).all()
    assert out.loc[~fast, "compile_cpu_s"].isna().all()
    assert out[speed.MEMORY_COLUMN].isna().all()  # not measured in this table
    np.testing.assert_array_equal(out.us_per_sample, table.us_per_sample)


def test_cost_table_measures_a_small_table_without_the_benchmark(arm, tmp_path):
    got = cost_table(arm, tmp_path, methods=["m3-pure"], peers=["vqf (offline)"], repeat=1)
    assert got.source == "measured" and "measured" in got.note
    assert tuple(got.table.columns) == speed.SUMMARY_COLUMNS
    assert (got.table[speed.MEMORY_COLUMN] > 0).all()
    assert set(got.table.preset) == {"", "paper"}
    with pytest.raises(ConfigurationError, match=r"speed\.csv"):
        cost_table(None, tmp_path)


def test_cost_table_reads_the_benchmarks_twin_block(arm, tmp_path):
    table = speed.speed_table(
        arm, methods=["m3-pure"], presets=None, peers=["vqf (offline)"], repeat=1, memory=True
    )
    broad = table.assign(data="BROAD 02 (285.7 Hz)")
    twin = table.assign(data="twin arm 30 s (100 Hz)")
    pd.concat([broad, twin]).to_csv(tmp_path / "speed.csv", index=False)
    got = cost_table(None, tmp_path)
    assert got.source == "benchmark" and "no compile times" in got.note
    assert (got.table.data == "twin arm 30 s (100 Hz)").all()
    assert set(got.table.preset) == {"", "paper"}  # the other presets are not shown
    pd.DataFrame({"estimator": ["m3-pure"], "compile_cpu_s": [2.0]}).to_csv(
        tmp_path / "speed_jit.csv", index=False
    )
    got = cost_table(None, tmp_path)
    assert "compile times" in got.note and "no compile" not in got.note
    assert (got.table.loc[got.table.engine == "fast", "compile_cpu_s"] == 2.0).all()
    np.testing.assert_allclose(
        got.table[speed.MEMORY_COLUMN],
        twin[(twin.preset == "") | (twin.preset == "paper")][speed.MEMORY_COLUMN],
    )
