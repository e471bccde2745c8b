"""The subject's true geometry, read from a twin truth mapping, for the ``oracle`` presets.

The only way truth reaches a method: ``m4_chain_ekf.Params.oracle(truth)`` and
``m5_dh_ukf.Params.oracle(truth)`` take the flat mapping of a twin truth file (what
:func:`imututorial.twin.read_truth` returns and
:attr:`imututorial.io.recording.DataSet.truth` holds: ``"group/name" -> array``) and replace
the nominal geometry of
:mod:`imututorial.methods.nominal` by the subject's. This module reads data; it does not
import the twin. The oracle shows what a perfect model buys; the honest results are the
defaults.

The segment lengths are not parameters but part of the calibration
(:class:`~imututorial.arm.ArmCalibration`, the user's tape-measured lengths):
:func:`imututorial.pipelines.reproduce.reproduce` gives the methods that run the ``oracle`` preset a
calibration with the true lengths (``TruthGeometry.la``, ``TruthGeometry.lf``,
:func:`imututorial.pipelines.reproduce.oracle_lengths`), so that the true fractions of
``TruthGeometry.fraction`` multiply the true lengths.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from imututorial.errors import ConfigurationError
from imututorial.rotations import quaternion as quat

__all__ = ["TruthGeometry", "truth_geometry"]

#: The twin's unit names of an arm's segments (the real sessions' limb names).
_UNITS = {"shoulder": "{s}_Shoulder", "upper_arm": "{s}_upper_arm", "forearm": "{s}_lower_arm"}


@dataclass(frozen=True)
class TruthGeometry:
    """One arm's true geometry (SI units; trunk = segment frame at rest, x forward, y left,
    z up; lateral quantities signed for the left arm, i.e. mirrored for the right).

    Attributes
    ----------
    la, lf
        True segment lengths (m).
    fraction, skin_m
        Per unit (``"shoulder"``, ``"upper_arm"``, ``"forearm"``; the shoulder only when the
        truth has it): the unit's position along its link (fraction from the proximal joint)
        and its distance from the link's axis (m).
    clavicle_m
        Sternoclavicular joint → shoulder joint centre, trunk frame at rest (m).
    rhythm
        ``(k_e1, k_e2, k_r1, k_r2)``: least-squares fit of the true girdle elevation and
        retraction on the shoulder flexion and abduction over the session.
    camera_m
        The head camera relative to the shoulder joint centre in the trunk frame at the first
        sample (m), or None without a camera in the truth.
    """

    la: float
    lf: float
    fraction: dict[str, float]
    skin_m: dict[str, float]
    clavicle_m: tuple[float, float, float]
    rhythm: tuple[float, float, float, float]
    camera_m: tuple[float, float, float] | None


def _get(truth: Mapping, key: str) -> np.ndarray:
    if key not in truth:
        raise ConfigurationError(
            f"oracle preset: the truth mapping has no {key!r} (a twin truth file of the "
            "analysis session is needed: imututorial.io.recording.DataSet.truth)"
        )
    return np.asarray(truth[key], dtype=float)


def _R(truth: Mapping, segment: str, i: int = 0) -> np.ndarray:
    return quat.matrix_from_quat(_get(truth, f"segments/{segment}/q_wb")[i])


def truth_geometry(truth: Mapping, side: str = "L") -> TruthGeometry:
    """The arm's true geometry from a twin truth mapping (see :class:`TruthGeometry`)."""
    if side not in ("L", "R"):
        raise ConfigurationError(f"side must be 'L' or 'R', got {side!r}")
    s = 1.0 if side == "L" else -1.0
    mirror = np.array([1.0, s, 1.0])
    sh = _get(truth, f"points/{side}_shoulder_m")[0]
    el = _get(truth, f"points/{side}_elbow_m")[0]
    wr = _get(truth, f"points/{side}_wrist_m")[0]
    la, lf = float(np.linalg.norm(el - sh)), float(np.linalg.norm(wr - el))
    # sternoclavicular joint → shoulder centre, in the clavicle frame (= trunk at rest)
    sc = _get(truth, f"segments/{side}_clavicle/origin_m")[0]
    c = _R(truth, f"{side}_clavicle").T @ (sh - sc) * mirror
    fraction, skin = {}, {}
    for seg, pattern in _UNITS.items():
        key = f"units/{pattern.format(s=side)}/position_in_segment_m"
        if key not in truth:
            continue
        p = _get(truth, key) * mirror
        if seg == "shoulder":
            f = float(p @ c / (c @ c))
            fraction[seg], skin[seg] = f, float(np.linalg.norm(p - f * c))
        else:
            length = la if seg == "upper_arm" else lf
            fraction[seg], skin[seg] = float(-p[2] / length), float(np.hypot(p[0], p[1]))
    if "upper_arm" not in fraction or "forearm" not in fraction:
        raise ConfigurationError("oracle preset: the truth has no arm-unit positions")
    # the girdle's coupling to the humerus, fitted over the session
    A = np.column_stack(
        [_get(truth, f"joints/{side}_shoulder_{d}") for d in ("flexion", "abduction")]
    )
    rhythm = []
    for d in ("sc_elevation", "sc_retraction"):
        key = f"joints/{side}_{d}"
        y = _get(truth, key) if key in truth else np.zeros(A.shape[0])
        if np.ptp(A, axis=0).min() > 1e-6:
            k = np.linalg.lstsq(A, y, rcond=None)[0]
        else:  # one of the two angles never moves: fit the other alone
            j = int(np.argmax(np.ptp(A, axis=0)))
            k = np.zeros(2)
            if np.ptp(A[:, j]) > 1e-6:
                k[j] = float(A[:, j] @ y / (A[:, j] @ A[:, j]))
        rhythm += [float(k[0]), float(k[1])]
    cam = None
    if "camera/position_in_head_m" in truth:
        head = _get(truth, "segments/head/origin_m")[0] + _R(truth, "head") @ _get(
            truth, "camera/position_in_head_m"
        )
        d = _R(truth, "trunk").T @ (head - sh) * mirror
        cam = (float(d[0]), float(d[1]), float(d[2]))
    return TruthGeometry(
        la,
        lf,
        fraction,
        skin,
        (float(c[0]), float(c[1]), float(c[2])),
        (rhythm[0], rhythm[1], rhythm[2], rhythm[3]),
        cam,
    )
