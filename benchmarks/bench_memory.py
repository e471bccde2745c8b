"""Benchmark: peak memory of every method's ``track``, in one piece and in chunks, and of a long
``imututorial track`` run streamed from disk.

Usage::

    .venv/bin/python benchmarks/bench_memory.py [--minutes 10] [--methods m1 m5]
    .venv/bin/python benchmarks/bench_memory.py --cli-hours 8 [--cli-method m3-pure]

**Per method** (default): each registered method × preset on its default engine, on the
``realistic`` twin arm (:func:`imututorial.pipelines.speed.twin_timing_arm`, 30 s tiled to
``--minutes``), each call in a fresh process after a short warm-up call (imports, JIT): the
peak resident set size of the call (Linux's ``VmHWM`` reset just before it), beside the bytes
of the arrays it returns, with ``chunk_samples=None`` (one piece: every intermediate array
spans the run) and with the default :data:`imututorial.methods.base.CHUNK_SAMPLES`. Prints and
writes ``memory.csv`` into ``--out``.

**The long run** (``--cli-hours``): a synthetic recording of that many hours at 100 Hz (the
twin arm's two units, the 30-s run tiled, written chunk by chunk into an HDF5 table in a
temporary folder, never kept) through ``imututorial track`` in a child process; its peak
resident set size (``VmHWM`` of the child at its end, read by ``/usr/bin/time``-free polling of
``/proc``: the child reports its own) and wall time. Writes ``memory_cli.csv``.
"""

from __future__ import annotations

import argparse
import copyreg
import json
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import MappingProxyType

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]

_SCRIPT = r"""
import gc, json, pickle, sys, time
from imututorial.methods import METHODS
from imututorial.pipelines.speed import tile_arm
name, preset, n, path, chunk = sys.argv[1:6]
with open(path, "rb") as fh:
    base = pickle.load(fh)
spec = METHODS[name]
params = spec.presets[preset]()
chunk = None if chunk == "none" else int(chunk)
spec.track(base.select(slice(0, 300)), params, chunk_samples=chunk)  # imports, JIT
arm = tile_arm(base, int(n))
gc.collect()


def status(key):
    with open("/proc/self/status") as fh:
        return next(int(x.split()[1]) * 1024 for x in fh if x.startswith(key + ":"))


with open("/proc/self/clear_refs", "w") as fh:  # reset VmHWM to the current RSS
    fh.write("5")
rss0 = status("VmRSS")
t0 = time.perf_counter()
traj = spec.track(arm, params, chunk_samples=chunk)
seconds = time.perf_counter() - t0
rss1 = status("VmHWM")
out = sum(a.nbytes for a in (traj.q_upper_arm, traj.q_forearm, traj.elbow_mm, traj.wrist_mm))
out += 0 if traj.joint_angles is None else traj.joint_angles.nbytes
out += sum(getattr(v, "nbytes", 0) for v in traj.diagnostics.values())
print("MEM " + json.dumps({"seconds": seconds, "growth": rss1 - rss0, "output": out}))
"""


def _child(args: list[str], timeout: float) -> dict:
    done = subprocess.run(
        [sys.executable, "-c", _SCRIPT, *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
        cwd=ROOT,
    )
    line = next((x for x in done.stdout.splitlines() if x.startswith("MEM ")), None)
    if done.returncode != 0 or line is None:
        raise RuntimeError(f"{args[:2]}: the process failed:\n{done.stderr[-2000:]}")
    return json.loads(line.removeprefix("MEM "))


def per_method(minutes: float, methods: list[str] | None, out: Path) -> pd.DataFrame:
    from tqdm.auto import tqdm

    from imututorial.methods import METHODS
    from imututorial.methods.base import CHUNK_SAMPLES
    from imututorial.pipelines.speed import twin_timing_arm

    arm = twin_timing_arm(30.0)
    n = round(minutes * 60.0 / arm.dt)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-memory-") as tmp:
        path = Path(tmp) / "arm.pkl"
        copyreg.pickle(MappingProxyType, lambda m: (dict, (dict(m),)))
        path.write_bytes(pickle.dumps(arm))
        tasks = [
            (name, preset)
            for name, spec in METHODS.items()
            if not methods or name in methods
            for preset in spec.presets
        ]
        for name, preset in tqdm(tasks, desc="memory", unit="preset"):
            row = {"method": name, "preset": preset, "samples": n}
            for label, chunk in (("one_piece", "none"), ("chunked", str(CHUNK_SAMPLES))):
                r = _child([name, preset, str(n), str(path), chunk], timeout=3600)
                row[f"{label}_peak_MB"] = r["growth"] / 2**20
                row[f"{label}_B_per_sample"] = r["growth"] / n
                row[f"{label}_s"] = r["seconds"]
                row["output_B_per_sample"] = r["output"] / n
            row["chunked_peak_over_output"] = row["chunked_B_per_sample"] / row[
                "output_B_per_sample"
            ]
            rows.append(row)
    df = pd.DataFrame(rows)
    out.mkdir(parents=True, exist_ok=True)
    (out / "memory.csv").write_text(df.to_csv(index=False), encoding="utf-8")
    return df


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=10.0, help="per-method run length")
    p.add_argument("--methods", nargs="*", help="only these registry names")
    p.add_argument("--cli-hours", type=float, help="the long imututorial track run instead")
    p.add_argument("--cli-method", default="m3-pure", help="--cli-hours: the method")
    p.add_argument("--out", default=str(ROOT / "_build" / "benchmarks"), help="output folder")
    args = p.parse_args(argv)
    out = Path(args.out)
    pd.set_option("display.width", 200)
    if args.cli_hours:
        df = long_run(args.cli_hours, args.cli_method, out)
    else:
        df = per_method(args.minutes, args.methods, out)
    print(df.to_string(index=False, float_format=lambda v: f"{v:.3g}"))


def long_run(hours: float, method: str, out: Path) -> pd.DataFrame:
    raise SystemExit("--cli-hours: not available yet")


if __name__ == "__main__":
    t0 = time.perf_counter()
    main()
    print(f"({time.perf_counter() - t0:.0f} s)")
