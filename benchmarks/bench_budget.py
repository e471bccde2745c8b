"""Benchmark: the full error budget, ``imututorial budget --subjects 10`` (issue 13, item 2).

Usage::

    .venv/bin/python benchmarks/bench_budget.py [--subjects 10] [--workers 2]
        [--methods m1,...] [--runs L_EF,L_SF,L_SA] [--sources sensor,...] [--out DIR]
        [--json OUT]

Every error source of :data:`imututorial.pipelines.budget.SOURCES` switched off alone from the
profile ``realistic`` and on alone from ``ideal`` (and all at once), every method, the paper's three
runs, ``--subjects`` subjects on the full protocol (seven slow and two fast repetitions per run),
``--workers`` processes. Prints the wall-clock time, the cost (configurations × subjects), the three
sources that explain the most of E per method (run-averaged ΔE against the Vicon wrist and against
the true wrist), and writes the tables, the Markdown summary and the tornado chart to ``--out``
(default ``_build/bench-budget``).
"""

from __future__ import annotations

import os

# one BLAS thread per worker process: the parallelism is across (configuration, subject)
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402


def main() -> None:
    from imututorial.methods import METHODS
    from imututorial.pipelines.budget import SOURCES, budget, top_sources, write_budget
    from imututorial.pipelines.reproduce import PAPER_RUNS

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--subjects", type=int, default=10)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--runs", default=",".join(PAPER_RUNS))
    p.add_argument("--sources", default=",".join(SOURCES))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="_build/bench-budget")
    p.add_argument("--json", help="write the timings and the top sources to this file")
    args = p.parse_args()
    methods, runs = args.methods.split(","), args.runs.split(",")
    sources = args.sources.split(",")
    t0 = time.perf_counter()
    result = budget(
        args.subjects,
        sources,
        methods,
        runs,
        seed=args.seed,
        jobs=args.workers,
        progress=True,
    )
    elapsed = time.perf_counter() - t0
    written = write_budget(result, args.out)
    cost = result.settings["configs"] * args.subjects
    print(
        f"\n{args.subjects} subjects × {result.settings['configs']} configurations = {cost} "
        f"subject evaluations of {len(methods)} methods on {','.join(runs)}, "
        f"{args.workers} workers: {elapsed:.0f} s ({elapsed / 60:.1f} min, "
        f"{elapsed * args.workers / cost:.1f} s per subject evaluation and worker)"
    )
    report = {
        "subjects": args.subjects,
        "workers": args.workers,
        "configs": result.settings["configs"],
        "seconds": elapsed,
        "failures": len(result.failures),
        "top3": {},
    }
    for ref in ("vicon", "truth"):
        top = top_sources(result, 3, reference=ref)
        print(f"\nTop three sources per method (background realistic, vs {ref} wrist):")
        print(top.to_string(index=False, float_format=lambda v: f"{v:.2f}"))
        report["top3"][ref] = top.to_dict(orient="records")
    if len(result.failures):
        print(f"\n{len(result.failures)} failures:\n{result.failures.to_string(index=False)}")
    print("\nWritten: " + ", ".join(str(w) for w in written))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=2)


if __name__ == "__main__":
    main()
