"""Gravity and magnetic aiding shared by the per-segment methods 1-3: 6D mode, decoupled 9D.

Two pieces, used sample by sample inside the filters' loops (plain floats: these run once per
sample, so they avoid numpy's per-call overhead):

* :func:`aided_attitude`: the attitude measurement built from a predicted orientation ``q⁻``:
  first its **inclination** is corrected so that the accelerometer direction points exactly
  along the reference gravity (the smallest rotation, which leaves the heading alone), then, if a
  field sample is accepted, its **heading** is corrected about the reference vertical so that the
  horizontal part of the field points along the reference's. The magnetometer can therefore only
  turn the estimate about the vertical: a disturbed field cannot tilt the inclination. Without a
  field sample (6D, or a rejected one) the heading is the gyroscope's alone. This is the
  decoupling of modern filters (Laidig & Seel, *VQF: Highly accurate IMU orientation estimation
  with bias estimation and magnetic disturbance rejection*, Information Fusion 91:187-204, 2023,
  Sec. 3: separate inclination and heading corrections); for a disturbance-free field it equals
  TRIAD with gravity as the primary vector (:func:`triad_gravity_first`, vectorised).
* :class:`MagGate`: VQF's magnetic disturbance rejection rule (Laidig & Seel 2023, Sec. 3.4):
  a field sample is used only if its norm is within ``norm_tol`` (relative) of the reference
  norm and its dip angle within ``dip_tol`` of the reference dip; the reference is the first
  usable sample (the start of a recording, usually at rest) and is replaced by the current field
  after ``timeout`` seconds of uninterrupted rejection (the field of a new environment;
  VQF's ``magMaxRejectionTime`` = 60 s, ``magNormTh`` = 0.1, ``magDipTh`` = 10°). A zero or
  non-finite sample is never used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imututorial.errors import ConfigurationError
from imututorial.rotations import quaternion

__all__ = [
    "GateState",
    "MagGate",
    "aided_attitude",
    "horizontal_reference",
    "rotate",
    "rotate_inverse",
    "triad_gravity_first",
]

Quat = tuple[float, float, float, float]
Vec = tuple[float, float, float]


def _rotate(q: Quat, v: Vec) -> Vec:
    """``R(q) v`` for a unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    vx, vy, vz = v
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


def rotate(q: Quat, v: Vec) -> Vec:
    """``R(q) v`` (a sensor-frame vector in the reference frame)."""
    return _rotate(q, v)


def rotate_inverse(q: Quat, v: Vec) -> Vec:
    """``R(q)ᵀ v`` (a reference-frame vector seen in the sensor frame)."""
    w, x, y, z = q
    return _rotate((w, -x, -y, -z), v)


def _mul(p: Quat, q: Quat) -> Quat:
    a, b, c, d = p
    e, f, g, h = q
    return (
        a * e - b * f - c * g - d * h,
        a * f + b * e + c * h - d * g,
        a * g - b * h + c * e + d * f,
        a * h + b * g - c * f + d * e,
    )


def horizontal_reference(g_ref: np.ndarray, m_ref: np.ndarray | None) -> tuple[Vec, Vec]:
    """Unit up and unit horizontal field direction of the reference frame.

    ``m_ref`` ``None`` or (anti)parallel to ``g_ref`` (6D): a fixed horizontal direction
    (the reference x axis, or y if x is vertical) stands in for north, so the heading of a 6D
    run is relative to where its first sample points.
    """
    g = np.asarray(g_ref, dtype=float).reshape(3)
    ng = float(np.linalg.norm(g))
    if not (np.isfinite(ng) and ng > 0):
        raise ConfigurationError(f"g_ref must be a finite non-zero 3-vector, got {g_ref!r}")
    up = g / ng
    h = None
    if m_ref is not None:
        m = np.asarray(m_ref, dtype=float).reshape(3)
        if np.isfinite(m).all():
            h = m - (m @ up) * up
            if np.linalg.norm(h) < 1e-6 * max(float(np.linalg.norm(m)), 1e-300):
                h = None
    if h is None:
        axis = np.eye(3)[0] if abs(up[0]) < 0.9 else np.eye(3)[1]
        h = axis - (axis @ up) * up
    h = h / np.linalg.norm(h)
    return (float(up[0]), float(up[1]), float(up[2])), (float(h[0]), float(h[1]), float(h[2]))


def aided_attitude(
    q_pred: Quat, acc: Vec, mag: Vec | None, up: Vec, north: Vec, gain: float = 1.0
) -> Quat:
    """The attitude measurement of ``q_pred``: inclination from ``acc``, heading from ``mag``.

    Parameters
    ----------
    q_pred
        Predicted ``q_ref_sensor`` (unit, w, x, y, z).
    acc
        Gravity estimate in the sensor frame (specific force, pointing up), any scale; zero:
        no inclination correction.
    mag
        Field in the sensor frame, or ``None`` (6D, or a rejected sample): heading of
        ``q_pred`` kept.
    up, north
        Unit reference vertical and unit horizontal field direction
        (:func:`horizontal_reference`).
    gain
        Fraction of each correction angle applied (1: the full measurement). A fraction
        ``g < 1`` turns the inclination and the heading by ``g`` times their own angles, one
        after the other, which is the complementary filter of Eq. 14 with gain ``g`` applied
        to each correction separately: blending toward the full measurement instead
        (``q⁻ + g (q_meas − q⁻)``) mixes a large heading correction into the inclination (the
        rotation between two attitudes that differ in both is not the product of the two
        partial rotations).

    Returns
    -------
    The corrected unit quaternion, on the same hemisphere as ``q_pred`` (both corrections are
    rotations by less than 180°).
    """
    ux, uy, uz = up
    ax, ay, az = _rotate(q_pred, acc)
    na = math.sqrt(ax * ax + ay * ay + az * az)
    q = q_pred
    if na > 0.0 and math.isfinite(na):
        ax, ay, az = ax / na, ay / na, az / na
        # the smallest rotation taking a to up: angle atan2(|a × u|, a·u) about a × u
        cx, cy, cz = ay * uz - az * uy, az * ux - ax * uz, ax * uy - ay * ux
        sn = math.sqrt(cx * cx + cy * cy + cz * cz)
        if sn > 1e-12:  # (anti)parallel: nothing to correct, or no unique rotation (skip)
            half = 0.5 * gain * math.atan2(sn, ax * ux + ay * uy + az * uz)
            k = math.sin(half) / sn
            q = _mul((math.cos(half), k * cx, k * cy, k * cz), q)
    if mag is not None:
        mx, my, mz = _rotate(q, mag)
        d = mx * ux + my * uy + mz * uz
        hx, hy, hz = mx - d * ux, my - d * uy, mz - d * uz
        nx, ny, nz = north
        # signed angle from h to north about up
        sin_d = ux * (hy * nz - hz * ny) + uy * (hz * nx - hx * nz) + uz * (hx * ny - hy * nx)
        cos_d = hx * nx + hy * ny + hz * nz
        if sin_d * sin_d + cos_d * cos_d > 1e-24:
            half = 0.5 * gain * math.atan2(sin_d, cos_d)
            sh = math.sin(half)
            q = _mul((math.cos(half), sh * ux, sh * uy, sh * uz), q)
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return (w / n, x / n, y / n, z / n)


def triad_gravity_first(g_body: np.ndarray, m_body: np.ndarray, up: Vec, north: Vec) -> np.ndarray:
    """Vectorised TRIAD with gravity exact: ``q_ref_sensor`` (n, 4), ``w ≥ 0``.

    The same attitude as :func:`aided_attitude` with an accepted field (whatever the
    prediction): ``R(q) ĝ = up`` exactly and the horizontal part of ``R(q) m`` along ``north``.
    Rows whose ``m_body`` is parallel to ``g_body`` (or zero) are NaN.
    """
    g = np.asarray(g_body, dtype=float)
    m = np.asarray(m_body, dtype=float)
    t1 = g / np.linalg.norm(g, axis=1, keepdims=True)
    c = np.cross(t1, m)
    nc = np.linalg.norm(c, axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        t2 = c / nc
    M_body = np.stack([t1, t2, np.cross(t1, t2)], axis=-1)
    u = np.asarray(up)
    r2 = np.cross(u, np.asarray(north))
    M_ref = np.stack([u, r2, np.cross(u, r2)], axis=-1)

    R = M_ref[None] @ np.swapaxes(M_body, -1, -2)
    out = np.full((g.shape[0], 4), np.nan)
    ok = np.isfinite(R).all(axis=(1, 2))
    if ok.any():
        out[ok] = quaternion.from_matrix(R[ok])
    return out


@dataclass(frozen=True)
class GateState:
    """:class:`MagGate` memory after a sample: reference norm and dip (rad; NaN before the
    first usable sample) and the time (s) the field has been rejected without interruption."""

    norm_ref: float = math.nan
    dip_ref: float = math.nan
    rejected_s: float = 0.0


class MagGate:
    """VQF's magnetic disturbance rule (module docstring): is this field sample usable?

    Parameters
    ----------
    norm_tol
        Largest relative deviation of ``‖m‖`` from the reference norm (VQF: 0.1).
    dip_tol
        Largest deviation of the dip angle from the reference dip, rad (VQF: 10°).
    timeout
        Seconds of uninterrupted rejection after which the current field becomes the new
        reference (VQF: 60 s).
    dt
        Sample period, s.
    state
        Where a previous run stopped (the ``state`` of its gate).
    """

    def __init__(
        self,
        norm_tol: float,
        dip_tol: float,
        timeout: float,
        dt: float,
        state: GateState | None = None,
    ):
        for name, v in (("norm_tol", norm_tol), ("dip_tol", dip_tol), ("timeout", timeout)):
            if not (math.isfinite(v) and v > 0):
                raise ConfigurationError(f"magnetic gate: {name} must be > 0, got {v!r}")
        self.norm_tol, self.dip_tol, self.timeout, self.dt = norm_tol, dip_tol, timeout, dt
        s = GateState() if state is None else state
        self._norm, self._dip, self._rej = s.norm_ref, s.dip_ref, s.rejected_s

    @property
    def state(self) -> GateState:
        return GateState(self._norm, self._dip, self._rej)

    def accept(self, mag: Vec, up_sensor: Vec) -> bool:
        """Whether to use ``mag`` (sensor frame); ``up_sensor``: the estimated unit vertical
        in the sensor frame (e.g. ``R(q⁻)ᵀ up``), which defines the dip."""
        mx, my, mz = mag
        n = math.sqrt(mx * mx + my * my + mz * mz)
        if not (n > 0.0 and math.isfinite(n)):
            return False
        ux, uy, uz = up_sensor
        s = -(mx * ux + my * uy + mz * uz) / n  # sin(dip), positive when the field points down
        dip = math.asin(max(-1.0, min(1.0, s)))
        if not math.isfinite(self._norm):
            self._norm, self._dip, self._rej = n, dip, 0.0
            return True
        ok = abs(n - self._norm) <= self.norm_tol * self._norm and abs(dip - self._dip) <= (
            self.dip_tol
        )
        if ok:
            self._rej = 0.0
            return True
        self._rej += self.dt
        if self._rej > self.timeout:  # a new environment: its field is the reference now
            self._norm, self._dip, self._rej = n, dip, 0.0
            return True
        return False
