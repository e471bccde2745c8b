"""The BROAD benchmark: reader, prescribed error metrics, peer filters and a benchmark runner.

BROAD (Laidig, Caruso, Cereatti, Seel, *Data* 6(7):72, 2021, doi:10.3390/data6070072, data
CC BY 4.0) records one IMU (gyroscope, accelerometer, magnetometer at 285.714 Hz) together with
an optical reference orientation in an **East-North-Up** earth frame. The folder layout and the
evaluation follow the dataset's README (``README.md`` of github.com/dlaidig/broad). The data is
fetched and verified by ``imututorial fetch broad`` and found by
``imututorial.io.datasets.find("broad")`` (the cache, then a reference copy beside the checkout)::

    root/data_hdf5/*.hdf5      one trial per file (h5py), plus trials.json (groups)
    root/data_mat/*.mat        the same schema as MATLAB v5 files (scipy.io.loadmat)
    root/published_results/    the dataset authors' Madgwick and Mahony results

Evaluation (9D), as prescribed: the error quaternion in the earth frame
``q_err = q_est ⊗ q_opt⁻¹``; per sample ``total = 2 acos|w|``, ``heading = 2 atan|z/w|``,
``inclination = 2 acos √(w² + z²)``; per trial the RMSE over the ``movement`` samples, rows where
the optical reference is NaN skipped, no heading offset removed; group averages are plain means
of the per-trial RMSEs over the ``trials.json`` groups.

Estimators
    An :data:`Estimator` is ``f(trial, params) -> q_est`` with ``q_est`` of shape ``(n, 4)``,
    ``(w, x, y, z)``, the orientation of the IMU frame in the ENU earth frame (``q_wb``,
    earth ← imu; see :mod:`imututorial.conventions`). It starts at the first sample and gets the
    raw gyroscope (bias not removed). :data:`PEERS` holds the published filters we compare with;
    :data:`ESTIMATORS` is the registry the benchmark runs, which starts as a copy of
    :data:`PEERS` and to which our methods add themselves (:func:`register_estimator`).

Earth frames of the peers (checked on trial 02: a wrong frame gives ≈ 90° or 180° errors)
    ``vqf``
        ``offlineVQF(...)["quat9D"]`` is earth ← imu in ENU (x = east, y = magnetic north,
        z = up), ``(w, x, y, z)``: used as is.
    ``fusion (revised Madgwick)``
        x-io Technologies' *Fusion* (package ``imufusion``), the revised AHRS of chapter 7 of
        Madgwick's thesis (not the 2010 gradient-descent filter). Its ``get_quaternion()`` is
        earth ← sensor, ``(w, x, y, z)``; the earth frame is chosen with
        ``AhrsSettings.convention``. In imufusion 1.3.3 the ``convention`` argument of the
        ``AhrsSettings(...)`` constructor is silently ignored (it stays NWU); the property setter
        works, so we set ``CONVENTION_ENU`` through it and check it.
    ``madgwick (ahrs)``
        ``ahrs.filters.Madgwick`` (ahrs 0.4.0) with the MARG update, the 2010 gradient-descent
        filter with correct magnetic reference terms. Its quaternion integrates
        ``q̇ = ½ q ⊗ ω`` (earth ← sensor), its gravity reference is +z (up) and its magnetic
        reference is ``(b_x, 0, b_z)``, i.e. x = magnetic north: the earth frame is **NWU**
        (North-West-Up), although the initial e-compass quaternion is requested with
        ``frame='NED'`` (that function's NED branch builds north, west, up rows, consistent with
        the filter). We convert with ``q_ENU←b = q_z(+90°) ⊗ q_NWU←b``.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Final

import numpy as np
import pandas as pd

from imututorial.conventions import GRAVITY
from imututorial.errors import ConfigurationError, DataFormatError, DataNotFoundError
from imututorial.rotations import quaternion as quat

__all__ = [
    "ALL_AVAILABLE",
    "BROAD_RATE_HZ",
    "ESTIMATORS",
    "GROUP_ORDER",
    "OURS",
    "OURS_6D",
    "OUR_DEFAULTS",
    "PEERS",
    "PEERS_6D",
    "PEER_DEFAULTS",
    "Q_ENU_NWU",
    "SUFFIX_6D",
    "TUNED",
    "TUNING_HALVES",
    "BroadTrial",
    "Estimator",
    "group_table",
    "list_trials",
    "orientation_errors",
    "our_params",
    "published_group_averages",
    "published_results",
    "read_trial",
    "references",
    "register_estimator",
    "resample_trial",
    "resolve_estimators",
    "run_benchmark",
    "trial_groups",
    "trial_rmse",
    "tuned_params",
    "tuning_half",
]

#: BROAD's sampling rate, Hz (2000/7).
BROAD_RATE_HZ: Final[float] = 2000.0 / 7.0
#: The groups of ``trials.json`` in its order (motion, speed, breaks, disturbance).
GROUP_ORDER: Final[tuple[str, ...]] = (
    "all_trials",
    "undisturbed",
    "rotation",
    "translation",
    "combined",
    "slow",
    "fast",
    "no_breaks",
    "with_breaks",
    "disturbed",
    "tapping",
    "vibration",
    "stationary_magnet",
    "attached_magnet",
    "office_environment",
    "mixed",
)
#: Label :func:`group_table` gives the ``all_trials`` group: the mean over the trials present.
ALL_AVAILABLE: Final[str] = "all available"
#: Rotation from NWU to ENU earth coordinates, +90° about z (``v_ENU = q ⊗ v_NWU ⊗ q*``).
Q_ENU_NWU: Final[np.ndarray] = np.array([math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])

_ERROR_COLUMNS: Final[tuple[str, ...]] = ("total_deg", "heading_deg", "inclination_deg")


# --------------------------------------------------------------------------------------------
# Reading trials
# --------------------------------------------------------------------------------------------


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
    import h5py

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
    import scipy.io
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


def read_trial(path: str | Path) -> BroadTrial:
    """Read one BROAD trial from a ``.hdf5`` (h5py) or ``.mat`` (scipy) file.

    Raises :class:`~imututorial.errors.DataNotFoundError` if the file does not exist and
    :class:`~imututorial.errors.DataFormatError` (naming the file and field) if its content is
    not a BROAD trial: missing fields, wrong shapes, non-finite IMU samples, non-unit reference
    quaternions, a movement mask that is not boolean, a bad sampling rate.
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


# --------------------------------------------------------------------------------------------
# Errors (the prescribed evaluation)
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# Estimators
# --------------------------------------------------------------------------------------------

#: ``f(trial, params) -> q_est`` (n, 4) wxyz, ENU earth ← imu, from the first sample.
Estimator = Callable[[BroadTrial, Mapping[str, float]], np.ndarray]

#: The default parameters of each peer (one common set for all trials, as the headline figure
#: of BROAD prescribes). Documented in the functions below.
PEER_DEFAULTS: Final[dict[str, dict[str, float]]] = {
    # vqf: the library's own defaults (VQFParams: tauAcc = 3 s, tauMag = 9 s, bias estimation,
    # rest detection and magnetic disturbance rejection on). Any VQFParams field may be given.
    "vqf": {},
    # Fusion: gain 0.5 is the library default (and x-io's examples). Rejection, recovery timeout
    # and gyroscope range default to 0 = disabled in imufusion 1.3.3; x-io's advanced example
    # uses acceleration/magnetic rejection 10° and a 5 s timeout, which may be passed here.
    "fusion (revised Madgwick)": {
        "gain": 0.5,
        "gyroscope_range": 0.0,
        "acceleration_rejection": 0.0,
        "magnetic_rejection": 0.0,
        "rejection_timeout": 0.0,
    },
    # Madgwick: beta = 0.12, the common parameter of BROAD's published Madgwick result (whose
    # implementation has a factor-2 error in the magnetic reference terms; ahrs's has not, so
    # this beta is a reference point, not that result's optimum for this filter).
    "madgwick (ahrs)": {"beta": 0.12},
}


def _merge(name: str, params: Mapping[str, float] | None) -> dict[str, float]:
    merged = dict(PEER_DEFAULTS[name])
    if params:
        if name != "vqf":
            unknown = set(params) - set(merged)
            if unknown:
                raise ConfigurationError(
                    f"{name}: unknown parameter(s) {sorted(unknown)}; "
                    f"expected some of {sorted(merged)}"
                )
        merged.update(params)
    return merged


def _vqf(trial: BroadTrial, params: Mapping[str, float]) -> np.ndarray:
    """VQF (Laidig & Seel 2023), offline variant, 9D: ``offlineVQF(...)["quat9D"]`` (ENU)."""
    from vqf import offlineVQF

    p = _merge("vqf", params)
    out = offlineVQF(
        np.ascontiguousarray(trial.gyr, dtype=np.float64),
        np.ascontiguousarray(trial.acc, dtype=np.float64),
        np.ascontiguousarray(trial.mag, dtype=np.float64),
        trial.dt,
        p or None,
    )
    return np.asarray(out["quat9D"], dtype=float)


def _fusion(trial: BroadTrial, params: Mapping[str, float]) -> np.ndarray:
    """x-io Fusion (imufusion), revised Madgwick AHRS, ENU, gyro deg/s, acc in g, mag µT.

    Starts from the identity with Fusion's own start-up phase (gain ramped from 10 to ``gain``
    over 3 s); no bias estimation (imufusion's separate ``Bias`` object is not used).
    """
    ahrs, gyr, acc = _fusion_ahrs(trial, params)
    mag = np.ascontiguousarray(trial.mag)
    q = np.empty((trial.n_samples, 4))
    for i in range(trial.n_samples):
        ahrs.update(gyr[i], acc[i], mag[i])
        q[i] = ahrs.get_quaternion()
    return q


def _fusion_ahrs(trial: BroadTrial, params: Mapping[str, float]):
    """A Fusion ``Ahrs`` set up for ``trial`` (ENU, the trial's exact period), and the trial's
    gyro (deg/s) and accelerometer (g) as Fusion takes them."""
    import imufusion

    p = _merge("fusion (revised Madgwick)", params)
    settings = imufusion.AhrsSettings(
        sample_rate=trial.rate_hz,
        gain=p["gain"],
        gyroscope_range=p["gyroscope_range"],
        acceleration_rejection=p["acceleration_rejection"],
        magnetic_rejection=p["magnetic_rejection"],
        rejection_timeout=p["rejection_timeout"],
    )
    # the constructor ignores `convention` in imufusion 1.3.3: use the setter and check it
    settings.convention = imufusion.CONVENTION_ENU
    if settings.convention != imufusion.CONVENTION_ENU:
        raise RuntimeError("imufusion: could not select the ENU earth convention")
    ahrs = imufusion.Ahrs()
    ahrs.set_settings(settings)
    ahrs.set_sample_period(trial.dt)  # settings hold the rate as float32; use the exact period
    gyr = np.ascontiguousarray(np.degrees(trial.gyr))
    acc = np.ascontiguousarray(trial.acc / GRAVITY)
    return ahrs, gyr, acc


def _madgwick_ahrs(trial: BroadTrial, params: Mapping[str, float]) -> np.ndarray:
    """``ahrs.filters.Madgwick`` MARG (pure Python, ≈ 60-100 µs/sample), NWU → ENU.

    ahrs initialises with its e-compass quaternion of the first sample and processes every
    following sample (its ``q0`` argument is ignored for MARG).
    """
    from ahrs.filters import Madgwick

    p = _merge("madgwick (ahrs)", params)
    filt = Madgwick(
        gyr=np.array(trial.gyr),
        acc=np.array(trial.acc),
        mag=np.array(trial.mag),
        frequency=trial.rate_hz,
        gain=p["beta"],
    )
    return quat.multiply(Q_ENU_NWU, np.asarray(filt.Q, dtype=float))


#: The published filters we compare with (name → estimator); see the module docstring.
PEERS: Final[dict[str, Estimator]] = {
    "vqf": _vqf,
    "fusion (revised Madgwick)": _fusion,
    "madgwick (ahrs)": _madgwick_ahrs,
}

# --------------------------------------------------------------------------------------------
# 6D peers (no magnetometer: only the inclination is meaningful)
# --------------------------------------------------------------------------------------------


def _vqf_6d(trial: BroadTrial, params: Mapping[str, float]) -> np.ndarray:
    """VQF offline, 6D: ``offlineVQF(gyr, acc, None, ...)["quat6D"]`` (heading from the gyro)."""
    from vqf import offlineVQF

    p = _merge("vqf", params)
    out = offlineVQF(
        np.ascontiguousarray(trial.gyr, dtype=np.float64),
        np.ascontiguousarray(trial.acc, dtype=np.float64),
        None,
        trial.dt,
        p or None,
    )
    return np.asarray(out["quat6D"], dtype=float)


def _fusion_6d(trial: BroadTrial, params: Mapping[str, float]) -> np.ndarray:
    """x-io Fusion without the magnetometer (``update_no_magnetometer``), ENU, as ``_fusion``."""
    ahrs, gyr, acc = _fusion_ahrs(trial, params)
    q = np.empty((trial.n_samples, 4))
    for i in range(trial.n_samples):
        ahrs.update_no_magnetometer(gyr[i], acc[i])
        q[i] = ahrs.get_quaternion()
    return q


def _madgwick_ahrs_6d(trial: BroadTrial, params: Mapping[str, float]) -> np.ndarray:
    """``ahrs.filters.Madgwick`` IMU update (gyro and accelerometer only)."""
    from ahrs.filters import Madgwick

    p = _merge("madgwick (ahrs)", params)
    filt = Madgwick(
        gyr=np.array(trial.gyr), acc=np.array(trial.acc), frequency=trial.rate_hz, gain=p["beta"]
    )
    return np.asarray(filt.Q, dtype=float)


#: Suffix of the 6D estimators' names (``"vqf 6D"``, ``"m3-pure 6D"``).
SUFFIX_6D: Final[str] = " 6D"

#: The peers without the magnetometer — score their inclination only (the heading drifts).
PEERS_6D: Final[dict[str, Estimator]] = {
    "vqf" + SUFFIX_6D: _vqf_6d,
    "fusion (revised Madgwick)" + SUFFIX_6D: _fusion_6d,
    "madgwick (ahrs)" + SUFFIX_6D: _madgwick_ahrs_6d,
}

# --------------------------------------------------------------------------------------------
# Our methods' per-segment estimators on BROAD (one unit: no chain, so 3-perfect does not apply)
# --------------------------------------------------------------------------------------------

#: The fixed (untuned) settings of our methods on BROAD, over ``Params.robust()`` (``"pure"``
#: for method 3): the decoupled aiding with VQF's magnetic rejection and, for methods 1 and 2,
#: the exact rotation in the transition and no QUEST continuity rule. With the continuity rule
#: the authors' ``questdebug`` locks onto a wrong eigenvector on long BROAD trials (the Berlin
#: dip of ≈ 68° makes ĝ and m̂ nearly parallel): the robust presets switch it off.
OUR_DEFAULTS: Final[dict[str, dict[str, float | bool | str]]] = {
    "m1": {},
    "m2": {},
    "m3-pure": {},
    "m6": {},
}

#: The trials of each tuning half — BROAD's trial numbers sorted and dealt alternately (so that
#: both halves hold every kind of motion and disturbance). Trials missing from the stored copy
#: simply do not take part.
TUNING_HALVES: Final[dict[str, tuple[int, ...]]] = {
    "A": tuple(range(1, 40, 2)),
    "B": tuple(range(2, 40, 2)),
}

#: The common parameter set of each method tuned on one half of the trials (BROAD's rule — one
#: set for all trials), by ``benchmarks/bench_broad.py --tune --split`` (its ``TUNE_GRIDS``,
#: the lowest mean 9D total RMSE over that half; the log of every setting is written to
#: ``_build/benchmarks/broad_tuning.csv``). A trial is always run with the set tuned on the
#: **other** half (:func:`tuned_params`): every BROAD number of our methods is out of sample.
#: Both halves chose the same value for methods 2 and 3; method 2's ``r_quat`` is the lowest
#: value of its grid (a lower one may be better, not tried). Method 6 (method 3-pure forward
#: and backward, fused) was tuned the same way (``--tune --estimators m6``, τ of 2-32 s):
#: half A chose 16 s, half B 8 s; out of sample 2.82° (half A) and 2.38° (half B) total.
TUNED: Final[dict[str, dict[str, dict[str, float]]]] = {
    "A": {
        "m1": {"kg": 100000.0, "km": 3000.0},
        "m2": {"r_quat": 1e-05, "q_omega": 3.0},
        "m3-pure": {"tau": 8.0},
        "m6": {"tau": 16.0},
    },
    "B": {
        "m1": {"kg": 100000.0, "km": 300.0},
        "m2": {"r_quat": 1e-05, "q_omega": 3.0},
        "m3-pure": {"tau": 8.0},
        "m6": {"tau": 8.0},
    },
}


def tuning_half(trial: BroadTrial | int) -> str:
    """``"A"`` or ``"B"``: the tuning half that holds ``trial`` (a trial or its number)."""
    number = trial if isinstance(trial, int | np.integer) else trial.number
    for half, members in TUNING_HALVES.items():
        if int(number) in members:
            return half
    raise ConfigurationError(f"trial number {number} is in no tuning half (1-39 expected)")


def tuned_params(name: str, trial: BroadTrial | int) -> dict[str, float]:
    """The parameters ``name`` (``"m1"``, ``"m2"``, ``"m3-pure"``, with or without the 6D
    suffix) uses on ``trial`` by default: the set tuned on the half **not** holding it (for a
    trial outside BROAD's numbers 1-39, e.g. one's own recording, the set tuned on half A:
    out of sample too)."""
    base = name.removesuffix(SUFFIX_6D)
    number = trial if isinstance(trial, int | np.integer) else trial.number
    if not 1 <= int(number) <= 39:
        return dict(TUNED["A"][base])
    other = "B" if tuning_half(trial) == "A" else "A"
    return dict(TUNED[other][base])


def references(trial: BroadTrial) -> tuple[np.ndarray, np.ndarray, slice]:
    """World references for our methods on a BROAD trial, and its initial rest.

    Gravity: ENU up ``(0, 0, 1)`` (the accelerometer reads +g up). Field: ``(0, cos δ, −sin δ)``
    (magnetic north = ENU y, dip δ from the median angle between accelerometer and
    magnetometer over the samples whose ‖acc‖ is within 5 % of g; BROAD gives no local dip).
    Rest: the samples before the first movement sample (at most 5 s), for covariances.
    """
    acc, mag = np.asarray(trial.acc), np.asarray(trial.mag)
    na, nm = np.linalg.norm(acc, axis=1), np.linalg.norm(mag, axis=1)
    ok = (np.abs(na - GRAVITY) < 0.05 * GRAVITY) & (nm > 0)
    if not ok.any():
        ok = (na > 0) & (nm > 0)
    cos_t = np.einsum("ij,ij->i", acc[ok], mag[ok]) / (na[ok] * nm[ok])
    dip = float(np.arccos(np.clip(np.median(cos_t), -1.0, 1.0))) - np.pi / 2
    m_ref = np.array([0.0, np.cos(dip), -np.sin(dip)])
    moving = np.flatnonzero(trial.movement)
    first = int(moving[0]) if moving.size else trial.n_samples
    rest = slice(0, max(10, min(first, round(5.0 / trial.dt))))
    return np.array([0.0, 0.0, 1.0]), m_ref, rest


def our_params(name: str, trial: BroadTrial | int | None, params: Mapping[str, Any] | None):
    """The ``Params`` our estimator ``name`` runs with on ``trial``: ``Params.robust()``
    (``"pure"`` for method 3), :data:`OUR_DEFAULTS`, the out-of-sample :func:`tuned_params`
    (none if ``trial`` is ``None``), then ``params``; the 6D names set ``magnetometer=False``."""
    import dataclasses

    from imututorial.methods import m1_kf_quest, m2_quat_ekf, m3_complementary

    base_name = name.removesuffix(SUFFIX_6D)
    modules = {"m1": m1_kf_quest, "m2": m2_quat_ekf, "m3-pure": m3_complementary}
    cls = modules.get(base_name, m3_complementary).Params  # m6: method 3's, both directions
    base = cls.robust("pure") if base_name in ("m3-pure", "m6") else cls.robust()
    tuned = {} if trial is None else tuned_params(base_name, trial)
    merged = {**OUR_DEFAULTS[base_name], **tuned, **(params or {})}
    if name.endswith(SUFFIX_6D):
        merged["magnetometer"] = False
    fields = {f.name for f in dataclasses.fields(base)}
    unknown = set(merged) - fields
    if unknown:
        raise ConfigurationError(f"{name}: unknown parameter(s) {sorted(unknown)}")
    return dataclasses.replace(base, **merged)


def _signals(trial: BroadTrial, six_d: bool = False):
    from imututorial.arm import SegmentSignals

    mag = np.zeros_like(trial.acc) if six_d else np.asarray(trial.mag)
    return SegmentSignals(np.asarray(trial.acc), np.asarray(trial.gyr), mag)


def _m1_run(name: str, trial: BroadTrial, params: Mapping[str, float]) -> np.ndarray:
    """Method 1 (KF on g, m + attitude); R from the covariances of the trial's initial rest."""
    from imututorial.methods import m1_kf_quest as m1

    g_ref, m_ref, rest = references(trial)
    p = our_params(name, trial, params)
    six_d = not p.magnetometer
    q, _, _ = m1.orientation(
        _signals(trial, six_d),
        g_ref,
        None if six_d else m_ref,
        p,
        dt=trial.dt,
        cov_acc=np.cov(np.asarray(trial.acc)[rest].T),
        cov_mag=np.cov(np.asarray(trial.mag)[rest].T),
    )
    return q


def _m2_run(name: str, trial: BroadTrial, params: Mapping[str, float]) -> np.ndarray:
    """Method 2 (quaternion EKF); its attitude measured against the world references."""
    import dataclasses

    from imututorial.methods import m2_quat_ekf as m2

    g_ref, m_ref, rest = references(trial)
    p = dataclasses.replace(our_params(name, trial, params), quest_reference="world")
    six_d = not p.magnetometer
    q, _, _ = m2.orientation(
        _signals(trial, six_d),
        g_ref,
        None if six_d else m_ref,
        p,
        dt=trial.dt,
        cov_gyro=np.cov(np.asarray(trial.gyr)[rest].T),
    )
    return q


def _m3_run(name: str, trial: BroadTrial, params: Mapping[str, float]) -> np.ndarray:
    """Method 3-pure (complementary filter), no pre-filter, from the first attitude."""
    from imututorial.methods import m3_complementary as m3

    g_ref, m_ref, _ = references(trial)
    p = our_params(name, trial, params)
    six_d = not p.magnetometer
    sig = _signals(trial, six_d)
    return m3.orientation(sig, g_ref, None if six_d else m_ref, p, dt=trial.dt).q


def _m6_run(name: str, trial: BroadTrial, params: Mapping[str, float]) -> np.ndarray:
    """Method 6 on one unit: method 3-pure forward and backward, fused
    (:func:`imututorial.methods.m6_smoother.orientation`)."""
    from imututorial.methods import m6_smoother as m6

    g_ref, m_ref, _ = references(trial)
    p = our_params(name, trial, params)
    six_d = not p.magnetometer
    sig = _signals(trial, six_d)
    return m6.orientation(sig, g_ref, None if six_d else m_ref, p, dt=trial.dt)


def _estimator(run: Callable[..., np.ndarray], name: str) -> Estimator:
    def estimator(trial: BroadTrial, params: Mapping[str, float]) -> np.ndarray:
        return run(name, trial, params)

    estimator.__name__ = f"broad_{name.replace(' ', '_').replace('-', '_')}"
    estimator.__doc__ = run.__doc__
    return estimator


_RUNS: Final[dict[str, Callable[..., np.ndarray]]] = {
    "m1": _m1_run,
    "m2": _m2_run,
    "m3-pure": _m3_run,
    "m6": _m6_run,
}

#: Our methods' estimators, 9D (registered in :data:`ESTIMATORS` beside the peers); their
#: default parameters on a trial are :func:`our_params` (tuned on the other half).
OURS: Final[dict[str, Estimator]] = {name: _estimator(run, name) for name, run in _RUNS.items()}
#: The same without the magnetometer (``magnetometer=False``).
OURS_6D: Final[dict[str, Estimator]] = {
    name + SUFFIX_6D: _estimator(run, name + SUFFIX_6D) for name, run in _RUNS.items()
}

#: The benchmark's registry — the peers and our methods, 9D and 6D; more can be added with
#: :func:`register_estimator`.
ESTIMATORS: dict[str, Estimator] = {**PEERS, **OURS, **PEERS_6D, **OURS_6D}


def resample_trial(trial: BroadTrial, rate_hz: float) -> BroadTrial:
    """The trial as a ``rate_hz`` recording would have given it (:mod:`imututorial.io.signals`):
    IMU signals and positions low-passed below the new Nyquist frequency and interpolated, the
    optical reference by slerp (NaN next to an occluded sample), ``movement`` from the nearest
    sample. The name gets ``@<rate>Hz``; the number stays (its tuning half too)."""
    from imututorial.io import signals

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


def register_estimator(name: str, estimator: Estimator, *, overwrite: bool = False) -> Estimator:
    """Add ``estimator`` to :data:`ESTIMATORS` under ``name`` (each name once unless ``overwrite``).

    Returns the estimator, so it can be used as ``register_estimator("m1", f)`` at import time.
    """
    if not callable(estimator):
        raise ConfigurationError(f"estimator {name!r} is not callable")
    current = ESTIMATORS.get(name)
    if current is not None and current is not estimator and not overwrite:
        raise ConfigurationError(f"estimator {name!r} is registered twice")
    ESTIMATORS[name] = estimator
    return estimator


def resolve_estimators(
    names: Iterable[str] | None, registry: Mapping[str, Estimator] | None = None
) -> dict[str, Estimator]:
    """Pick estimators by name: exact names or unambiguous case-insensitive prefixes.

    A prefix that matches an estimator and variants of it whose names extend it (``"fusion"``:
    ``"fusion (revised Madgwick)"`` and ``"fusion (revised Madgwick) 6D"``) picks the shortest,
    the 9D estimator; ask for the variant by a longer prefix. ``None`` selects the whole
    registry (default :data:`ESTIMATORS`).
    """
    registry = ESTIMATORS if registry is None else registry
    if names is None:
        return dict(registry)
    chosen: dict[str, Estimator] = {}
    for want in names:
        if want in registry:
            chosen[want] = registry[want]
            continue
        hits = [k for k in registry if k.lower().startswith(want.lower())]
        base = min(hits, key=len, default=None)
        if base is not None and all(h.startswith(base) for h in hits):
            hits = [base]  # an estimator and its variants (e.g. its 6D twin): the estimator
        if len(hits) != 1:
            what = "matches none" if not hits else f"is ambiguous ({', '.join(hits)})"
            raise ConfigurationError(
                f"estimator {want!r} {what}; registered: {', '.join(registry)}"
            )
        chosen[hits[0]] = registry[hits[0]]
    return chosen


# --------------------------------------------------------------------------------------------
# Benchmark
# --------------------------------------------------------------------------------------------


def _select_trials(files: Sequence[Path], trials: Iterable[int | str | Path] | None) -> list[Path]:
    if trials is None:
        return list(files)
    by_name = {p.stem: p for p in files}
    by_number = {int(p.stem[:2]): p for p in files if p.stem[:2].isdigit()}
    out: list[Path] = []
    for t in trials:
        if isinstance(t, Path):
            p = t
        elif isinstance(t, int | np.integer) or (isinstance(t, str) and t.isdigit()):
            p = by_number.get(int(t))
            if p is None:
                raise DataNotFoundError(
                    f"BROAD trial {int(t)} is not available; available: {sorted(by_number)}"
                )
        else:
            p = by_name.get(str(t))
            if p is None:
                raise DataNotFoundError(f"BROAD trial {t!r} is not available")
        if p not in out:
            out.append(p)
    return out


def run_benchmark(
    root: str | Path,
    estimators: Mapping[str, Estimator],
    params: Mapping[str, Mapping[str, float]] | None = None,
    *,
    trials: Iterable[int | str | Path] | None = None,
    progress: bool = True,
    rate_hz: float | None = None,
) -> pd.DataFrame:
    """Run every estimator on every trial and score it (long format, one row per pair).

    Parameters
    ----------
    root
        The BROAD folder (``data_hdf5/``, ``data_mat/``).
    estimators
        Name → :data:`Estimator` (e.g. :data:`ESTIMATORS` or :data:`PEERS`).
    params
        Name → parameter mapping passed to that estimator (one common set for all trials);
        estimators not named get an empty mapping (their defaults).
    trials
        Subset: trial numbers, names or paths (default: all available).
    progress
        Show a tqdm progress bar.
    rate_hz
        Resample every trial to this rate first (:func:`resample_trial`); ``None``: as stored.

    Returns
    -------
    pandas.DataFrame
        Columns ``estimator, trial, number, groups`` (``;``-joined), ``total_deg,
        heading_deg, inclination_deg`` (RMSE), ``runtime_s`` (estimator call only, not
        reading), ``n_samples, n_scored``.
    """
    from tqdm import tqdm  # text bar: tqdm.auto would make ipywidgets in the book (offline)

    root = Path(root)
    params = params or {}
    unknown = set(params) - set(estimators)
    if unknown:
        raise ConfigurationError(f"parameters given for unknown estimator(s) {sorted(unknown)}")
    files = _select_trials(list_trials(root), trials)
    groups = trial_groups(root)
    rows = []
    bar = tqdm(total=len(files) * len(estimators), disable=not progress, unit="run")
    try:
        for path in files:
            trial = read_trial(path)
            if rate_hz is not None:
                trial = resample_trial(trial, rate_hz)
            for name, estimator in estimators.items():
                bar.set_postfix_str(f"{trial.number:02d} {name}")
                t0 = time.perf_counter()
                q_est = estimator(trial, params.get(name, {}))
                runtime = time.perf_counter() - t0
                q_est = np.asarray(q_est, dtype=float)
                if q_est.shape != (trial.n_samples, 4):
                    raise ConfigurationError(
                        f"estimator {name!r} returned shape {q_est.shape} "
                        f"for {trial.name}, expected ({trial.n_samples}, 4)"
                    )
                scores = trial_rmse(q_est, trial)
                rows.append(
                    {
                        "estimator": name,
                        "trial": trial.name,
                        "number": trial.number,
                        "groups": ";".join(groups.get(path.stem, ("all_trials",))),
                        **{c: scores[c] for c in _ERROR_COLUMNS},
                        "runtime_s": runtime,
                        "n_samples": trial.n_samples,
                        "n_scored": scores["n_scored"],
                    }
                )
                bar.update()
    finally:
        bar.close()
    return pd.DataFrame(rows)


def group_table(df: pd.DataFrame) -> pd.DataFrame:
    """Per-estimator group averages of the per-trial RMSEs (means, as BROAD reports them).

    ``df`` is :func:`run_benchmark`'s output (or :func:`published_results`). The ``all_trials``
    group is labelled :data:`ALL_AVAILABLE`: it is the mean over the trials in ``df``, not over
    all 39. Groups with no trial in ``df`` are left out; ``n_trials`` says how many were averaged.
    Columns: ``estimator, group, n_trials, total_deg, heading_deg, inclination_deg`` (and
    ``runtime_s``, the sum, if present).
    """
    exploded = df.assign(group=df["groups"].str.split(";")).explode("group")
    has_runtime = "runtime_s" in df and df["runtime_s"].notna().any()
    rows = []
    for est, sub in exploded.groupby("estimator", sort=False):
        present = list(dict.fromkeys(sub["group"]))
        order = [g for g in GROUP_ORDER if g in present] + [
            g for g in present if g not in GROUP_ORDER
        ]
        for g in order:
            s = sub[sub["group"] == g]
            row = {
                "estimator": est,
                "group": ALL_AVAILABLE if g == "all_trials" else g,
                "n_trials": int(s["trial"].nunique()),
                **{c: float(s[c].mean()) for c in _ERROR_COLUMNS},
            }
            if has_runtime:
                row["runtime_s"] = float(s["runtime_s"].sum())
            rows.append(row)
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------------------------
# Published reference (the dataset authors' results)
# --------------------------------------------------------------------------------------------

_PUBLISHED: Final[dict[str, str]] = {
    "madgwick": "published Madgwick",  # beta = 0.12, factor-2 error in the magnetic terms
    "mahony": "published Mahony",  # Kp = 0.74, Ki = 0.0012
}


def _published_json(root: Path, which: str) -> tuple[Path, dict]:
    path = root / "published_results" / f"results_{which}_average_rmse.json"
    if not path.is_file():
        raise DataNotFoundError(f"published BROAD results not found: {path}")
    try:
        return path, json.loads(path.read_text(encoding="utf-8"))
    except ValueError as exc:
        raise DataFormatError(path, None, f"not valid JSON ({exc})") from exc


def published_results(root: str | Path, *, available_only: bool = True) -> pd.DataFrame:
    """The dataset authors' per-trial Madgwick and Mahony RMSEs (common parameter set, 9D).

    Same columns as :func:`run_benchmark` (``runtime_s`` NaN), estimators ``"published
    Madgwick"`` (β = 0.12) and ``"published Mahony"`` (Kp = 0.74, Ki = 0.0012).
    ``available_only`` keeps only the trials present under ``root`` so that :func:`group_table`
    averages over the same trials as ours. These are the numbers of all
    39 trials of the original dataset, computed with the authors' Madgwick, which has a known
    factor-2 error in its magnetic reference terms.
    """
    root = Path(root)
    groups = trial_groups(root)
    available = {p.stem for p in list_trials(root)} if available_only else None
    rows = []
    for which, label in _PUBLISHED.items():
        path, doc = _published_json(root, which)
        try:
            for name, res in doc["trials"].items():
                if available is not None and name not in available:
                    continue
                vals = res["tagp_parameters"]
                rows.append(
                    {
                        "estimator": label,
                        "trial": name,
                        "number": int(name[:2]),
                        "groups": ";".join(groups.get(name, ("all_trials",))),
                        **{c: float(vals[f"{c[:-4]}_rmse_deg"]) for c in _ERROR_COLUMNS},
                        "runtime_s": np.nan,
                    }
                )
        except (KeyError, TypeError, ValueError) as exc:
            raise DataFormatError(path, "trials", f"unexpected layout ({exc})") from exc
    return pd.DataFrame(rows)


def published_group_averages(root: str | Path) -> pd.DataFrame:
    """The authors' published group averages over **all 39 trials** (``groups`` of the JSON).

    Columns as :func:`group_table` (``n_trials`` from ``trials.json``); ``all_trials`` is kept
    under its own name since it is not an average over the available trials.
    """
    root = Path(root)
    members = trial_groups(root)
    rows = []
    for which, label in _PUBLISHED.items():
        path, doc = _published_json(root, which)
        try:
            for g, res in doc["groups"].items():
                vals = res["tagp_parameters"]
                rows.append(
                    {
                        "estimator": label,
                        "group": g,
                        "n_trials": sum(g in gs for gs in members.values()),
                        **{c: float(vals[f"{c[:-4]}_rmse_deg"]) for c in _ERROR_COLUMNS},
                    }
                )
        except (KeyError, TypeError, ValueError) as exc:
            raise DataFormatError(path, "groups", f"unexpected layout ({exc})") from exc
    return pd.DataFrame(rows)
