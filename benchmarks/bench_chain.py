"""Benchmark: the chain methods (``track_chain`` of methods 4 and 5) on one core.

Usage: ``.venv/bin/python benchmarks/bench_chain.py [--repeat 3] [--json OUT]``

On the realistic twin's elbow-flexion run (seed 0, left arm): the paper's 7-DoF arm as a
chain description (:func:`imututorial.methods.m5_dh_ukf.arm_chain_units`), with a fixed chest
and with the trunk unit as a free root; beside it method 5's own DH path
(:func:`~imututorial.methods.m5_dh_ukf.track`) and method 4's arm method. Reports seconds per
run, samples per second and the multiple of real time (100 Hz), best of ``--repeat``.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

from imututorial.calibration import arm_input, calibrate_arm  # noqa: E402
from imututorial.methods import m4_chain_ekf as m4  # noqa: E402
from imututorial.methods import m5_dh_ukf as m5  # noqa: E402
from imututorial.pipelines.reproduce import twin_dataset  # noqa: E402
from imututorial.twin import TwinConfig  # noqa: E402

SEGMENTS = ("upper_arm", "forearm", "shoulder", "trunk")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--json", help="write the results as JSON")
    args = p.parse_args()
    cfg = TwinConfig(seed=0)
    ds = twin_dataset(cfg.replace(motion=dataclasses.replace(cfg.motion, runs=("L_EF",))))
    with warnings.catch_warnings():  # the elbow-only session's ellipsoid fallbacks
        warnings.simplefilter("ignore")
        cal = calibrate_arm(ds.static, ds.calibration, ds.analysis, "L", segments=SEGMENTS)
    arm = arm_input(ds.analysis, "L_EF", cal, segments=SEGMENTS)
    n = arm.n_samples
    cases = {"m5 track (DH)": lambda: m5.track(arm, m5.Params.paper())}
    cases["m4 track (arm)"] = lambda: m4.track(arm, m4.Params.paper())
    for trunk in ("fixed", "free"):
        chain, units, mw = m5.arm_chain_units(arm, m5.Params.paper(), trunk=trunk)

        def run5(chain=chain, units=units, mw=mw):
            return m5.track_chain(chain, units, arm.dt, m5.Params.paper(), m_world=mw)

        def run4(chain=chain, units=units, mw=mw):
            return m4.track_chain(chain, units, arm.dt, m4.Params.paper(), m_world=mw)

        cases[f"m5 track_chain ({trunk} trunk)"] = run5
        cases[f"m4 track_chain ({trunk} trunk)"] = run4
    rows = []
    print(f"Twin L_EF, {n} samples ({n * arm.dt:.1f} s), best of {args.repeat}, one core:")
    for name, fn in cases.items():
        best = float("inf")
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            fn()
            best = min(best, time.perf_counter() - t0)
        rows.append(
            {"case": name, "s": best, "samples_per_s": n / best, "x_real_time": n * arm.dt / best}
        )
        r = rows[-1]
        print(
            f"  {name:32s} {r['s']:7.2f} s  {r['samples_per_s']:8.0f} samples/s  "
            f"{r['x_real_time']:6.1f}x real time"
        )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"samples": n, "rows": rows}, fh, indent=2)


if __name__ == "__main__":
    main()
