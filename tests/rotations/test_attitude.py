"""Tests of imututorial.rotations: quaternion (extensions), so3 and attitude.

Oracle: ``scipy.spatial.transform.Rotation`` / ``Slerp`` on seeded random batches, plus the
noise-free digital twin for QUEST on gravity and magnetic field.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from imututorial.conventions import wxyz_from_shuster_xyzw
from imututorial.errors import ConfigurationError
from imututorial.rotations import quaternion as quat
from imututorial.rotations import so3
from imututorial.rotations.attitude import (
    QuestContinuity,
    davenport_matrix,
    quest,
    quest_continuous,
    quest_sequence,
    quest_weights,
    triad,
)

N = 400


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20170419)


def _rot(q: np.ndarray) -> Rotation:
    return Rotation.from_quat(q, scalar_first=True)


def _same_rotation(p: np.ndarray, q: np.ndarray, atol: float = 1e-12) -> None:
    """Equal up to the sign (q and −q are the same rotation)."""
    sign = np.where(np.sum(p * q, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    np.testing.assert_allclose(p, sign * q, atol=atol)


def _random_rotvecs(rng: np.random.Generator, n: int = N) -> np.ndarray:
    """Rotation vectors with angles spread over [0, π), including tiny ones."""
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rng.uniform(0, np.pi, n)
    angle[:20] = 10.0 ** rng.uniform(-12, -5, 20)
    angle[20] = 0.0
    return axis * angle[:, None]


# --- quaternion -----------------------------------------------------------------------------


def test_identity_and_random() -> None:
    assert quat.identity().tolist() == [1.0, 0.0, 0.0, 0.0]
    assert quat.identity((2, 3)).shape == (2, 3, 4)
    q = quat.random(1000, 7)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0)
    assert (q[:, 0] < 0).any() and (q[:, 0] > 0).any()
    np.testing.assert_array_equal(q, quat.random(1000, np.random.default_rng(7)))
    assert quat.random((2, 5)).shape == (2, 5, 4)


def test_exp_log_match_scipy_and_round_trip(rng: np.random.Generator) -> None:
    v = _random_rotvecs(rng)
    q = quat.exp(v)
    _same_rotation(q, Rotation.from_rotvec(v).as_quat(scalar_first=True))
    np.testing.assert_allclose(quat.log(q), v, atol=1e-12)
    # log is the shortest vector and sign-invariant, and matches scipy on arbitrary quaternions
    p = quat.random(N, rng)
    np.testing.assert_allclose(quat.log(p), quat.log(-p), atol=1e-12)
    np.testing.assert_allclose(quat.log(p), _rot(p).as_rotvec(), atol=1e-12)
    assert np.all(np.linalg.norm(quat.log(p), axis=-1) <= np.pi + 1e-12)
    _same_rotation(quat.exp(quat.log(p)), p)


def test_from_matrix_matches_scipy(rng: np.random.Generator) -> None:
    q = quat.random(N, rng)
    # include the hard cases: 180° about each axis and about a random axis, identity
    q[:4] = [[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [1, 0, 0, 0]]
    q[4] = np.r_[0.0, quat.normalize(np.array([1.0, -2.0, 0.5]))]
    R = quat.matrix_from_quat(q)
    ours = quat.from_matrix(R)
    assert np.all(ours[:, 0] >= 0)
    _same_rotation(ours, Rotation.from_matrix(R).as_quat(scalar_first=True))
    _same_rotation(ours, q)
    np.testing.assert_allclose(quat.from_matrix(R.reshape(20, 20, 3, 3)), ours.reshape(20, 20, 4))


def test_canonical_and_angle_between(rng: np.random.Generator) -> None:
    p, q = quat.random(N, rng), quat.random(N, rng)
    c = quat.canonical(p)
    assert np.all(c[:, 0] >= 0)
    _same_rotation(c, p)
    expected = (_rot(p).inv() * _rot(q)).magnitude()
    np.testing.assert_allclose(quat.angle_between(p, q), expected, atol=1e-12)
    np.testing.assert_allclose(quat.angle_between(p, -q), expected, atol=1e-12)
    tiny = quat.multiply(p, quat.exp(np.array([1e-10, 0.0, 0.0])))
    np.testing.assert_allclose(quat.angle_between(p, tiny), 1e-10, rtol=1e-5)


def test_slerp_matches_scipy(rng: np.random.Generator) -> None:
    p, q = quat.random(50, rng), quat.random(50, rng)
    t = np.linspace(0, 1, 11)
    for k in range(len(p)):
        expected = Slerp([0.0, 1.0], _rot(np.stack([p[k], q[k]])))(t)
        _same_rotation(quat.slerp(p[k], q[k], t), expected.as_quat(scalar_first=True))
    _same_rotation(quat.slerp(p, q, 0.0), p)
    _same_rotation(quat.slerp(p, q, 1.0), q)


def test_omega_matrices_are_the_quaternion_products(rng: np.random.Generator) -> None:
    q = quat.random(N, rng)
    w = rng.normal(size=(N, 3))
    pure = np.concatenate([np.zeros((N, 1)), w], axis=1)
    np.testing.assert_allclose(
        np.einsum("nij,nj->ni", quat.omega_matrix(w), q), quat.multiply(q, pure), atol=1e-14
    )
    np.testing.assert_allclose(
        np.einsum("nij,nj->ni", quat.omega_matrix_left(w), q), quat.multiply(pure, q), atol=1e-14
    )
    np.testing.assert_allclose(quat.derivative(q, w), 0.5 * quat.multiply(q, pure), atol=1e-14)
    # Ω² = −|ω|² I (closed form of the exponential)
    om = quat.omega_matrix(w)
    np.testing.assert_allclose(
        om @ om, -np.sum(w**2, axis=1)[:, None, None] * np.eye(4), atol=1e-12
    )
    # body rate and world rate forms agree for ω_w = R(q) ω_b
    np.testing.assert_allclose(
        quat.derivative(q, w),
        0.5 * np.einsum("nij,nj->ni", quat.omega_matrix_left(quat.rotate(q, w)), q),
        atol=1e-13,
    )


def test_integrate_matches_scipy(rng: np.random.Generator) -> None:
    q = quat.random(N, rng)
    w = rng.normal(scale=3.0, size=(N, 3))
    dt = rng.uniform(0.001, 0.5, N)
    expected = (_rot(q) * Rotation.from_rotvec(w * dt[:, None])).as_quat(scalar_first=True)
    _same_rotation(quat.integrate(q, w, dt), expected)
    # scalar dt broadcasts; the derivative is the limit of the finite difference
    h = 1e-7
    np.testing.assert_allclose((quat.integrate(q, w, h) - q) / h, quat.derivative(q, w), atol=1e-5)


def test_integrate_sequence_constant_rate_is_exact(rng: np.random.Generator) -> None:
    q0 = quat.random((), rng)
    w = np.array([0.3, -1.2, 2.0])
    n, dt = 5001, 0.01
    seq = quat.integrate_sequence(q0, np.tile(w, (n, 1)), dt)
    assert seq.shape == (n, 4)
    np.testing.assert_array_equal(seq[0], q0 / np.linalg.norm(q0))
    t = dt * np.arange(n)
    expected = (_rot(q0) * Rotation.from_rotvec(t[:, None] * w)).as_quat(scalar_first=True)
    _same_rotation(seq, expected, atol=1e-11)


def test_integrate_sequence_piecewise_and_batched(rng: np.random.Generator) -> None:
    q0 = quat.random(3, rng)
    w = rng.normal(size=(3, 37, 3))
    dt = rng.uniform(0.005, 0.02, (3, 37))
    seq = quat.integrate_sequence(q0, w, dt)
    assert seq.shape == (3, 37, 4)
    for b in range(3):
        r = _rot(q0[b])
        for k in range(37):
            _same_rotation(seq[b, k], r.as_quat(scalar_first=True), atol=1e-13)
            r = r * Rotation.from_rotvec(w[b, k] * dt[b, k])


# --- so3 ----------------------------------------------------------------------------------


def test_skew_vee(rng: np.random.Generator) -> None:
    v, u = rng.normal(size=(N, 3)), rng.normal(size=(N, 3))
    S = so3.skew(v)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", S, u), np.cross(v, u), atol=1e-14)
    np.testing.assert_array_equal(S, -np.swapaxes(S, -1, -2))
    np.testing.assert_array_equal(so3.vee(S), v)


def test_exp_log_so3(rng: np.random.Generator) -> None:
    v = _random_rotvecs(rng)
    R = so3.exp_so3(v)
    np.testing.assert_allclose(R, Rotation.from_rotvec(v).as_matrix(), atol=1e-14)
    np.testing.assert_allclose(R, quat.matrix_from_quat(quat.exp(v)), atol=1e-14)
    np.testing.assert_allclose(so3.log_so3(R), v, atol=1e-12)
    assert so3.is_rotation(R).all()
    # near π the log stays accurate (up to the axis sign at exactly π)
    axis = quat.normalize(np.array([0.2, -0.7, 0.4]))
    for angle in (np.pi - 1e-9, np.pi):
        back = so3.log_so3(so3.exp_so3(angle * axis))
        assert min(np.abs(back - angle * axis).max(), np.abs(back + angle * axis).max()) < 1e-8


def test_is_rotation() -> None:
    R = so3.exp_so3(np.array([[0.1, 0.2, 0.3], [0.0, 0.0, 0.0]]))
    assert so3.is_rotation(R).tolist() == [True, True]
    reflection = np.diag([1.0, 1.0, -1.0])
    scaled = 1.001 * np.eye(3)
    assert so3.is_rotation(np.stack([reflection, scaled, np.full((3, 3), np.nan)])).tolist() == [
        False,
        False,
        False,
    ]
    assert so3.is_rotation(scaled, atol=0.01)


# --- TRIAD and QUEST ---------------------------------------------------------------------


def _vector_pairs(rng: np.random.Generator, n: int, m: int = 2) -> tuple[np.ndarray, ...]:
    """Random truth q (n, 4), reference vectors (n, m, 3) and exact body vectors."""
    q = quat.random(n, rng)
    ref = rng.normal(size=(n, m, 3))
    body = quat.rotate(quat.conjugate(q)[:, None, :], ref)
    return q, ref, body


def test_triad_recovers_rotation(rng: np.random.Generator) -> None:
    q, ref, body = _vector_pairs(rng, N)
    body = body * rng.uniform(0.1, 100, (N, 2, 1))  # magnitudes do not matter
    est = triad(body[:, 0], body[:, 1], ref[:, 0], ref[:, 1])
    assert np.all(est[:, 0] >= 0)
    _same_rotation(est, q, atol=1e-12)


def test_triad_matches_primary_vector_exactly(rng: np.random.Generator) -> None:
    _, ref, body = _vector_pairs(rng, N)
    body = body + rng.normal(scale=0.05, size=body.shape)
    est = triad(body[:, 0], body[:, 1], ref[:, 0], ref[:, 1])
    unit = ref[:, 0] / np.linalg.norm(ref[:, 0], axis=-1, keepdims=True)
    b0 = body[:, 0] / np.linalg.norm(body[:, 0], axis=-1, keepdims=True)
    np.testing.assert_allclose(quat.rotate(est, b0), unit, atol=1e-12)


@pytest.mark.parametrize("m", [2, 3, 6])
def test_quest_recovers_rotation(rng: np.random.Generator, m: int) -> None:
    q, ref, body = _vector_pairs(rng, N, m)
    est = quest(body, ref, rng.uniform(0.1, 1.0, (N, m)))
    assert est.shape == (N, 4) and np.all(est[:, 0] >= 0)
    _same_rotation(est, q, atol=1e-10)
    assert quat.angle_between(est, q).max() < 1e-9


def test_quest_equals_scipy_align_vectors_on_noisy_data(rng: np.random.Generator) -> None:
    _, ref, body = _vector_pairs(rng, 100, 4)
    body = body + rng.normal(scale=0.2, size=body.shape)
    body /= np.linalg.norm(body, axis=-1, keepdims=True)
    ref /= np.linalg.norm(ref, axis=-1, keepdims=True)
    a = rng.uniform(0.05, 1.0, (100, 4))
    est = quest(body, ref, a)
    for k in range(100):
        R, _ = Rotation.align_vectors(ref[k], body[k], weights=a[k])  # ref ≈ R body
        _same_rotation(est[k], R.as_quat(scalar_first=True), atol=1e-9)


def test_quest_broadcasts_reference_and_weights(rng: np.random.Generator) -> None:
    _, ref, body = _vector_pairs(rng, 1)
    body = np.repeat(body, 5, axis=0) + rng.normal(scale=0.1, size=(5, 2, 3))
    one = quest(body, ref[0], [0.3, 0.7])
    each = np.stack([quest(body[k], ref[0], [0.3, 0.7]) for k in range(5)])
    np.testing.assert_allclose(one, each, atol=1e-14)
    assert quest(body[0], ref[0]).shape == (4,)


def test_quest_matches_the_authors_shuster_matrix(rng: np.random.Generator) -> None:
    """The authors' K (scalar-last, z = Σ a ŵ×v̂) gives our conjugate, reordered."""
    _, ref, body = _vector_pairs(rng, 50)
    body = body + rng.normal(scale=0.1, size=body.shape)
    v = body / np.linalg.norm(body, axis=-1, keepdims=True)
    w = ref / np.linalg.norm(ref, axis=-1, keepdims=True)
    a = np.array([0.5, 0.5])
    B = np.einsum("i,nij,nik->njk", a, w, v)  # a_g ŵ_g v̂_gᵀ + a_m ŵ_m v̂_mᵀ
    sigma = np.trace(B, axis1=1, axis2=2)
    Z = np.einsum("i,nij->nj", a, np.cross(w, v))
    K = np.zeros((50, 4, 4))
    K[:, :3, :3] = B + np.swapaxes(B, 1, 2) - sigma[:, None, None] * np.eye(3)
    K[:, :3, 3] = Z
    K[:, 3, :3] = Z
    K[:, 3, 3] = sigma
    q_shuster = np.linalg.eigh(K)[1][:, :, -1]  # (x, y, z, w)
    _same_rotation(quest(body, ref, a), wxyz_from_shuster_xyzw(q_shuster), atol=1e-12)


def test_davenport_gain(rng: np.random.Generator) -> None:
    _, ref, body = _vector_pairs(rng, 20, 3)
    p = quat.random(20, rng)
    a = rng.uniform(0.1, 1, 3)
    K = davenport_matrix(body, ref, a)
    b = body / np.linalg.norm(body, axis=-1, keepdims=True)
    r = ref / np.linalg.norm(ref, axis=-1, keepdims=True)
    gain = np.einsum("i,nik,nik->n", a, r, quat.rotate(p[:, None, :], b))
    np.testing.assert_allclose(np.einsum("ni,nij,nj->n", p, K, p), gain, atol=1e-12)


def test_quest_weights_of_the_digest() -> None:
    a1, a2 = quest_weights(0.1, 0.1, 0.1, 0.1)
    assert a1 == pytest.approx(0.5) and a2 == pytest.approx(0.5)
    a_g, a_m = quest_weights(100.0, 100.0, 1.0, 1.0)  # method 1
    assert a_g == pytest.approx(1.0e-4, rel=1e-3)
    assert a_m == pytest.approx(0.9999, abs=1e-5)
    assert a_g + a_m == pytest.approx(1.0)
    with pytest.raises(ConfigurationError, match="positive"):
        quest_weights(0.0, 0.1, 0.1, 0.1)


@pytest.mark.parametrize(
    ("body", "ref", "weights", "match"),
    [
        (np.ones((2, 2)), np.ones((2, 3)), None, r"\(\.\.\., 3\)"),
        (np.ones((1, 3)), np.ones((1, 3)), None, "at least 2"),
        (np.ones((2, 3)), np.ones((3, 3)), None, "broadcast"),
        (np.array([[0.0, 0, 0], [1, 0, 0]]), np.eye(3)[:2], None, "zero"),
        (np.array([[np.nan, 0, 0], [1, 0, 0]]), np.eye(3)[:2], None, "non-finite"),
        (np.eye(3)[:2], np.eye(3)[:2], [1.0, -1.0], "non-negative"),
        (np.eye(3)[:2], np.eye(3)[:2], [0.0, 0.0], "all be zero"),
        (np.eye(3)[:2], np.eye(3)[:2], [1.0, 1.0, 1.0], "weights"),
    ],
)
def test_quest_bad_input_raises(body, ref, weights, match) -> None:
    with pytest.raises(ConfigurationError, match=match):
        quest(body, ref, weights)


def test_triad_bad_input_raises() -> None:
    x, y = np.array([1.0, 0, 0]), np.array([0.0, 1, 0])
    with pytest.raises(ConfigurationError, match="parallel"):
        triad(x, 2 * x, x, y)
    with pytest.raises(ConfigurationError, match="zero"):
        triad(np.zeros(3), y, x, y)
    with pytest.raises(ConfigurationError):
        triad(x[:2], y, x, y)


# --- continuity ----------------------------------------------------------------------------


def _turning_sequence(n: int = 400) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Truth q (n, 4) turning 2.5 turns about a tilted axis (passes 180° and 360°), and the
    exact body vectors (n, 2, 3) of gravity and field references (2, 3)."""
    axis = quat.normalize(np.array([0.3, -0.4, 1.0]))
    angle = np.linspace(0.0, 5 * np.pi, n)
    q = quat.exp(angle[:, None] * axis)
    ref = np.array([[0.0, 0.0, 1.0], [0.5, 0.1, -0.8]])
    body = quat.rotate(quat.conjugate(q)[:, None, :], ref)
    return q, body, ref


def test_quest_sequence_is_continuous_through_180_degrees(rng: np.random.Generator) -> None:
    q, body, ref = _turning_sequence()
    body = body + rng.normal(scale=1e-3, size=body.shape)
    plain, held_plain = quest_sequence(body, ref, [0.5, 0.5], continuity=False)
    assert not held_plain.any()
    assert np.all(plain[:, 0] >= 0)
    # plain QUEST flips sign where w changes sign; the continuous output never does
    assert (np.sum(plain[1:] * plain[:-1], axis=1) < 0).any()
    cont, held = quest_sequence(body, ref, [0.5, 0.5])
    assert not held.any()
    assert np.all(np.sum(cont[1:] * cont[:-1], axis=1) > 0.99)
    _same_rotation(cont, plain, atol=1e-12)  # same rotations, only the signs differ
    assert quat.angle_between(cont, q).max() < 1e-2
    np.testing.assert_array_equal(cont[0], plain[0])


def test_quest_sequence_follows_sign_flipped_previous() -> None:
    q, body, ref = _turning_sequence(50)
    out, _ = quest_sequence(body, ref, None, start_index=0, q_previous=-q[0])
    _same_rotation(out, q, atol=1e-10)
    assert out[0] @ q[0] < 0  # follows the sign of q_previous, not w ≥ 0
    assert np.all(np.sum(out[1:] * out[:-1], axis=1) > 0)


def test_quest_sequence_holds_near_parallel_vectors() -> None:
    q, body, ref = _turning_sequence(400)  # 2.25° per sample
    body = body[:60].copy()
    # samples 20..29: the measured field swings to 10° from gravity (|cos| = 0.985 > 0.96)
    g = body[20:30, 0]
    tilt = np.cross(g, [1.0, 0.0, 0.0])
    tilt /= np.linalg.norm(tilt, axis=1, keepdims=True)
    body[20:30, 1] = np.cos(np.deg2rad(10)) * g + np.sin(np.deg2rad(10)) * tilt
    out, held = quest_sequence(body, ref, [0.5, 0.5])
    assert held.tolist() == [False] * 20 + [True] * 10 + [False] * 30
    np.testing.assert_array_equal(out[20:30], np.tile(out[19], (10, 1)))
    _same_rotation(out[30:], q[30:60], atol=1e-10)
    # the same sample before start_index is not held
    _, held2 = quest_sequence(body[20:], ref, [0.5, 0.5], start_index=2)
    assert held2[:2].tolist() == [False, False] and held2[2:10].all()


def test_quest_sequence_split_run_and_step_form(rng: np.random.Generator) -> None:
    _, body, ref = _turning_sequence(120)
    body = body + rng.normal(scale=0.05, size=body.shape)
    refs = np.broadcast_to(ref, body.shape) + rng.normal(scale=0.01, size=body.shape)
    w = rng.uniform(0.2, 1.0, (120, 2))
    whole, held = quest_sequence(body, refs, w, start_index=2)
    first, h1 = quest_sequence(body[:70], refs[:70], w[:70], start_index=2)
    second, h2 = quest_sequence(body[70:], refs[70:], w[70:], start_index=0, q_previous=first[-1])
    np.testing.assert_array_equal(np.concatenate([first, second]), whole)
    np.testing.assert_array_equal(np.concatenate([h1, h2]), held)
    stepper = QuestContinuity(start_index=2)
    steps = [stepper.step(body[k], refs[k], w[k]) for k in range(120)]
    np.testing.assert_allclose(np.stack([s[0] for s in steps]), whole, atol=1e-12)
    assert [s[1] for s in steps] == held.tolist()
    q1, h = quest_continuous(whole[9], body[10], refs[10], w[10])
    np.testing.assert_allclose(q1, whole[10], atol=1e-12)
    assert h == held[10]


def test_quest_sequence_invalid_samples() -> None:
    _, body, ref = _turning_sequence(30)
    body = body.copy()
    body[7] = np.nan
    body[12, 1] = 0.0
    with pytest.raises(ConfigurationError, match="sample 7"):
        quest_sequence(body, ref, None)
    out, held = quest_sequence(body, ref, None, invalid="hold")
    assert np.flatnonzero(held).tolist() == [7, 12]
    np.testing.assert_array_equal(out[7], out[6])
    body[0] = np.nan
    with pytest.raises(ConfigurationError, match="no previous"):
        quest_sequence(body, ref, None, invalid="hold")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"body_vectors": np.ones((4, 3))}, r"\(n, m, 3\)"),
        ({"ref_vectors": np.ones((3, 3))}, "ref_vectors"),
        ({"weights": np.ones(3)}, "weights"),
        ({"start_index": -1}, "start_index"),
        ({"parallel_threshold": 1.5}, "parallel_threshold"),
        ({"q_previous": np.ones(3)}, "q_previous"),
        ({"invalid": "skip"}, "invalid"),
    ],
)
def test_quest_sequence_bad_input_raises(kwargs, match) -> None:
    args = {"body_vectors": np.tile(np.eye(3)[:2], (4, 1, 1)), "ref_vectors": np.eye(3)[:2]}
    args.update(kwargs)
    with pytest.raises(ConfigurationError, match=match):
        quest_sequence(**args)


# --- the digital twin ----------------------------------------------------------------------


def test_quest_recovers_unit_orientations_on_the_noise_free_twin() -> None:
    from imututorial.twin import TwinConfig, simulate_all
    from imututorial.twin.sensors import earth_field

    cfg = TwinConfig.noise_free()
    static = simulate_all(cfg)["static"]
    ref = np.stack(
        [[0.0, 0.0, 1.0], earth_field(cfg.north_heading, cfg.inclination, cfg.field_norm)]
    )
    for limb, mat in static.imu.items():
        mag, acc = mat[:, 1:4], mat[:, 4:7]  # columns of the UpS limb matrix (digest §6.1)
        q, held = quest_sequence(np.stack([acc, mag], axis=1), ref, [0.5, 0.5])
        assert not held.any()
        truth = static.truth[f"units/{limb}/q_ws"]
        assert quat.angle_between(q, truth).max() < 1e-6, limb
        assert quat.angle_between(quest(np.stack([acc, mag], 1), ref), truth).max() < 1e-6


def test_quest_and_gyro_integration_on_the_moving_noise_free_twin() -> None:
    """Calibration session (N/T-pose movements), gravity-only accelerometer: QUEST is exact at
    every sample, and integrating the body-frame gyro follows the truth to the left-Riemann
    error of the zero-order hold (≤ max|ω|·dt/2 for these single-axis movements)."""
    import dataclasses

    from imututorial.conventions import DT
    from imututorial.twin import ImuErrors, TwinConfig, simulate_all
    from imututorial.twin.sensors import earth_field

    imu = dataclasses.replace(ImuErrors.none(), linear_acceleration=False)
    cfg = TwinConfig.noise_free(imu=imu)
    session = simulate_all(cfg)["calibration"]
    ref = np.stack(
        [[0.0, 0.0, 1.0], earth_field(cfg.north_heading, cfg.inclination, cfg.field_norm)]
    )
    for limb in ("L_upper_arm", "L_lower_arm"):
        mat = session.imu[limb]
        mag, acc, gyro = mat[:, 1:4], mat[:, 4:7], mat[:, 10:13]
        truth = session.truth[f"units/{limb}/q_ws"]
        q, held = quest_sequence(np.stack([acc, mag], axis=1), ref, quest_weights(1, 1, 1, 1))
        assert not held.any()
        assert quat.angle_between(q, truth).max() < 1e-6, limb
        q_gyro = quat.integrate_sequence(truth[0], gyro, DT)
        bound = 0.5 * np.linalg.norm(gyro, axis=1).max() * DT * 1.01
        assert quat.angle_between(q_gyro, truth).max() < bound, limb
