"""Tests of imututorial.rotations.quaternion and imututorial.conventions against scipy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imututorial import conventions
from imututorial.conventions import (
    q_ws_from_onboard,
    wxyz_from_shuster_xyzw,
    wxyz_from_vicon,
    wxyz_from_xyzw,
    xyzw_from_wxyz,
)
from imututorial.rotations.quaternion import (
    conjugate,
    matrix_from_quat,
    multiply,
    normalize,
    rotate,
)

N = 500


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1257)


def _quats(rng: np.random.Generator, n: int = N) -> np.ndarray:
    """Random unit quaternions (w, x, y, z), both signs of w."""
    return normalize(rng.normal(size=(n, 4)))


def _same_rotation(p: np.ndarray, q: np.ndarray) -> None:
    """Equal up to the sign (q and −q are the same rotation)."""
    sign = np.sign(np.sum(p * q, axis=-1, keepdims=True))
    np.testing.assert_allclose(p, sign * q, atol=1e-12)


def test_multiply_matches_scipy(rng: np.random.Generator) -> None:
    p, q = _quats(rng), _quats(rng)
    ours = multiply(p, q)
    rp = Rotation.from_quat(p, scalar_first=True)
    rq = Rotation.from_quat(q, scalar_first=True)
    _same_rotation(ours, (rp * rq).as_quat(scalar_first=True))
    np.testing.assert_allclose(matrix_from_quat(ours), (rp * rq).as_matrix(), atol=1e-12)
    # Hamilton: i * j = k
    i, j, k = np.eye(4)[1], np.eye(4)[2], np.eye(4)[3]
    np.testing.assert_array_equal(multiply(i, j), k)
    np.testing.assert_array_equal(multiply(j, i), -k)


def test_multiply_composes_frames(rng: np.random.Generator) -> None:
    """q_ac = q_ab ⊗ q_bc: rotating by the product equals rotating twice."""
    q_ab, q_bc = _quats(rng), _quats(rng)
    v_c = rng.normal(size=(N, 3))
    np.testing.assert_allclose(
        rotate(multiply(q_ab, q_bc), v_c), rotate(q_ab, rotate(q_bc, v_c)), atol=1e-12
    )


def test_rotate_and_matrix_match_scipy(rng: np.random.Generator) -> None:
    q = _quats(rng)
    v = rng.normal(size=(N, 3)) * 100.0
    r = Rotation.from_quat(q, scalar_first=True)
    np.testing.assert_allclose(rotate(q, v), r.apply(v), atol=1e-10)
    np.testing.assert_allclose(matrix_from_quat(q), r.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(
        np.einsum("nij,nj->ni", matrix_from_quat(q), v), r.apply(v), atol=1e-10
    )


def test_rotate_broadcasts(rng: np.random.Generator) -> None:
    q = _quats(rng, 1)[0]
    v = rng.normal(size=(7, 3))
    np.testing.assert_allclose(
        rotate(q, v), Rotation.from_quat(q, scalar_first=True).apply(v), atol=1e-12
    )
    assert matrix_from_quat(_quats(rng, 6).reshape(2, 3, 4)).shape == (2, 3, 3, 3)


def test_conjugate_is_inverse(rng: np.random.Generator) -> None:
    q = _quats(rng)
    c = conjugate(q)
    _same_rotation(c, Rotation.from_quat(q, scalar_first=True).inv().as_quat(scalar_first=True))
    _same_rotation(multiply(q, c), np.tile([1.0, 0.0, 0.0, 0.0], (N, 1)))
    np.testing.assert_allclose(
        matrix_from_quat(c), np.swapaxes(matrix_from_quat(q), -1, -2), atol=1e-12
    )


def test_functions_do_not_modify_inputs(rng: np.random.Generator) -> None:
    q = _quats(rng, 10)
    v = rng.normal(size=(10, 3))
    q0, v0 = q.copy(), v.copy()
    conjugate(q)
    multiply(q, q)
    rotate(q, v)
    matrix_from_quat(q)
    normalize(q)
    xyzw_from_wxyz(q)
    wxyz_from_xyzw(q)
    wxyz_from_shuster_xyzw(q)
    q_ws_from_onboard(q)
    wxyz_from_vicon(q)
    np.testing.assert_array_equal(q, q0)
    np.testing.assert_array_equal(v, v0)


def test_normalize_rejects_zero() -> None:
    with pytest.raises(ValueError, match="zero"):
        normalize(np.array([[1.0, 0, 0, 0], [0.0, 0, 0, 0]]))
    np.testing.assert_allclose(normalize(np.array([2.0, 0, 0, 0])), [1.0, 0, 0, 0])


# --------------------------------------------------------------------------------------------
# conventions


def test_constants() -> None:
    assert conventions.GRAVITY == 9.81
    assert conventions.SAMPLE_RATE_HZ == 100.0
    assert conventions.DT == pytest.approx(0.01)
    assert conventions.QUATERNION_ORDER == ("w", "x", "y", "z")


def test_xyzw_wxyz_round_trip(rng: np.random.Generator) -> None:
    q = _quats(rng)
    xyzw = xyzw_from_wxyz(q)
    np.testing.assert_array_equal(xyzw[:, :3], q[:, 1:])
    np.testing.assert_array_equal(xyzw[:, 3], q[:, 0])
    np.testing.assert_array_equal(wxyz_from_xyzw(xyzw), q)
    # scipy's default order is scalar-last
    np.testing.assert_allclose(
        Rotation.from_quat(xyzw).as_matrix(), matrix_from_quat(q), atol=1e-12
    )
    np.testing.assert_array_equal(xyzw_from_wxyz([1.0, 2.0, 3.0, 4.0]), [2.0, 3.0, 4.0, 1.0])
    with pytest.raises(ValueError, match=r"\(\.\.\., 4\)"):
        xyzw_from_wxyz(np.zeros((3, 3)))


def _cross_matrix(v: np.ndarray) -> np.ndarray:
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def test_shuster_attitude_matrix(rng: np.random.Generator) -> None:
    """A(q) = (w² − |v|²) I + 2 v vᵀ − 2 w [v×] equals R(wxyz_from_shuster_xyzw(q))."""
    q_xyzw = normalize(rng.normal(size=(200, 4)))
    vecs = rng.normal(size=(200, 3))
    ours = rotate(wxyz_from_shuster_xyzw(q_xyzw), vecs)
    for k in range(200):
        v, w = q_xyzw[k, :3], q_xyzw[k, 3]
        a = (w * w - v @ v) * np.eye(3) + 2 * np.outer(v, v) - 2 * w * _cross_matrix(v)
        np.testing.assert_allclose(a @ vecs[k], ours[k], atol=1e-12)
        np.testing.assert_allclose(
            a, matrix_from_quat(wxyz_from_shuster_xyzw(q_xyzw[k])), atol=1e-12
        )
    # it is the transpose of the Hamilton matrix of the same numbers
    np.testing.assert_allclose(
        matrix_from_quat(wxyz_from_shuster_xyzw(q_xyzw)),
        np.swapaxes(matrix_from_quat(wxyz_from_xyzw(q_xyzw)), -1, -2),
        atol=1e-12,
    )


def test_onboard_and_vicon_conversions(rng: np.random.Generator) -> None:
    q_onboard = _quats(rng)  # world→sensor
    q_ws = q_ws_from_onboard(q_onboard)
    v_world = rng.normal(size=(N, 3))
    v_sensor = rotate(q_onboard, v_world)
    np.testing.assert_allclose(rotate(q_ws, v_sensor), v_world, atol=1e-12)
    np.testing.assert_array_equal(q_ws, conjugate(q_onboard))
    q_vicon = _quats(rng)
    out = wxyz_from_vicon(q_vicon)
    np.testing.assert_array_equal(out, q_vicon)
    assert out is not q_vicon
