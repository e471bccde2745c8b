"""QUEST on a time series, compiled:
:func:`imututorial.rotations.attitude.quest_sequence` for the fast engines of methods 1 and 2.

numpy's batched ``eigh`` costs about 3 µs per 4×4 Davenport matrix and the continuity rule is
a Python loop over samples; here both run in one compiled loop (:func:`~imututorial.methods.
_fast.kernels.quest_sequence_loop`, Jacobi eigenvectors). The input checks are the
original's own (:func:`imututorial.rotations.attitude.check_sequence_inputs`).
"""

from __future__ import annotations

import numpy as np

from imututorial.errors import ConfigurationError
from imututorial.methods._kernels import linalg as kernels
from imututorial.rotations.attitude import (
    PARALLEL_THRESHOLD,
    check_sequence_inputs,
    unit_observations,
)


def quest_sequence(
    body_vectors: np.ndarray,
    ref_vectors: np.ndarray,
    weights: np.ndarray | None = None,
    *,
    continuity: bool = True,
    parallel_threshold: float = PARALLEL_THRESHOLD,
    start_index: int = 1,
    q_previous: np.ndarray | None = None,
    invalid: str = "raise",
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`imututorial.rotations.attitude.quest_sequence` (same arguments, checks and results to
    rounding) for constant references (m, 3) and weights (m,) or ``None``."""
    b, r, w, prev, bad = check_sequence_inputs(
        body_vectors,
        ref_vectors,
        weights,
        parallel_threshold=parallel_threshold,
        start_index=start_index,
        q_previous=q_previous,
        invalid=invalid,
    )
    n, m = b.shape[:2]
    if r.shape != (m, 3) or (w is not None and w.shape != (m,)):
        raise ConfigurationError("fast quest_sequence: constant references and weights only")
    if n == 0:
        return np.empty((0, 4)), np.zeros(0, dtype=bool)
    unit_observations(b[:1], r, w)  # the original's checks of the references and weights
    a = np.ones(m) if w is None else w
    out = np.empty((n, 4))
    held = np.zeros(n, dtype=bool)
    p = np.full(4, np.nan) if prev is None else prev
    k = kernels.quest_sequence_loop(
        np.ascontiguousarray(b),
        np.ascontiguousarray(r),
        np.ascontiguousarray(a, dtype=float),
        bad,
        bool(continuity),
        float(parallel_threshold),
        int(start_index),
        p,
        out,
        held,
    )
    if k >= 0:
        raise ConfigurationError(
            f"body_vectors: sample {k} is non-finite or zero and has no previous output"
        )
    return out, held
