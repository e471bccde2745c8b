"""Method 5's unscented filter pieces: filterpy's sigma points with a robust square root,
:class:`~imututorial.methods.m5_dh_ukf.BatchedUKF`, the unscented transforms and the
angle-aware functions."""

from __future__ import annotations

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from imututorial.methods.m5_dh_ukf._model import _wrap


# ---------------------------------------------------------------------------- the UKF
class _SigmaPoints(MerweScaledSigmaPoints):
    """filterpy's Merwe scaled sigma points (same weights and factor ``sqrt((λ+n)P)``), with the
    ``2n+1`` points formed in one vectorised step (the angle-wrapping ``subtract`` applied to
    all rows at once instead of filterpy's loop)."""

    def sigma_points(self, x, P):
        n = self.n
        lam = self.alpha**2 * (n + self.kappa) - n
        U = self.sqrt((lam + n) * np.asarray(P))
        x = np.asarray(x, dtype=float)
        return np.concatenate(
            [x[None, :], self.subtract(x[None, :], -U), self.subtract(x[None, :], U)], axis=0
        )


class _RobustSqrt:
    """Upper Cholesky factor (filterpy's convention; ``numpy.linalg.cholesky`` transposed, the
    factor of filterpy's default ``scipy.linalg.cholesky``) with symmetrisation and, when
    it fails, diagonal jitter ``ε·max(diag)·I`` with ε = 1e-12 … 1e-4 (each attempt counted in
    ``events``); beyond that :class:`numpy.linalg.LinAlgError`."""

    def __init__(self):
        self.events = 0

    def regularise(self, A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(A', U)``: ``A`` symmetrised (plus jitter if needed) and its upper factor."""
        A = 0.5 * (A + A.T)
        if not np.isfinite(A).all():
            raise np.linalg.LinAlgError("non-finite covariance")
        try:  # numpy's factor (less call overhead than scipy's), transposed to filterpy's upper
            return A, np.linalg.cholesky(A).T
        except np.linalg.LinAlgError:
            pass
        scale = max(float(np.abs(np.diag(A)).max()), 1e-300)
        for k in range(-12, -3):
            self.events += 1
            Aj = A + (10.0**k * scale) * np.eye(A.shape[0])
            try:
                return Aj, np.linalg.cholesky(Aj).T
            except np.linalg.LinAlgError:
                continue
        raise np.linalg.LinAlgError("covariance is not positive definite even with jitter")

    def __call__(self, A: np.ndarray) -> np.ndarray:
        return self.regularise(A)[1]


class BatchedUKF(UnscentedKalmanFilter):
    """filterpy's UKF with a linear prediction and a batched measurement function.

    ``hx_batch(sigmas (m, dim_x)) -> (m, dim_z)`` replaces filterpy's per-sigma-point loop;
    ``predict`` is the Kalman prediction with the transition matrix ``F`` (angles
    wrapped), or with ``unscented=True`` filterpy's own sigma-point prediction (Eq. 17 on all
    sigma points at once, state mean by ``x_mean_fn``); the unscented transform, cross
    covariance, gain and update are filterpy's equations (vectorised: ``UT``,
    ``cross_variance``).
    """

    def __init__(self, dim_x, dim_z, dt, hx_batch, F, points, angle_idx, unscented=False, **kw):
        super().__init__(dim_x, dim_z, dt, hx=None, fx=None, points=points, **kw)
        self.hx_batch = hx_batch
        self.F = F
        self.angle_idx = angle_idx
        self.unscented_prediction = unscented

    def predict(self, dt=None, UT=None, fx=None, **fx_args):
        if self.unscented_prediction:  # filterpy's predict: sigma points → F → x_mean_fn
            super().predict(dt, UT=_ut_state)
            self.P = 0.5 * (self.P + self.P.T)
            return
        x = self.F @ self.x
        x[self.angle_idx] = _wrap(x[self.angle_idx])
        self.x = x
        P = self.F @ self.P @ self.F.T + self.Q
        self.P = 0.5 * (P + P.T)
        self.sigmas_f = self.points_fn.sigma_points(self.x, self.P)
        self.x_prior = self.x.copy()
        self.P_prior = self.P.copy()

    def compute_process_sigmas(self, dt, fx=None, **fx_args):
        """The linear Eq. 17 on all sigma points at once (angles wrapped)."""
        sig = self.points_fn.sigma_points(self.x, self.P) @ self.F.T
        sig[:, self.angle_idx] = _wrap(sig[:, self.angle_idx])
        self.sigmas_f = sig

    def update(self, z, R=None, UT=None, hx=None, **hx_args):
        if R is None:
            R = self.R
        self.sigmas_h = self.hx_batch(self.sigmas_f)
        zp, S = _ut_plain(self.sigmas_h, self.Wm, self.Wc, R)
        self.S = 0.5 * (S + S.T)
        self.SI = self.inv(self.S)
        Pxz = self.cross_variance(self.x, zp, self.sigmas_f, self.sigmas_h)
        self.K = Pxz @ self.SI
        self.y = self.residual_z(z, zp)
        self.x = self.state_add(self.x, self.K @ self.y)
        P = self.P - self.K @ self.S @ self.K.T
        self.P = 0.5 * (P + P.T)
        self.z = np.array(z, copy=True)
        self.x_post = self.x.copy()
        self.P_post = self.P.copy()
        self._log_likelihood = self._likelihood = self._mahalanobis = None

    def cross_variance(self, x, z, sigmas_f, sigmas_h):
        dx = self.residual_x(sigmas_f, x[None, :])
        dz = sigmas_h - z[None, :]
        return (dx * self.Wc[:, None]).T @ dz


def _ut_state(sigmas, Wm, Wc, noise_cov=None, mean_fn=None, residual_fn=None):
    """filterpy's ``unscented_transform`` for the state, vectorised (``mean_fn`` = the
    circular mean, ``residual_fn`` = the wrapped difference, applied to all rows at once)."""
    x = mean_fn(sigmas, Wm)
    y = residual_fn(sigmas, x[None, :])
    return x, (y * Wc[:, None]).T @ y + noise_cov


def _ut_plain(sigmas, Wm, Wc, noise):
    x = Wm @ sigmas
    y = sigmas - x[None, :]
    return x, (y * Wc[:, None]).T @ y + noise


def _angle_functions(angle_idx: np.ndarray):
    def residual_x(a, b):
        d = np.subtract(a, b)
        d[..., angle_idx] = _wrap(d[..., angle_idx])
        return d

    def state_add(a, b):
        s = np.add(a, b)
        s[..., angle_idx] = _wrap(s[..., angle_idx])
        return s

    def x_mean(sigmas, Wm):
        x = Wm @ sigmas
        a = sigmas[:, angle_idx]
        x[angle_idx] = np.arctan2(Wm @ np.sin(a), Wm @ np.cos(a))
        return x

    return residual_x, state_add, x_mean
