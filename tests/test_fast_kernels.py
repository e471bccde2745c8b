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


def _davenport_matrices(n, noise):
    from imututorial.attitude import davenport_matrix

    q = quat.random(n, RNG)
    g, m = np.array([0.0, 0.0, 1.0]), np.array([0.0, np.cos(1.2), -np.sin(1.2)])
    gb = quat.rotate(quat.conjugate(q), g) + noise * RNG.normal(size=(n, 3))
    mb = quat.rotate(quat.conjugate(q), m) + noise * RNG.normal(size=(n, 3))
    return davenport_matrix(np.stack([gb, mb], 1), np.stack([g, m]))


@pytest.mark.parametrize("kind", ["davenport", "davenport_noisy", "symmetric"])
def test_eigh4_equals_numpy_eigh(kind):
    """Same ascending eigenvalues and, column by column, the same eigenvectors up to sign."""
    if kind == "symmetric":
        A = RNG.normal(size=(200, 4, 4))
        K = A + np.swapaxes(A, 1, 2)
    else:
        K = _davenport_matrices(200, 0.0 if kind == "davenport" else 0.3)
    w_ref, V_ref = np.linalg.eigh(K)
    for Kj, wr, Vr in zip(K, w_ref, V_ref, strict=True):
        w, V = k.eigh4(Kj)
        np.testing.assert_allclose(w, wr, rtol=0, atol=1e-13)
        sign = np.sign(np.einsum("ij,ij->j", V, Vr))
        np.testing.assert_allclose(V * sign, Vr, rtol=0, atol=1e-11)
        np.testing.assert_allclose(V.T @ V, np.eye(4), atol=1e-14)


def test_aiding_kernels_equal_the_library(quats):
    from imututorial.methods import aiding

    up, north = aiding.horizontal_reference(np.array([0.1, 0.2, 1.0]), np.array([0, 1.0, -1]))
    up_a, north_a = np.array(up), np.array(north)
    for q in quats:
        v = RNG.normal(size=3)
        t = tuple(q.tolist())
        np.testing.assert_array_equal(k.rotate_vec(q, v), aiding.rotate(t, tuple(v)))
        np.testing.assert_array_equal(k.rotate_inverse(q, v), aiding.rotate_inverse(t, tuple(v)))
        acc, mag = RNG.normal(size=3), RNG.normal(size=3)
        for gain in (1.0, 0.05):
            for use_mag in (True, False):
                ref = aiding.aided_attitude(
                    t, tuple(acc), tuple(mag) if use_mag else None, up, north, gain
                )
                got = k.aided_attitude(q, acc, mag, use_mag, up_a, north_a, gain)
                np.testing.assert_allclose(got, ref, rtol=0, atol=1e-15)


def test_mag_gate_kernel_equals_the_gate():
    """A field that drifts out of tolerance, is rejected, then becomes the new reference."""
    from imututorial.methods.aiding import MagGate

    dt, timeout = 0.1, 1.0
    ref = MagGate(0.1, np.radians(10.0), timeout, dt)
    memory = np.full(3, np.nan)
    up = np.array([0.0, 0.0, 1.0])
    fields = [np.array([0.0, 1.0, -1.0]) * s for s in np.r_[np.ones(5), np.full(20, 1.5)]]
    fields += [np.zeros(3), np.array([0.0, 1.4, -1.6])]
    for m in fields:
        expect = ref.accept(tuple(m), tuple(up))
        assert k.mag_gate_accept(memory, m, up, 0.1, np.radians(10.0), timeout, dt) == expect
        s = ref.state
        np.testing.assert_array_equal(memory, [s.norm_ref, s.dip_ref, s.rejected_s])
