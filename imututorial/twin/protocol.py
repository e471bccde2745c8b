"""The experimental protocol of the paper as joint-angle profiles (Sec. 4.2).

Three sessions, as in the authors' data:

* **static**: the units lying still on a table (like ``UpS1``);
* **calibration**: N-pose, T-pose, N-pose (like ``UpS4``; ``seg.N`` and ``seg.T``);
* **analysis**: for each arm the five functional runs (like ``UpS10``; ``seg.<run>``), every run
  starting and ending in N-pose, each with slow and fast repetitions and rests between.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from imututorial.errors import ConfigurationError
from imututorial.io.paper import RUNS
from imututorial.io.results import read_stored_results
from imututorial.twin.body import Body
from imututorial.twin.config import MotionOptions
from imututorial.twin.profiles import (
    Constant,
    MinimumJerk,
    Profile,
    Sines,
    SplineProfile,
    Sum,
    repetitions,
)

__all__ = [
    "Schedule",
    "analysis_schedule",
    "calibration_schedule",
    "real_elbow_profile",
    "way_peak_rates",
]

DEG = np.pi / 180.0
#: Peak angle of each movement (rad) and the DoF it moves.
MOVEMENTS = {
    "EF": ("elbow_flexion", 115 * DEG),
    "EP": ("pronation", 75 * DEG),
    "SF": ("shoulder_flexion", 120 * DEG),
    "SA": ("shoulder_abduction", 110 * DEG),
    "SR": ("shoulder_rotation", 60 * DEG),
}
#: Movements performed with the elbow flexed to 90° (forearm horizontal, pointing forward).
ELBOW_AT_90 = ("EP", "SR")


@dataclass(frozen=True, eq=False)
class Schedule:
    """Joint profiles of one session and its named index windows.

    Attributes
    ----------
    duration
        Seconds; the session has ``round(duration · rate) + 1`` samples.
    profiles
        DoF name → profile (DoFs not listed stay at 0).
    windows
        Name → (t_start, t_end) in s: ``N``, ``T`` or the runs.
    rest_moments
        Run → times of the rests that bound its repetitions (the authors' ``npidxs``).
    """

    duration: float
    profiles: dict[str, Profile]
    windows: dict[str, tuple[float, float]]
    rest_moments: dict[str, list[float]]

    def angles(self, body: Body, t: np.ndarray) -> dict[str, tuple]:
        zero = Constant(0.0)
        fixed = {d: Constant(v) for d, v in body.constant_dofs.items()}
        return {d: self.profiles.get(d, fixed.get(d, zero))(t) for d in body.dofs}


def _sway(options: MotionOptions, rng: np.random.Generator) -> dict[str, Profile]:
    a = options.trunk_sway_deg * DEG
    if a == 0:
        return {}
    out = {}
    for dof, scale in (
        ("lumbar_flexion", 1.0),
        ("lumbar_lateral", 0.6),
        ("lumbar_rotation", 0.8),
        ("neck_flexion", 1.5),
        ("neck_rotation", 1.5),
    ):
        f = rng.uniform(0.12, 0.35, size=2)
        out[dof] = Sines((a * scale, 0.4 * a * scale), tuple(f), tuple(rng.uniform(0, 6.3, 2)))
    return out


def _add(profiles: dict[str, Profile], dof: str, p: Profile) -> None:
    profiles[dof] = p if dof not in profiles else Sum((profiles[dof], p))


def _couple_shoulder_girdle(profiles: dict[str, Profile], side: str, k: float) -> None:
    """Scapulohumeral rhythm: the clavicle follows the humeral elevation."""
    parts = [
        profiles[d]
        for d in (f"{side}_shoulder_flexion", f"{side}_shoulder_abduction")
        if d in profiles
    ]
    if parts and k:
        profiles[f"{side}_sc_elevation"] = Sum(tuple(parts), (k,) * len(parts))
        flex = profiles.get(f"{side}_shoulder_flexion")
        if flex is not None:  # protraction when reaching forward
            profiles[f"{side}_sc_retraction"] = Sum((flex,), (-0.15,))


def calibration_schedule(options: MotionOptions, rng: np.random.Generator) -> Schedule:
    """N-pose (6 s), T-pose (5 s, both arms abducted 90°), N-pose again (3 s).

    With ``options.npose_settle_s = S > 0`` the subject is still settling into the N-pose
    for the first ``S`` s of ``seg.N`` (shoulder and elbow flexed by a few degrees, drawn,
    coming to rest) and starts abducting ``S/2`` s before its end. With
    ``options.pose_convention = "authors"`` the palms face forward in N (pronation −90°) and
    the forearm pronates to 0 on the way to T (``pepmodel.m``: N = (0,0,0,0,−π/2),
    T = (π/2,0,0,0,0)).
    """
    n0, move, t_hold, n1 = 6.0, 1.5, 5.0, 3.0
    margin = 0.5
    settle = options.npose_settle_s
    a0 = n0 - margin - settle / 2 if settle else n0  # the abduction starts
    t1 = a0 + move
    t2 = t1 + t_hold
    t3 = t2 + move
    profiles: dict[str, Profile] = _sway(options, rng)
    for side in ("L", "R"):
        profiles[f"{side}_shoulder_abduction"] = MinimumJerk(
            (a0, t1, t2, t3), (0.0, 90 * DEG, 90 * DEG, 0.0)
        )
        if options.pose_convention == "authors":
            profiles[f"{side}_pronation"] = MinimumJerk(
                (a0, t1, t2, t3), (-90 * DEG, 0.0, 0.0, -90 * DEG)
            )
        if settle:
            flex0, elbow0 = rng.uniform(5, 15) * DEG, rng.uniform(10, 30) * DEG
            _add(
                profiles,
                f"{side}_shoulder_flexion",
                MinimumJerk((0.0, margin + settle), (flex0, 0.0)),
            )
            _add(
                profiles,
                f"{side}_elbow_flexion",
                MinimumJerk((0.0, margin + settle), (elbow0, 0.0)),
            )
        _couple_shoulder_girdle(profiles, side, options.scapulohumeral_rhythm)
    return Schedule(
        t3 + n1,
        profiles,
        {"N": (margin, n0 - margin), "T": (t1 + margin, t2 - margin)},
        {},
    )


def real_elbow_profile(results_path, start: float) -> tuple[Profile, float, list[float]]:
    """The left elbow angle of the real EFE run, from the Vicon record of the stored results.

    The angle is the rotation between the ``L_upper_arm`` and ``L_lower_arm`` clusters
    relative to its N-pose value (samples 1-70), smoothed by a quintic spline and faded in and
    out over 0.5 s so that the run starts and ends exactly at rest.
    """
    from scipy.spatial.transform import Rotation

    res = read_stored_results(results_path)
    ua = Rotation.from_quat(res.vicon["L_upper_arm"].q_wb, scalar_first=True)
    fa = Rotation.from_quat(res.vicon["L_lower_arm"].q_wb, scalar_first=True)
    rel = ua.inv() * fa
    n_pose = res.run.window("reference_npose")
    rel0 = rel[n_pose].mean()
    angle = (rel0.inv() * rel).magnitude()
    spline = SplineProfile(start, 0.01, angle, smoothing=2e-4)
    fade = 0.5
    window = MinimumJerk((start, start + fade, spline.t1 - fade, spline.t1), (0.0, 1.0, 1.0, 0.0))
    marks = [start + (i - 1) * 0.01 for i in RUNS["L_EF"].npidxs]
    return _Product(spline, window), spline.t1, marks


def way_peak_rates(rate: np.ndarray, rate_hz: float = 100.0) -> np.ndarray:
    """The peak ``|rate|`` of every way (one flexion or one extension) of a run (rad/s).

    Peaks of ``|rate|`` above 1 rad/s, at least 0.25 s apart and standing out by 1 rad/s
    (the rest between two ways brings the rate back to about 0).
    """
    from scipy.signal import find_peaks

    w = np.abs(np.asarray(rate, dtype=float))
    peaks, _ = find_peaks(w, height=1.0, distance=max(1, round(0.25 * rate_hz)), prominence=1.0)
    return w[peaks]


@dataclass(frozen=True)
class _Product(Profile):
    a: Profile
    b: Profile

    def __call__(self, t):
        x, xd, xdd = self.a(t)
        y, yd, ydd = self.b(t)
        return x * y, xd * y + x * yd, xdd * y + 2 * xd * yd + x * ydd


def _move_scales(options: MotionOptions, timing: np.random.Generator | None) -> list[float]:
    """One duration factor per way of every repetition of one run: ``1 + move_sd·z``, z
    standard normal clipped to ±2 (``MotionOptions.move_sd``; all 1 when it is 0)."""
    n = 2 * (options.slow + options.fast)
    if not options.move_sd or timing is None:
        return [1.0] * n
    z = np.clip(timing.standard_normal(n), -2.0, 2.0)
    return [float(x) for x in 1.0 + options.move_sd * z]


def analysis_schedule(
    options: MotionOptions,
    rng: np.random.Generator,
    timing: np.random.Generator | None = None,
) -> Schedule:
    """The functional runs, separated by 1.5 s of N-pose.

    ``timing`` draws the per-way duration factors of ``MotionOptions.move_sd`` (a stream of
    its own, so that the other draws do not depend on them)."""
    gap = 1.5
    t = gap
    profiles: dict[str, Profile] = _sway(options, rng)
    windows, marks = {}, {}
    for run in options.runs:
        side, movement = run.split("_")
        dof, peak = MOVEMENTS[movement]
        start = t
        if run == "L_EF" and options.real_left_elbow is not None:
            prof, end, rests = real_elbow_profile(options.real_left_elbow, start)
            _add(profiles, f"{side}_{dof}", prof)
        else:
            pre = 0.0
            if movement in ELBOW_AT_90:
                pre = 1.0  # bring the forearm up to horizontal first
            prof, end, rests = repetitions(
                start + pre,
                0.0,
                peak,
                slow=options.slow,
                fast=options.fast,
                slow_move_s=options.slow_move_s,
                fast_move_s=options.fast_move_s,
                move_scale=_move_scales(options, timing),
            )
            _add(profiles, f"{side}_{dof}", prof)
            if pre:
                t_up = start + 2.0  # 2 s N-pose at the start of every run
                elbow = MinimumJerk(
                    (t_up - 0.0, t_up + pre, end - 1.5, end - 1.5 + pre),
                    (0.0, 90 * DEG, 90 * DEG, 0.0),
                )
                _add(profiles, f"{side}_elbow_flexion", elbow)
                end = end - 1.5 + pre + 2.0
            marks[run] = [start, *rests, end]
        if run == "L_EF" and options.real_left_elbow is not None:
            marks[run] = rests
        windows[run] = (start, end)
        t = end + gap
    for side in ("L", "R"):
        _couple_shoulder_girdle(profiles, side, options.scapulohumeral_rhythm)
        if options.pose_convention == "authors":  # rest posture: palms forward
            _add(profiles, f"{side}_pronation", Constant(-90 * DEG))
    if not windows:
        raise ConfigurationError("the analysis session needs at least one run")
    return Schedule(t, profiles, windows, marks)
