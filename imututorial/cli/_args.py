"""Options several commands share, and the settings they turn into (one definition each)."""

from __future__ import annotations

import argparse
from pathlib import Path

from imututorial.errors import ConfigurationError, ImututorialError


def add_selection_args(parser: argparse.ArgumentParser) -> None:
    """``--methods`` and ``--runs`` — which methods to evaluate, on which runs."""
    parser.add_argument("--methods", help="comma-separated registry names (default: all)")
    parser.add_argument("--runs", help="comma-separated runs (default: L_EF,L_SF,L_SA)")


def add_study_seed(parser: argparse.ArgumentParser) -> None:
    """``--seed`` of a study over twin subjects (each subject's seed derives from it)."""
    parser.add_argument("--seed", type=int, default=0, help="study seed (default 0)")


def add_no_progress(parser: argparse.ArgumentParser) -> None:
    """``--no-progress`` — switch the tqdm progress bar off."""
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_output_args(parser: argparse.ArgumentParser, out: str) -> None:
    """``--out`` (default ``out``) and ``--no-progress``, the last options of a study command."""
    parser.add_argument("--out", default=out, help="output folder")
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
        parts = key.strip().split(".")
        if not sep or len(parts) not in (1, 2):
            raise ConfigurationError(f"--set {item!r}: expected GROUP.FIELD=VALUE or FIELD=VALUE")
        if len(parts) == 1:
            if parts[0] not in {f.name for f in dataclasses.fields(config)}:
                raise ConfigurationError(f"--set: TwinConfig has no field {parts[0]!r}")
            config = config.replace(**{parts[0]: parse_value(text, getattr(config, parts[0]))})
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
        value = parse_value(text, getattr(sub_cfg, name))
        config = config.replace(**{group: dataclasses.replace(sub_cfg, **{name: value})})
    return config
