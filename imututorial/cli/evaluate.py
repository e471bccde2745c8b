"""``imututorial evaluate``: evaluate the methods over a population of twin subjects."""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

from imututorial.cli import _args

#: The line under ``imututorial --help``.
HELP = "evaluate the methods over a population of twin subjects (E, C: mean, sd, 95 %% CI)"
#: The text under the usage of ``imututorial evaluate --help``.
DESCRIPTION = (
    "Simulate N twin subjects of a profile (each from its own seed), run the "
    "methods through the Section-4 pipeline and report E and C per method and run across "
    "subjects (CSV, Markdown, a figure). Subjects run in parallel with --jobs, or on a Dask "
    "scheduler with --scheduler; the results for a seed are the same either way."
)


#: The prefix of the folder, made new beside ``--out``, that holds the finished subjects of a
#: study on a scheduler until its tables are written (a study cut short leaves it there, and
#: says so); beside and not inside ``--out``, which holds only what the outputs' manifest lists.
PARTS = ".parts-"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``imututorial evaluate`` to ``parser``."""
    parser.add_argument(
        "--profile",
        default="realistic",
        choices=("realistic", "ideal", "noise-free"),
        help="twin profile (default: realistic)",
    )
    parser.add_argument("--subjects", type=_args.count, default=20, help="number of subjects")
    _args.add_selection_args(parser)
    _args.add_study_seed(parser)
    _args.add_jobs(parser)
    parser.add_argument(
        "--scheduler",
        type=_args.scheduler_address,
        metavar="tcp://HOST:PORT",
        help="a Dask distributed scheduler to use (HOST:PORT means tcp://HOST:PORT)",
    )
    parser.add_argument(
        "--preset",
        default="authors_code",
        help="parameter preset of every method: authors_code (default), paper, oracle "
        "(methods 4 and 5 get each subject's true geometry, the others 'paper'), or any "
        "other preset the methods register",
    )
    parser.add_argument(
        "--set",
        action="append",
        metavar="GROUP.FIELD=VALUE",
        help="change the profile, e.g. --set soft_tissue.upper_arm_axial=[0,0] (repeatable)",
    )
    _args.add_output_args(parser, "_build/population")


def run(args: argparse.Namespace) -> int:
    """Run ``imututorial evaluate`` with the parsed ``args``; the exit status."""
    import pandas as pd

    from imututorial.pipelines.population import evaluate, write_population

    _args.check_out(args)  # before any work
    args.noise_free = False
    runs_arg, args.runs = args.runs, None  # the subjects perform every run; these are evaluated
    config = _args.twin_config_from_args(args)
    methods = args.methods.split(",") if args.methods else None
    runs = runs_arg.split(",") if runs_arg else None
    # on a scheduler (a study of any size) the finished subjects go to disk as they arrive
    parts = _parts_folder(Path(args.out)) if args.scheduler else None
    t0 = time.perf_counter()
    try:
        study = _evaluate(evaluate, args, methods, runs, config, parts)
    except BaseException:
        if parts is not None:
            warn = "imututorial: warning: the study stopped; the subjects it finished are kept in"
            print(f"{warn} {parts}", file=sys.stderr)
        raise
    elapsed = time.perf_counter() - t0
    study.settings["profile"] = args.profile + (" with --set" if args.set else "")
    written = write_population(study, args.out, force=args.force, force_hint="--force")
    if parts is not None:  # the study's tables are written: the parts are no longer needed
        shutil.rmtree(parts)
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


def _parts_folder(out: Path) -> Path:
    """A new folder beside ``out`` (``out`` itself holds only the outputs' manifest's files)."""
    parent = out.resolve().parent
    parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=f"{out.name}{PARTS}", dir=parent))


def _evaluate(evaluate, args: argparse.Namespace, methods, runs, config, parts):
    """The study of ``imututorial evaluate``, streamed to ``parts`` (on a scheduler)."""
    return evaluate(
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
        stream_to=parts,
    )
