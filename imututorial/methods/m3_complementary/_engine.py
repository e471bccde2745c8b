"""What both engines of method 3 share (part of :mod:`imututorial.methods.m3_complementary`):
the state a run starts from and ends with, the setup of the aided loop, the assembly of its
memories into the state, and the error of a zero vector.

The reference loops (``_reference``) and the compiled ones (``_fast``) import this; neither
imports the other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imututorial.errors import ConfigurationError
from imututorial.methods.aiding import GateState, MagGate, horizontal_reference

from ._params import Params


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


def _zero_vector_error(j: int) -> ConfigurationError:
    """The error of a sample whose ``g*`` or ``m`` is zero or non-finite (both engines)."""
    return ConfigurationError(f"sample {j}: zero or non-finite g* or m")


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
