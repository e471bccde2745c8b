"""Kinematics of any chain description: joint axes and translations, a free root, Newton–Euler.

A :class:`JointChain` is a tree of one-DoF joints (revolute about an axis or prismatic along
one) and fixed offsets, in the product-of-exponentials form: frame 0 is the world; joint *k*
hangs on frame ``parent[k]`` at the fixed translation ``offset[k]`` (in that frame) and turns
(slides) about (along) ``axis[k]`` (unit, in the parent frame), giving frame ``k + 1``::

    R_{k+1} = R_p Rot(axis_k, q_k)                    o_{k+1} = o_p + R_p offset_k   (revolute)
    R_{k+1} = R_p                                     o_{k+1} = o_p + R_p (offset_k + q_k axis_k)

With every q = 0 all frames are the world's orientation. The outward Newton–Euler recursion
(:meth:`JointChain.kinematics`) gives every frame's angular velocity and acceleration and its
origin's acceleration (world coordinates), vectorised over any leading dimensions (all sigma
points of a UKF at once).

:func:`chain_model` builds it from a chain description (:mod:`imututorial.chain`): a root
segment is ``fixed`` (its frame = the world at rest), or free: its orientation as three
revolute DoFs about the world's z, y, x (z-y-x Euler angles: heading, pitch, roll; singular at
pitch ±90°) and, with ``root_position=True``, first its position as three prismatic DoFs
along x, y, z. A child's joint sits at its parent's distal point (``length_m ·
axis_segment`` in the parent frame): ``hinge`` one revolute DoF, ``universal`` two,
``spherical`` three (its axes, default x, y, z); a ``fixed`` child is not supported. The
segment frames all
coincide at zero angles, so the zero configuration is the pose in which every segment frame
is aligned with the root's (the N-pose of the arm models,
:func:`imututorial.methods.m5_dh_ukf.arm_chain`).

The paper's 7- and 5-DoF arms and the authors' 5-DoF arm are instances
(:func:`imututorial.methods.m5_dh_ukf.arm_chain`); ``tests/test_joint_chain.py`` checks their
kinematics against the Denavit–Hartenberg tables of method 5 and the recursion against finite
differences.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from imututorial.chain import Chain
from imututorial.errors import ConfigurationError

__all__ = ["ChainModel", "JointChain", "chain_model", "euler_zyx_angles", "rotation_about"]

_EX, _EY, _EZ = np.eye(3)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def rotation_about(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """``Rot(axis, angle)`` (..., 3, 3) by Rodrigues' formula (``axis`` a unit (3,))."""
    k = np.asarray(axis, dtype=float)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    th = np.asarray(angle, dtype=float)[..., None, None]
    return np.eye(3) + np.sin(th) * K + (1.0 - np.cos(th)) * (K @ K)


def euler_zyx_angles(R: np.ndarray) -> np.ndarray:
    """``(ψ, θ, φ)`` with ``R = Rz(ψ) Ry(θ) Rx(φ)`` (the free root's three angles)."""
    R = np.asarray(R, dtype=float)
    psi = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    theta = -np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0))
    phi = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    return np.stack([psi, theta, phi], axis=-1)


@dataclass(frozen=True, eq=False)
class JointChain:
    """A tree of one-DoF joints (module doc).

    Attributes
    ----------
    parent
        (n,) int: the frame joint *k* hangs on (0 = world, *j* + 1 = after joint *j*; parents
        come first: ``parent[k] ≤ k``).
    offset
        (n, 3) m, the joint's position in the parent frame.
    axis
        (n, 3) unit axis in the parent frame.
    revolute
        (n,) bool: revolute (True) or prismatic.
    names
        (n,) DoF names.
    """

    parent: np.ndarray
    offset: np.ndarray
    axis: np.ndarray
    revolute: np.ndarray
    names: tuple[str, ...]

    def __post_init__(self):
        n = len(self.names)
        if not (
            self.parent.shape == (n,)
            and self.offset.shape == (n, 3)
            and self.axis.shape == (n, 3)
            and self.revolute.shape == (n,)
        ):
            raise ConfigurationError("JointChain: parent, offset, axis, revolute need n rows")
        if n and (np.any(self.parent > np.arange(n)) or np.any(self.parent < 0)):
            raise ConfigurationError("JointChain: every joint's parent frame must come first")
        if not np.allclose(np.linalg.norm(self.axis, axis=1), 1.0):
            raise ConfigurationError("JointChain: axes must be unit vectors")

    @property
    def n_dofs(self) -> int:
        return len(self.names)

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Frames for DoF values ``q`` (..., n): ``R`` (..., n+1, 3, 3) frame → world, ``o``
        (..., n+1, 3) origins (m), ``u`` (..., n, 3) the joint axes in world coordinates."""
        q = np.asarray(q, dtype=float)
        lead = q.shape[:-1]
        n = self.n_dofs
        R = np.empty((*lead, n + 1, 3, 3))
        o = np.empty((*lead, n + 1, 3))
        u = np.empty((*lead, n, 3))
        R[..., 0, :, :] = np.eye(3)
        o[..., 0, :] = 0.0
        for k in range(n):
            p = int(self.parent[k])
            Rp = R[..., p, :, :]
            u[..., k, :] = Rp @ self.axis[k]
            if self.revolute[k]:
                R[..., k + 1, :, :] = Rp @ rotation_about(self.axis[k], q[..., k])
                o[..., k + 1, :] = o[..., p, :] + Rp @ self.offset[k]
            else:
                R[..., k + 1, :, :] = Rp
                o[..., k + 1, :] = (
                    o[..., p, :] + Rp @ self.offset[k] + q[..., k, None] * u[..., k, :]
                )
        return R, o, u

    def kinematics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray):
        """Outward Newton–Euler recursion from a still world frame.

        Returns ``R``, ``o`` as :meth:`forward` and per frame (..., n+1, 3), world coordinates:
        ``omega``, ``omega_dot`` of the frame (rad/s, rad/s²) and ``acc`` of its origin (m/s²,
        gravity excluded). For joint *k* on frame *p*, with ``r = R_p offset`` (+ ``q u`` if
        prismatic): revolute ``ω = ω_p + q̇ u``, ``ω̇ = ω̇_p + q̈ u + ω_p × q̇ u``; prismatic
        ``ω = ω_p``, ``ω̇ = ω̇_p``; and ``a = a_p + ω̇_p × r + ω_p × (ω_p × r)`` plus, when
        prismatic, ``q̈ u + 2 ω_p × q̇ u``.
        """
        R, o, u = self.forward(q)
        qd = np.asarray(qd, dtype=float)
        qdd = np.asarray(qdd, dtype=float)
        w = np.zeros(o.shape)
        wd = np.zeros(o.shape)
        acc = np.zeros(o.shape)
        for k in range(self.n_dofs):
            p = int(self.parent[k])
            wp, wdp = w[..., p, :], wd[..., p, :]
            r = o[..., k + 1, :] - o[..., p, :]
            a = acc[..., p, :] + _cross(wdp, r) + _cross(wp, _cross(wp, r))
            qu = qd[..., k, None] * u[..., k, :]
            if self.revolute[k]:
                w[..., k + 1, :] = wp + qu
                wd[..., k + 1, :] = wdp + qdd[..., k, None] * u[..., k, :] + _cross(wp, qu)
            else:
                w[..., k + 1, :] = wp
                wd[..., k + 1, :] = wdp
                a = a + qdd[..., k, None] * u[..., k, :] + 2.0 * _cross(wp, qu)
            acc[..., k + 1, :] = a
        return R, o, w, wd, acc


@dataclass(frozen=True, eq=False)
class ChainModel:
    """A :class:`JointChain` built from a chain description, with its segments.

    Attributes
    ----------
    chain
        The kinematics.
    segment_frame
        Segment → the frame index of the segment (after its last DoF); its origin is the
        segment's proximal joint centre.
    distal_m
        Segment → (3,) its distal joint in its own frame (``length_m · axis_segment``; zeros
        without a length).
    root_dofs
        Segment → the DoF indices of a free root (position first if estimated).
    """

    chain: JointChain
    segment_frame: Mapping[str, int]
    distal_m: Mapping[str, np.ndarray]
    root_dofs: Mapping[str, tuple[int, ...]]

    @property
    def n_dofs(self) -> int:
        return self.chain.n_dofs

    @property
    def angle_dofs(self) -> np.ndarray:
        """Indices of the revolute DoFs (angles, wrapped by a filter)."""
        return np.flatnonzero(self.chain.revolute)

    def positions(self, q: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Segment → (proximal, distal) joint centres (..., 3) m in the world."""
        R, o, _ = self.chain.forward(q)
        out = {}
        for seg, f in self.segment_frame.items():
            prox = o[..., f, :]
            out[seg] = (prox, prox + R[..., f, :, :] @ self.distal_m[seg])
        return out


def chain_model(chain: Chain, *, root_position: bool = False) -> ChainModel:
    """The :class:`ChainModel` of a chain description (module doc).

    Parameters
    ----------
    root_position
        Also estimate a free root's position (three prismatic DoFs; observable only through
        the accelerometers' double integral, so it drifts without other information).

    Raises
    ------
    ConfigurationError
        A child with a ``free`` joint (only a root may be free).
    """
    parent, offset, axis, revolute, names = [], [], [], [], []
    frame: dict[str, int] = {}
    distal: dict[str, np.ndarray] = {}
    roots: dict[str, tuple[int, ...]] = {}

    def add(p: int, off, ax, rev: bool, name: str) -> int:
        parent.append(p)
        offset.append(np.asarray(off, dtype=float))
        axis.append(np.asarray(ax, dtype=float) / np.linalg.norm(ax))
        revolute.append(rev)
        names.append(name)
        return len(names)  # the new frame

    for name, seg in chain.segments.items():
        jt = seg.joint.type
        if seg.parent is None:
            f = 0
            if jt == "free":
                start = len(names)
                if root_position:
                    for ax, c in zip((_EX, _EY, _EZ), "xyz", strict=True):
                        f = add(f, np.zeros(3), ax, False, f"{name}_position_{c}")
                for ax, c in zip((_EZ, _EY, _EX), ("heading", "pitch", "roll"), strict=True):
                    f = add(f, np.zeros(3), ax, True, f"{name}_{c}")
                roots[name] = tuple(range(start, len(names)))
            elif jt != "fixed":
                raise ConfigurationError(
                    f"{chain.path.name}: root segment {name!r} has a {jt} joint; a root is "
                    "'free' (estimated) or 'fixed'"
                )
        else:
            if jt == "free":
                raise ConfigurationError(
                    f"{chain.path.name}: segment {name!r}: a free joint is supported for a root "
                    "only"
                )
            if jt == "fixed":
                raise ConfigurationError(
                    f"{chain.path.name}: segment {name!r}: a fixed child joint is not supported "
                    "(merge the segment into its parent)"
                )
            f = frame[seg.parent]
            at = distal[seg.parent]
            axes = seg.joint.axes or ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
            for i, ax in enumerate(axes):
                f = add(f, at if i == 0 else np.zeros(3), ax, True, f"{name}_{i}")
        frame[name] = f
        distal[name] = (seg.length_m or 0.0) * np.asarray(seg.axis_segment, dtype=float)
    jc = JointChain(
        np.asarray(parent, dtype=int).reshape(-1),
        np.asarray(offset, dtype=float).reshape(-1, 3),
        np.asarray(axis, dtype=float).reshape(-1, 3),
        np.asarray(revolute, dtype=bool).reshape(-1),
        tuple(names),
    )
    return ChainModel(
        jc,
        MappingProxyType(frame),
        MappingProxyType(distal),
        MappingProxyType(roots),
    )
