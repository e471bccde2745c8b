"""The paper's Section 4 on UpS-format sessions: real recordings or the digital twin.

:func:`load_dataset` finds the three sessions of a data set in a folder (the authors'
``UpS1``/``UpS4``/``UpS10`` or the twin's ``TwinS1``/``TwinS4``/``TwinS10``), :func:`reproduce`
calibrates both arms, runs every selected method on every run, aligns each wrist estimate with
the Vicon wrist and computes E and C (Tables 1 and 2), and :func:`write_outputs` writes the
tables (CSV and Markdown, beside the paper's values) and Figures 7 and 8.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from imututorial.alignment import Mode
from imututorial.errors import ConfigurationError, DataNotFoundError
from imututorial.experiment import PaperTables, WristEvaluation, evaluate_wrist
from imututorial.paper import RUNS, TRIALS, RunProtocol
from imututorial.recording import Session, read_session

__all__ = [
    "DataSet",
    "Reproduction",
    "aligned_arms",
    "load_dataset",
    "protocol_for",
    "reproduce",
    "time_methods",
    "truth_errors",
    "twin_dataset",
    "write_outputs",
]

#: Session file stems of a data set: (static, calibration, analysis).
LAYOUTS = {"real": ("UpS1", "UpS4", "UpS10"), "twin": ("TwinS1", "TwinS4", "TwinS10")}
#: The runs of the paper's tables (left arm): Table 1 uses EFE, SFE, SAA; Table 2 EFE.
PAPER_RUNS: tuple[str, ...] = ("L_EF", "L_SF", "L_SA")


@dataclass(frozen=True, eq=False)
class DataSet:
    """The three sessions of one data set, plus the twin's ground truth when there is one."""

    kind: str
    static: Session
    calibration: Session
    analysis: Session
    truth: Mapping[str, np.ndarray] | None = None
    #: the head camera's observations (``q.cam``) of the calibration and analysis sessions
    #: (twin only; :func:`imututorial.camera.read_camera`)
    camera: Mapping[str, Mapping[str, np.ndarray] | None] = field(default_factory=dict)


def load_dataset(
    directory: str | Path | None = None,
    *,
    static: str | Path | None = None,
    calibration: str | Path | None = None,
    analysis: str | Path | None = None,
) -> DataSet:
    """Read a data set: from ``directory`` by file name, or from three explicit paths.

    Raises
    ------
    DataNotFoundError
        A session is missing (the message lists what was looked for).
    """
    explicit = [static, calibration, analysis]
    if all(p is not None for p in explicit):
        paths = [Path(p) for p in explicit]  # type: ignore[arg-type]
        kind = "twin" if paths[2].stem.startswith("Twin") else "real"
    else:
        if directory is None:
            raise ConfigurationError("give a data folder or all three session paths")
        d = Path(directory)
        found = [
            (k, [d / f"{s}.mat" for s in stems])
            for k, stems in LAYOUTS.items()
            if all((d / f"{s}.mat").is_file() for s in stems)
        ]
        if found:
            kind, paths = found[0]
        else:
            wanted = " or ".join(", ".join(f"{s}.mat" for s in v) for v in LAYOUTS.values())
            raise DataNotFoundError(
                f"{d}: no complete data set (looked for {wanted}); run 'imututorial fetch' for "
                "the real sessions or 'imututorial twin --out DIR' for the twin"
            )
    from imututorial.camera import read_camera

    sessions = [read_session(p) for p in paths]
    camera = {"calibration": read_camera(paths[1]), "analysis": read_camera(paths[2])}
    truth = None
    truth_path = paths[2].with_name(f"{paths[2].stem}_truth.h5")
    if truth_path.is_file():
        from imututorial.twin import read_truth

        truth = read_truth(truth_path)
    return DataSet(kind, *sessions, truth=truth, camera=camera)


def twin_dataset(config=None, directory: str | Path | None = None) -> DataSet:
    """Simulate a twin data set, write it in the authors' format and read it back.

    Going through the files exercises the very readers the real data use. Without
    ``directory`` the files live in a temporary folder that is removed once read.
    """
    import tempfile

    from imututorial.twin import TwinConfig, simulate_all, write_sessions

    sessions = simulate_all(config or TwinConfig())
    if directory is not None:
        write_sessions(sessions, directory, overwrite=True)
        return load_dataset(directory)
    with tempfile.TemporaryDirectory() as tmp:
        write_sessions(sessions, tmp)
        return load_dataset(tmp)


def truth_errors(result: Reproduction) -> pd.DataFrame:
    """Wrist error of every trajectory against the twin's TRUE wrist joint centre.

    The reference is the true wrist relative to the true shoulder joint centre (what the
    methods estimate), aligned exactly like the Vicon comparison. Columns: method (label),
    run, E_mm, C, E_slow_mm (periods 1-7), E_fast_mm (periods 8-9).
    """
    truth = result.dataset.truth
    if truth is None:
        raise ConfigurationError("truth_errors needs a twin data set (with its truth file)")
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
            protocol_for(result.dataset, run),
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


def protocol_for(dataset: DataSet, run: str) -> RunProtocol:
    """The index windows of ``run``: the authors' for the real runs they analysed; for the
    twin, N-pose = the first 70 samples for both systems, evaluation from sample 50, and the
    rest moments from the truth file; the estimate's origin window from the truth file when the
    twin wrote one (``protocol/<run>/model_npose``), else the first 70 samples."""
    n = dataset.analysis.segments[run].size if run in dataset.analysis.segments else 0
    if n == 0:
        raise ConfigurationError(
            f"{dataset.analysis.path}: no run {run!r} (have {list(dataset.analysis.segments)})"
        )
    if dataset.kind == "real" and run in RUNS:
        return RUNS[run]
    npidxs = None
    if dataset.truth is not None and f"rest_moments/{run}" in dataset.truth:
        npidxs = tuple(int(i) for i in dataset.truth[f"rest_moments/{run}"])
    model_npose = (1, 70)
    if dataset.truth is not None and f"protocol/{run}/model_npose" in dataset.truth:
        # the twin's run protocol names a rest in the middle of the run (after drift), as
        # the authors' L_EF window 271:273 (twin option motion.origin_window="first_rest")
        lo, hi = (int(i) for i in dataset.truth[f"protocol/{run}/model_npose"])
        model_npose = (lo, hi)
    movement = next((k for k, v in TRIALS.items() if v == run), run)
    return RunProtocol(run, movement, (1, 70), model_npose, (50, n), npidxs)


#: The arm's segments and the other units a method may use (method 4: trunk and head with
#: the camera; method 5: the shoulder girdle), when the session has their units.
SEGMENTS = ("upper_arm", "forearm", "shoulder", "trunk", "head")


def _unit(side: str, segment: str) -> str:
    from imututorial.calibration import segment_units

    return segment_units(side)[segment]


@dataclass(frozen=True)
class _Cameras:
    """The head camera's observations of a twin data set (real data have none)."""

    analysis: Mapping[str, np.ndarray]
    calibration_session: Mapping[str, np.ndarray] | None
    calibration: Mapping[str, np.ndarray]

    @classmethod
    def of(cls, dataset: DataSet) -> _Cameras | None:
        from imututorial.camera import camera_calibration_from_truth

        if dataset.truth is None or "camera/intrinsics" not in dataset.truth:
            return None
        cam = dataset.camera.get("analysis")
        if cam is None:
            return None
        return cls(
            cam, dataset.camera.get("calibration"), camera_calibration_from_truth(dataset.truth)
        )

    def for_run(self, dataset: DataSet, run: str, side: str):
        from imututorial.camera import camera_for_run

        return camera_for_run(
            self.analysis,
            dataset.analysis.segments[run],
            side,
            self.calibration,
            npose_camera=self.calibration_session,
            npose_rows=dataset.calibration.segments.get("N"),
        )


@dataclass(frozen=True, eq=False)
class Reproduction:
    """Everything :func:`reproduce` computed."""

    dataset: DataSet
    evaluations: list[WristEvaluation]
    trajectories: dict[tuple[str, str], object]
    tables: PaperTables
    preset: str
    skipped: list[str] = field(default_factory=list)


def reproduce(
    dataset: DataSet,
    methods: Sequence[str] | None = None,
    runs: Iterable[str] = PAPER_RUNS,
    *,
    preset: str = "authors_code",
    mode: Mode = "best",
    progress: bool = True,
) -> Reproduction:
    """Calibrate, run the methods on the runs, align and evaluate (the paper's Sec. 4).

    Parameters
    ----------
    methods
        Registry names (default: every registered method that runs on these data).
    preset
        Parameter preset of every method: ``"authors_code"`` or ``"paper"``.
    """
    from tqdm import tqdm  # the text bar: tqdm.auto warns in kernels without ipywidgets

    from imututorial.calibration import arm_input, calibrate_arm
    from imututorial.methods import METHODS

    names = list(methods) if methods else list(METHODS)
    unknown = [m for m in names if m not in METHODS]
    if unknown:
        raise ConfigurationError(f"unknown method(s) {unknown}; known: {list(METHODS)}")
    runs = [r for r in runs]
    missing = [r for r in runs if r not in dataset.analysis.segments]
    if missing:
        raise ConfigurationError(
            f"{dataset.analysis.path}: run(s) {missing} not in the session "
            f"(have {list(dataset.analysis.segments)})"
        )
    for pose in ("N", "T"):
        if pose not in dataset.calibration.segments:
            raise ConfigurationError(
                f"{dataset.calibration.path}: calibration pose q.seg.{pose} is missing"
            )
    from imututorial.camera import with_camera

    cameras = _Cameras.of(dataset)
    calibrations = {}
    evaluations, trajectories = [], {}
    jobs = [(m, r) for m in names for r in runs]
    for name, run in tqdm(jobs, desc="methods × runs", disable=not progress):
        side = run.split("_")[0]
        # the shoulder-girdle unit too, when the session has it (method 5's 7-DoF model uses
        # it; the other methods ignore extra segments)
        segments = tuple(s for s in SEGMENTS if _unit(side, s) in dataset.analysis.imu)
        if side not in calibrations:
            calibrations[side] = calibrate_arm(
                dataset.static, dataset.calibration, dataset.analysis, side, segments=segments
            )
        spec = METHODS[name]
        params = spec.presets[preset]() if preset in spec.presets else None
        arm = arm_input(dataset.analysis, run, calibrations[side], segments=segments)
        if cameras is not None:
            arm = with_camera(arm, cameras.for_run(dataset, run, side))
        traj = spec.track(arm, params)
        trajectories[(name, run)] = traj
        reference = dataset.analysis.segment(run).cluster(f"{side}_lower_arm").position_mm
        evaluations.append(
            evaluate_wrist(
                spec.label, traj.wrist_mm, reference, protocol_for(dataset, run), mode=mode
            )
        )
    tables = PaperTables.from_evaluations(evaluations)
    return Reproduction(dataset, evaluations, trajectories, tables, preset)


def time_methods(
    dataset: DataSet,
    run: str = "L_SF",
    *,
    seconds: float = 60.0,
    methods=None,
    repeat: int = 1,
) -> pd.DataFrame:
    """Wall-clock time of every method on ``seconds`` of one arm's data (both presets).

    The run's samples are repeated to reach the length (speed does not depend on the motion);
    ``x_real_time`` is the recorded duration over the computing time.
    """
    import time

    from imututorial.arm import ArmInput, SegmentSignals
    from imututorial.calibration import arm_input, calibrate_arm
    from imututorial.methods import METHODS

    side = run.split("_")[0]
    segments = tuple(s for s in SEGMENTS if _unit(side, s) in dataset.analysis.imu)
    cal = calibrate_arm(
        dataset.static, dataset.calibration, dataset.analysis, side, segments=segments
    )
    arm = arm_input(dataset.analysis, run, cal, segments=segments)
    n = round(seconds / arm.dt)
    reps = -(-n // arm.n_samples)
    segs = {
        k: SegmentSignals(*(np.tile(getattr(s, f), (reps, 1))[:n] for f in ("acc", "gyro", "mag")))
        for k, s in arm.segments.items()
    }
    arm = ArmInput(side, arm.dt, segs, cal)
    rows = []
    for name in methods or list(METHODS):
        spec = METHODS[name]
        for preset, make in spec.presets.items():
            params = make()
            best = float("inf")
            for _ in range(repeat):
                t0 = time.perf_counter()
                spec.track(arm, params)
                best = min(best, time.perf_counter() - t0)
            rows.append(
                {
                    "method": spec.label,
                    "preset": preset,
                    "seconds": best,
                    "x_real_time": seconds / best,
                }
            )
    return pd.DataFrame(rows)


def write_outputs(result: Reproduction, out_dir: str | Path) -> list[Path]:
    """Tables 1 and 2 (CSV + Markdown, beside the paper) and Figures 6, 7 and 8 (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from imututorial.io_utils import atomic_write_bytes
    from imututorial.methods import METHODS
    from imututorial.viz.plots import plot_alignment, plot_cycle_boxplots, plot_error_over_time

    out = Path(out_dir)
    written = result.tables.write(out)
    efe = {e.method: e for e in result.evaluations if e.run == TRIALS["EFE"]}
    if efe:
        import io

        # Figure 6: the alignment, for the last method (method 5 in the authors' main.m)
        label, ev = list(efe.items())[-1]
        name = next(
            n for (n, r) in result.trajectories if r == ev.run and METHODS[n].label == label
        )
        axes = plot_alignment(ev, result.trajectories[(name, ev.run)].wrist_mm)
        buf = io.BytesIO()
        axes[0].figure.savefig(buf, format="png", dpi=120)
        plt.close(axes[0].figure)
        written.append(atomic_write_bytes(out / "figure6_alignment.png", buf.getvalue()))

        for name, fn in (
            ("figure7_error_over_time", plot_error_over_time),
            ("figure8_cycles", plot_cycle_boxplots),
        ):
            if name == "figure8_cycles" and any(e.evaluation.periods.empty for e in efe.values()):
                continue
            ax = fn(efe)
            buf = io.BytesIO()
            ax.figure.savefig(buf, format="png", dpi=120)
            plt.close(ax.figure)
            written.append(atomic_write_bytes(out / f"{name}.png", buf.getvalue()))
    return written
