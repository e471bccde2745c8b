"""The paper's Section 4 on UpS-format sessions: real recordings or the digital twin.

:func:`load_dataset` finds the three sessions of a data set in a folder (the authors'
``UpS1``/``UpS4``/``UpS10`` or the twin's ``TwinS1``/``TwinS4``/``TwinS10``), :func:`reproduce`
calibrates both arms, runs every selected method on every run, aligns each wrist estimate with
the Vicon wrist and computes E and C (Tables 1 and 2), and :func:`write_outputs` writes the
tables (CSV and Markdown, beside the paper's values) and Figures 7 and 8.

Every run's windows (alignment origins, evaluated range, cycles, N-pose rows) come from
:func:`imututorial.pipelines.protocol.run_protocol`, before anything is computed: the authors'
indices (:data:`imututorial.io.paper.RUNS`) for the authors' own files, recognised by content and
checked against the data, and every other session's windows from what it shows. The authors' own
calibration file is read with their N/T-pose convention (``pepmodel.m``'s assumed configurations:
palms forward in the N-pose), every other one with the convention its data show. This path is tested
on twin sessions made to trigger each fallback; the authors' UpS4 and UpS10 are listed by them but
not served, so it has not run on those two files.
"""

from __future__ import annotations

from typing import Final

from imututorial.io.recording import DataSet as DataSet  # kept: documented in io.recording

from . import _calibration, _data, _subject, _windows, _wrist
from ._ablation import authors_code_ablation
from ._calibration import _Cameras as _Cameras  # importable from here (the camera's tests)
from ._calibration import authors_npose_pronation
from ._data import load_dataset, twin_dataset
from ._noise import noise_settings
from ._outputs import write_outputs
from ._result import Reproduction
from ._run import reproduce
from ._subject import oracle_lengths, preset_params, session_lengths
from ._truth import aligned_arms, arm_frames, truth_errors
from ._windows import derive_protocol, protocol_for
from ._wrist import girdle_tilt_deg, vicon_wrist, wrist_for_vicon

# The public data: the parts define it, its documentation is here (autodoc reads the docs of
# a module's data from that module's own source).

#: Session file stems of a data set: (static, calibration, analysis).
LAYOUTS: Final[dict[str, tuple[str, str, str]]] = _data.LAYOUTS
#: The runs of the paper's tables (left arm): Table 1 uses EFE, SFE, SAA; Table 2 EFE.
PAPER_RUNS: Final[tuple[str, ...]] = _windows.PAPER_RUNS

#: The arm's segments and the other units a method may use (method 4: trunk and head with
#: the camera; method 5: the shoulder girdle), when the session has their units.
SEGMENTS: Final[tuple[str, ...]] = _calibration.SEGMENTS

#: The preset name that feeds a method the twin's truth (``Params.oracle(truth)``).
ORACLE: Final[str] = _subject.ORACLE

#: Table 1's ``wrist`` column: which estimated wrist met the Vicon wrist.
#: ``"shoulder-relative"``: ``Trajectory.wrist_mm`` (the shoulder joint fixed);
#: ``"root-relative"``: ``diagnostics["wrist_root_mm"]``, the wrist plus the shoulder-girdle
#: motion a chain method estimates (methods 4, 5 and 6).
WRISTS: Final[tuple[str, ...]] = _wrist.WRISTS

#: A run's shoulder unit has *moved* with the girdle when its gravity direction (the
#: accelerometer averaged over :data:`GIRDLE_SMOOTHING_S`) turns by more than this (deg) from
#: the run's median direction. 5°: the girdle's elevation in any shoulder movement is larger
#: (15° at 45° of arm elevation with the 2:1 scapulohumeral rhythm of Inman et al., 1944; the
#: rhythm's share is smaller early in the movement, and 5° of elevation already moves the
#: shoulder joint by ≈ 15 mm on a 175 mm clavicle), while a still girdle tilts only with the
#: trunk, whose sway in quiet standing is about 1° each way.
GIRDLE_MOVED_DEG: Final[float] = _wrist.GIRDLE_MOVED_DEG
#: Averaging window of the shoulder unit's accelerometer for :func:`girdle_tilt_deg`, s:
#: long enough to average out the linear accelerations of an arm movement (a repetition's
#: move takes 0.4-0.8 s), short against the girdle's elevated phase.
GIRDLE_SMOOTHING_S: Final[float] = _wrist.GIRDLE_SMOOTHING_S

__all__ = [
    "GIRDLE_MOVED_DEG",
    "GIRDLE_SMOOTHING_S",
    "ORACLE",
    "WRISTS",
    "Reproduction",
    "aligned_arms",
    "arm_frames",
    "authors_code_ablation",
    "authors_npose_pronation",
    "derive_protocol",
    "girdle_tilt_deg",
    "load_dataset",
    "noise_settings",
    "oracle_lengths",
    "preset_params",
    "protocol_for",
    "reproduce",
    "session_lengths",
    "truth_errors",
    "twin_dataset",
    "vicon_wrist",
    "wrist_for_vicon",
    "write_outputs",
]
