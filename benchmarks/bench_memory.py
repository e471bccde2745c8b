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
writes ``memory_<minutes>min.csv`` into ``--out`` (``--chunked-only``: the chunked calls alone).

**The long run** (``--cli-hours``): a synthetic recording of that many hours at 100 Hz (the
twin arm's two units, the 30-s run tiled, written chunk by chunk into an HDF5 table in a
temporary folder, never kept) through ``imututorial track`` in a child process: its peak
resident set size (the child's ``ru_maxrss``) and wall time; first a ``--whole-hours``
recording (default half an hour) tracked whole and streamed, for the comparison. Writes
``memory_cli.csv``.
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


def per_method(
    minutes: float, methods: list[str] | None, out: Path, chunked_only: bool = False
) -> pd.DataFrame:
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
            modes = [("one_piece", "none"), ("chunked", str(CHUNK_SAMPLES))]
            for label, chunk in modes[1:] if chunked_only else modes:
                r = _child([name, preset, str(n), str(path), chunk], timeout=3600)
                row[f"{label}_peak_MB"] = r["growth"] / 2**20
                row[f"{label}_B_per_sample"] = r["growth"] / n
                row[f"{label}_s"] = r["seconds"]
                row["output_B_per_sample"] = r["output"] / n
            row["chunked_peak_over_output"] = (
                row["chunked_B_per_sample"] / row["output_B_per_sample"]
            )
            rows.append(row)
    df = pd.DataFrame(rows)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"memory_{minutes:g}min.csv").write_text(df.to_csv(index=False), encoding="utf-8")
    return df


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=10.0, help="per-method run length")
    p.add_argument("--methods", nargs="*", help="only these registry names")
    p.add_argument("--chunked-only", action="store_true", help="skip the one-piece calls")
    p.add_argument("--cli-hours", type=float, help="the long imututorial track run instead")
    p.add_argument("--cli-method", default="m3-pure", help="--cli-hours: the method")
    p.add_argument(
        "--whole-hours", type=float, default=0.5, help="--cli-hours: the run tracked whole too"
    )
    p.add_argument("--out", default=str(ROOT / "_build" / "benchmarks"), help="output folder")
    args = p.parse_args(argv)
    out = Path(args.out)
    pd.set_option("display.width", 200)
    if args.cli_hours:
        df = long_run(args.cli_hours, args.cli_method, out, args.whole_hours)
    else:
        df = per_method(args.minutes, args.methods, out, args.chunked_only)
    print(df.to_string(index=False, float_format=lambda v: f"{v:.3g}"))


def synthetic_recording(path: Path, hours: float, *, rate_hz: float = 100.0) -> int:
    """Write a two-unit recording of ``hours`` at ``rate_hz`` into the HDF5 table ``path``,
    piece by piece (never whole in memory): 1 s of rest, then both units turning at smooth
    rates, with noise, the field of a 60° dip and the true orientation as the reference.
    Returns its rows."""
    import h5py
    import numpy as np

    from imututorial.rotations import quaternion as quat

    n = round(hours * 3600.0 * rate_hz)
    dt = 1.0 / rate_hz
    rng = np.random.default_rng(0)
    m_w = 40 * np.array([0.0, np.cos(np.radians(60)), -np.sin(np.radians(60))])
    piece = 1 << 18
    with h5py.File(path, "w") as fh:
        fh.attrs["format"] = "imututorial-imu-table 1"
        fh.create_dataset("time", shape=(n,), dtype="f8", chunks=(min(8192, n),))
        sets = {}
        for unit in ("a", "b"):
            g = fh.create_group(unit)
            for ch, w in (("acc", 3), ("gyro", 3), ("mag", 3), ("quat", 4)):
                sets[unit, ch] = g.create_dataset(
                    ch, shape=(n, w), dtype="f8", chunks=(min(8192, n), w)
                )
        q0 = {u: np.array([1.0, 0.0, 0.0, 0.0]) for u in ("a", "b")}
        for a in range(0, n, piece):
            b = min(a + piece, n)
            t = np.arange(a, b) * dt
            fh["time"][a:b] = t
            for k, unit in enumerate(("a", "b")):
                w = np.column_stack([np.sin(0.7 * t + k), np.cos(1.3 * t), 0.4 * np.sin(0.2 * t)])
                w[t < 1.0] = 0.0
                q = quat.integrate_sequence(q0[unit], w, dt)
                q0[unit] = quat.integrate(q[-1], w[-1], dt)
                inv = quat.conjugate(q)
                sets[unit, "acc"][a:b] = quat.rotate(inv, np.array([0, 0, 9.81])) + rng.normal(
                    0, 0.02, (b - a, 3)
                )
                sets[unit, "gyro"][a:b] = w + rng.normal(0, 0.002, (b - a, 3))
                sets[unit, "mag"][a:b] = quat.rotate(inv, m_w) + rng.normal(0, 0.2, (b - a, 3))
                sets[unit, "quat"][a:b] = q
    return n


_CHAIN = """\
segments:
  - name: upper
    unit: a
    length_m: 0.30
  - name: lower
    parent: upper
    unit: b
    length_m: 0.25
"""


_PEAK = (
    "import resource, subprocess, sys; r = subprocess.run(sys.argv[1:]); "
    "print('PEAK', resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss); sys.exit(r.returncode)"
)


def _cli_run(data: Path, chain: Path, out: Path, method: str, stream: bool) -> dict:
    """``imututorial track`` in a child process: its wall time and peak RSS (``ru_maxrss`` of
    the command, the only child of a small wrapper process)."""
    argv = [sys.executable, "-m", "imututorial", "track", "--data", str(data), "--chain"]
    argv += [str(chain), "--out", str(out), "--method", method, "--force"]
    argv += ["--stream"] if stream else []
    t0 = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-c", _PEAK, *argv], capture_output=True, text=True, check=False, cwd=ROOT
    )
    seconds = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(f"imututorial track failed:\n{done.stderr[-2000:]}")
    lines = done.stdout.strip().splitlines()
    peak = int(lines[-1].split()[1]) * 1024
    return {"seconds": seconds, "peak_MB": peak / 2**20, "printed": "\n".join(lines[:-1])}


def long_run(hours: float, method: str, out: Path, whole_hours: float = 0.5) -> pd.DataFrame:
    """A short recording tracked whole and streamed, then the long one streamed (each a fresh
    child process, the shortest first so that each child's peak is its own)."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-memory-cli-") as tmp:
        tmp = Path(tmp)
        chain = tmp / "CHAIN.yaml"
        text = _CHAIN
        if method in ("m4", "m5"):  # the chain methods need every unit's placement
            text = text.replace(
                "length_m", "placement: {q_segment_sensor: [1, 0, 0, 0]}\n    length_m"
            )
        chain.write_text(text, encoding="utf-8")
        for h, modes in ((whole_hours, (False, True)), (hours, (True,))):
            data = tmp / f"rec-{h:g}h.h5"
            t0 = time.perf_counter()
            n = synthetic_recording(data, h)
            made = time.perf_counter() - t0
            for stream in modes:
                r = _cli_run(data, chain, tmp / "out", method, stream)
                rows.append(
                    {
                        "hours": h,
                        "rows": n,
                        "method": method,
                        "streamed": stream,
                        "peak_MB": r["peak_MB"],
                        "peak_B_per_row": r["peak_MB"] * 2**20 / n,
                        "seconds": r["seconds"],
                        "file_MB": data.stat().st_size / 2**20,
                        "made_s": made,
                    }
                )
                print(r["printed"].splitlines()[0], flush=True)
            data.unlink()
    df = pd.DataFrame(rows)
    out.mkdir(parents=True, exist_ok=True)
    (out / "memory_cli.csv").write_text(df.to_csv(index=False), encoding="utf-8")
    return df


if __name__ == "__main__":
    t0 = time.perf_counter()
    main()
    print(f"({time.perf_counter() - t0:.0f} s)")
