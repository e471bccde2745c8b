"""The all-methods chapter's table of what each filter costs: per-sample time, its ratio to VQF,
peak memory per sample and compile time (:func:`imututorial.pipelines.speed.speed_summary`).

:func:`cost_table` reads the table ``benchmarks/bench_speed.py`` wrote (``speed.csv`` and
``speed_jit.csv`` in its output folder) when there is one, and otherwise measures a small one
while the chapter executes; it says which (``source``). Either way it measures, it asserts
nothing: the numbers depend on the machine and on its load.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import NamedTuple

import pandas as pd

from imututorial.arm import ArmInput
from imututorial.errors import ConfigurationError
from imututorial.pipelines.speed import speed_summary, speed_table

__all__ = ["CHAPTER_BENCHMARK_DIR", "CostTable", "cost_table"]

#: Where ``benchmarks/bench_speed.py`` writes by default, relative to ``book/`` where the
#: chapters execute.
CHAPTER_BENCHMARK_DIR = Path("..") / "_build" / "benchmarks"

#: The benchmark's block of rows the chapter shows (its twin arm; the other block is BROAD).
TWIN_BLOCK = "twin arm"


class CostTable(NamedTuple):
    """:func:`cost_table`'s result: the table (columns
    :data:`imututorial.pipelines.speed.SUMMARY_COLUMNS`) and where it comes from."""

    table: pd.DataFrame
    #: ``"benchmark"`` (read from the benchmark's files) or ``"measured"`` (a small run now)
    source: str
    #: one sentence for the reader: which file and when, or which input
    note: str


def _from_benchmark(folder: Path, presets: tuple[str, ...]) -> CostTable | None:
    path = folder / "speed.csv"
    if not path.is_file():
        return None
    table = pd.read_csv(path, keep_default_na=False, na_values=[""])
    table["preset"] = table["preset"].fillna("")
    twin = table[table.data.astype(str).str.startswith(TWIN_BLOCK)]
    if twin.empty:
        return None
    keep = (twin.preset == "") | twin.preset.isin(presets)
    jit_path = folder / "speed_jit.csv"
    jit = pd.read_csv(jit_path) if jit_path.is_file() else None
    written = time.strftime("%Y-%m-%d", time.gmtime(path.stat().st_mtime))
    label = str(twin.data.iloc[0])
    note = f"read from the benchmark's speed.csv (written {written}, {label}" + (
        ", compile times from speed_jit.csv)" if jit is not None else ", no compile times)"
    )
    return CostTable(speed_summary(twin[keep], jit), "benchmark", note)


def cost_table(
    arm: ArmInput | None,
    folder: str | Path | None = CHAPTER_BENCHMARK_DIR,
    *,
    presets: tuple[str, ...] = ("paper",),
    data: str = "twin arm",
    repeat: int = 2,
    budget_s: float = 0.3,
    probe: int = 250,
    methods=None,
    peers=None,
) -> CostTable:
    """The chapter's cost table: from ``folder`` (``bench_speed.py``'s output, by default
    :data:`CHAPTER_BENCHMARK_DIR`; ``None``: always measure) when it holds the benchmark's
    ``speed.csv`` with its twin-arm block, else measured now on ``arm``
    (:func:`imututorial.pipelines.speed.speed_table` with ``memory=True``; no compile time,
    which needs fresh processes).

    ``presets``: the methods' presets shown (the peers have none); ``data``, ``repeat``,
    ``budget_s``, ``probe``, ``methods``, ``peers``: the small run's, as in ``speed_table``.
    ``arm`` may be ``None`` only when the benchmark's table is there.

    Raises
    ------
    imututorial.errors.ConfigurationError
        Neither the benchmark's table nor an ``arm`` to measure on.
    """
    if folder is not None:
        found = _from_benchmark(Path(folder), presets)
        if found is not None:
            return found
    if arm is None:
        raise ConfigurationError(
            f"cost_table: no benchmark table speed.csv in {folder} and no arm to measure on"
        )
    table = speed_table(
        arm,
        methods=methods,
        presets=presets,
        peers=peers,
        data=data,
        repeat=repeat,
        budget_s=budget_s,
        probe=probe,
        memory=True,
    )
    note = f"measured while this page was built ({data}, {arm.n_samples} samples)"
    return CostTable(speed_summary(table), "measured", note)
