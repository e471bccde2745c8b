"""Tests of imututorial.evaluation: alignment, metrics and experiment.agreement."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imututorial.errors import ConfigurationError
from imututorial.evaluation.alignment import align, best_rotation
from imututorial.evaluation.experiment import agreement
from imututorial.evaluation.metrics import (
    correlation_per_axis,
    cycle_windows,
    evaluate,
    mean_correlation,
    position_errors,
)
from imututorial.io.paper import RUNS


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20170601)


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    return Rotation.random(random_state=rng).as_matrix()


# --------------------------------------------------------------------------------------------
# best_rotation


def test_best_rotation_recovers_proper_rotation(rng: np.random.Generator) -> None:
    r_true = _random_rotation(rng)
    y = rng.normal(scale=300.0, size=(200, 3))
    x = y @ r_true.T
    r = best_rotation(y, x)
    np.testing.assert_allclose(r, r_true, atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)


def test_best_rotation_recovers_improper_matrix(rng: np.random.Generator) -> None:
    m_true = -_random_rotation(rng)  # a rotation followed by a point reflection
    assert np.linalg.det(m_true) == pytest.approx(-1.0)
    y = rng.normal(scale=300.0, size=(200, 3))
    x = y @ m_true.T
    m = best_rotation(y, x, proper=False)
    np.testing.assert_allclose(m, m_true, atol=1e-12)
    # the best *proper* fit of reflected data is a worse fit
    r = best_rotation(y, x, proper=True)
    assert np.linalg.det(r) == pytest.approx(1.0)
    assert np.sum((x - y @ r.T) ** 2) > 1e3 * np.sum((x - y @ m.T) ** 2) + 1.0


def test_best_rotation_matches_scipy_align_vectors(rng: np.random.Generator) -> None:
    r_true = _random_rotation(rng)
    y = rng.normal(scale=300.0, size=(500, 3))
    x = y @ r_true.T + rng.normal(scale=20.0, size=y.shape)  # noisy reference
    ours = best_rotation(y, x)
    # align_vectors(a, b) finds R with a ≈ R b
    theirs, _ = Rotation.align_vectors(x, y)
    np.testing.assert_allclose(ours, theirs.as_matrix(), atol=1e-10)
    assert np.degrees(Rotation.from_matrix(ours.T @ r_true).magnitude()) < 2.0


def test_best_rotation_is_orthogonal_for_both_signs(rng: np.random.Generator) -> None:
    y = rng.normal(size=(30, 3))
    x = rng.normal(size=(30, 3))  # unrelated points: still an orthogonal matrix
    for proper, det in ((True, 1.0), (False, -1.0)):
        m = best_rotation(y, x, proper=proper)
        np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(m) == pytest.approx(det)


@pytest.mark.parametrize(
    ("estimate", "reference", "match"),
    [
        (np.zeros((5, 2)), np.zeros((5, 2)), r"estimate: expected an \(n, 3\) array"),
        (np.zeros((5, 3)), np.zeros(3), r"reference: expected an \(n, 3\) array"),
        (np.zeros((5, 3)), np.zeros((4, 3)), "differ in shape"),
        (np.full((5, 3), np.nan), np.zeros((5, 3)), "estimate: contains NaN"),
        (np.zeros((5, 3)), np.full((5, 3), np.inf), "reference: contains NaN or Inf"),
    ],
)
def test_best_rotation_bad_input(estimate, reference, match) -> None:
    with pytest.raises(ConfigurationError, match=match):
        best_rotation(estimate, reference)


# --------------------------------------------------------------------------------------------
# align


def _trajectory(rng: np.random.Generator, n: int = 400) -> np.ndarray:
    t = np.linspace(0, 8 * np.pi, n)
    return np.column_stack([200 * np.sin(t), 80 * np.cos(0.5 * t), 300 * np.sin(t) ** 2])


def test_align_proper_case(rng: np.random.Generator) -> None:
    r_true = _random_rotation(rng)
    x = _trajectory(rng) + np.array([1200.0, 250.0, 850.0])  # Vicon, mm
    origin_est = np.array([-10.0, 20.0, -500.0])
    y = (x - x[:20].mean(axis=0)) @ r_true + origin_est  # model frame, own origin
    al = align(y, x, estimate_npose=slice(0, 20), reference_npose=slice(0, 20))
    assert al.proper
    np.testing.assert_allclose(al.rotation, r_true, atol=1e-10)
    np.testing.assert_allclose(al.estimate_origin, origin_est, atol=1e-9)
    np.testing.assert_allclose(al.apply(y), al.reference(x), atol=1e-8)
    assert al.residual_rms == pytest.approx(0.0, abs=1e-6)
    assert al.rejected_residual_rms > 1000.0


def test_align_best_picks_improper_on_point_reflected_data(rng: np.random.Generator) -> None:
    r_true = _random_rotation(rng)
    x = _trajectory(rng)
    y = -(x @ r_true)  # point-reflected arm (link vectors along the accelerometer)
    npose = np.arange(10)
    best = align(y, x, estimate_npose=npose, reference_npose=npose, mode="best")
    assert not best.proper
    assert np.linalg.det(best.rotation) == pytest.approx(-1.0)
    np.testing.assert_allclose(best.rotation, -r_true, atol=1e-10)
    improper = align(y, x, estimate_npose=npose, reference_npose=npose, mode="improper")
    np.testing.assert_allclose(improper.rotation, best.rotation, atol=1e-12)
    assert improper.rejected_residual_rms is None
    proper = align(y, x, estimate_npose=npose, reference_npose=npose, mode="proper")
    assert proper.proper and np.linalg.det(proper.rotation) == pytest.approx(1.0)
    assert proper.residual_rms == pytest.approx(best.rejected_residual_rms)
    assert proper.residual_rms > 100 * best.residual_rms + 1.0


def test_align_fit_subset(rng: np.random.Generator) -> None:
    """Only ``fit`` samples decide the rotation; the residual is over every sample."""
    r_true = _random_rotation(rng)
    x = _trajectory(rng)
    y = x @ r_true
    y_bad = y.copy()
    y_bad[:50] += 500.0  # garbage outside the fit window (also in the N-pose window: none)
    al = align(
        y_bad,
        x,
        estimate_npose=slice(100, 110),
        reference_npose=slice(100, 110),
        fit=np.arange(60, 400),
    )
    # origins are the N-pose means, so the fit rotates about them
    np.testing.assert_allclose(al.rotation, r_true, atol=1e-8)
    full = np.sqrt(np.sum((al.reference(x) - al.apply(y_bad)) ** 2))
    assert al.residual_rms == pytest.approx(full)


def test_align_bad_input() -> None:
    y = np.zeros((10, 3))
    with pytest.raises(ConfigurationError, match="mode must be"):
        align(y, y, estimate_npose=slice(0, 2), reference_npose=slice(0, 2), mode="reflect")
    with pytest.raises(ConfigurationError, match="differ in shape"):
        align(y, np.zeros((9, 3)), estimate_npose=slice(0, 2), reference_npose=slice(0, 2))
    with pytest.raises(ConfigurationError, match=r"\(n, 3\)"):
        align(np.zeros((10, 4)), y, estimate_npose=slice(0, 2), reference_npose=slice(0, 2))
    bad = y.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ConfigurationError, match="NaN"):
        align(bad, y, estimate_npose=slice(0, 2), reference_npose=slice(0, 2))
    with pytest.raises(ConfigurationError, match="NaN"):
        align(y, bad, estimate_npose=slice(0, 2), reference_npose=slice(0, 2))


# --------------------------------------------------------------------------------------------
# metrics


def test_position_errors() -> None:
    v = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 2.0], [10.0, 0.0, 0.0]])
    z = np.array([[3.0, 4.0, 0.0], [1.0, 2.0, 2.0], [10.0, -5.0, 12.0]])
    np.testing.assert_allclose(position_errors(v, z), [5.0, 0.0, 13.0])
    with pytest.raises(ConfigurationError, match=r"\(n, 3\)"):
        position_errors(v, z[:2])
    with pytest.raises(ConfigurationError, match="NaN"):
        position_errors(v, np.where(z == 4.0, np.nan, z))


def test_correlation_per_axis_against_numpy(rng: np.random.Generator) -> None:
    v = rng.normal(size=(300, 3)) * [100.0, 50.0, 200.0]
    z = 0.8 * v + rng.normal(scale=40.0, size=v.shape) + [5.0, -3.0, 100.0]
    r = correlation_per_axis(v, z)
    expected = [np.corrcoef(v[:, i], z[:, i])[0, 1] for i in range(3)]
    np.testing.assert_allclose(r, expected, rtol=1e-12)
    assert mean_correlation(v, z) == pytest.approx(np.mean(expected), rel=1e-12)
    # anti-correlated axis is negative
    z2 = z.copy()
    z2[:, 1] *= -1
    assert correlation_per_axis(v, z2)[1] == pytest.approx(-expected[1], rel=1e-12)


def test_correlation_undefined() -> None:
    v = np.column_stack([np.arange(5.0), np.arange(5.0), np.ones(5)])  # z constant
    with pytest.raises(ConfigurationError, match="constant"):
        correlation_per_axis(v, v + 1)
    with pytest.raises(ConfigurationError, match="two samples"):
        correlation_per_axis(v[:1], v[:1])


def test_cycle_windows_l_ef() -> None:
    run = RUNS["L_EF"]
    windows = cycle_windows(run.npidxs, run.compidxs[0])
    p = [1, 222, 344, 479, 611, 729, 856, 984, 1097, 1221, 1551]  # trimmed, 1-based
    assert len(windows) == 10
    assert [int(w[0]) for w in windows] == [b - 1 for b in p[:-1]]  # 0-based starts
    assert [int(w[-1]) for w in windows] == [b - 1 for b in p[1:]]  # inclusive ends
    for w in windows:
        np.testing.assert_array_equal(np.diff(w), 1)
    lengths = [w.size for w in windows[1:]]
    assert lengths == [123, 136, 133, 119, 128, 129, 114, 125, 331]
    assert windows[0].size == 222
    # neighbouring periods share their boundary sample
    for a, b in itertools.pairwise(windows):
        assert a[-1] == b[0]
    # the last window ends on the last trimmed sample (1552 samples, 0-based 1551 - 1 = 1550)
    assert windows[-1][-1] == run.window("compidxs").size - 2


def test_cycle_windows_clip_and_order() -> None:
    # rest moments before the first evaluated sample are clipped to trimmed index 1
    w = cycle_windows([1, 30, 60], first_sample=50)
    assert [(int(a[0]), int(a[-1])) for a in w] == [(0, 0), (0, 9)]
    with pytest.raises(ConfigurationError, match="non-decreasing"):
        cycle_windows([1, 300, 200], first_sample=1)


def test_evaluate_periods() -> None:
    n = 40
    t = np.arange(n, dtype=float)
    v = np.column_stack([np.sin(t), np.cos(t), t])
    z = v + np.column_stack([np.zeros(n), np.zeros(n), np.full(n, 2.0)])  # 2 mm off in z
    ev = evaluate(v, z, samples=np.arange(5, n), npidxs=(1, 16, 26, 40), first_sample=6)
    assert ev.errors.shape == (35,)
    assert ev.E == pytest.approx(2.0)
    assert ev.C == pytest.approx(1.0)
    assert list(ev.periods["period"]) == [0, 1, 2]
    assert list(ev.periods["start"]) == [0, 9, 19]
    assert list(ev.periods["stop"]) == [9, 19, 33]
    assert list(ev.periods["n"]) == [10, 11, 15]
    np.testing.assert_allclose(ev.periods["E"], 2.0)
    with pytest.raises(ConfigurationError, match="first_sample"):
        evaluate(v, z, npidxs=(1, 16))
    with pytest.raises(ConfigurationError, match="outside"):
        evaluate(v, z, npidxs=(1, 16, 100), first_sample=1)


# --------------------------------------------------------------------------------------------
# agreement with a printed value


@pytest.mark.parametrize(
    ("value", "printed", "decimals", "expected"),
    [
        (75.7188, 75.7, 1, "rounded"),
        (0.9079, 0.91, 2, "rounded"),
        (89.2565, 89.2, 1, "truncated"),  # the paper's Table 1 M5 E
        (98.38997, 98.3, 1, "truncated"),
        (0.946362, 0.94, 2, "truncated"),
        (98.38997, 98.5, 1, "differs"),
        (98.38997, 98.2, 1, "differs"),
        (0.9079, 0.90, 2, "truncated"),
        (0.9079, 0.92, 2, "differs"),
        (-0.776, -0.78, 2, "rounded"),  # negative: magnitudes are rounded
        (-0.776, -0.77, 2, "truncated"),  # truncated toward zero
        (-0.776, -0.76, 2, "differs"),
        (-12.34, 12.3, 1, "differs"),  # the sign matters
        (0.125, 0.13, 2, "rounded"),  # exact half: away from zero
        (0.125, 0.12, 2, "truncated"),
        (-2.5, -3.0, 0, "rounded"),
        (-2.5, -2.0, 0, "truncated"),
        (2.675, 2.68, 2, "rounded"),  # binary 2.67499999...: still a printed half
        (1.005, 1.01, 2, "rounded"),
        (66.0, 66.0, 1, "rounded"),
        (59.0037, 59.0, 1, "rounded"),
        (0.0, 0.0, 2, "rounded"),
    ],
)
def test_agreement(value: float, printed: float, decimals: int, expected: str) -> None:
    assert agreement(value, printed, decimals) == expected
