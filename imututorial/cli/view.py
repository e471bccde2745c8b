"""``imututorial view``: show a recording or a session in the rerun viewer, or save it."""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from imututorial.errors import DataNotFoundError, ImututorialError

#: The line under ``imututorial --help``.
HELP = "open a rerun recording (.rrd) or an UpS session (.mat) in the viewer"
#: The text under the usage of ``imututorial view --help``.
DESCRIPTION = (
    "Open FILE in the rerun viewer. FILE is a recording (.rrd) or a session "
    "(.mat, real or twin; a twin's <stem>_truth.h5 beside it adds the true sensor frames "
    "and the skeleton). With --save the session is only written as an .rrd file (no "
    "viewer)."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``imututorial view`` to ``parser``."""
    parser.add_argument("file", help="a .rrd recording or a .mat session")
    parser.add_argument(
        "--save", metavar="OUT.rrd", help="write the session's recording; no viewer"
    )
    parser.add_argument(
        "--segment", metavar="NAME", help="only this part of the session, e.g. L_EF"
    )
    parser.add_argument("--web", action="store_true", help="serve the web viewer on 127.0.0.1")


def run(args: argparse.Namespace) -> int:
    """Run ``imututorial view`` with the parsed ``args``; the exit status."""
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
    with tempfile.TemporaryDirectory(prefix="imututorial-view-") as tmp:
        name = f"{path.stem}-{args.segment}.rrd" if args.segment else f"{path.stem}.rrd"
        rrd = _session_to_rrd(path, Path(tmp) / name, args.segment)
        return _open_viewer(rrd, args.web)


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
