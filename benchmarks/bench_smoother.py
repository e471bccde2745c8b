"""Benchmark: method 6 (the RTS smoother on method 4) beside the paper's methods on the
realistic population, and its speed.

Usage::

    .venv/bin/python benchmarks/bench_smoother.py [--subjects 5] [--jobs 2]
        [--methods m1,m2,m3-pure,m3-perfect,m4,m5,m6] [--runs L_EF,L_SF,L_SA] [--out DIR]

Runs ``--methods`` (paper presets; method 6 offline, its default) and method 6's sliding
preset on ``--subjects`` subjects of the ``realistic`` profile
(:func:`imututorial.pipelines.population.evaluate`), and prints, against the true wrist and against
the Vicon cluster, *E* and *C* per subject and run, how many (subject, run) cells method 6
has a lower *E* than method 4 and how many it has the lowest *E* of all methods. Then the
CPU time per sample (best of three) of method 4, of method 6 (offline and sliding, each
engine), of its forward pass (method 4's loop, keeping every covariance), its RTS pass and
its fixed-lag pass, on one run. Writes ``cells.csv`` and ``summary.json`` to ``--out``
(default ``_build/bench-smoother``).
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse  # noqa: E402
import functools  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402


def speed(run: str = "L_SF") -> dict[str, float]:
    """µs per sample of method 6's passes on one run of subject 0 (camera included)."""
    from imututorial.calibration import arm_input
    from imututorial.calibration.camera import with_camera
    from imututorial.methods import m4_chain_ekf as m4
    from imututorial.methods import m6_smoother as m6
    from imututorial.pipelines.population import memory_dataset, subject_config
    from imututorial.pipelines.reproduce import _Cameras, reproduce
    from imututorial.twin.config import profile

    dataset = memory_dataset(subject_config(profile("realistic"), 0, 0))
    result = reproduce(dataset, ["m4"], [run], preset="paper", progress=False)
    cal = result.calibrations[run]
    arm = arm_input(dataset.analysis, run, cal, segments=tuple(cal.units))
    cams = _Cameras.of(dataset)
    if cams is not None:
        arm = with_camera(arm, cams.for_run(dataset, run, cal.side))
    n = arm.n_samples

    def us(f) -> float:  # CPU time per sample, best of three (after a first, compiling call)
        f()
        best = math.inf
        for _ in range(3):
            t0 = time.process_time()
            f()
            best = min(best, time.process_time() - t0)
        return best / n * 1e6

    out = {"m4_track_us": us(lambda: m4.track(arm, m4.Params.paper()))}
    for engine in m6.ENGINES:
        for mode in ("offline", "sliding"):
            run_m6 = functools.partial(m6.track, arm, m6.Params(mode=mode), engine=engine)
            out[f"m6_{mode}_{engine}_us"] = us(run_m6)
    fw = m6.forward_pass(arm, m4.Params.paper())
    out["m6_forward_us"] = us(lambda: m6.forward_pass(arm, m4.Params.paper()))
    out["m6_rts_us"] = us(lambda: m6.rts(fw.x, fw.P, fw.F, fw.Q, fw.broken))
    lag = round(m6.Params.sliding().lag_s / arm.dt)
    out["m6_fixed_lag_us"] = us(lambda: m6.fixed_lag(fw.x, fw.P, fw.F, fw.Q, lag, fw.broken))
    out["samples"] = n
    return out


def main() -> None:
    import pandas as pd

    from imututorial.pipelines.population import evaluate
    from imututorial.pipelines.reproduce import PAPER_RUNS

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--subjects", type=int, default=5)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--runs", default=",".join(PAPER_RUNS))
    p.add_argument("--methods", default="m1,m2,m3-pure,m3-perfect,m4,m5,m6")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="_build/bench-smoother")
    args = p.parse_args()
    runs, methods = args.runs.split(","), args.methods.split(",")
    t0 = time.perf_counter()
    common = dict(subjects=args.subjects, runs=runs, seed=args.seed, jobs=args.jobs)
    paper = evaluate("realistic", methods=methods, preset="paper", progress=True, **common)
    sliding = evaluate("realistic", methods=["m6"], preset="sliding", progress=True, **common)
    elapsed = time.perf_counter() - t0
    rows = pd.concat(
        [paper.per_subject, sliding.per_subject.replace({"method": {"6": "6 sliding"}})],
        ignore_index=True,
    )
    pd.set_option("display.width", 200)
    summary: dict = {"subjects": args.subjects, "seconds": elapsed, "failures": paper.failures}
    for ref in ("truth", "vicon"):
        cells = rows[rows.reference == ref]
        print(f"\nE (mm) against the {ref} wrist, per subject and run:")
        print(cells.pivot_table(index="method", columns=["subject", "run"], values="E_mm").round(1))
        print(f"C against the {ref} wrist:")
        print(cells.pivot_table(index="method", columns=["subject", "run"], values="C").round(3))
        E = cells.pivot_table(index=["subject", "run"], columns="method", values="E_mm")
        others = [m for m in E.columns if m not in ("6", "6 sliding")]
        counts = {
            "cells": len(E),
            "m6_below_m4": int((E["6"] < E["4"]).sum()),
            "m6_lowest_of_all": int((E["6"] < E[others].min(axis=1)).sum()),
            "m6_sliding_below_m4": int((E["6 sliding"] < E["4"]).sum()),
            "mean_E": {m: float(E[m].mean()) for m in E.columns},
        }
        print(json.dumps(counts, indent=1))
        summary[ref] = counts
    summary["speed_us_per_sample"] = speed(runs[0] if "L_SF" not in runs else "L_SF")
    print("\nspeed (µs per sample):", json.dumps(summary["speed_us_per_sample"], indent=1))
    print(f"\n{args.subjects} subjects in {elapsed:.0f} s")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows.to_csv(out / "cells.csv", index=False)
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=str))


if __name__ == "__main__":
    main()
