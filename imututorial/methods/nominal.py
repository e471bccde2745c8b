"""What a method may assume about a subject it has never seen.

A real user knows the subject's segment lengths from a tape measure (``ArmCalibration``
lengths, ±10 mm), the N- and T-pose recordings, the camera's N-pose observations, and the
protocol's *nominal* mounting. Everything else a method needs (where exactly a unit sits on
its segment, how far it is from the bone, how the shoulder girdle follows the humerus, where
the head camera is) comes from published anthropometry, stated here once with its source, and
is shared by methods 3-5. Nothing here is read from, or copied from, the digital twin: the
twin is the measuring instrument (``tests/methods/test_honest.py`` checks that no default
equals a twin constant of the same quantity). The truth-fed variant of a method is its
``Params.oracle(truth)`` preset, built from a twin truth file.

Sources
-------
* Protocol: the paper's Sec. 4 (nine units on the trunk, pelvis, shoulders, upper arms and
  forearms, a camera unit; N- and T-pose calibration) and the authors' data (matlab reference
  §1.1: the camera unit is on the head, its Vicon cluster ≈ 1680 mm high against ≈ 1425 mm for
  the shoulder clusters during L_EF).
* Nominal mounting (the usual strap-on protocol): the upper-arm unit on the lateral upper arm
  about mid-segment, the forearm unit on the distal forearm near the wrist (a unit of 40-50 mm
  strapped just proximal to the styloid processes: its centre about one fifth of the forearm
  from the wrist), the shoulder unit on the clavicle about mid-way to the acromion.
* Skin offsets (unit centre to the segment's long axis): the segment radius from the arm
  circumferences of adult men in ANSUR II (Gordon et al., 2012 Anthropometric Survey of U.S.
  Army Personnel, 2014; upper-arm circumference about 0.33-0.36 m → radius ≈ 55 mm, wrist
  circumference about 0.17-0.18 m → radius ≈ 28 mm) plus about half the unit's thickness.
* Shoulder girdle: the 2:1 scapulohumeral rhythm (Inman, Saunders & Abbott 1944, J Bone Joint
  Surg 26:1-30): in elevation the glenohumeral joint moves twice as much as the girdle, i.e.
  the girdle rotates by half the glenohumeral angle. Our chains have one girdle DoF that lifts
  the shoulder (sternoclavicular elevation), which carries it; no retraction coupling (no
  source gives one for our DoFs).
* Sternoclavicular joint → shoulder joint centre: half the biacromial (shoulder) width, which
  Winter (Biomechanics and Motor Control of Human Movement, 4th ed., 2009, Fig. 4.1) gives as
  0.259 H against 0.186 H for the upper arm, i.e. 0.70 la ≈ 195 mm at the authors' la =
  280 mm, less ≈ 20 mm from the midline to the sternoclavicular joint; straight lateral (the
  sources give no forward or vertical offset for our joint centres).
* Head camera relative to the shoulder joint centre (method 4's depth prior along the N-pose
  ray): 255 mm above the shoulder units (the authors' clusters, above) plus ≈ 50 mm from the
  shoulder units down to the joint centre, on the head's midline (the lateral offset above)
  and ≈ 100 mm forward of the shoulder (a forehead camera).

Noise budgets
-------------
A filter's measurement noise is the sensor's noise plus the error of the modelled quantity:
:data:`GYRO_BUDGET`, :data:`ACC_BUDGET` list the terms (σ each, independent, summed in
quadrature by :func:`rss`).

Noise floors
------------
A noise rule that scales the covariance of the recording's own rest (the authors'
``CovMat = k · cov(N-pose)``) gives no noise at all on a noise-free recording (a covariance of
1e-28: the filter then trusts a measurement it models wrongly, e.g. the accelerometer as
gravity during motion). The floor has two levels.

* The *test* is the white noise of a typical MEMS unit of the paper's generation, the Xsens
  MTx at its default ranges (Xsens Technologies, *MTi and MTx User Manual and Technical
  Documentation*, document MT0100P, rev. N, 2009, Sec. 4.4, Table 1): gyroscope
  0.05 °/s/√Hz, accelerometer 0.002 m/s²/√Hz, magnetometer 0.5 mGauss (1σ) against the
  Earth's field of about 0.46 Gauss at the paper's laboratory (Pisa; the recordings'
  magnetometer is in arbitrary units, so the floor is relative to the field). A rest
  covariance with an eigenvalue below it is not the noise of a unit of this class: a
  simulation, or a processed or held signal (on the authors' table recording ``UpS1.mat`` the
  Trunk unit's magnetometer repeats 4 readings in 100 samples).
* The *substitute* for an eigenvalue that fails the test is the typical rest noise of the
  paper's own units, measured on ``UpS1.mat`` (the nine units lying still on a table for 1 s
  at 100 Hz, matlab reference §1), as the isotropic variance with the units' mean noise power
  (the mean of ``trace(cov)/3``, i.e. the RMS over the axes of the per-axis σ): accelerometer
  0.070 m/s² (per unit 0.064-0.076; the eigenvalues span (0.030-0.10 m/s²)²), a density of
  0.007 m/s²/√Hz at T = 0.01 s; magnetometer, over the seven units whose magnetometer is live
  (Trunk and R_upper_arm repeat 4 and 7 readings), 0.29 % of the field norm (per unit
  0.27-0.34 %), i.e. 0.3 %.

An eigenvalue at or above the test is kept, and a covariance with every eigenvalue above it is
returned unchanged (bit for bit): on the real units' rest (UpS1, every unit's accelerometer
and every live magnetometer) and on every BROAD trial's initial rest the floor does not bind.
A white noise of density ``σ`` has the per-sample variance ``σ²/T`` at period ``T``
(:func:`white_noise_variance`: the noise's bandwidth taken as the sampling rate, so a density
measured at ``T`` gives back the measured variance at ``T``); the magnetometer values are σ per
sample (the MTx states a σ, not a density). :func:`floor_covariance` applies the rule.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "ACC_BUDGET",
    "ACC_NOISE_DENSITY",
    "ACC_TYPICAL_DENSITY",
    "CAMERA_ORIENTATION_STD",
    "CAMERA_POSITION_STD_MM",
    "CAMERA_PRIOR_MM",
    "CLAVICLE_MM",
    "GYRO_BUDGET",
    "GYRO_NOISE_DENSITY",
    "HEADING_STD",
    "LEVER_ARM_ERROR_M",
    "MAG_NOISE_RELATIVE",
    "MAG_RELATIVE_STD",
    "MAG_TYPICAL_RELATIVE",
    "SHOULDER_RHYTHM",
    "SKIN_OFFSET_MM",
    "UNIT_FRACTION",
    "floor_covariance",
    "rss",
    "white_noise_variance",
]

#: Where each unit's centre sits along its segment from the proximal joint, fraction of the
#: segment length (nominal mounting, see the module doc): clavicle ("shoulder"), upper arm,
#: forearm.
UNIT_FRACTION: dict[str, float] = {"shoulder": 0.5, "upper_arm": 0.5, "forearm": 0.8}

#: Unit centre to the segment's long axis (mm), the segment radius (ANSUR II) plus half the
#: unit's thickness; the shoulder unit sits on the clavicle, under thin skin.
SKIN_OFFSET_MM: dict[str, float] = {"shoulder": 20.0, "upper_arm": 60.0, "forearm": 35.0}

#: Shoulder-girdle coupling (k_e1, k_e2, k_r1, k_r2) — sternoclavicular elevation = ½ of the
#: glenohumeral flexion + abduction (Inman et al. 1944, the 2:1 rhythm), no retraction.
SHOULDER_RHYTHM: tuple[float, float, float, float] = (0.5, 0.5, 0.0, 0.0)

#: Sternoclavicular joint → shoulder joint centre at rest, trunk frame (x forward, y left,
#: z up; left arm), mm (Winter 2009, see the module doc).
CLAVICLE_MM: tuple[float, float, float] = (0.0, 175.0, 0.0)

#: Head camera relative to the shoulder joint centre, trunk frame (left arm), mm.
CAMERA_PRIOR_MM: tuple[float, float, float] = (100.0, -195.0, 305.0)

#: Error of the unit's lever arm a user has, nominal mounting checked with a tape (m, σ).
LEVER_ARM_ERROR_M = 0.02

#: Orientation error of the head camera (rad, σ) — the head and trunk filters' attitude
#: (heading from the magnetometer, tilt from the accelerometer during motion) ≈ 2°.
CAMERA_ORIENTATION_STD = math.radians(2.0)

#: Camera-to-shoulder calibration error (mm, σ) — the N-pose ray fixes two directions, the
#: depth comes from :data:`CAMERA_PRIOR_MM` (an adult's head-shoulder geometry varies by
#: several centimetres).
CAMERA_POSITION_STD_MM = 30.0

#: Heading error of a unit's magnetometer (rad, σ) — residual soft iron (a few %) and the
#: local field's inhomogeneity indoors (≈ 5°).
HEADING_STD = 0.1

#: Magnetometer model error relative to the field (σ, fraction of the N-pose field norm) — the
#: same heading error, ≈ 0.05 of the field.
MAG_RELATIVE_STD = 0.05

#: Gyroscope model error terms (rad/s, σ) — white noise of the real units (UpS1 static),
#: the uncompensated bias (up to 0.013 rad/s on UpS1), soft-tissue wobble of a strapped unit.
GYRO_BUDGET: dict[str, float] = {"white noise": 0.004, "bias": 0.013, "soft tissue": 0.02}

#: Angular acceleration and rate of the arm that set the lever-arm terms (fast repetitions:
#: a 90° movement in 0.4 s peaks near 20 rad/s² and 4 rad/s).
_ALPHA, _OMEGA = 20.0, 4.0

#: Accelerometer model error terms (m/s², σ) — white noise (0.05-0.1 on the real units), the
#: lever-arm error times the angular acceleration (tangential) and times ω² (centripetal),
#: the trunk's translation (neglected by the chain), soft tissue.
ACC_BUDGET: dict[str, float] = {
    "white noise": 0.1,
    "lever arm × α": LEVER_ARM_ERROR_M * _ALPHA,
    "lever arm × ω²": LEVER_ARM_ERROR_M * _OMEGA**2,
    "trunk translation": 0.1,
    "soft tissue": 0.3,
}


def rss(terms: dict[str, float]) -> float:
    """Root sum of squares of independent error terms (σ)."""
    return math.sqrt(sum(v * v for v in terms.values()))


#: Gyroscope white-noise density of the noise floor, rad/s/√Hz (Xsens MTx, 0.05 °/s/√Hz).
GYRO_NOISE_DENSITY = math.radians(0.05)

#: Accelerometer white-noise density of the noise floor's test, m/s²/√Hz (Xsens MTx, 0.002).
ACC_NOISE_DENSITY = 0.002

#: Magnetometer noise of the noise floor's test, σ per sample as a fraction of the Earth's
#: field (Xsens MTx: 0.5 mGauss against ≈ 0.46 Gauss).
MAG_NOISE_RELATIVE = 0.5e-3 / 0.46

#: Accelerometer density that replaces an eigenvalue below the test, m/s²/√Hz — the authors'
#: units at rest on the table (``UpS1.mat``, 100 Hz): RMS per-axis σ 0.070 m/s² → 0.007.
ACC_TYPICAL_DENSITY = 0.007

#: Magnetometer σ per sample, fraction of the field norm, that replaces an eigenvalue below
#: the test — the authors' live units at rest on the table (``UpS1.mat``): RMS 0.29 %.
MAG_TYPICAL_RELATIVE = 0.003


def white_noise_variance(density: float, dt: float) -> float:
    """Per-sample variance ``density² / dt`` of a white noise of ``density`` (unit/√Hz)
    sampled every ``dt`` s."""
    return density * density / dt


def floor_covariance(cov, variance: float | None, substitute: float | None = None) -> np.ndarray:
    """``cov`` (3, 3) with every eigenvalue below ``variance`` (the test) replaced by
    ``substitute`` (the typical noise; ``None``: ``variance`` itself, a plain floor).
    ``variance`` ``None`` or 0: ``cov`` itself. Eigenvalues at or above the test are kept, and a
    covariance whose eigenvalues all are is returned unchanged (bit for bit), so a floor that
    does not bind changes nothing."""
    c = np.asarray(cov, dtype=float)
    if not variance:
        return c
    c = 0.5 * (c + c.T)
    w, V = np.linalg.eigh(c)
    if w.min() >= variance:
        return np.asarray(cov, dtype=float)
    new = max(variance, substitute) if substitute is not None else variance
    return (V * np.where(w < variance, new, w)) @ V.T
