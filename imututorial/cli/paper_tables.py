"""``imututorial paper-tables``: Tables 1 and 2 from the authors' stored results."""

from __future__ import annotations

import argparse
from pathlib import Path

from imututorial.cli import _args
from imututorial.errors import DataNotFoundError

RESULTS_FILE = "model_res_290715_1314.mat"

#: The line under ``imututorial --help``.
HELP = "regenerate Table 1 (EFE) and Table 2 for methods 4 and 5 from the stored results"
#: The text under the usage of ``imututorial paper-tables --help`` (none).
DESCRIPTION = None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``imututorial paper-tables`` to ``parser``."""
    parser.add_argument(
        "--results", help=f"path of {RESULTS_FILE} (default: fetch cache, shared data)"
    )
    parser.add_argument(
        "--out", default="_build/paper-tables", help="output folder for CSV/Markdown"
    )
    _args.add_force(parser)
    parser.add_argument(
        "--mode",
        choices=("best", "proper", "improper"),
        default="best",
        help="rotation allowed by the alignment (default: the authors' best of both)",
    )


def _results_path(explicit: str | None) -> Path:
    from imututorial.io import datasets
    from imututorial.io.files import shown_path

    if explicit:
        return Path(explicit)
    found = datasets.find(RESULTS_FILE)
    if found is None:
        raise DataNotFoundError(
            f"{RESULTS_FILE} not found in {shown_path(datasets.cache_dir())} or the reference "
            f"folders {[shown_path(d) for d in datasets.reference_data_dirs()]}: run "
            "'imututorial fetch "
            f"{RESULTS_FILE}', or 'imututorial fetch --from-dir DIR' if you have it, or pass "
            "--results PATH"
        )
    return found


def run(args: argparse.Namespace) -> int:
    """Run ``imututorial paper-tables`` with the parsed ``args``; the exit status."""
    import pandas as pd

    from imututorial.evaluation.experiment import PaperTables, formatted, reproduce_stored
    from imututorial.io.files import shown_path
    from imututorial.io.results import read_stored_results

    _args.check_out(args)  # before any work
    path = _results_path(args.results)
    results = read_stored_results(path)
    tables = PaperTables.from_evaluations(reproduce_stored(results, mode=args.mode))
    written = tables.write(args.out, force=args.force, force_hint="--force")
    with pd.option_context("display.width", 120, "display.max_columns", 20):
        print(f"Regenerated from the authors' stored results: {shown_path(path)}")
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
