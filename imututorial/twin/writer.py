"""Write twin sessions as ``UpS``-format ``.mat`` files plus a ground-truth HDF5 file.

The ``.mat`` files hold the same structs, columns and units as the authors' recordings
(``q.imu`` with ``sensors``, ``limbs``, ``labels`` and one (n, 63) matrix per limb; ``q.vic``
with one (n, 8) matrix per object; ``q.seg`` with 1-based index vectors), so
:func:`imututorial.io.recording.read_session` reads twin and real data alike. The twin adds
``q.cam`` (the head camera's wrist observations), which the real files do not have.
:func:`write_sessions` also writes the folder's ``lengths.csv`` (:mod:`imututorial.io.lengths`):
what a user has of the subject's body, the true segment lengths plus a tape error
(:func:`imututorial.twin.writer.measured_lengths`); the true lengths stay in the truth files.
Files are written to a temporary name and renamed when complete; an existing file is only
replaced when ``overwrite=True``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from imututorial.errors import ConfigurationError, DataFormatError, DataNotFoundError
from imututorial.io.files import temp_file_beside
from imututorial.io.lengths import LENGTHS_FILE, SegmentLengths, write_lengths
from imututorial.io.outputs import OutputFolder
from imututorial.io.recording import UPS_LABELS
from imututorial.twin.sensors import LIMB_SENSOR_IDS
from imututorial.twin.simulate import TwinSession

__all__ = [
    "measured_lengths",
    "output_folder",
    "read_truth",
    "session_struct",
    "truth_dict",
    "write_session",
    "write_sessions",
]


def _tmp_for(path: Path) -> Path:
    """A temporary file beside ``path`` with the user's umask (it becomes ``path``)."""
    fd, tmp = temp_file_beside(path)
    os.close(fd)
    return tmp


def _check_target(path: Path, overwrite: bool) -> None:
    if path.exists() and not overwrite:
        raise ConfigurationError(
            f"{path} exists; refusing to overwrite it (pass overwrite=True / --overwrite)"
        )


def output_folder(directory: str | Path) -> Path:
    """``directory`` as the folder to write into (created if missing; a file there is an error)."""
    out = Path(directory)
    for p in (out, *out.parents):
        if p.exists():
            if not p.is_dir():
                what = "is a file" if p == out else f"is inside {p}, which is a file"
                raise ConfigurationError(
                    f"{out} {what}: the twin is written into a folder (give a folder "
                    "that does not exist yet, or an existing folder)"
                )
            break
    return out


def _cellstr(names) -> np.ndarray:
    arr = np.empty((len(names),), dtype=object)
    arr[:] = list(names)
    return arr


def session_struct(session: TwinSession) -> dict:
    """The struct ``q`` of the session's ``.mat`` file (what :func:`write_session` saves)."""
    q: dict = {
        "imu": {
            "sensors": _cellstr(LIMB_SENSOR_IDS.values()),
            "limbs": _cellstr(LIMB_SENSOR_IDS.keys()),
            "labels": _cellstr(UPS_LABELS),
            **{limb: session.imu[limb] for limb in LIMB_SENSOR_IDS},
        },
        "vic": dict(session.vicon),
    }
    if session.segments:
        q["seg"] = {k: v.astype(float) for k, v in session.segments.items()}
    if session.camera:
        q["cam"] = {k: np.asarray(v, dtype=float) for k, v in session.camera.items()}
    return q


def truth_dict(session: TwinSession) -> dict:
    """The session's truth as :func:`read_truth` returns it from the file (names decoded,
    ``attrs`` included), without writing it."""
    out: dict = {}
    for key, value in session.truth.items():
        arr = np.asarray(value)
        out[key] = arr.item().decode() if arr.dtype.kind == "S" and arr.ndim == 0 else arr
    out["attrs"] = {**session.attrs, "session": session.name}
    return out


def measured_lengths(session: TwinSession, source: str = LENGTHS_FILE) -> SegmentLengths:
    """The subject's segment lengths as a user measures them: the truth
    (``subject/upper_arm_m``, ``subject/forearm_m``) plus a tape error drawn uniformly in
    ±``SubjectModel.tape_error_mm`` per side and segment, from the subject's own random
    stream ``[seed, 7013]`` (the same for every session of the seed; no other draw of the
    twin changes), to 0.1 mm."""
    truth = session.truth
    for key in ("subject/upper_arm_m", "subject/forearm_m"):
        if key not in truth:
            raise ConfigurationError(f"{session.name}: the twin session has no {key!r}")
    config = json.loads(session.attrs["config"])
    error = float(config["subject"].get("tape_error_mm", 0.0))
    rng = np.random.default_rng([int(session.attrs["seed"]), 7013])
    true_mm = (
        1000.0 * float(truth["subject/upper_arm_m"]),
        1000.0 * float(truth["subject/forearm_m"]),
    )
    by_side = {}
    for side in ("L", "R"):
        drawn = rng.uniform(-1.0, 1.0, 2)  # drawn also with the error off
        # to 0.1 mm, as the file has them (the in-memory data set gets the same numbers)
        by_side[side] = tuple(
            round(float(x + error * d), 1) for x, d in zip(true_mm, drawn, strict=True)
        )
    return SegmentLengths(by_side, source)


def write_session(
    session: TwinSession, directory: str | Path, *, overwrite: bool = False
) -> tuple[Path, Path]:
    """Write ``<name>.mat`` and ``<name>_truth.h5`` into ``directory``; return both paths."""
    import h5py
    import scipy.io

    out = output_folder(directory)
    out.mkdir(parents=True, exist_ok=True)
    mat_path = out / f"{session.name}.mat"
    truth_path = out / f"{session.name}_truth.h5"
    for p in (mat_path, truth_path):
        _check_target(p, overwrite)
    q = session_struct(session)
    tmp_mat, tmp_h5 = _tmp_for(mat_path), _tmp_for(truth_path)
    try:
        scipy.io.savemat(tmp_mat, {"q": q}, do_compression=True, oned_as="column")
        with h5py.File(tmp_h5, "w") as f:
            for k, v in session.attrs.items():
                f.attrs[k] = v
            f.attrs["session"] = session.name
            for key, value in session.truth.items():
                arr = np.asarray(value)
                kw = {}
                if arr.size > 64:
                    kw = {"compression": "gzip", "compression_opts": 4, "shuffle": True}
                f.create_dataset(key, data=arr, **kw)
        os.replace(tmp_mat, mat_path)
        os.replace(tmp_h5, truth_path)
    finally:
        tmp_mat.unlink(missing_ok=True)
        tmp_h5.unlink(missing_ok=True)
    return mat_path, truth_path


def write_sessions(
    sessions: dict[str, TwinSession],
    directory: str | Path,
    *,
    overwrite: bool = False,
    force_hint: str = "overwrite=True",
) -> list[Path]:
    """Write every session and the folder's ``lengths.csv``
    (:func:`imututorial.twin.writer.measured_lengths` of the analysis session) into
    ``directory``, all at once through :class:`imututorial.io.outputs.OutputFolder`:
    ``directory`` must be missing or empty, or, with ``overwrite``, hold only earlier outputs
    of imututorial (replaced once the new files are complete); any other file there stops it
    before anything is written."""
    with OutputFolder(directory, force=overwrite, force_hint=force_hint) as folder:
        for s in sessions.values():
            for p in write_session(s, folder.staging, overwrite=True):
                folder.file(p.name)
        if "analysis" in sessions:
            write_lengths(folder.file(LENGTHS_FILE), measured_lengths(sessions["analysis"]))
    return folder.written


def read_truth(path: str | Path) -> dict[str, np.ndarray]:
    """The ground truth of a twin session: a flat dict ``"group/name" -> array`` + ``attrs``."""
    import h5py

    path = Path(path)
    if not path.is_file():
        raise DataNotFoundError(f"{path}: no such file")
    out: dict = {}
    try:
        with h5py.File(path, "r") as f:

            def visit(name, obj):
                if isinstance(obj, h5py.Dataset):
                    v = obj[()]
                    out[name] = v.decode() if isinstance(v, bytes) else v

            f.visititems(visit)
            out["attrs"] = {
                k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()
            }
    except OSError as exc:
        raise DataFormatError(path, None, f"not a readable HDF5 truth file ({exc})") from exc
    if "time" not in out:
        raise DataFormatError(path, "time", "missing: not a twin truth file")
    return out
