"""Attitude from vector observations: TRIAD and QUEST (Wahba's problem), with the authors'
temporal-continuity rule.

Every function returns OUR quaternion convention (:mod:`imututorial.conventions`): the
Hamilton, scalar-first ``q_ref_body`` with ``ref ≈ rotate(q, body)``. With gravity and magnetic
field measured in a sensor frame and their world directions as references this is ``q_ws``.

Wahba's problem: find the rotation ``R`` minimising ``½ Σᵢ aᵢ |r̂ᵢ − R b̂ᵢ|²`` for unit body
vectors ``b̂ᵢ``, unit reference vectors ``r̂ᵢ`` and weights ``aᵢ ≥ 0``. Equivalently maximise the
gain ``Σ aᵢ r̂ᵢᵀ R b̂ᵢ = qᵀ K q``, whose maximum over unit quaternions is the eigenvector of
Davenport's matrix ``K`` (:func:`davenport_matrix`) with the largest eigenvalue. Shuster's
QUEST finds that eigenvector through the characteristic polynomial (Newton iterations); the
authors' ``questalg.m`` (matlab reference §3.1) and :func:`quest` do a full eigen-decomposition,
which gives the same eigenvector. The theory is in the book chapter on attitude from vectors.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations
from typing import Literal

import numpy as np

from imututorial.errors import ConfigurationError
from imututorial.rotations import quaternion

__all__ = [
    "QuestContinuity",
    "check_sequence_inputs",
    "davenport_matrix",
    "quest",
    "quest_continuous",
    "quest_sequence",
    "quest_weights",
    "triad",
    "unit_observations",
]

#: The authors' ``questdebug`` threshold on ``|b̂₁·b̂₂|`` (vectors closer than 16.3° are held).
PARALLEL_THRESHOLD = 0.96


# --- input checks -----------------------------------------------------------------------


def _unit(v: np.ndarray, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if v.ndim < 1 or v.shape[-1] != 3:
        raise ConfigurationError(f"{name}: expected vectors of shape (..., 3), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ConfigurationError(f"{name}: contains non-finite values")
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    if np.any(n == 0):
        raise ConfigurationError(f"{name}: contains zero vectors (no direction)")
    return v / n


def unit_observations(
    body_vectors: np.ndarray, ref_vectors: np.ndarray, weights: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit body and reference vectors (..., m, 3) and weights (..., m), broadcast together."""
    b = _unit(body_vectors, "body_vectors")
    r = _unit(ref_vectors, "ref_vectors")
    if b.ndim < 2 or r.ndim < 2:
        raise ConfigurationError(
            f"body_vectors and ref_vectors must be (..., m, 3), got {b.shape} and {r.shape}"
        )
    try:
        shape = np.broadcast_shapes(b.shape, r.shape)
    except ValueError:
        raise ConfigurationError(
            f"body_vectors {b.shape} and ref_vectors {r.shape} do not broadcast"
        ) from None
    m = shape[-2]
    if m < 2:
        raise ConfigurationError(f"Wahba's problem needs at least 2 vector pairs, got m = {m}")
    a = np.ones(m) if weights is None else np.asarray(weights, dtype=float)
    if a.ndim < 1 or a.shape[-1] != m:
        raise ConfigurationError(f"weights: expected shape (m,) or (..., m) with m = {m}")
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ConfigurationError("weights must be finite and non-negative")
    if np.any(np.sum(a, axis=-1) <= 0):
        raise ConfigurationError("weights must not all be zero")
    try:
        lead = np.broadcast_shapes(shape[:-2], a.shape[:-1])
    except ValueError:
        raise ConfigurationError(
            f"weights {a.shape} do not broadcast with the vectors {shape}"
        ) from None
    b = np.broadcast_to(b, (*lead, m, 3))
    r = np.broadcast_to(r, (*lead, m, 3))
    a = np.broadcast_to(a, (*lead, m))
    return b, r, a


# --- TRIAD --------------------------------------------------------------------------------


def triad(
    v1_body: np.ndarray, v2_body: np.ndarray, v1_ref: np.ndarray, v2_ref: np.ndarray
) -> np.ndarray:
    """TRIAD attitude ``q_ref_body`` (..., 4), ``w ≥ 0``, from two vector pairs.

    Parameters
    ----------
    v1_body, v2_body
        Primary and secondary vectors measured in the body frame (..., 3), any unit.
    v1_ref, v2_ref
        The same vectors in the reference frame (..., 3).

    Returns
    -------
    numpy.ndarray
        ``q`` with ``rotate(q, v1_body) ∥ v1_ref`` exactly (the primary vector is matched);
        ``v2`` only fixes the rotation about ``v1`` (its component normal to ``v1`` is matched
        in direction).

    Raises
    ------
    ConfigurationError
        Bad shapes, non-finite or zero vectors, or parallel ``v1``/``v2`` (in either frame).
    """

    def frame(v1: np.ndarray, v2: np.ndarray, which: str) -> np.ndarray:
        t1 = _unit(v1, f"v1_{which}")
        c = np.cross(t1, _unit(v2, f"v2_{which}"))
        nc = np.linalg.norm(c, axis=-1, keepdims=True)
        if np.any(nc < 1e-9):
            raise ConfigurationError(f"v1_{which} and v2_{which} are parallel: TRIAD undefined")
        t2 = c / nc
        return np.stack([t1, t2, np.cross(t1, t2)], axis=-1)  # columns t1, t2, t3

    M_body = frame(v1_body, v2_body, "body")
    M_ref = frame(v1_ref, v2_ref, "ref")
    return quaternion.from_matrix(M_ref @ np.swapaxes(M_body, -1, -2))


# --- QUEST (Davenport's q-method) -----------------------------------------------------------


def davenport_matrix(
    body_vectors: np.ndarray, ref_vectors: np.ndarray, weights: np.ndarray | None = None
) -> np.ndarray:
    """Davenport's matrix ``K`` (..., 4, 4) in our ``(w, x, y, z)`` Hamilton convention.

    With unit vectors, ``B = Σ aᵢ r̂ᵢ b̂ᵢᵀ``, ``σ = tr B``, ``S = B + Bᵀ`` and
    ``z = Σ aᵢ b̂ᵢ × r̂ᵢ``::

        K = [[σ, zᵀ], [z, S − σI]]

    so that the Wahba gain is ``Σ aᵢ r̂ᵢᵀ R(q) b̂ᵢ = qᵀ K q`` for ``R(q) =``
    :func:`~imututorial.rotations.quaternion.matrix_from_quat`. Shapes and checks as in
    :func:`quest`.
    """
    b, r, a = unit_observations(body_vectors, ref_vectors, weights)
    B = np.einsum("...i,...ij,...ik->...jk", a, r, b)
    sigma = np.trace(B, axis1=-2, axis2=-1)
    z = np.einsum("...i,...ij->...j", a, np.cross(b, r))
    K = np.empty((*B.shape[:-2], 4, 4))
    K[..., 0, 0] = sigma
    K[..., 0, 1:] = z
    K[..., 1:, 0] = z
    K[..., 1:, 1:] = B + np.swapaxes(B, -1, -2) - sigma[..., None, None] * np.eye(3)
    return K


def quest(
    body_vectors: np.ndarray, ref_vectors: np.ndarray, weights: np.ndarray | None = None
) -> np.ndarray:
    """Optimal attitude ``q_ref_body`` (..., 4), ``w ≥ 0``, of Wahba's problem (QUEST / q-method).

    Parameters
    ----------
    body_vectors
        ``m ≥ 2`` vectors measured in the body (sensor) frame, (..., m, 3), any unit; only
        directions are used (they are normalised, as in the authors' code).
    ref_vectors
        The same ``m`` vectors in the reference frame, (..., m, 3) or (m, 3); broadcast.
    weights
        Non-negative weights ``aᵢ`` (m,) or (..., m); ``None`` means equal weights. Only
        ratios matter (see :func:`quest_weights` for the authors' rule).

    Returns
    -------
    numpy.ndarray
        ``q`` with ``ref ≈ rotate(q, body)`` in the weighted least-squares sense: the
        eigenvector of :func:`davenport_matrix` with the largest eigenvalue (``numpy.linalg.eigh``
        on all leading dimensions at once), sign chosen so that ``w ≥ 0``. When the maximum
        eigenvalue is repeated (all body vectors parallel) the solution is not unique and the
        result is one of them; :func:`quest_sequence` detects and holds such samples.

    Raises
    ------
    ConfigurationError
        Bad shapes, ``m < 2``, non-finite or zero vectors, negative, non-finite or all-zero
        weights.

    Notes
    -----
    Relation to the authors' ``questalg.m``: they build, in scalar-last order ``(x, y, z, w)``,
    ``K_S = [[S − σI, z_S], [z_Sᵀ, σ]]`` with ``z_S = Σ aᵢ r̂ᵢ × b̂ᵢ = −z`` (Shuster's attitude-
    matrix convention, ``A(q_S) = R(q_S)ᵀ``, ``r̂ ≈ A b̂``). Their eigenvector ``q_S`` is our
    conjugate reordered: ``conventions.wxyz_from_shuster_xyzw(q_S) = ±quest(...)``. They pick
    the eigenvector with the smallest unweighted residual (normally the maximum-eigenvalue one,
    used here) and force ``w ≥ −0.01`` (here ``w ≥ 0``; the two differ only in sign, i.e. not
    as rotations, and only when ``|w| ≤ 0.01``).
    """
    _, V = np.linalg.eigh(davenport_matrix(body_vectors, ref_vectors, weights))
    return quaternion.canonical(V[..., :, -1])


def quest_weights(
    sigma_v1: float, sigma_w1: float, sigma_v2: float, sigma_w2: float
) -> tuple[float, float]:
    """The authors' QUEST weights ``(a1, a2)`` from measurement and reference standard deviations.

    ``σᵢ² = σ_vᵢ² + σ_wᵢ²`` (measured *v* and reference *w* vector of pair *i*),
    ``σ_tot² = 1 / (1/σ₁² + 1/σ₂²)``, ``aᵢ = σ_tot² / σᵢ²`` (so ``a1 + a2 = 1``). All σ > 0,
    same (arbitrary) unit; arrays broadcast. Examples (matlab reference §3.1–3.2): σ = 0.1
    everywhere gives (0.5, 0.5); method 1's σ_vg = σ_wg = 100, σ_vm = σ_wm = 1 gives
    (≈1.0e-4, ≈0.9999).
    """
    s = [np.asarray(x, dtype=float) for x in (sigma_v1, sigma_w1, sigma_v2, sigma_w2)]
    if any(not np.all(np.isfinite(x)) or np.any(x <= 0) for x in s):
        raise ConfigurationError("quest_weights: every sigma must be finite and positive")
    var1 = s[0] ** 2 + s[1] ** 2
    var2 = s[2] ** 2 + s[3] ** 2
    var_tot = 1.0 / (1.0 / var1 + 1.0 / var2)
    return var_tot / var1, var_tot / var2


# --- temporal continuity (the authors' questdebug) -----------------------------------------


def _nearly_parallel(b_unit: np.ndarray, threshold: float) -> np.ndarray:
    """(...) bool: every pair of unit body vectors has ``|b̂ᵢ·b̂ⱼ| > threshold``."""
    m = b_unit.shape[-2]
    dots = [
        np.abs(np.einsum("...k,...k->...", b_unit[..., i, :], b_unit[..., j, :]))
        for i, j in combinations(range(m), 2)
    ]
    return np.min(np.stack(dots, axis=-1), axis=-1) > threshold


def _closest_eigenvector(q_prev: np.ndarray, V: np.ndarray) -> np.ndarray:
    """The column of ``V`` (4, 4) with the largest ``|dot|`` with ``q_prev``, sign-matched."""
    d = q_prev @ V
    i = int(np.argmax(np.abs(d)))
    return V[:, i] if d[i] >= 0 else -V[:, i]


def quest_continuous(
    q_previous: np.ndarray,
    body_vectors: np.ndarray,
    ref_vectors: np.ndarray,
    weights: np.ndarray | None = None,
    *,
    parallel_threshold: float = PARALLEL_THRESHOLD,
) -> tuple[np.ndarray, bool]:
    """One step of the authors' ``questdebug``: QUEST made continuous with the previous output.

    Parameters
    ----------
    q_previous
        The previous output ``q_ref_body`` (4,).
    body_vectors, ref_vectors, weights
        One sample: (m, 3), (m, 3), (m,) or ``None``; as in :func:`quest`.
    parallel_threshold
        Hold when every pair of measured directions has ``|b̂ᵢ·b̂ⱼ|`` above it (for the
        authors' m = 2: ``|ĝ·m̂| > 0.96``, vectors closer than 16.3°).

    Returns
    -------
    q : numpy.ndarray
        (4,): among the four eigenvectors of ``K`` the one with the largest ``|q·q_previous|``,
        with the sign of ``q_previous`` (not forced to ``w ≥ 0``); or ``q_previous`` itself
        when the vectors are nearly parallel or the eigenvector is not finite.
    held : bool
        Whether ``q_previous`` was kept.

    Notes
    -----
    Choosing the eigenvector nearest to the previous output (rather than the one with the
    largest eigenvalue) removes sign flips and jumps between the near-degenerate solutions of
    noisy, nearly parallel vectors. The eigenvectors are orthogonal, so the right one is chosen
    whenever the optimum is less than 90° (rotation angle) away from ``q_previous``; beyond
    that (a very fast turn, or after a long hold) a wrong eigenvector can be followed.
    """
    q_prev = np.asarray(q_previous, dtype=float)
    if q_prev.shape != (4,) or not np.all(np.isfinite(q_prev)):
        raise ConfigurationError(f"q_previous must be a finite quaternion (4,), got {q_prev}")
    b, _, _ = unit_observations(body_vectors, ref_vectors, weights)
    if b.ndim != 2:
        raise ConfigurationError(f"quest_continuous takes one sample (m, 3), got {b.shape}")
    if _nearly_parallel(b, parallel_threshold):
        return q_prev.copy(), True
    _, V = np.linalg.eigh(davenport_matrix(body_vectors, ref_vectors, weights))
    if not np.all(np.isfinite(V)):
        return q_prev.copy(), True
    return _closest_eigenvector(q_prev, V), False


def quest_sequence(
    body_vectors: np.ndarray,
    ref_vectors: np.ndarray,
    weights: np.ndarray | None = None,
    *,
    continuity: bool = True,
    parallel_threshold: float = PARALLEL_THRESHOLD,
    start_index: int = 1,
    q_previous: np.ndarray | None = None,
    invalid: Literal["raise", "hold"] = "raise",
) -> tuple[np.ndarray, np.ndarray]:
    """QUEST on a time series with the authors' temporal continuity (``questdebug``).

    Parameters
    ----------
    body_vectors
        Measured vectors (n, m, 3) in the body frame, e.g. ``stack([acc, mag], axis=1)``.
    ref_vectors
        Reference vectors (m, 3), constant, or (n, m, 3).
    weights
        (m,), (n, m) or ``None`` (equal).
    continuity
        ``False``: every row is plain :func:`quest` (maximum eigenvalue, ``w ≥ 0``) and
        nothing is held (except invalid samples with ``invalid="hold"``).
    parallel_threshold
        See :func:`quest_continuous` (the authors: 0.96).
    start_index
        0-based first sample where continuity applies; earlier rows are plain :func:`quest`.
        The authors used 1 in methods 1 and 3 (MATLAB ``j > 1``) and 2 in method 2 (``j > 2``).
    q_previous
        Output preceding row 0 (4,), to continue a sequence (split runs give the same result
        as one run with ``start_index=0``); ``None``: row 0 has no predecessor and is plain.
    invalid
        Samples whose body vectors are non-finite or zero: ``"raise"`` a
        :class:`~imututorial.errors.ConfigurationError`, or ``"hold"`` the previous output
        (flagged in ``held``;
        still an error if such a sample has no predecessor).

    Returns
    -------
    q : numpy.ndarray
        (n, 4) ``q_ref_body`` per sample. Rows from ``start_index`` on are sign-continuous
        (``q_k · q_{k-1} ≥ 0``) rather than ``w ≥ 0``.
    held : numpy.ndarray
        (n,) bool, ``True`` where the previous output was kept.

    Notes
    -----
    The eigen-decomposition of all n Davenport matrices is one batched ``eigh``; only the
    choice of the eigenvector (which depends on the previous output) is a loop over samples.
    Row ``k ≥ start_index`` is ``quest_continuous(q[k-1], ...)``.
    """
    b_raw, r_raw, _, prev, bad = check_sequence_inputs(
        body_vectors,
        ref_vectors,
        weights,
        parallel_threshold=parallel_threshold,
        start_index=start_index,
        q_previous=q_previous,
        invalid=invalid,
    )
    n = b_raw.shape[0]
    if n == 0:
        return np.empty((0, 4)), np.zeros(0, dtype=bool)

    K = davenport_matrix(b_raw, r_raw, weights)
    _, V = np.linalg.eigh(K)  # (n, 4, 4), columns sorted by ascending eigenvalue
    plain = quaternion.canonical(V[:, :, -1])
    held = np.zeros(n, dtype=bool)
    if not continuity and not np.any(bad):
        return plain, held
    b_unit = b_raw / np.linalg.norm(b_raw, axis=-1, keepdims=True)
    hold = _nearly_parallel(b_unit, parallel_threshold) | ~np.all(np.isfinite(V), axis=(1, 2))
    out = np.empty((n, 4))
    for k in range(n):
        if bad[k]:
            if prev is None:
                raise ConfigurationError(
                    f"body_vectors: sample {k} is non-finite or zero and has no previous output"
                )
            out[k] = prev
            held[k] = True
        elif not continuity or k < start_index or prev is None:
            out[k] = plain[k]
        elif hold[k]:
            out[k] = prev
            held[k] = True
        else:
            out[k] = _closest_eigenvector(prev, V[k])
        prev = out[k]
    return out, held


def check_sequence_inputs(
    body_vectors, ref_vectors, weights, *, parallel_threshold, start_index, q_previous, invalid
):
    """The input checks of :func:`quest_sequence` (shared with the methods' fast engines).

    Returns ``(b, r, w, q_previous, bad)``: body vectors (n, m, 3) with placeholder directions
    in the ``bad`` rows (non-finite or zero vectors, ``invalid="hold"``), references, weights
    (or ``None``), the previous output (4,) or ``None``, and the (n,) bool ``bad``.
    """
    b_raw = np.asarray(body_vectors, dtype=float)
    if b_raw.ndim != 3 or b_raw.shape[-1] != 3:
        raise ConfigurationError(f"body_vectors: expected shape (n, m, 3), got {b_raw.shape}")
    n, m = b_raw.shape[:2]
    r_raw = np.asarray(ref_vectors, dtype=float)
    if r_raw.shape not in ((m, 3), (n, m, 3)):
        raise ConfigurationError(
            f"ref_vectors: expected shape ({m}, 3) or ({n}, {m}, 3), got {r_raw.shape}"
        )
    if weights is not None:
        w_arr = np.asarray(weights, dtype=float)
        if w_arr.shape not in ((m,), (n, m)):
            raise ConfigurationError(
                f"weights: expected shape ({m},) or ({n}, {m}), got {w_arr.shape}"
            )
    if invalid not in ("raise", "hold"):
        raise ConfigurationError(f"invalid must be 'raise' or 'hold', got {invalid!r}")
    if not isinstance(start_index, int | np.integer) or start_index < 0:
        raise ConfigurationError(f"start_index must be a non-negative integer, got {start_index}")
    if not 0.0 <= parallel_threshold <= 1.0:
        raise ConfigurationError(f"parallel_threshold must be in [0, 1], got {parallel_threshold}")
    prev = None
    if q_previous is not None:
        prev = np.asarray(q_previous, dtype=float)
        if prev.shape != (4,) or not np.all(np.isfinite(prev)):
            raise ConfigurationError("q_previous must be a finite quaternion of shape (4,)")
    norms = np.linalg.norm(b_raw, axis=-1)
    bad = ~np.all(np.isfinite(b_raw), axis=(1, 2)) | np.any(~(norms > 0), axis=1)
    if np.any(bad):
        if invalid == "raise":
            k = int(np.flatnonzero(bad)[0])
            raise ConfigurationError(
                f"body_vectors: sample {k} (of {int(bad.sum())}) has a non-finite or zero vector"
            )
        # placeholder directions for the bad rows (they are held, never used)
        b_raw = np.where(bad[:, None, None], np.eye(3)[np.arange(m) % 3], b_raw)
    w_arr = None if weights is None else np.asarray(weights, dtype=float)
    return b_raw, r_raw, w_arr, prev, bad


@dataclass
class QuestContinuity:
    """Stateful, sample-by-sample form of :func:`quest_sequence` (for filters that need QUEST
    inside their loop). The state is the last output ``q_previous`` (``None`` at the start).

    ``step(body, ref, weights)`` returns ``(q, held)``: plain :func:`quest` while there is no
    previous output (or before ``start_index`` samples have been processed), then
    :func:`quest_continuous`. Running ``step`` over a sequence equals :func:`quest_sequence`
    with the same options.
    """

    parallel_threshold: float = PARALLEL_THRESHOLD
    start_index: int = 1
    q_previous: np.ndarray | None = None
    n_steps: int = field(default=0)

    def step(
        self, body_vectors: np.ndarray, ref_vectors: np.ndarray, weights: np.ndarray | None = None
    ) -> tuple[np.ndarray, bool]:
        if self.q_previous is None or self.n_steps < self.start_index:
            q, held = quest(body_vectors, ref_vectors, weights), False
            if q.shape != (4,):
                raise ConfigurationError("QuestContinuity.step takes one sample (m, 3)")
        else:
            q, held = quest_continuous(
                self.q_previous,
                body_vectors,
                ref_vectors,
                weights,
                parallel_threshold=self.parallel_threshold,
            )
        self.q_previous = q
        self.n_steps += 1
        return q, held
