"""Where the units and marker clusters sit, and what they measure.

Every unit is rigidly attached to a segment at ``position`` (segment frame, m), far from the
parent joint as in the paper, with a nominal mounting rotation ``R_segment_sensor``. Sensor
axes: on the arms x points distally along the segment and z away from the body; on the shoulder
girdles z points up; on trunk, pelvis and head z points out of the body surface.
Each Vicon cluster sits on its unit (same origin); its frame was defined with the units lying on
the table, axes aligned with the Vicon frame (so ``R_sensor_cluster = R_world_sensor(table)ᵀ``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from imututorial.conventions import GRAVITY
from imututorial.io.recording import VICON_OBJECTS
from imututorial.twin.body import Anthropometry, SegmentState, rotation_about
from imututorial.twin.config import ImuErrors, MagneticDisturbance

__all__ = [
    "CLUSTERS",
    "LIMB_SENSOR_IDS",
    "Mount",
    "UnitErrors",
    "imu_measurements",
    "mounts",
    "skin_motion",
]

#: Limb name → sensor id, in the order of the real files' ``q.imu.limbs``.
LIMB_SENSOR_IDS: dict[str, str] = {
    "R_Shoulder": "GWAXWGN",
    "Pelvis": "LVQBICJ",
    "R_lower_arm": "PPEIVDY",
    "L_upper_arm": "TAHWRAG",
    "Trunk": "TNRISWC",
    "cam_imu": "UVRKOKR",
    "R_upper_arm": "XADLTMY",
    "L_lower_arm": "ZOBROGT",
    "L_Shoulder": "GDVFNDU",
}
#: Vicon objects in the real files' order; the first nine sit on the units of the same name.
CLUSTERS: tuple[str, ...] = VICON_OBJECTS


def _frame(x: tuple[float, float, float], z: tuple[float, float, float]) -> np.ndarray:
    """Rotation whose columns are the sensor axes x, y = z × x, z in segment coordinates."""
    xa, za = np.asarray(x, float), np.asarray(z, float)
    return np.column_stack([xa, np.cross(za, xa), za])


@dataclass(frozen=True)
class Mount:
    """A unit (or extra cluster) on a segment."""

    limb: str
    segment: str
    position: tuple[float, float, float]
    R_segment_sensor: np.ndarray


def mounts(a: Anthropometry, placement: Mapping | None = None) -> dict[str, Mount]:
    """Placement of the nine units and the two extra marker clusters.

    ``placement`` (limb → :class:`~imututorial.twin.subject.Placement`) moves an arm unit
    along its segment, around its long axis (the unit turns with the surface) and off the
    bone's axis; without it every unit is at its nominal spot.
    """
    out = {
        "Pelvis": Mount("Pelvis", "pelvis", (-0.13, 0.0, 0.0), _frame((0, 0, 1), (-1, 0, 0))),
        "Trunk": Mount("Trunk", "trunk", (0.11, 0.0, 0.30), _frame((0, 0, 1), (1, 0, 0))),
        "cam_imu": Mount("cam_imu", "head", (0.10, 0.0, 0.13), _frame((0, 0, 1), (1, 0, 0))),
        "Back_vic": Mount("Back_vic", "trunk", (-0.12, 0.0, 0.30), np.eye(3)),
        "Pelvis_vic": Mount("Pelvis_vic", "pelvis", (-0.13, 0.0, 0.10), np.eye(3)),
    }
    placement = placement or {}
    for side, s in (("L", 1.0), ("R", -1.0)):
        out[f"{side}_Shoulder"] = Mount(
            f"{side}_Shoulder",
            f"{side}_clavicle",
            (-0.03, s * 0.12, 0.05),
            _frame((0, s, 0), (0, 0, 1)),
        )
        for limb, segment, length, (along, radius) in (
            (f"{side}_upper_arm", f"{side}_upper_arm", a.upper_arm, (0.66, 0.045)),
            (f"{side}_lower_arm", f"{side}_forearm", a.forearm, (0.92, 0.030)),
        ):
            R = _frame((0, 0, -1), (0, s, 0))
            pos = np.array([0.0, s * radius, -along * length])
            if limb in placement:
                pl = placement[limb]
                turn = rotation_about(Z_AXIS, np.array(pl.around_rad))
                pos = turn @ np.array([0.0, s * pl.radius_m, -pl.along * length])
                R = turn @ R
            out[limb] = Mount(limb, segment, tuple(float(x) for x in pos), R)
    return out


Z_AXIS = np.array([0.0, 0.0, 1.0])


def skin_motion(
    st: SegmentState,
    c0: np.ndarray,
    R_seg_s0: np.ndarray,
    axis: np.ndarray,
    phi: tuple[np.ndarray, np.ndarray, np.ndarray],
    compliance_m_per_ms2: float,
    dt: float,
    damping: float = 0.5,
    *,
    tilts: Sequence[tuple[np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray]]] = (),
    slide: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> dict[str, np.ndarray]:
    """Pose and kinematics of a unit that moves on its segment (soft-tissue artefact).

    The unit turns about the segment-fixed unit ``axis`` (the bone's long axis) by ``φ(t)``
    (``phi = (φ, φ̇, φ̈)``, exact), then about each further segment-fixed axis of ``tilts``
    (``(axis_i, (ψ_i, ψ̇_i, ψ̈_i))``, rotations about axes fixed in the turning frame, composed
    in order), all about the point of the bone's axis at the unit's level; it slides by
    ``slide = (s, ṡ, s̈)`` ((n, 3) each, segment frame, exact) and is displaced by ``d(t)``
    (segment frame): the soft tissue is a mass-spring-damper (damping ratio ``damping``)
    driven by the acceleration ``a⊥`` of the nominal mounting point ``c0`` across the
    segment, ``d̈ + 2ζω ḋ + ω² d = −a⊥``, whose static compliance ``1/ω²`` is
    ``compliance_m_per_ms2``. ``d`` and ``ḋ`` come from the exact discretisation of that
    system (input linear between samples) and ``d̈`` from the equation itself, so the
    accelerometer sees the displacement's true second derivative.
    Returns the unit's ``R_ws``, ``omega_w``, ``position`` and ``acc_w`` (world) and
    ``R_seg_s``, ``displacement`` (``d``) and ``slide`` (``s``) (segment frame).
    """
    ph, phd, phdd = (np.asarray(x, float) for x in phi)
    u = np.asarray(axis, float) / np.linalg.norm(axis)
    c0 = np.asarray(c0, float)
    pivot = (c0 @ u) * u  # the bone's axis at the unit's level
    n = ph.shape[0]
    # the turning frame (segment coordinates): orientation, angular velocity, acceleration,
    # composed axis after axis as in :func:`imututorial.twin.body.forward`
    R_rel = rotation_about(u, ph)
    w_rel = u * phd[:, None]
    al_rel = u * phdd[:, None]
    for ax, (ps, psd, psdd) in tilts:
        a = np.asarray(ax, float) / np.linalg.norm(ax)
        ua = R_rel @ a
        psd, psdd = np.asarray(psd, float), np.asarray(psdd, float)
        al_rel = al_rel + ua * psdd[:, None] + np.cross(w_rel, ua * psd[:, None])
        w_rel = w_rel + ua * psd[:, None]
        R_rel = R_rel @ rotation_about(a, np.asarray(ps, float))
    r_rel = R_rel @ (c0 - pivot)  # (n, 3), segment frame
    d = np.zeros((n, 3))
    dd = np.zeros((n, 3))
    ddd = np.zeros((n, 3))
    if compliance_m_per_ms2 and n > 1:
        from scipy.signal import lsim

        _, _, a_pt = st.point(c0)
        a_seg = np.einsum("nji,nj->ni", st.R, a_pt)  # segment frame
        a_perp = a_seg - (a_seg @ u)[:, None] * u
        w = 1.0 / np.sqrt(compliance_m_per_ms2)
        A = np.array([[0.0, 1.0], [-(w**2), -2 * damping * w]])
        B = np.array([[0.0], [-1.0]])
        t = dt * np.arange(n)
        for k in range(3):
            if not np.any(a_perp[:, k]):
                continue
            _, _, x = lsim((A, B, np.eye(2), np.zeros((2, 1))), a_perp[:, k], t, interp=True)
            d[:, k], dd[:, k] = x[:, 0], x[:, 1]
        ddd = -a_perp - 2 * damping * w * dd - w**2 * d
    wobble = d
    if slide is not None:
        sl, sld, sldd = (np.asarray(x, float) for x in slide)
        d, dd, ddd = d + sl, dd + sld, ddd + sldd
    c = pivot + r_rel + d
    w_x_r = np.cross(w_rel, r_rel)
    c_dot = w_x_r + dd
    c_ddot = np.cross(al_rel, r_rel) + np.cross(w_rel, w_x_r) + ddd
    r = np.einsum("nij,nj->ni", st.R, c)
    v_rel = np.einsum("nij,nj->ni", st.R, c_dot)
    a_rel = np.einsum("nij,nj->ni", st.R, c_ddot)
    w = st.omega
    acc = (
        st.a + np.cross(st.alpha, r) + np.cross(w, np.cross(w, r)) + 2 * np.cross(w, v_rel) + a_rel
    )
    R_seg_s = R_rel @ R_seg_s0
    return {
        "R_ws": st.R @ R_seg_s,
        "omega_w": w + np.einsum("nij,nj->ni", st.R, w_rel),
        "position": st.p + r,
        "acc_w": acc,
        "R_seg_s": R_seg_s,
        "displacement": wobble,
        "slide": d - wobble,
    }


def earth_field(north_heading: float, inclination: float, norm: float) -> np.ndarray:
    """Earth magnetic field in the Vicon frame (z up): pointing north and down."""
    return norm * np.array(
        [
            np.cos(inclination) * np.cos(north_heading),
            np.cos(inclination) * np.sin(north_heading),
            -np.sin(inclination),
        ]
    )


def field_at(p: np.ndarray, m_earth: np.ndarray, d: MagneticDisturbance | None) -> np.ndarray:
    """Field (n, 3) at world positions ``p`` (n, 3), with the optional local disturbance."""
    m = np.broadcast_to(m_earth, p.shape).copy()
    if d is not None:
        r = np.linalg.norm(p - np.asarray(d.center), axis=1) / d.radius
        w = np.where(r < 1, (1 - r**2) ** 2, 0.0)
        m += w[:, None] * np.asarray(d.vector)
    return m


@dataclass(frozen=True, eq=False)
class UnitErrors:
    """The error values drawn for one unit (written to the truth file)."""

    gyro_bias: np.ndarray  # (n, 3) rad/s, including the drift
    acc_scale: np.ndarray  # (3,)
    acc2_scale: np.ndarray  # (3,)
    hard_iron: np.ndarray  # (3,)
    soft_iron: np.ndarray  # (3, 3)


def draw_unit_errors(
    limb: str, n: int, dt: float, e: ImuErrors, rng: np.random.Generator
) -> UnitErrors:
    # The unit's constant errors are drawn first, so they are the same in every session of a
    # data set (whose lengths differ); the drift, whose length depends on the session, last.
    bias = rng.normal(0.0, e.gyro_bias, 3) if e.gyro_bias else np.zeros(3)
    scale = 1.0 + e.acc_scale_mean + (rng.normal(0, e.acc_scale_std, 3) if e.acc_scale_std else 0)
    scale2 = 1.0 + (rng.normal(0, 0.002, 3) if e.acc_scale_std else np.zeros(3))
    hard = rng.normal(0.0, e.hard_iron, 3) if e.hard_iron else np.zeros(3)
    soft = np.eye(3)
    if e.soft_iron:
        a = rng.normal(0.0, e.soft_iron, (3, 3))
        soft = soft + (a + a.T) / 2
    drift = np.zeros((n, 3))
    if e.gyro_bias_drift:
        drift = np.cumsum(rng.normal(0.0, e.gyro_bias_drift * np.sqrt(dt), (n, 3)), axis=0)
    return UnitErrors(
        bias + drift,
        np.asarray(scale, float) * np.ones(3),
        np.asarray(scale2, float) * np.ones(3),
        hard,
        soft,
    )


def imu_measurements(
    R_ws: np.ndarray,
    omega_w: np.ndarray,
    acc_w: np.ndarray,
    field_w: np.ndarray,
    errors: UnitErrors,
    e: ImuErrors,
    *,
    noisy: bool,
    rng: np.random.Generator,
) -> dict[str, np.ndarray]:
    """Accelerometer (specific force), gyroscope and magnetometer in the sensor frame."""
    Rt = np.transpose(R_ws, (0, 2, 1))
    g_w = np.array([0.0, 0.0, -GRAVITY])
    lin = acc_w if e.linear_acceleration else np.zeros_like(acc_w)
    f_s = np.einsum("nij,nj->ni", Rt, lin - g_w)
    w_s = np.einsum("nij,nj->ni", Rt, omega_w)
    m_s = np.einsum("nij,nj->ni", Rt, field_w)
    n = R_ws.shape[0]
    sg = e.gyro_noise_noisy if noisy else e.gyro_noise
    acc_noise = np.asarray(e.acc_noise)
    return {
        "acc": f_s * errors.acc_scale + (rng.normal(0, 1, (n, 3)) * acc_noise),
        "acc2": f_s * errors.acc2_scale + (rng.normal(0, 1, (n, 3)) * 0.6 * acc_noise),
        # drawn also at a standard deviation of 0, so that switching the noise off leaves
        # the later draws of the session unchanged (the error budget pairs them)
        "gyro": w_s + errors.gyro_bias + rng.normal(0, sg, (n, 3)),
        "mag": m_s @ errors.soft_iron.T + errors.hard_iron + rng.normal(0, e.mag_noise, (n, 3)),
    }
