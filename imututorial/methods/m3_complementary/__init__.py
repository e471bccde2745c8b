"""Method 3: Young's complementary filter, "pure" and "perfect" (paper Sec. 3.3, Eqs. 14-16).

Per segment *i* (theory in the book's method-3 chapter; the authors' code in the matlab
reference §3.4):

* **high frequency**: the gyro prediction ``q⁻_j = q_{j-1} ⊗ exp(ω̄_j Δt)`` (Eq. 8 discretised),
  with ``ω`` the body-frame rate (our kinematics ``q̇ = ½ q ⊗ (0, ω)`` for ``q = q_wb``);
* **low frequency**: QUEST ``q^Q_j`` on the measured ``(g*, m)`` against the reference vectors
  (the optimum, or the authors' temporal continuity of
  :func:`imututorial.rotations.attitude.quest_sequence`: ``Params.quest_selection``);
* **fusion** (Eq. 14): ``q_j = normalise(q⁻_j + (q^Q_j − q⁻_j) / k)``, ``q^Q`` first sign-matched
  to ``q⁻`` (a no-op whenever both are continuous, which the authors relied on);
* **gravity estimate** (Eq. 15): ``g* = ã`` (*pure*) or ``g* = ã − a_lin`` (*perfect*), with the
  linear acceleration of the unit along the kinematic chain (Eq. 16),
  ``a_lin = R_ip a_joint + (S(ω̇) + S(ω)²) o`` (``o``: proximal joint → unit, unit frame;
  ``a_joint``: the parent's acceleration at the joint, zero at the shoulder).

The authors' ``youngmodel.m`` kinematics, ``q̇_S = ½ u ⊗ q_S`` with ``u = −ω``, is the same
equation: their Shuster quaternion ``q_S`` is the conjugate of ours (it maps reference to sensor
in Hamilton terms), and ``conj(½ q ⊗ (0, ω)) = ½ (0, −ω) ⊗ conj(q)``. The sign flip of the gyro
comes from the convention, not from the data.

:func:`orientation` runs one segment against any reference pair (e.g. ENU gravity and magnetic
north on the BROAD benchmark); :func:`track` runs the arm as the authors did: each segment
against its own N-pose vectors, then rotated into the reference unit's table frame by
``q_ref = QUEST(N-pose → g_ref, m_ref)`` (with the decoupled aiding: TRIAD, gravity exact, so
that this equals filtering against ``g_ref``, ``m_ref`` directly), upper arm first (its
acceleration at the elbow feeds the forearm), then forward kinematics (Eq. 7).

Causality: the authors pre-filter the gyro and its derivative with a **zero-phase** (forward-
backward, ``filtfilt``) 7th-order Butterworth. That is non-causal: every output depends on the
whole run, so such a run cannot be split and continued from a state (passing ``state`` raises).
``prefilter="causal"`` applies the same design forward only; ``None`` does not filter.

Engines (``engine=``, :func:`track` and :func:`orientation`): ``"filterpy"`` runs the plain
Python loops of this module (the ones the chapter reads; there is no filterpy filter in
method 3, the name is the methods' common one for the reference implementation), ``"fast"``
(the default) the same loops compiled (``imututorial.methods._fast.m3``). Both share the
setup before the loop and the assembly after it, and give the same estimate to rounding.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Literal

import numpy as np

from imututorial.conventions import MM_PER_M
from imututorial.errors import ConfigurationError
from imututorial.methods import aiding
from imututorial.methods.aiding import (
    GateState,
    MagGate,
    aided_attitude,
    horizontal_reference,
    rotate_inverse,
    triad_gravity_first,
)
from imututorial.methods.base import (
    ArmInput,
    MethodSpec,
    SegmentSignals,
    Trajectory,
    check_engine,
    register,
)
from imututorial.methods.kinematics import elbow_flexion_angle, forward_kinematics, link_vectors
from imututorial.rotations import quaternion as quat
from imututorial.rotations.attitude import PARALLEL_THRESHOLD, quest, quest_sequence

__all__ = [
    "Params",
    "SegmentEstimate",
    "SegmentState",
    "State",
    "orientation",
    "track",
    "track_perfect",
    "track_pure",
]

Variant = Literal["pure", "perfect"]
Prefilter = Literal["authors", "causal"] | None

#: The authors' sample period (100 Hz), at which their k is counted.
DT_AUTHORS = 0.01

#: engines of :func:`track` and :func:`orientation` (:data:`~imututorial.methods.base.ENGINES`),
#: the default first
ENGINES = ("fast", "filterpy")
_ENGINE_OWNER = "m3"


def tau_from_k(k: float, dt: float = DT_AUTHORS) -> float:
    """The time constant (s) of Eq. 14's gain ``1/k`` at sample period ``dt``:
    ``τ = −dt / ln(1 − 1/k)`` (``k = 1``: 0, every sample replaced by QUEST)."""
    if k == 1.0:
        return 0.0
    return -dt / math.log1p(-1.0 / k)


_TAU_PERFECT = tau_from_k(50.0)


@dataclass(frozen=True)
class Params:
    """Tunables of method 3 (see :meth:`paper` and :meth:`authors_code` for the presets).

    Attributes
    ----------
    variant
        ``"pure"``: ``g* = ã`` (linear acceleration neglected); ``"perfect"``: ``g* = ã − a_lin``
        with ``a_lin`` from the kinematic chain (Eqs. 15-16).
    tau
        Time constant of the fusion, s: Eq. 14's gain ``1/k`` is ``1 − exp(−Δt/τ)`` at the
        data's sample period ``Δt`` (:meth:`gain`), so each sample moves the estimate that
        fraction of the way to the QUEST attitude, a first-order low-pass of the QUEST error
        with time constant ``τ`` at any rate. The paper gives no value; the authors' code uses
        k = 100 (pure) and 50 (perfect) at their 100 Hz, i.e. ``τ = −0.01 s / ln(1 − 1/k)`` =
        0.995 s and 0.495 s.
    k
        Alternative way to give ``tau``: the authors' gain denominator *k* **at their 100 Hz**
        (``τ = −0.01 s / ln(1 − 1/k)``, k ≥ 1). When given it replaces ``tau`` and is then
        stored as ``None`` (``tau`` holds the value), so ``dataclasses.replace(p, k=200)``
        works; :meth:`k_at` gives the denominator at another sample period.
    prefilter
        Gyro and angular-acceleration low-pass: ``None`` (no filter), ``"authors"`` (zero-phase
        ``filtfilt``, **non-causal**, cannot continue from a state) or ``"causal"`` (the same
        Butterworth design applied forward only, ``sosfilt``, continuable).
    filter_order
        Butterworth order of the prefilter (authors: 7).
    gyro_cutoff_hz
        Cut-off per gyro axis (x, y, z) of the sensor frame, Hz (authors: 2.7, 9, 9, i.e.
        ``Wn = 0.054, 0.18`` at 100 Hz).
    omega_dot_cutoff_hz
        Cut-off of the angular acceleration ``ω̇`` (all axes), Hz (authors: 2.7).
    omega_dot
        How ``ω̇`` is differentiated from the (filtered) rate: ``"difference"``: the backward
        difference ``(ω_j − ω_{j−1})/Δt`` (the authors' ``[0, diff(u)/Δt]``; it lags by half a
        sample), or ``"three_point"``: the causal second-order backward difference
        ``(3ω_j − 4ω_{j−1} + ω_{j−2}) / (2Δt)``.
    integration
        Gyro prediction over ``(t_{j−1}, t_j]``: ``"euler"`` (the authors'
        ``normalise(q + ½ q ⊗ (0, ω_j) Δt)``), ``"exp"`` (exact for ``ω_j`` held) or
        ``"midpoint"`` (exact exponential with ``½(ω_{j−1} + ω_j)``, second-order accurate).
    quest_selection
        Which QUEST eigenvector is fused. ``"optimal"``: the maximum-eigenvalue one (Wahba's
        optimum), sign-matched to ``q⁻``; a sample whose ``|ĝ*·m̂|`` exceeds
        ``parallel_threshold`` is not fused (gyro prediction only). ``"authors"``: their
        ``questdebug`` continuity, the eigenvector nearest to the *previous QUEST output*, which
        is held (and fused) on nearly parallel samples; after a long hold this can lock onto a
        wrong eigenvector (it does on BROAD trial 2, dip ≈ 69°, ``|ĝ·m̂|`` ≈ 0.935 at rest and
        above 0.96 on 6 % of the samples: RMSE 80° against 1.7° with ``"optimal"``).
    parallel_threshold
        ``|ĝ*·m̂|`` above which g* and m are treated as parallel (authors: 0.96, 16.3°; 1.0
        disables the test).
    lever_arm_fraction
        Where each unit sits along its link, from the proximal joint (upper arm, forearm),
        fraction of the segment length: ``o = f · p⁰`` (authors: 1.0, 1.0, i.e. the unit at the
        distal joint; the nominal mounting of :mod:`imututorial.methods.nominal` is 0.5 and
        0.8). The forearm always attaches at the full upper-arm link (the elbow).
    parent_acceleration
        ``"rotated"``: the parent's acceleration at the joint is rotated into the child's unit
        frame with the current estimates (``R(q⁻_child)ᵀ R(q_parent)``: correct rigid-body
        kinematics; the forearm QUEST is then computed inside the loop); ``"authors"``: added
        without rotation, as ``youngmodel.m`` does (upper-arm frame components used as forearm
        ones).
    use_gyro_bias
        Subtract ``calibration.gyro_bias`` (rad/s) from the gyro in :func:`track` (the authors:
        no bias removal anywhere).
    initial
        First orientation of a fresh run: ``"identity"`` (the authors' ``QUEST(N, N)``: the run
        starts in the reference pose) or ``"quest"`` (the first QUEST output).
    magnetometer
        ``True`` (9D): use the field; ``False`` (6D): ignore it, the heading is the gyroscope's
        alone and the low-frequency attitude corrects the inclination only
        (:func:`~imututorial.methods.aiding.aided_attitude`). A run whose ``mag`` is ``None``
        is 6D whatever this says; a zero (or non-finite) field sample is treated as missing.
    aiding
        The low-frequency attitude fused by Eq. 14. ``"quest"``: QUEST of ``(g*, m)`` (the
        paper; the field tilts the inclination when it is disturbed); ``"decoupled"``: the
        prediction with its inclination corrected by ``g*`` exactly and its heading by the
        horizontal field (VQF's decoupling, Laidig & Seel 2023: the field cannot tilt the
        inclination). Samples without a usable field get the inclination correction only.
    mag_rejection
        Reject disturbed field samples with VQF's norm and dip rule
        (:class:`~imututorial.methods.aiding.MagGate`): a rejected sample is fused without the
        field (inclination only).
    mag_norm_tol, mag_dip_tol, mag_reject_timeout
        The rule's relative norm tolerance (0.1), dip tolerance (rad, 10°) and the seconds of
        uninterrupted rejection after which the current field becomes the reference (60 s).
    acc_lowpass_tau
        ``None`` (the paper) or a time constant, s: the gravity estimate ``g*`` is rotated into
        the reference frame with the prediction and low-passed there (first order) before it
        corrects the inclination, as VQF does with its ``tauAcc`` (Laidig & Seel 2023,
        Sec. 3.2). A linear acceleration that averages to zero then cancels; corrected angle
        by angle, it does not (on BROAD's fast translations, with peaks of 10 g, the angle
        made with the vertical is biased). Only with the aided loop (decoupled, 6D, rejection).
    rest_bias
        Estimate the gyroscope bias at rest (VQF's rest detection, Laidig & Seel 2023,
        Sec. 3.5): the gyro and the accelerometer are low-passed (``rest_filter_tau``, 0.5 s);
        once both have stayed within ``rest_gyro_th`` (2°/s, rad/s) and ``rest_acc_th``
        (0.5 m/s²) of their low-passed values for ``rest_min_time`` (1.5 s), the bias estimate
        follows the low-passed gyro with time constant ``rest_bias_tau`` (2 s) and is removed
        from every prediction. Only with the aided loop. A bias left in the gyro tilts the
        estimate by about bias × τ.
    rest_gyro_th, rest_acc_th, rest_min_time, rest_filter_tau, rest_bias_tau
        The rest detector's thresholds and times (VQF's defaults for the first three).
    """

    variant: Variant = "perfect"
    tau: float = _TAU_PERFECT
    k: float | None = None
    prefilter: Prefilter = None
    filter_order: int = 7
    gyro_cutoff_hz: tuple[float, float, float] = (2.7, 9.0, 9.0)
    omega_dot_cutoff_hz: float = 2.7
    omega_dot: Literal["difference", "three_point"] = "three_point"
    integration: Literal["euler", "exp", "midpoint"] = "midpoint"
    quest_selection: Literal["optimal", "authors"] = "optimal"
    parallel_threshold: float = PARALLEL_THRESHOLD
    lever_arm_fraction: tuple[float, float] = (1.0, 1.0)
    parent_acceleration: Literal["rotated", "authors"] = "rotated"
    use_gyro_bias: bool = False
    initial: Literal["identity", "quest"] = "quest"
    magnetometer: bool = True
    aiding: Literal["quest", "decoupled"] = "quest"
    mag_rejection: bool = False
    mag_norm_tol: float = 0.1
    mag_dip_tol: float = math.radians(10.0)
    mag_reject_timeout: float = 60.0
    acc_lowpass_tau: float | None = None
    rest_bias: bool = False
    rest_gyro_th: float = math.radians(2.0)
    rest_acc_th: float = 0.5
    rest_min_time: float = 1.5
    rest_filter_tau: float = 0.5
    rest_bias_tau: float = 2.0

    def __post_init__(self):
        def bad(name, value, allowed):
            raise ConfigurationError(f"Params.{name} must be one of {allowed}, got {value!r}")

        for name, allowed in (
            ("variant", ("pure", "perfect")),
            ("prefilter", (None, "authors", "causal")),
            ("omega_dot", ("difference", "three_point")),
            ("integration", ("euler", "exp", "midpoint")),
            ("parent_acceleration", ("rotated", "authors")),
            ("initial", ("identity", "quest")),
            ("quest_selection", ("optimal", "authors")),
        ):
            if getattr(self, name) not in allowed:
                bad(name, getattr(self, name), allowed)
        if self.k is not None:
            if not (math.isfinite(self.k) and self.k >= 1.0):
                raise ConfigurationError(f"Params.k must be a finite number ≥ 1, got {self.k!r}")
            object.__setattr__(self, "tau", tau_from_k(self.k))
            object.__setattr__(self, "k", None)
        if not (math.isfinite(self.tau) and self.tau >= 0.0):
            raise ConfigurationError(f"Params.tau must be a time ≥ 0 s, got {self.tau!r}")
        if self.aiding not in ("quest", "decoupled"):
            bad("aiding", self.aiding, ("quest", "decoupled"))
        for name in ("mag_norm_tol", "mag_dip_tol", "mag_reject_timeout"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigurationError(f"Params.{name} must be > 0, got {v!r}")
        for name in ("rest_gyro_th", "rest_acc_th", "rest_min_time", "rest_filter_tau"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigurationError(f"Params.{name} must be > 0, got {v!r}")
        if not (math.isfinite(self.rest_bias_tau) and self.rest_bias_tau > 0):
            raise ConfigurationError("Params.rest_bias_tau must be > 0 s")
        if self.acc_lowpass_tau is not None and not (
            math.isfinite(self.acc_lowpass_tau) and self.acc_lowpass_tau > 0
        ):
            raise ConfigurationError(
                f"Params.acc_lowpass_tau must be None or > 0 s, got {self.acc_lowpass_tau!r}"
            )
        if not (isinstance(self.filter_order, int) and self.filter_order >= 1):
            raise ConfigurationError("Params.filter_order must be a positive integer")
        cut = (*tuple(self.gyro_cutoff_hz), self.omega_dot_cutoff_hz)
        if len(cut) != 4 or not all(math.isfinite(c) and c > 0 for c in cut):
            raise ConfigurationError(
                "Params.gyro_cutoff_hz needs 3 positive cut-offs and omega_dot_cutoff_hz one"
            )
        if len(self.lever_arm_fraction) != 2 or not all(
            math.isfinite(f) for f in self.lever_arm_fraction
        ):
            raise ConfigurationError("Params.lever_arm_fraction needs 2 finite fractions")
        if not 0.0 <= self.parallel_threshold <= 1.0:
            raise ConfigurationError("Params.parallel_threshold must be in [0, 1]")

    @classmethod
    def paper(cls, variant: Variant = "perfect") -> Params:
        """Eqs. 14-16 as the paper states them, discretised accurately and causally.

        The paper gives no gain nor any pre-filter: *k* is the authors' (100 pure, 50
        perfect); no pre-filter; second-order ``ω̇`` and midpoint integration; the optimal
        QUEST eigenvector (no hold-and-follow continuity); the parent's acceleration rotated
        into the child frame; the units at the distal joints (the authors' lever arm: the
        paper's ``d_ip`` is the frame origin offset); start from the first QUEST output.
        """
        return cls(variant=variant, k=100.0 if variant == "pure" else 50.0)

    @classmethod
    def robust(cls, variant: Variant = "perfect") -> Params:
        """:meth:`paper` with the decoupled aiding, the magnetic disturbance rejection, the
        acceleration low-pass in the reference frame at VQF's default ``tauAcc`` = 3 s and the
        gyro bias estimated at rest (not in the paper: for recordings with a disturbed field,
        large accelerations and a gyro bias)."""
        return cls(
            variant=variant,
            k=100.0 if variant == "pure" else 50.0,
            aiding="decoupled",
            mag_rejection=True,
            acc_lowpass_tau=3.0,
            rest_bias=True,
        )

    def gain(self, dt: float) -> float:
        """Eq. 14's ``1/k`` at sample period ``dt`` (s): ``1 − exp(−dt/τ)``."""
        return 1.0 if self.tau == 0.0 else -math.expm1(-dt / self.tau)

    def k_at(self, dt: float) -> float:
        """Eq. 14's denominator *k* at sample period ``dt`` (s): ``1 / gain(dt)``."""
        return 1.0 / self.gain(dt)

    @classmethod
    def authors_code(cls, variant: Variant = "perfect") -> Params:
        """``youngmodel.m`` (matlab reference §3.4): k = 100 pure / 50 perfect, zero-phase
        ``filtfilt`` Butterworth(7) at 2.7/9/9 Hz on the gyro and 2.7 Hz on ``ω̇ = [0,
        diff(u)/Δt]``, Euler prediction with the current sample, ``questdebug`` continuity,
        unrotated parent acceleration, the units at the distal joints, start at identity (the
        N-pose)."""
        return cls(
            variant=variant,
            k=100.0 if variant == "pure" else 50.0,
            prefilter="authors",
            omega_dot="difference",
            integration="euler",
            parent_acceleration="authors",
            initial="identity",
            quest_selection="authors",
        )


@dataclass(frozen=True, eq=False)
class SegmentState:
    """The filter state of one segment after its last sample (pass it to continue a run).

    Attributes
    ----------
    q : (4,)
        Last output ``q_ref_sensor`` (w, x, y, z).
    q_quest : (4,)
        Last QUEST output (the continuity reference).
    omega_history : (2, 3) rad/s
        The (filtered) rates of the last two samples, oldest first (NaN rows: not available).
    zi_gyro, zi_omega_dot : (sections, 2, 3) or None
        ``sosfilt`` states of the causal prefilter (per axis in the last dimension).
    n_samples
        Samples processed so far.
    gate
        The magnetic gate's memory (``mag_rejection``), else ``None``.
    acc_lp : (3,) or None
        The low-passed acceleration in the reference frame (``acc_lowpass_tau``).
    rest : (10,) or None
        The rest detector (``rest_bias``): low-passed gyro (3) and acceleration (3), the time
        at rest so far (s), the gyro bias estimate (3, rad/s).
    """

    q: np.ndarray
    q_quest: np.ndarray
    omega_history: np.ndarray
    zi_gyro: np.ndarray | None = None
    zi_omega_dot: np.ndarray | None = None
    n_samples: int = 0
    gate: GateState | None = None
    acc_lp: np.ndarray | None = None
    rest: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class State:
    """State of :func:`track`: one :class:`SegmentState` per arm segment."""

    upper_arm: SegmentState
    forearm: SegmentState


@dataclass(frozen=True, eq=False)
class SegmentEstimate:
    """Result of :func:`orientation` for one segment.

    Attributes
    ----------
    q : (n, 4)
        ``q_ref_sensor`` (w, x, y, z): unit frame → the frame of the reference vectors.
    q_quest : (n, 4)
        The QUEST (low-frequency) attitudes (``quest_selection="authors"``: sign-continuous;
        ``"optimal"``: the optimum, sign as returned by the eigen-solver).
    held : (n,) bool
        g* and m nearly parallel: the previous QUEST output was held and fused (authors) or
        the sample was not fused (optimal).
    omega, omega_dot : (n, 3)
        The (pre-filtered) rate, rad/s, and its derivative, rad/s², that were used.
    a_lin : (n, 3) or None
        The linear acceleration removed from the accelerometer (perfect variant), m/s².
    state
        :class:`SegmentState` after the last sample, or ``None`` with the non-causal
        ``prefilter="authors"`` (such a run cannot be continued).
    """

    q: np.ndarray
    q_quest: np.ndarray
    held: np.ndarray
    omega: np.ndarray
    omega_dot: np.ndarray
    a_lin: np.ndarray | None
    state: SegmentState | None


# ---------------------------------------------------------------------------- rates
def _butter(order: int, cutoff_hz: float, dt: float, output: str):
    wn = 2.0 * cutoff_hz * dt  # cut-off / Nyquist
    if not 0.0 < wn < 1.0:
        raise ConfigurationError(
            f"prefilter cut-off {cutoff_hz} Hz is not below the Nyquist frequency {0.5 / dt:g} Hz"
        )
    design = _butter_design(int(order), float(wn), output)  # copies: scipy may write to them
    return tuple(a.copy() for a in design) if isinstance(design, tuple) else design.copy()


@functools.lru_cache(maxsize=64)
def _butter_design(order: int, wn: float, output: str):
    """``scipy.signal.butter``, designed once per (order, cut-off, output): the design costs
    more than filtering a short run (the cached arrays are read-only; :func:`_butter` copies)."""
    from scipy.signal import butter

    design = butter(order, wn, output=output)
    for a in design if isinstance(design, tuple) else (design,):
        a.flags.writeable = False
    return design


def _zero_phase(x: np.ndarray, cutoffs, order: int, dt: float) -> np.ndarray:
    """The authors' ``filtfilt(b, a, x)`` per column (MATLAB's pad length 3·(order))."""
    from scipy.signal import filtfilt

    out = np.empty_like(x)
    for c, fc in enumerate(cutoffs):
        b, a = _butter(order, fc, dt, "ba")
        padlen = 3 * (max(len(a), len(b)) - 1)
        if x.shape[0] <= padlen:
            raise ConfigurationError(
                f"prefilter='authors' needs more than {padlen} samples, got {x.shape[0]}"
            )
        out[:, c] = filtfilt(b, a, x[:, c], padlen=padlen)
    return out


def _causal(x: np.ndarray, cutoffs, order: int, dt: float, zi: np.ndarray | None):
    """Forward-only Butterworth per column; ``zi`` (sections, 2, 3), steady state if None."""
    from scipy.signal import sosfilt, sosfilt_zi

    out = np.empty_like(x)
    zo = []
    for c, fc in enumerate(cutoffs):
        sos = _butter(order, fc, dt, "sos")
        z0 = sosfilt_zi(sos) * x[0, c] if zi is None else zi[..., c]
        out[:, c], zf = sosfilt(sos, x[:, c], zi=z0)
        zo.append(zf)
    return out, np.stack(zo, axis=-1)


def _rates(gyro: np.ndarray, params: Params, dt: float, state: SegmentState | None):
    """Filtered rate (n, 3), its derivative (n, 3), the rate before row 0 (3,) or NaN, and
    the new filter states."""
    n = gyro.shape[0]
    zi_g = zi_d = None
    if params.prefilter == "authors":
        omega = _zero_phase(gyro, params.gyro_cutoff_hz, params.filter_order, dt)
    elif params.prefilter == "causal":
        omega, zi_g = _causal(
            gyro,
            params.gyro_cutoff_hz,
            params.filter_order,
            dt,
            None if state is None else state.zi_gyro,
        )
    else:
        omega = gyro.copy()
    hist = np.full((2, 3), np.nan) if state is None else state.omega_history
    ext = np.concatenate([hist, omega])  # rows 0, 1: samples −2, −1
    d1 = (ext[2:] - ext[1:-1]) / dt
    if params.omega_dot == "three_point":
        d2 = (3.0 * ext[2:] - 4.0 * ext[1:-1] + ext[:-2]) / (2.0 * dt)
        d = np.where(np.isnan(d2), d1, d2)
    else:
        d = d1
    omega_dot = np.where(np.isnan(d), 0.0, d)  # the first sample of a run: 0 (authors)
    if params.prefilter == "authors":
        omega_dot = _zero_phase(
            omega_dot, (params.omega_dot_cutoff_hz,) * 3, params.filter_order, dt
        )
    elif params.prefilter == "causal":
        omega_dot, zi_d = _causal(
            omega_dot,
            (params.omega_dot_cutoff_hz,) * 3,
            params.filter_order,
            dt,
            None if state is None else state.zi_omega_dot,
        )
    new_hist = ext[-2:].copy() if n else hist.copy()
    return omega, omega_dot, ext[1], new_hist, zi_g, zi_d


def _increments(omega: np.ndarray, omega_prev: np.ndarray, params: Params, dt: float):
    """Right-multiplied increments dq_j (n, 4): ``q⁻_j = normalise(q_{j−1} ⊗ dq_j)``."""
    if params.integration == "euler":  # q + ½ q ⊗ (0, ω) Δt = q ⊗ (1, ½ ω Δt)
        return np.concatenate([np.ones((omega.shape[0], 1)), 0.5 * dt * omega], axis=1)
    w = omega
    if params.integration == "midpoint":
        prev = np.concatenate([omega_prev[None], omega[:-1]])
        w = np.where(np.isnan(prev), omega, 0.5 * (prev + omega))
    return quat.exp(w * dt)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.cross(a, b)


def _chain_term(omega: np.ndarray, omega_dot: np.ndarray, o: np.ndarray) -> np.ndarray:
    """``(S(ω̇) + S(ω)²) o`` (n, 3): acceleration of the point ``o`` relative to the joint."""
    return _cross(omega_dot, o) + _cross(omega, _cross(omega, o))


# ---------------------------------------------------------------------------- one segment
def _check_refs(g_ref, m_ref) -> np.ndarray:
    if m_ref is None:  # 6D: a horizontal stand-in (aiding.horizontal_reference)
        m_ref = horizontal_reference(g_ref, None)[1]
    refs = np.array([np.asarray(g_ref, float).reshape(-1), np.asarray(m_ref, float).reshape(-1)])
    if refs.shape != (2, 3) or not np.isfinite(refs).all():
        raise ConfigurationError("g_ref and m_ref must be finite 3-vectors")
    nrm = np.linalg.norm(refs, axis=1, keepdims=True)
    if np.any(nrm == 0):
        raise ConfigurationError("g_ref and m_ref must be non-zero")
    return refs / nrm


def _series(a, n: int, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.shape != (n, 3) or not np.isfinite(a).all():
        raise ConfigurationError(f"{name}: expected finite ({n}, 3), got shape {a.shape}")
    return a


def orientation(
    signals: SegmentSignals,
    g_ref: np.ndarray,
    m_ref: np.ndarray,
    params: Params | None = None,
    *,
    dt: float,
    state: SegmentState | None = None,
    a_lin: np.ndarray | None = None,
    lever_arm: np.ndarray | None = None,
    a_parent: np.ndarray | None = None,
    gyro_bias: np.ndarray | None = None,
    engine: str = ENGINES[0],
) -> SegmentEstimate:
    """The complementary filter on one unit: ``q_ref_sensor`` per sample.

    Parameters
    ----------
    signals
        The unit's acc (m/s², specific force), gyro (rad/s), mag (offset removed), sensor frame.
    g_ref, m_ref : (3,)
        Gravity (pointing **up**, like the accelerometer at rest) and magnetic field in the
        reference frame, any scale: e.g. the segment's N-pose means (as :func:`track`), or ENU
        ``(0, 0, 1)`` and ``(0, cos I, −sin I)``.
    params
        Default ``Params()``; ``params.variant == "perfect"`` needs ``a_lin`` or ``lever_arm``.
    dt
        Sample period, s.
    state
        :class:`SegmentState` from a previous call: continue that run (not with
        ``prefilter="authors"``, which is non-causal).
    a_lin : (n, 3) m/s², optional
        Perfect variant: the unit's linear acceleration in its frame, used as given
        (``g* = ã − a_lin``; ``lever_arm`` and ``a_parent`` must then be None).
    lever_arm : (3,) m, optional
        Perfect variant: the unit relative to the segment's proximal joint, sensor frame;
        ``a_lin = (S(ω̇) + S(ω)²) o`` from the filtered rates, plus the parent term.
    a_parent : (n, 3) m/s², optional
        Acceleration of the proximal joint. With ``params.parent_acceleration == "rotated"``
        it is in the **reference frame** of ``g_ref``, ``m_ref`` and is rotated into the sensor
        frame with the current prediction ``q⁻`` (QUEST then runs inside the loop); with
        ``"authors"`` it is taken as sensor-frame components and added as is.
    gyro_bias : (3,) rad/s, optional
        Subtracted from the gyro.
    engine
        ``"fast"`` (the default: the per-sample loop compiled) or ``"filterpy"`` (the plain
        Python and numpy loops this module shows); the same estimate to rounding.

    Returns
    -------
    SegmentEstimate
    """
    check_engine(_ENGINE_OWNER, engine, ENGINES)
    p = Params() if params is None else params
    if not (isinstance(dt, float | int) and math.isfinite(dt) and dt > 0):
        raise ConfigurationError(f"dt must be a positive number of seconds, got {dt!r}")
    dt = float(dt)
    if state is not None and p.prefilter == "authors":
        raise ConfigurationError(
            "prefilter='authors' is the non-causal zero-phase filtfilt of youngmodel.m: each "
            "output depends on the whole run, so a run cannot be continued from a state. "
            "Process the run in one call, or use prefilter='causal' (or None)."
        )
    if state is not None and not isinstance(state, SegmentState):
        raise ConfigurationError(f"state must be a SegmentState, got {type(state).__name__}")
    refs = _check_refs(g_ref, m_ref)
    n = signals.n_samples
    gyro = np.array(signals.gyro, dtype=float)
    if gyro_bias is not None:
        gyro = gyro - np.asarray(gyro_bias, dtype=float).reshape(3)
    acc = np.asarray(signals.acc, dtype=float)
    mag = None if signals.mag is None else np.asarray(signals.mag, dtype=float)
    if p.variant == "pure" and any(x is not None for x in (a_lin, lever_arm, a_parent)):
        raise ConfigurationError("the pure variant takes no a_lin, lever_arm or a_parent")
    if p.variant == "perfect":
        if a_lin is None and lever_arm is None:
            raise ConfigurationError(
                "the perfect variant needs the linear acceleration: pass a_lin (n, 3) or the "
                "lever_arm (3,) of the unit (and a_parent for a child segment)"
            )
        if a_lin is not None and (lever_arm is not None or a_parent is not None):
            raise ConfigurationError("pass either a_lin or lever_arm (+ a_parent), not both")
    if n == 0:
        e4, e3 = np.empty((0, 4)), np.empty((0, 3))
        return SegmentEstimate(e4, e4, np.zeros(0, bool), e3, e3, None, state)

    omega, omega_dot, omega_prev, hist, zi_g, zi_d = _rates(gyro, p, dt, state)
    dq = _increments(omega, omega_prev, p, dt)

    rotate_in_loop = False
    a_rot = None
    if p.variant == "perfect":
        if a_lin is not None:
            lin = _series(a_lin, n, "a_lin")
        else:
            o = np.asarray(lever_arm, dtype=float).reshape(3)
            lin = _chain_term(omega, omega_dot, o)
            if a_parent is not None:
                a_par = _series(a_parent, n, "a_parent")
                if p.parent_acceleration == "authors":
                    lin = lin + a_par
                else:
                    rotate_in_loop = True
                    a_rot = a_par
        g_star = acc - lin
    else:
        lin = None
        g_star = acc

    fresh = state is None
    gain = p.gain(dt)
    gate_state = None
    acc_lp = None
    rest = None
    use_mag = p.magnetometer and mag is not None
    missing = use_mag and not (np.isfinite(mag).all() and np.linalg.norm(mag, axis=1).min() > 0)
    fast = None
    if engine == "fast":
        from . import _fast as fast
    if not use_mag or missing or p.aiding == "decoupled" or p.mag_rejection:
        q, qq, held, gate_state, acc_lp, rest = (fast.aided if fast else _loop_aided)(
            g_star, mag if use_mag else None, a_rot, refs, dq, p, state, gain, dt, omega
        )
    elif rotate_in_loop:
        loop = fast.rotated if fast else _loop_rotated
        q, qq, held = loop(g_star, mag, a_rot, refs, dq, p, state, gain)
    else:
        q, qq, held = _quest_then_fuse(g_star, mag, refs, dq, p, state, gain, fast)
    new_state = None
    if p.prefilter != "authors":
        new_state = SegmentState(
            q=q[-1].copy(),
            q_quest=qq[-1].copy(),
            omega_history=hist,
            zi_gyro=zi_g,
            zi_omega_dot=zi_d,
            n_samples=(0 if fresh else state.n_samples) + n,
            gate=gate_state,
            acc_lp=acc_lp,
            rest=rest,
        )
    return SegmentEstimate(q, qq, held, omega, omega_dot, lin, new_state)


def _quest_then_fuse(g_star, mag, refs, dq, p: Params, state, gain: float, fast=None):
    """QUEST of every sample (:func:`~imututorial.rotations.attitude.quest_sequence`: the optimum,
    or the authors' continuity), then the fusion loop: ``(q, q_quest, held)``. ``fast``: the
    fast engine's module (its compiled QUEST sequence and loop), or None (this module's)."""
    body = np.stack([g_star, mag], axis=1)
    sequence = quest_sequence if fast is None else fast.quest_sequence
    if p.quest_selection == "authors":
        qq, held = sequence(
            body,
            refs,
            continuity=True,
            parallel_threshold=p.parallel_threshold,
            start_index=1 if state is None else 0,
            q_previous=None if state is None else state.q_quest,
        )
        skip = None
    else:
        qq, _ = sequence(body, refs, continuity=False)
        unit = body / np.linalg.norm(body, axis=-1, keepdims=True)
        held = np.abs(np.einsum("ij,ij->i", unit[:, 0], unit[:, 1])) > p.parallel_threshold
        skip = held
    loop = _loop_fuse if fast is None else fast.fuse
    return loop(qq, dq, p, state, skip, gain), qq, held


def _initial(p: Params, q_quest0: np.ndarray) -> tuple[float, float, float, float]:
    if p.initial == "identity":
        return 1.0, 0.0, 0.0, 0.0
    w, x, y, z = (float(v) for v in q_quest0)
    return w, x, y, z


def _zero_vector_error(j: int) -> ConfigurationError:
    """The error of a sample whose ``g*`` or ``m`` is zero or non-finite (both engines)."""
    return ConfigurationError(f"sample {j}: zero or non-finite g* or m")


def _blend(q_pred, q_meas, g: float) -> tuple[float, float, float, float]:
    """Eq. 14 for one sample: ``normalise(q⁻ + (q^Q − q⁻) g)``, ``q^Q`` first sign-matched to
    ``q⁻`` (the normalised linear interpolation of the two, plain floats)."""
    pw, px, py, pz = q_pred
    qw, qx, qy, qz = q_meas
    if qw * pw + qx * px + qy * py + qz * pz < 0.0:
        qw, qx, qy, qz = -qw, -qx, -qy, -qz
    w = pw + (qw - pw) * g
    x = px + (qx - px) * g
    y = py + (qy - py) * g
    z = pz + (qz - pz) * g
    s = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    return w * s, x * s, y * s, z * s


def _loop_fuse(
    qq: np.ndarray,
    dq: np.ndarray,
    p: Params,
    state: SegmentState | None,
    skip: np.ndarray | None,
    g: float,
) -> np.ndarray:
    """Predict and fuse with precomputed QUEST attitudes (plain floats: the lean loop);
    samples flagged in ``skip`` keep the prediction; ``g`` is the gain ``1/k``."""
    n = qq.shape[0]
    out = np.empty((n, 4))
    qql = qq.tolist()
    dql = dq.tolist()
    skl = [False] * n if skip is None else skip.tolist()
    j0 = 0
    if state is None:
        w, x, y, z = _initial(p, qq[0])
        out[0] = (w, x, y, z)
        j0 = 1
    else:
        w, x, y, z = (float(v) for v in state.q)
    sqrt = math.sqrt
    for j in range(j0, n):
        a, b, c, d = dql[j]
        # q⁻ = q ⊗ dq
        pw = w * a - x * b - y * c - z * d
        px = w * b + x * a + y * d - z * c
        py = w * c - x * d + y * a + z * b
        pz = w * d + x * c - y * b + z * a
        s = 1.0 / sqrt(pw * pw + px * px + py * py + pz * pz)
        pw, px, py, pz = pw * s, px * s, py * s, pz * s
        if skl[j]:
            w, x, y, z = pw, px, py, pz
            out[j] = (w, x, y, z)
            continue
        w, x, y, z = _blend((pw, px, py, pz), qql[j], g)
        out[j] = (w, x, y, z)
    return out


def _davenport(gb, mb, gr, mr) -> np.ndarray:
    """Davenport's K (4, 4) (our convention, equal weights) from unit 3-tuples."""
    B = [[gr[i] * gb[j] + mr[i] * mb[j] for j in range(3)] for i in range(3)]
    sig = B[0][0] + B[1][1] + B[2][2]
    zx = (gb[1] * gr[2] - gb[2] * gr[1]) + (mb[1] * mr[2] - mb[2] * mr[1])
    zy = (gb[2] * gr[0] - gb[0] * gr[2]) + (mb[2] * mr[0] - mb[0] * mr[2])
    zz = (gb[0] * gr[1] - gb[1] * gr[0]) + (mb[0] * mr[1] - mb[1] * mr[0])
    s01, s02, s12 = B[0][1] + B[1][0], B[0][2] + B[2][0], B[1][2] + B[2][1]
    return np.array(
        [
            [sig, zx, zy, zz],
            [zx, 2 * B[0][0] - sig, s01, s02],
            [zy, s01, 2 * B[1][1] - sig, s12],
            [zz, s02, s12, 2 * B[2][2] - sig],
        ]
    )


def _loop_rotated(g_meas, mag, a_ref, refs, dq, p: Params, state: SegmentState | None, g: float):
    """CF whose QUEST input needs the prediction: the parent's acceleration (reference frame)
    is rotated into the sensor frame by ``q⁻`` each sample, then QUEST with continuity."""
    n = g_meas.shape[0]
    out = np.empty((n, 4))
    qq_out = np.empty((n, 4))
    held = np.zeros(n, dtype=bool)
    gr = tuple(refs[0].tolist())
    mr = tuple(refs[1].tolist())
    gl, ml, al, dql = g_meas.tolist(), mag.tolist(), a_ref.tolist(), dq.tolist()
    thr = p.parallel_threshold
    authors = p.quest_selection == "authors"
    sqrt = math.sqrt
    eigh = np.linalg.eigh
    if state is None:
        q_cf = None
        q_prev_quest = None
    else:
        q_cf = tuple(float(v) for v in state.q)
        q_prev_quest = np.array(state.q_quest, dtype=float)
    for j in range(n):
        if q_cf is None:
            pw, px, py, pz = 1.0, 0.0, 0.0, 0.0  # no prediction yet (see below)
        else:
            w, x, y, z = q_cf
            a, b, c, d = dql[j]
            pw = w * a - x * b - y * c - z * d
            px = w * b + x * a + y * d - z * c
            py = w * c - x * d + y * a + z * b
            pz = w * d + x * c - y * b + z * a
            s = 1.0 / sqrt(pw * pw + px * px + py * py + pz * pz)
            pw, px, py, pz = pw * s, px * s, py * s, pz * s
        # the parent's acceleration in the sensor frame: R(q⁻)ᵀ a
        ax, ay, az = al[j]
        tx = 2.0 * (py * az - pz * ay)
        ty = 2.0 * (pz * ax - px * az)
        tz = 2.0 * (px * ay - py * ax)
        sx = ax - pw * tx + (py * tz - pz * ty)
        sy = ay - pw * ty + (pz * tx - px * tz)
        sz = az - pw * tz + (px * ty - py * tx)
        gx, gy, gz = gl[j]
        gx, gy, gz = gx - sx, gy - sy, gz - sz
        mx, my, mz = ml[j]
        ng = sqrt(gx * gx + gy * gy + gz * gz)
        nm = sqrt(mx * mx + my * my + mz * mz)
        if ng == 0.0 or nm == 0.0 or not math.isfinite(ng + nm):
            raise _zero_vector_error(j)
        gb = (gx / ng, gy / ng, gz / ng)
        mb = (mx / nm, my / nm, mz / nm)
        continuous = authors and q_prev_quest is not None
        parallel = abs(gb[0] * mb[0] + gb[1] * mb[1] + gb[2] * mb[2]) > thr
        if continuous and parallel:
            qQ = q_prev_quest
            held[j] = True
        else:
            _, V = eigh(_davenport(gb, mb, gr, mr))
            if continuous:
                dots = q_prev_quest @ V
                i = int(np.argmax(np.abs(dots)))
                qQ = V[:, i] if dots[i] >= 0 else -V[:, i]
            else:
                qQ = V[:, -1] if V[0, -1] >= 0 else -V[:, -1]
        q_prev_quest = qQ
        qq_out[j] = qQ
        qw, qx, qy, qz = qQ.tolist()
        if q_cf is None:
            # first sample of a fresh run: the initial orientation, no fusion
            w, x, y, z = _initial(p, qQ)
        elif parallel and not authors:
            held[j] = True  # not fused: the prediction
            w, x, y, z = pw, px, py, pz
        else:
            w, x, y, z = _blend((pw, px, py, pz), (qw, qx, qy, qz), g)
        q_cf = (w, x, y, z)
        out[j] = q_cf
    return out, qq_out, held


def _loop_aided(
    g_meas,
    mag,
    a_ref,
    refs,
    dq,
    p: Params,
    state: SegmentState | None,
    g: float,
    dt: float,
    omega=None,
):
    """CF whose low-frequency attitude is built from the prediction (6D, decoupled 9D, gated
    field): per sample ``q⁻``, the parent's acceleration rotated into the sensor frame (if
    any), the field gated (``mag_rejection``), then the measurement (QUEST of ``(g*, m)`` for
    an accepted field with ``aiding="quest"``, else
    :func:`~imututorial.methods.aiding.aided_attitude`) fused by Eq. 14 with gain ``g``.
    ``held`` marks the samples fused without the field."""
    n = g_meas.shape[0]
    out = np.empty((n, 4))
    qq_out = np.empty((n, 4))
    held = np.zeros(n, dtype=bool)
    su = _aided_setup(g_meas, mag, refs, p, state, dt, omega)
    up, north, gr, mr, gate = su.up, su.north, su.gr, su.mr, su.gate
    gl, dql = g_meas.tolist(), dq.tolist()
    ml = None if mag is None else mag.tolist()
    al = None if a_ref is None else a_ref.tolist()
    quest_fuse, thr = su.quest_fuse, su.thr
    acc_lp, acc_lp_ready, acc_alpha = su.acc_lp, su.acc_lp_ready, su.acc_alpha
    sqrt = math.sqrt
    q_cf = None if state is None else tuple(float(v) for v in state.q)
    use_rest = su.rest is not None
    if use_rest:
        wl = omega.tolist()
        r_alpha, b_alpha, thg2, tha2 = su.r_alpha, su.b_alpha, su.thg2, su.tha2
        rs = su.rest
        lg, la, t_rest, bias = rs[0:3], rs[3:6], rs[6], rs[7:10]
    for j in range(n):
        if use_rest:
            # VQF's rest detection (Laidig & Seel 2023, Sec. 3.5): the gyro and the
            # accelerometer stay near their low-passed values for rest_min_time
            wj, aj = wl[j], gl[j]
            lg = [lg[i] + r_alpha * (wj[i] - lg[i]) for i in range(3)]
            la = [la[i] + r_alpha * (aj[i] - la[i]) for i in range(3)]
            dg = sum((wj[i] - lg[i]) ** 2 for i in range(3))
            da = sum((aj[i] - la[i]) ** 2 for i in range(3))
            t_rest = t_rest + dt if (dg < thg2 and da < tha2) else 0.0
            if t_rest >= p.rest_min_time:
                bias = [bias[i] + b_alpha * (lg[i] - bias[i]) for i in range(3)]
        if q_cf is None:
            pq = (1.0, 0.0, 0.0, 0.0)
        else:
            w, x, y, z = q_cf
            a, b, c, d = dql[j]
            if use_rest:  # dq ⊗ exp(−b Δt), to first order in the bias
                hb0, hb1, hb2 = -0.5 * dt * bias[0], -0.5 * dt * bias[1], -0.5 * dt * bias[2]
                a, b, c, d = (
                    a - b * hb0 - c * hb1 - d * hb2,
                    a * hb0 + b + c * hb2 - d * hb1,
                    a * hb1 - b * hb2 + c + d * hb0,
                    a * hb2 + b * hb1 - c * hb0 + d,
                )
            pw = w * a - x * b - y * c - z * d
            px = w * b + x * a + y * d - z * c
            py = w * c - x * d + y * a + z * b
            pz = w * d + x * c - y * b + z * a
            s = 1.0 / sqrt(pw * pw + px * px + py * py + pz * pz)
            pq = (pw * s, px * s, py * s, pz * s)
        gx, gy, gz = gl[j]
        if al is not None:
            sx, sy, sz = rotate_inverse(pq, tuple(al[j]))
            gx, gy, gz = gx - sx, gy - sy, gz - sz
        g_raw = (gx, gy, gz)
        if acc_lp is not None and q_cf is not None:
            # VQF's acceleration low-pass in the reference frame: the mean of a zero-mean
            # linear acceleration vanishes, the mean of the angles it makes does not (a fresh
            # run starts it below, from its first attitude)
            aw = aiding.rotate(pq, (gx, gy, gz))
            if not acc_lp_ready:
                acc_lp = list(aw)
                acc_lp_ready = True
            else:
                acc_lp = [acc_lp[i] + acc_alpha * (aw[i] - acc_lp[i]) for i in range(3)]
            gx, gy, gz = rotate_inverse(pq, tuple(acc_lp))
        m = None
        if ml is not None:
            m = tuple(ml[j])
            mx, my, mz = m
            nm = mx * mx + my * my + mz * mz
            if not (nm > 0.0 and math.isfinite(nm)):
                m = None
            elif gate is not None and q_cf is not None:
                if not gate.accept(m, rotate_inverse(pq, up)):
                    m = None
        qm = None
        if m is not None and quest_fuse:
            ng = sqrt(gx * gx + gy * gy + gz * gz)
            if ng > 0.0:
                gb = (gx / ng, gy / ng, gz / ng)
                nm = sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2])
                mb = (m[0] / nm, m[1] / nm, m[2] / nm)
                if abs(gb[0] * mb[0] + gb[1] * mb[1] + gb[2] * mb[2]) <= thr:
                    _, V = np.linalg.eigh(_davenport(gb, mb, gr, mr))
                    qm = tuple(V[:, -1].tolist())
                    if qm[0] * pq[0] + qm[1] * pq[1] + qm[2] * pq[2] + qm[3] * pq[3] < 0.0:
                        qm = (-qm[0], -qm[1], -qm[2], -qm[3])
            if qm is None:
                m = None
        partial = False
        if qm is None:
            if q_cf is None and m is None:
                # a fresh 6D start: the inclination of the first sample, heading zero
                qm = aided_attitude((1.0, 0.0, 0.0, 0.0), (gx, gy, gz), None, up, north)
            elif q_cf is None:
                qm = aided_attitude(pq, (gx, gy, gz), m, up, north)
            else:
                # each correction by its own fraction g (aided_attitude's gain)
                qm = aided_attitude(pq, (gx, gy, gz), m, up, north, g)
                partial = True
        held[j] = m is None
        qq_out[j] = qm
        if q_cf is None:
            w, x, y, z = _initial(p, np.array(qm))
            if gate is not None and ml is not None:
                gate.accept(tuple(ml[j]), rotate_inverse((w, x, y, z), up))
            if acc_lp is not None:
                # the low-pass starts from the first sample in the reference frame of the
                # first attitude (not of the identity: the estimate must not depend on which
                # reference frame the filter runs in)
                acc_lp = list(aiding.rotate((w, x, y, z), g_raw))
                acc_lp_ready = True
        elif partial:
            w, x, y, z = qm
        else:
            w, x, y, z = _blend(pq, qm, g)
        q_cf = (w, x, y, z)
        out[j] = q_cf
    rest = [*lg, *la, t_rest, *bias] if use_rest else None
    return (
        out,
        qq_out,
        held,
        *_aided_result(None if gate is None else gate.state, acc_lp, acc_lp_ready, rest),
    )


@dataclass(frozen=True)
class _AidedSetup:
    """What the aided loop starts from (both engines): the references (unit up, horizontal
    north, unit g_ref, m_ref as float tuples), the magnetic gate, the fusion options, the
    acceleration low-pass and the rest detector's memory (``rest`` None: no rest bias)."""

    up: tuple
    north: tuple
    gr: tuple
    mr: tuple
    gate: MagGate | None
    quest_fuse: bool
    thr: float
    acc_alpha: float
    acc_lp: list | None
    acc_lp_ready: bool
    r_alpha: float
    b_alpha: float
    thg2: float
    tha2: float
    rest: list | None


def _aided_setup(g_meas, mag, refs, p: Params, state: SegmentState | None, dt: float, omega):
    """The :class:`_AidedSetup` of a run: from ``state`` when it continues one, else fresh
    (the rest detector's low-passes start at the first sample)."""
    n = g_meas.shape[0]
    up, north = horizontal_reference(refs[0], refs[1] if mag is not None else None)
    gate = None
    if p.mag_rejection and mag is not None:
        gate = MagGate(
            p.mag_norm_tol,
            p.mag_dip_tol,
            p.mag_reject_timeout,
            dt,
            None if state is None else state.gate,
        )
    acc_lp = None
    acc_lp_ready = False
    acc_alpha = 0.0
    if p.acc_lowpass_tau is not None:
        acc_alpha = -math.expm1(-dt / p.acc_lowpass_tau)
        acc_lp = [0.0, 0.0, 0.0]
        if state is not None and state.acc_lp is not None:
            acc_lp = [float(v) for v in state.acc_lp]
            acc_lp_ready = True
    rest = None
    r_alpha = b_alpha = thg2 = tha2 = 0.0
    if p.rest_bias and omega is not None:
        r_alpha = -math.expm1(-dt / p.rest_filter_tau)
        b_alpha = -math.expm1(-dt / p.rest_bias_tau)
        thg2, tha2 = p.rest_gyro_th**2, p.rest_acc_th**2
        if state is not None and state.rest is not None:
            rest = [float(v) for v in state.rest]
        else:
            rest = (
                [*omega[0].tolist(), *g_meas[0].tolist(), 0.0, 0.0, 0.0, 0.0] if n else [0.0] * 10
            )
    return _AidedSetup(
        up,
        north,
        tuple(refs[0].tolist()),
        tuple(refs[1].tolist()),
        gate,
        p.aiding == "quest",
        p.parallel_threshold,
        acc_alpha,
        acc_lp,
        acc_lp_ready,
        r_alpha,
        b_alpha,
        thg2,
        tha2,
        rest,
    )


def _aided_result(gate_state: GateState | None, acc_lp, acc_lp_ready: bool, rest):
    """The aided loop's memories as :class:`SegmentState` fields (both engines)."""
    lp = np.array(acc_lp, dtype=float) if acc_lp_ready else None
    return gate_state, lp, None if rest is None else np.array(rest, dtype=float)


# ---------------------------------------------------------------------------- the arm
def _method_name(p: Params) -> str:
    return f"m3-{p.variant}"


def track(
    arm: ArmInput,
    params: Params | None = None,
    state: State | None = None,
    *,
    engine: str = ENGINES[0],
) -> Trajectory:
    """Method 3 on one arm: upper arm, then forearm, then forward kinematics (Eq. 7).

    Each segment is filtered against its own N-pose vectors (``calibration.g_npose``,
    ``m_npose``), so its estimate is ``q_N,sensor`` (identity in the N-pose), then expressed in
    the reference unit's table frame: ``q_ws = q_ref ⊗ q_N,sensor`` with ``q_ref`` = QUEST of the
    N-pose vectors against ``calibration.g_ref``, ``m_ref`` (the authors' ``q_ref``; with the
    decoupled aiding or 6D: the TRIAD rule of ``_npose_to_reference``). With the
    perfect variant the upper arm's acceleration at the elbow, ``(S(ω̇) + S(ω)²) p⁰_ua``, is the
    forearm's parent term (rotated with the estimates, or unrotated as the authors).

    Returns a :class:`~imututorial.arm.Trajectory` in that frame, elbow and wrist in mm
    relative to the shoulder
    (link vectors ``p⁰ = −l ĝ_N``: the physical arm, not the authors' point reflection).
    ``diagnostics``: per segment ``q_quest_*``, ``held_*``, ``a_lin_*`` (perfect), and
    ``elbow_angle`` (rad). ``final_state`` is ``None`` with the non-causal authors' prefilter.
    ``engine``: as :func:`orientation`'s (both segments run on it).
    """
    check_engine(_ENGINE_OWNER, engine, ENGINES)
    p = Params() if params is None else params
    if state is not None and not isinstance(state, State):
        raise ConfigurationError(f"state must be a m3_complementary.State, got {type(state)}")
    cal = arm.calibration
    for seg in ("upper_arm", "forearm"):
        if seg not in arm.segments:
            raise ConfigurationError(f"method 3 needs the {seg!r} signals")
        if seg not in cal.g_npose or seg not in cal.m_npose:
            raise ConfigurationError(f"method 3 needs the N-pose vectors of {seg!r}")
    p_ua_mm, p_fa_mm = link_vectors(cal)
    p_ua, p_fa = p_ua_mm / MM_PER_M, p_fa_mm / MM_PER_M
    f_ua, f_fa = p.lever_arm_fraction
    q_ref = {seg: _npose_to_reference(p, cal, seg) for seg in ("upper_arm", "forearm")}

    def bias(seg):
        if not p.use_gyro_bias:
            return None
        if seg not in cal.gyro_bias:
            raise ConfigurationError(f"use_gyro_bias: calibration has no gyro bias for {seg!r}")
        return cal.gyro_bias[seg]

    perfect = p.variant == "perfect"
    ua = orientation(
        arm.segments["upper_arm"],
        cal.g_npose["upper_arm"],
        cal.m_npose["upper_arm"],
        p,
        dt=arm.dt,
        state=None if state is None else state.upper_arm,
        lever_arm=f_ua * p_ua if perfect else None,
        gyro_bias=bias("upper_arm"),
        engine=engine,
    )
    q_ua = quat.multiply(q_ref["upper_arm"], ua.q)
    a_parent = None
    if perfect:
        a_elbow = _chain_term(ua.omega, ua.omega_dot, p_ua)  # upper-arm frame
        if p.parent_acceleration == "rotated":
            # into the forearm's reference (its N-pose sensor frame): R(q_ref_fa)ᵀ R(q_ua) a
            q_fa_ref_ua = quat.multiply(quat.conjugate(q_ref["forearm"]), q_ua)
            a_parent = quat.rotate(q_fa_ref_ua, a_elbow)
        else:
            a_parent = a_elbow
    fa = orientation(
        arm.segments["forearm"],
        cal.g_npose["forearm"],
        cal.m_npose["forearm"],
        p,
        dt=arm.dt,
        state=None if state is None else state.forearm,
        lever_arm=f_fa * p_fa if perfect else None,
        a_parent=a_parent,
        gyro_bias=bias("forearm"),
        engine=engine,
    )
    q_fa = quat.multiply(q_ref["forearm"], fa.q)
    elbow, wrist = forward_kinematics(q_ua, q_fa, p_ua_mm, p_fa_mm)
    diag = {
        "q_quest_upper_arm": ua.q_quest,
        "q_quest_forearm": fa.q_quest,
        "held_upper_arm": ua.held,
        "held_forearm": fa.held,
        "elbow_angle": elbow_flexion_angle(elbow, wrist),
    }
    if perfect:
        diag["a_lin_upper_arm"] = ua.a_lin
        diag["a_lin_forearm"] = fa.a_lin
    final = None
    if ua.state is not None and fa.state is not None:
        final = State(ua.state, fa.state)
    return Trajectory(
        method=_method_name(p),
        q_upper_arm=q_ua,
        q_forearm=q_fa,
        elbow_mm=elbow,
        wrist_mm=wrist,
        diagnostics=MappingProxyType(diag),
        final_state=final,
    )


def _npose_to_reference(p: Params, cal, seg: str) -> np.ndarray:
    """``q_ref``: the rotation of segment ``seg``'s N-pose frame into the reference frame of
    ``cal.g_ref``, ``cal.m_ref``, by the rule the filter's attitude measurement follows.

    With QUEST aiding (the paper), QUEST of the N-pose vectors against the references. With
    the decoupled aiding (gravity exact, the field only for the heading), TRIAD with gravity
    first (:func:`~imututorial.methods.aiding.triad_gravity_first`): it maps the N-pose
    vertical and horizontal field exactly onto the references', so that filtering against the
    N-pose vectors and then rotating by ``q_ref`` is the same estimate as filtering against
    ``g_ref``, ``m_ref`` directly (:func:`orientation` on the references, as the BROAD
    estimator runs it). QUEST would tilt the vertical by a compromise with the field whenever
    the N-pose angle between ĝ and m̂ differs from the references'.
    Without a field (``cal.m_ref`` or the N-pose field None: 6D), the horizontal stand-ins
    of :func:`~imututorial.methods.aiding.horizontal_reference` in both frames, gravity exact
    (the heading of a 6D run is relative to its start anyway).
    """
    g_n = np.asarray(cal.g_npose[seg], float)
    six_d = cal.m_ref is None or cal.m_npose[seg] is None
    if p.aiding == "decoupled" or six_d:
        up, north = horizontal_reference(cal.g_ref, None if six_d else cal.m_ref)
        m_n = horizontal_reference(g_n, None)[1] if six_d else cal.m_npose[seg]
        q = triad_gravity_first(g_n[None], np.asarray(m_n, float)[None], up, north)[0]
        if not np.isfinite(q).all():
            raise ConfigurationError(
                f"the N-pose field of {seg!r} is parallel to its gravity: no heading reference"
            )
        return q
    body = np.stack([cal.g_npose[seg], cal.m_npose[seg]])
    return quest(body, np.stack([cal.g_ref, cal.m_ref]))


def _with_variant(params: Params | None, variant: Variant) -> Params:
    if params is None:
        return Params.paper(variant)
    if params.variant != variant:
        raise ConfigurationError(
            f"m3-{variant} was given Params(variant={params.variant!r}); use m3-{params.variant}"
        )
    return params


def track_pure(
    arm: ArmInput,
    params: Params | None = None,
    state: State | None = None,
    *,
    engine: str = ENGINES[0],
):
    """:func:`track` with the pure variant (default ``Params.paper("pure")``)."""
    return track(arm, _with_variant(params, "pure"), state, engine=engine)


def track_perfect(
    arm: ArmInput,
    params: Params | None = None,
    state: State | None = None,
    *,
    engine: str = ENGINES[0],
):
    """:func:`track` with the perfect variant (default ``Params.paper("perfect")``)."""
    return track(arm, _with_variant(params, "perfect"), state, engine=engine)


for _variant, _track in (("pure", track_pure), ("perfect", track_perfect)):
    register(
        MethodSpec(
            name=f"m3-{_variant}",
            label=f"3-{_variant}",
            description=(
                "Young et al.: complementary filter of gyro prediction and QUEST, "
                + (
                    "gravity only"
                    if _variant == "pure"
                    else "accelerometer corrected by the kinematic-chain linear acceleration"
                )
                + " (paper Sec. 3.3)"
            ),
            track=_track,
            params=Params,
            engines=ENGINES,
            per_segment=True,
            presets=MappingProxyType(
                {
                    "paper": (lambda v=_variant: Params.paper(v)),
                    "authors_code": (lambda v=_variant: Params.authors_code(v)),
                }
            ),
        )
    )
