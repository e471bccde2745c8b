"""``imututorial track``: run a method on a recording of one's own (table and CHAIN.yaml)."""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

from imututorial.cli import _args
from imututorial.errors import ConfigurationError

#: The line under ``imututorial --help``.
HELP = "run a method on your own recording (plain CSV/HDF5 table + CHAIN.yaml)"
#: The text under the usage of ``imututorial track --help``.
DESCRIPTION = (
    "Track every unit of a chain in a recording of your own. DATA is a plain "
    "table (see imututorial.io.imu_table: time in s, <unit>_acc_x.. m/s², <unit>_gyro_x.. "
    "rad/s, optional <unit>_mag_x.., optional reference <unit>_quat_w..z); CHAIN is a "
    "CHAIN.yaml (see imututorial.io.chain). The first --rest-s seconds must be a static rest "
    "(gyro bias, reference vectors). Writes OUT/orientations.csv, positions.csv (where the "
    "chain gives lengths), errors.csv (where the file has references) and track.rrd. A "
    "recording of more than an hour at 100 Hz (imututorial.pipelines.streaming.STREAM_ROWS "
    "rows), or any with --stream, is read, tracked and written in pieces: track.h5 (HDF5: "
    "the orientations and positions tables) and errors.csv, no track.rrd."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``imututorial track`` to ``parser``."""
    parser.add_argument("--data", required=True, help="the recording (.csv, .h5 or .hdf5)")
    parser.add_argument("--chain", required=True, help="the chain description (CHAIN.yaml)")
    parser.add_argument(
        "--method",
        default="m3-pure",
        choices=("m1", "m2", "m3-pure", "m3-perfect", "m4", "m5"),
        help="registry name of a per-segment method (default m3-pure), or a chain method "
        "(m4, m5: the whole chain at once; every unit needs its placement rotation and the "
        "rest must be the chain's zero configuration)",
    )
    parser.add_argument(
        "--preset",
        choices=("paper", "authors_code"),
        default="paper",
        help="the method's parameter preset (default: paper)",
    )
    parser.add_argument(
        "--set", action="append", metavar="NAME=VALUE", help="override a parameter (repeatable)"
    )
    parser.add_argument(
        "--out", required=True, help="output folder (must not exist unless --force)"
    )
    parser.add_argument("--force", action="store_true", help="replace an existing output folder")
    parser.add_argument("--rest-s", type=float, default=1.0, help="initial rest, s (default 1)")
    parser.add_argument("--dip-deg", type=float, help="magnetic dip, deg (default: from the rest)")
    parser.add_argument(
        "--mag-offset",
        choices=("none", "fit"),
        default="none",
        help="magnetometer hard iron: keep the file's field (default) or fit an ellipsoid",
    )
    parser.add_argument(
        "--hinge-placement",
        action="store_true",
        help="find the placement rotation of a unit on a hinge segment (none in the chain, its "
        "parent's given) from the gyros during the motion (Seel et al. 2014)",
    )
    parser.add_argument(
        "--resample",
        action="store_true",
        help="interpolate irregular timestamps onto a uniform grid instead of failing",
    )
    parser.add_argument(
        "--interpolate-nan", action="store_true", help="fill short NaN runs instead of failing"
    )
    parser.add_argument(
        "--stream",
        action="store_true",
        help="read, track and write the recording in pieces (track.h5; automatic for a "
        "recording of more than an hour at 100 Hz)",
    )
    parser.add_argument(
        "--out-of-range",
        choices=("interpolate", "error", "keep"),
        default="interpolate",
        help="samples beyond a unit's full scale (default: interpolate, with a warning)",
    )


def run(args: argparse.Namespace) -> int:
    """Run ``imututorial track`` with the parsed ``args``; the exit status."""
    from imututorial.io.chain import read_chain
    from imututorial.io.imu_table import read_imu_table
    from imututorial.io.validation import DataRepairWarning
    from imututorial.pipelines.tracking import calibrate_chain, track_chain, write_outputs

    out = Path(args.out)
    if out.exists() and not args.force:  # before any work
        raise ConfigurationError(f"--out {out} exists: pass --force to replace it")
    chain = read_chain(args.chain)
    if args.stream or _long(args.data):
        return _run_streamed(args, chain)
    with warnings.catch_warnings():  # the repairs are printed below, one line each
        warnings.simplefilter("ignore", DataRepairWarning)
        table = read_imu_table(
            args.data,
            nan="interpolate" if args.interpolate_nan else "error",
            resample=args.resample,
            out_of_range=args.out_of_range,
        )
    params = _params(args)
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
    what = (table.n_samples, table.rate_hz, table.units, table.repairs)
    return _report(args, chain, what, cal, result.six_d, result.rmse, written)


def _report(args, chain, what, cal, six_d: bool, rmse, written, streamed: bool = False) -> int:
    """Print what ``imututorial track`` did (``what``: rows, rate, units, repairs); 0."""
    from imututorial.pipelines.tracking import SIX_D_NOTE

    n, rate, units, repairs = what
    print(
        f"{Path(args.data).name}: {n} samples at {rate:.6g} Hz, units "
        f"{', '.join(units)}; chain {Path(args.chain).name}: "
        f"{', '.join(chain.segments)}; method {args.method} (preset {args.preset})"
        + ("; streamed" if streamed else "")
    )
    for r in repairs:
        print(f"repair: {r}")
    dip = "no magnetometer" if cal.m_ref is None else f"magnetic dip {cal.dip_deg:.2f}°"
    print(f"rest {args.rest_s:g} s; {dip}")
    if six_d:
        print(SIX_D_NOTE)
    for seg, e in rmse.items():
        print(
            f"{seg}: RMSE total {e['total_deg']:.3f}°, heading {e['heading_deg']:.3f}°, "
            f"inclination {e['inclination_deg']:.3f}° over {e['n_scored']} samples"
        )
    print("Written: " + ", ".join(str(p) for p in written))
    return 0


def _params(args: argparse.Namespace):
    """The method's ``Params``: the preset with the ``--set`` overrides (checked names)."""
    import dataclasses  # here, not at the top: with inspect, 30 ms of ``imututorial --help``

    from imututorial.pipelines.tracking import method_params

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
        overrides[key] = _args.parse_value(text, fields[key])
    params = method_params(args.method, args.preset, overrides)
    return params


def _long(data: str) -> bool:
    """Whether the recording at ``data`` is long enough to be streamed."""
    from imututorial.io.imu_stream import count_rows
    from imututorial.pipelines.streaming import STREAM_ROWS

    return count_rows(data) > STREAM_ROWS


def _run_streamed(args: argparse.Namespace, chain) -> int:
    """``imututorial track`` in pieces (:func:`imututorial.pipelines.streaming.track_streamed`)."""
    from imututorial.pipelines.streaming import track_streamed

    for flag, on in (
        ("--resample", args.resample),
        ("--hinge-placement", args.hinge_placement),
        ("--mag-offset fit", args.mag_offset == "fit"),
    ):
        if on:
            raise ConfigurationError(
                f"{flag} needs the whole recording in memory: not with a streamed run "
                "(--stream, or a recording of more than "
                "imututorial.pipelines.streaming.STREAM_ROWS rows)"
            )
    params = _params(args)
    res = track_streamed(
        args.data,
        chain,
        args.method,
        params,
        args.out,
        force=args.force,
        rest_s=args.rest_s,
        dip_deg=args.dip_deg,
        nan="interpolate" if args.interpolate_nan else "error",
        out_of_range=args.out_of_range,
    )
    what = (res.n_samples, res.rate_hz, res.units, res.repairs)
    return _report(args, chain, what, res.calibration, res.six_d, res.rmse, res.written, True)
