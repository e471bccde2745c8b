"""``imututorial fetch``: download and verify the data sets, or say what the book finds."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from imututorial.cli import _args
from imututorial.errors import ConfigurationError, DataNotFoundError, ImututorialError

#: The line under ``imututorial --help``.
HELP = "download and verify the data sets: the authors' recordings and BROAD"
#: The text under the usage of ``imututorial fetch --help``.
DESCRIPTION = (
    "Download the data sets into the cache and verify every file against the "
    "git blob SHA-1 of its pinned commit. NAMES: 'recordings' (the default), 'broad' "
    "(the BROAD trials the book uses; --trials/--all-trials for others) or recording files "
    "such as UpS10.mat. --check only reports what the book will find."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``imututorial fetch`` to ``parser``."""
    parser.add_argument(
        "names", nargs="*", help="'recordings', 'broad' or files (default: the recordings)"
    )
    parser.add_argument("--all", action="store_true", help="every data set (recordings and BROAD)")
    parser.add_argument("--trials", nargs="+", metavar="N", help="BROAD trials, e.g. 2 7 16")
    parser.add_argument("--all-trials", action="store_true", help="all 39 BROAD trials")
    parser.add_argument(
        "--format",
        choices=("hdf5", "mat", "both"),
        default="hdf5",
        help="BROAD trial format",
    )
    parser.add_argument(
        "--cache", help="cache folder (default: $IMUTUTORIAL_DATA or data/recordings)"
    )
    parser.add_argument(
        "--mirror", metavar="URL", help="another base URL laid out like the repository"
    )
    parser.add_argument(
        "--from-dir", metavar="DIR", help="import files you already have (verified)"
    )
    parser.add_argument(
        "--source",
        choices=("github", "zenodo"),
        default="github",
        help="where the recordings come from (default: the pinned GitHub commit)",
    )
    parser.add_argument("--zenodo-api", metavar="URL", help="Zenodo API base (default: zenodo.org)")
    parser.add_argument("--record", metavar="ID", help="the Zenodo record to use, if several match")
    parser.add_argument(
        "--retries", type=_args.non_negative_int, default=3, help="retries per file, >= 0"
    )
    _args.add_no_progress(parser)
    parser.add_argument(
        "--check",
        action="store_true",
        help="download nothing; say what the book finds and which sections it would skip",
    )


def _fetch_plan(args: argparse.Namespace) -> list[tuple[str, list[str] | None]]:
    """(data set key, names or None) for each data set ``imututorial fetch`` was asked for."""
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


def _print_check(cache: str | None) -> int:
    """Print what the book finds (in ``cache``, given as --cache, else the default cache, then
    the reference folders), and which of its sections will be skipped; 0 if all found."""
    from imututorial.io import datasets
    from imututorial.io.files import shown_path

    missing = 0
    for need in datasets.BOOK_NEEDS:
        found = datasets.find(need.name, trials=need.trials, cache=cache)
        if found is not None:
            print(f"found {need.label}: {shown_path(found)}")
            continue
        missing += 1
        why = datasets.explain_missing(need.name, trials=need.trials, cache=cache)
        print(f"MISSING {need.label}: {why}")
        print("  these sections of the book will be skipped: " + "; ".join(need.sections))
    if missing == 0:
        print("Every data set the book uses is available: no section will be skipped.")
    return 0 if missing == 0 else 1


def run(args: argparse.Namespace) -> int:
    """Run ``imututorial fetch`` with the parsed ``args``; the exit status."""
    from imututorial.io import datasets

    if args.check:
        return _print_check(args.cache)
    failed = 0
    plan = _fetch_plan(args)
    for key, names in plan:
        try:
            failed += _fetch_one(args, datasets.DATASETS[key], names)
        except ImututorialError as exc:
            if len(plan) == 1:
                raise
            failed += 1  # go on with the other data sets
            print(f"imututorial: error: {key}: {exc}", file=sys.stderr)
    return 2 if failed else 0


def _fetch_one(args: argparse.Namespace, dataset, names: list[str] | None) -> int:
    """Fetch or import one data set; 1 if a file was rejected (each named on stderr), else 0."""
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
        report = datasets.import_from_dir(
            args.from_dir, names, cache=args.cache, dataset=dataset, strict=False
        )
        if not len(report) and not report.rejected:
            empty = not any(Path(args.from_dir).iterdir())
            raise DataNotFoundError(
                f"--from-dir {args.from_dir}: no file of the {dataset.key!r} data set there ("
                + ("the folder is empty" if empty else f"looked for {_some(report.missing)}")
                + ")"
            )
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
    for message in report.rejected.values():
        print(f"imututorial: error: {message}; not imported", file=sys.stderr)
    print(f"{dataset.key}: {len(report)} files verified in {report.root}")
    if report.rejected:
        print(
            f"{dataset.key}: {len(report.rejected)} file(s) of {args.from_dir} did not verify "
            "and were not imported (listed above)"
        )
    return 1 if report.rejected else 0


def _some(names: list[str]) -> str:
    """``a, b, c`` or ``a, b, c, ... (N files)``, for a message."""
    if len(names) <= 3:
        return ", ".join(names)
    return ", ".join(names[:3]) + f", ... ({len(names)} files)"
