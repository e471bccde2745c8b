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
    from imututorial.io import datasets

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

    from imututorial.evaluation.experiment import PaperTables, formatted, reproduce_stored
    from imututorial.io.results import read_stored_results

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
            n_rounded = tables.n_cells - n_differs - n_truncated
            print(
                f"{n_rounded} of {tables.n_cells} cells round to the paper's printed value; "
                f"{n_truncated} more agree only if the paper truncated instead of rounding (a "
                f"hypothesis, not a match); {n_differs} differ. Cells that do not round to the "
                "printed value:"
            )
        if len(mism):
            print(mism.to_string(index=False, float_format=lambda v: f"{v:.4f}"))
    print("\nWritten: " + ", ".join(str(p) for p in written))
    return 0


def _fetch_plan(args: argparse.Namespace) -> list[tuple[str, list[str] | None]]:
    """(data set key, names or None) for each data set ``imututorial fetch`` was asked for."""
    from imututorial.errors import ConfigurationError
    from imututorial.io import datasets

    keys = [n for n in args.names if n in datasets.DATASETS]
    files = [n for n in args.names if n not in datasets.DATASETS]
    if args.all:
        keys = list(datasets.DATASETS)
    if (args.trials or args.all_trials or args.format != "hdf5") and "broad" not in keys:
        raise ConfigurationError("--trials, --all-trials and --format apply to 'broad'")
    if args.trials and args.all_trials:
        raise ConfigurationError("--trials and --all-trials exclude each other")
    plan: list[tuple[str, list[str] | None]] = []
    if files or not keys:
        plan.append(("recordings", files or None))
    for key in keys:
        if key == "recordings":
            if not files:
                plan.append(("recordings", None))
        elif key == "broad":
            formats = ("hdf5", "mat") if args.format == "both" else (args.format,)
            if args.from_dir and not (args.trials or args.all_trials):
                plan.append(("broad", None))  # every BROAD file the folder holds
            else:
                trials = None if args.all_trials else (args.trials or datasets.BROAD_BOOK_TRIALS)
                plan.append(("broad", datasets.broad_names(trials, formats=formats)))
    if len(plan) > 1 and (args.mirror or args.from_dir):
        raise ConfigurationError(
            "--mirror and --from-dir apply to one data set at a time: name it "
            "(`imututorial fetch broad --from-dir DIR`)"
        )
    if args.source == "zenodo" and [k for k, _ in plan] != ["recordings"]:
        raise ConfigurationError("--source zenodo holds the recordings only, not BROAD")
    return plan


def _print_check() -> int:
    """Print what the book finds, and which of its sections will be skipped; 0 if all found."""
    from imututorial.io import datasets

    missing = 0
    for need in datasets.BOOK_NEEDS:
        found = datasets.find(need.name, trials=need.trials)
        if found is not None:
            print(f"found {need.label}: {found}")
            continue
        missing += 1
        print(f"MISSING {need.label}: {datasets.explain_missing(need.name, trials=need.trials)}")
        print("  these sections of the book will be skipped: " + "; ".join(need.sections))
    if missing == 0:
        print("Every data set the book uses is available: no section will be skipped.")
    return 0 if missing == 0 else 1


def cmd_fetch(args: argparse.Namespace) -> int:
    from imututorial.io import datasets

    if args.check:
        return _print_check()
    failed = 0
    plan = _fetch_plan(args)
    for key, names in plan:
        try:
            _fetch_one(args, datasets.DATASETS[key], names)
        except ImututorialError as exc:
            if len(plan) == 1:
                raise
            failed += 1  # go on with the other data sets
            print(f"imututorial: error: {key}: {exc}", file=sys.stderr)
    return 2 if failed else 0


def _fetch_one(args: argparse.Namespace, dataset, names: list[str] | None) -> None:
    from imututorial.io import datasets

    if args.source == "zenodo":
        report = datasets.fetch_zenodo(
            names,
            cache=args.cache,
            api=args.zenodo_api,
            record=args.record,
            retries=args.retries,
            progress=not args.no_progress,
        )
        print(f"Zenodo record {report.record.id}: {report.record.title} ({report.record.url})")
    elif args.from_dir:
        report = datasets.import_from_dir(args.from_dir, names, cache=args.cache, dataset=dataset)
    else:
        if dataset.licence:
            print(dataset.notice().rstrip())
        report = datasets.fetch(
            names,
            cache=args.cache,
            base_url=args.mirror,
            retries=args.retries,
            progress=not args.no_progress,
            dataset=dataset,
        )
    for name, p in report.items():
        how = "downloaded" if name in report.downloaded else "already cached"
        if args.from_dir and name in report.downloaded:
            how = "imported"
        print(f"{name}: {how}, verified: {p}")
    for name, p in report.moved_aside.items():
        print(f"{name}: the file that was in the cache did not verify; kept as {p}")
    where = args.from_dir or "the Zenodo record"
    if len(report.missing) > 5:
        print(
            f"{len(report.missing)} files of the registry are not in {where}, e.g. "
            + ", ".join(report.missing[:3])
        )
    else:
        for name in report.missing:
            print(f"{name}: not found in {where}")
    for name in report.unregistered:
        print(f"{name}: in the Zenodo record but not in our registry; not fetched")
    if dataset.licence and args.from_dir and len(report):
        print(dataset.notice().rstrip())
    if report.notice is not None:
        print(f"Source, licence and citation written to {report.notice}")
    print(f"{dataset.key}: {len(report)} files verified in {report.root}")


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
    from imututorial.twin.writer import output_folder

    output_folder(args.out)  # a file given as --out: one-line error before simulating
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
    from imututorial.io.recording import read_session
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
    import warnings

    from imututorial.errors import FallbackWarning
    from imututorial.evaluation.experiment import formatted
    from imututorial.io.lengths import parse_lengths
    from imututorial.pipelines.reproduce import PAPER_RUNS, load_dataset, reproduce, write_outputs

    lengths = parse_lengths(args.lengths) if args.lengths is not None else None
    dataset = load_dataset(args.data)
    methods = args.methods.split(",") if args.methods else None
    runs = args.runs.split(",") if args.runs else PAPER_RUNS
    with warnings.catch_warnings():
        # printed once each below, as one line (Reproduction.notes)
        warnings.simplefilter("ignore", FallbackWarning)
        result = reproduce(
            dataset,
            methods,
            runs,
            preset=args.preset,
            mode=args.alignment,
            indices=args.indices,
            npose_convention=args.npose_convention,
            progress=not args.no_progress,
            lengths_mm=lengths,
        )
    for note in result.notes:
        print(f"imututorial: warning: {note}", file=sys.stderr)
    written = write_outputs(result, args.out)
    print(
        f"{dataset.kind} data set: {dataset.analysis.path.parent}; preset '{args.preset}'; "
        f"N/T-pose convention '{result.npose_convention}'"
    )
    for side, (ua, fa, source) in result.lengths.items():
        print(f"segment lengths {side}: upper arm {ua:.0f} mm, forearm {fa:.0f} mm ({source})")
    for side, (ua, fa) in result.oracle_lengths.items():
        print(f"oracle preset, true lengths {side}: upper arm {ua:.0f} mm, forearm {fa:.0f} mm")
    from imututorial.pipelines.protocol import windows_table

    print("\nThe windows of each run (MATLAB samples, 1-based; seconds from the run's start):")
    print(windows_table(result.protocols, dataset.analysis.sample_rate).to_string(index=False))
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

    from imututorial.pipelines.population import evaluate, write_population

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
    if "preset" in s:  # the preset each method ran (oracle: paper without an oracle variant)
        cols.insert(2, "preset")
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


def cmd_budget(args: argparse.Namespace) -> int:
    import time

    import pandas as pd

    from imututorial.pipelines.budget import SHORT_RECORDING, budget, top_sources, write_budget
    from imututorial.pipelines.reproduce import PAPER_RUNS

    methods = args.methods.split(",") if args.methods else None
    runs = args.runs.split(",") if args.runs else list(PAPER_RUNS)
    sources = args.sources.split(",") if args.sources else None
    motion = {**SHORT_RECORDING, "runs": tuple(runs)} if args.short else None
    t0 = time.perf_counter()
    result = budget(
        args.subjects,
        sources,
        methods,
        runs,
        seed=args.seed,
        jobs=args.workers,
        preset=args.preset,
        motion=motion,
        progress=not args.no_progress,
    )
    elapsed = time.perf_counter() - t0
    written = write_budget(result, args.out)
    print(
        f"{args.subjects} subject(s) × {result.settings['configs']} twin configurations, "
        f"{elapsed:.1f} s; the three sources that add the most to E per method "
        "(removed alone from 'realistic', run-averaged ΔE in mm against the Vicon wrist):"
    )
    with pd.option_context("display.width", 120):
        top = top_sources(result, 3)
        print(top.to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    if len(result.failures):
        print(f"\n{len(result.failures)} method(s) failed on a subject (see the failures file)")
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


def cmd_track(args: argparse.Namespace) -> int:
    import dataclasses
    import warnings

    from imututorial.errors import ConfigurationError
    from imututorial.io.chain import read_chain
    from imututorial.io.imu_table import read_imu_table
    from imututorial.io.validation import DataRepairWarning
    from imututorial.pipelines.tracking import (
        SIX_D_NOTE,
        calibrate_chain,
        method_params,
        track_chain,
        write_outputs,
    )

    out = Path(args.out)
    if out.exists() and not args.force:  # before any work
        raise ConfigurationError(f"--out {out} exists: pass --force to replace it")
    chain = read_chain(args.chain)
    with warnings.catch_warnings():  # the repairs are printed below, one line each
        warnings.simplefilter("ignore", DataRepairWarning)
        table = read_imu_table(
            args.data,
            nan="interpolate" if args.interpolate_nan else "error",
            resample=args.resample,
            out_of_range=args.out_of_range,
        )
    base = method_params(args.method, args.preset)
    overrides = {}
    fields = {f.name: getattr(base, f.name) for f in dataclasses.fields(base)}
    for item in args.set or []:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or key not in fields:
            raise ConfigurationError(
                f"--set {item!r}: expected NAME=VALUE with NAME a parameter of {args.method} "
                f"({', '.join(fields)})"
            )
        overrides[key] = _parse_value(text, fields[key])
    params = method_params(args.method, args.preset, overrides)
    cal = calibrate_chain(
        table,
        chain,
        rest_s=args.rest_s,
        dip_deg=args.dip_deg,
        mag_offset=args.mag_offset,
        hinge_placement=args.hinge_placement,
    )
    result = track_chain(table, chain, cal, args.method, params)
    written = write_outputs(result, out, source=str(Path(args.data)), force=args.force)
    print(
        f"{Path(args.data).name}: {table.n_samples} samples at {table.rate_hz:.6g} Hz, units "
        f"{', '.join(table.units)}; chain {Path(args.chain).name}: "
        f"{', '.join(chain.segments)}; method {args.method} (preset {args.preset})"
    )
    for r in table.repairs:
        print(f"repair: {r}")
    dip = "no magnetometer" if cal.m_ref is None else f"magnetic dip {cal.dip_deg:.2f}°"
    print(f"rest {args.rest_s:g} s; {dip}")
    if result.six_d:
        print(SIX_D_NOTE)
    for seg, e in result.rmse.items():
        print(
            f"{seg}: RMSE total {e['total_deg']:.3f}°, heading {e['heading_deg']:.3f}°, "
            f"inclination {e['inclination_deg']:.3f}° over {e['n_scored']} samples"
        )
    print("Written: " + ", ".join(str(p) for p in written))
    return 0


def _add_selection_args(parser: argparse.ArgumentParser) -> None:
    """``--methods`` and ``--runs`` — which methods to evaluate, on which runs."""
    parser.add_argument("--methods", help="comma-separated registry names (default: all)")
    parser.add_argument("--runs", help="comma-separated runs (default: L_EF,L_SF,L_SA)")


def _add_study_seed(parser: argparse.ArgumentParser) -> None:
    """``--seed`` of a study over twin subjects (each subject's seed derives from it)."""
    parser.add_argument("--seed", type=int, default=0, help="study seed (default 0)")


def _add_no_progress(parser: argparse.ArgumentParser) -> None:
    """``--no-progress`` — switch the tqdm progress bar off."""
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_output_args(parser: argparse.ArgumentParser, out: str) -> None:
    """``--out`` (default ``out``) and ``--no-progress``, the last options of a study command."""
    parser.add_argument("--out", default=out, help="output folder")
    _add_no_progress(parser)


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

    f = sub.add_parser(
        "fetch",
        help="download and verify the data sets: the authors' recordings and BROAD",
        description="Download the data sets into the cache and verify every file against the "
        "git blob SHA-1 of its pinned commit. NAMES: 'recordings' (the default), 'broad' "
        "(the BROAD trials the book uses; --trials/--all-trials for others) or recording files "
        "such as UpS10.mat. --check only reports what the book will find.",
    )
    f.add_argument(
        "names", nargs="*", help="'recordings', 'broad' or files (default: the recordings)"
    )
    f.add_argument("--all", action="store_true", help="every data set (recordings and BROAD)")
    f.add_argument("--trials", nargs="+", metavar="N", help="BROAD trials, e.g. 2 7 16")
    f.add_argument("--all-trials", action="store_true", help="all 39 BROAD trials")
    f.add_argument(
        "--format",
        choices=("hdf5", "mat", "both"),
        default="hdf5",
        help="BROAD trial format (default hdf5)",
    )
    f.add_argument("--cache", help="cache folder (default: $IMUTUTORIAL_DATA or data/recordings)")
    f.add_argument("--mirror", metavar="URL", help="another base URL laid out like the repository")
    f.add_argument("--from-dir", metavar="DIR", help="import files you already have (verified)")
    f.add_argument(
        "--source",
        choices=("github", "zenodo"),
        default="github",
        help="where the recordings come from (default: the pinned GitHub commit)",
    )
    f.add_argument("--zenodo-api", metavar="URL", help="Zenodo API base (default: zenodo.org)")
    f.add_argument("--record", metavar="ID", help="the Zenodo record to use, if several match")
    f.add_argument("--retries", type=int, default=3, help="retries per file (default 3)")
    _add_no_progress(f)
    f.add_argument(
        "--check",
        action="store_true",
        help="download nothing; say what the book finds and which sections it would skip",
    )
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
    _add_selection_args(rp)
    rp.add_argument(
        "--preset",
        choices=("authors_code", "paper", "oracle"),
        default="authors_code",
        help="parameters of every method (default: as in the authors' code); oracle (twin "
        "data only): methods 4 and 5 get the subject's true geometry, the others 'paper'",
    )
    rp.add_argument(
        "--alignment",
        choices=("proper", "best", "improper"),
        default="proper",
        help="rotation aligning each estimate with the Vicon wrist (default: proper; 'best' is "
        "the authors' choice between a rotation and a reflection)",
    )
    rp.add_argument(
        "--indices",
        choices=("auto", "paper", "derive"),
        default="auto",
        help="the windows of each run (alignment origins, evaluated range, cycles, N-pose "
        "rows): 'auto' (default) uses the authors' indices for the authors' own files "
        "(recognised by content), each checked against the data and derived where its check "
        "fails, and derives every other session's from its data; 'paper' uses the authors' "
        "indices for any session; 'derive' derives them all. The chosen windows are written "
        "to windows.csv beside Table 1",
    )
    rp.add_argument(
        "--npose-convention",
        choices=("palms_to_thighs", "authors", "auto"),
        default=None,
        help="how the subject stood in the N/T-pose session (default: 'authors' for the "
        "authors' own calibration file, as pepmodel.m assumes, else 'auto': the one under "
        "which the upper arm's and forearm's N-pose fields agree)",
    )
    rp.add_argument(
        "--lengths",
        metavar="UA,FA",
        help="the subject's upper-arm and forearm lengths in mm, tape-measured (e.g. 312,251; "
        "150-500 mm each); default: the lengths.csv beside the sessions (columns "
        "side,segment,length_mm), else the authors' for their own files, else an "
        "anthropometric guess with a warning",
    )
    _add_output_args(rp, "_build/reproduce")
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
    _add_selection_args(ev)
    _add_study_seed(ev)
    ev.add_argument("--jobs", type=int, default=1, help="worker processes (-1: every core)")
    ev.add_argument(
        "--scheduler", metavar="tcp://HOST:PORT", help="a Dask distributed scheduler to use"
    )
    ev.add_argument(
        "--preset",
        default="authors_code",
        help="parameter preset of every method: authors_code (default), paper, oracle "
        "(methods 4 and 5 get each subject's true geometry, the others 'paper'), or any "
        "other preset the methods register",
    )
    ev.add_argument(
        "--set",
        action="append",
        metavar="GROUP.FIELD=VALUE",
        help="change the profile, e.g. --set soft_tissue.upper_arm_axial=[0,0] (repeatable)",
    )
    _add_output_args(ev, "_build/population")
    ev.set_defaults(func=cmd_evaluate)

    bu = sub.add_parser(
        "budget",
        help="the error budget: how much of E each error source of the twin explains",
        description="Switch every error source of the twin's 'realistic' profile off alone "
        "(and on alone from 'ideal'), evaluate the methods over N subjects (the same subjects "
        "in every configuration) and report per method and run the change of E and C each "
        "source causes (mean, sd, 95 %% CI over the subjects): CSV tables with a "
        "datapackage.json, a Markdown summary and a tornado chart. The cost is "
        "(configurations × subjects) subject evaluations: restrict it with --methods, --runs, "
        "--sources, --short.",
    )
    bu.add_argument("--subjects", type=int, default=10, help="number of subjects (default 10)")
    bu.add_argument("--workers", type=int, default=1, help="worker processes (-1: every core)")
    _add_selection_args(bu)
    bu.add_argument(
        "--sources",
        help="comma-separated error sources (default: all; see imututorial.pipelines.budget)",
    )
    _add_study_seed(bu)
    bu.add_argument("--preset", default="authors_code", help="parameter preset of every method")
    bu.add_argument(
        "--short",
        action="store_true",
        help="a short recording: the subjects perform only --runs, with one slow and one fast "
        "repetition each (a quick look; the default is the full protocol)",
    )
    _add_output_args(bu, "_build/budget")
    bu.set_defaults(func=cmd_budget)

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

    tk = sub.add_parser(
        "track",
        help="run a method on your own recording (plain CSV/HDF5 table + CHAIN.yaml)",
        description="Track every unit of a chain in a recording of your own. DATA is a plain "
        "table (see imututorial.io.imu_table: time in s, <unit>_acc_x.. m/s², <unit>_gyro_x.. "
        "rad/s, optional <unit>_mag_x.., optional reference <unit>_quat_w..z); CHAIN is a "
        "CHAIN.yaml (see imututorial.io.chain). The first --rest-s seconds must be a static rest "
        "(gyro bias, reference vectors). Writes OUT/orientations.csv, positions.csv (where the "
        "chain gives lengths), errors.csv (where the file has references) and track.rrd.",
    )
    tk.add_argument("--data", required=True, help="the recording (.csv, .h5 or .hdf5)")
    tk.add_argument("--chain", required=True, help="the chain description (CHAIN.yaml)")
    tk.add_argument(
        "--method",
        default="m3-pure",
        choices=("m1", "m2", "m3-pure", "m3-perfect", "m4", "m5"),
        help="registry name of a per-segment method (default m3-pure), or a chain method "
        "(m4, m5: the whole chain at once; every unit needs its placement rotation and the "
        "rest must be the chain's zero configuration)",
    )
    tk.add_argument(
        "--preset",
        choices=("paper", "authors_code"),
        default="paper",
        help="the method's parameter preset (default: paper)",
    )
    tk.add_argument(
        "--set", action="append", metavar="NAME=VALUE", help="override a parameter (repeatable)"
    )
    tk.add_argument("--out", required=True, help="output folder (must not exist unless --force)")
    tk.add_argument("--force", action="store_true", help="replace an existing output folder")
    tk.add_argument("--rest-s", type=float, default=1.0, help="initial rest, s (default 1)")
    tk.add_argument("--dip-deg", type=float, help="magnetic dip, deg (default: from the rest)")
    tk.add_argument(
        "--mag-offset",
        choices=("none", "fit"),
        default="none",
        help="magnetometer hard iron: keep the file's field (default) or fit an ellipsoid",
    )
    tk.add_argument(
        "--hinge-placement",
        action="store_true",
        help="find the placement rotation of a unit on a hinge segment (none in the chain, its "
        "parent's given) from the gyros during the motion (Seel et al. 2014)",
    )
    tk.add_argument(
        "--resample",
        action="store_true",
        help="interpolate irregular timestamps onto a uniform grid instead of failing",
    )
    tk.add_argument(
        "--interpolate-nan", action="store_true", help="fill short NaN runs instead of failing"
    )
    tk.add_argument(
        "--out-of-range",
        choices=("interpolate", "error", "keep"),
        default="interpolate",
        help="samples beyond a unit's full scale (default: interpolate, with a warning)",
    )
    tk.set_defaults(func=cmd_track)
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
    except OSError as exc:  # a folder that cannot be written, a full disk, ...
        print(f"imututorial: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("imututorial: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
