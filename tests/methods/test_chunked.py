"""A method's ``track`` in chunks (bounded memory) equals the same run in one piece, exactly.

Every registered method and preset, on its default engine, on the contract test's twin arm, with
a chunk far shorter than the run (and than method 6's lag), from a fresh start and continued
from a state: every Trajectory array and every diagnostic, bit for bit.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from imututorial.calibration import arm_input, calibrate_arm
from imututorial.errors import ConfigurationError
from imututorial.methods import METHODS
from imututorial.methods.base import CHUNK_SAMPLES, track_in_chunks
from imututorial.pipelines.reproduce import twin_dataset
from imututorial.twin import TwinConfig

N = 700  # samples (7 s), as in test_contract.py
CHUNK = 37  # samples of work per chunk: a run of many chunks, the last one shorter
CASES = [(name, preset) for name, spec in METHODS.items() for preset in spec.presets]


@pytest.fixture(scope="module")
def arm():
    cfg = TwinConfig(seed=11)
    cfg = cfg.replace(motion=dataclasses.replace(cfg.motion, runs=("L_EF", "L_SF", "L_SA")))
    ds = twin_dataset(cfg)
    cal = calibrate_arm(ds.static, ds.calibration, ds.analysis, "L")
    return arm_input(ds.analysis, "L_EF", cal).select(slice(0, N))


def _assert_same(a, b):
    for field in ("q_upper_arm", "q_forearm", "elbow_mm", "wrist_mm", "joint_angles"):
        x, y = getattr(a, field), getattr(b, field)
        assert (x is None) == (y is None), field
        if x is not None:
            np.testing.assert_array_equal(x, y, err_msg=field)
    assert set(a.diagnostics) == set(b.diagnostics)
    for key, value in a.diagnostics.items():
        x, y = np.asarray(value), np.asarray(b.diagnostics[key])
        assert x.dtype == y.dtype, key
        np.testing.assert_array_equal(x, y, err_msg=key)
    assert (a.final_state is None) == (b.final_state is None)


@pytest.mark.parametrize(("name", "preset"), CASES)
def test_chunked_run_equals_one_piece(arm, name, preset):
    spec = METHODS[name]
    params = spec.presets[preset]()
    whole = spec.track(arm, params, chunk_samples=None)
    _assert_same(spec.track(arm, params, chunk_samples=CHUNK), whole)
    if whole.final_state is None:  # non-causal: one piece whatever the chunk
        return
    # continued from a state (a fixed-lag method revises the first call's last outputs)
    cut = 333
    first = spec.track(arm.select(slice(0, cut)), params, chunk_samples=None)
    rest = arm.select(slice(cut, N))
    _assert_same(
        spec.track(rest, params, first.final_state, chunk_samples=CHUNK),
        spec.track(rest, params, first.final_state, chunk_samples=None),
    )


def test_default_chunk_is_a_whole_number_of_samples():
    assert isinstance(CHUNK_SAMPLES, int) and CHUNK_SAMPLES > N


@pytest.mark.parametrize("bad", [0, -5, 2.5, True, "100"])
def test_a_bad_chunk_length_is_refused_before_any_work(arm, bad):
    calls = []
    with pytest.raises(ConfigurationError, match="chunk_samples"):
        track_in_chunks(arm, None, lambda a, s: calls.append(a), chunk_samples=bad)
    assert not calls
