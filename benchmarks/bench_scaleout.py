"""Benchmark: a population study on Dask, subjects per second for 1, 2 and 4 workers, and the
client's peak memory.

Usage::

    .venv/bin/python benchmarks/bench_scaleout.py [--subjects 24] [--workers 1 2 4] [--small]
        [--profile realistic] [--methods m1] [--runs L_EF] [--seed 0] [--json OUT]
    .venv/bin/python benchmarks/bench_scaleout.py --scheduler tcp://HOST:8786 [--subjects 1000]

For each number of ``--workers`` a :class:`distributed.LocalCluster` on 127.0.0.1 (worker
processes of one thread each) is started *in a process of its own*, so that this process is the
client alone; every worker first evaluates one subject (imports and compiled kernels loaded:
the warm-up is not timed); then :func:`imututorial.pipelines.population.evaluate` runs
``--subjects`` subjects on it, the finished subjects streamed to a temporary folder
(``stream_to``). With ``--scheduler`` the study runs once on that cluster instead (a real one:
``dask scheduler`` on one machine, ``dask worker tcp://HOST:8786 --nthreads 1`` on each of the
others, every one with this package installed), with as many workers as it has.

One table: workers, subjects, wall-clock seconds, subjects per second, speed-up over the first
row, and the client's peak memory: the Python allocations during the study (``tracemalloc``
peak) and the process's peak resident set size. ``--small`` makes each subject the smallest
the pipeline takes (profile ``ideal``, the evaluated runs only, one slow and one fast
repetition), to measure the bookkeeping rather than the methods. Before the timed study the
client runs one of two subjects (its imports and first calls are not counted). On a shared
machine the seconds grow with the other processes' load: say so beside the table.
"""

from __future__ import annotations

import os

# one BLAS thread per worker process: the parallelism is across subjects
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import inspect  # noqa: E402
import json  # noqa: E402
import multiprocessing  # noqa: E402
import resource  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402
import warnings  # noqa: E402


def _serve(workers: int, address, stop) -> None:
    """A LocalCluster of ``workers`` processes, kept until ``stop`` is set (in a child)."""
    from distributed import LocalCluster

    # the small subjects' one run makes the magnetometer fits fall back, each with a warning
    os.environ["PYTHONWARNINGS"] = "ignore::UserWarning"
    with LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        silence_logs=40,
    ) as cluster:
        address.put(cluster.scheduler_address)
        stop.wait()


def _config(args):
    from imututorial.twin.config import profile

    cfg = profile("ideal" if args.small else args.profile)
    if args.small:
        runs = tuple(args.runs.split(","))
        cfg = cfg.replace(motion=dataclasses.replace(cfg.motion, slow=1, fast=1, runs=runs))
    return cfg


def _warm(cfg, methods, runs) -> None:
    """One subject on a worker: its imports and compiled kernels loaded."""
    from imututorial.pipelines.population import evaluate_subject

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        evaluate_subject(cfg, 0, 0, methods, runs)


def _study(args, address: str) -> dict:
    """The timed study on the scheduler at ``address``; its row of the table."""
    from distributed import Client

    from imututorial.pipelines.population import evaluate

    cfg, methods, runs = _config(args), args.methods.split(","), args.runs.split(",")
    with Client(address) as client:
        workers = len(client.scheduler_info()["workers"])
        client.run(_warm, cfg, methods, runs)
    streams = "stream_to" in inspect.signature(evaluate).parameters  # older code: no streaming
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        extra = {"stream_to": tmp} if streams else {}
        # the client's imports and first calls, before its memory is traced
        evaluate(
            subjects=2, methods=methods, runs=runs, config=cfg, scheduler=address, progress=False
        )
        tracemalloc.start()
        t0 = time.perf_counter()
        study = evaluate(
            subjects=args.subjects,
            methods=methods,
            runs=runs,
            seed=args.seed,
            config=cfg,
            scheduler=address,
            progress=False,
            **extra,
        )
        seconds = time.perf_counter() - t0
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    assert sorted(set(study.per_subject.subject)) == list(range(args.subjects))
    return {
        "workers": workers,
        "subjects": args.subjects,
        "seconds": seconds,
        "subjects_per_s": args.subjects / seconds,
        "client_peak_MB": peak / 1e6,
        "client_maxrss_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "streamed": streams,
    }


def _on_local_cluster(args, workers: int) -> dict:
    ctx = multiprocessing.get_context("spawn")
    address, stop = ctx.Queue(), ctx.Event()
    server = ctx.Process(target=_serve, args=(workers, address, stop))
    server.start()
    try:
        return _study(args, address.get(timeout=300))
    finally:
        stop.set()
        server.join(timeout=60)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--subjects", type=int, default=24)
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2, 4])
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="a running Dask cluster")
    p.add_argument("--small", action="store_true", help="the smallest subjects (see above)")
    p.add_argument("--profile", default="realistic")
    p.add_argument("--methods", default="m1")
    p.add_argument("--runs", default="L_EF")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", help="write the table to this file")
    args = p.parse_args()
    if args.scheduler:
        rows = [_study(args, args.scheduler)]
    else:
        rows = [_on_local_cluster(args, w) for w in args.workers]
    first = rows[0]["subjects_per_s"]
    print(
        f"\n{args.subjects} subjects ({'small' if args.small else args.profile}), methods "
        f"{args.methods}, runs {args.runs}; {os.cpu_count()} cores, load average "
        f"{os.getloadavg()[0]:.1f} at the end"
    )
    print(
        f"{'workers':>7} {'subjects':>8} {'seconds':>8} {'subj/s':>7} {'speed-up':>8} "
        f"{'client peak MB':>14} {'client max RSS MB':>17}"
    )
    for r in rows:
        print(
            f"{r['workers']:>7} {r['subjects']:>8} {r['seconds']:>8.1f} "
            f"{r['subjects_per_s']:>7.2f} {r['subjects_per_s'] / first:>8.2f} "
            f"{r['client_peak_MB']:>14.1f} {r['client_maxrss_MB']:>17.0f}"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)


if __name__ == "__main__":
    main()
