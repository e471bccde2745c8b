"""The calibration :func:`reproduce` gives a run's methods: the arm's units (and the optional
ones the session has), the N/T-pose convention it is read with, and the head camera's."""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from imututorial.calibration import (
    NPOSE_CONVENTIONS,
    calibrate_arm,
    npose_heading_difference,
    segment_units,
)
from imututorial.calibration.camera import (
    camera_calibration,
    camera_calibration_from_truth,
    camera_for_run,
)
from imututorial.errors import ConfigurationError, FallbackWarning
from imututorial.io.paper import RunProtocol
from imututorial.io.recording import DataSet
from imututorial.pipelines.protocol import authors_sessions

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

        return camera_for_run(
            self.analysis,
            dataset.analysis.segments[run],
            side,
            self.calibration,
            npose_camera=self.calibration_session,
            npose_rows=dataset.calibration.segments.get("N"),
        )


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
