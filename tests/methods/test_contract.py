"""One contract for every registered method (the METHODS registry).

Each method, with each of its presets, on the same short twin run: shapes and units of the
Trajectory, unit quaternions, finite values, determinism, inputs left untouched, and split-run
equality (running in two halves with the returned state equals one run) for the causal ones
(with a fixed lag: on the final outputs, the provisional ones as the continued call revises
them).
The accuracy the book quotes is checked in tests/methods/test_accuracy.py.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from imututorial.calibration import arm_input, calibrate_arm
from imututorial.errors import ConfigurationError
from imututorial.io.paper import METHOD_LABELS
from imututorial.methods import METHODS
from imututorial.pipelines.reproduce import twin_dataset
from imututorial.twin import TwinConfig

N = 700  # samples of the run used here (7 s: N-pose rest and the first repetitions)


@pytest.fixture(scope="module")
def arm():
    cfg = TwinConfig(seed=11)
    cfg = cfg.replace(motion=dataclasses.replace(cfg.motion, runs=("L_EF", "L_SF", "L_SA")))
    ds = twin_dataset(cfg)
    cal = calibrate_arm(ds.static, ds.calibration, ds.analysis, "L")
    return arm_input(ds.analysis, "L_EF", cal).select(slice(0, N))


CASES = [(name, preset) for name, spec in METHODS.items() for preset in spec.presets]


#: Registered methods the paper does not have (``MethodSpec.in_paper`` False, their labels
#: not in paper.METHOD_LABELS): method 6, the smoother on method 4 (issue 13). They have no
#: "paper" or "authors_code" preset to honour; they name their own.
BEYOND_THE_PAPER = {"6"}


def test_registry_covers_the_papers_methods_1_to_3():
    labels = {spec.label for spec in METHODS.values()}
    assert {"1", "2", "3-pure", "3-perfect"} <= labels
    assert labels <= set(METHOD_LABELS) | BEYOND_THE_PAPER
    assert {spec.label for spec in METHODS.values() if not spec.in_paper} == BEYOND_THE_PAPER
    for spec in METHODS.values():
        assert spec.in_paper == (spec.label in METHOD_LABELS), spec.name
        if spec.in_paper:
            assert {"paper", "authors_code"} <= set(spec.presets), spec.name
        else:
            assert spec.presets, spec.name
        assert spec.description


@pytest.mark.parametrize(("name", "preset"), CASES)
def test_params_are_frozen_dataclasses(name, preset):
    params = METHODS[name].presets[preset]()
    assert dataclasses.is_dataclass(params) and isinstance(params, METHODS[name].params)
    field = dataclasses.fields(params)[0].name
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(params, field, getattr(params, field))


def _copy(arm):
    return {k: (s.acc.copy(), s.gyro.copy(), s.mag.copy()) for k, s in arm.segments.items()}


@pytest.mark.parametrize(("name", "preset"), CASES)
def test_trajectory_contract(arm, name, preset):
    spec = METHODS[name]
    params = spec.presets[preset]()
    before = _copy(arm)
    traj = spec.track(arm, params)
    assert traj.method == name
    for q in (traj.q_upper_arm, traj.q_forearm):
        assert q.shape == (N, 4) and np.isfinite(q).all()
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-9)
    for p in (traj.elbow_mm, traj.wrist_mm):
        assert p.shape == (N, 3) and np.isfinite(p).all()
    # the arm keeps its lengths (mm): |elbow| = la, |wrist - elbow| = lf
    cal = arm.calibration
    np.testing.assert_allclose(np.linalg.norm(traj.elbow_mm, axis=1), cal.upper_arm_length_mm)
    np.testing.assert_allclose(
        np.linalg.norm(traj.wrist_mm - traj.elbow_mm, axis=1), cal.forearm_length_mm
    )
    # determinism and untouched inputs
    again = spec.track(arm, params)
    np.testing.assert_array_equal(again.wrist_mm, traj.wrist_mm)
    after = _copy(arm)
    for k in before:
        for a, b in zip(before[k], after[k], strict=True):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(("name", "preset"), CASES)
def test_split_run_equals_one_run(arm, name, preset):
    spec = METHODS[name]
    params = spec.presets[preset]()
    whole = spec.track(arm, params)
    cut = 333
    first = spec.track(arm.select(slice(0, cut)), params)
    if first.final_state is None:  # a non-causal preset cannot be continued: it must say so
        donor = next(
            (
                t.final_state
                for p in spec.presets.values()
                if (t := spec.track(arm.select(slice(0, cut)), p())).final_state is not None
            ),
            None,
        )
        assert donor is not None, f"{name}: no preset of this method can be continued"
        with pytest.raises(ConfigurationError, match="causal"):
            spec.track(arm.select(slice(cut, N)), params, donor)
        return
    second = spec.track(arm.select(slice(cut, N)), params, first.final_state)
    for field in ("q_upper_arm", "q_forearm", "wrist_mm"):
        joined = _joined(first, second, field)
        np.testing.assert_allclose(joined, getattr(whole, field), atol=1e-9, err_msg=field)


def _joined(first, second, field: str) -> np.ndarray:
    """A split run's ``field``, joined: a preset with a fixed lag (method 6 sliding) marks the
    outputs of a call's end whose lag is incomplete as provisional; the continued call returns
    their final values (``revised_<field>``), which replace them."""
    n = len(getattr(first, field))
    provisional = np.asarray(first.diagnostics.get("provisional", np.zeros(n, bool)))
    m = int(provisional.sum())
    assert not provisional[: n - m].any()
    return np.concatenate(
        [
            getattr(first, field)[: n - m],
            second.diagnostics[f"revised_{field}"] if m else getattr(first, field)[:0],
            getattr(second, field),
        ]
    )


ENGINE_CASES = [
    (name, preset, engine)
    for name, spec in METHODS.items()
    for preset in spec.presets
    for engine in spec.engines[1:]
]


@pytest.mark.parametrize(("name", "preset", "engine"), ENGINE_CASES)
def test_engines_give_the_same_trajectory(arm, name, preset, engine):
    """Every engine of a method equals its default engine (1e-9 relative), split runs included."""
    spec = METHODS[name]
    params = spec.presets[preset]()
    ref = spec.track(arm, params, engine=spec.engines[0])
    other = spec.track(arm, params, engine=engine)
    fields = ("q_upper_arm", "q_forearm", "elbow_mm", "wrist_mm")

    def close(actual, desired, field):
        # 1e-9 relative to the vectors' size (a unit quaternion: 1; a position: the arm's
        # reach, so that a coordinate near zero is not held to picometres). Two correct
        # eigensolvers agree only to ~1e-16 / (eigenvalue gap): with method 1's authors' QUEST
        # weights that is 1e-11 in q; method 5's authors' preset starts with cond(S) ~ 1e7.
        scale = max(1.0, float(np.linalg.norm(desired, axis=-1).max()))
        np.testing.assert_allclose(actual, desired, rtol=1e-9, atol=1e-9 * scale, err_msg=field)

    for field in fields:
        close(getattr(other, field), getattr(ref, field), field)
    cut = 333
    first = spec.track(arm.select(slice(0, cut)), params, engine=engine)
    if first.final_state is None:
        return
    # the state one engine returns continues in the other: the engines share one State
    second = spec.track(
        arm.select(slice(cut, N)), params, first.final_state, engine=spec.engines[0]
    )
    for field in fields:
        close(_joined(first, second, field), getattr(ref, field), field)


@pytest.mark.parametrize("name", list(METHODS))
def test_unknown_engine_is_refused(arm, name):
    spec = METHODS[name]
    with pytest.raises(ConfigurationError, match="engine"):
        preset = next(iter(spec.presets.values()))
        spec.track(arm.select(slice(0, 10)), preset(), engine="no-such-engine")
