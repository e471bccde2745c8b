"""The exercises of the course kit: task, parameters drawn per student, solution, points.

Each chapter of :data:`CHAPTERS` is a list of :class:`Exercise`; the points come from one table,
``points.csv`` beside this module (chapter, exercise number, check, points), read by
:func:`points`. The chapters are those whose checks cost a few seconds at most (sensor fusion,
common issues, assessment): a notebook runs each check twice when it is graded (the visible
self-check and the hidden test).

A task is a template: ``{name}`` stands for a parameter of the exercise, written as the
student's value in a student's notebook and as the parameter's name in the shared release.
"""

from __future__ import annotations

import csv
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["CHAPTERS", "POINTS_CSV", "TITLES", "Exercise", "points"]

#: The table of points per exercise (``points.csv`` beside this module).
#:
#: :meta hide-value:
POINTS_CSV = Path(__file__).with_name("points.csv")


@dataclass(frozen=True)
class Exercise:
    """One exercise: its check, the answer variables, the task, the solution, the draw."""

    check: str  #: name of the check in :mod:`imututorial.exercises` (without ``check_``)
    answers: tuple[str, ...]  #: the variables the answer cell defines, in the check's order
    title: str
    task: str  #: Markdown template; ``{name}`` is a parameter
    solution: str  #: code that defines the answers from ``p`` (the exercise's parameters)
    draw: Callable[[np.random.Generator], dict]  #: the student's parameters from their rng


def _pick(rng: np.random.Generator, values) -> float | int | str:
    value = values[int(rng.integers(len(values)))]
    return value.item() if hasattr(value, "item") else value


def _steps(lo: float, hi: float, step: float) -> list[float]:
    n = round((hi - lo) / step)
    return [round(lo + i * step, 6) for i in range(n + 1)]


SENSOR_FUSION = [
    Exercise(
        check="gyro_drift",
        answers=("angle_deg",),
        title="The drift of an integrated gyroscope bias",
        task=(
            "A unit at rest has a gyroscope bias of `bias_rad_s` = {bias_rad_s} rad/s on its x "
            "axis. Integrate its readings for `duration_s` = {duration_s} s at the twin's "
            "sample rate (`imututorial.conventions.DT`) with `quaternion.integrate_sequence` "
            "and give the orientation error `angle_deg` in degrees."
        ),
        solution=(
            "n = round(p['duration_s'] / DT) + 1\n"
            "gyro = np.zeros((n, 3))\n"
            "gyro[:, 0] = p['bias_rad_s']\n"
            "q = quaternion.integrate_sequence(quaternion.identity(), gyro, DT)\n"
            "angle_deg = float(np.degrees(quaternion.angle_between(q[-1], q[0])))"
        ),
        draw=lambda rng: {
            "bias_rad_s": _pick(rng, _steps(0.002, 0.012, 0.0005)),
            "duration_s": _pick(rng, [30.0, 45.0, 60.0, 90.0, 120.0]),
        },
    ),
    Exercise(
        check="kf_steady_gain",
        answers=("K",),
        title="The steady-state gain of the tilt filter",
        task=(
            "For the 1-D tilt Kalman filter (a random walk observed directly) with the standard "
            "deviations `q_deg` = {q_deg}° (process, per sample) and `r_deg` = {r_deg}° "
            "(measurement), compute the steady-state Kalman gain `K`, by iterating a `filterpy` "
            "filter or from the steady-state Riccati equation."
        ),
        solution=(
            "Q, R = np.radians(p['q_deg']) ** 2, np.radians(p['r_deg']) ** 2\n"
            "P_prior = (Q + np.sqrt(Q**2 + 4 * Q * R)) / 2  # steady state of P = P - K P + Q\n"
            "K = float(P_prior / (P_prior + R))"
        ),
        draw=lambda rng: {
            "q_deg": _pick(rng, _steps(0.2, 1.2, 0.1)),
            "r_deg": _pick(rng, _steps(2.0, 10.0, 0.5)),
        },
    ),
    Exercise(
        check="unscented_mean",
        answers=("mean",),
        title="The unscented mean of a cosine",
        task=(
            "Compute the unscented-transform mean `mean` of $\\cos\\theta$ for a Gaussian "
            "$\\theta$ with `mu_deg` = {mu_deg}° and `sigma_deg` = {sigma_deg}°, using "
            "`MerweScaledSigmaPoints(1, alpha=1, beta=2, kappa=2)` of `filterpy`, and compare "
            "it with the exact mean $\\cos\\mu\\, e^{{-\\sigma^2/2}}$ and the linearised one."
        ),
        solution=(
            "from filterpy.kalman import MerweScaledSigmaPoints, unscented_transform\n\n"
            "mu, sigma = np.radians(p['mu_deg']), np.radians(p['sigma_deg'])\n"
            "points = MerweScaledSigmaPoints(1, alpha=1.0, beta=2.0, kappa=2.0)\n"
            "chi = points.sigma_points(np.array([mu]), np.array([[sigma**2]]))\n"
            "mean = float(unscented_transform(np.cos(chi), points.Wm, points.Wc)[0][0])"
        ),
        draw=lambda rng: {
            "mu_deg": _pick(rng, _steps(20.0, 70.0, 5.0)),
            "sigma_deg": _pick(rng, _steps(15.0, 45.0, 5.0)),
        },
    ),
]

COMMON_ISSUES = [
    Exercise(
        check="calibration_wrist_error",
        answers=("error_mm",),
        title="A calibration error of the forearm",
        task=(
            "Rotate only the *forearm* link vector by `delta_deg` = {delta_deg}° about the "
            "forward axis *x* and compute the wrist with `forward_kinematics` in the N-pose "
            "(both units at the identity, link vectors `[0, 0, -280]` and `[0, 0, -265]` mm). "
            "How far, `error_mm`, does the wrist move?"
        ),
        solution=(
            "import imututorial.methods  # noqa: F401  (the registry first)\n"
            "from imututorial.methods.kinematics import forward_kinematics\n\n"
            "q = quaternion.identity((1,))\n"
            "p_ua, p_fa = np.array([0.0, 0.0, -280.0]), np.array([0.0, 0.0, -265.0])\n"
            "turned = quaternion.rotate(quaternion.exp(np.radians([p['delta_deg'], 0, 0])), p_fa)\n"
            "_, w0 = forward_kinematics(q, q, p_ua, p_fa)\n"
            "_, w1 = forward_kinematics(q, q, p_ua, turned)\n"
            "error_mm = float(np.linalg.norm(w1 - w0))"
        ),
        draw=lambda rng: {"delta_deg": _pick(rng, _steps(4.0, 20.0, 0.5))},
    ),
    Exercise(
        check="hard_iron_offset",
        answers=("offset",),
        title="The hard-iron offset of a twin unit",
        task=(
            "Simulate the analysis session of your twin subject, `TwinConfig(seed={seed})` "
            "(`twin.simulate`), fit the ellipsoid (`imututorial.calibration.fit_ellipsoid`) to "
            "the raw magnetometer columns (`IMU_COLUMNS['mag']`) of the unit `unit` = "
            "`{unit}` and give its centre `offset` (three numbers)."
        ),
        solution=(
            "from imututorial import twin\n"
            "from imututorial.calibration import fit_ellipsoid\n"
            "from imututorial.io.recording import IMU_COLUMNS\n\n"
            "analysis = twin.simulate(twin.TwinConfig(seed=p['seed']), 'analysis')\n"
            "offset = fit_ellipsoid(analysis.imu[p['unit']][:, IMU_COLUMNS['mag']]).offset"
        ),
        draw=lambda rng: {
            "seed": int(rng.integers(1, 10_000)),
            "unit": _pick(rng, ["L_upper_arm", "L_lower_arm", "R_upper_arm", "R_lower_arm"]),
        },
    ),
    Exercise(
        check="lag_error",
        answers=("error_mm",),
        title="The error of a lagging record",
        task=(
            "A wrist moves as $x(t) = A \\sin(2\\pi f t)$ with `amplitude_mm` = {amplitude_mm} "
            "mm and `frequency_hz` = {frequency_hz} Hz. What is the largest error `error_mm` of "
            "a record that lags by `lag_samples` = {lag_samples} samples at the twin's sample "
            "rate?"
        ),
        solution=(
            "tau = p['lag_samples'] * DT\n"
            "error_mm = float(2 * p['amplitude_mm'] * np.sin(np.pi * p['frequency_hz'] * tau))"
        ),
        draw=lambda rng: {
            "amplitude_mm": _pick(rng, _steps(100.0, 300.0, 10.0)),
            "frequency_hz": _pick(rng, [0.5, 0.75, 1.0, 1.25, 1.5, 2.0]),
            "lag_samples": int(rng.integers(1, 7)),
        },
    ),
]

ASSESSMENT = [
    Exercise(
        check="scaled_indices",
        answers=("E", "C"),
        title="Indices of a scaled and shifted estimate",
        task=(
            "Take the trajectory `x = exercise_trajectory()` (from "
            "`imututorial.exercises.concepts`) and the estimate `z = scale * x + offset_mm` "
            "with `scale` = {scale} and `offset_mm` = {offset_mm} mm. Compute `E` and `C` with "
            "`imututorial.evaluation.metrics.evaluate`. Why is *C* exactly 1?"
        ),
        solution=(
            "from imututorial.evaluation.metrics import evaluate\n"
            "from imututorial.exercises.concepts import exercise_trajectory\n\n"
            "x = exercise_trajectory()\n"
            "ev = evaluate(x, p['scale'] * x + np.asarray(p['offset_mm'], dtype=float))\n"
            "E, C = ev.E, ev.C"
        ),
        draw=lambda rng: {
            "scale": _pick(rng, _steps(0.5, 0.9, 0.05)),
            "offset_mm": (0.0, _pick(rng, _steps(5.0, 40.0, 5.0)), 0.0),
        },
    ),
    Exercise(
        check="alignment_absorbs",
        answers=("E_before", "E_after"),
        title="What the alignment absorbs",
        task=(
            "Rotate the same trajectory by `angle_deg` = {angle_deg}° about *z* and give *E* "
            "before any alignment (`E_before`) and after aligning it with "
            "`imututorial.evaluation.alignment.align` (`estimate_npose=slice(0, 10)`, the same "
            "for the reference, `mode='proper'`), `E_after`."
        ),
        solution=(
            "from imututorial.evaluation.alignment import align\n"
            "from imututorial.evaluation.metrics import evaluate\n"
            "from imututorial.exercises.concepts import exercise_trajectory\n\n"
            "x = exercise_trajectory()\n"
            "z = quaternion.rotate(quaternion.exp(np.radians([0.0, 0.0, p['angle_deg']])), x)\n"
            "E_before = evaluate(x, z).E\n"
            "al = align(z, x, estimate_npose=slice(0, 10), reference_npose=slice(0, 10), "
            "mode='proper')\n"
            "E_after = evaluate(al.reference(x), al.apply(z)).E"
        ),
        draw=lambda rng: {"angle_deg": _pick(rng, _steps(5.0, 40.0, 1.0))},
    ),
]

#: Chapter (the book page's name) → its exercises, in the book's order.
#:
#: :meta hide-value:
CHAPTERS: dict[str, list[Exercise]] = {
    "sensor-fusion": SENSOR_FUSION,
    "common-issues": COMMON_ISSUES,
    "assessment": ASSESSMENT,
}

#: The book page titles of the chapters.
TITLES = {
    "sensor-fusion": "Sensor fusion",
    "common-issues": "Common issues",
    "assessment": "Assessing a tracking method",
}


def points() -> dict[tuple[str, str], float]:
    """The points of every exercise, ``(chapter, check) → points``, from ``points.csv``.

    Returns
    -------
    dict
        One entry per row of :data:`POINTS_CSV`.
    """
    with POINTS_CSV.open(newline="", encoding="utf-8") as f:
        return {(row["chapter"], row["check"]): float(row["points"]) for row in csv.DictReader(f)}
