"""The protocol of one functional run, from what the recording shows (the paper's Sec. 4.1).

Every window the comparison rests on is decided here, for real recordings and the twin alike:

* the two **alignment origins** (Eq. 24: the Vicon wrist and the estimated wrist are both
  translated to their positions in the N-pose): ``reference_npose`` and ``model_npose``;
* the **evaluated range** ``compidxs`` (E and C of Table 1);
* the **cycle boundaries** ``npidxs`` (Table 2, Fig. 8): rest moments between repetitions;
* the **N-pose statistics rows** of the calibration session (``par.nidxs``), from which the
  methods take their gravity and field references and their noise.

A window that is *given* is checked against the data it lands on (:func:`check_windows`,
thresholds in :class:`ProtocolRules`): an origin or a statistics window must be at rest (gyro
norm and accelerometer-norm spread below the stated thresholds) with the arm in its N-pose
posture (each arm unit's gravity direction within a stated angle of its N-pose direction),
cycle boundaries must be at (nearly) zero arm speed in the N-pose posture, and the evaluated
range must cover every repetition. A window that fails its check is **derived** from the data
(:func:`derive_windows`) with one :class:`~imututorial.errors.FallbackWarning` naming the run,
the window, what was found and what is used instead.

Which windows are given: the authors' exact indices (:data:`imututorial.io.paper.RUNS`) for the
authors' own files, recognised by content (the git blob SHA-1 of the recordings registry,
:func:`imututorial.io.datasets.known_file`), never by file name. Every other session — the twin's,
a reader's own, the authors' sessions renamed or re-cut — gets its windows from its own data,
so that a result does not change when a session is renamed, re-timed or cut differently.

Every duration is in seconds and converted with the session's sample rate; no window is a
sample number.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from imututorial.calibration import detect_rest, segment_units
from imututorial.errors import ConfigurationError, FallbackWarning
from imututorial.io import datasets  # known_file looked up at call time (tests patch it)
from imututorial.io.paper import RUNS, TRIALS, RunProtocol

if TYPE_CHECKING:  # pragma: no cover
    from imututorial.io.recording import DataSet, ImuStream, Session

__all__ = [
    "INDEX_POLICIES",
    "RULES",
    "ProtocolRules",
    "WindowCheck",
    "authors_sessions",
    "check_windows",
    "derive_windows",
    "run_protocol",
    "windows_table",
]

#: How :func:`run_protocol` chooses a run's windows: ``"auto"`` (the authors' indices for the
#: authors' own files, each checked and derived where its check fails; every other session's
#: windows from its data), ``"paper"`` (the authors' indices for any session, checked, a failed
#: check only warned), ``"derive"`` (every window from the data).
INDEX_POLICIES: tuple[str, ...] = ("auto", "paper", "derive")

#: The windows of a run, in the order they are reported.
WINDOWS: tuple[str, ...] = ("reference_npose", "model_npose", "compidxs", "npidxs", "npose_rows")


@dataclass(frozen=True)
class ProtocolRules:
    """The thresholds that decide whether a window is what the protocol says it is.

    Attributes
    ----------
    rest_window_s
        Moving window of the rest detector (:func:`imututorial.calibration.detect_rest`).
    rest_gyro_rad_s, rest_acc_sd
        At rest: mean gyro norm (bias included) below ``rest_gyro_rad_s`` and the
        accelerometer norm's standard deviation below ``rest_acc_sd`` (m/s²) over the moving
        window — for the rests the windows are derived from, and for a given N-pose
        statistics window (over the window itself). 0.1 rad/s (5.7 °/s) and 0.25 m/s²: the
        authors' units lying on the table (``UpS1.mat``) read 0.007-0.033 rad/s and
        0.08-0.10 m/s², a standing subject's arm sways a little more, and every movement of
        the protocol turns the arm at 1 rad/s or more.
    still_gyro_rad_s
        A given alignment origin: each arm unit's mean gyro norm over the window below this
        (the authors' estimate origin is a pause between repetitions, so a little slower than a
        full rest is accepted); the accelerometer spread as for a rest.
    boundary_gyro_rad_s
        A cycle boundary: each arm unit's angular speed (moving mean over ``smooth_s``) below
        this at the boundary.
    posture_deg
        In the N-pose posture: each arm unit's gravity direction (accelerometer, moving mean
        over ``smooth_s``) within this angle of its direction in the calibration N-pose.
    min_window_s
        A shorter given window (the authors' estimate origin is 3 samples) is checked over this
        much time around its centre.
    origin_s
        A derived origin is the last ``origin_s`` of the run's first N-pose rest (the authors'
        Vicon origin is 0.7 s; the last part of the rest gives the filters the most time to
        converge while the arm is still in the N-pose).
    final_rest_s
        A derived evaluated range ends this long after the arm comes to rest in the N-pose
        for the last time, or at the end of the run (the authors' ranges end with about 2 s
        of final rest; a little less keeps the end inside the rest wherever the run is cut).
    boundary_gap_s
        Derived cycle boundaries are at least this far apart.
    smooth_s
        Moving-mean length for angular speed and posture.
    """

    rest_window_s: float = 0.5
    rest_gyro_rad_s: float = 0.1
    rest_acc_sd: float = 0.25
    still_gyro_rad_s: float = 0.15
    boundary_gyro_rad_s: float = 0.3
    posture_deg: float = 20.0
    min_window_s: float = 0.1
    origin_s: float = 0.7
    final_rest_s: float = 1.5
    boundary_gap_s: float = 0.5
    smooth_s: float = 0.15

    def __post_init__(self):
        bad = [f.name for f in dataclasses.fields(self) if not getattr(self, f.name) > 0]
        if bad or self.posture_deg >= 90:
            raise ConfigurationError(
                f"ProtocolRules: {', '.join(bad) or 'posture_deg'} must be positive "
                "(posture_deg below 90)"
            )


#: The rules every path uses unless told otherwise.
RULES = ProtocolRules()


@dataclass(frozen=True)
class WindowCheck:
    """The outcome of checking one given window against the data it lands on."""

    run: str
    window: str
    ok: bool
    found: str


# ------------------------------------------------------------------------------ the data
def _samples(seconds: float, rate: float) -> int:
    return max(1, round(seconds * rate))


def _rest_intervals(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) 0-based, stop exclusive, of the runs of True in ``mask``."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.flatnonzero(np.diff(m.astype(int)))
    return list(zip(d[0::2].tolist(), d[1::2].tolist(), strict=True))


def _arm_streams(session: Session, rows: np.ndarray, side: str) -> list[ImuStream]:
    units = segment_units(side)
    missing = [units[s] for s in ("upper_arm", "forearm") if units[s] not in session.imu]
    if missing:
        raise ConfigurationError(
            f"{session.path.name}: the {side} arm's unit(s) {missing} are not in the session "
            f"(have {list(session.imu)}): no protocol window can be checked or derived"
        )
    return [
        session.imu[units[seg]].with_drops_filled().select(rows) for seg in ("upper_arm", "forearm")
    ]


def _smooth(x: np.ndarray, n: int) -> np.ndarray:
    from scipy.ndimage import uniform_filter1d

    return uniform_filter1d(np.asarray(x, float), n, axis=0, mode="nearest")


@dataclass(frozen=True)
class _Signals:
    """What the windows are judged on, for the rows of one run (or of the N-pose)."""

    rate: float
    rest: np.ndarray  # (n,) both arm units at rest
    speed: list[np.ndarray]  # per unit, smoothed gyro norm (rad/s)
    gyro: list[np.ndarray]  # per unit, raw gyro norm
    acc_norm: list[np.ndarray]  # per unit
    posture: np.ndarray | None  # (n,) largest angle (deg) of a unit's gravity from its N-pose

    @property
    def n(self) -> int:
        return self.rest.size


def _signals(
    session: Session, rows: np.ndarray, side: str, npose_dirs, rules: ProtocolRules
) -> _Signals:
    rate = float(session.sample_rate)
    streams = _arm_streams(session, rows, side)
    rest = np.ones(rows.size, bool)
    for s in streams:
        rest &= detect_rest(
            s.gyro,
            s.acc,
            dt=1.0 / rate,
            window_s=rules.rest_window_s,
            gyro_threshold=rules.rest_gyro_rad_s,
            acc_threshold=rules.rest_acc_sd,
        )
    k = _samples(rules.smooth_s, rate)
    gyro = [np.linalg.norm(s.gyro, axis=1) for s in streams]
    posture = None
    if npose_dirs is not None:
        angles = []
        for s, ref in zip(streams, npose_dirs, strict=True):
            acc = _smooth(s.acc, k)
            cos = acc @ ref / np.maximum(np.linalg.norm(acc, axis=1), 1e-12)
            angles.append(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
        posture = np.max(angles, axis=0)
    return _Signals(
        rate,
        rest,
        [_smooth(g, k) for g in gyro],
        gyro,
        [np.linalg.norm(s.acc, axis=1) for s in streams],
        posture,
    )


def _npose_directions(dataset: DataSet, side: str, npose_rows) -> list[np.ndarray] | None:
    """Each arm unit's unit gravity direction over the calibration N-pose rows (0-based
    slice, or every row), or ``None`` when the calibration session has no ``q.seg.N``."""
    if "N" not in dataset.calibration.segments:
        return None
    rows = np.asarray(dataset.calibration.segments["N"])
    if npose_rows is not None:
        rows = rows[npose_rows]
    out = []
    for s in _arm_streams(dataset.calibration, rows, side):
        g = s.acc.mean(axis=0)
        out.append(g / max(np.linalg.norm(g), 1e-12))
    return out


# ---------------------------------------------------------------------------- the checks
def _window_rows(lo: int, hi: int, n: int, sig: _Signals, rules: ProtocolRules) -> slice:
    """0-based rows of the MATLAB window ``lo:hi``, widened to ``min_window_s`` around its
    centre (within the run)."""
    need = _samples(rules.min_window_s, sig.rate)
    a, b = lo - 1, hi
    if b - a < need:
        c = (a + b) // 2
        a, b = max(0, c - need // 2), min(n, c - need // 2 + need)
    return slice(a, b)


def _still(sig: _Signals, rows: slice, gyro_max: float, rules: ProtocolRules) -> list[str]:
    """Why the rows are not still (empty when they are)."""
    why = []
    for unit, (g, a) in enumerate(zip(sig.gyro, sig.acc_norm, strict=True)):
        gm, sd = float(g[rows].mean()), float(a[rows].std())
        if gm >= gyro_max:
            why.append(f"unit {unit + 1} turns at {gm:.2f} rad/s (limit {gyro_max:g})")
        if sd >= rules.rest_acc_sd:
            why.append(
                f"unit {unit + 1} accelerometer spread {sd:.2f} m/s² (limit {rules.rest_acc_sd:g})"
            )
    return why


def _in_posture(sig: _Signals, rows, rules: ProtocolRules) -> list[str]:
    if sig.posture is None:
        return []
    worst = float(np.max(sig.posture[rows]))
    if worst > rules.posture_deg:
        return [f"the arm is {worst:.0f}° from its N-pose posture (limit {rules.posture_deg:g}°)"]
    return []


def check_windows(
    dataset: DataSet, proto: RunProtocol, *, rules: ProtocolRules = RULES
) -> list[WindowCheck]:
    """Check every window of ``proto`` against the data it lands on (see the module text).

    Returns one :class:`WindowCheck` per window (``npose_rows`` only when the protocol names
    rows and the calibration session has an N-pose; ``npidxs`` only when it has boundaries).
    Windows that do not fit the run at all are reported as failed, with the reason.
    """
    run = proto.name
    side = run.split("_")[0]
    rows = np.asarray(dataset.analysis.segments[run])
    n = rows.size
    n_npose = dataset.calibration.segments["N"].size if "N" in dataset.calibration.segments else 0
    rows_fit = (
        proto.npose_rows is None or 1 <= proto.npose_rows[0] <= proto.npose_rows[1] <= n_npose
    )
    dirs = _npose_directions(dataset, side, proto.npose_window) if n_npose and rows_fit else None
    sig = _signals(dataset.analysis, rows, side, dirs, rules)
    out = []

    def add(window: str, why: list[str], good: str) -> None:
        out.append(WindowCheck(run, window, not why, "; ".join(why) if why else good))

    for which in ("reference_npose", "model_npose"):
        lo, hi = getattr(proto, which)
        if not 1 <= lo <= hi <= n:
            add(which, [f"{lo}:{hi} lies outside the run's 1:{n}"], "")
            continue
        w = _window_rows(lo, hi, n, sig, rules)
        why = _still(sig, w, rules.still_gyro_rad_s, rules) + _in_posture(sig, w, rules)
        add(which, why, "still, in the N-pose posture")
    lo, hi = proto.compidxs
    if not 1 <= lo <= hi <= n:
        add("compidxs", [f"{lo}:{hi} lies outside the run's 1:{n}"], "")
    else:
        moving = np.flatnonzero(~sig.rest)
        outside = moving[(moving < lo - 1) | (moving >= hi)]
        slack = _samples(rules.min_window_s, sig.rate)
        why = []
        if outside.size > slack:
            why.append(
                f"{outside.size} samples of motion ({outside.size / sig.rate:.1f} s) lie outside it"
            )
        add("compidxs", why, "covers every repetition")
    if proto.npidxs is not None:
        b = np.asarray(proto.npidxs)
        why = []
        if b.size < 2 or np.any(np.diff(b) <= 0) or b[0] < 1 or b[-1] > n:
            why.append(f"{list(b)} are not increasing sample numbers within 1:{n}")
        else:
            inner = b[1:-1] - 1
            for i in inner:
                fast = [u + 1 for u, s in enumerate(sig.speed) if s[i] >= rules.boundary_gyro_rad_s]
                off = sig.posture is not None and sig.posture[i] > rules.posture_deg
                if fast or off:
                    what = f"unit(s) {fast} moving" if fast else ""
                    if off:
                        what += (" and " if what else "") + f"{sig.posture[i]:.0f}° from the N-pose"
                    why.append(f"boundary {i + 1}: {what}")
        add("npidxs", why[:3] + ([f"({len(why) - 3} more)"] if len(why) > 3 else []), "at rest")
    if proto.npose_rows is not None and n_npose:
        lo, hi = proto.npose_rows
        if not 1 <= lo <= hi <= n_npose:
            add("npose_rows", [f"{lo}:{hi} lies outside the N-pose's 1:{n_npose}"], "")
        else:
            cal_rows = np.asarray(dataset.calibration.segments["N"])[lo - 1 : hi]
            csig = _signals(dataset.calibration, cal_rows, side, None, rules)
            why = _still(csig, slice(None), rules.rest_gyro_rad_s, rules)
            add("npose_rows", why, "at rest")
    return out


# --------------------------------------------------------------------------- derivation
def _rest_moments(sig: _Signals, rests: list[tuple[int, int]], rules: ProtocolRules) -> list[int]:
    """0-based samples where the arm passes through its N-pose posture at (nearly) zero speed:
    the middle of every inner N-pose rest, and the middle of each pause around a minimum of
    the arm's angular speed below
    ``boundary_gyro_rad_s`` for each unit, ``boundary_gap_s`` apart, in the N-pose posture
    (turning points away from the N-pose, e.g. full flexion, are not rest moments). A rest at
    the start of the rows counts by its last sample; one at the end belongs to the last cycle,
    as in the authors' runs."""
    from scipy.signal import find_peaks

    total = np.sum(sig.speed, axis=0)
    near = np.ones(sig.n, bool) if sig.posture is None else sig.posture <= rules.posture_deg
    slow = np.all([s < rules.boundary_gyro_rad_s for s in sig.speed], axis=0)
    gap = _samples(rules.boundary_gap_s, sig.rate)
    in_rest = np.zeros(sig.n, bool)  # a rest and the approach to it count by the rest
    for a, b in rests:
        in_rest[max(0, a - gap) : b + gap] = True
    minima, _ = find_peaks(-total, distance=gap)
    picks = []
    for i in minima:
        if not (slow[i] and near[i] and not in_rest[i]):
            continue
        # the middle of the pause: where the speed stays within 0.05 rad/s of its minimum
        flat = total <= total[i] + 0.05
        a = b = int(i)
        while a > 0 and flat[a - 1] and not in_rest[a - 1]:
            a -= 1
        while b < sig.n - 1 and flat[b + 1] and not in_rest[b + 1]:
            b += 1
        picks.append((a + b) // 2)
    for a, b in rests:  # a rest at the end is the last cycle's (the range ends there)
        if b < sig.n:
            picks.append(b - 1 if a == 0 else (a + b - 1) // 2)
    out: list[int] = []
    for i in sorted(set(picks)):  # keep boundaries apart (the earlier one wins)
        if not out or i - out[-1] >= gap:
            out.append(i)
    return out


def _stillest(sig: _Signals, allowed: np.ndarray, length: int) -> tuple[int, int] | None:
    """0-based (start, stop) of the ``length``-sample window inside ``allowed`` where the arm
    turns slowest (summed smoothed gyro norm of both units), or ``None``."""
    total = np.sum(sig.speed, axis=0)
    length = min(length, sig.n)
    ok = np.convolve(allowed.astype(float), np.ones(length), "valid") >= length
    if not ok.any():
        return None
    cost = np.convolve(total, np.ones(length), "valid")
    a = int(np.argmin(np.where(ok, cost, np.inf)))
    return (a, a + length)


def _no_rest_fallback(where: str, what: str, sig: _Signals, window, rules) -> None:
    a, b = window
    speed = float(np.sum(sig.speed, axis=0)[a:b].mean())
    warnings.warn(
        f"{where}: {what} has no rest of the arm (gyro below {rules.rest_gyro_rad_s:g} rad/s "
        f"and accelerometer spread below {rules.rest_acc_sd:g} m/s² over "
        f"{rules.rest_window_s:g} s); using its stillest {(b - a) / sig.rate:.1f} s, samples "
        f"{a + 1}:{b} (the arm turns at {speed:.2f} rad/s there)",
        FallbackWarning,
        stacklevel=4,
    )


def _npose_rest(dataset: DataSet, side: str, rules: ProtocolRules) -> tuple[int, int] | None:
    """The calibration N-pose's longest rest of both arm units, MATLAB rows of ``q.seg.N``
    (without a rest: its stillest second, with a warning)."""
    if "N" not in dataset.calibration.segments:
        return None
    rows = np.asarray(dataset.calibration.segments["N"])
    if rows.size == 0:
        raise ConfigurationError(f"{dataset.calibration.path.name}: q.seg.N is empty")
    sig = _signals(dataset.calibration, rows, side, None, rules)
    # a rest shorter than the detector's window is a pause, not a rest to take statistics on
    rests = [
        r
        for r in _rest_intervals(sig.rest)
        if r[1] - r[0] >= _samples(rules.rest_window_s, sig.rate)
    ]
    if not rests:
        still = _stillest(sig, np.ones(sig.n, bool), _samples(1.0, sig.rate))
        _no_rest_fallback(dataset.calibration.path.name, "q.seg.N", sig, still, rules)
        return (still[0] + 1, still[1])
    a, b = max(rests, key=lambda r: r[1] - r[0])
    return (a + 1, b)


def derive_windows(
    dataset: DataSet,
    run: str,
    *,
    npose_rows: tuple[int, int] | str | None = "derive",
    rules: ProtocolRules = RULES,
) -> RunProtocol:
    """Every window of ``run`` from the data (see the module text and :class:`ProtocolRules`).

    * N-pose statistics rows: the longest rest of both arm units in the calibration
      ``q.seg.N`` (unless ``npose_rows`` gives them, MATLAB rows, or ``None`` = all rows);
    * both alignment origins: the last ``origin_s`` of the run's first rest in the N-pose
      posture (Eq. 24: both trajectories are translated to the N-pose);
    * evaluated range: from that origin to ``final_rest_s`` after the arm last comes to rest
      in the N-pose (or the run's end);
    * cycle boundaries: the range's ends and the rest moments between them (``None`` when
      there is none). The first cycle is the static start, up to the moment the arm leaves
      its first rest (the authors' period 0, which Table 2 leaves out).

    A rest counts when it lasts ``rest_window_s`` at least; a run (or an N-pose) without one
    falls back to its stillest moments with a warning.

    Raises
    ------
    ConfigurationError
        No run ``run``; given ``npose_rows`` outside the N-pose; the arm is never in its
        N-pose posture in the run (nothing defines an origin).
    """
    segs = dataset.analysis.segments
    if run not in segs or segs[run].size == 0:
        raise ConfigurationError(f"{dataset.analysis.path}: no run {run!r} (have {list(segs)})")
    side = run.split("_")[0]
    rows = np.asarray(segs[run])
    n = rows.size
    if npose_rows == "derive":
        npose_rows = _npose_rest(dataset, side, rules)
    elif npose_rows is not None:
        n_npose = (
            dataset.calibration.segments["N"].size if "N" in dataset.calibration.segments else 0
        )
        lo, hi = npose_rows
        if not 1 <= lo <= hi <= n_npose:
            raise ConfigurationError(
                f"{dataset.calibration.path.name}: N-pose rows {lo}:{hi} (MATLAB) outside the "
                f"N-pose's 1:{n_npose}"
            )
    npose_slice = None if npose_rows is None else slice(npose_rows[0] - 1, npose_rows[1])
    dirs = _npose_directions(dataset, side, npose_slice)
    sig = _signals(dataset.analysis, rows, side, dirs, rules)
    posed = sig.rest if sig.posture is None else sig.rest & (sig.posture <= rules.posture_deg)
    shortest = _samples(rules.rest_window_s, sig.rate)
    rests = [r for r in _rest_intervals(posed) if r[1] - r[0] >= shortest]
    if not rests:  # a subject who never keeps still: the stillest moment in the N-pose
        # posture before the arm first leaves it
        near = np.ones(n, bool) if sig.posture is None else sig.posture <= rules.posture_deg
        first = _rest_intervals(near)[:1]
        still = None
        if first:
            a0, b0 = first[0]
            inside = np.zeros(n, bool)
            inside[a0:b0] = True
            still = _stillest(sig, inside, min(b0 - a0, _samples(rules.origin_s, sig.rate)))
        if still is None:
            raise ConfigurationError(
                f"{dataset.analysis.path.name}: run {run}: the {side} arm is never in its "
                f"N-pose posture (within {rules.posture_deg:g}° of the calibration N-pose): "
                "no N-pose origin can be derived"
            )
        _no_rest_fallback(dataset.analysis.path.name, f"run {run}", sig, still, rules)
        rests = [still]
    a, b = rests[0]
    a = max(a, b - _samples(rules.origin_s, sig.rate))
    origin = (a + 1, b)
    hi = n
    final = rests[-1]
    slack = _samples(rules.min_window_s, sig.rate)
    still_after = np.count_nonzero(~sig.rest[final[1] :]) <= slack
    if final[0] > b and still_after:  # the run ends in an N-pose rest after the movement
        hi = min(n, final[0] + _samples(rules.final_rest_s, sig.rate))
    lo = a + 1
    moments = [i + 1 for i in _rest_moments(sig, rests, rules)]
    inner = [i for i in moments if lo < i < hi]
    npidxs = tuple([lo, *inner, hi]) if inner else None
    movement = next((k for k, v in TRIALS.items() if v == run), run)
    return RunProtocol(run, movement, origin, origin, (lo, hi), npidxs, npose_rows)


# ---------------------------------------------------------------------------- the choice
def authors_sessions(dataset: DataSet) -> dict[str, bool]:
    """Which of ``dataset``'s sessions are the authors' own files, by content (the git blob
    SHA-1 of the recordings registry), not by name: ``{"calibration": …, "analysis": …}``."""
    # lazy: requests and the registries

    return {
        "calibration": datasets.known_file(dataset.calibration.path) == "UpS4.mat",
        "analysis": datasets.known_file(dataset.analysis.path) == "UpS10.mat",
    }


def _describe(proto: RunProtocol, which: str) -> str:
    v = getattr(proto, which)
    if v is None:
        return "none" if which == "npidxs" else "every row"
    if which == "npidxs":
        return f"{len(v) - 1} cycles {list(v)}"
    return f"{v[0]}:{v[1]}"


def _with_sources(proto: RunProtocol, sources: dict[str, str]) -> RunProtocol:
    return dataclasses.replace(proto, sources=tuple((w, sources[w]) for w in WINDOWS))


def run_protocol(
    dataset: DataSet, run: str, *, indices: str = "auto", rules: ProtocolRules = RULES
) -> RunProtocol:
    """The windows of ``run``: checked where given, derived where not or where a check fails.

    Parameters
    ----------
    indices
        ``"auto"`` (default): the authors' indices for the authors' own files (recognised by
        content), each checked and derived where its check fails (one
        :class:`~imututorial.errors.FallbackWarning` per window); every other session's
        windows from its own data. ``"paper"``: the authors' indices for any session, for a
        reproduction of their code: indices outside the run are a
        :class:`~imututorial.errors.ConfigurationError`, a failed data check a warning (the
        window is kept). ``"derive"``: every window from the data.

    Returns
    -------
    RunProtocol
        With ``sources``: per window, where it came from (``"paper"``, ``"paper, checked"``,
        ``"derived"``, ``"derived (paper's failed: …)"``).
    """
    if indices not in INDEX_POLICIES:
        raise ConfigurationError(f"indices must be one of {INDEX_POLICIES}, not {indices!r}")
    segs = dataset.analysis.segments
    n = segs[run].size if run in segs else 0
    if n == 0:
        raise ConfigurationError(f"{dataset.analysis.path}: no run {run!r} (have {list(segs)})")
    where = dataset.analysis.path.name
    n_npose = (
        dataset.calibration.segments["N"].size if "N" in dataset.calibration.segments else None
    )
    if indices == "derive":
        derived = derive_windows(dataset, run, rules=rules)
        return _with_sources(derived, dict.fromkeys(WINDOWS, "derived"))
    if indices == "paper":
        if run not in RUNS:
            raise ConfigurationError(
                f"{where}: the paper gives no indices for run {run} (it has {list(RUNS)}); "
                "use indices='auto' (CLI --indices auto)"
            )
        proto = RUNS[run].check(
            n,
            n_npose,
            where=where,
            hint="use indices='auto' (CLI --indices auto) to derive them from the data",
        )
        sources = dict.fromkeys(WINDOWS, "paper, checked")
        for c in check_windows(dataset, proto, rules=rules):
            if not c.ok:
                sources[c.window] = f"paper (check failed: {c.found})"
                warnings.warn(
                    f"{where}: run {run}: the paper's {c.window} {_describe(proto, c.window)} "
                    f"fails its check ({c.found}); kept (indices='paper')",
                    FallbackWarning,
                    stacklevel=2,
                )
        return _with_sources(proto, sources)
    # auto
    authors = authors_sessions(dataset)
    given = RUNS.get(run) if authors["analysis"] else None
    rows_given = RUNS[run].npose_rows if authors["calibration"] and run in RUNS else None
    if given is None and rows_given is None:
        derived = derive_windows(dataset, run, rules=rules)
        return _with_sources(derived, dict.fromkeys(WINDOWS, "derived"))
    # the authors' own files: their indices, each checked
    sources = dict.fromkeys(WINDOWS, "derived")
    npose_rows: tuple[int, int] | str | None = "derive"
    if rows_given is not None:
        probe = RunProtocol(run, "", (1, 1), (1, 1), (1, n), None, rows_given)
        check = next(
            (c for c in check_windows(dataset, probe, rules=rules) if c.window == "npose_rows"),
            None,
        )
        if check is not None and check.ok:
            npose_rows, sources["npose_rows"] = rows_given, "paper, checked"
    derived = derive_windows(dataset, run, npose_rows=npose_rows, rules=rules)
    if sources["npose_rows"] == "derived" and rows_given is not None:
        _warn_derived(where, run, "npose_rows", rows_given, derived, check, sources)
    if given is None:
        return _with_sources(derived, sources)
    proto = dataclasses.replace(given, npose_rows=derived.npose_rows)
    checks = {c.window: c for c in check_windows(dataset, proto, rules=rules)}
    chosen = {}
    for which in ("reference_npose", "model_npose", "compidxs", "npidxs"):
        c = checks.get(which)
        if c is None or c.ok:
            chosen[which] = getattr(proto, which)
            sources[which] = "paper, checked"
        else:
            chosen[which] = getattr(derived, which)
            _warn_derived(where, run, which, getattr(proto, which), derived, c, sources)
    # the range and its cycles go together: one derived, both derived
    pair = ("compidxs", "npidxs")
    if any(sources[w].startswith("derived") for w in pair):
        for which in pair:
            if not sources[which].startswith("derived"):
                chosen[which] = getattr(derived, which)
                sources[which] = "derived (with the range and its cycles)"
    return _with_sources(dataclasses.replace(proto, **chosen), sources)


def _warn_derived(where, run, which, given, derived, check, sources) -> None:
    found = check.found if check is not None else "not checkable"
    used = _describe(derived, which)
    sources[which] = f"derived (the paper's failed: {found})"
    shown = f"{given[0]}:{given[1]}" if which != "npidxs" else f"{list(given)}"
    warnings.warn(
        f"{where}: run {run}: the paper's {which} {shown} fails its check ({found}); using "
        f"{used}, derived from the data",
        FallbackWarning,
        stacklevel=3,
    )


def windows_table(protocols: dict[str, RunProtocol], rate: float = 100.0) -> pd.DataFrame:
    """One row per run and window: the samples (MATLAB, 1-based inclusive), the time span
    (s, from the run's first sample; for ``npose_rows``, from the first row of the calibration
    session's ``q.seg.N``) and where the window came from — written beside
    Table 1 by :func:`imututorial.pipelines.reproduce.write_outputs`."""
    rows = []
    for run, p in protocols.items():
        src = dict(p.sources)
        for which in WINDOWS:
            v = getattr(p, which)
            if which == "npidxs":
                samples = "" if v is None else " ".join(str(i) for i in v)
                span = "" if v is None else f"{(v[0] - 1) / rate:.2f}-{(v[-1] - 1) / rate:.2f}"
            elif v is None:
                samples, span = "every row", ""
            else:
                samples = f"{v[0]}:{v[1]}"
                span = f"{(v[0] - 1) / rate:.2f}-{(v[1] - 1) / rate:.2f}"
            rows.append(
                {
                    "run": run,
                    "window": which,
                    "samples": samples,
                    "seconds": span,
                    "source": src.get(which, ""),
                }
            )
    return pd.DataFrame(rows, columns=["run", "window", "samples", "seconds", "source"])
