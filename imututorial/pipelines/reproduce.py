"""The paper's Section 4 on UpS-format sessions: real recordings or the digital twin.

:func:`load_dataset` finds the three sessions of a data set in a folder (the authors'
``UpS1``/``UpS4``/``UpS10`` or the twin's ``TwinS1``/``TwinS4``/``TwinS10``), :func:`reproduce`
calibrates both arms, runs every selected method on every run, aligns each wrist estimate with
the Vicon wrist and computes E and C (Tables 1 and 2), and :func:`write_outputs` writes the
tables (CSV and Markdown, beside the paper's values) and Figures 7 and 8.

Every run's windows (alignment origins, evaluated range, cycles, N-pose rows) come from
:func:`imututorial.pipelines.protocol.run_protocol`, before anything is computed: the authors'
indices (:data:`imututorial.io.paper.RUNS`) for the authors' own files, recognised by content and
checked against the data, and every other session's windows from what it shows. The authors' own
calibration file is read with their N/T-pose convention (``pepmodel.m``'s assumed configurations:
palms forward in the N-pose), every other one with the convention its data show. This path is tested
on twin sessions made to trigger each fallback; the authors' UpS4 and UpS10 are listed by them but
not served, so it has not run on those two files.
"""

from __future__ import annotations

import dataclasses
import io
import tempfile
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from imututorial.calibration import (
    NPOSE_CONVENTIONS,
    NoiseSettings,
    arm_input,
    calibrate_arm,
    npose_heading_difference,
    segment_units,
)
from imututorial.errors import ConfigurationError, DataNotFoundError, FallbackWarning
from imututorial.evaluation.alignment import Mode
from imututorial.evaluation.experiment import PaperTables, WristEvaluation, evaluate_wrist
from imututorial.io.files import atomic_write_bytes, atomic_write_text
from imututorial.io.lengths import (
    AUTHORS_MM,
    FALLBACK_STATURE_M,
    LENGTHS_FILE,
    anthropometric_lengths,
    check_lengths,
    is_authors_recording,
    read_lengths,
)
from imututorial.io.paper import TRIALS, RunProtocol
from imututorial.io.recording import DataSet, read_session
from imututorial.pipelines.protocol import (
    authors_sessions,
    derive_windows,
    run_protocol,
    windows_table,
)

__all__ = [
    "GIRDLE_MOVED_DEG",
    "GIRDLE_SMOOTHING_S",
    "ORACLE",
    "WRISTS",
    "DataSet",
    "Reproduction",
    "aligned_arms",
    "arm_frames",
    "authors_code_ablation",
    "authors_npose_pronation",
    "derive_protocol",
    "girdle_tilt_deg",
    "load_dataset",
    "noise_settings",
    "oracle_lengths",
    "preset_params",
    "protocol_for",
    "reproduce",
    "session_lengths",
    "truth_errors",
    "twin_dataset",
    "vicon_wrist",
    "wrist_for_vicon",
    "write_outputs",
]

#: Session file stems of a data set: (static, calibration, analysis).
LAYOUTS = {"real": ("UpS1", "UpS4", "UpS10"), "twin": ("TwinS1", "TwinS4", "TwinS10")}
#: The runs of the paper's tables (left arm): Table 1 uses EFE, SFE, SAA; Table 2 EFE.
PAPER_RUNS: tuple[str, ...] = ("L_EF", "L_SF", "L_SA")


def load_dataset(
    directory: str | Path | None = None,
    *,
    static: str | Path | None = None,
    calibration: str | Path | None = None,
    analysis: str | Path | None = None,
) -> DataSet:
    """Read a data set: from ``directory`` by file name, or from three explicit paths.

    The subject's segment lengths are read from the ``lengths.csv`` beside the analysis
    session when there is one (:func:`imututorial.io.lengths.read_lengths`: columns
    ``side,segment,length_mm``, rows ``L,upper_arm,312`` …) into :attr:`DataSet.lengths`.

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
    # lazy: a slow import (measured)
    from imututorial.calibration.camera import read_camera

    sessions = [read_session(p) for p in paths]
    camera = {"calibration": read_camera(paths[1]), "analysis": read_camera(paths[2])}
    truth = None
    truth_path = paths[2].with_name(f"{paths[2].stem}_truth.h5")
    if truth_path.is_file():
        # lazy: the twin is slow to import
        from imututorial.twin import read_truth

        truth = read_truth(truth_path)
    lengths_path = paths[2].with_name(LENGTHS_FILE)
    lengths = read_lengths(lengths_path) if lengths_path.is_file() else None
    return DataSet(kind, *sessions, truth=truth, camera=camera, lengths=lengths)


def twin_dataset(config=None, directory: str | Path | None = None) -> DataSet:
    """Simulate a twin data set, write it in the authors' format and read it back.

    Going through the files exercises the very readers the real data use. Without
    ``directory`` the files live in a temporary folder that is removed once read.
    """
    # lazy: the twin is slow to import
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


def derive_protocol(dataset: DataSet, run: str) -> RunProtocol:
    """Every window of ``run`` from the data, whatever is given:
    :func:`imututorial.pipelines.protocol.derive_windows`."""
    return derive_windows(dataset, run)


def protocol_for(dataset: DataSet, run: str, *, indices: str = "auto") -> RunProtocol:
    """The windows of ``run`` (alignment origins, evaluated range, cycles, N-pose rows),
    checked against the data where given and derived from it where not:
    :func:`imututorial.pipelines.protocol.run_protocol`, the one place that decides them."""
    return run_protocol(dataset, run, indices=indices)


#: The arm's segments and the other units a method may use (method 4: trunk and head with
#: the camera; method 5: the shoulder girdle), when the session has their units.
SEGMENTS = ("upper_arm", "forearm", "shoulder", "trunk", "head")


def _unit(side: str, segment: str) -> str:
    return segment_units(side)[segment]


@dataclass(frozen=True)
class _Cameras:
    """The head camera's observations of a twin data set (real data have none), with the
    session's camera calibration (:func:`imututorial.calibration.camera.camera_calibration`) or, for
    the
    ``oracle`` preset, the truth's
    (:func:`imututorial.calibration.camera.camera_calibration_from_truth`)."""

    analysis: Mapping[str, np.ndarray]
    calibration_session: Mapping[str, np.ndarray] | None
    calibration: Mapping[str, np.ndarray]

    @classmethod
    def of(cls, dataset: DataSet, *, oracle: bool = False) -> _Cameras | None:
        """``None`` without camera observations, or without a calibration of the camera
        (session files of an older twin: no ``q.cam.intrinsics``; the caller notes it)."""
        # lazy: a slow import (measured)
        from imututorial.calibration.camera import camera_calibration, camera_calibration_from_truth

        cam = dataset.camera.get("analysis")
        if cam is None:
            return None
        if oracle:
            if dataset.truth is None or "camera/intrinsics" not in dataset.truth:
                return None
            calibration = camera_calibration_from_truth(dataset.truth)
        elif "intrinsics" in cam and "R_unit_camera" in cam:
            calibration = camera_calibration(cam)
        else:
            return None
        return cls(cam, dataset.camera.get("calibration"), calibration)

    def for_run(self, dataset: DataSet, run: str, side: str):
        # lazy: a slow import (measured)
        from imututorial.calibration.camera import camera_for_run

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
    """Everything :func:`reproduce` computed.

    Attributes
    ----------
    protocols
        Run → the :class:`~imututorial.io.paper.RunProtocol` used (checked or derived).
    calibrations
        Run → the :class:`~imututorial.arm.ArmCalibration` its methods got.
    notes
        The :class:`~imututorial.errors.FallbackWarning` messages issued (each also warned).
    npose_convention
        How the calibration session was read (see :func:`imututorial.calibration.calibrate_arm`).
    presets
        Method label → the preset it ran (with ``preset="oracle"``, ``"paper"`` for the
        methods without an oracle variant: :func:`preset_params`).
    noise
        Run → the :class:`~imututorial.calibration.NoiseSettings` its methods' noise rules
        started from (their own, or the ones passed as ``noise=``).
    lengths
        Side → ``(upper arm mm, forearm mm, source)``: the segment lengths of the calibrations
        (:func:`session_lengths`); the methods that ran the ``oracle`` preset got the true
        lengths instead (``oracle_lengths``, side → ``(upper arm mm, forearm mm)``).
    """

    dataset: DataSet
    evaluations: list[WristEvaluation]
    trajectories: dict[tuple[str, str], object]
    tables: PaperTables
    preset: str
    skipped: list[str] = field(default_factory=list)
    protocols: dict[str, RunProtocol] = field(default_factory=dict)
    calibrations: dict[str, object] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    npose_convention: str = "palms_to_thighs"
    presets: dict[str, str] = field(default_factory=dict)
    noise: dict[str, object] = field(default_factory=dict)
    lengths: dict[str, tuple[float, float, str]] = field(default_factory=dict)
    oracle_lengths: dict[str, tuple[float, float]] = field(default_factory=dict)


def _calibrate(dataset: DataSet, side: str, protocol: RunProtocol, convention: str, lengths=None):
    """The calibration of one arm for a run of ``protocol`` (what :func:`reproduce` gives the
    run's methods): the shoulder-girdle unit too when the session has it (method 5's 7-DoF
    model uses it; the other methods ignore extra segments); units that fail to calibrate are
    dropped with a warning."""
    present = tuple(s for s in SEGMENTS if _unit(side, s) in dataset.analysis.imu)
    return calibrate_arm(
        dataset.static,
        dataset.calibration,
        dataset.analysis,
        side,
        segments=present,
        npose_window=protocol.npose_window,
        npose_convention=convention,
        **({} if lengths is None else {"la_mm": lengths[0], "lf_mm": lengths[1]}),
    )


def noise_settings(
    dataset: DataSet,
    runs: Iterable[str] = PAPER_RUNS,
    *,
    indices: str = "auto",
    npose_convention: str | None = None,
) -> dict[str, object]:
    """Run → the :class:`~imututorial.calibration.NoiseSettings` that :func:`reproduce` gives
    the run's methods by default (the N-pose rest of ``dataset`` itself), without running a
    method: the baseline a study passes as ``reproduce(..., noise=...)`` to other versions of
    the same subject. ``indices`` and ``npose_convention`` as for :func:`reproduce`. The
    calibration's fallback warnings are not repeated here."""
    runs = list(runs)
    out = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FallbackWarning)
        protos = {run: protocol_for(dataset, run, indices=indices) for run in runs}
        first = protos[runs[0]]
        convention = _convention(
            dataset, npose_convention, runs[0].split("_")[0], [], first.npose_window
        )
        for run, proto in protos.items():
            side = run.split("_")[0]
            (ua, fa), _ = session_lengths(dataset, side)
            cal = _calibrate(dataset, side, proto, convention, (ua, fa))
            out[run] = NoiseSettings.of(cal, _noise_source(dataset, proto))
    return out


def _noise_source(dataset: DataSet, protocol: RunProtocol) -> str:
    rows = protocol.npose_rows
    where = "all rows" if rows is None else f"rows {rows[0]}:{rows[1]}"
    return f"{dataset.calibration.path.name} q.seg.N {where}"


def _convention(
    dataset: DataSet, given: str | None, side: str, notes: list[str], npose_window=None
) -> str:
    """The N/T-pose convention :func:`reproduce` reads ``dataset`` with: ``given``, else the
    authors' for the authors' own calibration file (recognised by content), else the one the
    data show (:func:`_choose_convention`; warned only when asked for as ``"auto"``)."""
    if given is None and authors_sessions(dataset)["calibration"]:
        return "authors"
    if given not in (None, "auto"):
        return given
    return _choose_convention(dataset, side, notes, warn=given == "auto", npose_window=npose_window)


def _choose_convention(
    dataset: DataSet, side: str, notes: list[str], *, warn: bool = True, npose_window=None
) -> str:
    """The N/T-pose convention under which the arm's two N-pose Earth fields agree best
    (:func:`imututorial.calibration.npose_heading_difference`), noted and warned when the
    caller asked for the detection (as the default it is no repair: the result's
    ``npose_convention`` says what was found)."""
    psi = {}
    for conv in NPOSE_CONVENTIONS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FallbackWarning)
            cal = calibrate_arm(
                dataset.static,
                dataset.calibration,
                dataset.analysis,
                side,
                npose_convention=conv,
                npose_window=npose_window,
            )
        psi[conv] = npose_heading_difference(cal)
    best = min(psi, key=lambda c: abs(psi[c]))
    text = ", ".join(f"{c}: {v:.0f}°" for c, v in psi.items())
    msg = (
        f"{dataset.calibration.path.name}: N/T-pose convention chosen from the data: {best!r} "
        f"(forearm vs upper-arm N-pose field about the vertical: {text})"
    )
    if warn:
        notes.append(msg)
        warnings.warn(msg, FallbackWarning, stacklevel=3)
    return best


def authors_npose_pronation(convention: str) -> float:
    """The N-pose pronation (rad) of method 5's ``authors_5dof`` model (``pepmodel.m``) for a
    subject who stood in ``convention`` (:data:`imututorial.calibration.NPOSE_CONVENTIONS`):
    ``pepmodel.m``'s own −π/2 under ``"authors"`` (palms forward in the N-pose, the forearm
    pronating by 90° into the palms-down T-pose), 0 under ``"palms_to_thighs"`` (the T-pose is
    the N-pose abducted, no pronation between them). The model's pronation axis points
    distally in the N-pose, so +π/2 from the palms-forward posture is the palms-to-the-thighs
    one."""
    if convention not in NPOSE_CONVENTIONS:
        raise ConfigurationError(
            f"npose_convention must be one of {NPOSE_CONVENTIONS}, not {convention!r}"
        )
    return -0.5 * np.pi if convention == "authors" else 0.0


#: The preset name that feeds a method the twin's truth (``Params.oracle(truth)``).
ORACLE = "oracle"


def preset_params(spec, preset: str, dataset: DataSet, side: str) -> tuple[object, str]:
    """A method's parameters for ``preset`` on ``dataset`` and the preset it actually got.

    ``preset="oracle"`` builds ``Params.oracle(dataset.truth, side)`` for the methods whose
    Params have that variant (methods 4 and 5: the subject's true geometry) and the ``paper``
    preset for the others (they have no subject geometry to learn), returned as ``"paper"``
    so that the output can say so. The oracle needs a truth file: a real data set has none,
    which is a :class:`~imututorial.errors.ConfigurationError`. Other presets come from the
    method's registered presets (``None`` when it has no such preset: its defaults).
    """
    if preset != ORACLE:
        return (spec.presets[preset]() if preset in spec.presets else None), preset
    if dataset.truth is None:
        raise ConfigurationError(
            f"{dataset.analysis.path}: preset 'oracle' feeds the methods the subject's true "
            f"geometry from the twin's truth file, and this {dataset.kind} data set has none "
            "(use preset 'paper' or 'authors_code')"
        )
    make = getattr(spec.params, "oracle", None)
    if make is None:
        return spec.presets["paper"](), "paper"
    return make(dataset.truth, side), ORACLE


def session_lengths(
    dataset: DataSet, side: str, lengths_mm=None
) -> tuple[tuple[float, float], str]:
    """The subject's ``(upper arm, forearm)`` lengths (mm) the methods get for ``side``, and
    where they come from (a sentence fragment for the output).

    In this order: ``lengths_mm`` (``(upper arm, forearm)`` for both arms, or a mapping side →
    pair; checked to be plausible, :func:`imututorial.io.lengths.check_lengths`), else the
    data set's ``lengths.csv`` (:attr:`DataSet.lengths`), else the authors' 280/265 mm when
    the analysis session is the authors' ``UpS10.mat`` recognised by content
    (:func:`imututorial.io.lengths.is_authors_recording`, whatever the file is called), else
    Winter's segment-length fractions of a 1.69 m stature
    (:func:`imututorial.io.lengths.anthropometric_lengths`) with a
    :class:`~imututorial.errors.FallbackWarning` naming what was assumed.
    """
    if lengths_mm is not None:
        pair = lengths_mm.get(side) if isinstance(lengths_mm, Mapping) else lengths_mm
        if pair is not None:
            try:
                ua, fa = pair
            except (TypeError, ValueError):
                raise ConfigurationError(
                    f"lengths_mm {lengths_mm!r}: expected (upper arm, forearm) in mm, or a "
                    "mapping side -> (upper arm, forearm)"
                ) from None
            return check_lengths(ua, fa, f"lengths_mm {lengths_mm!r}"), "given"
    if dataset.lengths is not None and dataset.lengths.of(side) is not None:
        return dataset.lengths.of(side), Path(dataset.lengths.source).name
    if is_authors_recording(dataset.analysis.path):
        return AUTHORS_MM, "the authors' (their UpS10.mat, recognised by content)"
    ua, fa = anthropometric_lengths()
    where = dataset.analysis.path.parent / LENGTHS_FILE
    warnings.warn(
        f"{where}: no segment lengths of side {side} (no {LENGTHS_FILE} row, no --lengths): "
        f"assumed {ua:.0f}/{fa:.0f} mm, Winter's 0.186 H / 0.146 H of a "
        f"{FALLBACK_STATURE_M:g} m stature; measure the subject and give them",
        FallbackWarning,
        stacklevel=2,
    )
    return (ua, fa), f"assumed ({FALLBACK_STATURE_M:g} m stature)"


def oracle_lengths(dataset: DataSet, side: str) -> tuple[float, float]:
    """The subject's true ``(upper arm, forearm)`` lengths (mm) from the twin's truth
    (:func:`imututorial.methods.oracle.truth_geometry`): what the ``oracle`` preset gets."""
    # lazy: the methods import numba
    from imututorial.methods.oracle import truth_geometry

    if dataset.truth is None:
        raise ConfigurationError(f"{dataset.analysis.path}: the oracle needs a truth file")
    g = truth_geometry(dataset.truth, side)
    return 1000.0 * g.la, 1000.0 * g.lf


#: Table 1's ``wrist`` column: which estimated wrist met the Vicon wrist.
#: ``"shoulder-relative"``: ``Trajectory.wrist_mm`` (the shoulder joint fixed);
#: ``"root-relative"``: ``diagnostics["wrist_root_mm"]``, the wrist plus the shoulder-girdle
#: motion a chain method estimates (methods 4, 5 and 6).
WRISTS: tuple[str, ...] = ("shoulder-relative", "root-relative")

#: A run's shoulder unit has *moved* with the girdle when its gravity direction (the
#: accelerometer averaged over :data:`GIRDLE_SMOOTHING_S`) turns by more than this (deg) from
#: the run's median direction. 5°: the girdle's elevation in any shoulder movement is larger
#: (15° at 45° of arm elevation with the 2:1 scapulohumeral rhythm of Inman et al., 1944; the
#: rhythm's share is smaller early in the movement, and 5° of elevation already moves the
#: shoulder joint by ≈ 15 mm on a 175 mm clavicle), while a still girdle tilts only with the
#: trunk, whose sway in quiet standing is about 1° each way.
GIRDLE_MOVED_DEG = 5.0
#: Averaging window of the shoulder unit's accelerometer for :func:`girdle_tilt_deg`, s:
#: long enough to average out the linear accelerations of an arm movement (a repetition's
#: move takes 0.4-0.8 s), short against the girdle's elevated phase.
GIRDLE_SMOOTHING_S = 0.5


def girdle_tilt_deg(arm, rows=None) -> float | None:
    """How far the shoulder-girdle unit tilted in a run (deg), or ``None`` when the arm input
    has no calibrated shoulder unit (``arm.calibration.units``).

    The largest angle between the unit's gravity direction, the accelerometer averaged over
    :data:`GIRDLE_SMOOTHING_S`, and that direction's median over the run: the girdle's
    elevation and protraction tilt the unit, its retraction about the vertical alone does not
    (no shoulder movement of the protocol is a pure retraction). Computed from that unit's
    data alone, over ``rows`` (0-based samples of the run; :func:`reproduce` passes the
    evaluated range, so that the rest a run is cut with does not move the median; ``None``:
    every sample).
    """
    if "shoulder" not in arm.segments or "shoulder" not in arm.calibration.units:
        return None
    acc = np.asarray(arm.segments["shoulder"].acc, dtype=float)
    if rows is not None:
        acc = acc[rows]
    if acc.shape[0] == 0 or not np.isfinite(acc).all():
        return None
    n = acc.shape[0]
    w = int(min(n, max(1, round(GIRDLE_SMOOTHING_S / arm.dt))))
    c = np.cumsum(np.vstack([np.zeros((1, 3)), acc]), axis=0)
    mean = (c[w:] - c[:-w]) / w
    norm = np.linalg.norm(mean, axis=1)
    ok = norm > 0
    if not ok.any():
        return None
    u = mean[ok] / norm[ok, None]
    ref = np.median(u, axis=0)
    ref /= np.linalg.norm(ref)
    return float(np.degrees(np.arccos(np.clip(u @ ref, -1.0, 1.0))).max())


def wrist_for_vicon(traj, arm, rows=None) -> str:
    """Which wrist of ``traj`` to compare with the Vicon wrist (:data:`WRISTS`).

    The Vicon wrist moves with the shoulder girdle, but a chain method's girdle motion
    (``diagnostics["wrist_root_mm"]`` minus ``wrist_mm``: methods 4 and 6 model it from the
    humerus by a rhythm, method 5's 7-DoF model from its shoulder unit) belongs in the
    comparison only when the girdle moved: ``"root-relative"`` when the method reports a
    root-relative wrist, the arm input has a calibrated shoulder unit and that unit tilted by
    more than :data:`GIRDLE_MOVED_DEG` over ``rows`` of the run (:func:`girdle_tilt_deg`);
    ``"shoulder-relative"`` otherwise. ``arm`` (the run's :class:`~imututorial.arm.ArmInput`)
    is read only for a trajectory with a root-relative wrist.
    """
    root = traj.diagnostics.get("wrist_root_mm") if traj.diagnostics else None
    if root is None:
        return "shoulder-relative"
    tilt = girdle_tilt_deg(arm, rows)
    return "root-relative" if tilt is not None and tilt > GIRDLE_MOVED_DEG else "shoulder-relative"


def vicon_wrist(traj, wrist: str) -> np.ndarray:
    """The wrist of ``traj`` compared with the Vicon (mm, method frame): ``wrist`` is one of
    :data:`WRISTS` (:func:`wrist_for_vicon` chooses; :attr:`WristEvaluation.wrist
    <imututorial.evaluation.experiment.WristEvaluation.wrist>` says which a row of Table 1 used).

    The shoulder-relative wrist stays in ``Trajectory.wrist_mm`` (and :func:`truth_errors`
    uses it against the true wrist relative to the true shoulder).
    """
    if wrist not in WRISTS:
        raise ConfigurationError(f"wrist must be one of {WRISTS}, not {wrist!r}")
    if wrist == "root-relative":
        root = traj.diagnostics.get("wrist_root_mm") if traj.diagnostics else None
        if root is None:
            raise ConfigurationError(
                f"{traj.method}: no root-relative wrist (diagnostics['wrist_root_mm'])"
            )
        return np.asarray(root)
    return np.asarray(traj.wrist_mm)


def reproduce(
    dataset: DataSet,
    methods: Sequence[str] | None = None,
    runs: Iterable[str] = PAPER_RUNS,
    *,
    preset: str = "authors_code",
    mode: Mode = "proper",
    indices: str = "auto",
    npose_convention: str | None = None,
    progress: bool = True,
    noise=None,
    lengths_mm=None,
    params: Mapping[str, object] | None = None,
) -> Reproduction:
    """Calibrate, run the methods on the runs, align and evaluate (the paper's Sec. 4).

    Every run's indices are checked before anything is computed (:func:`protocol_for`); each
    run's methods get the calibration from that run's N-pose rows (the authors' ``150:300``,
    ``1:50`` for L_SA). Steps the data do not support fall back with a
    :class:`~imututorial.errors.FallbackWarning` (collected in ``Reproduction.notes``): an
    arm unit's magnetometer that does not determine an ellipsoid (the authors' offset-only
    fit), an optional unit (shoulder girdle, trunk, head) that does not calibrate (dropped;
    method 5 runs its 5-DoF model), and, with ``indices="derive"``, run indices that do not
    fit (derived by rest detection).

    Parameters
    ----------
    methods
        Registry names (default: every registered method that runs on these data).
    preset
        Parameter preset of every method: ``"authors_code"``, ``"paper"`` or ``"oracle"``
        (twin data sets only: methods 4 and 5 get ``Params.oracle(truth)``, the subject's
        true geometry; the others their paper preset, noted: :func:`preset_params`).
    mode
        Alignment of every estimate with the Vicon wrist
        (:func:`imututorial.evaluation.alignment.align`): a proper rotation by default (our methods
        build right-handed arms); ``"best"`` is the authors' choice between a rotation and a
        reflection, kept only for their stored results
        (:func:`imututorial.evaluation.experiment.reproduce_stored`). Table 1 has the column.
    indices
        How the windows of each run are chosen
        (:func:`imututorial.pipelines.protocol.run_protocol`): ``"auto"`` (the authors' indices for
        the authors' own files, recognised by content, each checked against the data and derived
        where its check fails; every other session's windows from its data), ``"paper"`` (the
        authors' indices for any session, a reproduction of their code) or ``"derive"``.
    npose_convention
        How the subject stood in the calibration session
        (:data:`imututorial.calibration.NPOSE_CONVENTIONS`); ``None``: ``"authors"`` for the
        authors' own calibration file, recognised by content (the N/T configurations
        ``pepmodel.m`` assumes, the only statement of how UpS4 was recorded), and ``"auto"``
        for every other session: the one under which the arm's two N-pose Earth fields agree
        (:func:`imututorial.calibration.npose_heading_difference`; the result's
        ``npose_convention`` says which; ``"auto"`` asked for is also noted and warned).
        Under ``"authors"`` the forearm's N-pose vectors are rotated to the zero posture
        (palms to the thighs), and method 5's paper models are told that the N-pose pronation is 0
        (``npose_pronation=0``) unless its parameters set one. Method 5's ``authors_5dof``
        model (``pepmodel.m``) gets the raw N-pose vectors under either convention, and the
        N-pose pronation of the convention (:func:`authors_npose_pronation`: its own −π/2
        under ``"authors"``, 0 under ``"palms_to_thighs"``) unless its parameters set one
        (a set value is the pronation of the posture the subject stood in).
    noise
        The N-pose noise statistics the methods' noise rules start from
        (:class:`imututorial.calibration.NoiseSettings`, or a mapping run → settings; a run
        not in it gets its own); ``None`` (what a real user wants): each run's own, from its
        calibration (:func:`noise_settings` computes them without running a method). A study that
        changes the data of one subject passes the ones of a baseline
        (:attr:`Reproduction.noise`), so that only the data change
        (:mod:`imututorial.pipelines.budget`).
    lengths_mm
        The subject's upper-arm and forearm lengths in mm, ``(upper arm, forearm)`` for both
        arms or a mapping side → pair; ``None``: the data set's ``lengths.csv``, else the
        authors' for their own recordings, else an anthropometric guess with a warning
        (:func:`session_lengths`). The ``oracle`` preset gets the true lengths from the truth.
    params
        Registry name → the parameters that method runs with instead of ``preset``'s (e.g.
        one variant of :func:`authors_code_ablation`; ``Reproduction.presets`` says
        ``"custom"``).
    """
    from tqdm import tqdm  # the text bar: tqdm.auto warns in kernels without ipywidgets

    # lazy: the methods import numba
    from imututorial.methods import METHODS

    names = list(methods) if methods else list(METHODS)
    unknown = [m for m in names if m not in METHODS]
    if unknown:
        raise ConfigurationError(f"unknown method(s) {unknown}; known: {list(METHODS)}")
    if mode not in ("best", "proper", "improper"):
        raise ConfigurationError(f"mode must be 'best', 'proper' or 'improper', not {mode!r}")
    if npose_convention not in (None, *NPOSE_CONVENTIONS, "auto"):
        raise ConfigurationError(
            f"npose_convention must be one of {(*NPOSE_CONVENTIONS, 'auto')}, "
            f"not {npose_convention!r}"
        )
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
    if preset == ORACLE and dataset.truth is None:
        raise ConfigurationError(
            f"{dataset.analysis.path}: preset 'oracle' feeds the methods the subject's true "
            f"geometry from the twin's truth file, and this {dataset.kind} data set has none "
            "(use preset 'paper' or 'authors_code')"
        )
    # lazy: a slow import (measured)
    from imututorial.calibration.camera import with_camera

    notes: list[str] = []

    def collect(caught) -> None:
        for w in caught:
            if issubclass(w.category, FallbackWarning) and str(w.message) not in notes:
                notes.append(str(w.message))
                warnings.warn(str(w.message), FallbackWarning, stacklevel=3)
            elif not issubclass(w.category, FallbackWarning):
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)

    # every run's indices first: a session that does not fit fails before any computation
    protocols = {}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FallbackWarning)
        for run in runs:
            protocols[run] = protocol_for(dataset, run, indices=indices)
    collect(caught)

    # on the N-pose rows the first run's methods get (the calibration the convention is for)
    convention = _convention(
        dataset, npose_convention, runs[0].split("_")[0], notes, protocols[runs[0]].npose_window
    )

    lengths: dict[str, tuple[float, float, str]] = {}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FallbackWarning)
        for side in dict.fromkeys(r.split("_")[0] for r in runs):
            (ua, fa), source = session_lengths(dataset, side, lengths_mm)
            lengths[side] = (ua, fa, source)
    collect(caught)
    true_lengths: dict[str, tuple[float, float]] = {}

    cameras = {False: _Cameras.of(dataset), True: _Cameras.of(dataset, oracle=True)}
    if dataset.camera.get("analysis") is not None and cameras[False] is None:
        notes.append(
            f"{dataset.analysis.path.name}: the camera data have no calibration "
            "(q.cam.intrinsics, q.cam.R_unit_camera): the methods run without the camera"
        )
    presets_used: dict[str, str] = {}
    by_window: dict[tuple, object] = {}
    calibrations = {}
    noise_used: dict[str, NoiseSettings] = {}
    evaluations, trajectories = [], {}
    jobs = [(m, r) for m in names for r in runs]
    for name, run in tqdm(jobs, desc="methods × runs", disable=not progress):
        side = run.split("_")[0]
        proto = protocols[run]
        spec = METHODS[name]
        if params and name in params:
            method_params, got = params[name], "custom"
        else:
            method_params, got = preset_params(spec, preset, dataset, side)
        if got not in (preset, "custom") and spec.label not in presets_used:
            msg = (
                f"{spec.label} has no {preset!r} variant (no subject geometry to learn): "
                f"it runs its {got!r} preset"
            )
            notes.append(msg)
        presets_used.setdefault(spec.label, got)
        conv = convention
        if getattr(method_params, "model", None) == "authors_5dof":
            # pepmodel.m's model gets the raw N-pose vectors (as measured in the posture its
            # N-pose pronation describes) and, unless its parameters set one, the N-pose
            # pronation of the convention the subject stood in: its own −π/2 (palms forward)
            # under "authors", 0 (palms to the thighs) otherwise
            conv = "palms_to_thighs"
            if method_params.npose_pronation is None:
                method_params = dataclasses.replace(
                    method_params, npose_pronation=authors_npose_pronation(convention)
                )
        elif conv == "authors" and getattr(method_params, "npose_pronation", 0.0) is None:
            # the other models start from the zero posture the vectors were turned to
            method_params = dataclasses.replace(method_params, npose_pronation=0.0)
        key = (side, proto.npose_rows, conv)
        if key not in by_window:
            # the shoulder-girdle unit too, when the session has it (method 5's 7-DoF model
            # uses it; the other methods ignore extra segments); units that fail to
            # calibrate are dropped with a warning
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", FallbackWarning)
                by_window[key] = _calibrate(dataset, side, proto, conv, lengths[side])
            # (the raw vectors of pepmodel.m's own convention are not a mismatch)
            mismatch = conv != convention
            collect([w for w in caught if not (mismatch and "Earth field" in str(w.message))])
        cal = by_window[key]
        given = noise.get(run) if isinstance(noise, Mapping) else noise
        if given is not None:
            cal = given.apply(cal)
        if run not in noise_used:
            noise_used[run] = given or NoiseSettings.of(cal, _noise_source(dataset, proto))
        if conv == convention or run not in calibrations:
            calibrations[run] = cal
        if got == ORACLE:  # the subject's true lengths, as its true mounting
            if side not in true_lengths:
                true_lengths[side] = oracle_lengths(dataset, side)
            la, lf = true_lengths[side]
            cal = dataclasses.replace(cal, upper_arm_length_mm=la, forearm_length_mm=lf)
        segments = tuple(cal.units)
        arm = arm_input(dataset.analysis, run, cal, segments=segments)
        camera = cameras[got == ORACLE]
        if camera is not None:
            arm = with_camera(arm, camera.for_run(dataset, run, side))
        traj = spec.track(arm, method_params)
        trajectories[(name, run)] = traj
        reference = dataset.analysis.segment(run).cluster(f"{side}_lower_arm").position_mm
        wrist = wrist_for_vicon(traj, arm, proto.window("compidxs"))
        evaluations.append(
            evaluate_wrist(
                spec.label, vicon_wrist(traj, wrist), reference, proto, mode=mode, wrist=wrist
            )
        )
    tables = PaperTables.from_evaluations(evaluations)
    return Reproduction(
        dataset,
        evaluations,
        trajectories,
        tables,
        preset,
        protocols=protocols,
        calibrations=calibrations,
        notes=notes,
        npose_convention=convention,
        presets=presets_used,
        noise=noise_used,
        lengths=lengths,
        oracle_lengths=true_lengths,
    )


def authors_code_ablation(
    dataset: DataSet,
    runs: Iterable[str] = PAPER_RUNS,
    *,
    mode: Mode = "proper",
    indices: str = "auto",
    npose_convention: str | None = None,
) -> pd.DataFrame:
    """Method 5's ``authors_code`` preset with each of its departures from the ``paper``
    preset switched off alone (:func:`imututorial.methods.m5_dh_ukf.authors_code_departures`),
    scored like Table 1.

    Every variant runs through :func:`reproduce` (same calibration, windows, N/T convention
    and Vicon comparison as the preset itself; ``mode``, ``indices`` and
    ``npose_convention`` are passed on). Returns one row per variant, index ``switched_off``:
    first ``"none"`` (``authors_code`` itself), then each departure's parameter name. Columns
    (two levels): ``("value", "authors_code")`` and ``("value", "paper")``, the parameter's
    two values as text; ``("E_mm", run)``, E against the Vicon wrist per run (mm); and
    ``("dE_mm", run)``, the variant minus ``authors_code`` (negative where the departure
    switched off had cost accuracy).
    """
    # lazy: the methods import numba
    from imututorial.methods.m5_dh_ukf import (
        Params,
        authors_code_ablation_params,
        authors_code_departures,
    )

    runs = list(runs)
    departures = authors_code_departures()
    variants = {"none": Params.authors_code(), **authors_code_ablation_params()}
    rows = []
    for name, p in variants.items():
        res = reproduce(
            dataset,
            ["m5"],
            runs,
            preset="authors_code",
            mode=mode,
            indices=indices,
            npose_convention=npose_convention,
            progress=False,
            params={"m5": p},
        )
        E = {e.run: float(e.evaluation.E) for e in res.evaluations}
        a, b = departures.get(name, ("", ""))
        rows.append(
            {
                ("value", "authors_code"): str(a),
                ("value", "paper"): str(b),
                **{("E_mm", run): E[run] for run in runs},
            }
        )
    for row in rows:
        row.update({("dE_mm", run): row[("E_mm", run)] - rows[0][("E_mm", run)] for run in runs})
    out = pd.DataFrame(rows, index=pd.Index(list(variants), name="switched_off"))
    out.columns = pd.MultiIndex.from_tuples(out.columns)
    return out


def write_outputs(result: Reproduction, out_dir: str | Path) -> list[Path]:
    """Tables 1 and 2 (CSV + Markdown, beside the paper) and Figures 6, 7 and 8 (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # lazy: the methods import numba; matplotlib
    from imututorial.methods import METHODS
    from imututorial.viz.plots import plot_alignment, plot_cycle_boxplots, plot_error_over_time

    out = Path(out_dir)
    written = result.tables.write(out)
    # the windows every number above rests on, beside Table 1
    windows = windows_table(result.protocols, result.dataset.analysis.sample_rate)
    written.append(atomic_write_text(out / "windows.csv", windows.to_csv(index=False)))
    efe = {e.method: e for e in result.evaluations if e.run == TRIALS["EFE"]}
    if efe:
        # Figure 6: the alignment, for the last method (method 5 in the authors' main.m)
        label, ev = list(efe.items())[-1]
        name = next(
            n for (n, r) in result.trajectories if r == ev.run and METHODS[n].label == label
        )
        axes = plot_alignment(ev, vicon_wrist(result.trajectories[(name, ev.run)], ev.wrist))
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
