"""The run itself: :func:`reproduce` as named steps (the checks, the windows, the N/T-pose
convention, the lengths, the cameras, then every method on every run)."""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

from imututorial.calibration import NPOSE_CONVENTIONS, NoiseSettings, arm_input
from imututorial.calibration.camera import with_camera
from imututorial.errors import ConfigurationError, FallbackWarning
from imututorial.evaluation.alignment import Mode
from imututorial.evaluation.experiment import PaperTables, WristEvaluation, evaluate_wrist
from imututorial.io.paper import RunProtocol
from imututorial.io.recording import DataSet

from ._calibration import _calibrate, _Cameras, _convention, authors_npose_pronation
from ._noise import _noise_source
from ._result import Reproduction
from ._subject import ORACLE, oracle_lengths, preset_params, session_lengths
from ._windows import PAPER_RUNS, protocol_for
from ._wrist import vicon_wrist, wrist_for_vicon


def reproduce(
    dataset: DataSet,
    methods: Sequence[str] | None = None,
    runs: Iterable[str] = PAPER_RUNS,
    *,
    preset: str = "authors_code",
    mode: Mode = "proper",
    indices: str = "auto",
    npose_convention: str | None = None,
    progress: bool = True,
    noise=None,
    lengths_mm=None,
    params: Mapping[str, object] | None = None,
) -> Reproduction:
    """Calibrate, run the methods on the runs, align and evaluate (the paper's Sec. 4).

    Every run's indices are checked before anything is computed (:func:`protocol_for`); each
    run's methods get the calibration from that run's N-pose rows (the authors' ``150:300``,
    ``1:50`` for L_SA). Steps the data do not support fall back with a
    :class:`~imututorial.errors.FallbackWarning` (collected in ``Reproduction.notes``): an
    arm unit's magnetometer that does not determine an ellipsoid (the authors' offset-only
    fit), an optional unit (shoulder girdle, trunk, head) that does not calibrate (dropped;
    method 5 runs its 5-DoF model), and, with ``indices="derive"``, run indices that do not
    fit (derived by rest detection).

    Parameters
    ----------
    methods
        Registry names (default: every registered method that runs on these data).
    preset
        Parameter preset of every method: ``"authors_code"``, ``"paper"`` or ``"oracle"``
        (twin data sets only: methods 4 and 5 get ``Params.oracle(truth)``, the subject's
        true geometry; the others their paper preset, noted: :func:`preset_params`).
    mode
        Alignment of every estimate with the Vicon wrist
        (:func:`imututorial.evaluation.alignment.align`): a proper rotation by default (our methods
        build right-handed arms); ``"best"`` is the authors' choice between a rotation and a
        reflection, kept only for their stored results
        (:func:`imututorial.evaluation.experiment.reproduce_stored`). Table 1 has the column.
    indices
        How the windows of each run are chosen
        (:func:`imututorial.pipelines.protocol.run_protocol`): ``"auto"`` (the authors' indices for
        the authors' own files, recognised by content, each checked against the data and derived
        where its check fails; every other session's windows from its data), ``"paper"`` (the
        authors' indices for any session, a reproduction of their code) or ``"derive"``.
    npose_convention
        How the subject stood in the calibration session
        (:data:`imututorial.calibration.NPOSE_CONVENTIONS`); ``None``: ``"authors"`` for the
        authors' own calibration file, recognised by content (the N/T configurations
        ``pepmodel.m`` assumes, the only statement of how UpS4 was recorded), and ``"auto"``
        for every other session: the one under which the arm's two N-pose Earth fields agree
        (:func:`imututorial.calibration.npose_heading_difference`; the result's
        ``npose_convention`` says which; ``"auto"`` asked for is also noted and warned).
        Under ``"authors"`` the forearm's N-pose vectors are rotated to the zero posture
        (palms to the thighs), and method 5's paper models are told that the N-pose pronation is 0
        (``npose_pronation=0``) unless its parameters set one. Method 5's ``authors_5dof``
        model (``pepmodel.m``) gets the raw N-pose vectors under either convention, and the
        N-pose pronation of the convention (:func:`authors_npose_pronation`: its own −π/2
        under ``"authors"``, 0 under ``"palms_to_thighs"``) unless its parameters set one
        (a set value is the pronation of the posture the subject stood in).
    noise
        The N-pose noise statistics the methods' noise rules start from
        (:class:`imututorial.calibration.NoiseSettings`, or a mapping run → settings; a run
        not in it gets its own); ``None`` (what a real user wants): each run's own, from its
        calibration (:func:`noise_settings` computes them without running a method). A study that
        changes the data of one subject passes the ones of a baseline
        (:attr:`Reproduction.noise`), so that only the data change
        (:mod:`imututorial.pipelines.budget`).
    lengths_mm
        The subject's upper-arm and forearm lengths in mm, ``(upper arm, forearm)`` for both
        arms or a mapping side → pair; ``None``: the data set's ``lengths.csv``, else the
        authors' for their own recordings, else an anthropometric guess with a warning
        (:func:`session_lengths`). The ``oracle`` preset gets the true lengths from the truth.
    params
        Registry name → the parameters that method runs with instead of ``preset``'s (e.g.
        one variant of :func:`authors_code_ablation`; ``Reproduction.presets`` says
        ``"custom"``).
    """
    # lazy: the methods import numba
    from imututorial.methods import METHODS

    names, runs = _checked_request(dataset, methods, runs, preset, mode, npose_convention, METHODS)
    notes = _Notes()
    # every run's indices first: a session that does not fit fails before any computation
    protocols = _protocols(dataset, runs, indices, notes)
    # on the N-pose rows the first run's methods get (the calibration the convention is for)
    side, first = runs[0].split("_")[0], protocols[runs[0]].npose_window
    convention = _convention(dataset, npose_convention, side, notes.texts, first)
    lengths = _arm_lengths(dataset, runs, lengths_mm, notes)
    cameras = _cameras(dataset, notes)
    jobs = _Jobs(
        dataset, preset, mode, protocols, convention, notes, lengths, cameras, noise, params
    )
    jobs.run_all([(METHODS[m], m, r) for m in names for r in runs], progress)
    return jobs.result()


def _checked_request(dataset, methods, runs, preset, mode, npose_convention, known):
    """The registry names and the runs :func:`reproduce` is asked for, after checking them and
    the options against ``known`` (the registry) and ``dataset`` (the runs, the calibration
    poses, a truth file for the ``oracle`` preset)."""
    names = list(methods) if methods else list(known)
    unknown = [m for m in names if m not in known]
    if unknown:
        raise ConfigurationError(f"unknown method(s) {unknown}; known: {list(known)}")
    if mode not in ("best", "proper", "improper"):
        raise ConfigurationError(f"mode must be 'best', 'proper' or 'improper', not {mode!r}")
    if npose_convention not in (None, *NPOSE_CONVENTIONS, "auto"):
        raise ConfigurationError(
            f"npose_convention must be one of {(*NPOSE_CONVENTIONS, 'auto')}, "
            f"not {npose_convention!r}"
        )
    runs = [r for r in runs]
    missing = [r for r in runs if r not in dataset.analysis.segments]
    if missing:
        raise ConfigurationError(
            f"{dataset.analysis.path}: run(s) {missing} not in the session "
            f"(have {list(dataset.analysis.segments)})"
        )
    for pose in ("N", "T"):
        if pose not in dataset.calibration.segments:
            raise ConfigurationError(
                f"{dataset.calibration.path}: calibration pose q.seg.{pose} is missing"
            )
    if preset == ORACLE and dataset.truth is None:
        raise ConfigurationError(
            f"{dataset.analysis.path}: preset 'oracle' feeds the methods the subject's true "
            f"geometry from the twin's truth file, and this {dataset.kind} data set has none "
            "(use preset 'paper' or 'authors_code')"
        )
    return names, runs


class _Notes:
    """The :class:`~imututorial.errors.FallbackWarning` messages of a reproduction
    (:attr:`Reproduction.notes`), each also warned once, at the caller of :func:`reproduce`."""

    def __init__(self) -> None:
        self.texts: list[str] = []

    def collect(self, caught, stacklevel: int) -> None:
        """Note and warn again the fallbacks of ``caught`` not noted yet; the other warnings
        go on as they were issued. ``stacklevel`` counts from here to the caller of
        :func:`reproduce`."""
        for w in caught:
            if issubclass(w.category, FallbackWarning) and str(w.message) not in self.texts:
                self.texts.append(str(w.message))
                warnings.warn(str(w.message), FallbackWarning, stacklevel=stacklevel)
            elif not issubclass(w.category, FallbackWarning):
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)


def _protocols(dataset: DataSet, runs: list[str], indices: str, notes: _Notes) -> dict:
    """Run → its :class:`~imututorial.io.paper.RunProtocol` (:func:`protocol_for`), the
    fallbacks noted."""
    protocols = {}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FallbackWarning)
        for run in runs:
            protocols[run] = protocol_for(dataset, run, indices=indices)
    notes.collect(caught, stacklevel=4)  # collect, here, reproduce, its caller
    return protocols


def _arm_lengths(dataset: DataSet, runs: list[str], lengths_mm, notes: _Notes) -> dict:
    """Side → ``(upper arm mm, forearm mm, source)`` of every side of ``runs``
    (:func:`session_lengths`), the fallbacks noted."""
    lengths: dict[str, tuple[float, float, str]] = {}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FallbackWarning)
        for side in dict.fromkeys(r.split("_")[0] for r in runs):
            (ua, fa), source = session_lengths(dataset, side, lengths_mm)
            lengths[side] = (ua, fa, source)
    notes.collect(caught, stacklevel=4)  # collect, here, reproduce, its caller
    return lengths


def _cameras(dataset: DataSet, notes: _Notes) -> dict[bool, _Cameras | None]:
    """Whether the methods run the ``oracle`` preset → the head camera they get (``None``: none),
    a note when the session's camera data have no calibration."""
    cameras = {False: _Cameras.of(dataset), True: _Cameras.of(dataset, oracle=True)}
    if dataset.camera.get("analysis") is not None and cameras[False] is None:
        notes.texts.append(
            f"{dataset.analysis.path.name}: the camera data have no calibration "
            "(q.cam.intrinsics, q.cam.R_unit_camera): the methods run without the camera"
        )
    return cameras


def _for_convention(method_params, convention: str) -> tuple[object, str]:
    """A method's parameters and the N/T-pose convention its calibration is read with, for a
    subject who stood in ``convention`` (see :func:`reproduce`'s ``npose_convention``)."""
    conv = convention
    if getattr(method_params, "model", None) == "authors_5dof":
        # pepmodel.m's model gets the raw N-pose vectors (as measured in the posture its
        # N-pose pronation describes) and, unless its parameters set one, the N-pose
        # pronation of the convention the subject stood in: its own −π/2 (palms forward)
        # under "authors", 0 (palms to the thighs) otherwise
        conv = "palms_to_thighs"
        if method_params.npose_pronation is None:
            method_params = dataclasses.replace(
                method_params, npose_pronation=authors_npose_pronation(convention)
            )
    elif conv == "authors" and getattr(method_params, "npose_pronation", 0.0) is None:
        # the other models start from the zero posture the vectors were turned to
        method_params = dataclasses.replace(method_params, npose_pronation=0.0)
    return method_params, conv


@dataclass
class _Jobs:
    """The (method, run) jobs of one :func:`reproduce` call, and what they built up: the
    calibrations (one per arm, N-pose rows and convention), the presets and noise settings
    used, the trajectories and the evaluations."""

    dataset: DataSet
    preset: str
    mode: Mode
    protocols: dict[str, RunProtocol]
    convention: str
    notes: _Notes
    lengths: dict[str, tuple[float, float, str]]
    cameras: dict[bool, _Cameras | None]
    noise: object = None
    params: Mapping[str, object] | None = None
    presets_used: dict[str, str] = field(default_factory=dict)
    by_window: dict[tuple, object] = field(default_factory=dict)
    calibrations: dict[str, object] = field(default_factory=dict)
    noise_used: dict[str, NoiseSettings] = field(default_factory=dict)
    true_lengths: dict[str, tuple[float, float]] = field(default_factory=dict)
    evaluations: list[WristEvaluation] = field(default_factory=list)
    trajectories: dict[tuple[str, str], object] = field(default_factory=dict)

    def run_all(self, jobs: list[tuple[object, str, str]], progress: bool) -> None:
        """Every job ``(spec, registry name, run)``, in order, with a progress bar."""
        from tqdm import tqdm  # the text bar: tqdm.auto warns in kernels without ipywidgets

        for spec, name, run in tqdm(jobs, desc="methods × runs", disable=not progress):
            self.run(spec, name, run)

    def run(self, spec, name: str, run: str) -> None:
        """Track ``run`` with one method and evaluate its wrist against the Vicon wrist."""
        side = run.split("_")[0]
        proto = self.protocols[run]
        method_params, got = self.method_params(spec, name, side)
        method_params, conv = _for_convention(method_params, self.convention)
        cal = self.calibration(run, side, proto, conv)
        if got == ORACLE:  # the subject's true lengths, as its true mounting
            if side not in self.true_lengths:
                self.true_lengths[side] = oracle_lengths(self.dataset, side)
            la, lf = self.true_lengths[side]
            cal = dataclasses.replace(cal, upper_arm_length_mm=la, forearm_length_mm=lf)
        arm = self.arm(run, side, cal, oracle=got == ORACLE)
        traj = spec.track(arm, method_params)
        self.trajectories[(name, run)] = traj
        reference = self.dataset.analysis.segment(run).cluster(f"{side}_lower_arm").position_mm
        wrist = wrist_for_vicon(traj, arm, proto.window("compidxs"))
        self.evaluations.append(
            evaluate_wrist(
                spec.label, vicon_wrist(traj, wrist), reference, proto, mode=self.mode, wrist=wrist
            )
        )

    def method_params(self, spec, name: str, side: str) -> tuple[object, str]:
        """The method's parameters and the preset it got (``"custom"``: from ``params``); a
        note when it has no variant of the preset asked for."""
        if self.params and name in self.params:
            method_params, got = self.params[name], "custom"
        else:
            method_params, got = preset_params(spec, self.preset, self.dataset, side)
        if got not in (self.preset, "custom") and spec.label not in self.presets_used:
            msg = (
                f"{spec.label} has no {self.preset!r} variant (no subject geometry to learn): "
                f"it runs its {got!r} preset"
            )
            self.notes.texts.append(msg)
        self.presets_used.setdefault(spec.label, got)
        return method_params, got

    def calibration(self, run: str, side: str, proto: RunProtocol, conv: str):
        """The arm's calibration for ``run`` read with ``conv`` (computed once per arm, N-pose
        rows and convention, the fallbacks noted), with the noise settings passed as
        ``noise=`` applied; the run's noise settings and calibration recorded."""
        key = (side, proto.npose_rows, conv)
        if key not in self.by_window:
            # the shoulder-girdle unit too, when the session has it (method 5's 7-DoF model
            # uses it; the other methods ignore extra segments); units that fail to
            # calibrate are dropped with a warning
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", FallbackWarning)
                self.by_window[key] = _calibrate(
                    self.dataset, side, proto, conv, self.lengths[side]
                )
            # (the raw vectors of pepmodel.m's own convention are not a mismatch)
            mismatch = conv != self.convention
            self.notes.collect(
                [w for w in caught if not (mismatch and "Earth field" in str(w.message))],
                stacklevel=6,  # collect, here, run, run_all, reproduce, its caller
            )
        cal = self.by_window[key]
        given = self.noise.get(run) if isinstance(self.noise, Mapping) else self.noise
        if given is not None:
            cal = given.apply(cal)
        if run not in self.noise_used:
            self.noise_used[run] = given or NoiseSettings.of(
                cal, _noise_source(self.dataset, proto)
            )
        if conv == self.convention or run not in self.calibrations:
            self.calibrations[run] = cal
        return cal

    def arm(self, run: str, side: str, cal, *, oracle: bool):
        """The run's :class:`~imututorial.arm.ArmInput` with every calibrated unit, and the
        head camera's observations when there are (the truth's calibration for ``oracle``)."""
        # lazy: a slow import (measured)

        segments = tuple(cal.units)
        arm = arm_input(self.dataset.analysis, run, cal, segments=segments)
        camera = self.cameras[oracle]
        if camera is not None:
            arm = with_camera(arm, camera.for_run(self.dataset, run, side))
        return arm

    def result(self) -> Reproduction:
        """The :class:`Reproduction` of the jobs run (Tables 1 and 2 from their evaluations)."""
        tables = PaperTables.from_evaluations(self.evaluations)
        return Reproduction(
            self.dataset,
            self.evaluations,
            self.trajectories,
            tables,
            self.preset,
            protocols=self.protocols,
            calibrations=self.calibrations,
            notes=self.notes.texts,
            npose_convention=self.convention,
            presets=self.presets_used,
            noise=self.noise_used,
            lengths=self.lengths,
            oracle_lengths=self.true_lengths,
        )
