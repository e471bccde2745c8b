"""6D, decoupled 9D and speed for the per-segment methods 1-3; the aiding and resampling helpers.

Synthetic exact signals (:func:`spin`): a unit whose body rate follows smooth sinusoids with
peaks of ``peak`` rad/s, integrated on a 50× finer grid, gravity and a field of dip 63° seen in
its frame. No noise: every error is the method's own.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from imututorial.errors import ConfigurationError
from imututorial.io import signals
from imututorial.methods import aiding
from imututorial.methods import m1_kf_quest as m1
from imututorial.methods import m2_quat_ekf as m2
from imututorial.methods import m3_complementary as m3
from imututorial.methods.base import SegmentSignals
from imututorial.pipelines.broad import orientation_errors
from imututorial.rotations import quaternion as quat

UP = np.array([0.0, 0.0, 9.81])
FIELD = np.array([0.0, 20.0, -40.0])  # µT, north = +y, dip 63.4°
UP_UNIT = (0.0, 0.0, 1.0)
OFFSET = np.array([30.0, -5.0, 20.0])  # µT, a disturbance


def _rate(t: np.ndarray, peak: float) -> np.ndarray:
    return np.stack(
        [
            peak * np.sin(2 * np.pi * 0.5 * t),
            0.5 * peak * np.cos(2 * np.pi * 0.3 * t),
            0.3 * peak * np.sin(2 * np.pi * 0.7 * t + 1.0),
        ],
        axis=-1,
    )


def spin(rate_hz: float = 40.0, seconds: float = 10.0, peak: float = 18.0, fine: int = 50):
    """(q_true (n, 4), SegmentSignals, dt): exact signals of a fast-spinning unit."""
    dt = 1.0 / rate_hz
    n = round(seconds * rate_hz)
    t = np.arange(n) * dt
    tf = (np.arange(n * fine) + 0.5) * dt / fine
    steps = quat.exp(_rate(tf, peak) * dt / fine)
    q = np.empty((n, 4))
    qc = np.array([1.0, 0.0, 0.0, 0.0])
    for i in range(n):
        q[i] = qc
        for k in range(fine):
            qc = quat.multiply(qc, steps[i * fine + k])
    qc_inv = quat.conjugate(q)
    acc = quat.rotate(qc_inv, np.tile(UP, (n, 1)))
    mag = quat.rotate(qc_inv, np.tile(FIELD, (n, 1)))
    return q, SegmentSignals(acc, _rate(t, peak), mag), dt


@pytest.fixture(scope="module")
def fast():
    return spin()


def _run(
    method: str, params, sig: SegmentSignals, dt: float, m_ref=FIELD, engine=None
) -> np.ndarray:
    kw = {} if engine is None else {"engine": engine}
    if method == "m1":
        cov = 1e-4 * np.eye(3)
        q, _, _ = m1.orientation(sig, UP, m_ref, params, cov_acc=cov, cov_mag=cov, dt=dt, **kw)
    elif method == "m2":
        p = dataclasses.replace(params, quest_reference="world")
        q, _, _ = m2.orientation(sig, UP, m_ref, p, cov_gyro=1e-6 * np.eye(3), dt=dt, **kw)
    else:
        q = m3.orientation(sig, UP, m_ref, params, dt=dt).q
    return q


ROBUST = {"m1": m1.Params.robust(), "m2": m2.Params.robust(), "m3": m3.Params.robust("pure")}
#: (method, engine) of the tests at speed and with disturbances: every engine of methods 1, 2
#: (None: the method's default)
METHOD_ENGINES = [
    *((m, e) for m, mod in (("m1", m1), ("m2", m2)) for e in mod.ENGINES),
    ("m3", None),
]


# ------------------------------------------------------------------------- the helpers


def test_aided_attitude_inclination_exact_heading_from_field():
    rng = np.random.default_rng(1)
    up, north = aiding.horizontal_reference(UP, FIELD)
    assert north == pytest.approx((0.0, 1.0, 0.0))
    for q_true, q_pred in zip(quat.random(20, rng), quat.random(20, rng), strict=True):
        acc = quat.rotate(quat.conjugate(q_true), UP)
        mag = quat.rotate(quat.conjugate(q_true), FIELD)
        tilt = np.array(aiding.aided_attitude(tuple(q_pred), tuple(acc), None, up, north))
        # the inclination is exact, the heading that of the prediction
        np.testing.assert_allclose(quat.rotate(tilt, acc / 9.81), UP_UNIT, atol=1e-12)
        # with the field: the true attitude (TRIAD, gravity first), whatever the prediction
        full = np.array(aiding.aided_attitude(tuple(q_pred), tuple(acc), tuple(mag), up, north))
        assert quat.angle_between(full, q_true) < 1e-9
        fast_copy = aiding.triad_gravity_first(acc[None], mag[None], up, north)[0]
        assert quat.angle_between(fast_copy, full) < 1e-9
        # a disturbed field turns the heading only: inclination unchanged
        bad = np.array(
            aiding.aided_attitude(tuple(q_pred), tuple(acc), tuple(mag + OFFSET), up, north)
        )
        _, _, inc = orientation_errors(bad[None], q_true[None])
        assert inc[0] < 1e-6  # rad (arccos near 1)


def test_aided_attitude_partial_gain_is_per_angle():
    up, north = aiding.horizontal_reference(UP, FIELD)
    q_pred = quat.exp(np.array([0.2, 0.0, 1.0]))  # 11° tilt, 57° heading off
    acc, mag = (0.0, 0.0, 9.81), tuple(FIELD)
    half = np.array(aiding.aided_attitude(tuple(q_pred), acc, mag, up, north, 0.5))
    full = np.array(aiding.aided_attitude(tuple(q_pred), acc, mag, up, north, 1.0))
    assert quat.angle_between(full, quat.identity()) < 1e-12
    tilt = math.degrees(math.acos(quat.rotate(half, [0.0, 0.0, 1.0])[2]))
    tilt0 = math.degrees(math.acos(quat.rotate(q_pred, [0.0, 0.0, 1.0])[2]))
    assert tilt == pytest.approx(tilt0 / 2, rel=1e-6)


def test_mag_gate_norm_dip_and_timeout():
    gate = aiding.MagGate(0.1, math.radians(10.0), timeout=1.0, dt=0.1)
    up = UP_UNIT
    assert gate.accept(tuple(FIELD), up)  # the first sample is the reference
    assert gate.accept(tuple(1.05 * FIELD), up)  # 5 % stronger
    assert not gate.accept(tuple(1.2 * FIELD), up)  # 20 % stronger
    dip15 = np.array([0.0, 20.0, -40.0 * 1.9])
    dip15 *= np.linalg.norm(FIELD) / np.linalg.norm(dip15)  # same norm, dip 75°
    assert not gate.accept(tuple(dip15), up)
    assert not gate.accept((0.0, 0.0, 0.0), up)  # never a zero field
    assert gate.state.norm_ref == pytest.approx(np.linalg.norm(FIELD))
    # rejected for more than 1 s without interruption: the new field becomes the reference
    results = [gate.accept(tuple(1.5 * FIELD), up) for _ in range(12)]
    assert not any(results[:8]) and results[-1]
    assert gate.state.norm_ref == pytest.approx(1.5 * np.linalg.norm(FIELD))
    with pytest.raises(ConfigurationError, match="norm_tol"):
        aiding.MagGate(0.0, 0.1, 1.0, 0.1)


def test_resample_signal_keeps_the_band_and_removes_aliases():
    rate, new = 2000.0 / 7.0, 40.0
    t = np.arange(2857) / rate
    low = np.sin(2 * np.pi * 3.0 * t)  # 3 Hz: kept
    high = np.sin(2 * np.pi * 37.0 * t)  # 37 Hz: above the new Nyquist (20 Hz), would alias
    out = signals.resample_signal(np.stack([low, high], axis=1), rate, new)
    _, t_new = signals.new_times(t.size, rate, new)
    assert out.shape == (t_new.size, 2) and t_new[1] == pytest.approx(1 / 40)
    inner = slice(20, -20)  # away from the filter's edges
    np.testing.assert_allclose(out[inner, 0], np.sin(2 * np.pi * 3.0 * t_new)[inner], atol=0.02)
    assert np.abs(out[inner, 1]).max() < 0.01
    naive = high[np.rint(t_new * rate).astype(int)]  # plain decimation aliases to 3 Hz
    assert np.abs(naive).max() > 0.5
    with pytest.raises(ConfigurationError, match="NaN"):
        signals.resample_signal(np.full((10, 1), np.nan), rate, new)


def test_resample_quaternions_slerp_and_nan():
    rate, new = 100.0, 30.0
    t = np.arange(300) / rate
    w = np.array([0.3, -0.5, 1.1])
    q = quat.exp(t[:, None] * w)
    q[::7] *= -1.0  # sign does not matter
    q[150] = np.nan
    out = signals.resample_quaternions(q, rate, new)
    _, t_new = signals.new_times(t.size, rate, new)
    expected = quat.exp(t_new[:, None] * w)
    ok = np.isfinite(out).all(axis=1)
    assert quat.angle_between(out[ok], expected[ok]).max() < 1e-9
    assert (~ok).sum() == 1 and abs(t_new[~ok][0] - 1.5) < 1 / rate
    mask = signals.resample_mask(t > 1.0, rate, new)
    nearest = np.rint(t_new * rate).astype(int)
    assert mask.tolist() == (t[nearest] > 1.0).tolist()


# ------------------------------------------------------------------------- at speed


@pytest.mark.parametrize(("method", "engine"), METHOD_ENGINES)
@pytest.mark.parametrize("six_d", [False, True], ids=["9D", "6D"])
def test_bounded_at_18_rad_s_and_40_hz(fast, method, engine, six_d):
    """Peaks of 18 rad/s at 40 Hz (0.45 rad per sample): the robust presets stay bounded.

    Measured (max total error over the 10 s, 9D / max inclination 6D): m1 0.21 / 0.11°, m2
    5.6 / 4.0°, m3 1.5 / 1.2° (m2 and m3 low-pass the acceleration over 3 s, which slows
    their inclination correction: without it m2 2.3 / 0.7°).
    """
    q_true, sig, dt = fast
    p = dataclasses.replace(ROBUST[method], magnetometer=not six_d)
    q = _run(method, p, sig, dt, engine=engine)
    assert np.isfinite(q).all()
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-9)
    total, _, inc = orientation_errors(q, q_true)
    worst = np.degrees(inc if six_d else total).max()
    assert worst < 8.0, worst


@pytest.mark.parametrize("engine", m2.ENGINES)
def test_m2_why_it_falls_behind_at_speed(fast, engine):
    """Method 2 at 18 rad/s and 40 Hz with exact QUEST measurements (paper preset, continuity
    off): its prediction turns q with the posterior rate of the previous sample held over the
    step (a zero-order hold) and propagates the covariance without the ∂q/∂ω terms, so the
    gyro sample that arrives cannot correct the quaternion it should have turned. Measured
    max error: paper 17.9°, exact rotation alone 18.1°, + full Jacobian 9.1°, midpoint rate
    alone 8.1°, all three (``Params.robust``'s transition) 0.78°."""
    q_true, sig, dt = fast
    paper = dataclasses.replace(m2.Params.paper(), continuity=False)

    def worst(**kw):
        q = _run("m2", dataclasses.replace(paper, **kw), sig, dt, engine=engine)
        return np.degrees(quat.angle_between(q, q_true)).max()

    e_paper = worst()
    e_fixed = worst(transition_form="exact", jacobian="full", rate_integration="midpoint")
    assert e_paper > 10.0 and e_fixed < 0.1 * e_paper
    assert worst(rate_integration="midpoint") > 5.0 * e_fixed  # each part matters
    assert worst(transition_form="exact", jacobian="full") > 5.0 * e_fixed
    # the first-order matrix is not a rotation; the exact one is
    x = np.array([15.0, 5.0, -3.0, 1.0, 0.0, 0.0, 0.0])
    xn, _ = m2.transition(x, 1 / 40, paper)
    assert np.linalg.norm(xn[3:]) > 1.0 + 1e-3
    xn, F = m2.transition(x, 1 / 40, dataclasses.replace(paper, transition_form="exact"))
    assert np.linalg.norm(xn[3:]) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(F[3:, 3:] @ F[3:, 3:].T, np.eye(4), atol=1e-12)
    with pytest.raises(ConfigurationError, match="gyro_next"):
        m2.transition(x, 1 / 40, dataclasses.replace(paper, rate_integration="midpoint"))


# ------------------------------------------------------------------------- 6D and disturbances


@pytest.mark.parametrize(("method", "engine"), METHOD_ENGINES)
def test_6d_without_magnetometer(fast, method, engine):
    """``mag=None``, a zero field, or ``magnetometer=False``: no exception, same 6D run."""
    q_true, sig, dt = fast
    p = ROBUST[method]
    e = {"engine": engine}
    runs = [
        _run(method, p, SegmentSignals(sig.acc, sig.gyro, None), dt, m_ref=None, engine=engine),
        _run(method, p, SegmentSignals(sig.acc, sig.gyro, np.zeros_like(sig.acc)), dt, **e),
        _run(method, dataclasses.replace(p, magnetometer=False), sig, dt, m_ref=None, **e),
    ]
    _, _, inc = orientation_errors(runs[0], q_true)
    for q in runs[1:]:  # the heading's stand-in north may differ, the inclination may not
        np.testing.assert_allclose(orientation_errors(q, q_true)[2], inc, atol=1e-7)
    assert np.degrees(inc).max() < 12.0
    # the paper presets too (zero field samples are treated as missing)
    paper = {"m1": m1.Params.paper(), "m2": m2.Params.paper(), "m3": m3.Params.paper("pure")}
    q = _run(method, paper[method], SegmentSignals(sig.acc, sig.gyro, None), dt, m_ref=None, **e)
    assert np.isfinite(q).all()


def _disturbed(sig: SegmentSignals, rate_hz: float) -> SegmentSignals:
    """Iron near the unit from 3 s to 6 s: the field 40 % stronger and turned by 30°."""
    n = sig.n_samples
    t = np.arange(n) / rate_hz
    mag = sig.mag.copy()
    on = (t > 3.0) & (t < 6.0)
    mag[on] = 1.4 * quat.rotate(quat.exp(np.array([math.radians(30.0), 0.0, 0.0])), mag[on])
    return SegmentSignals(sig.acc, sig.gyro, mag)


@pytest.fixture(scope="module")
def slow():
    return spin(rate_hz=100.0, seconds=9.0, peak=2.0, fine=10)


@pytest.mark.parametrize(("method", "engine"), METHOD_ENGINES)
def test_disturbed_field_cannot_tilt_the_inclination(slow, method, engine):
    """Decoupled 9D with rejection: the inclination is the 6D one (m1, m3 exactly; m2's two
    updates share one covariance, so nearly) and the disturbance is rejected; the paper's
    QUEST fusion tilts under the same field."""
    q_true, sig, dt = slow
    bad = _disturbed(sig, 1 / dt)
    p = ROBUST[method]
    q9 = _run(method, p, bad, dt, engine=engine)
    q6 = _run(
        method, dataclasses.replace(p, magnetometer=False), bad, dt, m_ref=None, engine=engine
    )
    _, _, inc9 = orientation_errors(q9, q_true)
    _, _, inc6 = orientation_errors(q6, q_true)
    if method == "m2":
        assert np.degrees(np.abs(inc9 - inc6)).max() < 0.5
    else:
        np.testing.assert_allclose(inc9, inc6, atol=1e-7)  # rad (arccos near 1)
    total9, _, _ = orientation_errors(q9, q_true)
    assert np.degrees(total9).max() < 3.0  # the heading survives the 3 s disturbance
    paper = {"m1": m1.Params.paper(), "m2": m2.Params.paper(), "m3": m3.Params.paper("pure")}
    p_quest = dataclasses.replace(paper[method], continuity=False) if method != "m3" else None
    q_paper = _run(method, p_quest or paper[method], bad, dt, engine=engine)
    _, _, inc_paper = orientation_errors(q_paper, q_true)
    assert np.degrees(inc_paper).max() > 3.0 * max(np.degrees(inc9).max(), 0.3)


@pytest.mark.parametrize(("method", "engine"), METHOD_ENGINES)
def test_robust_split_run_equals_one_run(slow, method, engine):
    """The robust presets carry their gate in the state: two halves = one run."""
    _, sig, dt = slow
    bad = _disturbed(sig, 1 / dt)
    p = ROBUST[method]
    half = bad.n_samples // 2 + 37
    a, b = bad.select(slice(0, half)), bad.select(slice(half, None))
    cov = 1e-4 * np.eye(3)
    if method == "m1":
        kw = dict(cov_acc=cov, cov_mag=cov, dt=dt, engine=engine)
        q, _, _ = m1.orientation(bad, UP, FIELD, p, **kw)
        q1, st, _ = m1.orientation(a, UP, FIELD, p, **kw)
        q2, _, _ = m1.orientation(b, UP, FIELD, p, state=st, **kw)
    elif method == "m2":
        p = dataclasses.replace(p, quest_reference="world")
        kw = dict(cov_gyro=1e-6 * np.eye(3), dt=dt, engine=engine)
        q, _, _ = m2.orientation(bad, UP, FIELD, p, **kw)
        q1, st, _ = m2.orientation(a, UP, FIELD, p, **kw)
        q2, _, _ = m2.orientation(b, UP, FIELD, p, state=st, **kw)
    else:
        q = m3.orientation(bad, UP, FIELD, p, dt=dt).q
        e1 = m3.orientation(a, UP, FIELD, p, dt=dt)
        q1, q2 = e1.q, m3.orientation(b, UP, FIELD, p, dt=dt, state=e1.state).q
        assert e1.state.gate is not None
    np.testing.assert_allclose(np.concatenate([q1, q2]), q, atol=1e-10)


# ------------------------------------------------------------------------- physical units


@pytest.mark.parametrize(("method", "engine"), METHOD_ENGINES)
def test_one_parameter_set_serves_every_rate(method, engine):
    """The same Params at 40, 100 and 285.7 Hz: the settling after a start 20° off is the same
    in seconds (the per-sample values are derived from densities and time constants)."""
    errs = {}
    for rate in (40.0, 100.0, 2000.0 / 7.0):
        q_true, sig, dt = spin(rate_hz=rate, seconds=8.0, peak=0.5, fine=4)
        p = {"m1": m1.Params.paper(), "m2": m2.Params.paper(), "m3": m3.Params.paper("pure")}[
            method
        ]
        p = dataclasses.replace(p, **({} if method == "m3" else {"continuity": False}))
        if method == "m1":  # noise-free signals: the datasheet floor would set R, and the
            # authors' process noise Kproc is per sample, so the two do not scale together
            p = dataclasses.replace(p, acc_noise_floor=None, mag_noise_floor=None)
        # start 20° off: a wrong first sample, then the true signals
        acc, gyro, mag = sig.acc.copy(), sig.gyro.copy(), sig.mag.copy()
        off = quat.exp(np.array([0.0, 0.0, math.radians(20.0)]))
        acc[0] = quat.rotate(off, acc[0])
        mag[0] = quat.rotate(off, mag[0])
        q = _run(method, p, SegmentSignals(acc, gyro, mag), dt, engine=engine)
        err = np.degrees(quat.angle_between(q, q_true))
        t = np.arange(err.size) * dt
        errs[rate] = np.interp([0.25, 0.5, 1.0, 2.0], t, err)
    ref = errs[2000.0 / 7.0]
    for rate in (40.0, 100.0):
        np.testing.assert_allclose(errs[rate], ref, rtol=0.35, atol=0.3)


def test_m3_rest_bias_removes_the_tilt_of_a_gyro_bias():
    """At rest with a gyro bias of 1.1°/s on x: without the estimate the inclination keeps a
    steady error (measured 1.15°); the rest detector estimates the bias and removes it."""
    rate, n = 100.0, 3000
    bias = np.array([0.02, 0.0, 0.0])
    acc = np.tile(UP, (n, 1))
    sig = SegmentSignals(acc, np.tile(bias, (n, 1)), np.tile(FIELD, (n, 1)))
    q_true = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    p = dataclasses.replace(m3.Params.robust("pure"), magnetometer=False)
    errs = {}
    for on in (False, True):
        est = m3.orientation(sig, UP, None, dataclasses.replace(p, rest_bias=on), dt=1 / rate)
        errs[on] = np.degrees(orientation_errors(est.q, q_true)[2][-500:]).mean()
        if on:
            np.testing.assert_allclose(est.state.rest[7:], bias, atol=1e-6)
    assert errs[False] > 0.5, errs  # measured 1.15°
    assert errs[True] < 0.2 * errs[False]
