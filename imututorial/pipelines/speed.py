"""What a filter costs: the per-sample time of our methods and of published filters, side by side.

:func:`speed_table` times, in one process and on the same data, every registered method with
every engine it offers (:attr:`imututorial.methods.MethodSpec.engines`) and the published
filters of :data:`PEERS`: VQF (C++ core, offline and online), x-io Fusion (C core), the
pure-Python Madgwick and EKF of the ``ahrs`` package, and a bare filterpy 6×6 Kalman filter
(predict + update, no model: the per-call cost of filterpy's objects alone). Each row gives the
time per sample, its ratio to VQF's offline filter measured in the same call, and how many
times faster than real time it runs.

What a "sample" is depends on the estimator: one unit's sample for the peers; one
**segment-sample** for the per-segment methods (1-3: one orientation filter per unit, timed on
the arm's two segments and divided by two); one **arm-sample** for the chain methods (4 and 5,
every unit of the arm in one filter). A method counts as per-segment when its module offers a
per-unit ``orientation`` function.

Each timing is the minimum of ``repeat`` calls of the process's CPU time (``clock="cpu"``, the
default; see :func:`best_time`: on a shared machine the wall-clock time of a long call grows
with the other processes' load, its CPU time hardly), and a shared machine only ever makes a
call slower. ``x_real_time`` is the recorded duration over that time. An estimator whose first,
short probe call predicts more than ``budget_s`` seconds (wall clock) per call on the whole
input (a second probe confirms it, in case the first one was a JIT compilation) is timed on a
prefix of the input instead (the ``samples`` column says on how many); the probe calls absorb a
JIT compilation, so the timed calls never include it (:func:`jit_times` measures compilation
separately, in fresh processes). :func:`time_methods` is the short table (every method and
preset on one arm, no peers).

:func:`time_methods` lived in :mod:`imututorial.pipelines.reproduce` before; it moved here
without a re-export there: a re-export would keep ``reproduce`` importing ``speed`` while
``speed`` uses ``reproduce``, an import cycle. Import it from here.

The timings depend on the machine and on its load: this module measures, it never asserts.

>>> from imututorial.pipelines.speed import speed_table, timing_arm          # doctest: +SKIP
>>> from imututorial.pipelines.reproduce import twin_dataset                  # doctest: +SKIP
>>> speed_table(timing_arm(twin_dataset(), seconds=10.0))           # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import gc
import json
import os
import subprocess
import sys
import time
import tracemalloc
import warnings
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from imututorial.arm import ArmCalibration, ArmInput, SegmentSignals
from imututorial.calibration import arm_input, calibrate_arm, segment_units
from imututorial.errors import ConfigurationError, FallbackWarning

if TYPE_CHECKING:  # pragma: no cover
    from imututorial.io.recording import DataSet

__all__ = [
    "CLOCKS",
    "COLUMNS",
    "MEMORY_COLUMN",
    "PEERS",
    "SUMMARY_COLUMNS",
    "Peer",
    "best_time",
    "broad_arm",
    "is_per_segment",
    "jit_times",
    "peak_bytes",
    "speed_summary",
    "speed_table",
    "state_size",
    "tile_arm",
    "time_method",
    "time_methods",
    "time_peer",
    "timing_arm",
    "twin_timing_arm",
    "warm_engines",
]

#: Columns of :func:`speed_table`.
COLUMNS: tuple[str, ...] = (
    "estimator",
    "engine",
    "preset",
    "per",
    "data",
    "samples",
    "repeat",
    "clock",
    "seconds",
    "us_per_sample",
    "ratio_to_vqf",
    "x_real_time",
)
#: The column :func:`speed_table` adds with ``memory=True``.
MEMORY_COLUMN = "peak_bytes_per_sample"
#: Columns of :func:`speed_summary`: the one table of cost, memory and compile time.
SUMMARY_COLUMNS: tuple[str, ...] = (
    "estimator",
    "engine",
    "preset",
    "per",
    "data",
    "us_per_sample",
    "ratio_to_vqf",
    "x_real_time",
    MEMORY_COLUMN,
    "compile_cpu_s",
)
#: The peer every ratio is taken to.
REFERENCE_PEER = "vqf (offline)"
#: The arm segments a per-segment method tracks (its time is divided by their number).
ARM_SEGMENTS: tuple[str, ...] = ("upper_arm", "forearm")


#: The clocks :func:`best_time` reads: the process's CPU time (every thread of it; the
#: default) or the wall clock.
CLOCKS: Mapping[str, Callable[[], float]] = {"cpu": time.process_time, "wall": time.perf_counter}


def best_time(call: Callable[[], object], repeat: int = 3, clock: str = "cpu") -> float:
    """The shortest time (s) of ``repeat`` calls of ``call`` on ``clock`` (:data:`CLOCKS`).

    CPU time is the default: on a machine shared with other work the wall-clock time of a call
    grows with the other processes' load (they take turns on the cores), its CPU time much
    less, and the filters timed here run on one thread.
    """
    if repeat < 1:
        raise ConfigurationError(f"repeat must be >= 1, not {repeat}")
    if clock not in CLOCKS:
        raise ConfigurationError(f"clock must be one of {list(CLOCKS)}, not {clock!r}")
    read = CLOCKS[clock]
    best = float("inf")
    for _ in range(repeat):
        t0 = read()
        call()
        best = min(best, read() - t0)
    return best


def peak_bytes(call: Callable[[], object]) -> int:
    """The peak of the memory Python and numpy allocate during one call of ``call``, above
    what was allocated before it (bytes; ``tracemalloc``, which sees every numpy array and
    Python object, not the compiled kernels' stack). The call runs slower while traced: it is
    not timed."""
    gc.collect()
    was = tracemalloc.is_tracing()
    if not was:
        tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        before, _ = tracemalloc.get_traced_memory()
        call()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        if not was:
            tracemalloc.stop()
    return max(0, peak - before)


# --------------------------------------------------------------------------------------------
# Inputs
# --------------------------------------------------------------------------------------------


def tile_arm(arm: ArmInput, n: int) -> ArmInput:
    """``arm`` repeated (or cut) to exactly ``n`` samples: every segment's signals are tiled.

    The cost of a filter does not depend on the motion, so a longer input of the same motion
    measures the same per-sample cost (the filters' rejection branches see the same data).
    """
    if n < 1:
        raise ConfigurationError(f"tile_arm: n must be >= 1, not {n}")
    reps = -(-n // arm.n_samples)

    def tiled(a):
        return None if a is None else np.tile(a, (reps, 1))[:n]

    segs = {
        k: SegmentSignals(tiled(s.acc), tiled(s.gyro), tiled(s.mag))
        for k, s in arm.segments.items()
    }
    return ArmInput(arm.side, arm.dt, segs, arm.calibration)


def timing_arm(dataset, run: str = "L_SF", *, seconds: float = 60.0) -> ArmInput:
    """One arm of a data set (:class:`imututorial.io.recording.DataSet`), calibrated as
    :func:`imututorial.pipelines.reproduce.reproduce` calibrates it, tiled to ``seconds`` of
    data."""
    # lazy: keeps this module's import light
    from imututorial.pipelines.reproduce import SEGMENTS

    side = run.split("_")[0]
    units = segment_units(side)
    segments = tuple(s for s in SEGMENTS if units[s] in dataset.analysis.imu)
    cal = calibrate_arm(
        dataset.static, dataset.calibration, dataset.analysis, side, segments=segments
    )
    segments = tuple(cal.units)  # without the optional units that did not calibrate
    arm = arm_input(dataset.analysis, run, cal, segments=segments)
    return tile_arm(arm, round(seconds / arm.dt))


def broad_arm(trial, samples: int | None = None) -> ArmInput:
    """A two-segment "arm" whose upper arm and forearm are both the unit of a BROAD trial
    (:class:`imututorial.pipelines.broad.BroadTrial`), for timing the per-segment methods on it.

    The calibration takes the trial's initial rest (:func:`imututorial.pipelines.broad.references`)
    as the N-pose and as the reference unit on the table: ``g_ref``/``m_ref`` and the N-pose vectors
    are the rest means, the N-pose covariances the rest covariances. It is a timing input: an
    estimate on it means nothing as an arm (both segments are the same unit).
    """
    # lazy: keeps this module's import light
    from imututorial.pipelines.broad import references

    acc, gyr, mag = (np.asarray(a, dtype=float) for a in (trial.acc, trial.gyr, trial.mag))
    if samples is not None:
        acc, gyr, mag = acc[:samples], gyr[:samples], mag[:samples]
    _, _, rest = references(trial)
    g0, m0 = acc[rest].mean(axis=0), mag[rest].mean(axis=0)
    cov = {"acc": np.cov(acc[rest].T), "mag": np.cov(mag[rest].T), "gyro": np.cov(gyr[rest].T)}
    per_seg = {s: g0 for s in ARM_SEGMENTS}
    cal = ArmCalibration(
        side="L",
        upper_arm_length_mm=280.0,
        forearm_length_mm=265.0,
        g_npose=per_seg,
        m_npose={s: m0 for s in ARM_SEGMENTS},
        g_ref=g0,
        m_ref=m0,
        cov_npose={s: cov for s in ARM_SEGMENTS},
        gyro_bias={s: gyr[rest].mean(axis=0) for s in ARM_SEGMENTS},
        reference_unit="broad",
        units={s: "broad" for s in ARM_SEGMENTS},
    )
    sig = SegmentSignals(acc, gyr, mag)
    return ArmInput("L", float(trial.dt), {s: sig for s in ARM_SEGMENTS}, cal)


# --------------------------------------------------------------------------------------------
# The peers
# --------------------------------------------------------------------------------------------


def _c(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def _vqf_offline(s: SegmentSignals, dt: float) -> None:
    from vqf import offlineVQF

    offlineVQF(_c(s.gyro), _c(s.acc), _c(s.mag), dt, None)


def _vqf_online(s: SegmentSignals, dt: float) -> None:
    from vqf import VQF

    VQF(dt).updateBatch(_c(s.gyro), _c(s.acc), _c(s.mag))


def _fusion(s: SegmentSignals, dt: float) -> None:
    import imufusion

    ahrs = imufusion.Ahrs()
    ahrs.set_sample_period(dt)
    gyr, acc, mag = _c(np.degrees(s.gyro)), _c(s.acc / 9.81), _c(s.mag)
    q = np.empty((s.n_samples, 4))
    for i in range(s.n_samples):
        ahrs.update(gyr[i], acc[i], mag[i])
        q[i] = ahrs.get_quaternion()


def _ahrs_madgwick(s: SegmentSignals, dt: float) -> None:
    from ahrs.filters import Madgwick

    Madgwick(gyr=_c(s.gyro), acc=_c(s.acc), mag=_c(s.mag), frequency=1.0 / dt)


def _ahrs_ekf(s: SegmentSignals, dt: float) -> None:
    from ahrs.filters import EKF

    EKF(gyr=_c(s.gyro), acc=_c(s.acc), mag=_c(s.mag), frequency=1.0 / dt)


def _filterpy_kf(s: SegmentSignals, dt: float) -> None:
    """filterpy's KalmanFilter, 6 states, 6 measurements (the shape of method 1's filter):
    one predict and one update per sample, identity model, the unit's acc and mag as z."""
    from filterpy.kalman import KalmanFilter

    kf = KalmanFilter(dim_x=6, dim_z=6)
    kf.F = np.eye(6)
    kf.H = np.eye(6)
    kf.Q = np.eye(6) * 1e-4
    kf.R = np.eye(6) * 1e-2
    z = np.hstack([s.acc, s.mag])
    for i in range(s.n_samples):
        kf.predict()
        kf.update(z[i])


@dataclass(frozen=True)
class Peer:
    """A published filter run on one unit's signals (``run(signals, dt)``)."""

    run: Callable[[SegmentSignals, float], None]
    #: what its per-sample loop runs in
    core: str


#: The published filters of the table, name → :class:`Peer`.
PEERS: Mapping[str, Peer] = {
    REFERENCE_PEER: Peer(_vqf_offline, "C++ (vqf)"),
    "vqf (online)": Peer(_vqf_online, "C++ (vqf)"),
    "fusion": Peer(_fusion, "C (imufusion); Python loop over samples"),
    "ahrs Madgwick": Peer(_ahrs_madgwick, "pure Python (ahrs)"),
    "ahrs EKF": Peer(_ahrs_ekf, "pure Python (ahrs)"),
    "filterpy KF 6x6": Peer(_filterpy_kf, "Python objects (filterpy), numpy"),
}


# --------------------------------------------------------------------------------------------
# Timing
# --------------------------------------------------------------------------------------------


def _timed(
    run: Callable[[int], object],
    n_full: int,
    *,
    repeat: int,
    budget_s: float,
    probe: int,
    clock: str,
) -> tuple[int, float]:
    """(samples timed, best seconds): a probe call on ``probe`` samples (twice if the first
    one, which may include a JIT compilation, predicts more than ``budget_s`` for the whole
    input), then ``repeat`` calls on the whole input, or on the prefix that fits ``budget_s``."""
    n_probe = min(probe, n_full)
    t0 = time.perf_counter()
    run(n_probe)  # warm-up: imports, caches, JIT compilation
    per_sample = (time.perf_counter() - t0) / n_probe
    if per_sample * n_full > budget_s:  # slow, or was it the warm-up? probe once more
        t0 = time.perf_counter()
        run(n_probe)
        per_sample = (time.perf_counter() - t0) / n_probe
    n = n_full
    if per_sample * n_full > budget_s:
        n = max(n_probe, min(n_full, int(budget_s / per_sample)))
    return n, best_time(lambda: run(n), repeat, clock)


def _row(estimator, engine, preset, per, data, n, divisor, repeat, clock, seconds, dt) -> dict:
    return {
        "estimator": estimator,
        "engine": engine,
        "preset": preset,
        "per": per,
        "data": data,
        "samples": n,
        "repeat": repeat,
        "clock": clock,
        "seconds": seconds,
        "us_per_sample": 1e6 * seconds / (n * divisor),
        "ratio_to_vqf": np.nan,
        "x_real_time": n * dt / seconds,
    }


def time_peer(
    name: str,
    signals: SegmentSignals,
    dt: float,
    *,
    data: str = "",
    repeat: int = 3,
    budget_s: float = 5.0,
    probe: int = 500,
    clock: str = "cpu",
    memory: bool = False,
) -> dict:
    """One row of :func:`speed_table` for the peer ``name`` of :data:`PEERS` on one unit
    (``memory``: with :data:`MEMORY_COLUMN`, :func:`peak_bytes` of one more call)."""
    if name not in PEERS:
        raise ConfigurationError(f"unknown peer {name!r}; choose from {list(PEERS)}")
    if signals.mag is None:
        raise ConfigurationError(f"peer {name!r}: the signals have no magnetometer (9D peers)")
    peer = PEERS[name]

    def run(k):
        return peer.run(signals.select(slice(0, k)), dt)

    n, seconds = _timed(
        run, signals.n_samples, repeat=repeat, budget_s=budget_s, probe=probe, clock=clock
    )
    row = _row(name, peer.core, "", "sample", data, n, 1, repeat, clock, seconds, dt)
    if memory:
        row[MEMORY_COLUMN] = peak_bytes(lambda: run(n)) / n
    return row


def is_per_segment(name: str) -> bool:
    """Whether the registered method ``name`` runs one filter per unit (methods 1-3:
    :attr:`~imututorial.methods.base.MethodSpec.per_segment`) rather than one filter for the
    arm (methods 4-6)."""
    # lazy: the methods import numba
    from imututorial.methods import METHODS

    return METHODS[name].per_segment


def time_method(
    name: str,
    arm: ArmInput,
    *,
    engine: str | None = None,
    preset: str = "paper",
    data: str = "",
    repeat: int = 3,
    budget_s: float = 5.0,
    probe: int = 500,
    clock: str = "cpu",
    memory: bool = False,
) -> dict:
    """One row of :func:`speed_table`: the method ``name`` with ``engine`` (its default if
    ``None``) and ``preset`` on ``arm``; per segment-sample or per arm-sample
    (:func:`is_per_segment`; ``memory``: with :data:`MEMORY_COLUMN` per the same sample)."""
    # lazy: the methods import numba
    from imututorial.methods import METHODS

    if name not in METHODS:
        raise ConfigurationError(f"unknown method {name!r}; choose from {list(METHODS)}")
    spec = METHODS[name]
    engine = spec.engines[0] if engine is None else engine
    if engine not in spec.engines:
        raise ConfigurationError(f"method {name!r} has no engine {engine!r} ({spec.engines})")
    if preset not in spec.presets:
        raise ConfigurationError(f"method {name!r} has no preset {preset!r} ({list(spec.presets)})")
    params = spec.presets[preset]()
    per_segment = is_per_segment(name)

    def run(k):
        return spec.track(arm.select(slice(0, k)), params, engine=engine)

    n, seconds = _timed(
        run, arm.n_samples, repeat=repeat, budget_s=budget_s, probe=probe, clock=clock
    )
    divisor = len(ARM_SEGMENTS) if per_segment else 1
    per = "segment-sample" if per_segment else "arm-sample"
    row = _row(name, engine, preset, per, data, n, divisor, repeat, clock, seconds, arm.dt)
    if memory:
        row[MEMORY_COLUMN] = peak_bytes(lambda: run(n)) / (n * divisor)
    return row


def state_size(final_state) -> int | None:
    """The length of the filter state ``x`` in a method's ``Trajectory.final_state`` (one
    segment's for the per-segment methods, whose state holds one per segment); ``None`` for a
    filter without a state vector and covariance (method 3: one quaternion per segment)."""
    for st in (final_state, getattr(final_state, "upper_arm", None)):
        x = getattr(st, "x", None)
        if x is not None and getattr(st, "P", None) is not None:
            return int(np.asarray(x).size)
    return None


def speed_table(
    arm: ArmInput,
    *,
    methods: Iterable[str] | None = None,
    presets: Iterable[str] | None = ("paper",),
    peers: Iterable[str] | None = None,
    peer_segment: str = "upper_arm",
    data: str = "",
    repeat: int = 3,
    budget_s: float = 5.0,
    probe: int = 500,
    clock: str = "cpu",
    progress: bool = False,
    memory: bool = False,
) -> pd.DataFrame:
    """The timing table on one input: the peers on one unit of ``arm`` (``peer_segment``),
    then every method of ``methods`` (all registered ones by default) × every engine it
    offers × every preset of ``presets`` it has (``None``: all its presets).

    ``ratio_to_vqf`` is each row's ``us_per_sample`` over VQF's (offline) in this same call;
    NaN when VQF is not among ``peers``. Columns: :data:`COLUMNS`, and with ``memory`` also
    :data:`MEMORY_COLUMN`: the :func:`peak_bytes` of one more call on the timed samples, per
    the row's sample.
    """
    # lazy: the methods import numba
    from imututorial.methods import METHODS

    peer_names = list(PEERS) if peers is None else list(peers)
    names = list(METHODS) if methods is None else list(methods)
    tasks: list[tuple] = [("peer", p) for p in peer_names]
    for name in names:
        if name not in METHODS:
            raise ConfigurationError(f"unknown method {name!r}; choose from {list(METHODS)}")
        spec = METHODS[name]
        chosen = (
            list(spec.presets) if presets is None else [p for p in presets if p in spec.presets]
        )
        tasks += [("method", name, e, p) for e in spec.engines for p in chosen]
    if peer_names and peer_segment not in arm.segments:
        raise ConfigurationError(f"speed_table: the input has no segment {peer_segment!r}")
    if progress:
        from tqdm.auto import tqdm

        tasks = tqdm(tasks, desc="timing", unit="estimator")
    rows = []
    for task in tasks:
        if task[0] == "peer":
            row = time_peer(
                task[1],
                arm.segments[peer_segment],
                arm.dt,
                data=data,
                repeat=repeat,
                budget_s=budget_s,
                probe=probe,
                clock=clock,
                memory=memory,
            )
        else:
            _, name, engine, preset = task
            row = time_method(
                name,
                arm,
                engine=engine,
                preset=preset,
                data=data,
                repeat=repeat,
                budget_s=budget_s,
                probe=probe,
                clock=clock,
                memory=memory,
            )
        rows.append(row)
    table = pd.DataFrame(rows, columns=list(COLUMNS) + ([MEMORY_COLUMN] if memory else []))
    ref = table.loc[table.estimator == REFERENCE_PEER, "us_per_sample"]
    if len(ref):
        table["ratio_to_vqf"] = table.us_per_sample / float(ref.iloc[0])
    return table


def speed_summary(table: pd.DataFrame, jit: pd.DataFrame | None = None) -> pd.DataFrame:
    """The one table of cost, memory and compile time: :data:`SUMMARY_COLUMNS`.

    ``table``: :func:`speed_table`'s rows (its :data:`MEMORY_COLUMN` NaN where absent);
    ``jit``: :func:`jit_times` (its ``compile_cpu_s`` goes to each method's ``fast`` rows:
    the CPU time of compiling the method's kernels on an empty cache; NaN elsewhere, and
    where ``jit`` is ``None`` or does not list the method).
    """
    out = table.copy()
    if MEMORY_COLUMN not in out:
        out[MEMORY_COLUMN] = np.nan
    out["compile_cpu_s"] = np.nan
    if jit is not None and len(jit):
        compile_s = dict(zip(jit.estimator, jit.compile_cpu_s, strict=True))
        fast = out.engine == "fast"
        out.loc[fast, "compile_cpu_s"] = out.loc[fast, "estimator"].map(compile_s)
    return out.loc[:, list(SUMMARY_COLUMNS)].reset_index(drop=True)


def time_methods(
    dataset: DataSet,
    run: str = "L_SF",
    *,
    seconds: float = 60.0,
    methods=None,
    repeat: int = 1,
) -> pd.DataFrame:
    """Time of every method on ``seconds`` of one arm's data (every preset, each method's
    default engine; the best of ``repeat``, CPU time: :func:`best_time`).

    The run's samples are repeated to reach the length (speed does not depend on the motion;
    :func:`timing_arm`); ``x_real_time`` is the recorded duration over the computing time. The
    per-sample table beside published filters, every engine, is :func:`speed_table`.
    """
    # lazy: the methods import numba
    from imututorial.methods import METHODS

    arm = timing_arm(dataset, run, seconds=seconds)
    seconds = arm.n_samples * arm.dt
    rows = []
    for name in methods or list(METHODS):
        spec = METHODS[name]
        for preset, make in spec.presets.items():
            params = make()
            best = best_time(lambda spec=spec, params=params: spec.track(arm, params), repeat)
            rows.append(
                {
                    "method": spec.label,
                    "preset": preset,
                    "seconds": best,
                    "x_real_time": seconds / best,
                }
            )
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------------------------
# JIT compilation, in fresh processes
# --------------------------------------------------------------------------------------------

_JIT_SCRIPT = r"""
import json, sys, time
t0 = time.perf_counter()
from imututorial.methods import METHODS
from imututorial.pipelines.speed import twin_timing_arm
import_s = time.perf_counter() - t0
arm = twin_timing_arm(2.0)
out = {"import_s": import_s, "methods": {}}
for name in json.loads(sys.argv[1]):
    spec = METHODS[name]
    params = spec.presets["paper"]() if "paper" in spec.presets else None
    t0, c0 = time.perf_counter(), time.process_time()
    spec.track(arm, params, engine=sys.argv[2])
    first, first_cpu = time.perf_counter() - t0, time.process_time() - c0
    t0, c0 = time.perf_counter(), time.process_time()
    spec.track(arm, params, engine=sys.argv[2])
    out["methods"][name] = {"first_s": first, "second_s": time.perf_counter() - t0,
                            "first_cpu_s": first_cpu, "second_cpu_s": time.process_time() - c0}
print("JIT-RESULT " + json.dumps(out))
"""


def twin_timing_arm(seconds: float) -> ArmInput:
    """The arm :func:`jit_times`, :func:`warm_engines` and ``benchmarks/bench_speed.py`` time:
    the L_SF run of twin subject 0 (only that run simulated; the left arm, 100 Hz), calibrated
    and tiled to ``seconds`` (:func:`timing_arm`). The twin's planar magnetometer-fit
    fallback warning is not shown."""
    # lazy: keeps this module's import light; the twin is slow to import
    from imututorial.pipelines.reproduce import twin_dataset
    from imututorial.twin import TwinConfig

    cfg = TwinConfig(seed=0)
    cfg = cfg.replace(motion=dataclasses.replace(cfg.motion, runs=("L_SF",)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FallbackWarning)
        return timing_arm(twin_dataset(cfg), "L_SF", seconds=seconds)


def warm_engines(methods: Iterable[str] | None = None, *, seconds: float = 2.0) -> dict:
    """Compile every ``"fast"`` engine once, so that later processes load it from numba's cache.

    Each method (registry names; default every registered method with a ``"fast"`` engine)
    tracks a ``seconds``-long arm of a twin subject (the L_SF run, as :func:`jit_times` uses)
    once with each of its presets. numba compiles a kernel at its first call and writes it to
    its cache (``NUMBA_CACHE_DIR``, see :mod:`imututorial.methods`), so processes started
    afterwards, such as the book's chapters, load the kernels instead of compiling them again;
    with a warm cache this takes only the load. Returns the wall-clock seconds per method
    (kernels shared by several methods count at the first that calls them).
    """
    # lazy: the methods import numba
    from imututorial.methods import METHODS

    names = list(METHODS if methods is None else methods)
    unknown = [n for n in names if n not in METHODS]
    if unknown:
        raise ConfigurationError(f"unknown method(s) {unknown}; choose from {list(METHODS)}")
    arm = twin_timing_arm(seconds)
    took = {}
    for name in names:
        spec = METHODS[name]
        if "fast" not in spec.engines:
            continue
        started = time.perf_counter()
        for preset in spec.presets.values():
            spec.track(arm, preset(), engine="fast")
        took[name] = time.perf_counter() - started
    return took


def jit_times(
    methods: Iterable[str] | None = None,
    *,
    cache_dir: str | Path,
    engine: str = "fast",
    timeout: float = 900.0,
) -> pd.DataFrame:
    """Compile and cache-load time of every ``"fast"`` engine (or ``engine``), in fresh processes.

    Process 1 starts with the empty numba cache ``cache_dir`` (``NUMBA_CACHE_DIR``) and calls
    each method twice on a 2-s twin arm: the first call compiles, the second runs compiled.
    Process 2 does the same with the cache process 1 wrote. ``compile_s`` and ``cache_load_s``
    are each process's first call minus its second (the time not spent running the filter), on
    the wall clock; ``compile_cpu_s`` and ``cache_load_cpu_s`` the same in CPU time (the
    compiler is single-threaded: on a loaded machine the CPU time is the one to compare);
    kernels shared by several methods compile at the first method that calls them, so the
    column's sum is the compile time of all methods. ``import_s`` (and the second process's)
    is the time to import :mod:`imututorial.methods` (numba included). An empty table when no
    method offers ``engine``.
    """
    # lazy: the methods import numba
    from imututorial.methods import METHODS

    cache = Path(cache_dir)
    if cache.exists() and (not cache.is_dir() or any(cache.iterdir())):
        raise ConfigurationError(f"jit_times: the numba cache {cache} must be an empty folder")
    names = list(METHODS) if methods is None else list(methods)
    unknown = [n for n in names if n not in METHODS]
    if unknown:
        raise ConfigurationError(f"unknown method(s) {unknown}; choose from {list(METHODS)}")
    names = [n for n in names if engine in METHODS[n].engines]
    cols = [
        "estimator",
        "compile_s",
        "cache_load_s",
        "compile_cpu_s",
        "cache_load_cpu_s",
        "first_call_s",
        "second_process_first_s",
        "import_s",
        "second_process_import_s",
    ]
    if not names:
        return pd.DataFrame(columns=cols)
    cache.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    runs = []
    for _ in range(2):
        done = subprocess.run(
            [sys.executable, "-c", _JIT_SCRIPT, json.dumps(names), engine],
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
        )
        line = next((x for x in done.stdout.splitlines() if x.startswith("JIT-RESULT ")), None)
        if done.returncode != 0 or line is None:
            raise RuntimeError(f"jit_times: the timing process failed:\n{done.stderr[-2000:]}")
        runs.append(json.loads(line.removeprefix("JIT-RESULT ")))
    rows = []
    for n in names:
        a, b = runs[0]["methods"][n], runs[1]["methods"][n]
        rows.append(
            {
                "estimator": n,
                "compile_s": a["first_s"] - a["second_s"],
                "cache_load_s": b["first_s"] - b["second_s"],
                "compile_cpu_s": a["first_cpu_s"] - a["second_cpu_s"],
                "cache_load_cpu_s": b["first_cpu_s"] - b["second_cpu_s"],
                "first_call_s": a["first_s"],
                "second_process_first_s": b["first_s"],
                "import_s": runs[0]["import_s"],
                "second_process_import_s": runs[1]["import_s"],
            }
        )
    return pd.DataFrame(rows, columns=cols)
