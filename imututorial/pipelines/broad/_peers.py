"""The published filters we compare with on BROAD (vqf, x-io Fusion, ahrs's Madgwick), 9D and
6D, each as an :data:`~imututorial.pipelines.broad.Estimator` in the ENU earth frame.

The public data defined here is documented in the package's ``__init__``, where the API
reference reads it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Final

import numpy as np

from imututorial.conventions import GRAVITY
from imututorial.errors import ConfigurationError
from imututorial.rotations import quaternion as quat

from ._reader import BroadTrial

Q_ENU_NWU: Final[np.ndarray] = np.array([math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])

Estimator = Callable[[BroadTrial, Mapping[str, float]], np.ndarray]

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
    from vqf import offlineVQF  # a peer's library, not a dependency of the package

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
    import imufusion  # a peer's library, not a dependency of the package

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
    from ahrs.filters import Madgwick  # a peer's library, not a dependency of the package

    p = _merge("madgwick (ahrs)", params)
    filt = Madgwick(
        gyr=np.array(trial.gyr),
        acc=np.array(trial.acc),
        mag=np.array(trial.mag),
        frequency=trial.rate_hz,
        gain=p["beta"],
    )
    return quat.multiply(Q_ENU_NWU, np.asarray(filt.Q, dtype=float))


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
    from vqf import offlineVQF  # a peer's library, not a dependency of the package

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
    from ahrs.filters import Madgwick  # a peer's library, not a dependency of the package

    p = _merge("madgwick (ahrs)", params)
    filt = Madgwick(
        gyr=np.array(trial.gyr), acc=np.array(trial.acc), frequency=trial.rate_hz, gain=p["beta"]
    )
    return np.asarray(filt.Q, dtype=float)


SUFFIX_6D: Final[str] = " 6D"

PEERS_6D: Final[dict[str, Estimator]] = {
    "vqf" + SUFFIX_6D: _vqf_6d,
    "fusion (revised Madgwick)" + SUFFIX_6D: _fusion_6d,
    "madgwick (ahrs)" + SUFFIX_6D: _madgwick_ahrs_6d,
}
