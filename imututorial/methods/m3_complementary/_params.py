"""Method 3's parameters: :class:`~imututorial.methods.m3_complementary.Params` and its presets
(part of :mod:`imututorial.methods.m3_complementary`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from imututorial.errors import ConfigurationError
from imututorial.rotations.attitude import PARALLEL_THRESHOLD

Variant = Literal["pure", "perfect"]
Prefilter = Literal["authors", "causal"] | None

#: The authors' sample period (100 Hz), at which their k is counted.
DT_AUTHORS = 0.01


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
