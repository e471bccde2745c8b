"""The ``imututorial`` command line.

Every command reports bad input as one line ``imututorial: error: ...`` (no traceback) and
exits with status 2; success exits 0.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from imututorial.errors import DataNotFoundError, ImututorialError

RESULTS_FILE = "model_res_290715_1314.mat"


def _results_path(explicit: str | None) -> Path:
    from imututorial import datasets

    if explicit:
        return Path(explicit)
    found = datasets.find(RESULTS_FILE)
    if found is None:
        raise DataNotFoundError(
            f"{RESULTS_FILE} not found in {datasets.cache_dir()} or the reference folders "
            f"{[str(d) for d in datasets.reference_data_dirs()]}: run 'imututorial fetch "
            f"{RESULTS_FILE}', or 'imututorial fetch --from-dir DIR' if you have it, or pass "
            "--results PATH"
        )
    return found


def cmd_paper_tables(args: argparse.Namespace) -> int:
    import pandas as pd

    from imututorial.experiment import PaperTables, formatted, reproduce_stored
    from imututorial.results import read_stored_results

    path = _results_path(args.results)
    results = read_stored_results(path)
    tables = PaperTables.from_evaluations(reproduce_stored(results, mode=args.mode))
    written = tables.write(args.out)
    with pd.option_context("display.width", 120, "display.max_columns", 20):
        print(f"Regenerated from the authors' stored results: {path}")
        print(f"Run {results.run.name}: {results.run.movement}; alignment mode '{args.mode}'.\n")
        print("Table 1 (whole trial), ours beside the paper's:")
        print(formatted(tables.table1).to_string(index=False))
        print("\nTable 2 (cycles 1-9), ours beside the paper's:")
        print(formatted(tables.table2).to_string(index=False))
        mism = tables.mismatches
        print()
        n_differs = int((mism["agreement"] == "differs").sum()) if len(mism) else 0
        n_truncated = int((mism["agreement"] == "truncated").sum()) if len(mism) else 0
        if mism.empty:
            print("Every cell rounds to the paper's printed value.")
        else:
            print(
                f"{tables.n_cells - n_differs} of {tables.n_cells} cells agree with the paper "
                f"at its printed precision ({n_truncated} of them only if the paper truncated "
                f"instead of rounding); {n_differs} differ. Cells that do not round to the "
                "printed value:"
            )
        if len(mism):
            print(mism.to_string(index=False, float_format=lambda v: f"{v:.4f}"))
    print("\nWritten: " + ", ".join(str(p) for p in written))
    return 0


def cmd_fetch(args: argparse.Namespace) -> int:
    from imututorial import datasets

    names = args.names or None
    if args.from_dir:
        report = datasets.import_from_dir(args.from_dir, names, cache=args.cache)
    else:
        report = datasets.fetch(
            names,
            cache=args.cache,
            base_url=args.mirror,
            retries=args.retries,
            progress=not args.no_progress,
        )
    for name, p in report.items():
        how = "downloaded" if name in report.downloaded else "already cached"
        print(f"{name}: {how}, verified: {p}")
    for name, p in getattr(report, "moved_aside", {}).items():
        print(f"{name}: the file that was in the cache did not verify; kept as {p}")
    for name in report.missing:
        print(f"{name}: not found in {args.from_dir}")
    print(f"cache: {datasets.cache_dir(args.cache)}")
    return 0


def _parse_value(text: str, current):
    import json

    if current is None or isinstance(current, (str, type(None))):
        if text.lower() in ("none", "null", ""):
            return None
    if isinstance(current, bool):
        if text.lower() in ("1", "true", "yes", "on"):
            return True
        if text.lower() in ("0", "false", "no", "off"):
            return False
        raise ImututorialError(f"expected true/false, got {text!r}")
    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        value = text
    if isinstance(current, tuple) and isinstance(value, list):
        return tuple(value)
    if isinstance(current, float) and isinstance(value, int):
        return float(value)
    return value


def twin_config_from_args(args: argparse.Namespace):
    """A TwinConfig from ``--noise-free``, ``--seed``, ``--runs`` and ``--set KEY=VALUE``."""
    import dataclasses

    from imututorial.errors import ConfigurationError
    from imututorial.twin import MagneticDisturbance, TwinConfig

    if getattr(args, "profile", None):
        from imututorial.twin.config import profile

        if getattr(args, "noise_free", False):
            raise ConfigurationError("give either --profile or --noise-free, not both")

        config = profile(args.profile)
    else:
        config = TwinConfig.noise_free() if args.noise_free else TwinConfig()
    config = config.replace(seed=args.seed)
    motion = config.motion
    if args.runs:
        motion = dataclasses.replace(motion, runs=tuple(args.runs.split(",")))
    if getattr(args, "real_left_elbow", None):
        motion = dataclasses.replace(motion, real_left_elbow=Path(args.real_left_elbow))
    config = config.replace(motion=motion)
    if getattr(args, "disturbance", False):
        config = config.replace(
            imu=dataclasses.replace(config.imu, disturbance=MagneticDisturbance())
        )
    for item in args.set or []:
        key, sep, text = item.partition("=")
        parts = key.strip().split(".")
        if not sep or len(parts) not in (1, 2):
            raise ConfigurationError(f"--set {item!r}: expected GROUP.FIELD=VALUE or FIELD=VALUE")
        if len(parts) == 1:
            if parts[0] not in {f.name for f in dataclasses.fields(config)}:
                raise ConfigurationError(f"--set: TwinConfig has no field {parts[0]!r}")
            config = config.replace(**{parts[0]: _parse_value(text, getattr(config, parts[0]))})
            continue
        group, name = parts
        sub_cfg = getattr(config, group, None)
        if sub_cfg is None or not dataclasses.is_dataclass(sub_cfg):
            raise ConfigurationError(
                f"--set: no settings group {group!r} (imu, vicon, camera, motion, anthropometry, "
                "subject, soft_tissue)"
            )
        if name not in {f.name for f in dataclasses.fields(sub_cfg)}:
            names = ", ".join(f.name for f in dataclasses.fields(sub_cfg))
            raise ConfigurationError(f"--set: {group} has no field {name!r} (have: {names})")
        value = _parse_value(text, getattr(sub_cfg, name))
        config = config.replace(**{group: dataclasses.replace(sub_cfg, **{name: value})})
    return config


def cmd_twin(args: argparse.Namespace) -> int:
    import time

    from imututorial.twin import simulate_all, write_sessions

    config = twin_config_from_args(args)
    t0 = time.perf_counter()
    sessions = simulate_all(config)
    t1 = time.perf_counter()
    paths = write_sessions(sessions, args.out, overwrite=args.overwrite)
    t2 = time.perf_counter()
    for s in sessions.values():
        print(
            f"{s.name}: {s.kind}, {s.n_samples} samples, segments: {', '.join(s.segments) or '-'}"
        )
    print(f"simulated in {t1 - t0:.1f} s, written in {t2 - t1:.1f} s:")
    for p in paths:
        print(f"  {p}")
    return 0


def _session_to_rrd(path: Path, out: Path, segment: str | None) -> Path:
    """Write the session ``path`` (and its ``<stem>_truth.h5``, if beside it) to ``out``."""
    from imututorial.recording import read_session
    from imututorial.viz.rerun import save_session_recording

    session = read_session(path)
    truth = None
    truth_path = path.with_name(f"{path.stem}_truth.h5")
    if truth_path.is_file():
        from imututorial.twin import read_truth

        truth = read_truth(truth_path)
    written = save_session_recording(out, session, truth=truth, segment=segment)
    what = f"segment {segment} of {path.name}" if segment else path.name
    extra = f" with ground truth from {truth_path.name}" if truth is not None else ""
    print(f"{what}{extra}: {written} ({written.stat().st_size / 1e6:.1f} MB)")
    return written


def _open_viewer(rrd: Path, web: bool) -> int:
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    cmd = [exe, str(rrd)]
    if web:
        cmd = [exe, "--serve-web", "--bind", "127.0.0.1", str(rrd)]
    print("running: " + " ".join(cmd))
    return subprocess.call(cmd)


def cmd_reproduce(args: argparse.Namespace) -> int:
    from imututorial.experiment import formatted
    from imututorial.reproduce import load_dataset, reproduce, write_outputs

    dataset = load_dataset(args.data)
    methods = args.methods.split(",") if args.methods else None
    runs = args.runs.split(",") if args.runs else ("L_EF", "L_SF", "L_SA")
    result = reproduce(dataset, methods, runs, preset=args.preset, progress=not args.no_progress)
    written = write_outputs(result, args.out)
    print(f"{dataset.kind} data set: {dataset.analysis.path.parent}; preset '{args.preset}'")
    print("\nTable 1, ours beside the paper's:")
    print(formatted(result.tables.table1).to_string(index=False))
    if len(result.tables.table2):
        print("\nTable 2 (EFE cycles), ours beside the paper's:")
        print(formatted(result.tables.table2).to_string(index=False))
    print("\nWritten: " + ", ".join(str(p) for p in written))
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    import time

    import pandas as pd

    from imututorial.population import evaluate, write_population

    args.noise_free = False
    runs_arg, args.runs = args.runs, None  # the subjects perform every run; these are evaluated
    config = twin_config_from_args(args)
    methods = args.methods.split(",") if args.methods else None
    runs = runs_arg.split(",") if runs_arg else None
    t0 = time.perf_counter()
    study = evaluate(
        args.profile,
        args.subjects,
        methods,
        runs,
        seed=args.seed,
        jobs=args.jobs,
        scheduler=args.scheduler,
        config=config,
        preset=args.preset,
        progress=not args.no_progress,
    )
    elapsed = time.perf_counter() - t0
    study.settings["profile"] = args.profile + (" with --set" if args.set else "")
    written = write_population(study, args.out)
    s = study.summary
    cols = ["reference", "method", "run", "n", "E_mm_mean", "E_mm_sd", "C_mean", "C_sd"]
    print(
        f"profile '{args.profile}', {args.subjects} subjects, seed {args.seed}, "
        f"{elapsed:.1f} s; E and C across subjects (mean, sd):"
    )
    with pd.option_context("display.width", 120, "display.max_columns", 20):
        print(s[cols].to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    if len(study.failures):
        print(f"\n{len(study.failures)} method(s) failed on a subject (see the failures file):")
        print(study.failures.to_string(index=False))
    print("\nWritten: " + ", ".join(str(p) for p in written))
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    path = Path(args.file)
    if not path.is_file():
        raise DataNotFoundError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".rrd":
        if args.save or args.segment:
            raise ImututorialError(
                f"{path}: --save and --segment apply to a session (.mat), not to a recording"
            )
        return _open_viewer(path, args.web)
    if suffix != ".mat":
        raise ImututorialError(
            f"{path}: expected a rerun recording (.rrd) or an UpS session (.mat)"
        )
    if args.save:
        out = Path(args.save)
        if out.suffix.lower() != ".rrd":
            raise ImututorialError(f"--save {out}: the output must be an .rrd file")
        _session_to_rrd(path, out, args.segment)
        return 0
    import tempfile

    with tempfile.TemporaryDirectory(prefix="imututorial-view-") as tmp:
        name = f"{path.stem}-{args.segment}.rrd" if args.segment else f"{path.stem}.rrd"
        rrd = _session_to_rrd(path, Path(tmp) / name, args.segment)
        return _open_viewer(rrd, args.web)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="imututorial",
        description="IMU upper-limb motion tracking: reproduce Filippeschi et al. (2017).",
    )
    sub = p.add_subparsers(dest="command", required=True)

    t = sub.add_parser(
        "paper-tables",
        help="regenerate Table 1 (EFE) and Table 2 for methods 4 and 5 from the stored results",
    )
    t.add_argument("--results", help=f"path of {RESULTS_FILE} (default: fetch cache, shared data)")
    t.add_argument("--out", default="_build/paper-tables", help="output folder for CSV/Markdown")
    t.add_argument(
        "--mode",
        choices=("best", "proper", "improper"),
        default="best",
        help="rotation allowed by the alignment (default: the authors' best of both)",
    )
    t.set_defaults(func=cmd_paper_tables)

    f = sub.add_parser("fetch", help="download and verify the authors' recordings")
    f.add_argument("names", nargs="*", help="files to fetch (default: all), e.g. UpS10.mat")
    f.add_argument("--cache", help="cache folder (default: $IMUTUTORIAL_DATA or data/recordings)")
    f.add_argument("--mirror", metavar="URL", help="another base URL laid out like the repository")
    f.add_argument("--from-dir", metavar="DIR", help="import files you already have (verified)")
    f.add_argument("--retries", type=int, default=3, help="retries per file (default 3)")
    f.add_argument("--no-progress", action="store_true", help="no progress bar")
    f.set_defaults(func=cmd_fetch)

    rp = sub.add_parser(
        "reproduce",
        help="the paper's Section 4 on UpS-format sessions (real or twin): Tables 1-2, Figs 7-8",
    )
    rp.add_argument(
        "--data",
        required=True,
        help="folder with UpS1/UpS4/UpS10.mat (real) or TwinS1/TwinS4/TwinS10.mat",
    )
    rp.add_argument("--methods", help="comma-separated registry names (default: all)")
    rp.add_argument("--runs", help="comma-separated runs (default: L_EF,L_SF,L_SA)")
    rp.add_argument(
        "--preset",
        choices=("authors_code", "paper"),
        default="authors_code",
        help="parameters of every method (default: as in the authors' code)",
    )
    rp.add_argument("--out", default="_build/reproduce", help="output folder")
    rp.add_argument("--no-progress", action="store_true", help="no progress bar")
    rp.set_defaults(func=cmd_reproduce)

    tw = sub.add_parser(
        "twin",
        help="simulate the experiment (static, calibration, analysis sessions) with ground truth",
        description="Write TwinS1/TwinS4/TwinS10 .mat sessions in the authors' format and "
        "their *_truth.h5 files. Every error source can be set with --set GROUP.FIELD=VALUE, "
        "e.g. --set imu.gyro_bias=0 --set vicon.lag_samples=3 --set motion.mount_jitter_deg=0 "
        "--set anthropometry.upper_arm=0.3 (groups: imu, vicon, camera, motion, anthropometry, "
        "subject, soft_tissue; see imututorial.twin.config).",
    )
    tw.add_argument("--out", required=True, help="output folder")
    tw.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    tw.add_argument("--noise-free", action="store_true", help="switch every error source off")
    tw.add_argument(
        "--profile",
        choices=("ideal", "noise-free", "realistic"),
        help="start from a named profile (realistic: a subject drawn from the seed)",
    )
    tw.add_argument("--runs", help="comma-separated runs, e.g. L_EF,L_SF (default: all ten)")
    tw.add_argument(
        "--real-left-elbow",
        metavar="RESULTS_MAT",
        help="drive the left EF run with the real elbow angle from this results file",
    )
    tw.add_argument(
        "--disturbance",
        action="store_true",
        help="add the default local magnetic disturbance region",
    )
    tw.add_argument(
        "--set",
        action="append",
        metavar="GROUP.FIELD=VALUE",
        help="override any setting (repeatable)",
    )
    tw.add_argument("--overwrite", action="store_true", help="replace existing files")
    tw.set_defaults(func=cmd_twin)

    ev = sub.add_parser(
        "evaluate",
        help="evaluate the methods over a population of twin subjects (E, C: mean, sd, 95 %% CI)",
        description="Simulate N twin subjects of a profile (each from its own seed), run the "
        "methods through the Section-4 pipeline and report E and C per method and run across "
        "subjects (CSV, Markdown, a figure). Subjects run in parallel with --jobs, or on a Dask "
        "scheduler with --scheduler; the results for a seed are the same either way.",
    )
    ev.add_argument(
        "--profile",
        default="realistic",
        choices=("realistic", "ideal", "noise-free"),
        help="twin profile (default: realistic)",
    )
    ev.add_argument("--subjects", type=int, default=20, help="number of subjects (default 20)")
    ev.add_argument("--methods", help="comma-separated registry names (default: all)")
    ev.add_argument("--runs", help="comma-separated runs (default: L_EF,L_SF,L_SA)")
    ev.add_argument("--seed", type=int, default=0, help="study seed (default 0)")
    ev.add_argument("--jobs", type=int, default=1, help="worker processes (-1: every core)")
    ev.add_argument(
        "--scheduler", metavar="tcp://HOST:PORT", help="a Dask distributed scheduler to use"
    )
    ev.add_argument(
        "--preset",
        default="authors_code",
        help="parameter preset of every method: authors_code (default), paper, or any other "
        "preset the methods register",
    )
    ev.add_argument(
        "--set",
        action="append",
        metavar="GROUP.FIELD=VALUE",
        help="change the profile, e.g. --set soft_tissue.upper_arm_axial=[0,0] (repeatable)",
    )
    ev.add_argument("--out", default="_build/population", help="output folder")
    ev.add_argument("--no-progress", action="store_true", help="no progress bar")
    ev.set_defaults(func=cmd_evaluate)

    v = sub.add_parser(
        "view",
        help="open a rerun recording (.rrd) or an UpS session (.mat) in the viewer",
        description="Open FILE in the rerun viewer. FILE is a recording (.rrd) or a session "
        "(.mat, real or twin; a twin's <stem>_truth.h5 beside it adds the true sensor frames "
        "and the skeleton). With --save the session is only written as an .rrd file (no "
        "viewer).",
    )
    v.add_argument("file", help="a .rrd recording or a .mat session")
    v.add_argument("--save", metavar="OUT.rrd", help="write the session's recording; no viewer")
    v.add_argument("--segment", metavar="NAME", help="only this part of the session, e.g. L_EF")
    v.add_argument("--web", action="store_true", help="serve the web viewer on 127.0.0.1")
    v.set_defaults(func=cmd_view)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ImututorialError as exc:
        print(f"imututorial: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into a pager or head that closed early
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print("imututorial: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
