"""The subjects of a study: their seeds, their twin configurations and their data sets in memory."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from imututorial.calibration.camera import camera_from_struct
from imututorial.errors import ConfigurationError
from imututorial.io.recording import DataSet, session_from_struct

#: Columns of the per-subject table that describe the subject (from its truth file).
SUBJECT_COLUMNS = (
    "stature_m",
    "upper_arm_m",
    "forearm_m",
    "carrying_angle_deg",
    "vicon_lag_samples",
)


def subject_seed(seed: int, index: int) -> int:
    """The twin seed of subject ``index`` of a study with ``seed`` (``SeedSequence.spawn``)."""
    if index < 0:
        raise ConfigurationError(f"subject index {index} must be >= 0")
    child = np.random.SeedSequence(seed).spawn(index + 1)[index]
    return int(child.generate_state(1, np.uint32)[0])


def subject_config(base, seed: int, index: int):
    """The :class:`~imututorial.twin.TwinConfig` of subject ``index``: ``base`` with the
    subject's seed. The subject performs every run of ``base`` (all ten by default), whichever
    runs are evaluated, so its calibration (whose magnetometer fit uses the analysis session)
    and its results do not depend on the runs asked for."""
    return base.replace(seed=subject_seed(seed, index))


def memory_dataset(config):
    """The twin data set of ``config`` built in memory, through the same readers as the files.

    Equivalent to :func:`imututorial.pipelines.reproduce.twin_dataset` (which writes the ``.mat``,
    truth and ``lengths.csv`` files and reads them back; a test checks that both give the same
    results) without the cost of compressing and writing them; the lengths are the same
    tape-measured ones (:func:`imututorial.twin.writer.measured_lengths`).
    """
    # lazy: a slow import (measured); the twin is slow to import
    from imututorial.twin import simulate_all
    from imututorial.twin.writer import measured_lengths, session_struct, truth_dict

    sessions = simulate_all(config)
    read, cams = {}, {}
    for kind, s in sessions.items():
        q = session_struct(s)
        for key in ("sensors", "limbs", "labels"):  # cell arrays load as lists of str
            q["imu"][key] = [str(x) for x in q["imu"][key]]
        path = Path(f"<twin seed {config.seed} in memory>") / f"{s.name}.mat"
        read[kind] = session_from_struct(q, path)
        cams[kind] = camera_from_struct(q, path)
    return DataSet(
        "twin",
        read["static"],
        read["calibration"],
        read["analysis"],
        truth=truth_dict(sessions["analysis"]),
        camera={"calibration": cams["calibration"], "analysis": cams["analysis"]},
        lengths=measured_lengths(
            sessions["analysis"], str(Path(f"<twin seed {config.seed} in memory>/lengths.csv"))
        ),
    )


def _base_config(profile, config):
    # lazy: the twin is slow to import
    from imututorial.twin import TwinConfig
    from imututorial.twin.config import profile as named_profile

    if config is not None:
        if not isinstance(config, TwinConfig):
            raise ConfigurationError(f"config must be a TwinConfig, got {type(config).__name__}")
        return config
    return named_profile(profile)


def check_runs(run_list) -> None:
    """Raises a :class:`~imututorial.errors.ConfigurationError` for a run the twin does not
    know."""
    # lazy: the twin is slow to import
    from imututorial.twin.config import ALL_RUNS

    bad = [r for r in run_list if r not in ALL_RUNS]
    if bad:
        raise ConfigurationError(f"unknown run(s) {bad}; known: {list(ALL_RUNS)}")
