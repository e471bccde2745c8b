"""Kinematics of any chain (imututorial.methods.joint_chain): the arm models as chain
descriptions equal method 5's DH tables, and the Newton–Euler recursion equals finite
differences of the forward kinematics (free root with position, hinge, universal)."""

from __future__ import annotations

import numpy as np
import pytest

from imututorial.errors import ConfigurationError
from imututorial.io.chain import chain_from_dict
from imututorial.methods import joint_chain as jc
from imututorial.methods import m5_dh_ukf as m5
from imututorial.rotations.quaternion import matrix_from_quat as quat_matrix
from imututorial.rotations.so3 import vee

LA, LF = 0.28, 0.265
R_BS = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # segment → DH base
#: segment → DH frame index of its link, in each DH model (ArmModel.links)
POINTS = {"shoulder": "shoulder_frame", "upper_arm": "elbow_frame", "forearm": "wrist_frame"}


@pytest.mark.parametrize("side", ["L", "R"])
@pytest.mark.parametrize("name", ["authors_5dof", "paper_5dof", "paper_7dof"])
def test_arm_chains_are_the_dh_models(name, side):
    dh = m5.arm_model(name, LA, LF, side, (-0.17, 0.01, 0.02))
    model = jc.chain_model(m5.arm_chain(name, LA, LF, side, (-0.17, 0.01, 0.02)))
    assert model.n_dofs == dh.n_joints and model.root_dofs == {}
    rng = np.random.default_rng(3)
    q = rng.uniform(-1.5, 1.5, (40, dh.n_joints))
    R_dh = dh.chain.forward(q)[0]
    R_dh0, _, _ = dh.chain.forward(np.zeros(dh.n_joints))
    R = model.chain.forward(q)[0]
    pos = model.positions(q)
    sh, el, wr = dh.positions(q)
    np.testing.assert_allclose(pos["upper_arm"][0] @ R_BS.T, sh, atol=1e-12)
    np.testing.assert_allclose(pos["forearm"][0] @ R_BS.T, el, atol=1e-12)
    np.testing.assert_allclose(pos["forearm"][1] @ R_BS.T, wr, atol=1e-12)
    for seg, (link, _, _) in dh.links.items():
        f = model.segment_frame[seg]
        # the DH link frame turns like the segment frame: R_dh(q) R_dh(0)ᵀ = R_bs R(q) R_bsᵀ
        np.testing.assert_allclose(
            R_dh[:, link] @ R_dh0[link].T, R_BS @ R[:, f] @ R_BS.T, atol=1e-12
        )


def _moving_chain():
    return chain_from_dict(
        {
            "segments": [
                {"name": "a", "length_m": 0.3, "placement": {"axis": [1, 0, 0]}, "unit": "ua"},
                {
                    "name": "b",
                    "parent": "a",
                    "length_m": 0.25,
                    "unit": "ub",
                    "placement": {"axis": [0, 1, 0]},
                    "joint": {"type": "hinge", "axis": [0, 0, 1]},
                },
                {
                    "name": "c",
                    "parent": "b",
                    "length_m": 0.2,
                    "unit": "uc",
                    "joint": {"type": "universal", "axes": [[1, 0, 0], [0, 1, 0]]},
                },
            ]
        }
    )


def test_newton_euler_matches_finite_differences():
    model = jc.chain_model(_moving_chain(), root_position=True)
    assert model.chain.n_dofs == 6 + 1 + 2
    assert model.root_dofs["a"] == (0, 1, 2, 3, 4, 5)
    assert list(model.angle_dofs) == [3, 4, 5, 6, 7, 8]
    n = model.n_dofs
    rng = np.random.default_rng(5)
    amp, freq, ph = rng.uniform(0.3, 1.0, n), rng.uniform(0.3, 1.2, n), rng.uniform(0, 6, n)
    h = 1e-4
    t = 0.7 + h * np.arange(-2, 3)
    w = 2 * np.pi * freq
    q = amp * np.sin(w * t[:, None] + ph)
    qd = amp * w * np.cos(w * t[:, None] + ph)
    qdd = -amp * w**2 * np.sin(w * t[:, None] + ph)
    R, o, om, omd, acc = model.chain.kinematics(q, qd, qdd)
    for f in range(1, n + 1):
        Rdot = (R[3, f] - R[1, f]) / (2 * h)
        np.testing.assert_allclose(vee(Rdot @ R[2, f].T), om[2, f], atol=1e-6)
        np.testing.assert_allclose((om[3, f] - om[1, f]) / (2 * h), omd[2, f], atol=1e-5)
        np.testing.assert_allclose((o[3, f] - 2 * o[2, f] + o[1, f]) / h**2, acc[2, f], atol=2e-4)
    # a root's three angles are z-y-x Euler angles
    Rr = R[2, model.segment_frame["a"]]
    np.testing.assert_allclose(jc.euler_zyx_angles(Rr), q[2, 3:6], atol=1e-12)
    np.testing.assert_allclose(m5.euler_zyx(*q[2, 3:6]), Rr, atol=1e-12)


def test_chain_model_errors():
    bad_root = {"segments": [{"name": "a", "joint": {"type": "hinge", "axis": [0, 0, 1]}}]}
    with pytest.raises(ConfigurationError, match="root"):
        jc.chain_model(chain_from_dict(bad_root))
    free_child = {
        "segments": [{"name": "a"}, {"name": "b", "parent": "a", "joint": {"type": "free"}}]
    }
    with pytest.raises(ConfigurationError, match="free joint"):
        jc.chain_model(chain_from_dict(free_child))


@pytest.mark.parametrize("mag", [True, False])
def test_measurement_jacobian_matches_finite_differences(mag):
    """The analytic Jacobian of the units' gyro, accelerometer and magnetometer model (the
    chain methods' Eq. 22) = central differences, on a free root with position, a hinge and
    a universal joint, units placed off the links; h equals the batched model."""
    chain = _moving_chain()
    rng = np.random.default_rng(8)
    units = {}
    for s in ("a", "b", "c"):
        q = rng.normal(size=4)
        M = quat_matrix(q / np.linalg.norm(q))
        f, m = np.tile([0.1, 0.2, 9.8], (5, 1)), np.tile([20.0, 1.0, -30.0], (5, 1))
        units[s] = jc.ChainUnit(f, np.zeros((5, 3)), m, M, {}, rng.uniform(-0.1, 0.2, 3))
    pb = jc.chain_problem(
        chain, units, m_world=np.array([0.0, 20.0, -40.0]) if mag else None, root_position=True
    )
    x = rng.uniform(-1.0, 1.0, 3 * pb.model.n_dofs)
    h, H = jc.unit_measurement_jacobian(pb, x)
    np.testing.assert_allclose(h, jc.unit_measurements(pb, x), atol=1e-12)
    eps = 1e-6
    num = np.empty_like(H)
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = eps
        num[:, i] = (jc.unit_measurements(pb, x + e) - jc.unit_measurements(pb, x - e)) / (2 * eps)
    np.testing.assert_allclose(H, num, atol=1e-6)
    assert H.shape == (3 * 3 * (3 if mag else 2), 27)


@pytest.mark.parametrize("mag", [True, False])
def test_compiled_unit_measurements_equal_the_original(mag):
    """Method 5's ``track_chain`` measures through a compiled copy of ``unit_measurements``
    (``methods._kernels.chain``): the numpy original's values to rounding, on a free root with
    position (prismatic DoFs), a hinge and a universal joint, units off the links."""
    from imututorial.methods.m5_dh_ukf import _fast

    chain = _moving_chain()
    rng = np.random.default_rng(9)
    units = {}
    for s in ("a", "b", "c"):
        q = rng.normal(size=4)
        M = quat_matrix(q / np.linalg.norm(q))
        f, m = np.tile([0.1, 0.2, 9.8], (5, 1)), np.tile([20.0, 1.0, -30.0], (5, 1))
        units[s] = jc.ChainUnit(f, np.zeros((5, 3)), m, M, {}, rng.uniform(-0.1, 0.2, 3))
    pb = jc.chain_problem(
        chain, units, m_world=np.array([0.0, 20.0, -40.0]) if mag else None, root_position=True
    )
    assert not pb.model.chain.revolute.all()  # the root's position: prismatic DoFs
    xs = rng.uniform(-2.0, 2.0, (40, 3 * pb.model.n_dofs))
    hx = _fast.chain_measurement(pb)
    want = jc.unit_measurements(pb, xs)
    np.testing.assert_allclose(hx(xs), want, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(hx(xs[3]), want[3], rtol=1e-12, atol=1e-12)
