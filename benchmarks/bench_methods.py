"""Benchmark: accuracy of methods 1-3 on the digital twin, and their speed on one core.

Usage: ``.venv/bin/python benchmarks/bench_methods.py [--seeds 0 1 2] [--json OUT]``

Accuracy (wrist error E, mm, against the twin's TRUE wrist relative to the true shoulder, and
E/C against the Vicon wrist as the paper computes them, beside the paper's Table 1):
* noise-free, slow motion (4 s per movement, 2 s for the fast repetitions);
* noise-free, the default protocol (0.8 s per movement);
* realistic errors (the defaults matched to the real units), several seeds.
Speed: a 60 s run of one arm (6000 samples per unit), per method and preset; targets on one
core: methods 1-3 ≥ 50× real time (issue #4), method 4 ≥ 20×, method 5 ≥ 10× (issue #5).
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402

import pandas as pd  # noqa: E402

from imututorial.evaluation.experiment import formatted  # noqa: E402
from imututorial.pipelines.reproduce import reproduce, truth_errors, twin_dataset  # noqa: E402
from imututorial.pipelines.speed import time_methods  # noqa: E402
from imututorial.twin import TwinConfig  # noqa: E402

RUNS = ("L_EF", "L_SF", "L_SA")


def scenario(name: str, seed: int = 0) -> TwinConfig:
    """The twin configurations of the accuracy table."""
    if name == "noise-free slow":
        cfg = TwinConfig.noise_free(seed=seed)
        motion = dataclasses.replace(cfg.motion, runs=RUNS, slow_move_s=4.0, fast_move_s=2.0)
    elif name == "noise-free":
        cfg = TwinConfig.noise_free(seed=seed)
        motion = dataclasses.replace(cfg.motion, runs=RUNS)
    elif name == "realistic":
        cfg = TwinConfig(seed=seed)
        motion = dataclasses.replace(cfg.motion, runs=RUNS)
    else:
        raise ValueError(name)
    return cfg.replace(motion=motion)


def accuracy(seeds: list[int], preset: str) -> tuple[pd.DataFrame, pd.DataFrame]:
    truth_rows, vicon_rows = [], []
    for name in ("noise-free slow", "noise-free", "realistic"):
        for seed in seeds if name == "realistic" else seeds[:1]:
            result = reproduce(twin_dataset(scenario(name, seed)), preset=preset, progress=False)
            t = truth_errors(result).assign(scenario=name, seed=seed)
            truth_rows.append(t)
            vicon_rows.append(result.tables.table1.assign(scenario=name, seed=seed))
    return pd.concat(truth_rows), pd.concat(vicon_rows)


def speed(repeat: int = 3) -> pd.DataFrame:
    """Every method and preset on a 60 s run (library: ``speed.time_methods``)."""
    sp = time_methods(twin_dataset(scenario("realistic", 0)), seconds=60.0, repeat=repeat)
    target = sp.method.map({"4": 20.0, "5": 10.0}).fillna(50.0)
    return sp.assign(target_x=target, target_met=sp.x_real_time >= target)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--preset", default="paper", choices=("paper", "authors_code"))
    p.add_argument("--json", help="write the results as JSON")
    args = p.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    truth, vicon = accuracy(args.seeds, args.preset)
    pd.set_option("display.width", 140)
    print(f"Accuracy on the twin, preset '{args.preset}' (E in mm)\n")
    print("Against the true wrist (E whole run, slow cycles 1-7, fast cycles 8-9):")
    summary = (
        truth.groupby(["scenario", "run", "method"], sort=False)[["E_mm", "E_slow_mm", "E_fast_mm"]]
        .mean()
        .round(2)
    )
    print(summary.to_string())
    print("\nAgainst the Vicon wrist, as the paper computes E and C, beside its Table 1:")
    for scen, df in vicon.groupby("scenario", sort=False):
        mean = df.groupby(["method", "trial"], sort=False)[["E_mm", "C"]].mean().reset_index()
        merged = mean.merge(
            df.drop_duplicates(["method", "trial"])[
                [
                    "method",
                    "trial",
                    "E_paper",
                    "C_paper",
                    "E_decimals",
                    "C_decimals",
                    "E_agreement",
                    "C_agreement",
                ]
            ],
            on=["method", "trial"],
        )
        print(f"\n{scen} (mean over {df.seed.nunique()} seed(s)):")
        print(formatted(merged).drop(columns=["E_agreement", "C_agreement"]).to_string(index=False))
    sp = speed()
    print("\nSpeed, 60 s two-segment run, one core (best of 3):")
    print(sp.round(3).to_string(index=False))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(
                {
                    "truth": truth.to_dict("records"),
                    "vicon": vicon.to_dict("records"),
                    "speed": sp.to_dict("records"),
                },
                fh,
                indent=1,
                default=float,
            )


if __name__ == "__main__":
    main()
