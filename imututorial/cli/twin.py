"""``imututorial twin``: simulate the experiment's sessions, with their ground truth."""

from __future__ import annotations

import argparse
import time

from imututorial.cli import _args

#: The line under ``imututorial --help``.
HELP = "simulate the experiment (static, calibration, analysis sessions) with ground truth"
#: The text under the usage of ``imututorial twin --help``.
DESCRIPTION = (
    "Write TwinS1/TwinS4/TwinS10 .mat sessions in the authors' format and "
    "their *_truth.h5 files. Every error source can be set with --set GROUP.FIELD=VALUE, "
    "e.g. --set imu.gyro_bias=0 --set vicon.lag_samples=3 --set motion.mount_jitter_deg=0 "
    "--set anthropometry.upper_arm=0.3 (groups: imu, vicon, camera, motion, anthropometry, "
    "subject, soft_tissue; see imututorial.twin.config)."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``imututorial twin`` to ``parser``."""
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--seed", type=_args.non_negative_int, default=0, help="random seed, >= 0")
    parser.add_argument("--noise-free", action="store_true", help="switch every error source off")
    parser.add_argument(
        "--profile",
        choices=("ideal", "noise-free", "realistic"),
        help="start from a named profile (realistic: a subject drawn from the seed)",
    )
    parser.add_argument("--runs", help="comma-separated runs, e.g. L_EF,L_SF (default: all ten)")
    parser.add_argument(
        "--real-left-elbow",
        metavar="RESULTS_MAT",
        help="drive the left EF run with the real elbow angle from this results file",
    )
    parser.add_argument(
        "--disturbance",
        action="store_true",
        help="add the default local magnetic disturbance region",
    )
    parser.add_argument(
        "--set",
        action="append",
        metavar="GROUP.FIELD=VALUE",
        help="override any setting (repeatable)",
    )
    _args.add_force(parser, "--overwrite")


def run(args: argparse.Namespace) -> int:
    """Run ``imututorial twin`` with the parsed ``args``; the exit status."""
    from imututorial.twin import simulate_all, write_sessions

    _args.check_out(args)  # before simulating
    config = _args.twin_config_from_args(args)
    t0 = time.perf_counter()
    sessions = simulate_all(config)
    t1 = time.perf_counter()
    paths = write_sessions(sessions, args.out, overwrite=args.force, force_hint="--force")
    t2 = time.perf_counter()
    for s in sessions.values():
        print(
            f"{s.name}: {s.kind}, {s.n_samples} samples, segments: {', '.join(s.segments) or '-'}"
        )
    print(f"simulated in {t1 - t0:.1f} s, written in {t2 - t1:.1f} s:")
    for p in paths:
        print(f"  {p}")
    return 0
