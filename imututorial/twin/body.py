"""The twin's body: a tree of rigid segments joined by revolute degrees of freedom.

Frames
    World = the Vicon frame (right-handed, z up, metres inside the twin). Every segment frame
    coincides with the pelvis frame in the zero posture: x forward, y to the subject's left,
    z up. In the zero posture the subject stands upright with the arms hanging, palms facing
    the thighs (the N-pose).
Joints
    A joint is an ordered list of rotations about axes fixed in the moving frame (intrinsic):
    ``R_parent_child = R(a₁, θ₁) R(a₂, θ₂) …``. Axes are chosen so that positive angles are
    the anatomical directions on both sides: flexion forward, abduction away from the body,
    internal rotation and pronation towards the midline, clavicle elevation upwards and
    retraction backwards.

:func:`forward` propagates orientation, angular velocity and acceleration, and the linear
acceleration of every joint centre outward from the pelvis (the recursive Newton–Euler
kinematics of a serial chain), exactly from the joint angles and their first two derivatives.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from imututorial.errors import ConfigurationError

__all__ = [
    "Anthropometry",
    "Body",
    "BodyState",
    "Segment",
    "SegmentState",
    "forward",
    "rotation_about",
]

X, Y, Z = np.eye(3)


@dataclass(frozen=True)
class Anthropometry:
    """Body dimensions (metres). Defaults: the authors' la = 280 mm, lf = 265 mm.

    Attributes
    ----------
    upper_arm
        Shoulder joint centre to elbow (la).
    forearm
        Elbow to wrist joint centre (lf).
    shoulder_below_acromion
        Shoulder joint centre below the acromion (45 mm).
    clavicle
        Sternoclavicular joint to acromion, lateral distance.
    pelvis_height
        Pelvis origin above the floor.
    lumbar_to_sternum
        Lumbar joint to the sternoclavicular joints, height.
    sternum_to_neck
        Sternoclavicular joints to the neck joint (C7), height.
    carrying_angle_deg
        Elbow carrying angle (degrees, not metres): the extended forearm deviates laterally
        from the humeral axis by this angle. The elbow axis is tilted by half of it against
        the humerus and by half against the forearm, so that the forearm folds onto the
        humerus in full flexion. 0: a straight arm.
    """

    upper_arm: float = 0.280
    forearm: float = 0.265
    shoulder_below_acromion: float = 0.045
    clavicle: float = 0.165
    pelvis_height: float = 0.95
    lumbar_to_sternum: float = 0.42
    sternum_to_neck: float = 0.06
    carrying_angle_deg: float = 0.0

    def __post_init__(self):
        if not (0.0 <= self.carrying_angle_deg <= 30.0):
            raise ConfigurationError(
                f"Anthropometry.carrying_angle_deg = {self.carrying_angle_deg}° is not plausible"
            )
        for name, value in self.__dict__.items():
            if name == "carrying_angle_deg":
                continue
            if not (0.0 < value < 3.0):
                raise ConfigurationError(f"Anthropometry.{name} = {value} m is not plausible")


@dataclass(frozen=True)
class Segment:
    """One rigid segment: its parent, where its joint sits and the joint's axes.

    Attributes
    ----------
    name, parent
        ``parent`` is None for the root (fixed in the world).
    offset
        Joint centre in the parent frame (m).
    dofs
        Names of the joint's degrees of freedom, in rotation order.
    axes
        Unit axis of each DoF in the moving frame.
    """

    name: str
    parent: str | None
    offset: tuple[float, float, float]
    dofs: tuple[str, ...] = ()
    axes: tuple[tuple[float, float, float], ...] = ()


@dataclass(frozen=True)
class Body:
    """A tree of segments (parents listed before children) and the root's world pose."""

    segments: tuple[Segment, ...]
    root_position: tuple[float, float, float]
    root_heading: float  # rad, rotation of the root about world z
    anthropometry: Anthropometry = field(default_factory=Anthropometry)

    def __post_init__(self):
        seen: set[str] = set()
        for s in self.segments:
            if s.parent is not None and s.parent not in seen:
                raise ConfigurationError(f"segment {s.name}: parent {s.parent} must come first")
            if len(s.dofs) != len(s.axes):
                raise ConfigurationError(f"segment {s.name}: one axis per DoF")
            seen.add(s.name)

    @property
    def dofs(self) -> tuple[str, ...]:
        return tuple(d for s in self.segments for d in s.dofs)

    @property
    def constant_dofs(self) -> dict[str, float]:
        """DoFs that hold a fixed angle given by the anthropometry (the carrying angle), rad."""
        half = 0.5 * np.deg2rad(self.anthropometry.carrying_angle_deg)
        return {
            f"{side}_{part}": half
            for side in ("L", "R")
            for part in ("carrying_humeral", "carrying_ulnar")
        }

    def segment(self, name: str) -> Segment:
        for s in self.segments:
            if s.name == name:
                return s
        raise ConfigurationError(f"no segment {name!r}")

    @classmethod
    def standard(
        cls,
        anthropometry: Anthropometry | None = None,
        *,
        position: tuple[float, float, float] = (0.8, 0.2, None),  # type: ignore[assignment]
        heading: float = np.deg2rad(-100.0),
    ) -> Body:
        """Pelvis, trunk, head, both shoulder girdles, upper arms and forearms."""
        a = anthropometry or Anthropometry()
        segs = [
            Segment("pelvis", None, (0.0, 0.0, 0.0)),
            Segment(
                "trunk",
                "pelvis",
                (0.0, 0.0, 0.10),
                ("lumbar_flexion", "lumbar_lateral", "lumbar_rotation"),
                (tuple(Y), tuple(-X), tuple(Z)),
            ),
            Segment(
                "head",
                "trunk",
                (0.0, 0.0, a.lumbar_to_sternum + a.sternum_to_neck),
                ("neck_flexion", "neck_rotation"),
                (tuple(Y), tuple(Z)),
            ),
        ]
        for side, s in (("L", 1.0), ("R", -1.0)):
            segs += [
                Segment(
                    f"{side}_clavicle",
                    "trunk",
                    (0.0, s * 0.02, a.lumbar_to_sternum),
                    (f"{side}_sc_elevation", f"{side}_sc_retraction"),
                    (tuple(s * X), tuple(s * Z)),
                ),
                Segment(
                    f"{side}_upper_arm",
                    f"{side}_clavicle",
                    (-0.02, s * a.clavicle, 0.02 - a.shoulder_below_acromion),
                    (
                        f"{side}_shoulder_flexion",
                        f"{side}_shoulder_abduction",
                        f"{side}_shoulder_rotation",
                    ),
                    (tuple(-Y), tuple(s * X), tuple(-s * Z)),
                ),
                Segment(
                    f"{side}_forearm",
                    f"{side}_upper_arm",
                    (0.0, 0.0, -a.upper_arm),
                    (
                        f"{side}_carrying_humeral",
                        f"{side}_elbow_flexion",
                        f"{side}_carrying_ulnar",
                        f"{side}_pronation",
                    ),
                    (tuple(s * X), tuple(-Y), tuple(s * X), tuple(-s * Z)),
                ),
            ]
        z = a.pelvis_height if position[2] is None else position[2]
        return cls(tuple(segs), (position[0], position[1], z), heading, a)


def rotation_about(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) about a fixed unit ``axis`` by ``angle`` (n,) (Rodrigues)."""
    k = np.asarray(axis, dtype=float)
    k = k / np.linalg.norm(k)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    th = np.asarray(angle, dtype=float)[..., None, None]
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * (K @ K)


@dataclass(frozen=True, eq=False)
class SegmentState:
    """World kinematics of one segment frame over time.

    ``R`` (n, 3, 3) maps segment to world; ``omega``, ``alpha`` (n, 3) are its angular
    velocity and acceleration in world coordinates (rad/s, rad/s²); ``p``, ``v``, ``a`` (n, 3)
    the position, velocity and acceleration of its origin (the joint centre; m, m/s, m/s²).
    """

    R: np.ndarray
    omega: np.ndarray
    alpha: np.ndarray
    p: np.ndarray
    v: np.ndarray
    a: np.ndarray

    def point(self, c: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration (world) of the point ``c`` fixed in the segment."""
        r = self.R @ np.asarray(c, dtype=float)
        w_r = np.cross(self.omega, r)
        return (
            self.p + r,
            self.v + w_r,
            self.a + np.cross(self.alpha, r) + np.cross(self.omega, w_r),
        )


BodyState = Mapping[str, SegmentState]


def forward(
    body: Body,
    angles: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
) -> dict[str, SegmentState]:
    """Kinematics of every segment from joint angles and their derivatives.

    Parameters
    ----------
    angles
        For every DoF of ``body``: ``(θ, θ̇, θ̈)`` arrays of the same length n.
    """
    missing = [d for d in body.dofs if d not in angles]
    if missing:
        raise ConfigurationError(f"no angle profile for DoF(s) {missing}")
    n = len(next(iter(angles.values()))[0])
    zeros = np.zeros((n, 3))
    states: dict[str, SegmentState] = {}
    for seg in body.segments:
        if seg.parent is None:
            R = np.broadcast_to(rotation_about(Z, np.array(body.root_heading)), (n, 3, 3))
            p = np.broadcast_to(np.asarray(body.root_position, dtype=float), (n, 3))
            parent = SegmentState(R.copy(), zeros, zeros, p.copy(), zeros, zeros)
            R_prev, w_prev, al_prev = parent.R, zeros, zeros
            joint_p, joint_v, joint_a = parent.p, zeros, zeros
        else:
            parent = states[seg.parent]
            joint_p, joint_v, joint_a = parent.point(seg.offset)
            R_prev, w_prev, al_prev = parent.R, parent.omega, parent.alpha
        for dof, axis in zip(seg.dofs, seg.axes, strict=True):
            th, thd, thdd = (np.asarray(x, dtype=float) for x in angles[dof])
            u = R_prev @ np.asarray(axis, dtype=float)
            al_prev = al_prev + u * thdd[:, None] + np.cross(w_prev, u * thd[:, None])
            w_prev = w_prev + u * thd[:, None]
            R_prev = R_prev @ rotation_about(axis, th)
        states[seg.name] = SegmentState(
            np.ascontiguousarray(R_prev), w_prev, al_prev, joint_p, joint_v, joint_a
        )
    return states
