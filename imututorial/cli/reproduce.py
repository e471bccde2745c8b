"""``imututorial reproduce``: the paper's Section 4 on UpS-format sessions, real or twin."""

from __future__ import annotations

import argparse
import sys
import warnings

from imututorial.cli import _args
from imututorial.errors import FallbackWarning

#: The line under ``imututorial --help``.
HELP = "the paper's Section 4 on UpS-format sessions (real or twin): Tables 1-2, Figs 7-8"
#: The text under the usage of ``imututorial reproduce --help`` (none).
DESCRIPTION = None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``imututorial reproduce`` to ``parser``."""
    parser.add_argument(
        "--data",
        required=True,
        help="folder with UpS1/UpS4/UpS10.mat (real) or TwinS1/TwinS4/TwinS10.mat",
    )
    _args.add_selection_args(parser)
    parser.add_argument(
        "--preset",
        choices=("authors_code", "paper", "oracle"),
        default="authors_code",
        help="parameters of every method (default: as in the authors' code); oracle (twin "
        "data only): methods 4 and 5 get the subject's true geometry, the others 'paper'",
    )
    parser.add_argument(
        "--alignment",
        choices=("proper", "best", "improper"),
        default="proper",
        help="rotation aligning each estimate with the Vicon wrist (default: proper; 'best' is "
        "the authors' choice between a rotation and a reflection)",
    )
    parser.add_argument(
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
    parser.add_argument(
        "--npose-convention",
        choices=("palms_to_thighs", "authors", "auto"),
        default=None,
        help="how the subject stood in the N/T-pose session (default: 'authors' for the "
        "authors' own calibration file, as pepmodel.m assumes, else 'auto': the one under "
        "which the upper arm's and forearm's N-pose fields agree)",
    )
    parser.add_argument(
        "--lengths",
        metavar="UA,FA",
        help="the subject's upper-arm and forearm lengths in mm, tape-measured (e.g. 312,251; "
        "150-500 mm each); default: the lengths.csv beside the sessions (columns "
        "side,segment,length_mm), else the authors' for their own files, else an "
        "anthropometric guess with a warning",
    )
    _args.add_output_args(parser, "_build/reproduce")


def run(args: argparse.Namespace) -> int:
    """Run ``imututorial reproduce`` with the parsed ``args``; the exit status."""
    from imututorial.evaluation.experiment import formatted
    from imututorial.io.lengths import parse_lengths
    from imututorial.pipelines.reproduce import PAPER_RUNS, load_dataset, reproduce, write_outputs

    lengths = parse_lengths(args.lengths) if args.lengths is not None else None
    _args.check_out(args)  # before any work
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
    written = write_outputs(result, args.out, force=args.force, force_hint="--force")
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
