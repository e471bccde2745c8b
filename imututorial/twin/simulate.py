"""Simulate complete sessions of the experiment and write them in the authors' file format."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from imututorial.conventions import DT, MM_PER_M, SAMPLE_RATE_HZ
from imututorial.io.recording import IMU_COLUMNS, LIMB_MATRIX_COLUMNS, UNITS
from imututorial.rotations import so3
from imututorial.rotations.quaternion import conjugate, multiply
from imututorial.twin.body import Body, SegmentState, forward, rotation_about
from imututorial.twin.config import TwinConfig
from imututorial.twin.protocol import Schedule, analysis_schedule, calibration_schedule
from imututorial.twin.sensors import (
    CLUSTERS,
    LIMB_SENSOR_IDS,
    draw_unit_errors,
    earth_field,
    field_at,
    imu_measurements,
    mounts,
    skin_motion,
)
from imututorial.twin.subject import ARM_UNITS, Subject, draw_subject

__all__ = ["SESSION_NAMES", "TwinSession", "simulate", "simulate_all"]

#: The twin's sessions and the real session each one stands for.
SESSION_NAMES = {"static": "TwinS1", "calibration": "TwinS4", "analysis": "TwinS10"}
#: Columns 27..61 of a real row (sync, activated_*, valid, seconds, raw, binary, enabled,
#: sync_control), as the driver writes them for a good sample.
_FLAG_COLUMNS = np.array([0] + [1] * 14 + [0] * 6 + [1] * 7 + [0, 1, 1, 0, 1, 1, 0], dtype=float)
#: Host clock at the first sample of the twin's static session (µs since the epoch).
_HOST_T0_US = 1346246157766688


def _quat_from_matrix(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_quat(scalar_first=True)


def _canonical(q: np.ndarray) -> np.ndarray:
    return np.where(q[..., :1] < 0, -q, q)


@dataclass(frozen=True, eq=False)
class TwinSession:
    """One simulated session: what the file holds and the ground truth behind it.

    ``imu[limb]`` is the (n, 63) limb matrix of the file, ``vicon[name]`` the (n, 8) matrix,
    ``segments`` the 1-based index vectors of ``q.seg``; ``camera`` the head camera's wrist
    observations (``q.cam``); ``truth`` the ground truth arrays (SI units), and ``attrs`` the
    configuration it came from.
    """

    name: str
    kind: str
    imu: dict[str, np.ndarray]
    vicon: dict[str, np.ndarray]
    segments: dict[str, np.ndarray]
    camera: dict[str, np.ndarray]
    truth: dict[str, np.ndarray]
    attrs: dict[str, str] = field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        return next(iter(self.imu.values())).shape[0]


#: Where the row of units lies on the table of the static session (world, m): the first unit's
#: position and the step between units. The table stands 0.55 m behind the subject
#: (``Body.standard`` stands at (0.8, 0.2) facing −100°), more than 0.5 m from the centre of
#: the desk's disturbance (:data:`~imututorial.twin.config.DESK`, radius 0.5 m): the static
#: session shows the configured Earth field (inclination 58°), as the real ``UpS1`` does
#: (its magnetic dip is the ≈ 58° of Pisa).
TABLE_ORIGIN_M = (0.71, 0.75, 0.945)
TABLE_STEP_M = (0.008, 0.095)


def _table_layout(rng: np.random.Generator) -> dict[str, tuple[np.ndarray, float]]:
    """Units lying in a row on the table (as in UpS1): position (m) and yaw of each."""
    order = list(UNITS)
    out = {}
    for i, limb in enumerate(order):
        x0, y0, z0 = TABLE_ORIGIN_M
        p = np.array([x0 + TABLE_STEP_M[0] * i, y0 + TABLE_STEP_M[1] * i, z0 + 0.003 * (i % 3)])
        out[limb] = (p, float(rng.uniform(-np.pi, np.pi)))
    return out


def _state_table(n: int, p: np.ndarray, yaw: float) -> SegmentState:
    R = np.broadcast_to(rotation_about(np.array([0, 0, 1.0]), np.array(yaw)), (n, 3, 3)).copy()
    z = np.zeros((n, 3))
    return SegmentState(R, z, z, np.broadcast_to(p, (n, 3)).copy(), z, z)


def _limb_matrix(
    meas: dict[str, np.ndarray],
    q_sw_nwu: np.ndarray,
    t0: float,
    host0: float,
    drops: np.ndarray,
) -> np.ndarray:
    n = meas["acc"].shape[0]
    m = np.zeros((n, LIMB_MATRIX_COLUMNS))
    c = IMU_COLUMNS
    m[:, c["time"]] = t0 + DT * np.arange(n)
    m[:, c["mag"]] = meas["mag"]
    m[:, c["acc"]] = meas["acc"]
    m[:, 7:10] = meas["acc2"]
    m[:, c["gyro"]] = meas["gyro"]
    m[:, c["temperature"]] = meas["temperature"]
    m[:, c["quat"]] = q_sw_nwu
    m[:, c["freq"]] = SAMPLE_RATE_HZ
    m[:, c["hw_dropcount"]] = np.cumsum(drops)
    m[:, 27:62] = _FLAG_COLUMNS
    m[:, c["host_time_us"]] = host0 + 1e4 * np.arange(n)
    if drops.any():
        keep_host = m[drops, c["host_time_us"]]
        m[drops, :] = 0.0
        m[drops, c["host_time_us"]] = keep_host
    return m


@dataclass(frozen=True, eq=False)
class _Take:
    """What every step of one session reads: the subject, the body and its motion.

    ``angles`` (joint → (θ, θ̇, θ̈)) and ``states`` (segment →
    :class:`~imututorial.twin.body.SegmentState`) are ``None`` in the static session, where the
    units lie on the table (``table``).
    """

    config: TwinConfig
    body: Body
    subject: Subject
    mounts: dict
    mount_R: dict[str, np.ndarray]
    table: dict[str, tuple[np.ndarray, float]]
    n: int
    t: np.ndarray
    angles: dict | None
    states: dict | None


def _session(
    name: str,
    kind: str,
    config: TwinConfig,
    body: Body,
    schedule: Schedule | None,
    table: dict[str, tuple[np.ndarray, float]],
    mount_R: dict[str, np.ndarray],
    unit_seeds: dict[str, int],
    rng: np.random.Generator,
    t0: float,
    host0: float,
    subject: Subject,
) -> TwinSession:
    """One session: the motion, the units' records, the Vicon clusters, then what only a
    moving session has (the truth of the motion, the segments of ``q.seg``, the camera).

    The steps draw from ``rng`` in this order; the truth's keys are in the order they are set.
    """
    mts = mounts(subject.anthropometry, subject.placement)
    n, t, angles, states = _motion(body, schedule)
    take = _Take(config, body, subject, mts, mount_R, table, n, t, angles, states)
    truth = {"time": t}
    truth.update(subject.truth())
    imu, R_units = _units(take, unit_seeds, rng, t0, host0, truth)
    vicon = _clusters(take, R_units, rng, truth)
    segments: dict[str, np.ndarray] = {}
    camera: dict[str, np.ndarray] = {}
    if states is not None:
        _motion_truth(take, truth)
        segments = _schedule_segments(schedule, truth)
        camera = _camera(config, states, truth, rng, n)
    attrs = {"kind": kind, "seed": str(config.seed), "config": _config_json(config)}
    return TwinSession(name, kind, imu, vicon, segments, camera, truth, attrs)


def _motion(body: Body, schedule: Schedule | None):
    """The session's ``(n, t, angles, states)``: 1 s without motion when there is no
    ``schedule`` (``angles`` and ``states`` ``None``), else the schedule's motion of ``body``."""
    if schedule is None:
        n = round(1.0 * SAMPLE_RATE_HZ)
        return n, DT * np.arange(n), None, None
    n = round(schedule.duration * SAMPLE_RATE_HZ) + 1
    t = DT * np.arange(n)
    angles = schedule.angles(body, t)
    return n, t, angles, forward(body, angles)


def _units(take: _Take, unit_seeds, rng, t0: float, host0: float, truth: dict):
    """Every unit's limb matrix (the file's ``imu``) and its true orientation ``R_ws``.

    Each unit's errors come from a stream of its own (``[seed, unit seed]``); its noise and
    dropped samples from ``rng``. Adds the ``units/<limb>/...`` truth.
    """
    config, n, t = take.config, take.n, take.t
    e = config.imu
    m_earth = earth_field(config.north_heading, config.inclination, config.field_norm)
    # NWU frame of the units' onboard filter: x = magnetic north, y = west, z = up
    R_w_nwu = rotation_about(np.array([0, 0, 1.0]), np.array(config.north_heading))
    imu, R_units = {}, {}
    for limb in LIMB_SENSOR_IDS:
        mt = take.mounts[limb]
        R_ws, omega, pos, acc_w = _unit_motion(take, limb, truth)
        R_units[limb] = R_ws
        urng = np.random.default_rng([config.seed, unit_seeds[limb]])
        errs = draw_unit_errors(limb, n, DT, e, urng)
        fld = field_at(pos, m_earth, e.disturbance)
        meas = imu_measurements(
            R_ws, omega, acc_w, fld, errs, e, noisy=limb in e.noisy_units, rng=rng
        )
        meas["temperature"] = 27.0 + 0.3 * np.sin(2 * np.pi * t / 600.0) + 0.5 * (limb == "cam_imu")
        q_ws = _canonical(_quat_from_matrix(R_ws))
        q_nwu_s = multiply(conjugate(_quat_from_matrix(R_w_nwu)), q_ws)  # sensor → NWU
        q_s_nwu = _canonical(conjugate(q_nwu_s))  # what the unit stores: NWU → sensor
        drops = rng.random(n) < e.drop_probability
        drops[0] = False
        imu[limb] = _limb_matrix(meas, q_s_nwu, t0, host0, drops)
        truth[f"units/{limb}/q_ws"] = q_ws
        truth[f"units/{limb}/position_m"] = pos
        truth[f"units/{limb}/gyro_bias"] = errs.gyro_bias
        truth[f"units/{limb}/acc_scale"] = errs.acc_scale
        truth[f"units/{limb}/hard_iron"] = errs.hard_iron
        truth[f"units/{limb}/soft_iron"] = errs.soft_iron
        truth[f"units/{limb}/dropped"] = drops
        if e.disturbance is not None:
            truth[f"units/{limb}/field"] = fld
        if take.states is not None:
            truth[f"units/{limb}/R_segment_sensor"] = mt.R_segment_sensor @ take.mount_R[limb]
            truth[f"units/{limb}/position_in_segment_m"] = np.asarray(mt.position)
            truth[f"units/{limb}/segment"] = np.bytes_(mt.segment)
    return imu, R_units


def _unit_motion(take: _Take, limb: str, truth: dict):
    """A unit's ``(R_ws, omega, position, acc_w)`` in the world: still on the table (static
    session), on the skin (an arm unit with the soft-tissue artefact on), or rigidly on its
    segment."""
    mt = take.mounts[limb]
    if take.states is None:
        p, yaw = take.table[limb]
        st = _state_table(take.n, p, yaw)
        return st.R, st.omega, st.p, st.a
    if limb in ARM_UNITS and take.config.soft_tissue.active:
        return _unit_on_skin(take, limb, truth)
    st = take.states[mt.segment]
    R_ws = st.R @ (mt.R_segment_sensor @ take.mount_R[limb])
    pos, _, acc_w = st.point(mt.position)
    return R_ws, st.omega, pos, acc_w


def _unit_on_skin(take: _Take, limb: str, truth: dict):
    """An arm unit moved by the soft-tissue artefact
    (:func:`~imututorial.twin.sensors.skin_motion`): its ``(R_ws, omega, position, acc_w)``;
    adds its ``sta_*`` truth."""
    mt, sta, angles = take.mounts[limb], take.config.soft_tissue, take.angles
    st = take.states[mt.segment]
    seg = take.body.segment(mt.segment)
    # the bone's axial DoF (humeral rotation, pronation) is the segment's last one
    dof, axis = seg.dofs[-1], np.asarray(seg.axes[-1], float)
    k = take.subject.axial_lag.get(limb, 0.0)
    th, thd, thdd = angles[dof]
    phi = [-k * th, -k * thd, -k * thdd]
    tilts, slide = _sta_coupling(seg, angles, take.subject.sta_coupling.get(limb))
    if slide is not None:  # the coupling's axial turn adds to the axial lag
        for i in range(3):
            phi[i] = phi[i] + slide[3][i]
    skin = skin_motion(
        st,
        np.asarray(mt.position),
        mt.R_segment_sensor @ take.mount_R[limb],
        axis,
        tuple(phi),
        1e-3 * sta.compliance_mm_per_ms2,
        DT,
        sta.damping,
        tilts=tilts,
        slide=None if slide is None else slide[:3],
    )
    truth[f"units/{limb}/sta_displacement_m"] = skin["displacement"]
    truth[f"units/{limb}/sta_rotation_rad"] = phi[0]
    if tilts:
        truth[f"units/{limb}/sta_tilt_rad"] = np.column_stack([tilt[1][0] for tilt in tilts])
        truth[f"units/{limb}/sta_slide_m"] = skin["slide"]
    return tuple(skin[x] for x in ("R_ws", "omega_w", "position", "acc_w"))


def _clusters(take: _Take, R_units: dict[str, np.ndarray], rng, truth: dict):
    """The Vicon record (the file's ``vicon``): clusters on the units (frames defined on the
    table) and two extra clusters, each as the recorder gives it (``_recorded``). Adds
    the ``clusters/<name>/...`` truth."""
    vicon = {}
    for name_c in CLUSTERS:
        q_wc, pos = _cluster_pose(take, name_c, R_units, truth)
        q_wc = _canonical(np.asarray(q_wc, float))
        pos_mm = np.asarray(pos, float) * MM_PER_M
        # the truth is the clusters' actual pose; the lag is an error of the recorder
        truth[f"clusters/{name_c}/position_mm"] = pos_mm
        truth[f"clusters/{name_c}/q_wb"] = q_wc
        vicon[name_c] = _recorded(take, name_c, pos_mm, q_wc, rng, truth)
    return vicon


def _cluster_pose(take: _Take, name_c: str, R_units: dict[str, np.ndarray], truth: dict):
    """A cluster's true ``(q_wc, position_m)``: on its unit, on its segment, or (static
    session) on the shelf."""
    n, states = take.n, take.states
    off = take.subject.cluster_offset_m.get(name_c)
    if name_c in LIMB_SENSOR_IDS:
        R_s_c = rotation_about(np.array([0, 0, 1.0]), np.array(-take.table[name_c][1]))
        q_wc = multiply(truth[f"units/{name_c}/q_ws"], _quat_from_matrix(R_s_c))
        pos = truth[f"units/{name_c}/position_m"]
        if off is not None and off.any():  # the cluster's origin is not the unit's
            pos = pos + np.einsum("nij,j->ni", R_units[name_c], off)
    elif states is not None:
        mt = take.mounts[name_c]
        st = states[mt.segment]
        q_wc = _quat_from_matrix(st.R)
        spot = np.asarray(mt.position) + (0.0 if off is None else off)
        pos = st.point(spot)[0]
    else:  # extra clusters lie on a shelf below the table in the static session
        pos = np.broadcast_to([0.82 + 0.15 * (name_c == "Pelvis_vic"), 0.0, 0.537], (n, 3))
        q_wc = np.broadcast_to([1.0, 0, 0, 0], (n, 4))
    return q_wc, pos


def _recorded(take: _Take, name_c: str, pos_mm, q_wc, rng, truth: dict) -> np.ndarray:
    """A cluster's (n, 8) Vicon matrix: the pose lagged, noisy, with invalid frames (single
    and in bursts) that repeat the last valid one. Adds ``clusters/<name>/valid``."""
    n, v, lag = take.n, take.config.vicon, take.subject.vicon_lag_samples
    if lag:
        pos_mm = np.concatenate([np.repeat(pos_mm[:1], lag, 0), pos_mm[:-lag]])
        q_wc = np.concatenate([np.repeat(q_wc[:1], lag, 0), q_wc[:-lag]])
    # the noise is drawn also when it is off, so that switching it leaves the later draws
    # of the session unchanged (the error budget pairs them)
    noisy_pos = pos_mm + rng.normal(0, v.position_noise_mm, (n, 3))
    q_noisy = q_wc
    dtheta = rng.normal(0, v.orientation_noise_rad, (n, 3))
    if v.orientation_noise_rad:
        dq = np.concatenate([np.ones((n, 1)), 0.5 * dtheta], 1)
        dq /= np.linalg.norm(dq, axis=1, keepdims=True)
        q_noisy = _canonical(multiply(q_wc, dq))
    valid = ~(rng.random(n) < v.invalid_probability)
    if v.dropout_rate_hz:  # occlusions: bursts of invalid frames
        for _ in range(rng.poisson(v.dropout_rate_hz * n * DT)):
            i0 = int(rng.integers(0, n))
            length = round(rng.uniform(*v.dropout_s) * SAMPLE_RATE_HZ)
            valid[i0 : i0 + max(length, 1)] = False
    truth[f"clusters/{name_c}/valid"] = valid
    mat = np.column_stack([valid.astype(float), noisy_pos, q_noisy])
    # an invalid frame repeats the last valid one, as the real recorder does
    idx = np.where(valid, np.arange(n), 0)
    idx = np.maximum.accumulate(idx)
    mat[:, 1:] = mat[idx, 1:]
    return mat


def _motion_truth(take: _Take, truth: dict) -> None:
    """Adds the truth of a moving session: joint angles and rates, segment poses and rates,
    and the shoulder, elbow and wrist points of both arms."""
    states = take.states
    for dof, (th, thd, _) in take.angles.items():
        truth[f"joints/{dof}"] = th
        truth[f"joint_rates/{dof}"] = thd
    for seg_name, st in states.items():
        truth[f"segments/{seg_name}/q_wb"] = _canonical(_quat_from_matrix(st.R))
        truth[f"segments/{seg_name}/origin_m"] = st.p
        truth[f"segments/{seg_name}/omega_w"] = st.omega
    for side in ("L", "R"):
        fa = states[f"{side}_forearm"]
        truth[f"points/{side}_shoulder_m"] = states[f"{side}_upper_arm"].p
        truth[f"points/{side}_elbow_m"] = fa.p
        truth[f"points/{side}_wrist_m"] = fa.point((0.0, 0.0, -take.subject.anthropometry.forearm))[
            0
        ]


def _schedule_segments(schedule: Schedule, truth: dict) -> dict[str, np.ndarray]:
    """The schedule's windows as the 1-based rows of ``q.seg``; adds the rest moments of
    every run (``rest_moments/<run>``, 1-based rows of the run's window)."""
    segments = {}
    for wname, (ta, tb) in schedule.windows.items():
        ia, ib = round(ta * SAMPLE_RATE_HZ), round(tb * SAMPLE_RATE_HZ)
        segments[wname] = np.arange(ia, ib + 1) + 1  # MATLAB 1-based rows
    for run, marks in schedule.rest_moments.items():
        ia = round(schedule.windows[run][0] * SAMPLE_RATE_HZ)
        truth[f"rest_moments/{run}"] = np.array([round(m * SAMPLE_RATE_HZ) - ia + 1 for m in marks])
    return segments


def _sta_coupling(seg, angles, coupling):
    """The elevation / flexion coupling of the soft-tissue artefact of a unit on ``seg``
    (:class:`~imututorial.twin.config.SoftTissue`): its tilts (segment-fixed axis, (ψ, ψ̇, ψ̈))
    and ``(s, ṡ, s̈, (φ, φ̇, φ̈))`` — the slide along the segment ((n, 3) each, segment frame,
    towards the proximal joint) and the axial turn — or ``((), None)`` without coupling.

    The upper arm's driving angle is the elevation ε = shoulder flexion + abduction, its
    tilts are about the flexion and the abduction axes; the forearm's is the elbow flexion,
    its tilt about the flexion axis."""
    if coupling is None or not any(coupling):
        return (), None
    axial, tilt, slide_m = coupling
    if seg.dofs[0].endswith("shoulder_flexion"):
        drivers = [(seg.axes[0], angles[seg.dofs[0]]), (seg.axes[1], angles[seg.dofs[1]])]
    else:  # forearm: carrying_humeral, elbow_flexion, carrying_ulnar, pronation
        drivers = [(seg.axes[1], angles[seg.dofs[1]])]
    eps = [sum(d[1][i] for d in drivers) for i in range(3)]
    tilts = [(np.asarray(ax, float), tuple(-tilt * x for x in th)) for ax, th in drivers]
    up = np.array([0.0, 0.0, 1.0])  # the segment's long axis, towards the proximal joint
    s = [slide_m * x[:, None] * up for x in eps]
    return tilts, (s[0], s[1], s[2], tuple(axial * x for x in eps))


def _camera(config, states, truth, rng, n) -> dict[str, np.ndarray]:
    """Wrist markers seen by the head camera (pinhole), at the camera rate."""
    cam = config.camera
    step = max(1, round(SAMPLE_RATE_HZ / cam.rate_hz))
    rows = np.arange(0, n, step)
    head = states["head"]
    # camera frame in head coordinates: z (optical axis) forward and tilted down, x to the
    # subject's right, y down in the image
    tilt = np.deg2rad(cam.tilt_deg)
    z_c = np.array([np.cos(tilt), 0.0, -np.sin(tilt)])
    x_c = np.array([0.0, -1.0, 0.0])
    R_head_cam = np.column_stack([x_c, np.cross(z_c, x_c), z_c])
    c_head = np.array([0.10, 0.0, 0.10])
    R_wc = head.R[rows] @ R_head_cam
    p_wc = head.point(c_head)[0][rows]
    out = {"row": rows + 1, "time": rows * DT}
    truth["camera/R_head_camera"] = R_head_cam
    truth["camera/position_in_head_m"] = c_head
    truth["camera/intrinsics"] = np.array(
        [cam.focal_px, cam.focal_px, cam.width / 2, cam.height / 2]
    )
    # what the user's off-line calibration gives (CameraModel: the errors and their basis),
    # from a generator of its own so that the other draws of the session do not change
    crng = np.random.default_rng([int(config.seed), 0xCA3])
    K = truth["camera/intrinsics"]
    f_sd, c_sd = cam.calibration_focal_sd_px, cam.calibration_principal_sd_px
    out["intrinsics"] = K + crng.normal(0.0, 1.0, 4) * np.array([f_sd, f_sd, c_sd, c_sd])
    R_unit_cam = truth["units/cam_imu/R_segment_sensor"].T @ R_head_cam
    dtheta = np.deg2rad(cam.calibration_rotation_sd_deg) * crng.normal(0.0, 1.0, 3)
    out["R_unit_camera"] = R_unit_cam @ so3.exp_so3(dtheta)
    for side in ("L", "R"):
        marker = truth[f"units/{side}_lower_arm/position_m"][rows]
        pc = np.einsum("nji,nj->ni", R_wc, marker - p_wc)
        zc = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = cam.focal_px * pc[:, 0] / zc + cam.width / 2
            vv = cam.focal_px * pc[:, 1] / zc + cam.height / 2
        if cam.pixel_noise:
            u = u + rng.normal(0, cam.pixel_noise, u.shape)
            vv = vv + rng.normal(0, cam.pixel_noise, vv.shape)
        ok = (zc > 0.05) & (u >= 0) & (u < cam.width) & (vv >= 0) & (vv < cam.height)
        out[f"{side}_wrist"] = np.column_stack(
            [np.where(ok, u, 0.0), np.where(ok, vv, 0.0), ok.astype(float)]
        )
    return out


def _config_json(config: TwinConfig) -> str:
    def default(o):
        if isinstance(o, Path):
            return str(o)
        if isinstance(o, np.ndarray):
            return o.tolist()
        raise TypeError(type(o))

    return json.dumps(asdict(config), default=default, sort_keys=True)


def simulate_all(config: TwinConfig) -> dict[str, TwinSession]:
    """The three sessions of a twin data set (static, calibration, analysis), deterministic.

    The same units (mounting, biases, hard/soft iron) appear in all sessions.
    """
    rng = np.random.default_rng(config.seed)
    subject = draw_subject(config)
    body = Body.standard(subject.anthropometry)
    table = _table_layout(rng)
    jitter = np.deg2rad(config.motion.mount_jitter_deg)
    mount_R = {}
    for limb in LIMB_SENSOR_IDS:
        axis = rng.normal(size=3)
        # drawn also when the jitter is off: the schedules' draws that follow do not change
        mount_R[limb] = rotation_about(axis, np.array(abs(rng.normal(0, jitter))))
    unit_seeds = {limb: i + 1 for i, limb in enumerate(LIMB_SENSOR_IDS)}
    out = {}
    # the subject's N/T convention (drawn when the config says "drawn")
    motion = dataclasses.replace(config.motion, pose_convention=subject.pose_convention)
    schedules = {
        "static": None,
        "calibration": calibration_schedule(motion, rng),
        "analysis": analysis_schedule(motion, rng, np.random.default_rng([config.seed, 7004])),
    }
    t0, host0 = 22.9698, float(_HOST_T0_US)
    for kind, sched in schedules.items():
        srng = np.random.default_rng([config.seed, 100 + len(out)])
        out[kind] = _session(
            SESSION_NAMES[kind],
            kind,
            config,
            body,
            sched,
            table,
            mount_R,
            unit_seeds,
            srng,
            t0,
            host0,
            subject,
        )
        t0 += 600.0
        host0 += 600.0e6
    return out


def simulate(config: TwinConfig, kind: str = "analysis") -> TwinSession:
    """One session of the twin data set (see :func:`simulate_all`)."""
    return simulate_all(config)[kind]
