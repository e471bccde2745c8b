"""``imututorial budget``: how much of the error each error source of the twin explains."""

from __future__ import annotations

import argparse
import time

from imututorial.cli import _args

#: The line under ``imututorial --help``.
HELP = "the error budget: how much of E each error source of the twin explains"
#: The text under the usage of ``imututorial budget --help``.
DESCRIPTION = (
    "Switch every error source of the twin's 'realistic' profile off alone "
    "(and on alone from 'ideal'), evaluate the methods over N subjects (the same subjects "
    "in every configuration) and report per method and run the change of E and C each "
    "source causes (mean, sd, 95 %% CI over the subjects): CSV tables with a "
    "datapackage.json, a Markdown summary and a tornado chart. The cost is "
    "(configurations × subjects) subject evaluations: restrict it with --methods, --runs, "
    "--sources, --short."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``imututorial budget`` to ``parser``."""
    parser.add_argument("--subjects", type=_args.count, default=10, help="number of subjects")
    _args.add_jobs(parser, "--workers")
    _args.add_selection_args(parser)
    parser.add_argument(
        "--sources",
        help="comma-separated error sources (default: all; see imututorial.pipelines.budget)",
    )
    _args.add_study_seed(parser)
    parser.add_argument("--preset", default="authors_code", help="parameter preset of every method")
    parser.add_argument(
        "--short",
        action="store_true",
        help="a short recording: the subjects perform only --runs, with one slow and one fast "
        "repetition each (a quick look; the default is the full protocol)",
    )
    _args.add_output_args(parser, "_build/budget")


def run(args: argparse.Namespace) -> int:
    """Run ``imututorial budget`` with the parsed ``args``; the exit status."""
    import pandas as pd

    from imututorial.pipelines.budget import SHORT_RECORDING, budget, top_sources, write_budget
    from imututorial.pipelines.reproduce import PAPER_RUNS

    _args.check_out(args)  # before any work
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
        jobs=args.jobs,
        preset=args.preset,
        motion=motion,
        progress=not args.no_progress,
    )
    elapsed = time.perf_counter() - t0
    written = write_budget(result, args.out, force=args.force, force_hint="--force")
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
