"""One subject of a population: body, placement of the units, soft tissue, Vicon lag.

:func:`draw_subject` turns the distributions of a :class:`~imututorial.twin.config.TwinConfig`
(:class:`~imututorial.twin.config.SubjectModel`, :class:`~imututorial.twin.config.SoftTissue`,
:class:`~imututorial.twin.config.ViconErrors`) into the values of one subject, from a random
stream of its own (``[seed, 7001]``), so the other streams of the twin (noise, schedules) are
the same whether or not a subject is drawn, and the profile ``ideal`` gives the same data as
before the population existed. With every spread at 0 the subject is the fixed
:class:`~imututorial.twin.body.Anthropometry` of the config with the nominal mounting.

Every draw is made whether or not its source is switched on (a switched-off source ignores its
draw), so switching one source leaves the drawn values of every other source unchanged: the
error budget (:mod:`imututorial.pipelines.budget`) compares each subject with and without one
source. Draws added later come from streams of their own (``[seed, 7002]`` the soft-tissue coupling,
``[seed, 7003]`` the N/T convention), so the earlier draws kept their values. The profiles
``realistic`` (every spread on) and ``ideal`` (none) get the same values as when the draws were made
only for the sources switched on.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from imututorial.twin.body import Anthropometry
from imututorial.twin.config import SoftTissue, TwinConfig
from imututorial.twin.sensors import CLUSTERS

__all__ = ["ARM_UNITS", "NOMINAL_PLACEMENT", "Placement", "Subject", "draw_subject"]

#: The units on the arm segments, which get a drawn placement and the soft-tissue artefact.
ARM_UNITS: tuple[str, ...] = ("L_upper_arm", "R_upper_arm", "L_lower_arm", "R_lower_arm")
#: Nominal placement of an arm unit — position along the segment (fraction of its length from
#: the proximal joint) and distance of the unit from the bone's axis (m), on the lateral side.
NOMINAL_PLACEMENT: dict[str, tuple[float, float]] = {
    "upper_arm": (0.66, 0.045),
    "lower_arm": (0.92, 0.030),
}
#: Stature at which the twin's default anthropometry holds (the lengths that do not come from
#: a stature fraction are scaled by ``H / REFERENCE_STATURE_M``).
REFERENCE_STATURE_M = 1.75


@dataclass(frozen=True)
class Placement:
    """Where an arm unit sits: along the segment, around it, and off the bone's axis."""

    along: float  # fraction of the segment length from the proximal joint
    around_rad: float  # rotation about the segment's long axis away from lateral
    radius_m: float  # distance from the bone's axis


@dataclass(frozen=True, eq=False)
class Subject:
    """The drawn values of one subject (all written to the truth file as ``subject/*``)."""

    anthropometry: Anthropometry
    stature_m: float | None = None
    female: bool | None = None
    placement: dict[str, Placement] = field(default_factory=dict)
    axial_lag: dict[str, float] = field(default_factory=dict)
    cluster_offset_m: dict[str, np.ndarray] = field(default_factory=dict)
    vicon_lag_samples: int = 0
    #: arm unit → its soft-tissue coupling to the elevation (upper arm) or the elbow flexion
    #: (forearm): (axial turn rad/rad, tilt rad/rad, slide m/rad); see ``SoftTissue``
    sta_coupling: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    #: how the subject stands in N and T (``MotionOptions.pose_convention``: "thighs" or
    #: "authors"), drawn when the config says "drawn"
    pose_convention: str = "thighs"

    def truth(self) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {
            "subject/upper_arm_m": np.array(self.anthropometry.upper_arm),
            "subject/forearm_m": np.array(self.anthropometry.forearm),
            "subject/carrying_angle_deg": np.array(self.anthropometry.carrying_angle_deg),
            "subject/vicon_lag_samples": np.array(self.vicon_lag_samples),
        }
        # the name of imututorial.calibration.NPOSE_CONVENTIONS (truth only)
        out["subject/npose_convention"] = np.bytes_(
            "authors" if self.pose_convention == "authors" else "palms_to_thighs"
        )
        if self.stature_m is not None:
            out["subject/stature_m"] = np.array(self.stature_m)
            out["subject/female"] = np.array(bool(self.female))
        for limb, k in self.axial_lag.items():
            out[f"units/{limb}/sta_axial_lag"] = np.array(k)
        for limb, (axial, tilt, slide) in self.sta_coupling.items():
            out[f"units/{limb}/sta_coupling_axial"] = np.array(axial)
            out[f"units/{limb}/sta_coupling_tilt"] = np.array(tilt)
            out[f"units/{limb}/sta_coupling_slide_m"] = np.array(slide)
        for limb, off in self.cluster_offset_m.items():
            out[f"clusters/{limb}/offset_in_sensor_m"] = off
        return out


def _anthropometry(config: TwinConfig, rng: np.random.Generator):
    # every draw is made whatever the switches (see the module doc), in the order of the
    # profile realistic: the carrying angle, the sex, the stature, five length spreads
    m = config.subject
    base = config.anthropometry
    lo, hi = m.carrying_angle_deg
    carrying_drawn = float(rng.uniform(lo, hi))
    female = bool(rng.random() < m.female_fraction)
    z_stature = float(rng.standard_normal())
    z_lengths = iter(rng.standard_normal(5))
    carrying = carrying_drawn if any(m.carrying_angle_deg) else base.carrying_angle_deg
    if not m.from_stature:
        return dataclasses.replace(base, carrying_angle_deg=carrying), None, None
    mean, sd = m.stature_female_m if female else m.stature_male_m
    H = float(mean + sd * z_stature)

    def spread(x: float) -> float:
        z = next(z_lengths)
        return float(x * (1.0 + m.length_cv * z)) if m.length_cv else x

    scale = H / REFERENCE_STATURE_M
    a = dataclasses.replace(
        base,
        upper_arm=spread(0.186 * H),
        forearm=spread(0.146 * H),
        pelvis_height=spread(0.530 * H),
        # acromion height 0.818 H = pelvis + 0.10 (lumbar joint) + this + 0.02 (acromion)
        lumbar_to_sternum=spread(0.288 * H - 0.12),
        clavicle=spread(base.clavicle * scale),
        sternum_to_neck=base.sternum_to_neck * scale,
        carrying_angle_deg=carrying,
    )
    return a, H, female


def draw_subject(config: TwinConfig) -> Subject:
    """The subject of ``config`` (deterministic for ``config.seed``)."""
    rng = np.random.default_rng([config.seed, 7001])
    a, H, female = _anthropometry(config, rng)
    m, sta, v = config.subject, config.soft_tissue, config.vicon
    placement, lag = {}, {}
    for limb in ARM_UNITS:
        kind = limb.split("_", 1)[1]
        along0, radius0 = NOMINAL_PLACEMENT[kind]
        z_along, z_around, z_skin = rng.standard_normal(3)
        along = along0 + m.along_sd * z_along
        around = np.deg2rad(m.around_deg) * z_around if m.around_deg else 0.0
        radius = radius0 + 1e-3 * m.skin_sd_mm * z_skin
        placement[limb] = Placement(
            float(np.clip(along, 0.3, 0.97)), float(around), float(max(radius, 0.015))
        )
        lo, hi = sta.upper_arm_axial if kind == "upper_arm" else sta.forearm_axial
        lag[limb] = float(rng.uniform(lo, hi))
    offsets = {}
    for name in CLUSTERS:
        z = rng.standard_normal(3)
        offsets[name] = np.asarray(v.cluster_offset_mm, float) * 1e-3 + (
            1e-3 * v.cluster_offset_sd_mm * z
        )
    vicon_lag = v.lag_samples
    if v.lag_samples_max > v.lag_samples:  # the last draw: nothing after it depends on it
        vicon_lag = int(rng.integers(v.lag_samples, v.lag_samples_max + 1))
    return Subject(
        a,
        H,
        female,
        placement,
        lag,
        offsets,
        vicon_lag,
        _sta_coupling(config),
        _pose_convention(config),
    )


def _pose_convention(config: TwinConfig) -> str:
    """The subject's N/T convention; ``"drawn"`` from a stream of its own (``[seed, 7003]``)."""
    m = config.motion
    u = float(np.random.default_rng([config.seed, 7003]).random())
    if m.pose_convention == "drawn":
        return "authors" if u < m.authors_probability else "thighs"
    return m.pose_convention


def _sta_coupling(config: TwinConfig) -> dict[str, tuple[float, float, float]]:
    """Every arm unit's elevation / flexion coupling (``SoftTissue``), from a stream of its own
    (``[seed, 7002]``): the other draws of the subject do not depend on it. Drawn whether or
    not the coupling is on (0 when off)."""
    sta = config.soft_tissue
    rng = np.random.default_rng([config.seed, 7002])
    out = {}
    for limb in ARM_UNITS:
        kind = limb.split("_", 1)[1]
        z = rng.random(3)
        (a0, a1), (t0, t1), (s0, s1) = (getattr(sta, f) for f in SoftTissue.COUPLING[kind])
        out[limb] = (
            float(a0 + (a1 - a0) * z[0]),
            float(t0 + (t1 - t0) * z[1]),
            float(1e-3 * (s0 + (s1 - s0) * z[2])),
        )
    return out
