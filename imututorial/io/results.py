"""Reader of the authors' stored results (``matlab/model_res_290715_1314.mat``).

The file (MATLAB v7.3) holds ``resdata2`` with the method-4 (``Bleser.or``) and method-5
(``pep.Pep_or``) estimates for run L_EF of session UpS10, and the Vicon record of that run
(``ref.vic``: all 11 objects). Positions are in mm in each method's own model frame. The MATLAB
``dataset`` object ``ods`` (an older per-period table) is not read.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from imututorial.errors import ConfigurationError, DataFormatError
from imututorial.io.matfile import load_mat
from imututorial.io.paper import RUNS, RunProtocol
from imututorial.io.recording import ViconCluster, vicon_cluster_from_matrix

__all__ = ["STORED_METHODS", "StoredMethod", "StoredResults", "read_stored_results"]

#: Paper method label -> struct path inside ``resdata2``.
STORED_METHODS: Mapping[str, str] = MappingProxyType({"4": "Bleser.or", "5": "pep.Pep_or"})
#: The Vicon object whose origin is the paper's "wrist" (the forearm cluster, ≈ 260-285 mm
#: from the elbow centre, near the wrist).
WRIST_REFERENCE = "L_lower_arm"


@dataclass(frozen=True, eq=False)
class StoredMethod:
    """One method's stored estimate of a run.

    Attributes
    ----------
    method
        The paper's label ("4", "5"); ``code_id`` the struct path in the file.
    wrist_mm, elbow_mm : (n, 3) mm
        Estimated wrist and elbow in the method's model frame (shoulder at the origin).
    joint_angles : (n, 5) rad or None
        Method 5's DH joint angles q1..q5 (pre-update state, one sample late).
    wrist_cov_mm2 : (n, 3, 3) mm² or None
        Method 5's wrist covariance.
    compidxs : (K,) int
        0-based samples the authors evaluated on.
    npidxs : (P,) int
        The rest moments, **MATLAB 1-based** sample numbers (as the cycle rule needs them).
    stored_aligned_mm : (n, 3) mm
        The authors' aligned wrist (their better of ``posR``/``posE``).
    stored_errors_mm : (K,) mm
        The authors' per-sample error e_k; ``stored_E_mm`` its mean.
    stored_period_E_mm : (P-1,) mm
        The authors' per-period mean errors.
    """

    method: str
    code_id: str
    wrist_mm: np.ndarray
    elbow_mm: np.ndarray
    joint_angles: np.ndarray | None
    wrist_cov_mm2: np.ndarray | None
    compidxs: np.ndarray
    npidxs: np.ndarray
    stored_aligned_mm: np.ndarray
    stored_errors_mm: np.ndarray
    stored_E_mm: float
    stored_period_E_mm: np.ndarray


@dataclass(frozen=True, eq=False)
class StoredResults:
    """The authors' stored results of one run: methods' estimates and the Vicon record."""

    path: Path
    run: RunProtocol
    methods: Mapping[str, StoredMethod]
    vicon: Mapping[str, ViconCluster]

    @property
    def n_samples(self) -> int:
        return self.vicon[WRIST_REFERENCE].n_samples

    @property
    def reference_wrist_mm(self) -> np.ndarray:
        """Vicon wrist reference (origin of the ``L_lower_arm`` object), mm, (n, 3)."""
        return self.vicon[WRIST_REFERENCE].position_mm


def _get(path: Path, tree: dict[str, Any], dotted: str) -> Any:
    node: Any = tree
    walked = []
    for part in dotted.split("."):
        walked.append(part)
        if not isinstance(node, dict) or part not in node:
            raise DataFormatError(path, ".".join(walked), "missing")
        node = node[part]
    return node


def _array(path: Path, tree: dict, dotted: str, shape: tuple[int | None, ...]) -> np.ndarray:
    a = _get(path, tree, dotted)
    if not isinstance(a, np.ndarray) or a.dtype.kind not in "fiu":
        raise DataFormatError(path, dotted, "expected a numeric array")
    a = np.asarray(a, dtype=float)
    if len(shape) == 1:
        a = a.ravel()
    elif a.ndim == 2 and len(shape) == 2 and shape[1] is not None and a.shape[0] == shape[1]:
        if a.shape[1] != shape[1]:
            a = a.T  # stored as 3×n in MATLAB
    ok = a.ndim == len(shape) and all(
        s is None or s == d for s, d in zip(shape, a.shape, strict=False)
    )
    if not ok:
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise DataFormatError(path, dotted, f"expected shape {want}, got {a.shape}")
    if not np.isfinite(a).all():
        raise DataFormatError(path, dotted, "contains NaN or Inf")
    return a


def read_stored_results(path: str | Path, run: str = "L_EF") -> StoredResults:
    """Read the authors' stored results file.

    Parameters
    ----------
    path
        ``model_res_290715_1314.mat`` (or a file of the same layout).
    run
        The run it holds (the file does not say; ``model_res_290715_1314.mat`` is L_EF).

    Raises
    ------
    DataNotFoundError, DataFormatError
        Missing file; not a MATLAB file; a field missing or malformed (named in the message);
        a Vicon wrist reference that is never valid.
    ConfigurationError
        ``run`` is not one of :data:`imututorial.io.paper.RUNS`.
    """
    path = Path(path)
    if run not in RUNS:
        raise ConfigurationError(f"unknown run {run!r}; known runs: {', '.join(RUNS)}")
    protocol = RUNS[run]
    tree = load_mat(path)
    vic_tree = _get(path, tree, "resdata2.ref.vic")
    if not isinstance(vic_tree, dict) or WRIST_REFERENCE not in vic_tree:
        raise DataFormatError(path, f"resdata2.ref.vic.{WRIST_REFERENCE}", "missing")
    vicon = {
        name: vicon_cluster_from_matrix(mat, name=name, path=path, field=f"resdata2.ref.vic.{name}")
        for name, mat in vic_tree.items()
    }
    n = vicon[WRIST_REFERENCE].n_samples
    if not vicon[WRIST_REFERENCE].valid.any():
        raise DataFormatError(
            path,
            f"resdata2.ref.vic.{WRIST_REFERENCE}",
            "all rows are invalid (valid column is 0): no wrist reference",
        )
    methods = {}
    for label, code_id in STORED_METHODS.items():
        base = f"resdata2.{code_id}"
        _get(path, tree, base)
        has_angles = isinstance(_get(path, tree, f"{base}.ang"), dict) and isinstance(
            _get(path, tree, f"{base}.ang").get("all"), np.ndarray
        )
        has_cov = "cov" in _get(path, tree, base)
        compidxs = _array(path, tree, f"{base}.compidxs", (None,)).astype(int) - 1
        npidxs = _array(path, tree, f"{base}.npidxs", (None,)).astype(int)
        if compidxs.min() < 0 or compidxs.max() >= n:
            raise DataFormatError(path, f"{base}.compidxs", f"expected indices in 1..{n}")
        e_rot = float(_array(path, tree, f"{base}.alig.eRot", (1,))[0])
        e_exp = float(_array(path, tree, f"{base}.alig.eExp", (1,))[0])
        aligned_field = "posE" if e_exp <= e_rot else "posR"
        cov = None
        if has_cov:
            cov = np.asarray(_get(path, tree, f"{base}.cov.Lwrist"), dtype=float)
            # h5py transposition turned MATLAB 3×3×n into n×3×3 read back as (3, 3, n)
            if cov.shape == (3, 3, n):
                cov = np.moveaxis(cov, -1, 0)
            if cov.shape != (n, 3, 3):
                raise DataFormatError(
                    path, f"{base}.cov.Lwrist", f"expected (n, 3, 3), got {cov.shape}"
                )
        methods[label] = StoredMethod(
            method=label,
            code_id=code_id,
            wrist_mm=_array(path, tree, f"{base}.pos.Lwrist", (n, 3)),
            elbow_mm=_array(path, tree, f"{base}.pos.Lelbow", (n, 3)),
            joint_angles=_array(path, tree, f"{base}.ang.all", (n, 5)) if has_angles else None,
            wrist_cov_mm2=cov,
            compidxs=compidxs,
            npidxs=npidxs,
            stored_aligned_mm=_array(path, tree, f"{base}.alig.{aligned_field}", (n, 3)),
            stored_errors_mm=_array(path, tree, f"{base}.err.error", (None,)),
            stored_E_mm=float(_array(path, tree, f"{base}.err.ave_e", (1,))[0]),
            stored_period_E_mm=_array(path, tree, f"{base}.err.error_per", (None,)),
        )
    return StoredResults(path, protocol, MappingProxyType(methods), MappingProxyType(vicon))
