"""The N-pose noise settings :func:`reproduce` gives a run's methods, without running one."""

from __future__ import annotations

import warnings
from collections.abc import Iterable

from imututorial.calibration import NoiseSettings
from imututorial.errors import FallbackWarning
from imututorial.io.paper import RunProtocol
from imututorial.io.recording import DataSet

from ._calibration import _calibrate, _convention
from ._subject import session_lengths
from ._windows import PAPER_RUNS, protocol_for


def noise_settings(
    dataset: DataSet,
    runs: Iterable[str] = PAPER_RUNS,
    *,
    indices: str = "auto",
    npose_convention: str | None = None,
) -> dict[str, object]:
    """Run → the :class:`~imututorial.calibration.NoiseSettings` that :func:`reproduce` gives
    the run's methods by default (the N-pose rest of ``dataset`` itself), without running a
    method: the baseline a study passes as ``reproduce(..., noise=...)`` to other versions of
    the same subject. ``indices`` and ``npose_convention`` as for :func:`reproduce`. The
    calibration's fallback warnings are not repeated here."""
    runs = list(runs)
    out = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FallbackWarning)
        protos = {run: protocol_for(dataset, run, indices=indices) for run in runs}
        first = protos[runs[0]]
        convention = _convention(
            dataset, npose_convention, runs[0].split("_")[0], [], first.npose_window
        )
        for run, proto in protos.items():
            side = run.split("_")[0]
            (ua, fa), _ = session_lengths(dataset, side)
            cal = _calibrate(dataset, side, proto, convention, (ua, fa))
            out[run] = NoiseSettings.of(cal, _noise_source(dataset, proto))
    return out


def _noise_source(dataset: DataSet, protocol: RunProtocol) -> str:
    rows = protocol.npose_rows
    where = "all rows" if rows is None else f"rows {rows[0]}:{rows[1]}"
    return f"{dataset.calibration.path.name} q.seg.N {where}"
