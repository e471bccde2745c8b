"""The paper's performance indices (Sec. 4.1.2, Eqs. 28-29) and the cycles of Table 2.

For an aligned estimate ``z_k`` and the reference ``v_k`` (k over the evaluated samples):

* ``e_k = ‖v_k − z_k‖`` — 3-D Euclidean error;
* **E** = mean of ``e_k`` (Eq. 28; mm in the paper);
* **C** (Eq. 29) = mean over the axes x, y, z of the Pearson correlation between the
  reference and the estimate coordinate on that axis (in the reference frame).

Cycles follow the authors' ``compute_err.m`` exactly: the rest moments ``npidxs`` (MATLAB
1-based sample numbers) are shifted by ``−compidxs(1)`` and clipped to ≥ 1, giving 1-based
indices into the *trimmed* series (samples ``compidxs``); period ``i`` covers trimmed indices
``[p_i, p_{i+1}]`` inclusive, so neighbouring periods share their boundary sample. Because the
trimmed series starts at sample ``compidxs(1)``, trimmed index ``k`` is sample ``k + compidxs(1)
− 1``: the boundaries land one sample before the rest moments they were meant to mark. We keep
this to reproduce the published numbers. Period 0 (static start and the first movement) is
not reported: the paper's cycles 1-9 are periods 1-9.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import pandas as pd

from imututorial.errors import ConfigurationError

__all__ = [
    "Evaluation",
    "correlation_per_axis",
    "cycle_windows",
    "evaluate",
    "mean_correlation",
    "position_errors",
]


def _pair(reference: np.ndarray, estimate: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(reference, dtype=float)
    z = np.asarray(estimate, dtype=float)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape != z.shape:
        raise ConfigurationError(
            f"reference {v.shape} and estimate {z.shape} must both be (n, 3) arrays"
        )
    if not (np.isfinite(v).all() and np.isfinite(z).all()):
        raise ConfigurationError("reference or estimate contains NaN or Inf")
    return v, z


def position_errors(reference: np.ndarray, estimate: np.ndarray) -> np.ndarray:
    """``e_k = ‖v_k − z_k‖`` for (n, 3) reference and aligned estimate."""
    v, z = _pair(reference, estimate)
    return np.linalg.norm(v - z, axis=1)


def correlation_per_axis(
    reference: np.ndarray, estimate: np.ndarray, *, constant: str = "raise"
) -> np.ndarray:
    """Pearson correlation of reference and estimate on each axis, shape (3,).

    A coordinate that is constant over the samples has no correlation: ``constant="raise"``
    raises ``ConfigurationError``; ``constant="nan"`` returns NaN for that axis (used for the
    periods of noise-free simulated runs, whose static start is exactly constant).
    """
    v, z = _pair(reference, estimate)
    if v.shape[0] < 2:
        raise ConfigurationError("a correlation needs at least two samples")
    dv = v - v.mean(axis=0)
    dz = z - z.mean(axis=0)
    den = np.sqrt((dv**2).sum(axis=0) * (dz**2).sum(axis=0))
    flat = den <= 1e-12 * max(1.0, float(np.abs(v).max()) * float(np.abs(z).max()))
    if np.any(flat):
        if constant == "raise":
            raise ConfigurationError("a coordinate is constant: its correlation is undefined")
        out = np.full(3, np.nan)
        out[~flat] = (dv * dz).sum(axis=0)[~flat] / den[~flat]
        return out
    return (dv * dz).sum(axis=0) / den


def mean_correlation(reference: np.ndarray, estimate: np.ndarray) -> float:
    """The paper's C: mean of the three per-axis correlations."""
    return float(correlation_per_axis(reference, estimate).mean())


def _mean_defined(r: np.ndarray) -> float:
    """Mean of the defined per-axis correlations; NaN when no axis moves."""
    ok = np.isfinite(r)
    return float(r[ok].mean()) if ok.any() else float("nan")


def cycle_windows(npidxs: np.ndarray | tuple[int, ...], first_sample: int) -> list[np.ndarray]:
    """0-based index arrays into the trimmed series, one per period (authors' exact rule).

    Parameters
    ----------
    npidxs
        Rest moments, MATLAB 1-based sample numbers of the run (``RunProtocol.npidxs``).
    first_sample
        ``compidxs(1)``: MATLAB 1-based sample number of the first evaluated sample.
    """
    p = np.maximum(np.asarray(npidxs, dtype=int) - int(first_sample), 1)
    if np.any(np.diff(p) < 0):
        raise ConfigurationError(f"rest moments must be non-decreasing, got {list(npidxs)}")
    return [np.arange(a - 1, b) for a, b in itertools.pairwise(p)]


@dataclass(frozen=True)
class Evaluation:
    """E and C of one aligned estimate, overall and per period.

    Attributes
    ----------
    errors : (K,)
        ``e_k`` over the evaluated samples.
    E, C
        Whole-trial indices (Table 1).
    correlation_axes : (3,)
        Per-axis correlations behind C.
    periods
        One row per period (``period`` 0..): ``start``/``stop`` (0-based trimmed, inclusive),
        ``n``, ``E``, ``C``, ``C_x``, ``C_y``, ``C_z``, ``median``, ``std``. In a period where
        a coordinate does not move at all (only in noise-free simulations) its correlation is
        NaN and ``C`` averages the other axes (NaN if none moves).
    """

    errors: np.ndarray
    E: float
    C: float
    correlation_axes: np.ndarray
    periods: pd.DataFrame


def evaluate(
    reference: np.ndarray,
    estimate: np.ndarray,
    *,
    samples: np.ndarray | slice | None = None,
    npidxs: np.ndarray | tuple[int, ...] | None = None,
    first_sample: int | None = None,
) -> Evaluation:
    """E, C and per-period values of an aligned estimate against the reference.

    Parameters
    ----------
    reference, estimate : (n, 3)
        The reference and the aligned estimate, same origin and frame.
    samples
        0-based samples to evaluate (the authors' ``compidxs``); default all.
    npidxs, first_sample
        Rest moments and the 1-based number of the first evaluated sample, for the periods
        (see :func:`cycle_windows`). Without them ``periods`` is empty.
    """
    v, z = _pair(reference, estimate)
    sel = slice(None) if samples is None else samples
    v, z = v[sel], z[sel]
    e = position_errors(v, z)
    r = correlation_per_axis(v, z)
    rows = []
    if npidxs is not None:
        if first_sample is None:
            raise ConfigurationError("npidxs needs first_sample (compidxs(1), 1-based)")
        for i, w in enumerate(cycle_windows(npidxs, first_sample)):
            if w.size == 0 or w[-1] >= e.size:
                raise ConfigurationError(
                    f"period {i} ({w[0] if w.size else '?'}..) lies outside the {e.size} samples"
                )
            ri = correlation_per_axis(v[w], z[w], constant="nan")
            rows.append(
                {
                    "period": i,
                    "start": int(w[0]),
                    "stop": int(w[-1]),
                    "n": int(w.size),
                    "E": float(e[w].mean()),
                    "C": _mean_defined(ri),
                    "C_x": float(ri[0]),
                    "C_y": float(ri[1]),
                    "C_z": float(ri[2]),
                    "median": float(np.median(e[w])),
                    "std": float(e[w].std(ddof=1)),
                }
            )
    return Evaluation(
        errors=e,
        E=float(e.mean()),
        C=float(r.mean()),
        correlation_axes=r,
        periods=pd.DataFrame(rows),
    )
