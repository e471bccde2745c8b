"""Options several commands share, the rules their values follow, and the settings they turn
into (one definition each).

Every value is checked when the command line is parsed, before any work: a bad one ends as one
line ``imututorial: error: ...`` naming the option and what was expected (:class:`Parser`).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from imututorial.errors import ConfigurationError, ImututorialError


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line (and exit 2), like every other error.

    The line names the option and points to the command's ``--help``, instead of the usage
    block argparse prints.
    """

    def error(self, message: str):
        print(f"imututorial: error: {message} (see '{self.prog} --help')", file=sys.stderr)
        raise SystemExit(2)


class HelpFormatter(argparse.HelpFormatter):
    """``--help`` that shows each option's default as ``(default: X)``.

    An option whose help already says its default (``(default: ...)``, for a default that is
    computed or worded), or that has none (``None``, a flag's ``False``), shows none.
    """

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (
            "(default" in text
            or default in (None, False, argparse.SUPPRESS)
            or not action.option_strings
        ):
            return text
        return f"{text} (default: %(default)s)"


def _number(text: str, kind: type) -> int | float:
    value = kind(text)
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(text)
    return value


def non_negative_int(text: str) -> int:
    """An integer ≥ 0 (``--seed``, ``--retries``)."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}")
    return value


def count(text: str) -> int:
    """A number of subjects, retries...: an integer ≥ 1."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return value


def jobs(text: str) -> int:
    """``--jobs``: worker processes, an integer ≥ 1, or -1 for every core."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1 and value != -1:
        raise argparse.ArgumentTypeError(
            f"expected a number of worker processes >= 1, or -1 for every core, got {text!r}"
        )
    return value


def dip_deg(text: str) -> float:
    """``--dip-deg``: the magnetic dip (inclination) in degrees, −90..90 (negative south of
    the magnetic equator)."""
    try:
        value = _number(text, float)
    except ValueError:
        value = math.inf
    if not -90.0 <= value <= 90.0:
        raise argparse.ArgumentTypeError(f"expected a dip angle in degrees, -90..90, got {text!r}")
    return value


def positive_seconds(text: str) -> float:
    """A duration in seconds, > 0."""
    try:
        value = _number(text, float)
    except ValueError:
        value = -1.0
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a duration in seconds > 0, got {text!r}")
    return value


#: The schemes of a Dask scheduler address (``tcp://HOST:PORT``; ``HOST:PORT`` means tcp).
SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")


def scheduler_address(text: str) -> str:
    """``--scheduler``: a Dask scheduler address, ``[tcp|tls|ws|wss|ucx://]HOST:PORT``."""
    from urllib.parse import urlsplit

    expected = f"expected a Dask scheduler address tcp://HOST:PORT (or HOST:PORT), got {text!r}"
    scheme, sep, rest = text.partition("://")
    if not sep:
        scheme, rest = "tcp", text
    if scheme not in SCHEDULER_SCHEMES:
        raise argparse.ArgumentTypeError(
            f"{expected}: scheme {scheme!r} is not one of {', '.join(SCHEDULER_SCHEMES)}"
        )
    try:
        parts = urlsplit(f"//{rest}")
        port = parts.port
    except ValueError:
        port = None
    if not parts.hostname or port is None or not 0 < port < 65536 or parts.path not in ("", "/"):
        raise argparse.ArgumentTypeError(expected)
    return text if sep else f"tcp://{text}"


def add_jobs(parser: argparse.ArgumentParser, *aliases: str) -> None:
    """``--jobs`` — worker processes of a study (``--workers`` is another name for it)."""
    parser.add_argument(
        "--jobs",
        *aliases,
        dest="jobs",
        type=jobs,
        default=1,
        metavar="N",
        help="worker processes: N >= 1, or -1 for every core",
    )


def add_force(parser: argparse.ArgumentParser, *aliases: str) -> None:
    """``--force`` — replace the outputs of an earlier run in ``--out`` (only those)."""
    parser.add_argument(
        "--force",
        *aliases,
        dest="force",
        action="store_true",
        help="replace the outputs of an earlier run in --out (only the files imututorial wrote "
        "there, as its manifest lists them; any other file stops the command)",
    )


def check_out(args: argparse.Namespace) -> None:
    """``--out`` checked before any work: a folder that is missing, empty, or holding only
    earlier outputs (with ``--force``), and writable
    (:func:`imututorial.io.outputs.check_output_folder`)."""
    from imututorial.io.outputs import check_output_folder

    try:
        check_output_folder(args.out, force=args.force, force_hint="--force")
    except ConfigurationError as exc:
        raise ConfigurationError(f"--out {exc}") from exc


def add_selection_args(parser: argparse.ArgumentParser) -> None:
    """``--methods`` and ``--runs`` — which methods to evaluate, on which runs."""
    parser.add_argument("--methods", help="comma-separated registry names (default: all)")
    parser.add_argument("--runs", help="comma-separated runs (default: L_EF,L_SF,L_SA)")


def add_study_seed(parser: argparse.ArgumentParser) -> None:
    """``--seed`` of a study over twin subjects (each subject's seed derives from it)."""
    parser.add_argument("--seed", type=non_negative_int, default=0, help="study seed, >= 0")


def add_no_progress(parser: argparse.ArgumentParser) -> None:
    """``--no-progress`` — switch the tqdm progress bar off."""
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_output_args(parser: argparse.ArgumentParser, out: str) -> None:
    """``--out`` (default ``out``), ``--force`` and ``--no-progress``, the last options of a
    study command."""
    parser.add_argument("--out", default=out, help="output folder")
    add_force(parser)
    add_no_progress(parser)


def parse_value(text: str, current):
    """The value ``text`` of a ``--set`` option, read as the type of the setting's ``current``.

    Parameters
    ----------
    text : str
        What follows ``=`` on the command line.
    current
        The setting's present value: a bool takes true/false (yes/no, on/off, 1/0), a str or
        None takes none/null/"" as None; anything else is read as JSON, else kept as text (a
        JSON list becomes a tuple where the setting is one, an int a float).

    Returns
    -------
    object
        The new value.
    """
    import json  # here, not at the top: ``imututorial --help`` need not load it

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


def _expected(hint) -> str:
    """How a message names the type ``hint`` of a setting."""
    import types
    import typing

    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is bool:
        return "true or false"
    if hint is int:
        return "an integer"
    if hint is float:
        return "a finite number"
    if hint is str:
        return "a text"
    if hint is Path:
        return "a path"
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in args)
    if origin in (typing.Union, types.UnionType):
        return " or ".join("none" if a is type(None) else _expected(a) for a in args)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_expected(args[0]).removeprefix('a ').removeprefix('an ')}s"
        return f"a list of {len(args)} numbers such as [{', '.join('0' for _ in args)}]"
    return getattr(hint, "__name__", str(hint))


def _none(text: str) -> None:
    if text.strip().lower() in ("none", "null", ""):
        return None
    raise ValueError(text)


def _bool(text: str) -> bool:
    lower = text.strip().lower()
    if lower in ("1", "true", "yes", "on"):
        return True
    if lower in ("0", "false", "no", "off"):
        return False
    raise ValueError(text)


def _path(text: str) -> Path:
    if not text.strip():
        raise ValueError(text)
    return Path(text)


_SCALARS = {
    type(None): _none,
    bool: _bool,
    int: int,
    float: lambda text: _number(text, float),
    str: str,
    Path: _path,
}


def _typed_tuple(text: str, args: tuple) -> tuple:
    import json

    try:
        items = json.loads(text)
    except json.JSONDecodeError:
        items = [t.strip() for t in text.split(",")] if text.strip() else []
    if not isinstance(items, list):
        raise ValueError(text)
    kinds = [args[0]] * len(items) if len(args) == 2 and args[1] is Ellipsis else list(args)
    if len(kinds) != len(items):
        raise ValueError(text)
    return tuple(_typed(str(v), t) for v, t in zip(items, kinds, strict=True))


def _typed(text: str, hint):
    """``text`` read as a value of the type ``hint``; ValueError where it is not one,
    TypeError for a type a command line cannot spell."""
    import types
    import typing

    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint in _SCALARS:
        return _SCALARS[hint](text)
    if origin is typing.Literal:
        for choice in args:
            if text == str(choice):
                return choice
        raise ValueError(text)
    if origin in (typing.Union, types.UnionType):
        # none first (a path or a text would take "none"), text last (it takes anything)
        for arg in sorted(args, key=lambda a: (a is not type(None), a is str)):
            try:
                return _typed(text, arg)
            except (TypeError, ValueError):
                continue
        raise ValueError(text)
    if origin is tuple:
        return _typed_tuple(text, args)
    raise TypeError(hint)


def set_value(option: str, key: str, text: str, owner, name: str):
    """The value ``text`` of ``option KEY=TEXT`` for the field ``name`` of the dataclass
    instance ``owner``, read as the field's declared type.

    Parameters
    ----------
    option : str
        The option, for the message (``--set``).
    key : str
        The key as given (``imu.gyro_bias``).
    text : str
        What follows ``=``.
    owner
        The dataclass instance that has the field (its class's annotations give the type).
    name : str
        The field's name.

    Returns
    -------
    object
        The value.

    Raises
    ------
    imututorial.errors.ConfigurationError
        ``text`` is not a value of the field's type (the message names the key and the type).
    """
    import typing

    try:
        hint = typing.get_type_hints(type(owner))[name]
    except Exception:  # an annotation that cannot be resolved: read it as before
        hint = None
    if hint is None:
        return parse_value(text, getattr(owner, name))
    try:
        return _typed(text, hint)
    except TypeError:  # a type a command line cannot spell (a nested group): as before
        return parse_value(text, getattr(owner, name))
    except ValueError:
        raise ConfigurationError(
            f"{option} {key}={text}: expected {_expected(hint)} for {key}"
        ) from None


def replaced(option: str, key: str, obj, **changes):
    """``dataclasses.replace(obj, **changes)``, a rejected value as one error naming ``key``."""
    import dataclasses

    try:
        return dataclasses.replace(obj, **changes)
    except ImututorialError as exc:
        raise ConfigurationError(f"{option} {key}: {exc}") from None
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"{option} {key}: {exc}") from None


def twin_config_from_args(args: argparse.Namespace):
    """A TwinConfig from ``--noise-free``, ``--seed``, ``--runs`` and ``--set KEY=VALUE``.

    Also from ``--profile``, ``--real-left-elbow`` and ``--disturbance`` where the command has
    them (``imututorial twin`` and ``imututorial evaluate``).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    imututorial.twin.TwinConfig
        The twin's settings.
    """
    import dataclasses  # here, not at the top: with inspect, 30 ms of ``imututorial --help``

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
        key = key.strip()
        parts = key.split(".")
        if not sep or len(parts) not in (1, 2):
            raise ConfigurationError(f"--set {item!r}: expected GROUP.FIELD=VALUE or FIELD=VALUE")
        if len(parts) == 1:
            if parts[0] not in {f.name for f in dataclasses.fields(config)}:
                raise ConfigurationError(f"--set: TwinConfig has no field {parts[0]!r}")
            value = set_value("--set", key, text, config, parts[0])
            config = replaced("--set", key, config, **{parts[0]: value})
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
        value = set_value("--set", key, text, sub_cfg, name)
        sub_cfg = replaced("--set", key, sub_cfg, **{name: value})
        config = replaced("--set", key, config, **{group: sub_cfg})
    return config
