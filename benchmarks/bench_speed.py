"""Benchmark: what every filter costs per sample, beside VQF, and how the cost scales.

Usage::

    .venv/bin/python benchmarks/bench_speed.py [--quick] [--repeat 3] [--budget 4]
        [--out _build/benchmarks] [--no-jit]
    .venv/bin/python benchmarks/bench_speed.py --scaling [--quick] [--minutes 1 10 100]
        [--subjects 2 4 16 64] [--max-call 300] [--jobs 2]
    .venv/bin/python benchmarks/bench_speed.py --all [--quick]     # the table, then the scaling

**The table** (one process, one run): every published filter of
:data:`imututorial.pipelines.speed.PEERS` (VQF offline and online, Fusion, the pure-Python Madgwick
and EKF of ``ahrs``, a bare filterpy 6×6 Kalman filter), and every registered method × every engine
it offers (``METHODS[name].engines``) × every preset, through
:func:`imututorial.pipelines.speed.speed_table`, on two inputs:

* BROAD trial 02 (53,240 samples at 285.7 Hz; :func:`imututorial.io.datasets.find`): the peers
  and the per-segment methods (1-3, per segment-sample: the trial's unit as both arm
  segments, :func:`imututorial.pipelines.speed.broad_arm`); skipped with a message when BROAD is
  absent;
* a 30-s arm of the ``realistic`` twin at 100 Hz (seed 0, run L_SF tiled; as
  :func:`imututorial.pipelines.speed.time_methods`): the peers (on the upper-arm unit) and every
  method (methods 4 and 5 per arm-sample).

Every timing is the best of ``--repeat`` calls, in CPU time of the process (``--clock cpu``; on
a shared machine a long call's wall-clock time grows with the other processes' load). An
estimator whose probe call predicts more than ``--budget`` seconds per call is timed on a prefix
of the input (the ``samples`` column): this is how the pure-Python ``ahrs`` filters and the
filterpy engines are timed on a shorter slice.
Each row's peak memory per sample (``peak_bytes_per_sample``) is
:func:`imututorial.pipelines.speed.peak_bytes` of one more, untimed call on the timed samples.
JIT compile time is measured separately (:func:`imututorial.pipelines.speed.jit_times`): a fresh
process with an empty ``NUMBA_CACHE_DIR`` (compile), then a second fresh process (cache load).
The run ends with the one table (:func:`imututorial.pipelines.speed.speed_summary`: cost,
ratio to VQF, peak memory per sample, compile time), which the all-methods chapter shows
(:func:`imututorial.booktools.speed.cost_table` reads ``speed.csv`` and ``speed_jit.csv``).
Writes ``speed.csv``, ``speed_jit.csv``, ``speed_summary.csv`` and ``speed.png`` into
``--out``.

**The scaling run** (``--scaling``): each method × engine (paper preset) on 1, 10 and 100
minutes of the twin arm (the 30-s realistic arm tiled, 100 Hz), each length in a fresh
process that reports the call's time and its peak memory (the peak resident set size of the
call: Linux's ``VmHWM`` reset just before it, else ``getrusage`` maxrss; beside the bytes of
the returned arrays); a length whose time predicted
from the previous one exceeds ``--max-call`` seconds is skipped and listed as such. Then the
population study (:func:`imututorial.pipelines.population.evaluate`, joblib, ``--jobs`` workers,
each method's default engine) on 2 to 64 subjects (run L_EF). Writes ``scaling.csv``,
``scaling_subjects.csv`` and ``scaling.png``.

``--quick`` is a smoke run (a short BROAD slice, a 5-s arm, one repeat, the JIT compile time of
the first compiled method only; scaling at 0.1 and 0.3 minutes and 2 subjects). The machine's
load changes every number: run it with ``nice`` on an otherwise idle machine and read ratios,
not absolute times.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse  # noqa: E402
import copyreg  # noqa: E402
import json  # noqa: E402
import pickle  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from types import MappingProxyType  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from imututorial.io.files import atomic_write_bytes, atomic_write_text  # noqa: E402
from imututorial.pipelines.speed import twin_timing_arm  # noqa: E402

DEFAULT_OUT = Path(__file__).resolve().parents[1] / "_build" / "benchmarks"
BROAD_TRIAL = 2


def broad_input(samples: int | None):
    """BROAD trial 02 as a two-segment timing arm, or ``None`` (with the reason printed)."""
    from imututorial.io import datasets
    from imututorial.pipelines import broad
    from imututorial.pipelines.speed import broad_arm

    root = datasets.find("broad", trials=[BROAD_TRIAL])
    if root is None:
        print(
            f"BROAD trial {BROAD_TRIAL:02d} not found: skipping the per-segment rows on BROAD. "
            + datasets.explain_missing("broad", trials=[BROAD_TRIAL])
        )
        return None, None
    path = next(p for p in broad.list_trials(root) if p.name.startswith(f"{BROAD_TRIAL:02d}_"))
    trial = broad.read_trial(path)
    return broad_arm(trial, samples), trial


def _plot_table(table: pd.DataFrame) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from imututorial.viz.plots import figure_png  # imports pyplot: after the backend is chosen

    blocks = list(dict.fromkeys(table.data))
    fig, axes = plt.subplots(
        1, len(blocks), figsize=(6.5 * len(blocks), 0.32 * table.groupby("data").size().max() + 2)
    )
    axes = np.atleast_1d(axes)
    for ax, block in zip(axes, blocks, strict=True):
        t = table[table.data == block]
        labels = [
            f"{r.estimator} [{r.engine}]" + (f" {r.preset}" if r.preset else "")
            if r.preset
            else r.estimator
            for r in t.itertuples()
        ]
        palette = {"fast": "tab:orange", "filterpy": "tab:blue"}  # peers: gray
        colors = [
            palette.get(r.engine, "tab:gray") if r.preset else "tab:gray" for r in t.itertuples()
        ]
        ax.barh(range(len(t)), t.ratio_to_vqf, color=colors)
        ax.set_yticks(range(len(t)), labels, fontsize=8)
        ax.invert_yaxis()
        ax.set_xscale("log")
        ax.axvline(1.0, color="k", lw=0.8)
        ax.set_xlabel("cost per sample / VQF offline (log)")
        ax.set_title(block, fontsize=10)
    fig.tight_layout()
    return figure_png(fig)


def run_table(args) -> None:
    from imututorial.methods import METHODS
    from imututorial.pipelines.speed import (
        MEMORY_COLUMN,
        is_per_segment,
        jit_times,
        speed_summary,
        speed_table,
    )

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    repeat = 1 if args.quick else args.repeat
    budget = 0.5 if args.quick else args.budget
    segment_methods = [n for n in METHODS if is_per_segment(n)]
    print(
        f"{platform.node()} · {os.cpu_count()} CPUs · load {os.getloadavg()[0]:.2f} · "
        f"python {platform.python_version()} · best of {repeat} ({args.clock} time) · "
        f"budget {budget:g} s per call"
    )
    print("engines:", ", ".join(f"{n}: {'/'.join(s.engines)}" for n, s in METHODS.items()))
    tables = []
    arm, trial = broad_input(3000 if args.quick else None)
    if arm is not None:
        label = f"BROAD {trial.name[:2]} ({trial.rate_hz:.1f} Hz)"
        print(f"timing on {label}, {arm.n_samples} samples ...", flush=True)
        tables.append(
            speed_table(
                arm,
                methods=segment_methods,
                presets=None,
                data=label,
                repeat=repeat,
                budget_s=budget,
                clock=args.clock,
                progress=True,
                memory=True,
            )
        )
    seconds = 5.0 if args.quick else 30.0
    arm = twin_timing_arm(seconds)
    label = f"twin arm {seconds:g} s ({1 / arm.dt:.0f} Hz)"
    print(f"timing on {label}, {arm.n_samples} samples ...", flush=True)
    tables.append(
        speed_table(
            arm,
            presets=None,
            data=label,
            repeat=repeat,
            budget_s=budget,
            clock=args.clock,
            progress=True,
            memory=True,
        )
    )
    table = pd.concat(tables, ignore_index=True)
    pd.set_option("display.width", 200)
    pd.set_option("display.max_columns", 20)
    shown = table.drop(columns=["repeat"]).copy()
    print("\nPer-sample cost (µs), ratio to VQF offline on the same data, × real time:\n")
    print(
        shown.to_string(
            index=False,
            formatters={
                "seconds": "{:.3f}".format,
                "us_per_sample": "{:.2f}".format,
                "ratio_to_vqf": "{:.1f}".format,
                "x_real_time": "{:.0f}".format,
                MEMORY_COLUMN: "{:.0f}".format,
            },
        )
    )
    written = [
        atomic_write_text(out / "speed.csv", table.to_csv(index=False)),
        atomic_write_bytes(out / "speed.png", _plot_table(table)),
    ]
    jit = None
    if args.no_jit:
        print("\nJIT compile time: not measured (--no-jit)")
    else:
        compiled = [n for n, s in METHODS.items() if "fast" in s.engines]
        if args.quick and compiled:  # a smoke run: one method's compilation
            print(f"\n--quick: JIT compile time of {compiled[0]} only")
            compiled = compiled[:1]
        with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
            jit = jit_times(compiled, cache_dir=Path(cache) / "cache")
        if jit.empty:
            print("\nJIT compile time: no registered method offers a 'fast' engine yet")
        else:
            print("\nJIT (fresh process, empty NUMBA_CACHE_DIR; then a second fresh process):")
            print(jit.round(3).to_string(index=False))
            print(
                f"sum over these methods: compile {jit.compile_s.sum():.1f} s wall "
                f"({jit.compile_cpu_s.sum():.1f} s CPU), cache load "
                f"{jit.cache_load_s.sum():.2f} s wall ({jit.cache_load_cpu_s.sum():.2f} s CPU)"
            )
        written.append(atomic_write_text(out / "speed_jit.csv", jit.to_csv(index=False)))
    summary = speed_summary(table, jit)
    print(
        "\nThe one table: cost per sample (µs), ratio to VQF, peak memory per sample (bytes), "
        "compile time (s CPU, fast engines):\n"
    )
    print(
        summary.to_string(
            index=False,
            formatters={
                "us_per_sample": "{:.2f}".format,
                "ratio_to_vqf": "{:.1f}".format,
                "x_real_time": "{:.0f}".format,
                MEMORY_COLUMN: "{:.0f}".format,
                "compile_cpu_s": "{:.1f}".format,
            },
            na_rep="",
        )
    )
    written.append(atomic_write_text(out / "speed_summary.csv", summary.to_csv(index=False)))
    print("\nwrote", ", ".join(str(p) for p in written))


# --------------------------------------------------------------------------------------------
# --scaling
# --------------------------------------------------------------------------------------------

_SIZE_SCRIPT = r"""
import json, pickle, resource, sys, time
from imututorial.methods import METHODS
from imututorial.pipelines.speed import tile_arm
name, engine, n, path = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
with open(path, "rb") as fh:
    base = pickle.load(fh)
spec = METHODS[name]
params = spec.presets["paper"]()
spec.track(base.select(slice(0, 200)), params, engine=engine)  # imports, JIT
arm = tile_arm(base, n)
import gc
gc.collect()


def status(key):
    with open("/proc/self/status") as fh:
        return next(int(x.split()[1]) * 1024 for x in fh if x.startswith(key + ":"))


try:  # Linux: reset the peak RSS (VmHWM) to the current RSS, so the peak is the call's own
    with open("/proc/self/clear_refs", "w") as fh:
        fh.write("5")
    rss0, how = status("VmRSS"), "VmHWM"
except OSError:
    rss0, how = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024, "ru_maxrss"
t0, c0 = time.perf_counter(), time.process_time()
traj = spec.track(arm, params, engine=engine)
seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
if how == "VmHWM":
    rss1 = status("VmHWM")
else:
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
out_bytes = sum(
    a.nbytes for a in (traj.q_upper_arm, traj.q_forearm, traj.elbow_mm, traj.wrist_mm)
) + (0 if traj.joint_angles is None else traj.joint_angles.nbytes) + sum(
    getattr(v, "nbytes", 0) for v in traj.diagnostics.values()
)
in_bytes = sum(
    a.nbytes for s in arm.segments.values() for a in (s.acc, s.gyro, s.mag) if a is not None
)
result = {"seconds": seconds, "cpu_s": cpu, "rss_before": rss0, "rss_after": rss1, "how": how,
          "output_bytes": out_bytes, "input_bytes": in_bytes}
print("SIZE-RESULT " + json.dumps(result))
"""


def _size_run(name: str, engine: str, n: int, arm_path: Path, timeout: float) -> dict:
    done = subprocess.run(
        [sys.executable, "-c", _SIZE_SCRIPT, name, engine, str(n), str(arm_path)],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )
    line = next((x for x in done.stdout.splitlines() if x.startswith("SIZE-RESULT ")), None)
    if done.returncode != 0 or line is None:
        raise RuntimeError(f"{name}/{engine} n={n}: the process failed:\n{done.stderr[-2000:]}")
    return json.loads(line.removeprefix("SIZE-RESULT "))


def scaling_lengths(
    minutes: list[float], max_call: float, tmp: Path, engines: list[str] | None = None
) -> pd.DataFrame:
    from tqdm.auto import tqdm

    from imututorial.methods import METHODS
    from imututorial.pipelines.speed import is_per_segment

    arm = twin_timing_arm(30.0)
    path = tmp / "arm.pkl"
    # the calibration holds read-only mappings: pickle them as the dicts they wrap
    copyreg.pickle(MappingProxyType, lambda m: (dict, (dict(m),)))
    path.write_bytes(pickle.dumps(arm))
    rows = []
    tasks = [(n, e) for n, s in METHODS.items() for e in s.engines if not engines or e in engines]
    for name, engine in tqdm(tasks, desc="scaling", unit="method"):
        per_sample = None
        for m in sorted(minutes):
            n = round(m * 60.0 / arm.dt)
            row = {"method": name, "engine": engine, "minutes": m, "samples": n}
            predicted = None if per_sample is None else per_sample * n
            if predicted is not None and predicted > max_call:
                rows.append({**row, "status": f"skipped (predicted {predicted:.0f} s)"})
                continue
            r = _size_run(name, engine, n, path, timeout=max(600.0, 3 * (predicted or 0)))
            per_sample = r["seconds"] / n  # wall: what the next length will take
            growth = max(0, r["rss_after"] - r["rss_before"])
            rows.append(
                {
                    **row,
                    "status": "ok",
                    "seconds": r["seconds"],
                    "cpu_s": r["cpu_s"],
                    "cpu_us_per_sample": 1e6 * r["cpu_s"] / n,
                    "per": "segment-sample x2" if is_per_segment(name) else "arm-sample",
                    "peak_growth_MB": growth / 2**20,
                    "memory": r["how"],
                    "output_MB": r["output_bytes"] / 2**20,
                    "input_MB": r["input_bytes"] / 2**20,
                    "peak_growth_bytes_per_sample": growth / n,
                    "output_bytes_per_sample": r["output_bytes"] / n,
                }
            )
    return pd.DataFrame(rows)


def scaling_subjects(counts: list[int], jobs: int) -> pd.DataFrame:
    from imututorial.pipelines.population import evaluate

    rows = []
    for k in sorted(counts):
        t0 = time.perf_counter()
        study = evaluate("realistic", subjects=k, runs=("L_EF",), seed=0, jobs=jobs, progress=True)
        s = time.perf_counter() - t0
        rows.append(
            {
                "subjects": k,
                "jobs": jobs,
                "seconds": s,
                "seconds_per_subject": s / k,
                "failures": len(study.failures),
            }
        )
        print(f"{k} subjects, {jobs} jobs: {s:.1f} s ({s / k:.1f} s per subject)", flush=True)
    return pd.DataFrame(rows)


def _plot_scaling(lengths: pd.DataFrame, subjects: pd.DataFrame) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from imututorial.viz.plots import figure_png  # imports pyplot: after the backend is chosen

    fig, axes = plt.subplots(1, 3, figsize=(16, 4.8))
    ok = lengths[lengths.status == "ok"]
    for (name, engine), g in ok.groupby(["method", "engine"], sort=False):
        label = f"{name} [{engine}]"
        (line,) = axes[0].loglog(g.minutes, g.cpu_s, "o-", label=label)
        axes[1].semilogx(g.minutes, g.peak_growth_bytes_per_sample, "o-", color=line.get_color())
        axes[1].semilogx(g.minutes, g.output_bytes_per_sample, ":", color=line.get_color())
    axes[0].set(xlabel="recording (min)", ylabel="CPU time of one call (s)", title="cost vs length")
    axes[1].set(
        xlabel="recording (min)",
        ylabel="peak-memory growth / sample (bytes)",
        title="peak memory of the call (dotted: the arrays it returns)",
    )
    axes[0].legend(fontsize=7)
    if len(subjects):
        axes[2].loglog(subjects.subjects, subjects.seconds, "o-", label="measured")
        last = subjects.iloc[-1]
        axes[2].loglog(
            subjects.subjects,
            last.seconds * subjects.subjects / last.subjects,
            "k:",
            label="linear through the last point",
        )
        axes[2].legend(fontsize=7)
    axes[2].set(xlabel="subjects", ylabel="wall-clock (s)", title="population study (L_EF)")
    fig.tight_layout()
    return figure_png(fig)


def run_scaling(args) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    minutes = [0.1, 0.3] if args.quick else args.minutes
    counts = ([2] if args.subjects else []) if args.quick else args.subjects
    with tempfile.TemporaryDirectory(prefix="bench-scaling-") as tmp:
        lengths = scaling_lengths(minutes, args.max_call, Path(tmp), args.engines)
    pd.set_option("display.width", 200)
    pd.set_option("display.max_columns", 20)
    print("\nCost and peak memory vs recording length (twin arm tiled, paper preset):\n")
    print(lengths.round(3).to_string(index=False))
    subjects = scaling_subjects(counts, args.jobs) if counts else pd.DataFrame()
    if len(subjects):
        print("\nPopulation study (default engines):\n")
        print(subjects.round(2).to_string(index=False))
    written = [
        atomic_write_text(out / "scaling.csv", lengths.to_csv(index=False)),
        atomic_write_text(out / "scaling_subjects.csv", subjects.to_csv(index=False)),
        atomic_write_bytes(out / "scaling.png", _plot_scaling(lengths, subjects)),
    ]
    print("\nwrote", ", ".join(str(p) for p in written))


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="a short smoke run")
    p.add_argument("--repeat", type=int, default=3, help="calls per timing (the best counts)")
    p.add_argument("--budget", type=float, default=4.0, help="seconds per call before slicing")
    p.add_argument(
        "--clock", default="cpu", choices=("cpu", "wall"), help="process CPU time or wall clock"
    )
    p.add_argument("--out", default=str(DEFAULT_OUT))
    p.add_argument("--no-jit", action="store_true", help="skip the JIT compile measurement")
    p.add_argument("--scaling", action="store_true", help="the scaling run instead")
    p.add_argument("--all", action="store_true", help="the table, then the scaling run")
    p.add_argument("--minutes", type=float, nargs="+", default=[1.0, 10.0, 100.0])
    p.add_argument("--subjects", type=int, nargs="*", default=[2, 4, 16, 64])
    p.add_argument("--max-call", type=float, default=300.0, help="longest predicted call (s)")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--engines", nargs="*", help="--scaling: only these engines (default: all)")
    args = p.parse_args(argv)
    if not args.scaling:
        run_table(args)
    if args.scaling or args.all:
        run_scaling(args)


if __name__ == "__main__":
    main()
