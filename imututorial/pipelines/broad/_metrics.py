"""BROAD's prescribed errors: per sample (total, heading, inclination) and per trial (RMSE)."""

from __future__ import annotations

import math
from typing import Final

import numpy as np

from imututorial.rotations import quaternion as quat

from ._reader import BroadTrial

_ERROR_COLUMNS: Final[tuple[str, ...]] = ("total_deg", "heading_deg", "inclination_deg")


def _unit_rows(q: np.ndarray, what: str) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != 4:
        raise ValueError(f"{what}: expected shape (n, 4), got {q.shape}")
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    if (norm == 0).any():
        raise ValueError(f"{what}: contains zero quaternions")
    return q / norm  # NaN rows stay NaN (no warning: nan/nan is quiet)


def orientation_errors(
    q_est: np.ndarray, q_opt: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-sample total, heading and inclination errors (rad), as BROAD prescribes.

    ``q_err = q_est ⊗ q_opt⁻¹`` (earth frame; both ``(n, 4)`` wxyz, normalised here);
    ``total = 2 acos|w|``, ``heading = 2 atan|z/w|``, ``inclination = 2 acos √(w² + z²)``.
    The heading term is evaluated as ``2 atan2(|z|, |w|)``, equal to the formula for every
    ``w ≠ 0`` and defined (π for z ≠ 0, 0 for z = 0) where it divides by zero. Rows where either
    input is NaN give NaN in all three.
    """
    q_est = _unit_rows(q_est, "q_est")
    q_opt = _unit_rows(q_opt, "q_opt")
    if q_est.shape != q_opt.shape:
        raise ValueError(f"q_est {q_est.shape} and q_opt {q_opt.shape} differ in shape")
    e = quat.multiply(q_est, quat.conjugate(q_opt))
    w = np.abs(e[:, 0])
    z = np.abs(e[:, 3])
    total = 2.0 * np.arccos(np.clip(w, 0.0, 1.0))
    heading = 2.0 * np.arctan2(z, w)
    inclination = 2.0 * np.arccos(np.clip(np.sqrt(w * w + z * z), 0.0, 1.0))
    return total, heading, inclination


def trial_rmse(q_est: np.ndarray, trial: BroadTrial) -> dict[str, float]:
    """RMSE in degrees over the trial's ``movement`` samples with a valid reference.

    Returns ``{"total_deg", "heading_deg", "inclination_deg", "n_scored"}``. No heading offset is
    removed. Raises ``ValueError`` if ``q_est`` does not match the trial or no sample is scored.
    """
    q_est = np.asarray(q_est, dtype=float)
    if q_est.shape != (trial.n_samples, 4):
        raise ValueError(
            f"q_est: expected shape ({trial.n_samples}, 4) for trial "
            f"{trial.name}, got {q_est.shape}"
        )
    errors = orientation_errors(q_est, trial.opt_quat)
    scored = trial.movement & np.isfinite(errors[0])
    n_scored = int(scored.sum())
    if n_scored == 0:
        raise ValueError(f"trial {trial.name}: no movement sample with a valid reference")
    out: dict[str, float] = {
        col: math.degrees(math.sqrt(float(np.mean(err[scored] ** 2))))
        for col, err in zip(_ERROR_COLUMNS, errors, strict=True)
    }
    out["n_scored"] = n_scored
    return out
