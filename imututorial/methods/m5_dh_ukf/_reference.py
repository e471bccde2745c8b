"""Method 5's reference loop: :class:`~imututorial.methods.m5_dh_ukf.BatchedUKF` sample by
sample over a ``_Setup``."""

from __future__ import annotations

import numpy as np

from imututorial.methods.m5_dh_ukf._engine import _UNSCENTED_CHUNK, _Loop, _Setup, _UnscentedOutput
from imututorial.methods.m5_dh_ukf._model import measurement
from imututorial.methods.m5_dh_ukf._ukf import BatchedUKF


def _loop_filterpy(run: _Setup) -> _Loop:
    """The reference loop: :class:`BatchedUKF` sample by sample."""
    p, model, sensors, Z = run.p, run.model, run.sensors, run.Z
    n, dim_z = Z.shape
    dim_x = run.x0.shape[0]
    sqrt_fn, angle_idx = run.sqrt_fn, run.angle_idx

    def hx_batch(sig):
        return measurement(model, sensors, sig, run.gsign)

    ukf = BatchedUKF(
        dim_x,
        dim_z,
        run.dt,
        hx_batch,
        run.F,
        run.points,
        angle_idx,
        unscented=p.prediction == "unscented",
        x_mean_fn=run.x_mean,
        residual_x=run.residual_x,
        state_add=run.state_add,
    )
    ukf.Q = run.Q
    ukf.R = run.R
    ukf.x = run.x0.copy()
    ukf.P = run.P0.copy()

    xs = np.empty((n, dim_x))
    x_prior = np.empty((n, dim_x))
    x_lag = np.empty((n, dim_x))
    P_diag = np.empty((n, dim_x))
    nis = np.full(n, np.nan)
    jitter = np.zeros(n, dtype=np.int64)
    rejected = np.zeros(n, dtype=bool)
    unscented = _UnscentedOutput(run, n) if p.position_output == "unscented" else None
    buf_x, buf_P, buf_start = [], [], 0
    for j in range(n):
        ev0 = sqrt_fn.events
        x_keep, P_keep = ukf.x.copy(), ukf.P.copy()
        x_lag[j] = x_keep
        xp, Pp = x_keep, P_keep
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            try:
                ukf.predict()
                xp, Pp = ukf.x.copy(), ukf.P.copy()
                ukf.update(Z[j])
                ok = bool(np.isfinite(ukf.x).all() and np.isfinite(ukf.y).all())
                if ok:  # P must stay symmetric positive definite (jitter if needed)
                    ukf.P = sqrt_fn.regularise(ukf.P)[0]
                    nis[j] = float(ukf.y @ ukf.SI @ ukf.y)
                    ok = bool(np.isfinite(nis[j]))
            except (np.linalg.LinAlgError, ValueError):
                ok = False
        x_prior[j] = xp
        if not ok:  # undo the update: keep the prior (or the last posterior)
            rejected[j] = True
            nis[j] = np.nan
            ukf.x, ukf.P = xp, Pp
        jitter[j] = sqrt_fn.events - ev0
        xs[j] = ukf.x
        P_diag[j] = np.diag(ukf.P)
        if unscented is not None:
            buf_x.append(ukf.x.copy())
            buf_P.append(ukf.P.copy())
            if len(buf_x) >= _UNSCENTED_CHUNK or j == n - 1:
                unscented.add(buf_start, np.asarray(buf_x), np.asarray(buf_P))
                buf_x, buf_P, buf_start = [], [], j + 1
    return _Loop(
        xs, x_prior, x_lag, P_diag, nis, jitter, rejected, ukf.x.copy(), ukf.P.copy(),
        *((unscented.el, unscented.wr, unscented.cov) if unscented is not None else ()),
    )  # fmt: skip
