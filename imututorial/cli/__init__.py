"""The ``imututorial`` command line.

Every command reports bad input as one line ``imututorial: error: ...`` (no traceback) and
exits with status 2, and every repair or fallback as one line ``imututorial: warning: ...``;
success exits 0. Arguments are checked before any work (their rules are in
``imututorial.cli._args``), ``--out`` included: a command writes into a folder of its own
(:class:`imututorial.io.outputs.OutputFolder`), and ``--force`` replaces only what an earlier
run wrote there.

Each command is a module of this package (:mod:`imututorial.cli.fetch` for ``imututorial
fetch``): its ``HELP`` line and ``DESCRIPTION``, ``add_arguments(parser)`` beside ``run(args)``.
:data:`~imututorial.cli.COMMANDS` names them in the order of ``imututorial --help``, and
:func:`~imututorial.cli.main` is the one place that turns an error into a message and an exit
status. A command module imports the package's heavy parts inside ``run``, so that
``imututorial --help`` starts fast.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Sequence

from imututorial import __version__
from imututorial.cli import (
    _args,
    budget,
    course,
    evaluate,
    fetch,
    paper_tables,
    reproduce,
    track,
    twin,
    view,
)
from imututorial.errors import (
    ImututorialError,
    ImututorialWarning,
    format_warning,
    install_warning_format,
)

#: Command name → its module (``HELP``, ``DESCRIPTION``, ``add_arguments``, ``run``), in the
#: order of ``imututorial --help``.
#:
#: :meta hide-value:
COMMANDS = {
    "paper-tables": paper_tables,
    "fetch": fetch,
    "reproduce": reproduce,
    "twin": twin,
    "evaluate": evaluate,
    "budget": budget,
    "view": view,
    "track": track,
    "course": course,
}


def build_parser() -> argparse.ArgumentParser:
    """The parser of the ``imututorial`` command line, one subcommand per entry of COMMANDS.

    Returns
    -------
    argparse.ArgumentParser
        The parser; a parsed command line's ``func`` is its command's ``run``.
    """
    parser = _args.Parser(
        prog="imututorial",
        description="IMU upper-limb motion tracking: reproduce Filippeschi et al. (2017).",
        formatter_class=_args.HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, command in COMMANDS.items():
        command_parser = sub.add_parser(
            name,
            help=command.HELP,
            description=command.DESCRIPTION,
            formatter_class=_args.HelpFormatter,
        )
        command.add_arguments(command_parser)
        command_parser.set_defaults(func=command.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line ``argv`` (default: ``sys.argv[1:]``); the exit status.

    Parameters
    ----------
    argv : Sequence[str] or None
        The arguments after ``imututorial``.

    Returns
    -------
    int
        0 on success; 2 for bad input (an :class:`~imututorial.errors.ImututorialError`,
        printed as one line ``imututorial: error: ...``), 1 for a file system error, 130 when
        interrupted; a closed output pipe ends quietly with 0. Every repair and fallback
        shows as one line ``imututorial: warning: ...`` on stderr
        (:func:`~imututorial.errors.install_warning_format`).
    """
    install_warning_format()
    args = build_parser().parse_args(argv)
    with warnings.catch_warnings():
        warnings.showwarning = _shown_on_stderr(warnings.showwarning)
        return _run(args)


def _shown_on_stderr(previous):
    """A ``warnings.showwarning`` that prints the package's warnings on stderr as one line
    (wherever ``previous``, e.g. a test runner's recorder, would have put them) and hands
    every other warning to ``previous``."""

    def show(message, category, filename, lineno, file=None, line=None):
        if isinstance(category, type) and issubclass(category, ImututorialWarning):
            print(format_warning(message, category, filename, lineno), end="", file=sys.stderr)
        else:
            previous(message, category, filename, lineno, file, line)

    return show


def _run(args: argparse.Namespace) -> int:
    try:
        return int(args.func(args) or 0)
    except ImututorialError as exc:
        print(f"imututorial: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into a pager or head that closed early
        sys.stderr.close()
        return 0
    except OSError as exc:  # a folder that cannot be written, a full disk, ...
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"imututorial: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("imututorial: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
