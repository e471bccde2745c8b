"""What :func:`reproduce` returns."""

from __future__ import annotations

from dataclasses import dataclass, field

from imututorial.evaluation.experiment import PaperTables, WristEvaluation
from imututorial.io.paper import RunProtocol
from imututorial.io.recording import DataSet


@dataclass(frozen=True, eq=False)
class Reproduction:
    """Everything :func:`reproduce` computed.

    Attributes
    ----------
    protocols
        Run → the :class:`~imututorial.io.paper.RunProtocol` used (checked or derived).
    calibrations
        Run → the :class:`~imututorial.arm.ArmCalibration` its methods got.
    notes
        The :class:`~imututorial.errors.FallbackWarning` messages issued (each also warned).
    npose_convention
        How the calibration session was read (see :func:`imututorial.calibration.calibrate_arm`).
    presets
        Method label → the preset it ran (with ``preset="oracle"``, ``"paper"`` for the
        methods without an oracle variant: :func:`preset_params`).
    noise
        Run → the :class:`~imututorial.calibration.NoiseSettings` its methods' noise rules
        started from (their own, or the ones passed as ``noise=``).
    lengths
        Side → ``(upper arm mm, forearm mm, source)``: the segment lengths of the calibrations
        (:func:`session_lengths`); the methods that ran the ``oracle`` preset got the true
        lengths instead (``oracle_lengths``, side → ``(upper arm mm, forearm mm)``).
    """

    dataset: DataSet
    evaluations: list[WristEvaluation]
    trajectories: dict[tuple[str, str], object]
    tables: PaperTables
    preset: str
    skipped: list[str] = field(default_factory=list)
    protocols: dict[str, RunProtocol] = field(default_factory=dict)
    calibrations: dict[str, object] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    npose_convention: str = "palms_to_thighs"
    presets: dict[str, str] = field(default_factory=dict)
    noise: dict[str, object] = field(default_factory=dict)
    lengths: dict[str, tuple[float, float, str]] = field(default_factory=dict)
    oracle_lengths: dict[str, tuple[float, float]] = field(default_factory=dict)
