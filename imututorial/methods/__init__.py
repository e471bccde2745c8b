"""The tracking methods of the paper (Sec. 3), one module each, method 6 beyond the paper
(a smoother on method 4), and the registry.

Importing this package registers every method in :data:`~imututorial.methods.base.METHODS`
(name → :class:`MethodSpec`).
"""

from imututorial.methods import (
    m1_kf_quest,
    m2_quat_ekf,
    m3_complementary,  # noqa: F401  (registers m3-pure, m3-perfect)
    m4_chain_ekf,  # noqa: F401  (registers m4)
    m5_dh_ukf,  # noqa: F401  (registers m5)
    m6_smoother,  # noqa: F401  (registers m6, beyond the paper)
)
from imututorial.methods.base import (
    METHODS,
    ArmCalibration,
    ArmInput,
    MethodSpec,
    SegmentSignals,
    Trajectory,
    register,
)

__all__ = [
    "METHODS",
    "ArmCalibration",
    "ArmInput",
    "MethodSpec",
    "SegmentSignals",
    "Trajectory",
    "m1_kf_quest",
    "m2_quat_ekf",
    "register",
]
