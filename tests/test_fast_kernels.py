"""Each shared kernel of the fast engines equals the function or filterpy step it copies."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from imututorial import quaternion as quat
from imututorial import so3
from imututorial.methods._fast import kernels as k

RNG = np.random.default_rng(7)


@pytest.fixture(scope="module")
def quats():
    return quat.random(20, RNG)


def test_quaternion_kernels_equal_the_library(quats):
    v = RNG.normal(size=(20, 3))
    for p, q, w in zip(quats, quats[::-1], v, strict=True):
        np.testing.assert_allclose(k.qmul(p, q), quat.multiply(p, q), rtol=0, atol=1e-15)
        np.testing.assert_array_equal(k.qconj(p), quat.conjugate(p))
        np.testing.assert_allclose(k.qnormalize(2.5 * p), quat.normalize(2.5 * p), atol=1e-15)
        np.testing.assert_allclose(k.qmatrix(p), quat.matrix_from_quat(p), atol=1e-15)
        np.testing.assert_allclose(k.qrotate(p, w), quat.rotate(p, w), atol=1e-14)
        np.testing.assert_array_equal(k.skew(w), so3.skew(w))


def test_kf_steps_equal_filterpy():
    n, m = 6, 3
    kf = KalmanFilter(dim_x=n, dim_z=m)
    A = RNG.normal(size=(n, n))
    kf.x = RNG.normal(size=(n, 1))
    kf.P = A @ A.T + np.eye(n)
    x, P = kf.x[:, 0].copy(), kf.P.copy()
    for _ in range(5):
        F = np.eye(n) + 0.01 * RNG.normal(size=(n, n))
        Q = 1e-3 * np.eye(n)
        H = RNG.normal(size=(m, n))
        R = 0.1 * np.eye(m)
        z = RNG.normal(size=m)
        kf.predict(F=F, Q=Q)
        x, P = k.kf_predict(x, P, F, Q)
        np.testing.assert_allclose(x, kf.x[:, 0], rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(P, kf.P, rtol=1e-13, atol=1e-13)
        kf.update(z[:, None], R=R, H=H)
        x, P, y, S = k.kf_update(x, P, z, H, R, H @ x)
        np.testing.assert_allclose(x, kf.x[:, 0], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(P, kf.P, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(y, kf.y[:, 0], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(S, kf.S, rtol=1e-12, atol=1e-12)
