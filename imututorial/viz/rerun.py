"""Recordings for the rerun viewer (``.rrd`` files); the only module that imports rerun.

Everything is written to files (headless: no viewer is spawned); ``imututorial view FILE``
opens one for a person. Positions are logged in metres in a right-handed, z-up world
(rerun's quaternions are x, y, z, w: converted here).

Every recording carries a blueprint (the layout the viewer opens on): the 3-D view framed on
the logged positions beside the time series of the errors (or, for sessions, the IMU signals).
:func:`viewer` embeds a recording in a page of the built book (rerun's web viewer, served
offline with the book by :mod:`imututorial.booktools.viewer`).

Whole arrays go through ``send_columns`` (one call per entity and component set instead of
one ``log`` call per row), which keeps writing a session of tens of thousands of rows under a
second.
"""

from __future__ import annotations

import html
import math
from collections.abc import Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from imututorial.conventions import DT, MM_PER_M, xyzw_from_wxyz
from imututorial.errors import ConfigurationError, DataNotFoundError
from imututorial.evaluation.experiment import WristEvaluation
from imututorial.io.recording import Session
from imututorial.rotations.quaternion import rotate
from imututorial.viz.palette import CATEGORICAL, rgb_for

# rerun is imported inside the functions that write a recording (or its blueprint), not here:
# it takes about 1.5 s to import, which a page that only embeds a recording (``viewer``,
# ``RecordingViewer``) or a module that imports this one at its top should not pay.

__all__ = [
    "RecordingViewer",
    "arm_blueprint",
    "save_arm_recording",
    "save_chain_recording",
    "save_session_recording",
    "save_wrist_recording",
    "session_blueprint",
    "viewer",
]

#: The series' colours (r, g, b), from the book's palette (imututorial.viz.palette).
_COLORS = {key: rgb_for(key) for key in ("Vicon", "1", "2", "3-pure", "3-perfect", "4", "5", "6")}


# ------------------------------------------------------------------------ blueprints
def _eye(points_m: np.ndarray):
    """Eye controls framing ``points_m`` (any shape (..., 3), NaN ignored), z up.

    The target is the centre of the points' bounding box; the eye looks at it from the front
    right and above, at 1.6 times the box's diagonal (at least 0.5 m).
    """
    import rerun.blueprint as rrb  # lazy: see the imports at the top

    pts = np.asarray(points_m, dtype=float).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if pts.size == 0:
        lo = hi = np.zeros(3)
    else:
        lo, hi = pts.min(axis=0), pts.max(axis=0)
    target = (lo + hi) / 2
    distance = max(0.5, 1.6 * float(np.linalg.norm(hi - lo)))
    direction = np.array([1.0, -1.6, 0.8])
    position = target + distance * direction / np.linalg.norm(direction)
    return rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital,
        position=position.tolist(),
        look_target=target.tolist(),
        eye_up=[0.0, 0.0, 1.0],
    )


def _blueprint(view3d, series, *, series_share: float = 2.0):
    """The 3-D view beside the time series; side panels collapsed (room for an iframe)."""
    import rerun.blueprint as rrb  # lazy: see the imports at the top

    return rrb.Blueprint(
        rrb.Horizontal(view3d, series, column_shares=[3.0, series_share]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline="time"),
    )


def arm_blueprint(points_m: np.ndarray, *, errors: bool = True, name: str = "3-D arm"):
    """Blueprint of :func:`save_arm_recording` and :func:`save_wrist_recording` files.

    The 3-D view of ``world`` framed on ``points_m`` and, when ``errors``, the time series of
    ``errors`` (the wrist error of every method, mm) beside it.
    """
    import rerun.blueprint as rrb  # lazy: see the imports at the top

    view3d = rrb.Spatial3DView(origin="world", name=name, eye_controls=_eye(points_m))
    if not errors:
        return rrb.Blueprint(
            view3d, rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed")
        )
    series = rrb.TimeSeriesView(origin="errors", name="wrist error (mm)")
    return _blueprint(view3d, series)


def session_blueprint(points_m: np.ndarray, limbs: list[str]):
    """Blueprint of :func:`save_session_recording` files: the skeleton, the units' frames and
    the Vicon clusters in 3-D, beside tabs of the IMU signals of ``limbs`` (one per channel)."""
    import rerun.blueprint as rrb  # lazy: see the imports at the top

    view3d = rrb.Spatial3DView(
        origin="world", name="skeleton, units and Vicon clusters", eye_controls=_eye(points_m)
    )
    tabs = [
        rrb.TimeSeriesView(
            origin="imu",
            contents=[f"imu/{limb}/{channel}" for limb in limbs],
            name=f"{channel} ({unit})",
        )
        for channel, unit in _IMU_CHANNELS.items()
    ]
    return _blueprint(view3d, rrb.Tabs(*tabs))


# ----------------------------------------------------------------------------- files
@contextmanager
def _written(path: Path, application_id: str, recording_id: str):
    """A recording stream saved to a temporary file beside ``path``, renamed to ``path`` when
    the ``with`` block completes (so a reader never sees half a file).

    The stream is flushed and disconnected at the end of the block; if the block raises, it is
    disconnected, the temporary file removed and the exception raised again.
    """
    import rerun as rr  # lazy: see the imports at the top

    tmp = path.with_name(f".{path.name}.tmp")
    rec = rr.RecordingStream(application_id, recording_id=recording_id)
    try:
        rec.save(tmp)
        yield rec
        rec.flush()
    except BaseException:
        rec.disconnect()
        tmp.unlink(missing_ok=True)
        raise
    rec.disconnect()
    tmp.replace(path)


def save_wrist_recording(
    path: str | Path,
    evaluations: Mapping[str, WristEvaluation],
    *,
    application_id: str = "imututorial",
    trail_s: float = 1.0,
) -> Path:
    """Save Vicon and aligned wrist trajectories of one run as an ``.rrd`` file.

    Entities: ``world/vicon/wrist`` and ``world/method_<label>/wrist`` (a moving point and a
    trail of the last ``trail_s`` seconds), ``errors/method_<label>`` (scalar e_k, mm) and the
    static full paths under ``world/*/path``. The timeline ``time`` is seconds from the run's
    start. The file is written to a temporary name and renamed when complete.
    """
    import rerun as rr  # lazy: see the imports at the top

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    first = next(iter(evaluations.values()))
    n = first.reference_mm.shape[0]
    t = np.arange(n) * DT
    with _written(path, application_id, f"{application_id}-{first.run}") as rec:
        tracks = {"vicon": ("Vicon", first.reference_mm / MM_PER_M)}
        for label, ev in evaluations.items():
            tracks[f"method_{label}"] = (label, ev.aligned_mm / MM_PER_M)
        points = np.concatenate([xyz for _, xyz in tracks.values()])
        rec.send_blueprint(arm_blueprint(points, name="wrist trajectories"), make_active=True)
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        trail = max(1, round(trail_s / DT))
        for name, (color_key, xyz) in tracks.items():
            color = rgb_for(color_key, (128, 128, 128))
            rec.log(
                f"world/{name}/path",
                rr.LineStrips3D([xyz], colors=[color], radii=0.001),
                static=True,
            )
            rec.send_columns(
                f"world/{name}/wrist",
                indexes=[rr.TimeColumn("time", duration=t)],
                columns=rr.Points3D.columns(positions=xyz).partition([1] * n),
            )
            strips = [xyz[max(0, k - trail) : k + 1] for k in range(n)]
            for k in range(0, n, 5):  # the trail at 20 Hz keeps the file small
                rec.set_time("time", duration=t[k])
                rec.log(
                    f"world/{name}/trail", rr.LineStrips3D([strips[k]], colors=[color], radii=0.002)
                )
        for label, ev in evaluations.items():
            samples = ev.samples
            rec.log(
                f"errors/method_{label}",
                rr.SeriesLines(colors=[rgb_for(label, (128, 128, 128))], names=[f"method {label}"]),
                static=True,
            )
            rec.send_columns(
                f"errors/method_{label}",
                indexes=[rr.TimeColumn("time", duration=t[samples])],
                columns=rr.Scalars.columns(scalars=ev.evaluation.errors),
            )
    return path


# ------------------------------------------------------------------------- sessions
#: Colours of the x, y, z series of every IMU channel plot.
_XYZ_COLORS = [(214, 39, 40), (44, 160, 44), (31, 119, 180)]
#: IMU channels plotted, with their units (for the series names).
_IMU_CHANNELS = {"acc": "m/s²", "gyro": "rad/s", "mag": "a.u."}
#: Axis lengths (m) of the frames drawn for Vicon clusters and IMU units.
_VICON_AXIS_M = 0.08
_UNIT_AXIS_M = 0.05
#: Skeleton polylines: name -> truth point keys (``segments/<seg>/origin_m`` or ``points/*``).
_SKELETON = {
    "L_arm": ("points/L_shoulder_m", "points/L_elbow_m", "points/L_wrist_m"),
    "R_arm": ("points/R_shoulder_m", "points/R_elbow_m", "points/R_wrist_m"),
    "shoulders": (
        "points/L_shoulder_m",
        "segments/L_clavicle/origin_m",
        "segments/R_clavicle/origin_m",
        "points/R_shoulder_m",
    ),
    "trunk": (
        "segments/pelvis/origin_m",
        "segments/trunk/origin_m",
        "segments/head/origin_m",
        "head_top",
    ),
}
_SKELETON_COLORS = {
    "L_arm": (214, 39, 40),
    "R_arm": (31, 119, 180),
    "shoulders": (120, 120, 120),
    "trunk": (120, 120, 120),
}
#: Head top, in the head segment frame (m): the end of the trunk-and-head polyline.
_HEAD_TOP = np.array([0.0, 0.0, 0.2])


def _cluster_color(name: str) -> tuple[int, int, int]:
    if name.startswith("L_"):
        return (214, 39, 40)
    if name.startswith("R_"):
        return (31, 119, 180)
    return (90, 90, 90)


def _truth_rows(truth: Mapping[str, Any], n_full: int, rows: np.ndarray | None):
    """A lookup ``key -> array`` of the truth restricted to the session's rows."""

    def get(key: str) -> np.ndarray | None:
        value = truth.get(key)
        if not isinstance(value, np.ndarray) or value.ndim == 0 or value.shape[0] != n_full:
            return None
        return value if rows is None else value[rows]

    return get


def _skeleton_point(get, key: str) -> np.ndarray | None:
    if key == "head_top":
        origin, q = get("segments/head/origin_m"), get("segments/head/q_wb")
        if origin is None or q is None:
            return None
        return origin + rotate(q, _HEAD_TOP)
    return get(key)


def _send_pose(rec, rr, entity: str, t: np.ndarray, valid, position_m, q_wxyz, axis: float):
    """A moving frame: transform at valid rows; axes and origin point cleared at the others.

    The axes and the point are logged only where ``valid`` changes (the viewer holds the
    latest value), the transform at every valid row.
    """
    if valid.any():
        rec.send_columns(
            entity,
            indexes=[rr.TimeColumn("time", duration=t[valid])],
            columns=rr.Transform3D.columns(
                translation=position_m[valid], quaternion=xyzw_from_wxyz(q_wxyz[valid])
            ),
        )
    changes = np.flatnonzero(np.r_[True, valid[1:] != valid[:-1]])
    shown = valid[changes]
    rec.send_columns(
        entity,
        indexes=[rr.TimeColumn("time", duration=t[changes])],
        columns=[
            *rr.TransformAxes3D.columns(axis_length=np.where(shown, axis, 0.0)),
            *rr.Points3D.columns(positions=np.zeros((int(shown.sum()), 3))).partition(
                shown.astype(np.int64)
            ),
        ],
    )


def save_session_recording(
    path: str | Path,
    session: Session,
    *,
    truth: Mapping[str, Any] | None = None,
    segment: str | None = None,
    application_id: str = "imututorial",
    max_rate_hz: float = 25.0,
) -> Path:
    """Save an UpS session (real or digital twin) as an ``.rrd`` recording.

    Nothing is displayed (headless); open the file with ``imututorial view FILE``. The file is
    written to a temporary name and renamed when complete.

    Parameters
    ----------
    path
        The ``.rrd`` file to write (its folder is created).
    session
        A session from :func:`imututorial.io.recording.read_session`.
    truth
        The twin's ground truth (:func:`imututorial.twin.read_truth`) for this session, or
        ``None`` for real data. Its arrays must have one row per session row.
    segment
        Restrict the recording to this part of the session (a key of ``session.segments``,
        e.g. ``"L_EF"``); the truth is sliced with the same rows.
    application_id
        Rerun application id; the recording id is ``<application_id>-<file stem>[-<segment>]``.
    max_rate_hz
        Highest rate (Hz) at which the skeleton polylines are logged; every other entity is
        logged at the session's rate.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ConfigurationError
        ``max_rate_hz`` is not positive, or ``truth`` does not match the session's length.
    DataFormatError
        ``segment`` is not a segment of the session.

    Notes
    -----
    One timeline, ``time``: seconds from the start of the session (or of the segment), row k
    at k / 100 Hz. Entities (positions in metres; the ``world`` view is right-handed, z up):

    ``world/vicon/<object>``
        Each Vicon cluster: ``Transform3D`` (translation, quaternion) at its valid rows, with
        ``TransformAxes3D`` and a point at its origin; from the first row of each run of
        invalid rows the point is cleared and the axes have length 0 (and restored at the next
        valid row), so an untracked object disappears instead of freezing.
    ``world/units/<limb>``
        Each IMU's sensor frame: the true pose (``units/<limb>/q_ws``, ``position_m``) when
        ``truth`` is given, else the pose of the Vicon cluster of the same name (the cluster
        is rigidly mounted on the unit).
    ``world/skeleton/L_arm``, ``R_arm``, ``shoulders``, ``trunk``
        With ``truth`` only: ``LineStrips3D`` shoulder–elbow–wrist of each arm, the shoulder
        girdle (shoulder–sterno-clavicular joints–shoulder) and pelvis–trunk–neck–head top,
        at most ``max_rate_hz``.
    ``imu/<limb>/acc``, ``imu/<limb>/gyro``, ``imu/<limb>/mag``
        ``Scalars`` with three series named ``<limb> <channel>_<axis> (<unit>)`` (x, y, z in
        the sensor frame; m/s², rad/s, raw units),
        every row except those the driver dropped.
    """
    import rerun as rr  # lazy: see the imports at the top

    if not (max_rate_hz > 0 and math.isfinite(max_rate_hz)):
        raise ConfigurationError(f"max_rate_hz must be a positive number, got {max_rate_hz!r}")
    path = Path(path)
    session, get = _session_part(session, truth, segment)
    t = np.arange(session.n_samples) / session.sample_rate
    path.parent.mkdir(parents=True, exist_ok=True)
    recording_id = f"{application_id}-{session.path.stem}" + (f"-{segment}" if segment else "")
    with _written(path, application_id, recording_id) as rec:
        rec.send_blueprint(_session_part_blueprint(session, get, segment), make_active=True)
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        _log_clusters(rec, rr, session, t)
        _log_units(rec, rr, session, get, t)
        if get is not None:
            _log_skeleton(rec, rr, get, t, session.sample_rate, max_rate_hz)
        _log_imu(rec, rr, session, t)
    return path


def _session_part(session: Session, truth: Mapping[str, Any] | None, segment: str | None):
    """The part of ``session`` to record and a lookup of its truth (``None`` without truth).

    Raises
    ------
    ConfigurationError
        ``truth`` does not have one row per row of the whole session.
    DataFormatError
        ``segment`` is not a segment of the session.
    """
    n_full = session.n_samples
    rows = None
    if segment is not None:
        rows = np.asarray(session.segments.get(segment, ()), dtype=np.int64)
        session = session.segment(segment)  # raises DataFormatError for an unknown name
    if truth is None:
        return session, None
    t_truth = np.asarray(truth.get("time", ()))
    if t_truth.ndim != 1 or t_truth.shape[0] != n_full:
        raise ConfigurationError(
            f"the truth has {t_truth.shape[0] if t_truth.ndim else 0} rows, the session "
            f"{session.path.name} {n_full}: not this session's truth"
        )
    return session, _truth_rows(truth, n_full, rows)


def _session_part_blueprint(session: Session, get, segment: str | None):
    """:func:`session_blueprint` framed on the clusters' valid positions and the units' true
    positions, with the IMU plots of the side of ``segment`` (``L_…``, ``R_…``; else all)."""
    framed = [c.position_mm[np.asarray(c.valid, bool)] / MM_PER_M for c in session.vicon.values()]
    if get is not None:
        framed += [
            p for p in (get(f"units/{limb}/position_m") for limb in session.imu) if p is not None
        ]
    side = segment.split("_")[0] + "_" if segment and segment[:2] in ("L_", "R_") else ""
    limbs = [limb for limb in session.imu if limb.startswith(side)] or list(session.imu)
    return session_blueprint(np.concatenate(framed) if framed else np.zeros((0, 3)), limbs)


def _log_clusters(rec, rr, session: Session, t: np.ndarray) -> None:
    """``world/vicon/<object>``: every Vicon cluster as a moving frame (see ``_send_pose``)."""
    for name, cluster in session.vicon.items():
        entity = f"world/vicon/{name}"
        style = rr.Points3D.from_fields(colors=[_cluster_color(name)], radii=0.012)
        rec.log(entity, style, static=True)
        _send_pose(
            rec,
            rr,
            entity,
            t,
            np.asarray(cluster.valid, dtype=bool),
            cluster.position_mm / MM_PER_M,
            cluster.q_wb,
            _VICON_AXIS_M,
        )


def _log_units(rec, rr, session: Session, get, t: np.ndarray) -> None:
    """``world/units/<limb>``: every unit's true pose, else its cluster's (a unit with neither
    is left out)."""
    for limb in session.imu:
        entity = f"world/units/{limb}"
        pos = None if get is None else get(f"units/{limb}/position_m")
        q = None if get is None else get(f"units/{limb}/q_ws")
        if pos is not None and q is not None:
            valid = np.ones(t.size, dtype=bool)
        elif limb in session.vicon:
            c = session.vicon[limb]
            valid, pos, q = np.asarray(c.valid, bool), c.position_mm / MM_PER_M, c.q_wb
        else:
            continue
        style = rr.Points3D.from_fields(colors=[(250, 200, 0)], radii=0.006)
        rec.log(entity, style, static=True)
        _send_pose(rec, rr, entity, t, valid, pos, q, _UNIT_AXIS_M)


def _log_skeleton(rec, rr, get, t: np.ndarray, fs: float, max_rate_hz: float) -> None:
    """``world/skeleton/<name>``: the polylines of ``_SKELETON`` whose points the truth
    has, at most ``max_rate_hz``."""
    step = max(1, math.ceil(fs / max_rate_hz - 1e-9))
    k = np.arange(0, t.size, step)
    for name, keys in _SKELETON.items():
        points = [_skeleton_point(get, key) for key in keys]
        if any(p is None for p in points):
            continue
        strips = np.stack([p[k] for p in points], axis=1)  # (m, points, 3)
        entity = f"world/skeleton/{name}"
        rec.log(
            entity,
            rr.LineStrips3D.from_fields(colors=[_SKELETON_COLORS[name]], radii=0.008),
            static=True,
        )
        rec.send_columns(
            entity,
            indexes=[rr.TimeColumn("time", duration=t[k])],
            columns=rr.LineStrips3D.columns(strips=strips).partition([1] * k.size),
        )


def _log_imu(rec, rr, session: Session, t: np.ndarray) -> None:
    """``imu/<limb>/<channel>``: the x, y, z series of every channel of every unit, without
    the rows the driver dropped."""
    for limb, stream in session.imu.items():
        keep = ~stream.dropped
        for channel, unit in _IMU_CHANNELS.items():
            entity = f"imu/{limb}/{channel}"
            rec.log(
                entity,
                rr.SeriesLines(
                    names=[f"{limb} {channel}_{a} ({unit})" for a in "xyz"], colors=_XYZ_COLORS
                ),
                static=True,
            )
            rec.send_columns(
                entity,
                indexes=[rr.TimeColumn("time", duration=t[keep])],
                columns=rr.Scalars.columns(scalars=getattr(stream, channel)[keep]),
            )


def save_arm_recording(
    path: str | Path,
    arms: Mapping[str, tuple[np.ndarray, np.ndarray]],
    *,
    reference: tuple[np.ndarray, np.ndarray] | None = None,
    reference_wrist: np.ndarray | None = None,
    frames: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None,
    application_id: str = "imututorial",
    recording_name: str = "arm",
    max_rate_hz: float = 25.0,
) -> Path:
    """Estimated arms beside the reference arm, shoulder at the origin, as an ``.rrd`` file.

    Parameters
    ----------
    arms
        Label → ``(elbow_mm, wrist_mm)`` (n, 3) in the reference frame (e.g. a method's
        trajectory rotated by its alignment: ``elbow @ R.T``), shoulder at the origin.
    reference
        ``(elbow_mm, wrist_mm)`` of the true arm (the twin), shoulder at the origin.
    reference_wrist
        The Vicon wrist (n, 3) mm relative to its N-pose, logged as a point when given.
    frames
        Name → ``(position_mm (n, 3), q_wxyz (n, 4), valid (n,))`` in the same frame, drawn as
        moving axes at ``world/<name>`` (e.g. ``units/L_upper_arm`` and ``vicon/L_upper_arm``
        from :func:`imututorial.pipelines.reproduce.arm_frames`): the units' frames and the Vicon
        clusters beside the arms. Names starting with ``vicon/`` get the clusters' longer axes.

    Entities: ``world/<label>/arm`` (line strip shoulder-elbow-wrist, at ``max_rate_hz``),
    ``world/<label>/wrist`` (point, every sample), ``world/reference/...`` likewise, and
    ``errors/<label>`` the wrist distance to the reference (mm) when there is one.
    """
    import rerun as rr  # lazy: see the imports at the top

    if max_rate_hz <= 0:
        raise ConfigurationError("max_rate_hz must be positive")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tracks = dict(arms)
    if reference is not None:
        tracks = {"reference": reference, **tracks}
    n = next(iter(tracks.values()))[1].shape[0]
    t = np.arange(n) * DT
    step = max(1, round(1.0 / (max_rate_hz * DT)))
    with _written(path, application_id, f"{application_id}-{recording_name}") as rec:
        framed = [np.zeros((1, 3))] + [np.concatenate(arm) / MM_PER_M for arm in tracks.values()]
        framed += [p[np.asarray(v, bool)] / MM_PER_M for p, _, v in (frames or {}).values()]
        rec.send_blueprint(
            arm_blueprint(np.concatenate(framed), errors=reference is not None), make_active=True
        )
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for label, (elbow, wrist) in tracks.items():
            if elbow.shape != (n, 3) or wrist.shape != (n, 3):
                raise ConfigurationError(f"arm {label!r}: expected two ({n}, 3) arrays")
            _log_arm(rec, rr, label, elbow, wrist, t, step)
            if reference is not None and label != "reference":
                _log_wrist_error(rec, rr, label, np.linalg.norm(wrist - reference[1], axis=1), t)
        for name, (pos_mm, q, valid) in (frames or {}).items():
            if pos_mm.shape != (n, 3) or q.shape != (n, 4) or valid.shape != (n,):
                raise ConfigurationError(f"frame {name!r}: expected ({n}, 3), ({n}, 4), ({n},)")
            _log_frame(rec, rr, name, pos_mm, q, valid, t)
        if reference_wrist is not None:
            rec.send_columns(
                "world/vicon/wrist",
                indexes=[rr.TimeColumn("time", duration=t)],
                columns=rr.Points3D.columns(positions=reference_wrist / MM_PER_M).partition(
                    [1] * n
                ),
            )
    return path


def _arm_color(label: str) -> tuple[int, int, int]:
    """The colour of a method's arm (the reference's: Vicon's)."""
    return rgb_for(label, (128, 128, 128))


def _log_arm(rec, rr, label: str, elbow, wrist, t: np.ndarray, step: int) -> None:
    """``world/<label>/arm`` (shoulder-elbow-wrist, every ``step`` rows) and
    ``world/<label>/wrist`` (every row); positions in mm, shoulder at the origin."""
    color = _arm_color(label)
    n = t.size
    e_m, w_m = elbow / MM_PER_M, wrist / MM_PER_M
    rows = np.arange(0, n, step)
    strips = [np.stack([np.zeros(3), e_m[k], w_m[k]]) for k in rows]
    rec.send_columns(
        f"world/{label}/arm",
        indexes=[rr.TimeColumn("time", duration=t[rows])],
        columns=rr.LineStrips3D.columns(strips=strips).partition([1] * rows.size),
    )
    rec.log(f"world/{label}/arm", rr.LineStrips3D.from_fields(colors=[color]), static=True)
    rec.send_columns(
        f"world/{label}/wrist",
        indexes=[rr.TimeColumn("time", duration=t)],
        columns=rr.Points3D.columns(positions=w_m).partition([1] * n),
    )
    rec.log(
        f"world/{label}/wrist",
        rr.Points3D.from_fields(colors=[color], radii=0.01),
        static=True,
    )


def _log_wrist_error(rec, rr, label: str, err: np.ndarray, t: np.ndarray) -> None:
    """``errors/<label>``: the wrist's distance to the reference (mm), every row."""
    rec.log(
        f"errors/{label}", rr.SeriesLines(colors=[_arm_color(label)], names=[label]), static=True
    )
    rec.send_columns(
        f"errors/{label}",
        indexes=[rr.TimeColumn("time", duration=t)],
        columns=rr.Scalars.columns(scalars=err),
    )


def _log_frame(rec, rr, name: str, pos_mm, q, valid, t: np.ndarray) -> None:
    """``world/<name>``: a unit's frame or (``vicon/…``) a cluster's, as a moving frame."""
    vicon = name.startswith("vicon/")
    entity = f"world/{name}"
    color = _cluster_color(name.split("/")[-1]) if vicon else (250, 200, 0)
    style = rr.Points3D.from_fields(colors=[color], radii=0.012 if vicon else 0.006)
    rec.log(entity, style, static=True)
    axis = _VICON_AXIS_M if vicon else _UNIT_AXIS_M
    _send_pose(rec, rr, entity, t, np.asarray(valid, bool), pos_mm / MM_PER_M, q, axis)


def save_chain_recording(
    path: str | Path,
    time: np.ndarray,
    orientations: Mapping[str, np.ndarray],
    *,
    joints: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
    reference: Mapping[str, np.ndarray] | None = None,
    errors_deg: Mapping[str, np.ndarray] | None = None,
    application_id: str = "imututorial",
    recording_name: str = "track",
    max_rate_hz: float = 25.0,
) -> Path:
    """A tracked chain (``imututorial track``) as an ``.rrd`` file, written atomically.

    Parameters
    ----------
    time : (n,) s
    orientations
        Segment → (n, 4) estimated orientation, unit → world (w, x, y, z).
    joints
        Segment → ``(proximal, distal)`` joint positions (n, 3) in m, where the chain gives
        lengths; segments without are drawn at the origin.
    reference
        Segment → (n, 4) reference orientation (NaN rows: none), drawn beside the estimate.
    errors_deg
        Segment → (n,) total orientation error (deg), logged as a scalar series.

    Entities: ``world/<segment>/estimate`` (a moving frame at the proximal joint, at
    ``max_rate_hz``), ``world/<segment>/link`` (line proximal → distal), ``world/<segment>/
    reference`` and ``errors/<segment>``.
    """
    import rerun as rr  # lazy: see the imports at the top

    if max_rate_hz <= 0:
        raise ConfigurationError("max_rate_hz must be positive")
    t = np.asarray(time, dtype=float)
    n = t.size
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    dt = float(np.median(np.diff(t))) if n > 1 else 1.0
    step = max(1, round(1.0 / (max_rate_hz * dt)))
    rows = np.arange(0, n, step)
    tr = t[rows] - t[0]
    joints = dict(joints or {})
    with _written(path, application_id, f"{application_id}-{recording_name}") as rec:
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for k, (seg, q) in enumerate(orientations.items()):
            q = np.asarray(q, dtype=float)
            if q.shape != (n, 4):
                raise ConfigurationError(f"orientation of {seg!r}: expected ({n}, 4)")
            prox = joints[seg][0] if seg in joints else np.zeros((n, 3))
            valid = np.ones(rows.size, dtype=bool)
            _send_pose(rec, rr, f"world/{seg}/estimate", tr, valid, prox[rows], q[rows], 0.1)
            if seg in joints:
                strips = [np.stack([joints[seg][0][i], joints[seg][1][i]]) for i in rows]
                rec.send_columns(
                    f"world/{seg}/link",
                    indexes=[rr.TimeColumn("time", duration=tr)],
                    columns=rr.LineStrips3D.columns(strips=strips).partition([1] * rows.size),
                )
                color = tuple(int(c) for c in _PALETTE[k % len(_PALETTE)])
                rec.log(
                    f"world/{seg}/link", rr.LineStrips3D.from_fields(colors=[color]), static=True
                )
            if reference is not None and seg in reference:
                qr = np.asarray(reference[seg], dtype=float)[rows]
                ok = np.isfinite(qr).all(axis=1)
                qr = np.where(ok[:, None], qr, [1.0, 0.0, 0.0, 0.0])
                _send_pose(rec, rr, f"world/{seg}/reference", tr, ok, prox[rows], qr, 0.05)
            if errors_deg is not None and seg in errors_deg:
                e = np.asarray(errors_deg[seg], dtype=float)
                ok = np.isfinite(e)
                rec.send_columns(
                    f"errors/{seg}",
                    indexes=[rr.TimeColumn("time", duration=t[ok] - t[0])],
                    columns=rr.Scalars.columns(scalars=e[ok]),
                )
    return path


#: Colours of the chain's links (tab10).
_PALETTE = np.array([[int(c[i : i + 2], 16) for i in (1, 3, 5)] for c in CATEGORICAL])


# ---------------------------------------------------------------- viewer in the book
#: The click handler of the embedded viewers (defined once per page, see :func:`viewer`).
_VIEWER_SCRIPT = """<script>
(function () {
  if (window.imututorialRerunViewer) return;
  window.imututorialRerunViewer = function (button) {
    const box = button.closest(".imututorial-rerun");
    const note = box.querySelector(".imututorial-rerun-note");
    if (location.protocol !== "http:" && location.protocol !== "https:") {
      note.textContent = "The viewer needs the book served over HTTP, e.g. " +
        "python -m http.server --directory _build/html, then open http://127.0.0.1:8000/.";
      return;
    }
    const root = new URL(document.documentElement.dataset.content_root || box.dataset.root,
                         location.href);
    const rrd = new URL(box.dataset.rrd, root).href;
    const src = new URL("_rerun/index.html", root);
    src.search = "?persist=0&hide_welcome_screen&url=" + encodeURIComponent(rrd);
    const frame = document.createElement("iframe");
    frame.className = "imututorial-rerun-frame";
    frame.title = "rerun viewer: " + box.dataset.rrd;
    frame.src = src.href;
    frame.style.width = "100%";
    frame.style.height = box.dataset.height + "px";
    frame.style.border = "1px solid #ccc";
    frame.setAttribute("allow", "fullscreen");
    button.replaceWith(frame);
    note.textContent = "rerun's web viewer, served with this book; it draws after a few " +
      "seconds (longer without a graphics card). Drag to rotate, scroll to zoom, " +
      "double-click to frame everything.";
  };
})();
</script>"""


class RecordingViewer:
    """A click-to-load rerun viewer of one recording, for a page of the built book.

    Displayed in a notebook output it is HTML: a button that, when clicked, replaces itself
    with an ``<iframe>`` of rerun's web viewer (``_rerun/index.html`` at the root of the built
    book, see :mod:`imututorial.booktools.viewer`) opened on the recording with
    ``?url=<absolute URL of the .rrd>`` (computed in the browser from the page's address: a
    relative ``url`` leaves the viewer on its welcome page). Nothing is loaded until the click.

    Parameters
    ----------
    rrd
        The recording; it is published at the root of the HTML output by the book's
        ``html_extra_path`` (``book/_generated``), so only its file name is used.
    root
        The site root relative to the page, used when the page does not say it
        (Sphinx's ``data-content_root``); chapters are in ``book/``, hence ``".."``.
    height
        Height of the viewer in CSS pixels.
    """

    def __init__(self, rrd: str | Path, *, root: str = "..", height: int = 560):
        self.rrd = Path(rrd)
        if not self.rrd.is_file():
            raise DataNotFoundError(f"{self.rrd}: no such recording (save it first)")
        if self.rrd.suffix != ".rrd":
            raise ConfigurationError(f"{self.rrd}: expected a rerun recording (.rrd)")
        if not (isinstance(height, int) and 200 <= height <= 2000):
            raise ConfigurationError(f"height must be an integer 200..2000 px, got {height!r}")
        self.root = root.rstrip("/") + "/"
        self.height = height

    def __repr__(self) -> str:
        return (
            f"rerun recording {self.rrd.name}: in the built book a viewer; here, open it with "
            f"`imututorial view {self.rrd}`"
        )

    def _repr_html_(self) -> str:
        name = html.escape(self.rrd.name, quote=True)
        return (
            f'<div class="imututorial-rerun" data-rrd="{name}" '
            f'data-root="{html.escape(self.root, quote=True)}" data-height="{self.height}">'
            '<button type="button" class="imututorial-rerun-load" '
            'onclick="window.imututorialRerunViewer(this)">'
            f"Show {name} in the 3-D viewer</button> "
            '<span class="imututorial-rerun-note">(loads rerun&#39;s web viewer from this book; '
            "nothing is fetched from elsewhere)</span></div>" + _VIEWER_SCRIPT
        )


def viewer(rrd: str | Path, *, root: str = "..", height: int = 560) -> RecordingViewer:
    """Embed the recording ``rrd`` in the page: a click-to-load rerun viewer.

    The only function a chapter calls to show its recording; see :class:`RecordingViewer`.

    Raises
    ------
    DataNotFoundError
        ``rrd`` does not exist.
    ConfigurationError
        ``rrd`` is not an ``.rrd`` file or ``height`` is out of range.
    """
    return RecordingViewer(rrd, root=root, height=height)
