"""Checks for the exercises of the chapter *Tracking your own recordings*.

The input is public: :func:`imututorial.twin.three_segment.readings` (the three-segment chain
with a moving root, written by the twin's exact kinematics). The expected axis comes from the
chain's true unit placement (:func:`imututorial.twin.three_segment.placement`): the truth only
scores the answer.
"""

from __future__ import annotations

import numpy as np

from imututorial import quaternion as quat
from imututorial.exercises.base import Feedback, register
from imututorial.twin import three_segment

__all__ = ["check_own_hinge_axis"]

#: Tolerance of :func:`check_own_hinge_axis`, degrees.
AXIS_TOLERANCE_DEG = 1.0


def _true_hinge_axis_in_mid_unit() -> np.ndarray:
    """The mid segment's hinge axis (segment z) in the mid unit's sensor frame."""
    M = quat.matrix_from_quat(np.asarray(three_segment.placement("mid")[0]))
    return M.T @ np.array([0.0, 0.0, 1.0])


@register
def check_own_hinge_axis(axis) -> Feedback:
    """*Tracking your own recordings*, exercise 1: the hinge axis in the mid unit's frame.

    ``axis``: (3,) the axis ``j2`` that :func:`imututorial.calibration.hinge_axes` finds from
    the gyroscopes (and accelerometers) of the base and mid units of
    ``three_segment.readings(seconds=20.0, seed=1)``; any length, either sign.
    """
    try:
        a = np.asarray(axis, dtype=float).ravel()
    except (TypeError, ValueError):
        return Feedback(False, f"the axis: expected three numbers, got {axis!r}")
    if a.shape != (3,):
        return Feedback(False, f"the axis: expected three numbers, got shape {a.shape}")
    if not np.all(np.isfinite(a)) or np.linalg.norm(a) == 0:
        return Feedback(False, "the axis is zero, NaN or Inf")
    a = a / np.linalg.norm(a)
    true = _true_hinge_axis_in_mid_unit()
    cos = float(a @ true)
    err = float(np.degrees(np.arccos(np.clip(abs(cos), -1.0, 1.0))))
    if err > AXIS_TOLERANCE_DEG:
        return Feedback(
            False,
            f"the axis is {err:.1f}° from the hinge (tolerance {AXIS_TOLERANCE_DEG:g}°): did you "
            "pass the base unit's gyroscope first and the mid unit's second, in rad/s, from "
            "seed 1? The answer is j2, the axis in the child's (mid) frame.",
        )
    sign = "the same sign as" if cos > 0 else "the opposite sign of"
    return Feedback(
        True,
        f"Right: {err:.2f}° from the true hinge axis, with {sign} the segment's z axis "
        "(the sign of an axis from the gyroscopes alone is a convention).",
    )
