"""Shared fixtures: the authors' real files from ``../shared/data`` (beside the checkout).

The files are not part of the project (they may not be redistributed). Every fixture that needs
one skips with a clear reason when it is absent, so a user's clone still passes; the parsed
files are read once per session.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from imututorial.io.recording import Session, read_session
from imututorial.io.results import StoredResults, read_stored_results

#: The checkout (``<checkout>/tests/conftest.py`` -> ``<checkout>``): the tests' one root.
ROOT = Path(__file__).resolve().parents[1]
#: ``../shared`` beside the checkout.
SHARED_DIR = ROOT.parent / "shared"
UPS1_NAME = "UpS1.mat"
RESULTS_NAME = "model_res_290715_1314.mat"


def _shared_file(relative: str) -> Path:
    path = SHARED_DIR / relative
    if not path.is_file():
        pytest.skip(
            f"../shared/{relative} not available: these tests read the authors' file from "
            f"{path} (beside the checkout; it is not redistributed with the project)"
        )
    return path


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """``../shared`` (reference material beside the checkout); skips when absent."""
    if not SHARED_DIR.is_dir():
        pytest.skip(f"../shared not available: no reference folder at {SHARED_DIR}")
    return SHARED_DIR


@pytest.fixture(scope="session")
def shared_csv():
    """A function giving the path of a cross-check export in ``../shared/data`` (or skipping)."""

    def get(name: str) -> Path:
        return _shared_file(f"data/{name}")

    return get


@pytest.fixture(scope="session")
def ups1_path() -> Path:
    """``../shared/data/UpS1.mat``: the 1-s static recording on the table."""
    return _shared_file(f"data/{UPS1_NAME}")


@pytest.fixture(scope="session")
def results_path() -> Path:
    """``../shared/data/model_res_290715_1314.mat``: stored results of methods 4, 5 on L_EF."""
    return _shared_file(f"data/{RESULTS_NAME}")


@pytest.fixture(scope="session")
def ups1(ups1_path: Path) -> Session:
    """UpS1 parsed once by :func:`imututorial.io.recording.read_session`."""
    return read_session(ups1_path)


@pytest.fixture(scope="session")
def stored_results(results_path: Path) -> StoredResults:
    """The stored results parsed once by :func:`imututorial.io.results.read_stored_results`."""
    return read_stored_results(results_path)


@pytest.fixture(scope="session")
def reproduced(stored_results: StoredResults):
    """``experiment.reproduce_stored`` of the stored results (alignment mode 'best')."""
    from imututorial.evaluation.experiment import reproduce_stored

    return reproduce_stored(stored_results)


@pytest.fixture(scope="session")
def short_ideal_pair():
    """The ``noise-free`` and ``ideal`` twins (the same body; ``ideal`` adds the units' own
    noise), one slow and one fast repetition of L_EF and L_SF, built in memory (the noise
    floors' tests of methods 1 and 5)."""
    import dataclasses

    from imututorial.pipelines.budget import SHORT_RECORDING
    from imututorial.pipelines.population import memory_dataset
    from imututorial.twin import profile

    out = {}
    for name in ("noise-free", "ideal"):
        cfg = profile(name)
        cfg = cfg.replace(motion=dataclasses.replace(cfg.motion, **SHORT_RECORDING))
        out[name] = memory_dataset(cfg)
    return out
