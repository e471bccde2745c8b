"""Benchmark: simulate and write one complete twin data set on one core.

Usage: ``.venv/bin/python benchmarks/bench_twin.py [--repeat N] [--json OUT]``

A "complete" data set is the default configuration: the static session, the calibration
session (N- and T-pose) and the analysis session with all ten functional runs (about 230 s of
recording, nine units, eleven Vicon clusters). Target (issue #3): under 10 s on one core.
"""

from __future__ import annotations

import os

# one core: pin the BLAS/OpenMP pools before numpy is imported
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

from imututorial.twin import TwinConfig, simulate_all, write_sessions  # noqa: E402


def run_once(config: TwinConfig) -> dict[str, float]:
    t0 = time.perf_counter()
    sessions = simulate_all(config)
    t1 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        write_sessions(sessions, tmp)
        t2 = time.perf_counter()
    samples = sum(s.n_samples for s in sessions.values())
    return {"simulate_s": t1 - t0, "write_s": t2 - t1, "total_s": t2 - t0, "samples": samples}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--json", help="also write the results as JSON")
    args = p.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    config = TwinConfig()
    runs = [run_once(config) for _ in range(args.repeat)]
    med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    recorded = med["samples"] / 100.0
    print(f"complete twin data set: {int(med['samples'])} samples ({recorded:.0f} s recorded)")
    print(
        f"median of {args.repeat}: simulate {med['simulate_s']:.2f} s, write "
        f"{med['write_s']:.2f} s, total {med['total_s']:.2f} s on one core "
        f"({recorded / med['total_s']:.0f}x real time); target < 10 s: "
        f"{'met' if med['total_s'] < 10 else 'NOT met'}"
    )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"runs": runs, "median": med}, fh, indent=2)


if __name__ == "__main__":
    main()
