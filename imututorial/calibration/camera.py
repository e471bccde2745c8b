"""The head camera's wrist observations (method 4's visual aid, paper Eq. 19).

The real recordings have no camera stream (the authors' video log and its 2-D detector output
are not available, matlab reference §2.1); the digital twin writes one as ``q.cam`` in the
session file: ``row`` (m,) 1-based sample rows of the session, ``time`` (m,) s, and per arm
``L_wrist``/``R_wrist`` (m, 3) = ``[u, v, valid]`` pixels of the forearm unit (its marker)
seen by the camera on the head unit (``cam_imu``), and the result of the user's off-line
calibration of the camera: ``intrinsics`` (4,) ``(fx, fy, cx, cy)`` px and ``R_unit_camera``
(3, 3) camera → head-unit frame (a checkerboard and a camera-IMU calibration, with their
errors: :class:`imututorial.twin.config.CameraModel`).

:func:`read_camera` reads that struct, :func:`camera_for_run` cuts it to one run and adds what
the method needs besides the pixels (the calibration, :func:`camera_calibration`; the twin's
exact values from its truth file, :func:`camera_calibration_from_truth`, only for the
``oracle`` preset), and :func:`with_camera` puts it into an
:class:`~imututorial.methods.base.ArmInput`.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from imututorial.arm import ArmInput
from imututorial.errors import ConfigurationError, DataFormatError
from imututorial.io.matfile import load_mat
from imututorial.io.recording import Session

__all__ = [
    "camera_calibration",
    "camera_calibration_from_truth",
    "camera_for_run",
    "read_camera",
    "with_camera",
]


def read_camera(source: str | Path | Session) -> dict[str, np.ndarray] | None:
    """The ``q.cam`` struct of a session file, or ``None`` when the file has none (real data).

    Returns ``{"sample": (m,) 0-based session rows, "time": (m,) s, "L_wrist": (m, 3),
    "R_wrist": (m, 3)}`` (``[u, v, valid]``, px), and the camera calibration
    ``"intrinsics"`` (4,) and ``"R_unit_camera"`` (3, 3) when the file has it.

    Raises
    ------
    DataFormatError
        ``q.cam`` exists but a field is missing or malformed.
    """
    path = Path(source.path if isinstance(source, Session) else source)
    tree = load_mat(path)
    return camera_from_struct(tree.get("q"), path)


def camera_from_struct(q, path: str | Path) -> dict[str, np.ndarray] | None:
    """:func:`read_camera` of a session struct ``q`` already in memory (``None``: no ``cam``)."""
    path = Path(path)
    if not isinstance(q, dict) or "cam" not in q:
        return None
    cam = q["cam"]
    if not isinstance(cam, dict):
        raise DataFormatError(path, "q.cam", "not a struct")
    out: dict[str, np.ndarray] = {}
    try:
        rows = np.atleast_1d(np.asarray(cam["row"], dtype=float))
    except KeyError:
        raise DataFormatError(path, "q.cam.row", "missing") from None
    if rows.size and (np.any(rows < 1) or np.any(rows != np.round(rows))):
        raise DataFormatError(path, "q.cam.row", "expected 1-based integer sample rows")
    out["sample"] = rows.astype(int) - 1
    out["time"] = np.atleast_1d(np.asarray(cam.get("time", np.full(rows.size, np.nan)), float))
    for side in ("L", "R"):
        key = f"{side}_wrist"
        if key not in cam:
            continue
        a = np.asarray(cam[key], dtype=float).reshape(-1, 3) if rows.size else np.zeros((0, 3))
        if a.shape != (rows.size, 3):
            raise DataFormatError(path, f"q.cam.{key}", f"expected ({rows.size}, 3) [u, v, valid]")
        out[key] = a
    for key, shape in (("intrinsics", (4,)), ("R_unit_camera", (3, 3))):
        if key not in cam:
            continue
        a = np.asarray(cam[key], dtype=float)
        if a.size != int(np.prod(shape)) or not np.all(np.isfinite(a)):
            raise DataFormatError(path, f"q.cam.{key}", f"expected {shape} finite values")
        a = a.reshape(shape)
        if key == "R_unit_camera" and (
            not np.allclose(a @ a.T, np.eye(3), atol=1e-6) or np.linalg.det(a) < 0
        ):
            raise DataFormatError(path, f"q.cam.{key}", "expected a rotation matrix")
        out[key] = a
    return out


def camera_calibration(cam: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The camera calibration a user has, from a session's camera data (:func:`read_camera`):
    the intrinsics ``(fx, fy, cx, cy)`` and ``R_unit_camera`` (camera → head-unit frame), as
    an off-line checkerboard and camera-IMU calibration gave them (in the twin: the truth
    with the errors of :class:`imututorial.twin.config.CameraModel`).

    Raises
    ------
    ConfigurationError
        The camera data have no calibration (``q.cam.intrinsics``, ``q.cam.R_unit_camera``).
    """
    missing = [k for k in ("intrinsics", "R_unit_camera") if k not in cam]
    if missing:
        raise ConfigurationError(
            f"the camera data have no calibration ({', '.join('q.cam.' + k for k in missing)}"
            " missing): a session written by an older twin; write it again"
        )
    return {
        "intrinsics": np.asarray(cam["intrinsics"], float),
        "R_unit_camera": np.asarray(cam["R_unit_camera"], float),
    }


def camera_calibration_from_truth(truth: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The twin camera's exact intrinsics ``(fx, fy, cx, cy)`` and its rotation relative to the
    head unit, ``R_unit_camera`` (camera → unit frame), from the truth file: only for the
    ``oracle`` preset (a user has :func:`camera_calibration`)."""
    try:
        R_head_cam = np.asarray(truth["camera/R_head_camera"], dtype=float)
        K = np.asarray(truth["camera/intrinsics"], dtype=float)
        R_head_unit = np.asarray(truth["units/cam_imu/R_segment_sensor"], dtype=float)
    except KeyError as exc:
        raise ConfigurationError(f"the truth has no camera calibration: {exc}") from None
    return {"intrinsics": K, "R_unit_camera": R_head_unit.T @ R_head_cam}


def _observations(cam: Mapping[str, np.ndarray], side: str, rows: np.ndarray):
    key = f"{side}_wrist"
    if key not in cam:
        raise ConfigurationError(f"the camera data have no {key!r} observations")
    sample = np.asarray(cam["sample"], dtype=int)
    rows = np.asarray(rows, dtype=int)
    pos = np.full(int(max(sample.max(initial=-1), rows.max(initial=-1))) + 1, -1)
    pos[rows] = np.arange(rows.size)
    inside = (sample >= 0) & (sample < pos.size)
    k = np.flatnonzero(inside)
    k = k[pos[sample[k]] >= 0]
    obs = np.asarray(cam[key], dtype=float)[k]
    return pos[sample[k]], obs[:, :2], obs[:, 2] > 0.5


def camera_for_run(
    cam: Mapping[str, np.ndarray],
    rows: np.ndarray,
    side: str,
    calibration: Mapping[str, np.ndarray],
    *,
    npose_camera: Mapping[str, np.ndarray] | None = None,
    npose_rows: np.ndarray | None = None,
) -> Mapping[str, Any]:
    """The ``ArmInput.camera`` mapping of one run of one arm.

    Parameters
    ----------
    cam
        :func:`read_camera` of the analysis session.
    rows
        The run's 0-based session rows (``session.segments[run]``).
    side
        ``"L"`` or ``"R"``.
    calibration
        ``intrinsics`` and ``R_unit_camera`` (e.g. :func:`camera_calibration_from_truth`).
    npose_camera, npose_rows
        :func:`read_camera` of the calibration session and its N-pose rows: the N-pose
        observations calibrate the camera-to-shoulder position.

    Returns
    -------
    Mapping
        ``index`` (m,) sample index within the run (0-based, counted from the run's first
        sample), ``uv`` (m, 2), ``valid`` (m,) bool, ``intrinsics`` (4,), ``R_unit_camera``
        (3, 3), ``npose_uv`` (k, 2) (valid N-pose observations; empty without them).
    """
    idx, uv, valid = _observations(cam, side, rows)
    npose = np.zeros((0, 2))
    if npose_camera is not None and npose_rows is not None:
        _, nuv, nvalid = _observations(npose_camera, side, npose_rows)
        npose = nuv[nvalid]
    return MappingProxyType(
        {
            "index": idx,
            "uv": uv,
            "valid": valid,
            "intrinsics": np.asarray(calibration["intrinsics"], dtype=float),
            "R_unit_camera": np.asarray(calibration["R_unit_camera"], dtype=float),
            "npose_uv": npose,
        }
    )


def with_camera(arm: ArmInput, camera: Mapping[str, Any] | None) -> ArmInput:
    """``arm`` with ``camera`` observations (``None`` removes them)."""
    return ArmInput(arm.side, arm.dt, arm.segments, arm.calibration, camera)
