"""The data types shared by calibration, kinematics and the methods.

``SegmentSignals`` (one unit's signals over a run), ``ArmCalibration`` (what calibration gives
one arm), ``ArmInput`` (a method's input) and ``Trajectory`` (a method's output). They live
here, below both :mod:`imututorial.calibration` and :mod:`imututorial.methods`, so that the
dependencies point one way. :mod:`imututorial.methods.base` re-exports them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from imututorial.errors import ConfigurationError

__all__ = ["ArmCalibration", "ArmInput", "SegmentSignals", "Trajectory"]


@dataclass(frozen=True, eq=False)
class SegmentSignals:
    """One unit's signals over a run, in its sensor frame (drops already repaired).

    acc (n, 3) m/s² specific force; gyro (n, 3) rad/s; mag (n, 3) magnetometer units with the
    hard-iron offset **already removed** by the calibration step, or ``None`` (a 6D unit, or a
    magnetometer not to be used: methods 1-3 then run without it).
    """

    acc: np.ndarray
    gyro: np.ndarray
    mag: np.ndarray | None = None

    def __post_init__(self):
        n = self.acc.shape[0]
        for name in ("acc", "gyro", "mag"):
            a = getattr(self, name)
            if a is None and name == "mag":
                continue
            if a.shape != (n, 3):
                raise ConfigurationError(f"SegmentSignals.{name}: expected ({n}, 3), got {a.shape}")
            if not np.isfinite(a).all():
                raise ConfigurationError(f"SegmentSignals.{name} contains NaN or Inf")

    @property
    def n_samples(self) -> int:
        return int(self.acc.shape[0])

    def select(self, index: slice | np.ndarray) -> SegmentSignals:
        mag = None if self.mag is None else self.mag[index]
        return SegmentSignals(self.acc[index], self.gyro[index], mag)


@dataclass(frozen=True, eq=False)
class ArmCalibration:
    """What the calibration step provides for one arm (see :mod:`imututorial.calibration`).

    Attributes
    ----------
    side
        ``"L"`` or ``"R"``.
    upper_arm_length_mm, forearm_length_mm
        la, lf (the authors: 280, 265).
    g_npose, m_npose
        Per segment (``"upper_arm"``, ``"forearm"``): mean accelerometer (m/s²) and
        offset-corrected magnetometer in the sensor frame during the N-pose.
    g_ref, m_ref
        The global reference vectors: mean accelerometer and magnetometer of the reference
        unit in the static table recording (the "world" of methods 1-3, as in the authors'
        code), in that unit's frame.
    cov_npose
        Per segment: N-pose covariances ``{"acc": (3,3), "mag": (3,3), "gyro": (3,3)}``.
    gyro_bias
        Per segment (3,) rad/s, estimated at rest; methods decide whether to use it.
    R_segment_sensor
        Optional per segment (3, 3): sensor-to-segment rotation from N- and T-pose.
    mag_calibration
        Per unit (limb name, e.g. ``"L_upper_arm"``, ``"cam_imu"``): the
        :class:`imututorial.calibration.MagCalibration` whose offset (and soft-iron correction
        if ``mag_soft_iron``) was removed from ``m_npose``, ``m_ref`` and the run's signals.
    mag_soft_iron
        Whether the soft-iron correction is applied too (the authors: offset only).
    reference_unit
        The unit that defines ``g_ref``, ``m_ref`` (the authors: ``"cam_imu"``).
    units
        Segment → unit (limb name) used for it, e.g. ``{"upper_arm": "L_upper_arm"}``.
    npose_window
        The sub-window of the N-pose rows the N-pose statistics used (``None``: all rows).
    """

    side: str
    upper_arm_length_mm: float
    forearm_length_mm: float
    g_npose: Mapping[str, np.ndarray]
    m_npose: Mapping[str, np.ndarray]
    g_ref: np.ndarray
    m_ref: np.ndarray
    cov_npose: Mapping[str, Mapping[str, np.ndarray]]
    gyro_bias: Mapping[str, np.ndarray] = field(default_factory=dict)
    R_segment_sensor: Mapping[str, np.ndarray] = field(default_factory=dict)
    mag_calibration: Mapping[str, Any] = field(default_factory=dict)
    mag_soft_iron: bool = False
    reference_unit: str = "cam_imu"
    units: Mapping[str, str] = field(default_factory=dict)
    npose_window: Any = None


@dataclass(frozen=True, eq=False)
class ArmInput:
    """Everything a method gets for one arm and one run.

    ``segments`` holds :class:`SegmentSignals` for ``"upper_arm"`` and ``"forearm"`` (and, for
    methods that use them, ``"shoulder"``, ``"trunk"``, ``"head"``); ``dt`` is the sample
    period (s); ``camera`` optional wrist observations (method 4).
    """

    side: str
    dt: float
    segments: Mapping[str, SegmentSignals]
    calibration: ArmCalibration
    camera: Mapping[str, np.ndarray] | None = None

    @property
    def n_samples(self) -> int:
        return self.segments["upper_arm"].n_samples

    def select(self, index: slice) -> ArmInput:
        """The same input restricted to ``index`` (a slice of samples)."""
        return ArmInput(
            self.side,
            self.dt,
            MappingProxyType({k: v.select(index) for k, v in self.segments.items()}),
            self.calibration,
            self.camera,
        )


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A method's estimate of one run, in the method's own frame (shoulder at the origin).

    Attributes
    ----------
    method
        Registry name.
    q_upper_arm, q_forearm : (n, 4)
        Segment orientations ``q_wb`` in the method's world frame (w, x, y, z).
    elbow_mm, wrist_mm : (n, 3) mm
        Elbow and wrist relative to the shoulder joint, in the method's world frame.
    joint_angles : (n, k) rad or None
        For the chain methods.
    diagnostics
        Internal signals for plots and tests (e.g. ``P_trace``, ``rejected``), each (n, ...).
    final_state
        The filter state after the last sample: pass it as ``state=`` to continue the run.
    """

    method: str
    q_upper_arm: np.ndarray
    q_forearm: np.ndarray
    elbow_mm: np.ndarray
    wrist_mm: np.ndarray
    joint_angles: np.ndarray | None = None
    diagnostics: Mapping[str, np.ndarray] = field(default_factory=dict)
    final_state: Any = None

    @property
    def n_samples(self) -> int:
        return int(self.wrist_mm.shape[0])
