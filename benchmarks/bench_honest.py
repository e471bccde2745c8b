"""Methods 4 and 5 on realistic twin subjects: the honest defaults against the oracle preset.

The honest defaults (``Params.paper()``) know what a real user knows (the nominal mounting and
published anthropometry of ``imututorial.methods.nominal``); the oracle
(``Params.oracle(truth)``) gets the twin subject's true geometry from the truth file. Prints the
wrist error E (mm, against the twin's true wrist relative to the true shoulder, proper
rotation) per seed, method, preset and run, and the mean over the seeds. Seed 11 is the one
the M5 divergence factor was chosen on; it is not in the default list.

    python benchmarks/bench_honest.py --seeds 0 1 2
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile

import pandas as pd
from tqdm import tqdm

from imututorial.calibration import arm_input, calibrate_arm
from imututorial.calibration import camera as cam
from imututorial.evaluation.experiment import evaluate_wrist
from imututorial.methods import m4_chain_ekf as m4
from imututorial.methods import m5_dh_ukf as m5
from imututorial.pipelines.reproduce import SEGMENTS, protocol_for, twin_dataset
from imututorial.twin import TwinConfig
from imututorial.twin.config import CameraModel

RUNS = ("L_EF", "L_SF", "L_SA")


def one_seed(seed: int) -> list[dict]:
    # a wide-angle head camera that sees the left forearm unit (as tests/methods/test_m4.py)
    cfg = TwinConfig(seed=seed, camera=CameraModel(focal_px=500.0, tilt_deg=60.0))
    cfg = cfg.replace(motion=dataclasses.replace(cfg.motion, runs=RUNS))
    with tempfile.TemporaryDirectory() as tmp:
        ds = twin_dataset(cfg, tmp)
        cal = calibrate_arm(ds.static, ds.calibration, ds.analysis, "L", segments=SEGMENTS)
        cam_a, cam_c = cam.read_camera(ds.analysis), cam.read_camera(ds.calibration)
        # the user's camera calibration (the session's); the exact one only for the oracle
        camcal = {
            "paper": cam.camera_calibration(cam_a),
            "oracle": cam.camera_calibration_from_truth(ds.truth),
        }
        rows = []
        for run in RUNS:
            idx = ds.analysis.segments[run]
            t = ds.truth
            ref = (t["points/L_wrist_m"][idx] - t["points/L_shoulder_m"][idx]) * 1000.0
            arm = arm_input(ds.analysis, run, cal, segments=SEGMENTS)
            for name, mod in (("m4", m4), ("m5", m5)):
                for preset in ("paper", "oracle"):
                    p = mod.Params.paper() if preset == "paper" else mod.Params.oracle(t)
                    if name == "m4":
                        obs = cam.camera_for_run(
                            cam_a,
                            idx,
                            "L",
                            camcal[preset],
                            npose_camera=cam_c,
                            npose_rows=ds.calibration.segments["N"],
                        )
                        traj = mod.track(cam.with_camera(arm, obs), p)
                    else:
                        traj = mod.track(arm, p)
                    ev = evaluate_wrist(
                        name, traj.wrist_mm, ref, protocol_for(ds, run), mode="proper"
                    )
                    rows.append(
                        {
                            "seed": seed,
                            "method": name,
                            "preset": preset,
                            "run": run,
                            "E_mm": ev.evaluation.E,
                            "diverged": bool(traj.diagnostics["diverged"].any()),
                        }
                    )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = ap.parse_args()
    rows = []
    for seed in tqdm(args.seeds, desc="subjects"):
        rows += one_seed(seed)
    df = pd.DataFrame(rows)
    print(
        df.pivot_table(index=["method", "preset"], columns=["run", "seed"], values="E_mm").round(1)
    )
    print("\nmean over seeds (mm):")
    print(df.pivot_table(index=["method", "preset"], columns="run", values="E_mm").round(1))
    print(f"\ndiverged runs: {int(df.diverged.sum())} of {len(df)}")


if __name__ == "__main__":
    main()
