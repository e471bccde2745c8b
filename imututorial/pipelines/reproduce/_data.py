"""Loading a data set: the three UpS-format sessions of a folder, or a simulated twin."""

from __future__ import annotations

import tempfile
from pathlib import Path

from imututorial.calibration.camera import read_camera
from imututorial.errors import ConfigurationError, DataNotFoundError
from imututorial.io.lengths import LENGTHS_FILE, read_lengths
from imututorial.io.recording import DataSet, read_session

LAYOUTS = {"real": ("UpS1", "UpS4", "UpS10"), "twin": ("TwinS1", "TwinS4", "TwinS10")}


def load_dataset(
    directory: str | Path | None = None,
    *,
    static: str | Path | None = None,
    calibration: str | Path | None = None,
    analysis: str | Path | None = None,
) -> DataSet:
    """Read a data set: from ``directory`` by file name, or from three explicit paths.

    The subject's segment lengths are read from the ``lengths.csv`` beside the analysis
    session when there is one (:func:`imututorial.io.lengths.read_lengths`: columns
    ``side,segment,length_mm``, rows ``L,upper_arm,312`` …) into
    :attr:`~imututorial.io.recording.DataSet.lengths`.

    Raises
    ------
    DataNotFoundError
        A session is missing (the message lists what was looked for).
    """
    explicit = [static, calibration, analysis]
    if all(p is not None for p in explicit):
        paths = [Path(p) for p in explicit]  # type: ignore[arg-type]
        kind = "twin" if paths[2].stem.startswith("Twin") else "real"
    else:
        if directory is None:
            raise ConfigurationError("give a data folder or all three session paths")
        d = Path(directory)
        found = [
            (k, [d / f"{s}.mat" for s in stems])
            for k, stems in LAYOUTS.items()
            if all((d / f"{s}.mat").is_file() for s in stems)
        ]
        if found:
            kind, paths = found[0]
        else:
            wanted = " or ".join(", ".join(f"{s}.mat" for s in v) for v in LAYOUTS.values())
            raise DataNotFoundError(
                f"{d}: no complete data set (looked for {wanted}); run 'imututorial fetch' for "
                "the real sessions or 'imututorial twin --out DIR' for the twin"
            )
    # lazy: a slow import (measured)

    sessions = [read_session(p) for p in paths]
    camera = {"calibration": read_camera(paths[1]), "analysis": read_camera(paths[2])}
    truth = None
    truth_path = paths[2].with_name(f"{paths[2].stem}_truth.h5")
    if truth_path.is_file():
        # lazy: the twin is slow to import
        from imututorial.twin import read_truth

        truth = read_truth(truth_path)
    lengths_path = paths[2].with_name(LENGTHS_FILE)
    lengths = read_lengths(lengths_path) if lengths_path.is_file() else None
    return DataSet(kind, *sessions, truth=truth, camera=camera, lengths=lengths)


def twin_dataset(config=None, directory: str | Path | None = None) -> DataSet:
    """Simulate a twin data set, write it in the authors' format and read it back.

    Going through the files exercises the very readers the real data use. Without
    ``directory`` the files live in a temporary folder that is removed once read.
    """
    # lazy: the twin is slow to import
    from imututorial.twin import TwinConfig, simulate_all, write_sessions

    sessions = simulate_all(config or TwinConfig())
    if directory is not None:
        write_sessions(sessions, directory, overwrite=True)
        return load_dataset(directory)
    with tempfile.TemporaryDirectory() as tmp:
        write_sessions(sessions, tmp)
        return load_dataset(tmp)
