"""Checks for the exercises of the Conventions chapter."""

from __future__ import annotations

import numpy as np

from imututorial.exercises.base import Answers, Feedback, Wrong, register
from imututorial.rotations import quaternion

__all__ = ["check_quaternion_rotation_z90"]


def _z90() -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("z", 90, degrees=True).as_quat(scalar_first=True)


def _z90_answers():
    q = _z90()
    turned = quaternion.rotate(q, np.array([1.0, 0.0, 0.0]))
    minus = q * np.array([1.0, 0.0, 0.0, -1.0])  # 90° about −z
    return Answers(
        right=(q, turned),
        wrong={
            "scalar last": Wrong("scalar-LAST", (np.roll(q, -1),)),
            "identity": Wrong("rotates by", (quaternion.identity(),)),
            "not normalised": Wrong("unit norm", (q * 2.0,)),
            "the other way": Wrong("rotates by", (minus,)),
            "rotated the other way": Wrong("direction", (q, quaternion.rotate(minus, [1.0, 0, 0]))),
            "three numbers": Wrong("4 components", (q[1:],)),
        },
        expected=(*q, *turned),
    )


@register(answers=_z90_answers)
def check_quaternion_rotation_z90(q, rotated=None) -> Feedback:
    """Conventions, exercise 1: the rotation of 90° about z as (w, x, y, z), and what it does
    to (1, 0, 0).

    Parameters
    ----------
    q
        Your quaternion, scalar first.
    rotated
        Optional: your result of rotating (1, 0, 0) with it.
    """
    expected = _z90()
    q = np.asarray(q, dtype=float)
    if q.shape != (4,):
        return Feedback(False, f"a quaternion has 4 components (w, x, y, z), got shape {q.shape}")
    if abs(np.linalg.norm(q) - 1) > 1e-3:
        return Feedback(
            False, f"a rotation quaternion has unit norm; yours has {np.linalg.norm(q):.4f}"
        )
    if np.allclose(q, np.roll(expected, -1), atol=1e-3) or np.allclose(
        q, -np.roll(expected, -1), atol=1e-3
    ):
        return Feedback(
            False,
            "that is the scalar-LAST order (x, y, z, w) of SciPy's default; "
            "imututorial puts w first",
        )
    if not (np.allclose(q, expected, atol=1e-3) or np.allclose(q, -expected, atol=1e-3)):
        angle = np.degrees(2 * np.arccos(np.clip(abs(q[0]), 0, 1)))
        axis = q[1:] * np.sign(q[0] or 1.0) / (np.linalg.norm(q[1:]) or 1.0)
        return Feedback(
            False,
            f"this quaternion rotates by {angle:.0f}° about "
            f"{np.round(axis, 2)}, not 90° about z (mind the sign of the axis)",
        )
    if rotated is not None:
        want = quaternion.rotate(expected, np.array([1.0, 0.0, 0.0]))
        if not np.allclose(np.asarray(rotated, dtype=float), want, atol=1e-3):
            return Feedback(
                False,
                "the quaternion is right, but your vector is not (1, 0, 0) rotated by it: "
                "check the direction of the rotation",
            )
    return Feedback(True, "Right: (cos 45°, 0, 0, sin 45°); it turns x into y.")
