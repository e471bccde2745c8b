"""The arm model of methods 1-3: link vectors, forward kinematics (Eq. 7) and the linear
acceleration tree of method 3-perfect (Eq. 16).

Link vectors
    Each segment's link is a vector fixed in its unit's sensor frame, taken from the N-pose
    accelerometer direction (the arm hangs vertically in the N-pose): ``p⁰ = −l · ĝ_N``. The
    accelerometer reads specific force, +g *upwards*, so the hanging arm points along −ĝ_N,
    from the proximal to the distal joint. The authors used ``+l · ĝ_N`` (``model_pos_ang.m``),
    which builds the point reflection of the arm; their alignment compensated it with an
    improper matrix (``authors_sign=True`` reproduces their vectors).
Forward kinematics (Eq. 7 of the paper)
    With the shoulder at the origin of the methods' world frame and ``q_ua``, ``q_fa`` the
    orientations (sensor → world) of the upper-arm and forearm units,
    ``elbow = R(q_ua) p⁰_ua`` and ``wrist = elbow + R(q_fa) p⁰_fa`` (mm).
Linear acceleration (Eq. 16)
    For a point at lever arm ``o`` from the segment's proximal joint (both in the segment's
    unit frame), rigid-body kinematics gives, in that frame,
    ``a = R_child_parent a_parent + (S(ω̇) + S(ω)²) o`` with ``ω`` the gyro (physical sign) and
    ``ω̇`` its time derivative (the derivative of the sensor-frame ω equals the sensor-frame
    angular acceleration, because ω × ω = 0), and ``a_parent`` the acceleration of the joint in
    the parent's unit frame. The accelerometer then reads ``f = a + g_up`` where ``g_up`` is
    gravity pointing up (+9.81 along the upward axis), so the gravity estimate is
    ``g* = f − a``.

    The authors' variant (``youngmodel.m``, digest §3.4): ``o = +l · ĝ_N`` (upwards, full segment
    length: the "sensor" is put at the distal joint), ``a_parent`` added **without** rotating it
    into the child frame, and ``g* = f + a``. With their sign of ``o`` the term equals ``−a`` of
    the true tree, so their "+" is consistent; the missing rotation is not.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from imututorial.arm import ArmCalibration
from imututorial.conventions import MM_PER_M
from imututorial.errors import ConfigurationError
from imututorial.rotations.quaternion import matrix_from_quat

__all__ = [
    "Link",
    "LinkTree",
    "arm_link_tree",
    "elbow_flexion_angle",
    "forward_kinematics",
    "joint_angles_from_orientations",
    "linear_acceleration",
    "link_vectors",
    "skew",
]


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices ``S(v)`` (..., 3, 3) with ``S(v) u = v × u``."""
    v = np.asarray(v, dtype=float)
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack(
        [np.stack([z, -w, y], -1), np.stack([w, z, -x], -1), np.stack([-y, x, z], -1)], -2
    )


def _unit(v: np.ndarray, what: str) -> np.ndarray:
    v = np.asarray(v, dtype=float).reshape(3)
    n = np.linalg.norm(v)
    if not np.isfinite(n) or n == 0:
        raise ConfigurationError(f"{what}: expected a finite non-zero 3-vector")
    return v / n


def link_vectors(
    calibration: ArmCalibration, *, authors_sign: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Link vectors ``(p⁰_ua, p⁰_fa)`` (3,) mm in the upper-arm and forearm sensor frames.

    ``p⁰ = −l · ĝ_N`` (shoulder → elbow, elbow → wrist) from ``calibration.g_npose`` and the
    segment lengths; ``authors_sign=True`` gives the authors' ``+l · ĝ_N`` (point-reflected arm).
    """
    sign = 1.0 if authors_sign else -1.0
    out = []
    for seg, length in (
        ("upper_arm", calibration.upper_arm_length_mm),
        ("forearm", calibration.forearm_length_mm),
    ):
        if seg not in calibration.g_npose:
            raise ConfigurationError(f"link_vectors: calibration has no N-pose gravity for {seg}")
        out.append(sign * float(length) * _unit(calibration.g_npose[seg], f"g_npose[{seg}]"))
    return out[0], out[1]


def _quats(q: np.ndarray, name: str) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != 4:
        raise ConfigurationError(f"{name}: expected (n, 4) quaternions, got shape {q.shape}")
    return q


def forward_kinematics(
    q_ua: np.ndarray, q_fa: np.ndarray, p_ua: np.ndarray, p_fa: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Elbow and wrist (n, 3) relative to the shoulder, in the frame the orientations map to.

    ``q_ua``, ``q_fa`` (n, 4): unit orientations (sensor → world, w first); ``p_ua``, ``p_fa``
    (3,): link vectors in the sensor frames (see :func:`link_vectors`). Eq. 7 of the paper with
    the shoulder at the origin: ``elbow = R(q_ua) p_ua``, ``wrist = elbow + R(q_fa) p_fa``.
    The output has the unit of the link vectors (mm from :func:`link_vectors`).
    """
    q_ua = _quats(q_ua, "q_ua")
    q_fa = _quats(q_fa, "q_fa")
    if q_ua.shape != q_fa.shape:
        raise ConfigurationError(f"q_ua {q_ua.shape} and q_fa {q_fa.shape} differ in length")
    p_ua = np.asarray(p_ua, dtype=float).reshape(3)
    p_fa = np.asarray(p_fa, dtype=float).reshape(3)
    elbow = matrix_from_quat(q_ua) @ p_ua
    wrist = elbow + matrix_from_quat(q_fa) @ p_fa
    return elbow, wrist


def elbow_flexion_angle(elbow: np.ndarray, wrist: np.ndarray) -> np.ndarray:
    """Angle (n,) rad between the upper-arm link (shoulder → elbow) and the forearm link.

    0 with the arm straight; the elbow flexion of the kinematic chain (pronation does not change
    it). Shoulder at the origin, as :func:`forward_kinematics` returns.
    """
    u = np.asarray(elbow, dtype=float)
    f = np.asarray(wrist, dtype=float) - u
    c = np.cross(u, f)
    return np.arctan2(np.linalg.norm(c, axis=-1), np.einsum("...i,...i->...", u, f))


def joint_angles_from_orientations(
    q_ua: np.ndarray, q_fa: np.ndarray, p_ua: np.ndarray, p_fa: np.ndarray
) -> np.ndarray:
    """Elbow angle (n,) rad from unit orientations and link vectors (the authors' plot angle).

    ``acos(p̂_ua · p̂_fa)`` of the world-frame links: :func:`elbow_flexion_angle` of
    :func:`forward_kinematics`.
    """
    return elbow_flexion_angle(*forward_kinematics(q_ua, q_fa, p_ua, p_fa))


# ---------------------------------------------------------------------------- Eq. 16
def _vec_series(a: np.ndarray, n: int | None, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3 or (n is not None and a.shape[0] != n):
        want = f"({n}, 3)" if n is not None else "(n, 3)"
        raise ConfigurationError(f"{name}: expected {want}, got shape {a.shape}")
    return a


def linear_acceleration(
    omega: np.ndarray,
    omega_dot: np.ndarray,
    o: np.ndarray,
    a_parent: np.ndarray | None = None,
    R_parent_child: np.ndarray | None = None,
    *,
    rotate_parent: bool = True,
) -> np.ndarray:
    """Linear acceleration (n, 3) m/s² of a point of a segment, in the segment's unit frame.

    ``a = R_parent_childᵀ a_parent + (S(ω̇) + S(ω)²) o``  (paper Eq. 16).

    Parameters
    ----------
    omega, omega_dot : (n, 3)
        Angular velocity (rad/s, the gyro with its physical sign) and its time derivative
        (rad/s²), in the segment's unit frame.
    o : (3,) m
        The point relative to the segment's proximal joint, in the unit frame.
    a_parent : (n, 3) m/s² or None
        Acceleration of the proximal joint in the parent's unit frame (None: the joint is
        fixed, e.g. the shoulder in the authors' tree).
    R_parent_child : (n, 3, 3) or (3, 3) or None
        Rotation mapping child-unit to parent-unit coordinates (``v_p = R v_c``); its transpose
        brings ``a_parent`` into the child frame. Required when ``rotate_parent``.
    rotate_parent
        ``False``: the authors' variant, ``a_parent`` added as it is (``R_parent_child``
        ignored).
    """
    omega = _vec_series(omega, None, "omega")
    n = omega.shape[0]
    omega_dot = _vec_series(omega_dot, n, "omega_dot")
    o = np.asarray(o, dtype=float).reshape(3)
    a = np.cross(omega_dot, o) + np.cross(omega, np.cross(omega, o))
    if a_parent is None:
        return a
    a_parent = _vec_series(a_parent, n, "a_parent")
    if not rotate_parent:
        return a + a_parent
    if R_parent_child is None:
        raise ConfigurationError(
            "linear_acceleration: R_parent_child is needed to rotate the parent's acceleration "
            "into the child frame (rotate_parent=False gives the authors' unrotated sum)"
        )
    R = np.asarray(R_parent_child, dtype=float)
    if R.shape not in ((3, 3), (n, 3, 3)):
        raise ConfigurationError(f"R_parent_child: expected (3, 3) or ({n}, 3, 3), got {R.shape}")
    return a + np.einsum("...ji,...j->...i", R, a_parent)


@dataclass(frozen=True)
class Link:
    """One segment of a :class:`LinkTree`, described in its unit's sensor frame (metres).

    Attributes
    ----------
    name, parent
        ``parent`` None for the root, whose proximal joint has ``root_acceleration``.
    sensor_offset : (3,)
        Proximal joint → the point whose acceleration is wanted (the unit, or as the authors
        the distal joint).
    distal_offset : (3,)
        Proximal joint → the joint where the children attach.
    """

    name: str
    parent: str | None
    sensor_offset: tuple[float, float, float]
    distal_offset: tuple[float, float, float]


@dataclass(frozen=True)
class LinkTree:
    """The hierarchical model tree of method 3 (Eq. 16): parents listed before children."""

    links: tuple[Link, ...]

    def __post_init__(self):
        seen: set[str] = set()
        for link in self.links:
            if link.parent is not None and link.parent not in seen:
                raise ConfigurationError(f"link {link.name}: parent {link.parent} must come first")
            seen.add(link.name)

    def accelerations(
        self,
        omega: Mapping[str, np.ndarray],
        omega_dot: Mapping[str, np.ndarray],
        q_ws: Mapping[str, np.ndarray] | None = None,
        *,
        root_acceleration: np.ndarray | None = None,
        rotate_parent: bool = True,
    ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """Linear accelerations of every link, each in its own unit frame.

        Parameters
        ----------
        omega, omega_dot
            Per link (n, 3), unit frame.
        q_ws
            Per link (n, 4) unit orientations in one common frame (sensor → world); they give
            ``R_parent_child = R(q_parent)ᵀ R(q_child)``. Needed when ``rotate_parent``.
        root_acceleration
            (n, 3) acceleration of the root's proximal joint in the root unit frame (default 0).
        rotate_parent
            ``False``: the authors' unrotated sum.

        Returns
        -------
        at_sensor, at_distal
            Per link (n, 3): acceleration at ``sensor_offset`` and at ``distal_offset``.
        """
        at_sensor: dict[str, np.ndarray] = {}
        at_distal: dict[str, np.ndarray] = {}
        for link in self.links:
            if link.parent is None:
                # the root joint's acceleration is given in the root's own frame
                a_p, R, rot = root_acceleration, None, False
            else:
                a_p = at_distal[link.parent]
                rot = rotate_parent
                R = None
                if rotate_parent:
                    if q_ws is None or link.name not in q_ws or link.parent not in q_ws:
                        raise ConfigurationError(
                            f"LinkTree: orientations of {link.parent} and {link.name} are "
                            "needed to rotate the parent's acceleration (or rotate_parent=False)"
                        )
                    R = np.swapaxes(matrix_from_quat(q_ws[link.parent]), -1, -2) @ (
                        matrix_from_quat(q_ws[link.name])
                    )
            w, wd = omega[link.name], omega_dot[link.name]
            at_sensor[link.name] = linear_acceleration(
                w, wd, link.sensor_offset, a_p, R, rotate_parent=rot
            )
            at_distal[link.name] = linear_acceleration(
                w, wd, link.distal_offset, a_p, R, rotate_parent=rot
            )
        return at_sensor, at_distal


def arm_link_tree(
    calibration: ArmCalibration,
    *,
    authors: bool = False,
    sensor_fraction: Sequence[float] = (1.0, 1.0),
) -> LinkTree:
    """The tree shoulder → upper arm → forearm from the link vectors of ``calibration``.

    The links run along :func:`link_vectors` (m). ``sensor_fraction``: where the unit sits
    along each link (1.0 = at the distal joint, as the authors assumed; the twin's units sit at
    0.66 and 0.92). ``authors=True``: their ``o = +l · ĝ_N`` at full length (use with
    ``rotate_parent=False`` and ``g* = f + a`` for their complete variant).
    """
    p_ua, p_fa = (p / MM_PER_M for p in link_vectors(calibration, authors_sign=authors))
    fu, ff = (1.0, 1.0) if authors else tuple(float(f) for f in sensor_fraction)
    return LinkTree(
        (
            Link("upper_arm", None, tuple(fu * p_ua), tuple(p_ua)),
            Link("forearm", "upper_arm", tuple(ff * p_fa), tuple(p_fa)),
        )
    )
