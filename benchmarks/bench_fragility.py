"""Benchmark: how fragile the published numbers are, on the full grid (issue 13, item 3).

Usage::

    .venv/bin/python benchmarks/bench_fragility.py [--results FILE] [--out DIR]

Recomputes E and C (whole trial and cycles 1-9) of methods 4 and 5 from the authors' stored
results (``model_res_290715_1314.mat``, found with ``imututorial.io.datasets.find``) under every
level of every factor of :func:`imututorial.pipelines.fragility.default_factors` one at a time, and
under every combination of them (the full joint grid), and writes to ``DIR`` (default
``_build/benchmarks/``):

* ``fragility_sweep.csv`` / ``fragility_grid.csv``: one row per setting (its options, then
  E, C, rms and the cycle values of each method, and whether each ranking holds);
* ``fragility_spread.csv``: min / median / max of E and C per factor (and for the joint grid);
* ``fragility_survival.csv``: the fraction of settings under which each of the paper's
  rankings holds, per factor and for the joint grid;
* ``fragility_cycles.csv``: min / median / max of E and C per cycle over the joint grid.

Prints the tables and the wall-clock time of each step. Exits with status 2 if the results
file is absent.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import pandas as pd

from imututorial.io import datasets
from imututorial.io.files import atomic_write_text
from imututorial.io.results import read_stored_results
from imututorial.pipelines import fragility as fr

RESULTS_FILE = "model_res_290715_1314.mat"


def _flat(study: fr.FragilityStudy) -> pd.DataFrame:
    s = study.settings.drop(columns=["setting"]).copy()
    for c in ("fit_window", "model_npose", "reference_npose"):
        s[c] = s[c].map(lambda v: "" if v is None else f"{v[0]}-{v[1]}")
    return pd.concat([s, study.wide(), study.holds()], axis=1)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--results", type=Path, help=f"the stored results file ({RESULTS_FILE})")
    ap.add_argument(
        "--out",
        type=Path,
        default=Path(__file__).resolve().parents[1] / "_build" / "benchmarks",
        help="output directory (default: _build/benchmarks/)",
    )
    args = ap.parse_args(argv)
    path = args.results or datasets.find(RESULTS_FILE)
    if path is None or not Path(path).is_file():
        print(f"{RESULTS_FILE} not found (imututorial fetch, or --results FILE)", file=sys.stderr)
        return 2

    t0 = time.perf_counter()
    results = read_stored_results(path)
    t_read = time.perf_counter() - t0
    factors = fr.default_factors(results.run, results.n_samples)

    t0 = time.perf_counter()
    sweep = fr.sweep(results, factors)
    t_sweep = time.perf_counter() - t0
    t0 = time.perf_counter()
    grid = fr.grid(results, factors, progress=True)
    t_grid = time.perf_counter() - t0

    spread = pd.concat([sweep.spread(), grid.spread()]).reset_index()
    survival = pd.concat([sweep.survival(), grid.survival()[["joint"]]], axis=1).rename_axis(
        "ranking"
    )
    cycles = grid.cycle_spread()

    args.out.mkdir(parents=True, exist_ok=True)
    written = [
        atomic_write_text(args.out / "fragility_sweep.csv", _flat(sweep).to_csv(index=False)),
        atomic_write_text(args.out / "fragility_grid.csv", _flat(grid).to_csv(index=False)),
        atomic_write_text(args.out / "fragility_spread.csv", spread.to_csv(index=False)),
        atomic_write_text(args.out / "fragility_survival.csv", survival.to_csv()),
        atomic_write_text(args.out / "fragility_cycles.csv", cycles.to_csv(index=False)),
    ]

    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print("Spread of E (mm) and C per factor (one at a time) and over the joint grid:")
        print(spread.round(3).to_string(index=False))
        print("\nFraction of settings under which each published ranking holds:")
        print(survival.drop(columns="statement").round(3).to_string())
        print("\nPer cycle over the joint grid:")
        print(cycles.round(3).to_string(index=False))
    print(
        f"\n{len(sweep.settings)} one-at-a-time settings, {len(grid.settings)} joint settings, "
        f"2 methods; read {t_read:.2f} s, sweep {t_sweep:.2f} s, grid {t_grid:.2f} s"
    )
    for p in written:
        print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
