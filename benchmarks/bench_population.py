"""Benchmark: the full population study, ``imututorial evaluate --profile realistic --subjects 20``.

Usage::

    .venv/bin/python benchmarks/bench_population.py [--subjects 20] [--jobs 2]
        [--runs L_EF,L_SF,L_SA] [--methods m1,...] [--per-method] [--no-oracle] [--out DIR]
        [--json OUT]

Runs every method on the paper's three runs (or ``--runs``) for ``--subjects`` subjects of the
``realistic`` profile with ``--jobs`` worker processes, prints the wall-clock time and the
summary table (mean ± sd of E and C per method and run), and writes the study's CSV, Markdown
and figure to ``--out``. With ``--per-method`` it also times one subject per method serially
(simulation and each method separately), to show where the time goes. Target (issue #9):
under 15 minutes for 20 subjects on 2 cores.

Then (unless ``--no-oracle``) the oracle table: the methods with an oracle variant (4 and 5)
on the same number of subjects with the ``paper`` preset and with ``oracle`` (the subject's
true geometry), through :func:`imututorial.pipelines.population.compare_methods` with the paper's
repetitions. Each subject is simulated once for both presets, and performs only the
evaluated runs, so its data are not bit-identical to the main study's subject of the same
index (which performs all ten runs); the table's paper column is its own reference. Written
to ``--out`` as ``oracle_table.md`` and ``oracle_gain.csv``.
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
    from imututorial.pipelines.population import memory_dataset, subject_config
    from imututorial.pipelines.reproduce import reproduce
    from imututorial.twin.config import profile

    t0 = time.perf_counter()
    dataset = memory_dataset(subject_config(profile("realistic"), 0, 0))
    out = {"simulate+read": time.perf_counter() - t0}
    for name in methods:
        t0 = time.perf_counter()
        reproduce(dataset, [name], runs, mode="proper", progress=False)
        out[name] = time.perf_counter() - t0
    return out


def oracle_table(args, runs: list[str], methods: list[str]) -> dict:
    """The paper and oracle presets of the methods with an oracle variant, paired per
    subject; prints and writes the table, returns the timing and the gains."""
    from pathlib import Path

    import pandas as pd

    from imututorial.io.files import atomic_write_text, markdown_table
    from imututorial.methods import METHODS
    from imututorial.pipelines.population import compare_methods

    names = [m for m in methods if hasattr(METHODS[m].params, "oracle")]
    if not names:
        return {}
    t0 = time.perf_counter()
    comp = compare_methods(
        methods=names,
        subjects=args.subjects,
        seed=args.seed,
        runs=runs,
        presets=("paper",),
        repetitions=None,
        beyond=False,  # the oracle table only: method 6 (beyond the paper) is not used here
        jobs=args.jobs,
        progress=True,
    )
    seconds = time.perf_counter() - t0
    print(
        f"\noracle table: methods {','.join(names)}, {args.subjects} subjects, presets paper "
        f"and oracle, {args.jobs} jobs: {seconds:.1f} s ({seconds / 60:.1f} min)"
    )
    out, gains, frames, text = Path(args.out), {}, [], []
    for ref in ("truth", "vicon"):
        tab = comp.oracle_table(ref)
        print(f"E (mm) against the {ref} wrist, mean ± sd over subjects:")
        print(tab.to_string())
        flat = tab.copy()
        flat.columns = [" ".join(c).strip() for c in flat.columns]
        text += [f"## E (mm) against the {ref} wrist", "", markdown_table(flat.reset_index()), ""]
        for label in tab.index:
            g = comp.oracle_gain(label, ref)
            gains[f"{label} {ref}"] = g.diff_mean.round(2).to_dict()
            frames.append(g.reset_index().assign(method=label, reference=ref))
    if len(comp.failures):
        print(f"{len(comp.failures)} failures:\n{comp.failures.to_string(index=False)}")
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "oracle_table.md", "\n".join(text))
    atomic_write_text(out / "oracle_gain.csv", pd.concat(frames).to_csv(index=False))
    return {"seconds": seconds, "paper_minus_oracle_mm": gains, "failures": len(comp.failures)}


def main() -> None:
    from imututorial.methods import METHODS
    from imututorial.pipelines.population import evaluate, write_population
    from imututorial.pipelines.reproduce import PAPER_RUNS

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--subjects", type=int, default=20)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--runs", default=",".join(PAPER_RUNS))
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--per-method", action="store_true", help="also time one subject per method")
    p.add_argument("--no-oracle", action="store_true", help="skip the oracle table")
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
    if not args.no_oracle:
        report["oracle"] = oracle_table(args, runs, methods)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=2)


if __name__ == "__main__":
    main()
