"""Resampling IMU signals and reference orientations to another rate (with anti-aliasing).

What another sensor at a lower rate would have delivered, to test that a method's parameters
transfer between rates (e.g. BROAD's 285.7 Hz recordings at 100 and 40 Hz):

* :func:`resample_signal`: vector signals (gyro, acc, mag, positions). Downsampling first
  low-passes with a zero-phase Butterworth filter (``sosfiltfilt``, order 4) whose cut-off is
  ``cutoff_fraction`` (0.8) of the **new** Nyquist frequency, so that content above it cannot
  alias; then every signal is linearly interpolated at the new sample times. Upsampling only
  interpolates.
* :func:`resample_quaternions`: orientations by spherical linear interpolation (slerp) between
  the two neighbouring samples (sign-matched, so ``q`` and ``−q`` rows do not matter); a new
  sample next to a NaN row (an occluded optical reference) is NaN.
* :func:`resample_mask`: boolean masks by the nearest old sample.

The new grid is ``t₀ + k / rate`` up to the last old time.
"""

from __future__ import annotations

import math

import numpy as np

from imututorial.errors import ConfigurationError
from imututorial.rotations import quaternion as quat

__all__ = [
    "new_times",
    "resample_mask",
    "resample_quaternions",
    "resample_signal",
]


def _check_rates(rate_hz: float, new_rate_hz: float) -> None:
    for name, r in (("rate_hz", rate_hz), ("new_rate_hz", new_rate_hz)):
        if not (isinstance(r, int | float) and math.isfinite(r) and r > 0):
            raise ConfigurationError(f"{name} must be a positive rate in Hz, got {r!r}")


def new_times(n: int, rate_hz: float, new_rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Old and new sample times (s, from 0) for ``n`` samples at ``rate_hz``."""
    _check_rates(rate_hz, new_rate_hz)
    t_old = np.arange(n) / rate_hz
    t_end = t_old[-1] if n else 0.0
    m = math.floor(t_end * new_rate_hz + 1e-9) + 1 if n else 0
    return t_old, np.arange(m) / new_rate_hz


def resample_signal(
    x: np.ndarray,
    rate_hz: float,
    new_rate_hz: float,
    *,
    cutoff_fraction: float = 0.8,
    order: int = 4,
) -> np.ndarray:
    """``x`` (n, k) sampled at ``rate_hz`` → (m, k) at ``new_rate_hz`` (module docstring).

    Raises :class:`~imututorial.errors.ConfigurationError` for non-finite samples (repair them
    first), bad rates or a cut-off fraction outside (0, 1).
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 2:
        raise ConfigurationError(f"resample_signal: expected an (n, k) array, got {x.shape}")
    if not np.isfinite(x).all():
        raise ConfigurationError("resample_signal: the signal has NaN or Inf samples")
    if not 0.0 < cutoff_fraction < 1.0:
        raise ConfigurationError(f"cutoff_fraction must be in (0, 1), got {cutoff_fraction}")
    t_old, t_new = new_times(x.shape[0], rate_hz, new_rate_hz)
    y = x
    if new_rate_hz < rate_hz and x.shape[0] > 3 * (2 * order + 1):
        from scipy.signal import butter, sosfiltfilt

        wn = cutoff_fraction * new_rate_hz / rate_hz  # cut-off / old Nyquist
        sos = butter(order, wn, output="sos")
        y = sosfiltfilt(sos, x, axis=0)
    return np.stack([np.interp(t_new, t_old, y[:, c]) for c in range(x.shape[1])], axis=1)


def resample_quaternions(q: np.ndarray, rate_hz: float, new_rate_hz: float) -> np.ndarray:
    """Unit quaternions ``q`` (n, 4) → (m, 4) by slerp; NaN next to a NaN row."""
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != 4:
        raise ConfigurationError(f"resample_quaternions: expected (n, 4), got {q.shape}")
    _, t_new = new_times(q.shape[0], rate_hz, new_rate_hz)
    pos = t_new * rate_hz
    i0 = np.clip(np.floor(pos + 1e-9).astype(int), 0, max(q.shape[0] - 1, 0))
    i1 = np.minimum(i0 + 1, q.shape[0] - 1)
    frac = np.clip(pos - i0, 0.0, 1.0)
    a, b = q[i0], q[i1]
    bad = ~(np.isfinite(a).all(axis=1) & np.isfinite(b).all(axis=1))
    out = np.full((t_new.size, 4), np.nan)
    ok = ~bad
    if ok.any():
        aa, bb = a[ok], b[ok]
        flip = np.einsum("ij,ij->i", aa, bb) < 0
        bb = np.where(flip[:, None], -bb, bb)
        out[ok] = quat.normalize(quat.slerp(aa, bb, frac[ok]))
    return out


def resample_mask(mask: np.ndarray, rate_hz: float, new_rate_hz: float) -> np.ndarray:
    """A boolean mask (n,) → (m,) from the nearest old sample."""
    mask = np.asarray(mask, dtype=bool).reshape(-1)
    _, t_new = new_times(mask.size, rate_hz, new_rate_hz)
    idx = np.clip(np.rint(t_new * rate_hz).astype(int), 0, mask.size - 1)
    return mask[idx]
