"""At rest: the gyroscope bias, the rest detector, the table's reference vectors.

Private part of :mod:`imututorial.calibration`.
"""

from __future__ import annotations

import numpy as np

from imututorial.calibration._magnetic import MagCalibration
from imututorial.calibration._session import Window, _good_rows, _rows
from imututorial.conventions import DT
from imututorial.errors import ConfigurationError
from imututorial.io.recording import Session


def gyro_bias_at_rest(gyro: np.ndarray, *, window: Window = None) -> np.ndarray:
    """Mean gyroscope reading (3,) rad/s over ``window`` (rows, slice or mask; all if None).

    The unit must be at rest there (see :func:`detect_rest`); the mean is then the bias.
    """
    g = np.asarray(gyro, dtype=float)
    if g.ndim != 2 or g.shape[1] != 3:
        raise ConfigurationError(f"gyro_bias_at_rest: expected (n, 3), got shape {g.shape}")
    return g[_rows(g.shape[0], window, "gyro_bias_at_rest")].mean(axis=0)


def detect_rest(
    gyro: np.ndarray,
    acc: np.ndarray,
    *,
    dt: float = DT,
    window_s: float = 0.5,
    gyro_threshold: float = 0.05,
    acc_threshold: float = 0.15,
) -> np.ndarray:
    """Rows (n,) bool where the unit is at rest.

    At rest = over a centred moving window of ``window_s`` the mean gyro norm (bias included)
    stays below ``gyro_threshold`` (rad/s) and the standard deviation of the accelerometer
    norm below ``acc_threshold`` (m/s²).
    """
    from scipy.ndimage import uniform_filter1d  # scipy is heavy: only when it is used

    g = np.linalg.norm(np.asarray(gyro, dtype=float), axis=1)
    a = np.linalg.norm(np.asarray(acc, dtype=float), axis=1)
    if g.shape != a.shape:
        raise ConfigurationError("detect_rest: gyro and acc need the same number of rows")
    w = max(1, round(window_s / dt))
    g_mean = uniform_filter1d(g, w, mode="nearest")
    a_mean = uniform_filter1d(a, w, mode="nearest")
    a_var = uniform_filter1d(a * a, w, mode="nearest") - a_mean**2
    return (g_mean < gyro_threshold) & (np.sqrt(np.clip(a_var, 0, None)) < acc_threshold)


def static_reference(
    static_session: Session,
    unit: str = "cam_imu",
    mag_cal: MagCalibration | None = None,
    *,
    soft: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """The authors' ``statref``: mean accelerometer and magnetometer of ``unit`` on the table.

    Returns ``(g_ref (3,) m/s², m_ref (3,))`` in that unit's frame, averaged over every row of the
    static session except dropped ones; ``m_ref`` is corrected by ``mag_cal`` (offset only unless
    ``soft``) when given.
    """
    s = _good_rows(static_session, unit, np.arange(static_session.n_samples), "static_reference")
    g = s.acc.mean(axis=0)
    m = s.mag.mean(axis=0)
    if mag_cal is not None:
        m = mag_cal.apply(m, soft=soft)
    return g, m
