"""Method 4's reference engine: the per-sample loop with filterpy's
:class:`~filterpy.kalman.ExtendedKalmanFilter` (what the chapter reads), from the shared
``_engine.Setup`` to the shared ``_engine.Loop``."""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from imututorial.methods.m4_chain_ekf._engine import Loop, Setup
from imututorial.methods.m4_chain_ekf._model import (
    Inputs,
    _cholesky_min,
    camera_noise,
    lock_update,
    measurement,
)
from imututorial.methods.m4_chain_ekf._params import _NX


def loop(s: Setup, keep_P: bool = False) -> Loop:
    """The per-sample loop with filterpy's :class:`~filterpy.kalman.ExtendedKalmanFilter` (the
    reference engine); ``keep_P``: also every sample's posterior covariance (n, 15, 15)."""
    p, model, c, n, n_imu = s.p, s.model, s.c, s.n, s.n_imu
    R_imu, sig_imu, P0, bound, cam_at = s.R_imu, s.sig_imu, s.P0, s.bound, s.cam_at
    w_T, g_T, m_ua_T, m_fa_T, mag_ua, mag_fa = s.w_T, s.g_T, s.m_ua_T, s.m_fa_T, s.mag_ua, s.mag_fa
    R_T_cam, K = s.R_T_cam, s.K
    R_cam = np.diag(np.r_[np.diag(R_imu), [p.pixel_noise**2] * 2])
    ekf = ExtendedKalmanFilter(dim_x=_NX, dim_z=n_imu)
    ekf.F, ekf.Q = s.F, s.Q
    ekf.x, ekf.P = s.x.copy(), s.P.copy()
    exceed, diverged = s.exceed.copy(), s.diverged
    ekf._I = np.eye(_NX)

    X = np.empty((n, _NX))
    P_diag = np.empty((n, _NX))
    innov = np.empty(n)
    cam_innov = np.full(n, np.nan)
    nis_out = np.empty(n)
    nis_ratio = np.empty(n)
    nis_frac = np.empty(n)
    cam_d2 = np.full(n, np.nan)
    cam_rejected = np.zeros(n, dtype=bool)
    chol = np.empty(n)
    failure = np.zeros(n, dtype=bool)
    div_out = np.zeros(n, dtype=bool)
    lock_w = np.zeros(n)
    P_post = np.empty((n, _NX, _NX)) if keep_P else None

    # h and H are computed once per sample (below) and handed to filterpy's update
    def hjac(x, h_H):
        return h_H[1]

    def hx(x, h_H):
        return h_H[0]

    pos = (s.offset + np.arange(n)) % p.nis_window
    z_all = np.hstack([s.z_imu, np.zeros((n, 2))]) if p.use_heading else s.z_imu
    n_exceed = int(exceed.sum())
    heading = p.use_heading
    # non-finite values are detected and handled below (never returned silently)
    with np.errstate(over="ignore", invalid="ignore"):
        for j in range(n):
            x_good = ekf.x.copy()
            ekf.predict()
            uvj = cam_at.get(j)
            if uvj is not None:
                inp = Inputs(
                    w_T[j], g_T[j], m_ua_T[j], m_fa_T[j], mag_ua[j], mag_fa[j],
                    R_T_cam[j], c.camera_shoulder_m, K,
                )  # fmt: skip
            else:
                inp = Inputs(w_T[j], g_T[j], m_ua_T[j], m_fa_T[j], mag_ua[j], mag_fa[j])
            z, Rj = z_all[j], R_imu
            try:
                h_H = measurement(ekf.x, model, inp, heading=heading)
                if uvj is not None:
                    # gate the camera: its innovation against the predicted covariance
                    Hc = h_H[1][-2:]
                    yc = uvj - h_H[0][-2:]
                    R_cam[-2:, -2:] = camera_noise(ekf.x, model, inp, p)
                    Sc = Hc @ ekf.P @ Hc.T + R_cam[-2:, -2:]
                    a, b, d = Sc[0, 0], Sc[0, 1], Sc[1, 1]  # 2 × 2: closed-form inverse
                    d2 = float(d * yc[0] ** 2 - 2 * b * yc[0] * yc[1] + a * yc[1] ** 2)
                    d2 /= float(a * d - b * b)
                    cam_d2[j] = d2
                    if d2 <= p.camera_gate:
                        z, Rj = np.concatenate([z, uvj]), R_cam
                    else:
                        cam_rejected[j] = True
                        h_H = (h_H[0][:-2], h_H[1][:-2])
                ekf.update(z, hjac, hx, R=Rj, args=(h_H,), hx_args=(h_H,))
                ekf.x, ekf.P, lock_w[j] = lock_update(ekf.x, ekf.P, p.lock_rate_std)
                ok = True
            except (ValueError, np.linalg.LinAlgError):  # non-finite or singular S
                ok = False
            P = ekf.P = 0.5 * (ekf.P + ekf.P.T)
            y = ekf.y
            ok = ok and math.isfinite(float(ekf.x.sum() + P.sum()))
            chol[j] = _cholesky_min(P) if ok else -1.0
            nis = float(y @ ekf.SI @ y) if ok else math.inf
            if ok and chol[j] > 0.0 and math.isfinite(nis):  # else: overflow, NaN or not SPD
                e = y[:n_imu] / sig_imu
                innov[j] = math.sqrt(e @ e)
                if z.size > n_imu:
                    cam_innov[j] = math.hypot(y[-2], y[-1])
            else:
                failure[j] = True
                diverged = True
                ekf.x = np.where(np.isfinite(x_good), x_good, 0.0)
                ekf.P = P0.copy()
                nis = innov[j] = float("inf")
            ratio = nis / bound[z.size]
            over = not ratio <= 1.0
            n_exceed += int(over) - int(exceed[pos[j]])
            exceed[pos[j]] = over
            frac = n_exceed / p.nis_window
            if frac >= p.nis_fraction:
                diverged = True
            nis_out[j] = nis
            nis_ratio[j] = ratio
            nis_frac[j] = frac
            div_out[j] = diverged
            X[j] = ekf.x
            P_diag[j] = np.diag(ekf.P)
            if keep_P:
                P_post[j] = ekf.P

    return Loop(
        X, P_diag, innov, cam_innov, nis_out, nis_ratio, nis_frac, cam_d2, cam_rejected, chol,
        failure, div_out, lock_w, ekf.x.copy(), ekf.P.copy(), exceed, diverged, P_post,
    )  # fmt: skip
