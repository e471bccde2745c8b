"""Reading BROAD: one trial from its HDF5 or MATLAB file, the trials of a folder, their groups,
and a trial resampled to another rate.

The public data defined here is documented in the package's ``__init__``, where the API
reference reads it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Final

import numpy as np

from imututorial.errors import DataFormatError, DataNotFoundError
from imututorial.io import contract, signals

BROAD_RATE_HZ: Final[float] = 2000.0 / 7.0


@dataclass(frozen=True, eq=False)
class BroadTrial:
    """One BROAD trial, as stored (nothing removed or resampled).

    Attributes
    ----------
    name
        File stem, e.g. ``"02_undisturbed_slow_rotation_B"``.
    number
        Trial number 1-39 (the name's prefix).
    gyr : (n, 3) rad/s
        Gyroscope in the IMU frame, bias **not** removed.
    acc : (n, 3) m/s²
        Specific force (≈ +9.81 along the upward axis at rest).
    mag : (n, 3) µT
        Magnetic field.
    opt_quat : (n, 4)
        Optical reference ``q_wb`` (w, x, y, z): IMU frame → ENU earth frame; NaN rows where the
        markers were occluded.
    opt_pos : (n, 3) m
        Optical position (NaN rows where occluded).
    movement : (n,) bool
        True in the motion phase: only these samples are scored.
    rate_hz
        Sampling rate (285.714 Hz).
    path
        The file read, if any.

    The arrays are read-only.
    """

    name: str
    number: int
    gyr: np.ndarray
    acc: np.ndarray
    mag: np.ndarray
    opt_quat: np.ndarray
    opt_pos: np.ndarray
    movement: np.ndarray
    rate_hz: float
    path: Path | None = None

    @property
    def dt(self) -> float:
        """Sample period, s."""
        return 1.0 / self.rate_hz

    @property
    def n_samples(self) -> int:
        return int(self.gyr.shape[0])

    @property
    def duration_s(self) -> float:
        return self.n_samples / self.rate_hz

    def head(self, n: int) -> BroadTrial:
        """The first ``n`` samples (for quick tests; note where ``movement`` starts)."""
        return self.select(slice(0, int(n)))

    def select(self, index: slice) -> BroadTrial:
        """The trial restricted to a slice of samples."""
        return replace(
            self,
            gyr=self.gyr[index],
            acc=self.acc[index],
            mag=self.mag[index],
            opt_quat=self.opt_quat[index],
            opt_pos=self.opt_pos[index],
            movement=self.movement[index],
        )


_FIELDS: Final[dict[str, int]] = {
    "imu_gyr": 3,
    "imu_acc": 3,
    "imu_mag": 3,
    "opt_quat": 4,
    "opt_pos": 3,
}


def _read_hdf5(path: Path) -> tuple[dict[str, np.ndarray], Any]:
    import h5py  # heavy, and only for the HDF5 copy: imported when a trial is read

    try:
        fh = h5py.File(path, "r")
    except OSError as exc:
        raise DataFormatError(path, None, f"not a readable HDF5 file ({exc})") from exc
    with fh:
        raw = {}
        for key in (*_FIELDS, "movement"):
            if key not in fh:
                raise DataFormatError(path, key, "missing (expected a BROAD trial dataset)")
            obj = fh[key]
            if not isinstance(obj, h5py.Dataset):
                raise DataFormatError(path, key, "expected a dataset, found a group")
            raw[key] = obj[()]
        if "sampling_rate" not in fh.attrs:
            raise DataFormatError(path, "sampling_rate", "missing file attribute")
        rate = fh.attrs["sampling_rate"]
    return raw, rate


def _read_mat(path: Path) -> tuple[dict[str, np.ndarray], Any]:
    import scipy.io  # heavy, and only for the MATLAB copy: imported when a trial is read
    from scipy.io.matlab import MatReadError

    try:
        mat = scipy.io.loadmat(path)
    except NotImplementedError as exc:  # v7.3 (HDF5-based) files
        raise DataFormatError(path, None, f"expected a MATLAB v5 file ({exc})") from exc
    except (MatReadError, ValueError, OSError, TypeError) as exc:
        raise DataFormatError(path, None, f"not a readable MATLAB v5 file ({exc})") from exc
    raw = {}
    for key in (*_FIELDS, "movement", "sampling_rate"):
        if key not in mat:
            raise DataFormatError(path, key, "missing (expected a BROAD trial variable)")
        raw[key] = mat[key]
    rate = raw.pop("sampling_rate")
    return raw, rate


def _as_rate(path: Path, value: Any) -> float:
    arr = np.asarray(value)
    if arr.size != 1 or not np.issubdtype(arr.dtype, np.number):
        raise DataFormatError(path, "sampling_rate", f"expected one number, got {arr!r}")
    rate = float(arr.reshape(()))
    if not (math.isfinite(rate) and rate > 0):
        raise DataFormatError(path, "sampling_rate", f"expected a positive rate in Hz, got {rate}")
    return rate


def _as_movement(path: Path, value: np.ndarray, n: int) -> np.ndarray:
    arr = np.asarray(value)
    if arr.ndim == 2 and 1 in arr.shape:  # MATLAB stores (N, 1)
        arr = arr.reshape(-1)
    if arr.shape != (n,):
        raise DataFormatError(
            path, "movement", f"expected shape ({n},) or ({n}, 1), got {np.shape(value)}"
        )
    if arr.dtype == bool:
        return arr.copy()
    if not np.issubdtype(arr.dtype, np.number) or not np.isin(arr, (0, 1)).all():
        raise DataFormatError(path, "movement", "expected booleans (or 0/1 integers)")
    return arr.astype(bool)


def _check_contract(path: Path, arrays: dict[str, np.ndarray], rate: float) -> None:
    """The input contract of every reader (:mod:`imututorial.io.contract`): units, zero and
    frozen channels (BROAD's rows are uniform samples, without time stamps to check)."""
    cols = {"acc": "imu_acc", "gyro": "imu_gyr", "mag": "imu_mag"}
    acc, gyro, mag = arrays["imu_acc"], arrays["imu_gyr"], arrays["imu_mag"]
    contract.raise_first(path, contract.check_units("imu", acc, gyro, cols))
    time = np.arange(acc.shape[0]) / rate
    found = contract.check_unit("imu", time=time, acc=acc, gyro=gyro, mag=mag, columns=cols)
    contract.raise_first(path, found)


def read_trial(path: str | Path) -> BroadTrial:
    """Read one BROAD trial from a ``.hdf5`` (h5py) or ``.mat`` (scipy) file.

    Raises :class:`~imututorial.errors.DataNotFoundError` if the file does not exist and
    :class:`~imututorial.errors.DataFormatError` (naming the file and field) if its content is
    not a BROAD trial: missing fields, wrong shapes, non-finite IMU samples, non-unit reference
    quaternions, a movement mask that is not boolean, a bad sampling rate, or IMU samples that
    break the input contract of :mod:`imututorial.io.contract` (units, zero or frozen
    channels).
    """
    path = Path(path)
    if not path.is_file():
        raise DataNotFoundError(f"BROAD trial file not found: {path}")
    suffix = path.suffix.lower()
    if suffix in (".hdf5", ".h5"):
        raw, rate_raw = _read_hdf5(path)
    elif suffix == ".mat":
        raw, rate_raw = _read_mat(path)
    else:
        raise DataFormatError(path, None, "expected a .hdf5 or .mat BROAD trial file")
    n = None
    arrays: dict[str, np.ndarray] = {}
    for key, width in _FIELDS.items():
        arr = np.asarray(raw[key])
        if not np.issubdtype(arr.dtype, np.number):
            raise DataFormatError(path, key, f"expected numbers, got dtype {arr.dtype}")
        if n is None:
            n = arr.shape[0] if arr.ndim == 2 else -1
        if arr.ndim != 2 or arr.shape != (n, width) or n < 1:
            raise DataFormatError(
                path,
                key,
                f"expected shape (N, {width}) with the N of imu_gyr ({n}), got {arr.shape}",
            )
        arrays[key] = np.ascontiguousarray(arr, dtype=np.float64)
    assert n is not None
    for key in ("imu_gyr", "imu_acc", "imu_mag"):
        if not np.isfinite(arrays[key]).all():
            raise DataFormatError(path, key, "contains NaN or Inf (IMU samples must be finite)")
    q = arrays["opt_quat"]
    valid = np.isfinite(q).all(axis=1)
    if np.isinf(q).any() or (np.isnan(q).any(axis=1) & ~np.isnan(q).all(axis=1)).any():
        raise DataFormatError(path, "opt_quat", "rows must be finite or entirely NaN")
    if valid.any():
        deviation = float(np.abs(np.linalg.norm(q[valid], axis=1) - 1.0).max())
        if deviation > 1e-6:
            raise DataFormatError(
                path,
                "opt_quat",
                f"expected unit quaternions, |q| deviates from 1 by up to {deviation:.2g}",
            )
    movement = _as_movement(path, raw["movement"], n)
    rate = _as_rate(path, rate_raw)
    _check_contract(path, arrays, rate)
    stem = path.stem
    prefix = stem.split("_", 1)[0]
    number = int(prefix) if prefix.isdigit() else -1
    for arr in (*arrays.values(), movement):
        arr.setflags(write=False)
    return BroadTrial(
        name=stem,
        number=number,
        gyr=arrays["imu_gyr"],
        acc=arrays["imu_acc"],
        mag=arrays["imu_mag"],
        opt_quat=arrays["opt_quat"],
        opt_pos=arrays["opt_pos"],
        movement=movement,
        rate_hz=rate,
        path=path,
    )


def list_trials(root: str | Path) -> list[Path]:
    """The trial files under ``root`` (``data_hdf5/*.hdf5`` and ``data_mat/*.mat``).

    Sorted by trial number; a trial present in both formats is listed once (the HDF5 file).
    Raises :class:`~imututorial.errors.DataNotFoundError` if there is no trial at all.
    """
    root = Path(root)
    found: dict[str, Path] = {}
    for sub, pattern in (("data_hdf5", "*.hdf5"), ("data_mat", "*.mat")):
        for p in sorted((root / sub).glob(pattern)):
            found.setdefault(p.stem, p)
    if not found:
        raise DataNotFoundError(
            f"no BROAD trials under {root} (expected data_hdf5/*.hdf5 or data_mat/*.mat)"
        )
    return [found[k] for k in sorted(found)]


def _trials_json(root: Path) -> Path:
    for sub in ("data_hdf5", "data_mat"):
        p = root / sub / "trials.json"
        if p.is_file():
            return p
    raise DataNotFoundError(f"trials.json not found under {root}/data_hdf5 or {root}/data_mat")


def trial_groups(root: str | Path) -> dict[str, tuple[str, ...]]:
    """Trial name → its groups, from ``data_hdf5/trials.json`` (all 39 trials, present or not)."""
    path = _trials_json(Path(root))
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        trials = doc["trials"]
        return {name: tuple(str(g) for g in info["groups"]) for name, info in trials.items()}
    except (ValueError, KeyError, TypeError) as exc:
        raise DataFormatError(
            path, "trials", f"expected {{name: {{'groups': [...]}}}} ({exc})"
        ) from exc


def resample_trial(trial: BroadTrial, rate_hz: float) -> BroadTrial:
    """The trial as a ``rate_hz`` recording would have given it (:mod:`imututorial.io.signals`):
    IMU signals and positions low-passed below the new Nyquist frequency and interpolated, the
    optical reference by slerp (NaN next to an occluded sample), ``movement`` from the nearest
    sample. The name gets ``@<rate>Hz``; the number stays (its tuning half too)."""
    if rate_hz == trial.rate_hz:
        return trial
    r0 = trial.rate_hz

    def vec(x):
        return signals.resample_signal(np.asarray(x), r0, rate_hz)

    pos = np.asarray(trial.opt_pos)
    pos_ok = np.isfinite(pos).all(axis=1)
    if pos_ok.all():
        new_pos = vec(pos)
    else:  # positions are not scored: nearest sample, NaN kept
        _, t_new = signals.new_times(trial.n_samples, r0, rate_hz)
        new_pos = pos[np.clip(np.rint(t_new * r0).astype(int), 0, trial.n_samples - 1)]
    out = replace(
        trial,
        name=f"{trial.name}@{rate_hz:g}Hz",
        gyr=vec(trial.gyr),
        acc=vec(trial.acc),
        mag=vec(trial.mag),
        opt_quat=signals.resample_quaternions(np.asarray(trial.opt_quat), r0, rate_hz),
        opt_pos=new_pos,
        movement=signals.resample_mask(np.asarray(trial.movement), r0, rate_hz),
        rate_hz=float(rate_hz),
    )
    for arr in (out.gyr, out.acc, out.mag, out.opt_quat, out.opt_pos, out.movement):
        arr.setflags(write=False)
    return out
