"""Spatial alignment of an estimated trajectory with the optical reference (paper Sec. 4.1.1,
Eqs. 23-27).

The estimate lives in the method's own frame, the reference in the Vicon frame. As in the
paper, both are first translated so that their N-pose positions are the origin (the subject
stands in N-pose at the start of the run), then the estimate is rotated about that common origin
by the rotation that best matches the reference in the least-squares sense,

    R* = argmin_R  Σ_k ‖x_k − R y_k‖²,

over the fit samples. The minimiser is closed form (Kabsch/Umeyama without centring: the
origins already coincide): with the SVD ``Σ y_k x_kᵀ = U S Vᵀ`` the best proper rotation is
``V diag(1, 1, det(V Uᵀ)) Uᵀ`` and the best improper one (a rotation followed by a reflection)
flips the sign of the last singular direction instead.

The authors' MATLAB (``opt_or.m``) allowed an improper matrix, because their methods 1-3 build
point-reflected arms (link vectors along the accelerometer, i.e. upwards), and kept whichever of
the two fits had the smaller residual over the whole run. ``mode="best"`` reproduces that choice;
``"proper"`` and ``"improper"`` force one of them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from imututorial.errors import ConfigurationError

__all__ = ["Alignment", "align", "best_rotation"]

Mode = Literal["best", "proper", "improper"]


def _check_xyz(name: str, a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ConfigurationError(f"{name}: expected an (n, 3) array, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ConfigurationError(f"{name}: contains NaN or Inf")
    return a


def best_rotation(
    estimate: np.ndarray, reference: np.ndarray, *, proper: bool = True
) -> np.ndarray:
    """The orthogonal matrix ``R`` (det ±1) minimising ``Σ‖reference_k − R estimate_k‖²``.

    Parameters
    ----------
    estimate, reference : (n, 3)
        Corresponding points, both already expressed relative to the same origin.
    proper
        ``True``: a rotation (det = +1); ``False``: an improper matrix (det = −1).
    """
    y = _check_xyz("estimate", estimate)
    x = _check_xyz("reference", reference)
    if y.shape != x.shape:
        raise ConfigurationError(f"estimate {y.shape} and reference {x.shape} differ in shape")
    u, _, vt = np.linalg.svd(y.T @ x)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    target = 1.0 if proper else -1.0
    return vt.T @ np.diag([1.0, 1.0, d * target]) @ u.T


@dataclass(frozen=True)
class Alignment:
    """A fitted alignment: ``aligned = (estimate − estimate_origin) @ rotation.T``.

    Attributes
    ----------
    rotation : (3, 3)
        Maps the translated estimate into the (translated) reference frame.
    estimate_origin, reference_origin : (3,)
        Means of estimate and reference over their N-pose windows (same unit as the input).
    proper
        ``False`` when the fit chose an improper matrix (a reflection).
    residual_rms
        √(Σ‖x − R y‖²) over all samples of the run (the authors' ``eRot``/``eExp``), for
        the chosen matrix and the rejected one.
    """

    rotation: np.ndarray
    estimate_origin: np.ndarray
    reference_origin: np.ndarray
    proper: bool
    residual_rms: float
    rejected_residual_rms: float | None

    def apply(self, estimate: np.ndarray) -> np.ndarray:
        """Estimate points (n, 3) expressed relative to the reference N-pose origin."""
        return (_check_xyz("estimate", estimate) - self.estimate_origin) @ self.rotation.T

    def reference(self, reference: np.ndarray) -> np.ndarray:
        """Reference points (n, 3) relative to the reference N-pose origin."""
        return _check_xyz("reference", reference) - self.reference_origin


def align(
    estimate: np.ndarray,
    reference: np.ndarray,
    *,
    estimate_npose: np.ndarray | slice,
    reference_npose: np.ndarray | slice,
    fit: np.ndarray | slice | None = None,
    mode: Mode = "best",
) -> Alignment:
    """Align an estimated trajectory with the reference (paper Sec. 4.1.1).

    Parameters
    ----------
    estimate, reference : (n, 3)
        Same samples, any common length unit (mm for the paper's tables).
    estimate_npose, reference_npose
        0-based samples (index array or slice) whose mean is the N-pose origin of each.
    fit
        0-based samples used to fit the rotation (default: all).
    mode
        ``"best"`` (the authors' choice between proper and improper, by the residual over all
        samples), ``"proper"`` or ``"improper"``.
    """
    if mode not in ("best", "proper", "improper"):
        raise ConfigurationError(f"mode must be 'best', 'proper' or 'improper', not {mode!r}")
    y_all = _check_xyz("estimate", estimate)
    x_all = _check_xyz("reference", reference)
    if y_all.shape != x_all.shape:
        raise ConfigurationError(
            f"estimate {y_all.shape} and reference {x_all.shape} differ in shape"
        )
    y0 = y_all[estimate_npose].mean(axis=0)
    x0 = x_all[reference_npose].mean(axis=0)
    y = y_all - y0
    x = x_all - x0
    sel = slice(None) if fit is None else fit

    def rms(r: np.ndarray) -> float:
        return float(np.sqrt(np.sum((x - y @ r.T) ** 2)))

    candidates = {}
    for proper in (True, False):
        if mode == "best" or (mode == "proper") == proper:
            r = best_rotation(y[sel], x[sel], proper=proper)
            candidates[proper] = (rms(r), r)
    chosen = min(candidates, key=lambda k: candidates[k][0])
    others = [v[0] for k, v in candidates.items() if k != chosen]
    return Alignment(
        rotation=candidates[chosen][1],
        estimate_origin=y0,
        reference_origin=x0,
        proper=chosen,
        residual_rms=candidates[chosen][0],
        rejected_residual_rms=others[0] if others else None,
    )
