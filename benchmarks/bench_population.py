"""Benchmark: the full population study, ``imututorial evaluate --profile realistic --subjects 20``.

Usage::

    .venv/bin/python benchmarks/bench_population.py [--subjects 20] [--jobs 2]
        [--runs L_EF,L_SF,L_SA] [--methods m1,...] [--per-method] [--out DIR] [--json OUT]

Runs every method on the paper's three runs (or ``--runs``) for ``--subjects`` subjects of the
``realistic`` profile with ``--jobs`` worker processes, prints the wall-clock time and the
summary table (mean ± sd of E and C per method and run), and writes the study's CSV, Markdown
and figure to ``--out``. With ``--per-method`` it also times one subject per method serially
(simulation and each method separately), to show where the time goes. Target (issue #9):
under 15 minutes for 20 subjects on 2 cores.
"""

from __future__ import annotations

import os

# one BLAS thread per worker process: the parallelism is across subjects
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402


def per_method(runs: list[str], methods: list[str]) -> dict[str, float]:
    """Seconds for one subject: the simulation, then each method on ``runs``."""
    from imututorial.population import memory_dataset, subject_config
    from imututorial.reproduce import reproduce
    from imututorial.twin.config import profile

    t0 = time.perf_counter()
    dataset = memory_dataset(subject_config(profile("realistic"), 0, 0))
    out = {"simulate+read": time.perf_counter() - t0}
    for name in methods:
        t0 = time.perf_counter()
        reproduce(dataset, [name], runs, mode="proper", progress=False)
        out[name] = time.perf_counter() - t0
    return out


def main() -> None:
    from imututorial.methods import METHODS
    from imututorial.population import evaluate, write_population
    from imututorial.reproduce import PAPER_RUNS

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--subjects", type=int, default=20)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--runs", default=",".join(PAPER_RUNS))
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--per-method", action="store_true", help="also time one subject per method")
    p.add_argument("--out", default="_build/bench-population")
    p.add_argument("--json", help="write the timings to this file")
    args = p.parse_args()
    runs, methods = args.runs.split(","), args.methods.split(",")
    report: dict = {"subjects": args.subjects, "jobs": args.jobs, "runs": runs}
    if args.per_method:
        report["one_subject_s"] = per_method(runs, methods)
        for k, v in report["one_subject_s"].items():
            print(f"one subject, {k}: {v:.1f} s")
    t0 = time.perf_counter()
    study = evaluate(
        "realistic", args.subjects, methods, runs, seed=args.seed, jobs=args.jobs, progress=True
    )
    report["study_s"] = time.perf_counter() - t0
    write_population(study, args.out)
    s = study.summary
    print(
        f"\n{args.subjects} subjects, {len(methods)} methods, runs {','.join(runs)}, "
        f"{args.jobs} jobs: {report['study_s']:.1f} s ({report['study_s'] / 60:.1f} min)"
    )
    cols = ["reference", "method", "run", "n", "E_mm_mean", "E_mm_sd", "C_mean", "C_sd"]
    print(s[cols].to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    if len(study.failures):
        print(f"\n{len(study.failures)} failures:\n{study.failures.to_string(index=False)}")
    report["failures"] = len(study.failures)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=2)


if __name__ == "__main__":
    main()
