"""Method 6 (the RTS smoother on method 4's chain EKF); the registry contract test runs its
shape, determinism and split-run checks on the plain input.

* the RTS pass equals the batch Gaussian posterior of a linear model (exact) and, with
  method 4's block-diagonal process model, the RTS recursion written with numpy; the
  fixed-lag pass equals it with a lag beyond the run and the filter with lag 0; bad input to
  the passes;
* the forward pass equals method 4's filter exactly, each engine (with the camera and the
  trunk and head filters): the smoother starts from method 4, nothing else; both engines
  give the same diagnostics and state;
* noise-free twin, truth-fed geometry: the smoothed wrist follows the true wrist;
* a realistic twin subject (profile seed 0): the smoother is not worse than the forward filter
  it smooths (E against the true wrist, each run; a finding on this twin subject, asserted as
  such: on other subjects of the profile it is worse on some runs, see
  ``benchmarks/bench_smoother.py``), and its angle variances are below the filter's;
* split-run rules of the sliding mode (with the camera): final outputs equal one run, the
  provisional ones are revised to it; the offline mode refuses to continue;
* bad parameters.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from imututorial.errors import ConfigurationError
from imututorial.methods import m4_chain_ekf as m4
from imututorial.methods import m6_smoother as m6
from imututorial.pipelines.reproduce import reproduce, truth_errors, twin_dataset
from imututorial.twin import profile

RUNS = ("L_EF", "L_SF", "L_SA")


# ---------------------------------------------------------------------------- linear exactness
def _linear_problem(n=40, seed=3, model="random"):
    """A linear-Gaussian chain, its forward Kalman posteriors and the batch posterior mean and
    covariance (the normal equations over all states at once). ``model``: ``"random"`` (d = 3,
    dense F) or ``"m4"`` (method 4's process model, Eq. 17: d = 15, block-diagonal F)."""
    rng = np.random.default_rng(seed)
    if model == "m4":
        F, Q = m4.process_model(0.01, m4.Params())
        d = F.shape[0]
    else:
        d = 3
        F = np.eye(d) + 0.1 * rng.normal(size=(d, d))
        A = rng.normal(size=(d, d))
        Q = 0.05 * (A @ A.T + np.eye(d))
    H = rng.normal(size=(2, d))
    R = 0.3 * np.eye(2)
    P0 = np.eye(d)
    x = rng.normal(size=d)
    zs = []
    for _ in range(n):
        x = F @ x + rng.multivariate_normal(np.zeros(d), Q)
        zs.append(H @ x + rng.multivariate_normal(np.zeros(2), R))
    # Kalman filter (the prior is on x₀ before the first prediction, as method 4's filter)
    xf, Pf = np.zeros((n, d)), np.zeros((n, d, d))
    m, P = np.zeros(d), P0.copy()
    for k in range(n):
        m, P = F @ m, F @ P @ F.T + Q
        S = H @ P @ H.T + R
        K = P @ H.T @ np.linalg.inv(S)
        m, P = m + K @ (zs[k] - H @ m), (np.eye(d) - K @ H) @ P
        xf[k], Pf[k] = m, P
    # batch: x₁ ~ N(0, F P0 Fᵀ + Q), x_{k+1} − F x_k ~ N(0, Q), z_k − H x_k ~ N(0, R)
    N = n * d
    Lam = np.zeros((N, N))
    eta = np.zeros(N)
    Qi, Ri = np.linalg.inv(Q), np.linalg.inv(R)
    Lam[:d, :d] += np.linalg.inv(F @ P0 @ F.T + Q)
    for k in range(n):
        s = slice(k * d, k * d + d)
        Lam[s, s] += H.T @ Ri @ H
        eta[s] += H.T @ Ri @ zs[k]
        if k + 1 < n:
            t = slice(k * d + d, k * d + 2 * d)
            Lam[s, s] += F.T @ Qi @ F
            Lam[t, t] += Qi
            Lam[s, t] -= F.T @ Qi
            Lam[t, s] -= Qi @ F
    cov = np.linalg.inv(Lam)
    mean = (cov @ eta).reshape(n, d)
    covs = np.stack([cov[k * d : k * d + d, k * d : k * d + d] for k in range(n)])
    return xf, Pf, F, Q, mean, covs


def test_rts_equals_the_batch_posterior_of_a_linear_model():
    xf, Pf, F, Q, mean, covs = _linear_problem()
    xs, Ps = m6.rts(xf, Pf, F, Q)
    np.testing.assert_allclose(xs, mean, atol=1e-9)
    np.testing.assert_allclose(Ps, covs, atol=1e-9)
    # exactly symmetric (the last one is the forward posterior)
    np.testing.assert_array_equal(Ps[:-1], np.swapaxes(Ps[:-1], 1, 2))
    np.testing.assert_array_equal(m6.rts(xf, Pf, F, Q, covariance=False)[0], xs)
    # the smoother's covariance is never larger than the filter's
    assert all(np.linalg.eigvalsh(Pf[k] - Ps[k]).min() > -1e-12 for k in range(len(xs)))


def test_rts_with_method_4s_process_model_is_the_textbook_recursion():
    """Method 4's block-diagonal F (the compiled pass skips its zeros; d = 15, Q of the white
    jerk, cond(Q) ~ 1e11, too ill-conditioned for the batch normal equations above): the RTS
    equations of the module docstring written out with dense numpy products."""
    xf, Pf, F, Q, _, _ = _linear_problem(model="m4")
    n = len(xf)
    xs, Ps = xf.copy(), Pf.copy()
    for k in range(n - 2, -1, -1):
        Pm = F @ Pf[k] @ F.T + Q
        G = Pf[k] @ F.T @ np.linalg.inv(Pm)
        xs[k] = xf[k] + G @ (xs[k + 1] - F @ xf[k])
        Ps[k] = Pf[k] + G @ (Ps[k + 1] - Pm) @ G.T
    got_x, got_P = m6.rts(xf, Pf, F, Q)
    np.testing.assert_allclose(got_x, xs, rtol=1e-9, atol=1e-9 * np.abs(xs).max())
    np.testing.assert_allclose(got_P, Ps, rtol=1e-7, atol=1e-9 * np.abs(Ps).max())
    lag = 6
    fl = m6.fixed_lag(xf, Pf, F, Q, lag)
    for k in (0, 17, n - 3):
        end = min(k + lag, n - 1)
        np.testing.assert_allclose(
            fl[k], m6.rts(xf[: end + 1], Pf[: end + 1], F, Q, covariance=False)[0][k], atol=1e-12
        )


def test_fixed_lag_between_the_filter_and_the_smoother():
    xf, Pf, F, Q, mean, _ = _linear_problem()
    n = len(xf)
    np.testing.assert_array_equal(m6.fixed_lag(xf, Pf, F, Q, 0), xf)
    np.testing.assert_allclose(m6.fixed_lag(xf, Pf, F, Q, n), mean, atol=1e-9)
    lag = 7
    fl = m6.fixed_lag(xf, Pf, F, Q, lag)
    for k in (0, 10, n - lag - 1, n - 3):  # x̂(k | k + lag): the RTS pass of that window
        end = min(k + lag, n - 1)
        xs, _ = m6.rts(xf[: end + 1], Pf[: end + 1], F, Q, covariance=False)
        np.testing.assert_allclose(fl[k], xs[k], atol=1e-12)
    # a re-initialised sample is not smoothed across
    broken = np.zeros(n, bool)
    broken[20] = True
    xs, _ = m6.rts(xf, Pf, F, Q, broken)
    np.testing.assert_allclose(xs[:20], m6.rts(xf[:20], Pf[:20], F, Q)[0], atol=1e-12)
    np.testing.assert_allclose(xs[20:], m6.rts(xf[20:], Pf[20:], F, Q)[0], atol=1e-12)
    fl = m6.fixed_lag(xf, Pf, F, Q, lag, broken)
    for k in (10, 15, 19, 20, 30):
        end = min(k + lag, n - 1)
        xs, _ = m6.rts(xf[: end + 1], Pf[: end + 1], F, Q, broken[: end + 1], covariance=False)
        np.testing.assert_allclose(fl[k], xs[k], atol=1e-12)


def test_backward_passes_check_their_input():
    xf, Pf, F, Q, _, _ = _linear_problem(n=10)
    with pytest.raises(ConfigurationError, match=r"rts: P must be \(10, 3, 3\)"):
        m6.rts(xf, Pf[:-1], F, Q)
    with pytest.raises(ConfigurationError, match="fixed_lag: broken"):
        m6.fixed_lag(xf, Pf, F, Q, 3, np.zeros(9, bool))
    with pytest.raises(ConfigurationError, match="lag"):
        m6.fixed_lag(xf, Pf, F, Q, 2.5)
    # a process noise that makes P⁻ indefinite: a clear error, no NaN
    with pytest.raises(ConfigurationError, match=r"sample \d+ .*not positive definite"):
        m6.rts(xf, Pf, F, -10.0 * np.eye(3))
    with pytest.raises(ConfigurationError, match="not positive definite"):
        m6.fixed_lag(xf, Pf, F, -10.0 * np.eye(3), 4)


# ---------------------------------------------------------------------------- on the twin
def _twin(name: str, seed: int = 0):
    cfg = profile(name, seed=seed)
    return twin_dataset(cfg.replace(motion=dataclasses.replace(cfg.motion, runs=RUNS)))


@pytest.fixture(scope="module")
def realistic():
    return _twin("realistic", seed=0)


@pytest.fixture(scope="module")
def realistic_result(realistic):
    return reproduce(realistic, ["m4", "m6"], preset="paper", progress=False)


def _arm_with_camera(result, run="L_EF"):
    """The pipeline's own input of one run (calibration, units, camera) for method 4."""
    from imututorial.calibration import arm_input
    from imututorial.calibration.camera import with_camera
    from imututorial.pipelines.reproduce import _Cameras

    ds = result.dataset
    cal = result.calibrations[run]
    arm = arm_input(ds.analysis, run, cal, segments=tuple(cal.units))
    cams = _Cameras.of(ds)
    assert cams is not None, "the realistic twin has a head camera"
    return with_camera(arm, cams.for_run(ds, run, "L"))


@pytest.mark.parametrize("engine", m6.ENGINES)
def test_forward_pass_is_method_4(realistic_result, engine):
    """Method 4's own setup and loop (each engine): the same states, covariances,
    diagnostics and final state as ``m4.track`` with that engine, bit for bit."""
    arm = _arm_with_camera(realistic_result)
    t4 = m4.track(arm, m4.Params.paper(), engine=engine)
    fw = m6.forward_pass(arm, m4.Params.paper(), engine=engine)
    assert np.isfinite(t4.diagnostics["camera_innovation_px"]).any()  # the camera is used
    np.testing.assert_array_equal(fw.x[:, 0::3], t4.joint_angles)
    np.testing.assert_array_equal(np.diagonal(fw.P, axis1=1, axis2=2), t4.diagnostics["P_diag"])
    for key, value in fw.diagnostics.items():
        np.testing.assert_array_equal(value, t4.diagnostics[key], key)
    np.testing.assert_array_equal(fw.state.x, t4.final_state.x)
    np.testing.assert_array_equal(fw.state.P, t4.final_state.P)
    np.testing.assert_array_equal(fw.R_WT, t4.diagnostics["R_W_trunk"])
    lag0 = m6.track(arm, m6.Params.sliding(lag_s=0.0), engine=engine)
    np.testing.assert_array_equal(lag0.wrist_mm, t4.wrist_mm)
    np.testing.assert_array_equal(lag0.q_forearm, t4.q_forearm)
    if engine == m6.ENGINES[0]:  # the pipeline runs the default engine
        off = realistic_result.trajectories[("m6", "L_EF")]
        np.testing.assert_array_equal(off.diagnostics["filtered_wrist_mm"], t4.wrist_mm)


def test_engines_give_the_same_diagnostics_and_state(realistic_result):
    """Both engines (method 4's, for the forward pass) on the sliding smoother with the
    camera: every diagnostic and the state agree to rounding, and check the input alike."""
    arm = _arm_with_camera(realistic_result, "L_SF").select(slice(0, 400))
    params = m6.Params.sliding(lag_s=0.3)
    a, b = (m6.track(arm, params, engine=e) for e in m6.ENGINES)
    assert set(a.diagnostics) == set(b.diagnostics)
    for key, value in a.diagnostics.items():
        np.testing.assert_allclose(b.diagnostics[key], value, rtol=1e-7, atol=1e-9, err_msg=key)
    sa, sb = a.final_state, b.final_state
    for name in ("x_post", "P_post", "broken", "R_WT"):
        np.testing.assert_allclose(getattr(sb, name), getattr(sa, name), rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(sb.filter.P, sa.filter.P, rtol=1e-7, atol=1e-12)
    segs = {k: v for k, v in arm.segments.items() if k != "forearm"}
    for engine in m6.ENGINES:
        with pytest.raises(ConfigurationError, match="forearm"):
            m6.track(dataclasses.replace(arm, segments=segs), params, engine=engine)
    with pytest.raises(ConfigurationError, match="engine"):
        m6.track(arm, params, engine="numba")
    with pytest.raises(ConfigurationError, match="engine"):
        m6.forward_pass(arm, m4.Params(), engine="numba")


def test_noise_free_twin_with_the_true_geometry():
    ds = _twin("noise-free")
    truth = truth_errors(reproduce(ds, ["m4", "m6"], preset="oracle", progress=False))
    E = truth.set_index(["method", "run"]).E_mm
    print(E.round(2).to_dict())
    for run in RUNS:
        assert E[("6", run)] < 5.0, run


def test_smoother_not_worse_than_its_filter_on_a_realistic_run(realistic_result):
    E = truth_errors(realistic_result).set_index(["method", "run"]).E_mm
    print(E.round(2).to_dict())
    for run in RUNS:  # not worse: within 1 % (measured 4.27 vs 4.26 mm on L_EF, the rest lower)
        assert E[("6", run)] <= 1.01 * E[("4", run)], run
    # and the smoothed covariance is below the filtered one, every joint angle, every sample
    traj = realistic_result.trajectories[("m6", "L_SF")]
    fw_var = m6.forward_pass(_arm_with_camera(realistic_result, "L_SF"), m4.Params()).P
    fw_var = np.diagonal(fw_var, axis1=1, axis2=2)
    assert (traj.diagnostics["P_diag"][:, 0::3] <= fw_var[:, 0::3] + 1e-15).all()


def test_sliding_split_run_with_the_camera(realistic_result):
    arm = _arm_with_camera(realistic_result, "L_SF")
    n = 600
    arm = arm.select(slice(0, n))
    params = m6.Params.sliding(lag_s=0.3)
    lag = round(0.3 / arm.dt)
    whole = m6.track(arm, params)
    # outputs at k use the samples up to k + L only
    changed = arm.select(slice(0, 400))
    part = m6.track(changed, params)
    np.testing.assert_allclose(part.wrist_mm[: 400 - lag], whole.wrist_mm[: 400 - lag], atol=1e-9)
    assert np.abs(part.wrist_mm[400 - lag :] - whole.wrist_mm[400 - lag : 400]).max() > 1e-6
    assert part.diagnostics["provisional"].sum() == lag
    # three pieces, each continued from the last one's state
    pieces, state = [], None
    bounds = ((0, 250), (250, 270), (270, n))  # the middle piece is shorter than the lag
    for a, b in bounds:
        t = m6.track(arm.select(slice(a, b)), params, state)
        pieces.append(t)
        state = t.final_state
    out = np.full((n, 3), np.nan)
    for i, ((a, b), t) in enumerate(zip(bounds, pieces, strict=True)):
        out[a:b] = t.wrist_mm
        if i:
            rev = t.diagnostics["revised_wrist_mm"]
            out[a - len(rev) : a] = rev  # the previous pieces' provisional outputs, final
    np.testing.assert_allclose(out, whole.wrist_mm, atol=1e-9)
    np.testing.assert_allclose(pieces[-1].joint_angles, whole.joint_angles[270:], atol=1e-12)


def test_offline_refuses_a_state(realistic_result):
    arm = _arm_with_camera(realistic_result).select(slice(0, 200))
    donor = m6.track(arm, m6.Params.sliding()).final_state
    off = m6.track(arm, m6.Params.offline())
    assert off.final_state is None
    with pytest.raises(ConfigurationError, match="causal"):
        m6.track(arm, m6.Params.offline(), donor)
    with pytest.raises(ConfigurationError, match=r"m6_smoother\.State"):
        m6.track(arm, m6.Params.sliding(), donor.filter)  # method 4's state, not method 6's


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"mode": "batch"}, "mode"),
        ({"lag_s": -0.1}, "lag_s"),
        ({"lag_s": float("nan")}, "lag_s"),
        ({"filter": m6.Params()}, "filter"),
    ],
)
def test_bad_params(changes, match):
    with pytest.raises(ConfigurationError, match=match):
        m6.Params(**changes)


# ---------------------------------------------------------------------------- one unit
def test_single_unit_smoother_cancels_the_lag_of_a_gyro_bias():
    """A unit turning about the vertical at 30°/s with a gyro bias of 0.5°/s: the forward
    complementary filter settles a heading error of about b·τ behind; the backward pass, on
    the reversed recording, one of the opposite sign; their fusion cancels it."""
    from imututorial.arm import SegmentSignals
    from imututorial.methods import m3_complementary as m3
    from imututorial.rotations import quaternion as quat

    dt, n = 0.01, 6000
    rate, bias = np.radians(30.0), np.radians(0.5)
    t = np.arange(n) * dt
    q_true = np.column_stack([np.cos(rate * t / 2), 0 * t, 0 * t, np.sin(rate * t / 2)])
    g_ref, m_ref = np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.4, -0.9])
    R_bw = np.swapaxes(quat.matrix_from_quat(q_true), 1, 2)  # world → body
    acc = R_bw @ (9.81 * g_ref)
    mag = R_bw @ (40.0 * m_ref)
    gyr = np.tile([0.0, 0.0, rate + bias], (n, 1))
    sig = SegmentSignals(acc, gyr, mag)
    p = dataclasses.replace(m3.Params.robust("pure"), tau=2.0, rest_bias=False)

    def heading_error(q):
        d = quat.multiply(q, quat.conjugate(q_true))
        return np.degrees(2 * np.arctan2(d[:, 3], d[:, 0]))

    mid = slice(n // 4, 3 * n // 4)
    fwd = heading_error(m3.orientation(sig, g_ref, m_ref, p, dt=dt).q)[mid]
    both = heading_error(m6.orientation(sig, g_ref, m_ref, p, dt=dt))[mid]
    print(f"heading error forward {np.abs(fwd).mean():.3f}°, fused {np.abs(both).mean():.3f}°")
    assert np.abs(fwd).mean() > 0.5  # b·τ = 1°
    assert np.abs(both).mean() < 0.1 * np.abs(fwd).mean()
    # 6D: the backward pass is turned onto the forward one's heading
    sig6 = SegmentSignals(acc, gyr, np.zeros_like(mag))
    q6 = m6.orientation(sig6, g_ref, None, dataclasses.replace(p, magnetometer=False), dt=dt)
    assert np.isfinite(q6).all()
    np.testing.assert_allclose(np.linalg.norm(q6, axis=1), 1.0, atol=1e-12)
