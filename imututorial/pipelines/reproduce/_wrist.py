"""Which estimated wrist meets the Vicon wrist: the shoulder-relative one, or the root-relative
one of a chain method when the shoulder girdle moved."""

from __future__ import annotations

import numpy as np

from imututorial.errors import ConfigurationError

# documented in the package's ``__init__``
WRISTS: tuple[str, ...] = ("shoulder-relative", "root-relative")
GIRDLE_MOVED_DEG = 5.0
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
