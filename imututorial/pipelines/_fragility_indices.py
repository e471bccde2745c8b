"""The indices of :mod:`imututorial.pipelines.fragility` for many alignments at once: E, C and
the RMS error of one estimate under a batch of alignments, from matrix products over the
samples instead of one :func:`imututorial.evaluation.metrics.evaluate` per alignment."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from imututorial.errors import ConfigurationError
from imututorial.evaluation.alignment import Alignment


def _window(lohi: tuple[int, int]) -> np.ndarray:
    return np.arange(lohi[0] - 1, lohi[1])


def _lagged(y: np.ndarray, lag: int) -> np.ndarray:
    """``y`` re-timed: row ``k`` is sample ``k + lag`` (clipped to the record)."""
    n = y.shape[0]
    return y[np.clip(np.arange(n) + lag, 0, n - 1)]


def _squared_errors(x: np.ndarray, y: np.ndarray, als: Sequence[Alignment]) -> np.ndarray:
    """``‖(x_k − x0) − R (y_k − y0)‖²`` for every sample k and alignment: (n, B).

    Expanded, the squared distance is a fixed linear function of 17 per-sample features of
    ``(x_k, y_k)`` with coefficients set by ``(R, x0, y0)``, so all alignments of one
    estimate are a single matrix product.
    """
    cx, cy = x.mean(axis=0), y.mean(axis=0)  # shift both: smaller numbers, same distances
    u, w = x - cx, y - cy
    feats = np.hstack(
        [
            ((u**2).sum(axis=1) + (w**2).sum(axis=1))[:, None],
            u,
            w,
            (u[:, :, None] * w[:, None, :]).reshape(-1, 9),
            np.ones((u.shape[0], 1)),
        ]
    )
    r = np.stack([a.rotation for a in als])  # (B, 3, 3)
    x0 = np.stack([a.reference_origin for a in als]) - cx
    y0 = np.stack([a.estimate_origin for a in als]) - cy
    ry0 = np.einsum("bij,bj->bi", r, y0)
    rtx0 = np.einsum("bji,bj->bi", r, x0)
    coef = np.hstack(
        [
            np.ones((len(als), 1)),
            2.0 * (ry0 - x0),
            2.0 * (rtx0 - y0),
            -2.0 * r.reshape(-1, 9),
            ((x0**2).sum(axis=1) + (y0**2).sum(axis=1) - 2.0 * (x0 * ry0).sum(axis=1))[:, None],
        ]
    )
    return np.maximum(feats @ coef.T, 0.0)


def _window_correlations(
    x: np.ndarray, y: np.ndarray, rotations: np.ndarray, samples: slice
) -> np.ndarray:
    """Mean per-axis Pearson correlation of ``x`` and ``R y`` over ``samples``: (B,).

    Equals ``metrics.correlation_per_axis(x, (y − y0) Rᵀ).mean()`` for each rotation (a
    correlation ignores the origins); computed from the window's covariances.
    """
    dv = x[samples] - x[samples].mean(axis=0)
    dw = y[samples] - y[samples].mean(axis=0)
    svv = (dv**2).sum(axis=0)  # (3,)
    svw = dv.T @ dw  # (3, 3)
    sww = dw.T @ dw
    cov = np.einsum("baj,aj->ba", rotations, svw)
    var = np.einsum("baj,jk,bak->ba", rotations, sww, rotations)
    den = np.sqrt(svv[None, :] * var)
    if np.any(den <= 1e-12 * max(1.0, float(np.abs(dv).max() * np.abs(dw).max()))):
        raise ConfigurationError(
            "a coordinate is constant in a window: its correlation is undefined"
        )
    return (cov / den).mean(axis=1)


def _batch_indices(x, y, als, wins) -> np.ndarray:
    """E, C and the RMS over the compared samples, then E and C of each cycle, for each
    alignment of ``als``: (B, columns)."""
    e2 = _squared_errors(x, y, als)  # (n, B)
    e = np.sqrt(e2)
    rot = np.stack([a.rotation for a in als])
    vals = [e[wins[0]].mean(axis=0)]
    vals.append(_window_correlations(x, y, rot, wins[0]))
    vals.append(np.sqrt(e2[wins[0]].mean(axis=0)))
    vals += [e[w].mean(axis=0) for w in wins[1:]]
    vals += [_window_correlations(x, y, rot, w) for w in wins[1:]]
    return np.stack(vals, axis=1)
