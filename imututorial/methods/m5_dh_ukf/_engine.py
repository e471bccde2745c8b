"""What both engines of method 5 share: the sensor calibration, R (with its noise floor),
the setup of a run (``_Setup``), the loop contract (``_Loop``, the unscented output), the
divergence bookkeeping and the assembly of the Trajectory."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints

from imututorial.conventions import GRAVITY, MM_PER_M
from imututorial.errors import ConfigurationError
from imututorial.methods import nominal
from imututorial.methods.base import ArmInput, Trajectory
from imututorial.methods.m5_dh_ukf._model import (
    _HALF_PI,
    _SEGMENT_ORDER,
    ArmModel,
    SensorModel,
    _R_base_segment,
    _rot_z,
    _sensor_frames,
    arm_model,
    euler_zyx,
)
from imututorial.methods.m5_dh_ukf._params import Params
from imututorial.methods.m5_dh_ukf._ukf import _angle_functions, _RobustSqrt, _SigmaPoints
from imututorial.rotations import quaternion as quat


# ---------------------------------------------------------------------------- calibration
def fit_mounting(
    model: ArmModel,
    segment: str,
    poses: list[tuple[np.ndarray, np.ndarray]],
    *,
    gravity_sign: float = 1.0,
    double_count: bool = False,
    starts: list[tuple[float, float, float]] | None = None,
) -> tuple[np.ndarray, float]:
    """The authors' sensor-orientation fit for one unit: z-y-x Euler angles of ``R_ks``.

    Parameters
    ----------
    poses
        ``[(q_pose (n_joints,), f (m, 3) or (3,) accelerometer samples/mean in m/s²), …]``.
    gravity_sign
        The model's gravity direction ``ĝ₀ = (0, 0, gravity_sign)`` in the base frame (the
        authors: −1).
    starts
        Initial Euler angles tried first (the authors': one start, from which BFGS can stop in a
        saddle of this cost with a residual of √2 g on a mounting unlike theirs, e.g. the
        twin's); a grid of 24 more starts follows and a later one is kept only if it is
        clearly better.

    Minimises ``Σ_poses Σ_samples ‖f/g − R_0s(q_pose)ᵀ ĝ₀‖²`` (the square of the authors'
    cost, same minimiser) with :func:`scipy.optimize.minimize` (BFGS). Returns the mounting
    rotation (3, 3) and the RMS residual (g).
    """
    from scipy.optimize import minimize

    link = model.links[segment][0]
    frames = []
    data = []
    for q_pose, f in poses:
        R, _, _ = model.chain.forward(np.asarray(q_pose, dtype=float))
        Rk = R[link]
        if double_count:
            Rk = Rk @ _rot_z(np.asarray(q_pose[link - 1]))
        fs = np.atleast_2d(np.asarray(f, dtype=float)) / GRAVITY
        frames.append(Rk)
        data.append(fs)
    g0 = np.array([0.0, 0.0, gravity_sign])
    n_total = sum(d.shape[0] for d in data)

    def cost(e):
        Rm = euler_zyx(e[0], e[1], e[2])
        c = 0.0
        for Rk, fs in zip(frames, data, strict=True):
            pred = (Rk @ Rm).T @ g0
            c += float(((fs - pred) ** 2).sum())
        return c

    grid = [
        (a, 0.0, c)
        for a in (0.0, _HALF_PI, np.pi, -_HALF_PI)
        for c in (0.0, _HALF_PI, np.pi, -_HALF_PI)
    ]
    grid += [(a, b, 0.0) for a in (0.0, _HALF_PI, np.pi, -_HALF_PI) for b in (_HALF_PI, -_HALF_PI)]
    starts = list(starts or []) + grid
    best = None
    for s in starts:
        res = minimize(cost, np.asarray(s, dtype=float), method="BFGS", options={"gtol": 1e-10})
        # a later start must be clearly better: the first (e.g. the authors') wins ties
        if best is None or res.fun < best.fun - 1e-9 * max(1.0, n_total):
            best = res
    n = sum(d.shape[0] for d in data)
    return euler_zyx(*best.x), float(np.sqrt(best.fun / n))


def _unit(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


#: The authors' initial mounting angles (z, y, x) of hnjoint_SensOr_5L.
_AUTHORS_STARTS = {"upper_arm": [(0.0, 0.0, _HALF_PI)], "forearm": [(_HALF_PI, 0.0, _HALF_PI)]}


def _sensor_models(model: ArmModel, segments: tuple[str, ...], arm: ArmInput, p: Params):
    cal = arm.calibration
    gsign = 1.0 if p.gravity == "physical" else -1.0
    Rbs = _R_base_segment(arm.side)
    R_all, o_n, _ = model.chain.forward(model.q_npose)
    lengths = {
        "shoulder": float(np.linalg.norm(o_n[model.links.get("shoulder", (0, 0, 0))[2]])),
        "upper_arm": cal.upper_arm_length_mm / MM_PER_M,
        "forearm": cal.forearm_length_mm / MM_PER_M,
    }
    out = []
    for seg in segments:
        link, prox, dist = model.links[seg]
        if seg not in cal.g_npose or seg not in cal.m_npose:
            raise ConfigurationError(f"method 5 needs the N-pose vectors of {seg!r}")
        if seg not in cal.R_segment_sensor:
            raise ConfigurationError(
                f"method 5 needs calibration.R_segment_sensor[{seg!r}] (calibrate_arm with "
                "tpose=True and this segment)"
            )
        R_seg_sensor = np.asarray(cal.R_segment_sensor[seg])
        R_base_sensor_N = Rbs @ R_seg_sensor
        Rk_N = R_all[link]
        dc = p.double_count
        if dc:
            Rk_N = Rk_N @ _rot_z(np.asarray(model.q_npose[link - 1]))
        if p.sensor_calibration == "segment":
            R_mount = Rk_N.T @ R_base_sensor_N
        else:
            g_n = np.asarray(cal.g_npose[seg], dtype=float)
            # T-pose gravity rebuilt at the assumed 90° abduction (segment frame: +y for the
            # left arm, −y for the right), with the N-pose norm
            s = 1.0 if arm.side == "L" else -1.0
            g_t = np.linalg.norm(g_n) * (R_seg_sensor.T @ np.array([0.0, s, 0.0]))
            starts = _AUTHORS_STARTS.get(seg) if p.model == "authors_5dof" else None
            R_mount, _ = fit_mounting(
                model,
                seg,
                [(model.q_npose, g_n), (model.q_tpose, g_t)],
                gravity_sign=gsign,
                double_count=dc,
                starts=starts,
            )
        R0s_N = Rk_N @ R_mount
        m0 = R0s_N @ np.asarray(cal.m_npose[seg], dtype=float)
        i = _SEGMENT_ORDER.index(seg)
        f, off = p.lever_arm_fraction[i], p.lever_arm_offset_m[i]
        if p.lever_arm == "sensor_x":
            lever = np.array([f * lengths[seg], 0.0, off])
        else:
            lever = np.array([f, 0.0, off])
        out.append(SensorModel(seg, link, prox, dist, R_mount, dc, p.lever_arm, lever, m0))
    return tuple(out)


def _floored_covariances(
    cov: Mapping[str, np.ndarray], dt: float, field_norm: float | None, p: Params
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """A unit's rest covariances (gyro (rad/s)², acc (m/s²)², mag or ``None``) through the
    noise floor of :class:`Params` (``*_noise_floor`` the test at period ``dt``, the field's
    relative to ``field_norm``, an eigenvalue below it replaced by ``*_noise_typical``:
    :func:`~imututorial.methods.nominal.floor_covariance`), before ``r_scale``."""

    def density(test, typical):
        if test is None:
            return None, None
        sub = None if typical is None else nominal.white_noise_variance(typical, dt)
        return nominal.white_noise_variance(test, dt), sub

    gyro = nominal.floor_covariance(
        np.asarray(cov["gyro"], float), *density(p.gyro_noise_floor, p.gyro_noise_typical)
    )
    acc = nominal.floor_covariance(
        np.asarray(cov["acc"], float), *density(p.acc_noise_floor, p.acc_noise_typical)
    )
    if "mag" not in cov:
        return gyro, acc, None
    mag_test = mag_sub = None
    if p.mag_noise_floor is not None and field_norm:
        mag_test = (p.mag_noise_floor * field_norm) ** 2
        if p.mag_noise_typical is not None:
            mag_sub = (p.mag_noise_typical * field_norm) ** 2
    return gyro, acc, nominal.floor_covariance(np.asarray(cov["mag"], float), mag_test, mag_sub)


def _noise(segments: tuple[str, ...], arm: ArmInput, p: Params) -> np.ndarray:
    cal = arm.calibration
    blocks = []
    for seg in segments:
        src = "upper_arm" if p.r_from_upper_arm else seg
        if src not in cal.cov_npose:
            raise ConfigurationError(f"method 5 needs the N-pose covariances of {src!r}")
        src_norm = float(np.linalg.norm(cal.m_npose[src])) if src in cal.m_npose else None
        gyro, acc, mag = _floored_covariances(cal.cov_npose[src], arm.dt, src_norm, p)
        acc = acc / (GRAVITY**2 if p.acc_cov_in_g else 1.0)
        extra = np.zeros(3)
        if p.model_error is not None:
            m_norm = float(np.linalg.norm(cal.m_npose[seg])) if seg in cal.m_npose else 0.0
            sg, sa, sm = p.model_error
            extra = np.array([sg**2, (sa / GRAVITY) ** 2, (sm * m_norm) ** 2])
        for k, m, e in zip(
            p.r_scale,
            (gyro, acc, mag),
            extra,
            strict=True,
        ):
            blocks.append(k * m + e * np.eye(3))
    R = np.zeros((9 * len(segments),) * 2)
    floors = np.tile(np.repeat(np.asarray(p.r_floor, dtype=float), 3), len(segments))
    for i, b in enumerate(blocks):
        R[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = b
    R = 0.5 * (R + R.T) + np.diag(floors)
    return R


_CHI2: dict[tuple[int, float], float] = {}


def _chi2(dof: int, prob: float) -> float:
    """The χ² quantile ``prob`` of ``dof`` degrees of freedom (cached)."""
    key = (dof, prob)
    if key not in _CHI2:
        from scipy.stats import chi2

        _CHI2[key] = float(chi2.ppf(prob, dof))
    return _CHI2[key]


def _process(n_joints: int, dt: float, qp) -> tuple[np.ndarray, np.ndarray]:
    F1 = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    F = np.kron(np.eye(n_joints), F1)
    Q = np.diag(np.tile(np.asarray(qp, dtype=float), n_joints))
    return F, Q


# ---------------------------------------------------------------------------- state, track
@dataclass(frozen=True, eq=False)
class State:
    """Filter state after the last sample (pass it to :func:`track` to continue a run).

    ``x`` (3n,) and ``P`` (3n, 3n) posterior; ``model`` the DH model that ran (a continued run
    must use the same one); ``n_samples`` processed so far; ``diverged`` whether the run was
    flagged diverged so far (and ``nis_window`` the recent NIS values of the divergence window).
    """

    x: np.ndarray
    P: np.ndarray
    model: str
    n_samples: int = 0
    diverged: bool = False
    nis_window: np.ndarray = field(default_factory=lambda: np.zeros(0))


def _segments_for(model: ArmModel) -> tuple[str, ...]:
    return tuple(s for s in _SEGMENT_ORDER if s in model.links)


def _resolve_model(arm: ArmInput, p: Params) -> str:
    if p.model != "paper_7dof":
        return p.model
    if "shoulder" in arm.segments and "shoulder" in arm.calibration.g_npose:
        return "paper_7dof"
    if p.clavicle_fallback:
        return "paper_5dof"
    raise ConfigurationError(
        "method 5 'paper_7dof' needs the clavicle unit: calibrate_arm/arm_input with "
        "segments including 'shoulder' (or Params(clavicle_fallback=True))"
    )


def _unscented_positions(model, xs, Ps, points, sqrt_fn, shoulder_frame_sub):
    """Unscented mean and covariance of elbow and wrist (relative to the shoulder centre) over
    posterior sigma points, for a batch of steps (k, dim_x), (k, dim_x, dim_x)."""
    n = xs.shape[1]
    lam = points.alpha**2 * (n + points.kappa) - n
    A = (lam + n) * Ps
    A = 0.5 * (A + np.swapaxes(A, -1, -2))
    try:
        L = np.linalg.cholesky(A)
    except np.linalg.LinAlgError:
        L = np.stack([sqrt_fn(a).T for a in A])
    cols = np.swapaxes(L, -1, -2)  # rows = columns of L = rows of filterpy's upper factor
    sig = np.concatenate([xs[:, None, :], xs[:, None, :] + cols, xs[:, None, :] - cols], axis=1)
    sh, el, wr = model.positions(sig[..., 0::3])
    el = el - sh
    wr = wr - sh
    Wm, Wc = points.Wm, points.Wc
    el_m = np.einsum("s,ksj->kj", Wm, el)
    wr_m = np.einsum("s,ksj->kj", Wm, wr)
    d = wr - wr_m[:, None, :]
    cov = np.einsum("s,ksi,ksj->kij", Wc, d, d)
    return el_m, wr_m, cov


@dataclass(frozen=True, eq=False)
class _Setup:
    """What both engines of :func:`track` run on (built once by ``_setup``)."""

    p: Params
    dt: float
    model_name: str
    model: ArmModel
    sensors: tuple[SensorModel, ...]
    R: np.ndarray
    F: np.ndarray
    Q: np.ndarray
    Z: np.ndarray
    angle_idx: np.ndarray
    gsign: float
    x0: np.ndarray
    P0: np.ndarray
    diverged: bool
    nis_window: np.ndarray
    n_done: int
    points: MerweScaledSigmaPoints
    sqrt_fn: _RobustSqrt
    residual_x: object
    state_add: object
    x_mean: object


@dataclass(frozen=True, eq=False)
class _Loop:
    """What an engine's per-sample loop returns (per sample, and the final ``x``, ``P``)."""

    xs: np.ndarray
    x_prior: np.ndarray
    x_lag: np.ndarray
    P_diag: np.ndarray
    nis: np.ndarray
    jitter: np.ndarray
    rejected: np.ndarray
    x: np.ndarray
    P: np.ndarray
    elbow_unscented: np.ndarray | None = None
    wrist_unscented: np.ndarray | None = None
    wrist_cov: np.ndarray | None = None


#: samples per batch of the unscented position output (:func:`_unscented_positions`)
_UNSCENTED_CHUNK = 256


def _setup(arm: ArmInput, p: Params, state: State | None, cache: dict | None = None) -> _Setup:
    """The model, the units, R, F, Q, the measurements and the initial state of :func:`track`
    (the input checks of both engines). ``cache``: one dict for the pieces of one run (the
    units' models, fitted from the calibration alone, are then fitted once)."""
    if state is not None and not isinstance(state, State):
        raise ConfigurationError(f"state must be a m5_dh_ukf.State, got {type(state)}")
    cal = arm.calibration
    model_name = _resolve_model(arm, p)
    if state is not None and state.model != model_name:
        raise ConfigurationError(
            f"state is from model {state.model!r}, this run uses {model_name!r}"
        )
    model = arm_model(
        model_name,
        cal.upper_arm_length_mm / MM_PER_M,
        cal.forearm_length_mm / MM_PER_M,
        arm.side,
        p.clavicle_offset_m,
    )
    if p.npose_pronation is not None:
        qn = model.q_npose.copy()
        qn[-1] = float(p.npose_pronation)
        model = dataclasses.replace(model, q_npose=qn)
    segments = _segments_for(model)
    for seg in segments:
        if seg not in arm.segments:
            raise ConfigurationError(f"method 5 ({model_name}) needs the {seg!r} signals")
    sensors = None if cache is None else cache.get("sensors")
    if sensors is None:
        sensors = _sensor_models(model, segments, arm, p)
        if cache is not None:
            cache["sensors"] = sensors
    R = _noise(segments, arm, p)
    nj = model.n_joints
    dim_x = 3 * nj
    F, Q = _process(nj, arm.dt, p.q_process)
    angle_idx = np.arange(0, dim_x, 3)
    gsign = 1.0 if p.gravity == "physical" else -1.0

    # measurements (n, dim_z): [gyro, acc/g, mag] per unit, root first
    cols = []
    for seg in segments:
        s = arm.segments[seg]
        gyro = s.gyro
        if p.use_gyro_bias:
            if seg not in cal.gyro_bias:
                raise ConfigurationError(f"use_gyro_bias: no gyro bias for {seg!r}")
            gyro = gyro - np.asarray(cal.gyro_bias[seg])
        cols += [gyro, s.acc / GRAVITY, s.mag]
    Z = np.concatenate(cols, axis=1)

    sqrt_fn = _RobustSqrt()
    residual_x, state_add, x_mean = _angle_functions(angle_idx)
    points = _SigmaPoints(
        dim_x, alpha=p.alpha, beta=p.beta, kappa=p.kappa, sqrt_method=sqrt_fn, subtract=residual_x
    )
    if state is None:
        x0 = np.zeros(dim_x)
        if p.initial == "npose":
            x0[angle_idx] = model.q_npose
        P0 = p.p0 * np.eye(dim_x)
        diverged, nis_window, n_done = False, np.zeros(0), 0
    else:
        x0 = np.array(state.x, dtype=float)
        P0 = np.array(state.P, dtype=float)
        diverged = bool(state.diverged)
        nis_window = np.array(state.nis_window, dtype=float)[-p.divergence_window :]
        n_done = state.n_samples
    return _Setup(
        p, arm.dt, model_name, model, sensors, R, F, Q, Z, angle_idx, gsign, x0, P0, diverged,
        nis_window, n_done, points, sqrt_fn, residual_x, state_add, x_mean,
    )  # fmt: skip


class _UnscentedOutput:
    """The unscented elbow/wrist output (``position_output="unscented"``), computed from the
    posteriors in batches of :data:`_UNSCENTED_CHUNK` samples (both engines)."""

    def __init__(self, run: _Setup, n: int):
        self.run = run
        self.el = np.empty((n, 3))
        self.wr = np.empty((n, 3))
        self.cov = np.empty((n, 3, 3))

    def add(self, start: int, xs: np.ndarray, Ps: np.ndarray) -> None:
        """The posteriors ``xs`` (k, dim_x), ``Ps`` (k, dim_x, dim_x) of samples ``start…``."""
        if len(xs):
            e, w, c = _unscented_positions(
                self.run.model, xs, Ps, self.run.points, self.run.sqrt_fn, None
            )
            end = start + len(xs)
            self.el[start:end], self.wr[start:end], self.cov[start:end] = e, w, c


def _divergence(
    nis: np.ndarray,
    P_diag: np.ndarray,
    rejected: np.ndarray,
    angle_idx: np.ndarray,
    p: Params,
    dim_z: int,
    diverged: bool,
    nis_window: np.ndarray,
) -> tuple[np.ndarray, bool, np.ndarray]:
    """The divergence bookkeeping of :func:`track` and :func:`track_chain`, from a run's
    per-sample values.

    ``diverged`` (sticky) from the first sample whose update was undone (``rejected``), whose
    joint-angle variance exceeds ``divergence_angle_std²``, or where the NIS summed over the
    last ``divergence_window`` finite values (the window continued from ``nis_window``; summed
    oldest first) exceeds ``nis_factor`` × the χ² quantile ``nis_probability`` of
    ``divergence_window · dim_z`` degrees of freedom (``nis_probability=None``: no NIS test
    and the window is kept as it is). Returns ``(diverged (n,), diverged after the run, the
    NIS window after the run)``.
    """
    n = nis.shape[0]
    win = p.divergence_window
    flag = np.asarray(rejected, dtype=bool).copy()
    flag |= (P_diag[:, angle_idx] > p.divergence_angle_std**2).any(axis=1)
    window = np.asarray(nis_window, dtype=float)
    if p.nis_probability is not None:
        bound = p.nis_factor * _chi2(win * dim_z, p.nis_probability)
        good = np.flatnonzero(np.isfinite(nis))
        seq = np.concatenate([window, nis[good]])
        L0 = window.size
        if L0 <= win and seq.size >= win:  # a longer window never has `win` values
            n_sums = seq.size - win + 1
            sums = np.zeros(n_sums)
            for i in range(win):  # sequential, oldest first (the order of `sum(list)`)
                sums = sums + seq[i : i + n_sums]
            # after the k-th new value the window is seq[L0 + k − win : L0 + k]
            start = L0 + np.arange(1, good.size + 1) - win
            full = start >= 0
            flag[good[full]] |= sums[start[full]] > bound
        window = seq[-max(L0, win) :]
    div = np.logical_or.accumulate(flag) | bool(diverged)
    return div, bool(div[-1]) if n else bool(diverged), window


def _assemble(arm: ArmInput, run: _Setup, out: _Loop) -> Trajectory:
    """The Trajectory of :func:`track` from an engine's loop output (both engines)."""
    p, model, angle_idx = run.p, run.model, run.angle_idx
    cal = arm.calibration
    div, diverged, window = _divergence(
        out.nis, out.P_diag, out.rejected, angle_idx, p, run.Z.shape[1], run.diverged,
        run.nis_window,
    )  # fmt: skip
    xs = out.xs
    q_post = xs[:, angle_idx]
    R_all, o_all, _ = model.chain.forward(q_post)
    sh = o_all[:, model.shoulder_frame]
    el_mean = (o_all[:, model.elbow_frame] - sh) * MM_PER_M
    wr_mean = (o_all[:, model.wrist_frame] - sh) * MM_PER_M
    la, lf = cal.upper_arm_length_mm, cal.forearm_length_mm
    diag = {
        "P_diag": out.P_diag,
        "nis": out.nis,
        "jitter": out.jitter,
        "rejected": out.rejected,
        "diverged": div,
        "shoulder_mm": sh * MM_PER_M,
        "joint_angles_posterior": q_post,
        "joint_angles_prior": out.x_prior[:, angle_idx],
        "joint_angles_lagged": out.x_lag[:, angle_idx],
        "joint_rates": xs[:, 1::3],
    }
    if p.position_output == "unscented":
        el_raw = out.elbow_unscented * MM_PER_M
        wr_raw = out.wrist_unscented * MM_PER_M
        elbow = la * el_raw / np.linalg.norm(el_raw, axis=1, keepdims=True)
        fore = wr_raw - el_raw
        wrist = elbow + lf * fore / np.linalg.norm(fore, axis=1, keepdims=True)
        diag["wrist_unscented_mm"] = wr_raw
        diag["elbow_unscented_mm"] = el_raw
        diag["wrist_cov_mm2"] = out.wrist_cov * MM_PER_M**2
    else:
        elbow, wrist = el_mean, wr_mean
    # the wrist relative to the chain root (the Vicon comparison, reproduce.vicon_wrist):
    # the reported wrist plus the shoulder centre the girdle DoFs moved (constant in 5 DoF)
    diag["wrist_root_mm"] = wrist + diag["shoulder_mm"]
    Rs = _sensor_frames(R_all, run.sensors, q_post)
    q_units = {s.segment: quat.from_matrix(Rk) for s, Rk in zip(run.sensors, Rs, strict=True)}
    angles = diag["joint_angles_lagged"] if p.angles_output == "lagged" else q_post
    final = State(out.x, out.P, run.model_name, run.n_done + xs.shape[0], diverged, window)
    return Trajectory(
        method="m5",
        q_upper_arm=q_units["upper_arm"],
        q_forearm=q_units["forearm"],
        elbow_mm=elbow,
        wrist_mm=wrist,
        joint_angles=angles,
        diagnostics=MappingProxyType(diag),
        final_state=final,
    )
