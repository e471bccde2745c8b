"""Checks for the exercises of the survey's concept chapters.

Chapters: *Kinematics and constraints*, *Sensor fusion*, *Common issues* and *Assessing a
tracking method*. Every expected value is computed here with the package (or with SciPy /
filterpy where the chapter uses them), never typed in.
"""

from __future__ import annotations

import functools

import numpy as np

from imututorial import twin
from imututorial.calibration import fit_ellipsoid
from imututorial.conventions import DT
from imututorial.evaluation.alignment import align
from imututorial.evaluation.metrics import evaluate
from imututorial.exercises.base import Answers, Feedback, Wrong, close, how_far, register
from imututorial.exercises.base import number as _number
from imututorial.io.recording import IMU_COLUMNS
from imututorial.rotations import quaternion
from imututorial.twin import Anthropometry
from imututorial.twin.sensors import mounts

__all__ = [
    "check_alignment_absorbs",
    "check_calibration_wrist_error",
    "check_cluster_offset",
    "check_dh_wrist",
    "check_gimbal_lock_pair",
    "check_gyro_drift",
    "check_hard_iron_offset",
    "check_kf_steady_gain",
    "check_lag_error",
    "check_scaled_indices",
    "check_slerp_midpoint",
    "check_unscented_mean",
    "exercise_trajectory",
]


def _vector(answer, n: int, what: str) -> np.ndarray | Feedback:
    try:
        a = np.asarray(answer, dtype=float)
    except (TypeError, ValueError):
        return Feedback(False, f"{what}: expected {n} numbers, got {answer!r}")
    if a.shape != (n,):
        return Feedback(False, f"{what}: expected {n} numbers, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        return Feedback(False, f"{what}: the answer contains NaN or Inf")
    return a


def exercise_trajectory(n: int = 400) -> np.ndarray:
    """A smooth wrist-like trajectory (n, 3) in mm that starts at the origin.

    Used by the exercises of the assessment chapter (the same every time).
    """
    t = np.linspace(0.0, 4.0 * np.pi, n)
    return np.column_stack([250.0 * np.sin(t), 100.0 * (1.0 - np.cos(t)), 150.0 * np.sin(t / 2.0)])


# ---------------------------------------------------------------- kinematics and constraints
def _gimbal_lock_answers():
    a = np.array([30.0, -90.0, 10.0])
    # at a pitch of −90° only yaw + roll matters: move 20° from one to the other
    b, kept_difference = a + np.array([20.0, 0.0, -20.0]), a + np.array([20.0, 0.0, 20.0])
    return Answers(
        right=(a, b),
        wrong={
            "the same triple": Wrong("the same", (a, a.copy())),
            "yaw − roll kept": Wrong("apart", (a, kept_difference)),
            "other pitch": Wrong("pitch", (a, b + np.array([0.0, 90.0, 0.0]))),
            "radians": Wrong("pitch", (np.radians(a), np.radians(b))),
        },
    )


@register(answers=_gimbal_lock_answers)
def check_gimbal_lock_pair(triple_a, triple_b, pitch_deg: float = -90.0) -> Feedback:
    """Kinematics, exercise 1: two different ZYX triples (deg) at the given pitch, same rotation."""
    from scipy.spatial.transform import Rotation

    a = _vector(triple_a, 3, "triple_a")
    if isinstance(a, Feedback):
        return a
    b = _vector(triple_b, 3, "triple_b")
    if isinstance(b, Feedback):
        return b
    for name, t in (("triple_a", a), ("triple_b", b)):
        if abs(t[1] - pitch_deg) > 1e-6:
            return Feedback(
                False,
                f"{name} has a pitch (second angle) of {t[1]:g}°, not {pitch_deg:g}°",
            )
    d = (a - b + 180.0) % 360.0 - 180.0
    if np.all(np.abs(d) < 1e-6):
        return Feedback(False, "the two triples are the same: give two different ones")
    qa = Rotation.from_euler("ZYX", a, degrees=True).as_quat(scalar_first=True)
    qb = Rotation.from_euler("ZYX", b, degrees=True).as_quat(scalar_first=True)
    gap = float(np.degrees(quaternion.angle_between(qa, qb)))
    if gap > 1e-6:
        combo = "yaw + roll" if pitch_deg < 0 else "yaw − roll"
        return Feedback(
            False,
            f"these rotations are {gap:.3g}° apart. At a pitch of {pitch_deg:g}° only "
            f"{combo} matters: keep it equal in both triples",
        )
    return Feedback(True, "Right: different angles, one rotation (the gimbal lock).")


def _slerp_ends() -> tuple[np.ndarray, np.ndarray]:
    return quaternion.identity(), -quaternion.exp(np.radians([120.0, 0.0, 0.0]))


def _slerp_answers():
    p, end = _slerp_ends()
    mid = quaternion.slerp(p, end, 0.5)
    return Answers(
        right=(mid,),
        wrong={
            "the long way": Wrong("long way", (quaternion.normalize(p + end),)),
            "not normalised": Wrong("unit norm", (2.0 * mid,)),
            "the identity": Wrong("rotates by", (p,)),
            "the end": Wrong("rotates by", (end,)),
            "a quarter": Wrong("rotates by", (quaternion.slerp(p, end, 0.25),)),
        },
        expected=(*mid, 60.0),
    )


@register(answers=_slerp_answers)
def check_slerp_midpoint(q_mid) -> Feedback:
    """Kinematics, exercise 2: the slerp midpoint between the identity and −q(120° about x)."""
    q = _vector(q_mid, 4, "q_mid")
    if isinstance(q, Feedback):
        return q
    if abs(np.linalg.norm(q) - 1.0) > 1e-3:
        return Feedback(
            False, f"a rotation quaternion has unit norm; yours has {np.linalg.norm(q):.4f}"
        )
    p, end = _slerp_ends()
    expected = quaternion.slerp(p, end, 0.5)
    naive = quaternion.normalize(p + end)
    if quaternion.angle_between(q, expected) < 1e-3:
        return Feedback(True, "Right: 60° about x; slerp takes the shorter arc whatever the sign.")
    if quaternion.angle_between(q, naive) < 1e-3:
        return Feedback(
            False,
            "that is the normalised average of p and the given q, which goes the long way "
            "round (to −120° about x) because the two quaternions have opposite signs; flip "
            "the sign of q first, or use quaternion.slerp",
        )
    angle = float(np.degrees(quaternion.angle_between(q, p)))
    return Feedback(
        False,
        f"your quaternion rotates by {angle:.1f}° from the identity: the midpoint turns half "
        "as far as the end, about the same axis, on the shorter arc",
    )


def _dh_expected_mm(shoulder_flexion_deg: float, elbow_flexion_deg: float) -> np.ndarray:
    body = twin.Body.standard()
    zero = np.zeros(1)
    angles = {d: (zero, zero, zero) for d in body.dofs}
    angles["L_shoulder_flexion"] = (np.radians([shoulder_flexion_deg]), zero, zero)
    angles["L_elbow_flexion"] = (np.radians([elbow_flexion_deg]), zero, zero)
    states = twin.forward(body, angles)
    wrist = states["L_forearm"].point((0.0, 0.0, -body.anthropometry.forearm))[0][0]
    shoulder = states["L_upper_arm"].p[0]
    return 1000.0 * states["L_clavicle"].R[0].T @ (wrist - shoulder)


def _dh_wrist_answers():
    w = _dh_expected_mm(90.0, 90.0)
    return Answers(
        right=(w,),
        wrong={
            "metres": Wrong("millimetres", (w / 1000.0,)),
            "sign": Wrong("frame", (-w,)),
            "elbow straight": Wrong("frame", (_dh_expected_mm(90.0, 0.0),)),
            "zero": Wrong("frame", (np.zeros(3),)),
        },
        expected=tuple(w),
    )


@register(answers=_dh_wrist_answers)
def check_dh_wrist(
    wrist_mm, shoulder_flexion_deg: float = 90.0, elbow_flexion_deg: float = 90.0
) -> Feedback:
    """Kinematics, exercise 3: the left wrist (mm, clavicle frame) for two joint angles."""
    w = _vector(wrist_mm, 3, "wrist_mm")
    if isinstance(w, Feedback):
        return w
    expected = _dh_expected_mm(shoulder_flexion_deg, elbow_flexion_deg)
    if np.allclose(w * 1000.0, expected, atol=1.0):
        return Feedback(False, "the direction is right but the unit is not: give millimetres")
    fb = close(w, expected, atol=1.0, what="the wrist position", unit=" mm")
    if fb.ok:
        return Feedback(True, f"Right: the wrist is at {np.round(expected, 1)} mm.")
    return Feedback(
        False,
        fb.message + " Remember the frame: x forward, y to the left, z up, from the shoulder.",
    )


# ---------------------------------------------------------------- sensor fusion
def _gyro_drift_deg(bias_rad_s: float = 0.006, duration_s: float = 60.0) -> float:
    n = round(duration_s / DT) + 1
    gyro = np.zeros((n, 3))
    gyro[:, 0] = bias_rad_s
    q = quaternion.integrate_sequence(quaternion.identity(), gyro, DT)
    return float(np.degrees(quaternion.angle_between(q[-1], q[0])))


def _gyro_drift_answers():
    e = _gyro_drift_deg()
    return Answers(
        right=(e,),
        wrong={
            "radians": Wrong("radians", (float(np.radians(e)),)),
            "zero": Wrong("drift", (0.0,)),
            "one minute in seconds": Wrong("drift", (_gyro_drift_deg(0.006, 1.0),)),
            "twice": Wrong("too high", (2 * e,)),
        },
        expected=(e,),
    )


@register(answers=_gyro_drift_answers)
def check_gyro_drift(angle_deg, bias_rad_s: float = 0.006, duration_s: float = 60.0) -> Feedback:
    """Sensor fusion, exercise 1: the orientation error of integrating a constant bias."""
    a = _number(angle_deg, "angle_deg")
    if isinstance(a, Feedback):
        return a
    expected = _gyro_drift_deg(bias_rad_s, duration_s)
    if abs(a - np.radians(expected)) < 1e-3:
        return Feedback(False, "that is the angle in radians: give degrees")
    fb = close(a, expected, atol=0.05, what="the drift", unit="°")
    if fb.ok:
        return Feedback(True, f"Right: {expected:.2f}°, bias × time, growing without bound.")
    return fb


def _steady_gain(q_deg: float = 0.5, r_deg: float = 5.0) -> float:
    from filterpy.kalman import KalmanFilter

    kf = KalmanFilter(dim_x=1, dim_z=1)
    kf.x, kf.P = np.zeros((1, 1)), np.array([[np.radians(r_deg) ** 2]])
    kf.F, kf.H = np.eye(1), np.eye(1)
    kf.Q, kf.R = np.array([[np.radians(q_deg) ** 2]]), np.array([[np.radians(r_deg) ** 2]])
    for _ in range(10_000):
        kf.predict()
        kf.update(np.zeros(1))
    return float(kf.K[0, 0])


def _kf_steady_gain_answers():
    K = _steady_gain()
    return Answers(
        right=(K,),
        wrong={
            "k = 1/K": Wrong("1/K", (1.0 / K,)),
            "Q/R": Wrong("steady-state gain", ((0.5 / 5.0) ** 2,)),
            "the first gain": Wrong("steady-state gain", (0.5,)),
            "zero": Wrong("steady-state gain", (0.0,)),
        },
        expected=(K, 1.0 / K),
    )


@register(answers=_kf_steady_gain_answers)
def check_kf_steady_gain(K, q_deg: float = 0.5, r_deg: float = 5.0) -> Feedback:
    """Sensor fusion, exercise 2: the steady-state gain of the 1-D tilt Kalman filter."""
    k = _number(K, "K")
    if isinstance(k, Feedback):
        return k
    expected = _steady_gain(q_deg, r_deg)
    if abs(k - 1.0 / expected) < 0.05 * (1.0 / expected):
        return Feedback(False, "that is the complementary filter's k = 1/K; give the gain K itself")
    fb = close(k, expected, atol=1e-4, what="the steady-state gain")
    if fb.ok:
        return Feedback(
            True, f"Right: K = {expected:.4f}, a complementary filter with k ≈ {1 / expected:.1f}."
        )
    return fb


def _unscented(mu_deg: float = 45.0, sigma_deg: float = 30.0) -> tuple[float, float, float]:
    """The unscented mean of cos θ, the exact mean and the linearised one (cos μ)."""
    from filterpy.kalman import MerweScaledSigmaPoints, unscented_transform

    mu, sigma = np.radians(mu_deg), np.radians(sigma_deg)
    points = MerweScaledSigmaPoints(1, alpha=1.0, beta=2.0, kappa=2.0)
    chi = points.sigma_points(np.array([mu]), np.array([[sigma**2]]))
    expected = float(unscented_transform(np.cos(chi), points.Wm, points.Wc)[0][0])
    return expected, float(np.cos(mu) * np.exp(-(sigma**2) / 2)), float(np.cos(mu))


def _unscented_answers():
    ut, exact, linear = _unscented()
    return Answers(
        right=(ut,),
        wrong={
            "cos μ": Wrong("cos μ", (linear,)),
            "degrees into cos": Wrong("unscented mean", (float(np.cos(45.0)),)),
            "zero": Wrong("unscented mean", (0.0,)),
        },
        expected=(ut, exact),
    )


@register(answers=_unscented_answers)
def check_unscented_mean(mean, mu_deg: float = 45.0, sigma_deg: float = 30.0) -> Feedback:
    """Sensor fusion, exercise 3: the unscented-transform mean of cos θ, θ ~ N(μ, σ²)."""
    m = _number(mean, "mean")
    if isinstance(m, Feedback):
        return m
    expected, exact, linear = _unscented(mu_deg, sigma_deg)
    if abs(m - linear) < 1e-4 and abs(expected - linear) > 1e-4:
        return Feedback(
            False, "that is cos μ, the linearised (EKF) mean; the sigma points give more"
        )
    fb = close(m, expected, atol=5e-4, what="the unscented mean")
    if fb.ok:
        return Feedback(
            True,
            f"Right: {expected:.4f} (exact {exact:.4f}, linearised {linear:.4f}).",
        )
    return fb


# ---------------------------------------------------------------- common issues
def _wrist_displacements(
    delta_deg: float = 10.0, lf_mm: float = 265.0, la_mm: float = 280.0
) -> tuple[float, float]:
    """The wrist's displacement (mm) with the forearm link turned by δ, and the whole arm."""
    import imututorial.methods  # noqa: F401  (imported before kinematics: import cycle)
    from imututorial.methods.kinematics import forward_kinematics

    q = quaternion.identity((1,))
    p_ua, p_fa = np.array([0.0, 0.0, -la_mm]), np.array([0.0, 0.0, -lf_mm])
    turn = quaternion.exp(np.radians([delta_deg, 0.0, 0.0]))
    turned = quaternion.rotate(turn, p_fa)
    _, w0 = forward_kinematics(q, q, p_ua, p_fa)
    _, w1 = forward_kinematics(q, q, p_ua, turned)
    _, w_arm = forward_kinematics(q, q, quaternion.rotate(turn, p_ua), turned)
    return float(np.linalg.norm(w1 - w0)), float(np.linalg.norm(w_arm - w0))


def _calibration_wrist_error_answers():
    forearm, arm = _wrist_displacements()
    return Answers(
        right=(forearm,),
        wrong={
            "the whole arm": Wrong("whole arm", (arm,)),
            "the upper arm's length": Wrong(
                "wrist displacement", (_wrist_displacements(10.0, 280.0)[0],)
            ),
            "radians for degrees": Wrong("wrist displacement", (265.0 * 10.0,)),
            "metres": Wrong("wrist displacement", (forearm / 1000.0,)),
        },
        expected=(forearm,),
    )


@register(answers=_calibration_wrist_error_answers)
def check_calibration_wrist_error(
    error_mm, delta_deg: float = 10.0, lf_mm: float = 265.0, la_mm: float = 280.0
) -> Feedback:
    """Common issues, exercise 1: the wrist displacement of a forearm link rotated by δ."""
    e = _number(error_mm, "error_mm")
    if isinstance(e, Feedback):
        return e
    expected, whole_arm = _wrist_displacements(delta_deg, lf_mm, la_mm)
    fb = close(e, expected, atol=0.5, what="the wrist displacement", unit=" mm")
    if fb.ok:
        return Feedback(True, f"Right: {expected:.1f} mm, the chord 2·lf·sin(δ/2).")
    if abs(e - whole_arm) <= 0.5:
        return Feedback(
            False, "that is the whole arm turned by δ: rotate only the forearm link vector"
        )
    return fb


@functools.lru_cache(maxsize=2)
def _hard_iron(seed: int = 3, unit: str = "L_lower_arm") -> tuple[np.ndarray, np.ndarray] | None:
    """The fitted magnetometer centre of the unit and its true hard iron (None: no unit)."""
    analysis = twin.simulate(twin.TwinConfig(seed=seed), "analysis")
    if unit not in analysis.imu:
        return None
    fit = fit_ellipsoid(analysis.imu[unit][:, IMU_COLUMNS["mag"]])
    return fit.offset, analysis.truth[f"units/{unit}/hard_iron"]


def _hard_iron_answers():
    fit, true = _hard_iron()
    return Answers(
        right=(fit,),
        wrong={
            "the true offset": Wrong("true offset", (true,)),
            "zero": Wrong("fitted centre", (np.zeros(3),)),
            "sign": Wrong("fitted centre", (-fit,)),
            "another unit's": Wrong("fitted centre", (_hard_iron(3, "L_upper_arm")[0],)),
        },
        expected=(*fit, *true),
    )


@register(answers=_hard_iron_answers)
def check_hard_iron_offset(offset, seed: int = 3, unit: str = "L_lower_arm") -> Feedback:
    """Common issues, exercise 2: the fitted magnetometer centre of a twin unit.

    The expected answer is ``fit_ellipsoid`` on the unit's raw readings over the analysis
    session of ``TwinConfig(seed=seed)``; the message also compares it with the true offset.
    """
    o = _vector(offset, 3, "offset")
    if isinstance(o, Feedback):
        return o
    found = _hard_iron(int(seed), str(unit))
    if found is None:
        return Feedback(False, f"the twin has no unit {unit!r}")
    fit, true = found
    fb = close(o, fit, atol=0.05, what="the fitted centre", unit=" units")
    if fb.ok:
        return Feedback(
            True,
            f"Right: the centre is {np.round(fit, 2)}; the true hard iron is "
            f"{np.round(true, 2)}, {np.linalg.norm(fit - true):.2f} units away "
            "(noise, soft iron and the orientations the unit visited limit the fit).",
        )
    if np.allclose(o, true, atol=0.05):
        return Feedback(
            False, "that is the twin's true offset; the exercise asks for the fitted centre"
        )
    return Feedback(
        False,
        fb.message + " Fit the raw readings (not offset-corrected) of the whole analysis "
        "session with imututorial.calibration.fit_ellipsoid.",
    )


def _lag_error_mm(amplitude_mm: float = 200.0, frequency_hz: float = 1.0, lag_samples: int = 3):
    t = np.linspace(0.0, 1.0 / frequency_hz, 100_001)
    tau = lag_samples * DT
    x = amplitude_mm * np.sin(2 * np.pi * frequency_hz * t)
    x_lag = amplitude_mm * np.sin(2 * np.pi * frequency_hz * (t - tau))
    return float(np.abs(x - x_lag).max())


def _lag_error_answers():
    e = _lag_error_mm()
    return Answers(
        right=(e,),
        wrong={
            "half": Wrong("half", (e / 2.0,)),
            "A times the lag": Wrong("lag", (200.0 * 3 * DT,)),
            "A times the samples": Wrong("lag", (200.0 * 3.0,)),
            "one sample": Wrong("largest error", (_lag_error_mm(lag_samples=1),)),
            "zero": Wrong("largest error", (0.0,)),
        },
        expected=(e,),
    )


@register(answers=_lag_error_answers)
def check_lag_error(
    error_mm, amplitude_mm: float = 200.0, frequency_hz: float = 1.0, lag_samples: int = 3
) -> Feedback:
    """Common issues, exercise 3: the largest error of a sinusoid recorded with a lag."""
    e = _number(error_mm, "error_mm")
    if isinstance(e, Feedback):
        return e
    tau = lag_samples * DT
    expected = _lag_error_mm(amplitude_mm, frequency_hz, lag_samples)
    fb = close(e, expected, atol=0.5, what="the largest error", unit=" mm")
    if fb.ok:
        return Feedback(True, f"Right: {expected:.1f} mm, 2A·sin(π f τ), at the fastest point.")
    if abs(2.0 * e - expected) <= 0.5:
        return Feedback(
            False,
            "half of it: the difference of two sines of amplitude A has amplitude "
            "2A·sin(π f τ), not A·sin(π f τ)",
        )
    if abs(e - amplitude_mm * tau) <= 0.5 or abs(e - amplitude_mm * lag_samples) <= 0.5:
        return Feedback(
            False, "A times the lag is not an error in mm: the error is x(t) − x(t − τ)"
        )
    return fb


# ---------------------------------------------------------------- assessment
def _scaled(scale: float = 0.7, offset_mm=(0.0, 20.0, 0.0)):
    x = exercise_trajectory()
    return evaluate(x, scale * x + np.asarray(offset_mm, dtype=float))


def _scaled_indices_answers():
    ev, shifted = _scaled(), _scaled(1.0)
    return Answers(
        right=(ev.E, ev.C),
        wrong={
            "the shift alone": Wrong("E is", (shifted.E, ev.C)),
            "C as the scale": Wrong("C is", (ev.E, 0.7)),
            "E in metres": Wrong("E is", (ev.E / 1000.0, ev.C)),
            "swapped": Wrong("E is", (ev.C, ev.E)),
        },
        expected=(ev.E, ev.C),
    )


@register(answers=_scaled_indices_answers)
def check_scaled_indices(E, C, scale: float = 0.7, offset_mm=(0.0, 20.0, 0.0)) -> Feedback:
    """Assessment, exercise 1: E and C of a scaled and shifted copy of the trajectory."""
    e = _number(E, "E")
    if isinstance(e, Feedback):
        return e
    c = _number(C, "C")
    if isinstance(c, Feedback):
        return c
    ev = _scaled(scale, offset_mm)
    fb_e = close(e, ev.E, atol=0.05, what="E", unit=" mm")
    if not fb_e.ok:
        return fb_e
    fb_c = close(c, ev.C, atol=1e-4, what="C")
    if not fb_c.ok:
        return Feedback(False, fb_c.message + " C is the mean of the three per-axis correlations.")
    return Feedback(
        True,
        f"Right: E = {ev.E:.2f} mm but C = {ev.C:.4f}: a correlation ignores scale and offset.",
    )


def _aligned(angle_deg: float = 15.0) -> tuple[float, float]:
    """E of the rotated trajectory before and after the alignment."""
    x = exercise_trajectory()
    z = quaternion.rotate(quaternion.exp(np.radians([0.0, 0.0, angle_deg])), x)
    al = align(z, x, estimate_npose=slice(0, 10), reference_npose=slice(0, 10), mode="proper")
    return evaluate(x, z).E, evaluate(al.reference(x), al.apply(z)).E


def _alignment_absorbs_answers():
    before, after = _aligned()
    return Answers(
        right=(before, after),
        wrong={
            "not aligned": Wrong("E after", (before, before)),
            "swapped": Wrong("E before", (after, before)),
            "other angle": Wrong("E before", (_aligned(30.0)[0], after)),
            "metres": Wrong("E before", (before / 1000.0, after)),
        },
        expected=(before,),
    )


@register(answers=_alignment_absorbs_answers)
def check_alignment_absorbs(E_before, E_after, angle_deg: float = 15.0) -> Feedback:
    """Assessment, exercise 2: E of a rotated trajectory before and after the alignment."""
    b = _number(E_before, "E_before")
    if isinstance(b, Feedback):
        return b
    a = _number(E_after, "E_after")
    if isinstance(a, Feedback):
        return a
    before, after = _aligned(angle_deg)
    fb = close(b, before, atol=0.05, what="E before the alignment", unit=" mm")
    if not fb.ok:
        return fb
    if abs(a - after) > 0.05:
        return Feedback(
            False,
            f"E after the alignment is {how_far(a, after, 0.05)}: align the rotated "
            "estimate onto the original (estimate first, reference second) and evaluate the "
            "aligned estimate against alignment.reference(x)",
        )
    return Feedback(
        True, f"Right: {before:.1f} mm before, {after:.2g} mm after: the alignment hides it."
    )


def _cluster_offset_answers():
    a = Anthropometry()
    mount = mounts(a)["L_lower_arm"]
    d = 1000.0 * float(
        np.linalg.norm(np.asarray(mount.position) - np.array([0.0, 0.0, -a.forearm]))
    )
    along = 1000.0 * (a.forearm + mount.position[2])
    return Answers(
        right=(d,),
        wrong={
            "metres": Wrong("metres", (d / 1000.0,)),
            "along the forearm": Wrong("along", (along,)),
            "from the elbow": Wrong(
                "the distance", (1000.0 * float(np.linalg.norm(mount.position)),)
            ),
            "zero": Wrong("the distance", (0.0,)),
        },
        expected=(d, along),
    )


@register(answers=_cluster_offset_answers)
def check_cluster_offset(distance_mm, side: str = "L") -> Feedback:
    """Assessment, exercise 3: distance of the forearm marker cluster from the wrist centre."""
    d = _number(distance_mm, "distance_mm")
    if isinstance(d, Feedback):
        return d
    a = Anthropometry()
    mount = mounts(a)[f"{side}_lower_arm"]
    expected = 1000.0 * float(
        np.linalg.norm(np.asarray(mount.position) - np.array([0.0, 0.0, -a.forearm]))
    )
    if abs(d * 1000.0 - expected) < 0.5:
        return Feedback(False, "right value but in metres: give millimetres")
    along = 1000.0 * (a.forearm + mount.position[2])
    if abs(d - along) < 0.5:
        return Feedback(
            False, "that is only the distance along the forearm; the cluster is also off its axis"
        )
    fb = close(d, expected, atol=0.5, what="the distance", unit=" mm")
    if fb.ok:
        return Feedback(True, f"Right: {expected:.1f} mm, a floor under E that no method can beat.")
    return fb
