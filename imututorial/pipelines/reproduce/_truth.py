"""A reproduction of a twin data set against the twin's truth: the wrist errors, the aligned arms
and the true frames."""

from __future__ import annotations

import numpy as np
import pandas as pd

from imututorial.errors import ConfigurationError
from imututorial.evaluation.experiment import evaluate_wrist

from ._result import Reproduction
from ._windows import protocol_for


def truth_errors(result: Reproduction) -> pd.DataFrame:
    """Wrist error of every trajectory against the twin's TRUE wrist joint centre.

    The reference is the true wrist relative to the true shoulder joint centre (what the
    methods estimate), aligned exactly like the Vicon comparison. Columns: method (label),
    run, E_mm, C, E_slow_mm (periods 1-7), E_fast_mm (periods 8-9).
    """
    truth = result.dataset.truth
    if truth is None:
        raise ConfigurationError("truth_errors needs a twin data set (with its truth file)")
    # lazy: the methods import numba
    from imututorial.methods import METHODS

    rows = []
    for (name, run), traj in result.trajectories.items():
        side = run.split("_")[0]
        idx = result.dataset.analysis.segments[run]
        ref = truth[f"points/{side}_wrist_m"][idx] - truth[f"points/{side}_shoulder_m"][idx]
        ev = evaluate_wrist(
            METHODS[name].label,
            traj.wrist_mm,
            ref * 1000.0,
            result.protocols.get(run) or protocol_for(result.dataset, run),
            mode="proper",
        )
        per = ev.evaluation.periods
        slow = per[(per.period >= 1) & (per.period <= 7)] if len(per) else per
        fast = per[per.period >= 8] if len(per) else per
        rows.append(
            {
                "method": ev.method,
                "run": run,
                "E_mm": ev.evaluation.E,
                "C": ev.evaluation.C,
                "E_slow_mm": float(slow.E.mean()) if len(slow) else float("nan"),
                "E_fast_mm": float(fast.E.mean()) if len(fast) else float("nan"),
            }
        )
    return pd.DataFrame(rows)


def aligned_arms(
    result: Reproduction, run: str
) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], tuple[np.ndarray, np.ndarray] | None]:
    """Every method's (elbow, wrist) of ``run`` rotated into the Vicon frame by its alignment
    (shoulder at the origin, mm), and the twin's true (elbow, wrist) relative to the true
    shoulder (``None`` for real data). Ready for :func:`imututorial.viz.rerun.save_arm_recording`.
    """
    # lazy: the methods import numba
    from imututorial.methods import METHODS

    arms = {}
    for ev in result.evaluations:
        if ev.run != run:
            continue
        name = next(
            n for (n, r) in result.trajectories if r == run and METHODS[n].label == ev.method
        )
        traj = result.trajectories[(name, run)]
        R = ev.alignment.rotation
        arms[ev.method] = (traj.elbow_mm @ R.T, traj.wrist_mm @ R.T)
    reference = None
    truth = result.dataset.truth
    if truth is not None:
        side = run.split("_")[0]
        idx = result.dataset.analysis.segments[run]
        sh = truth[f"points/{side}_shoulder_m"][idx] * 1000.0
        reference = (
            truth[f"points/{side}_elbow_m"][idx] * 1000.0 - sh,
            truth[f"points/{side}_wrist_m"][idx] * 1000.0 - sh,
        )
    return arms, reference


def arm_frames(
    result: Reproduction, run: str
) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The units' true frames and the Vicon clusters of the arm of ``run``, relative to the
    twin's true shoulder (mm), in the frame of :func:`aligned_arms`'s reference arm.

    Returns ``{"units/<limb>": ..., "vicon/<limb>": ...}`` with ``(position_mm (n, 3),
    q_wxyz (n, 4), valid (n,))`` for every IMU and Vicon cluster of that side (``L_``/``R_``),
    ready for ``save_arm_recording(frames=...)``; empty for real data, which has no true
    shoulder to put them beside.
    """
    truth = result.dataset.truth
    if truth is None:
        return {}
    session = result.dataset.analysis
    side = run.split("_")[0]
    idx = session.segments[run]
    shoulder_mm = truth[f"points/{side}_shoulder_m"][idx] * 1000.0
    frames = {}
    for limb in session.imu:
        pos, q = truth.get(f"units/{limb}/position_m"), truth.get(f"units/{limb}/q_ws")
        if limb.startswith(f"{side}_") and pos is not None and q is not None:
            n = idx.size
            frames[f"units/{limb}"] = (pos[idx] * 1000.0 - shoulder_mm, q[idx], np.ones(n, bool))
    for name, cluster in session.vicon.items():
        if name.startswith(f"{side}_"):
            frames[f"vicon/{name}"] = (
                cluster.position_mm[idx] - shoulder_mm,
                cluster.q_wb[idx],
                np.asarray(cluster.valid[idx], dtype=bool),
            )
    return frames
