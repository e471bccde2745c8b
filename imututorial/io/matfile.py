"""Read MATLAB ``.mat`` files (v5 through scipy, v7.3/HDF5 through h5py) into plain Python.

Both readers return the same tree: ``dict`` for a struct, ``list`` for a cell array, ``str`` for
a char array and a NumPy array in MATLAB's orientation (rows first; h5py's transposition is
undone) for numeric data. MATLAB objects (classdef/MCOS, e.g. ``dataset``) are skipped. Every
failure is a :class:`~imututorial.errors.DataFormatError` naming the file.
"""

from __future__ import annotations

import zlib
from pathlib import Path
from typing import Any

import numpy as np

from imututorial.errors import DataFormatError, DataNotFoundError

__all__ = ["load_mat"]

_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def load_mat(path: str | Path) -> dict[str, Any]:
    """Load every variable of a ``.mat`` file as a nested ``dict``.

    Parameters
    ----------
    path
        A MATLAB file, format v5/v7 (scipy) or v7.3 (HDF5).

    Raises
    ------
    DataNotFoundError
        The file does not exist.
    DataFormatError
        The file is not a MATLAB file, or is truncated or corrupt.
    """
    path = Path(path)
    if not path.is_file():
        raise DataNotFoundError(f"{path}: no such file")
    with path.open("rb") as fh:
        head = fh.read(520)
    if len(head) >= 520 and head[512:520] == _HDF5_SIGNATURE:
        return _load_v73(path)
    if not head.startswith(b"MATLAB 5.0 MAT-file"):
        raise DataFormatError(
            path, None, "not a MATLAB .mat file (expected a 'MATLAB 5.0 MAT-file' header)"
        )
    return _load_v5(path)


# ---------------------------------------------------------------------------- v5 (scipy)
def _load_v5(path: Path) -> dict[str, Any]:
    import scipy.io

    try:
        raw = scipy.io.loadmat(path, squeeze_me=True, struct_as_record=False, mat_dtype=False)
    except NotImplementedError:  # v7.3 file without the usual HDF5 user block
        return _load_v73(path)
    except (ValueError, OSError, EOFError, TypeError, KeyError, IndexError, zlib.error) as exc:
        raise DataFormatError(
            path, None, f"truncated or corrupt MATLAB file ({type(exc).__name__}: {exc})"
        ) from exc
    return {k: _from_scipy(v) for k, v in raw.items() if not k.startswith("__")}


def _from_scipy(value: Any) -> Any:
    from scipy.io.matlab import mat_struct

    if isinstance(value, mat_struct):
        return {name: _from_scipy(getattr(value, name)) for name in value._fieldnames}
    if isinstance(value, np.ndarray) and value.dtype == object:
        return [_from_scipy(v) for v in value.ravel(order="F")]
    if isinstance(value, np.ndarray) and value.dtype.kind == "U":
        return [str(v) for v in value.ravel(order="F")] if value.ndim else str(value)
    return value


# ---------------------------------------------------------------------------- v7.3 (h5py)
def _load_v73(path: Path) -> dict[str, Any]:
    import h5py

    try:
        with h5py.File(path, "r") as f:
            return {
                k: v
                for k, obj in f.items()
                if not k.startswith("#") and (v := _from_h5(f, obj)) is not _SKIP
            }
    except (OSError, KeyError, ValueError, RuntimeError) as exc:
        raise DataFormatError(
            path, None, f"truncated or corrupt MATLAB v7.3 (HDF5) file ({exc})"
        ) from exc


_SKIP = object()


def _field_order(group: Any) -> list[str]:
    """A struct's field names in MATLAB's order (attribute ``MATLAB_fields``), as v5 gives.

    HDF5 lists a group's members by name; MATLAB records the struct's own field order.
    """
    names = list(group.keys())
    fields = group.attrs.get("MATLAB_fields")
    if fields is None:
        return names
    ordered = [b"".join(np.asarray(f, dtype="S1").ravel()).decode() for f in fields]
    ordered = [n for n in ordered if n in group]
    return ordered + [n for n in names if n not in ordered]


def _from_h5(f: Any, obj: Any) -> Any:
    import h5py

    cls = obj.attrs.get("MATLAB_class", b"")
    cls = cls.decode() if isinstance(cls, bytes) else str(cls)
    if isinstance(obj, h5py.Group):
        out = {}
        for k in _field_order(obj):
            v = _from_h5(f, obj[k])
            if v is not _SKIP:
                out[k] = v
        return out
    if obj.attrs.get("MATLAB_empty", 0):
        return np.zeros((0,))
    data = obj[()]
    if cls == "cell":
        # h5py's (C-order) layout of the transposed array is MATLAB's column-major order,
        # the order the v5 reader gives (``ravel(order="F")`` of the MATLAB-shaped array)
        return [_from_h5(f, f[ref]) for ref in np.asarray(data).ravel()]
    if cls == "char":
        return "".join(map(chr, np.asarray(data).T.ravel()))
    if cls in ("", "FileWrapper__") or "MATLAB_object_decode" in obj.attrs:
        return _SKIP  # MCOS objects and their handles
    arr = np.asarray(data)
    if cls == "logical":
        arr = arr.astype(bool)
    return arr.T
