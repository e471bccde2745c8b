"""The windows of a run (alignment origins, evaluated range, cycles, N-pose rows), from
:mod:`imututorial.pipelines.protocol`, and the runs of the paper's tables."""

from __future__ import annotations

from imututorial.io.paper import RunProtocol
from imututorial.io.recording import DataSet
from imututorial.pipelines.protocol import derive_windows, run_protocol

PAPER_RUNS: tuple[str, ...] = ("L_EF", "L_SF", "L_SA")


def derive_protocol(dataset: DataSet, run: str) -> RunProtocol:
    """Every window of ``run`` from the data, whatever is given:
    :func:`imututorial.pipelines.protocol.derive_windows`."""
    return derive_windows(dataset, run)


def protocol_for(dataset: DataSet, run: str, *, indices: str = "auto") -> RunProtocol:
    """The windows of ``run`` (alignment origins, evaluated range, cycles, N-pose rows),
    checked against the data where given and derived from it where not:
    :func:`imututorial.pipelines.protocol.run_protocol`, the one place that decides them."""
    return run_protocol(dataset, run, indices=indices)
