"""Each shared kernel of the fast engines equals the function or filterpy step it copies."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from imututorial.methods import _kernels
from imututorial.methods._kernels import linalg as k
from imututorial.rotations import quaternion as quat
from imututorial.rotations import so3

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


# --- the kernels of methods 1 and 2's engines ----------------------------------------------


def test_small_dense_algebra_equals_numpy_and_filterpy():
    n = 7
    A = RNG.normal(size=(n, n))
    P = A @ A.T + np.eye(n)
    F = np.eye(n) + 0.1 * RNG.normal(size=(n, n))
    Q = 1e-3 * np.eye(n)
    np.testing.assert_allclose(k.cov_predict(P, F, Q), F @ P @ F.T + Q, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(k.inv_small(P), np.linalg.inv(P), rtol=1e-12, atol=1e-12)
    x = RNG.normal(size=n)
    for lo, m in ((0, n), (0, 3), (3, 4)):
        H = np.eye(n)[lo : lo + m]
        R = 0.1 * np.eye(m) + 0.01
        z = RNG.normal(size=m)
        kf = KalmanFilter(dim_x=n, dim_z=m)
        kf.x, kf.P = x[:, None].copy(), P.copy()
        kf.update(z[:, None], R=R, H=H)
        xn, Pn = k.kf_update_block(x, P, z, R, lo)
        np.testing.assert_allclose(xn, kf.x[:, 0], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(Pn, kf.P, rtol=1e-12, atol=1e-12)


def test_eigh4_equals_numpy_eigh():
    for _ in range(50):
        M = RNG.normal(size=(4, 4))
        M = M + M.T
        w0, V0 = np.linalg.eigh(M)
        w1, V1 = k.eigh4(M)
        np.testing.assert_allclose(w1, w0, rtol=0, atol=1e-14)
        # the same eigenvectors up to sign
        np.testing.assert_allclose(np.abs(V0.T @ V1), np.eye(4), rtol=0, atol=1e-13)
    np.testing.assert_array_equal(k.eigh4(np.diag([3.0, 1.0, 2.0, 0.0]))[0], [0, 1, 2, 3])


def unit_observations(n):
    g = np.array([0.0, 0.0, 9.81]) + 0.3 * RNG.normal(size=(n, 3))
    m = np.array([0.0, 20.0, -40.0]) + 2.0 * RNG.normal(size=(n, 3))
    return np.stack([g, m], axis=1)


def test_quest_kernels_equal_attitude():
    from imututorial.rotations import attitude

    b = unit_observations(30)
    r = np.array([[0.0, 0.0, 1.0], [0.0, 22.0, -41.0]])
    a = np.array([0.3, 0.7])
    for i in range(b.shape[0]):
        np.testing.assert_allclose(
            k.davenport4(b[i], r, a), attitude.davenport_matrix(b[i], r, a), atol=1e-15
        )
        np.testing.assert_allclose(k.quest1(b[i], r, a), attitude.quest(b[i], r, a), atol=1e-13)


@pytest.mark.parametrize("continuity", [True, False])
def test_fast_quest_sequence_equals_the_original(continuity):
    from imututorial.errors import ConfigurationError
    from imututorial.methods._kernels import quest
    from imututorial.rotations import attitude

    b = unit_observations(400)
    b[50:60, 1] = b[50:60, 0] * 3.0  # parallel: held with continuity
    b[70, 0] = np.nan  # invalid: held
    b[80, 1] = 0.0
    r = np.array([[0.0, 0.0, 1.0], [0.0, 22.0, -41.0]])
    for w in (None, np.array([1e-4, 0.9999])):
        for prev in (None, np.array([0.5, 0.5, 0.5, 0.5])):
            kw = dict(continuity=continuity, start_index=3, q_previous=prev, invalid="hold")
            q0, h0 = attitude.quest_sequence(b, r, w, **kw)
            q1, h1 = quest.quest_sequence(b, r, w, **kw)
            # parallel vectors without continuity: the eigenvector is not unique (any will do)
            ok = np.ones(len(b), bool) if continuity else np.r_[0:50, 60 : len(b)]
            np.testing.assert_allclose(q1[ok], q0[ok], rtol=0, atol=1e-11)
            np.testing.assert_array_equal(h1, h0)
    # the same errors
    for bad_kw in (dict(invalid="raise"), dict(invalid="hold", q_previous=None)):
        bb = b.copy()
        bb[0, 0] = np.nan
        for f in (attitude.quest_sequence, quest.quest_sequence):
            with pytest.raises(ConfigurationError, match="sample 0"):
                f(bb, r, None, **bad_kw)
    for f in (attitude.quest_sequence, quest.quest_sequence):
        with pytest.raises(ConfigurationError, match="weights"):
            f(b, r, np.array([-1.0, 1.0]), invalid="hold")
        with pytest.raises(ConfigurationError, match="ref_vectors"):
            f(b, np.zeros((2, 3)), None, invalid="hold")


def test_aiding_kernels_equal_the_aiding():
    from imututorial.methods import aiding

    up, north = aiding.horizontal_reference(np.array([0.1, 0.0, 9.8]), np.array([1.0, 20, -40]))
    qs = quat.random(20, RNG)
    v = RNG.normal(size=(20, 2, 3))
    for q, (acc, mag) in zip(qs, v, strict=True):
        np.testing.assert_array_equal(k.rotate_vec(q, acc), aiding.rotate(tuple(q), tuple(acc)))
        np.testing.assert_array_equal(
            k.rotate_inverse(q, acc), aiding.rotate_inverse(tuple(q), tuple(acc))
        )
        for m, use in ((mag, True), (np.zeros(3), False)):
            for gain in (1.0, 0.3):
                ref = aiding.aided_attitude(
                    tuple(q), tuple(acc), tuple(m) if use else None, up, north, gain
                )
                got = k.aided_attitude(q, acc, m, use, np.array(up), np.array(north), gain)
                np.testing.assert_allclose(got, ref, rtol=0, atol=1e-15)
    # the magnetic gate: the same decisions and memory over a disturbed sequence
    gate = aiding.MagGate(0.1, np.radians(10.0), 0.05, 0.01)
    mem = np.full(3, np.nan)
    u = np.array([0.0, 0.0, 1.0])
    for i in range(60):
        m = np.array([0.0, 20.0, -40.0]) * (1.5 if 10 <= i < 30 else 1.0) + RNG.normal(size=3)
        ok = gate.accept(tuple(m), tuple(u))
        assert k.mag_gate_accept(mem, m, u, 0.1, np.radians(10.0), 0.05, 0.01) == ok
        s = gate.state
        np.testing.assert_allclose(mem, [s.norm_ref, s.dip_ref, s.rejected_s], rtol=0, atol=0)


def test_the_numba_cache_is_keyed_by_the_engines_source(tmp_path):
    """A change to any file of the fast engines gives a fresh numba cache (no stale loops)."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    code = (
        "import numba.core.config as c, imututorial.methods._kernels as f, os;"
        "print(os.environ['NUMBA_CACHE_DIR']); print(c.CACHE_DIR)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    ).stdout.split()
    assert out[0] == out[1]
    assert out[0].startswith(str(tmp_path / "imututorial" / "numba"))
    assert len(os.path.basename(out[0])) == 16
    assert os.environ["NUMBA_CACHE_DIR"]  # set in this process too (or by the user)


def test_the_cache_key_covers_every_file_with_compiled_code(tmp_path, monkeypatch):
    """The key hashes every file under ``methods/`` that compiles (the shared kernels and each
    method's engine, in ``_fast/`` or in the method's package), and nothing else."""
    import shutil

    methods = Path(_kernels.__file__).resolve().parents[1]
    copy = tmp_path / "methods"
    shutil.copytree(methods, copy, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(_kernels, "__file__", str(copy / "_kernels" / "__init__.py"))
    base = _kernels._cache_dir()
    compiled = [p for p in copy.rglob("*.py") if b"njit" in p.read_bytes()]
    homes = {p.relative_to(copy).parts[0] for p in compiled}
    assert "_kernels" in homes and {"m1_kf_quest", "m4_chain_ekf", "m5_dh_ukf"} <= homes
    (copy / "m9_new").mkdir()
    engine = copy / "m9_new" / "_fast.py"
    engine.write_text("from imututorial.methods._kernels.linalg import njit\n")
    assert _kernels._cache_dir() != base  # a new engine in a method's package
    keyed = _kernels._cache_dir()
    engine.write_text(engine.read_text() + "# edited\n")
    assert _kernels._cache_dir() != keyed  # an edit to it
    keyed = _kernels._cache_dir()
    (copy / "m9_new" / "__init__.py").write_text('"""No compiled code here."""\n')
    assert _kernels._cache_dir() == keyed  # a file without compiled code changes nothing
