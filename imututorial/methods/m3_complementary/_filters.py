"""Method 3's rates (part of :mod:`imututorial.methods.m3_complementary`): the gyro prefilter
(the authors' zero-phase Butterworth or its causal form), the angular acceleration, the
prediction's increments and the kinematic chain's acceleration term (Eq. 16)."""

from __future__ import annotations

import functools

import numpy as np

from imututorial.errors import ConfigurationError
from imututorial.rotations import quaternion as quat

from ._engine import SegmentState
from ._params import Params


def _butter(order: int, cutoff_hz: float, dt: float, output: str):
    wn = 2.0 * cutoff_hz * dt  # cut-off / Nyquist
    if not 0.0 < wn < 1.0:
        raise ConfigurationError(
            f"prefilter cut-off {cutoff_hz} Hz is not below the Nyquist frequency {0.5 / dt:g} Hz"
        )
    design = _butter_design(int(order), float(wn), output)  # copies: scipy may write to them
    return tuple(a.copy() for a in design) if isinstance(design, tuple) else design.copy()


@functools.lru_cache(maxsize=64)
def _butter_design(order: int, wn: float, output: str):
    """``scipy.signal.butter``, designed once per (order, cut-off, output): the design costs
    more than filtering a short run (the cached arrays are read-only; :func:`_butter` copies)."""
    from scipy.signal import butter

    design = butter(order, wn, output=output)
    for a in design if isinstance(design, tuple) else (design,):
        a.flags.writeable = False
    return design


def _zero_phase(x: np.ndarray, cutoffs, order: int, dt: float) -> np.ndarray:
    """The authors' ``filtfilt(b, a, x)`` per column (MATLAB's pad length 3·(order))."""
    from scipy.signal import filtfilt

    out = np.empty_like(x)
    for c, fc in enumerate(cutoffs):
        b, a = _butter(order, fc, dt, "ba")
        padlen = 3 * (max(len(a), len(b)) - 1)
        if x.shape[0] <= padlen:
            raise ConfigurationError(
                f"prefilter='authors' needs more than {padlen} samples, got {x.shape[0]}"
            )
        out[:, c] = filtfilt(b, a, x[:, c], padlen=padlen)
    return out


def _causal(x: np.ndarray, cutoffs, order: int, dt: float, zi: np.ndarray | None):
    """Forward-only Butterworth per column; ``zi`` (sections, 2, 3), steady state if None."""
    from scipy.signal import sosfilt, sosfilt_zi

    out = np.empty_like(x)
    zo = []
    for c, fc in enumerate(cutoffs):
        sos = _butter(order, fc, dt, "sos")
        z0 = sosfilt_zi(sos) * x[0, c] if zi is None else zi[..., c]
        out[:, c], zf = sosfilt(sos, x[:, c], zi=z0)
        zo.append(zf)
    return out, np.stack(zo, axis=-1)


def _rates(gyro: np.ndarray, params: Params, dt: float, state: SegmentState | None):
    """Filtered rate (n, 3), its derivative (n, 3), the rate before row 0 (3,) or NaN, and
    the new filter states."""
    n = gyro.shape[0]
    zi_g = zi_d = None
    if params.prefilter == "authors":
        omega = _zero_phase(gyro, params.gyro_cutoff_hz, params.filter_order, dt)
    elif params.prefilter == "causal":
        omega, zi_g = _causal(
            gyro,
            params.gyro_cutoff_hz,
            params.filter_order,
            dt,
            None if state is None else state.zi_gyro,
        )
    else:
        omega = gyro.copy()
    hist = np.full((2, 3), np.nan) if state is None else state.omega_history
    ext = np.concatenate([hist, omega])  # rows 0, 1: samples −2, −1
    d1 = (ext[2:] - ext[1:-1]) / dt
    if params.omega_dot == "three_point":
        d2 = (3.0 * ext[2:] - 4.0 * ext[1:-1] + ext[:-2]) / (2.0 * dt)
        d = np.where(np.isnan(d2), d1, d2)
    else:
        d = d1
    omega_dot = np.where(np.isnan(d), 0.0, d)  # the first sample of a run: 0 (authors)
    if params.prefilter == "authors":
        omega_dot = _zero_phase(
            omega_dot, (params.omega_dot_cutoff_hz,) * 3, params.filter_order, dt
        )
    elif params.prefilter == "causal":
        omega_dot, zi_d = _causal(
            omega_dot,
            (params.omega_dot_cutoff_hz,) * 3,
            params.filter_order,
            dt,
            None if state is None else state.zi_omega_dot,
        )
    new_hist = ext[-2:].copy() if n else hist.copy()
    return omega, omega_dot, ext[1], new_hist, zi_g, zi_d


def _increments(omega: np.ndarray, omega_prev: np.ndarray, params: Params, dt: float):
    """Right-multiplied increments dq_j (n, 4): ``q⁻_j = normalise(q_{j−1} ⊗ dq_j)``."""
    if params.integration == "euler":  # q + ½ q ⊗ (0, ω) Δt = q ⊗ (1, ½ ω Δt)
        return np.concatenate([np.ones((omega.shape[0], 1)), 0.5 * dt * omega], axis=1)
    w = omega
    if params.integration == "midpoint":
        prev = np.concatenate([omega_prev[None], omega[:-1]])
        w = np.where(np.isnan(prev), omega, 0.5 * (prev + omega))
    return quat.exp(w * dt)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.cross(a, b)


def _chain_term(omega: np.ndarray, omega_dot: np.ndarray, o: np.ndarray) -> np.ndarray:
    """``(S(ω̇) + S(ω)²) o`` (n, 3): acceleration of the point ``o`` relative to the joint."""
    return _cross(omega_dot, o) + _cross(omega, _cross(omega, o))
