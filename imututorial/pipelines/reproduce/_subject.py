"""What the methods get of the subject: their parameters for a preset (the ``oracle`` one from
the twin's truth) and the segment lengths."""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from pathlib import Path

from imututorial.errors import ConfigurationError, FallbackWarning
from imututorial.io.lengths import (
    AUTHORS_MM,
    FALLBACK_STATURE_M,
    LENGTHS_FILE,
    anthropometric_lengths,
    check_lengths,
    is_authors_recording,
)
from imututorial.io.recording import DataSet

ORACLE = "oracle"


def preset_params(spec, preset: str, dataset: DataSet, side: str) -> tuple[object, str]:
    """A method's parameters for ``preset`` on ``dataset`` and the preset it actually got.

    ``preset="oracle"`` builds ``Params.oracle(dataset.truth, side)`` for the methods whose
    Params have that variant (methods 4 and 5: the subject's true geometry) and the ``paper``
    preset for the others (they have no subject geometry to learn), returned as ``"paper"``
    so that the output can say so. The oracle needs a truth file: a real data set has none,
    which is a :class:`~imututorial.errors.ConfigurationError`. Other presets come from the
    method's registered presets (``None`` when it has no such preset: its defaults).
    """
    if preset != ORACLE:
        return (spec.presets[preset]() if preset in spec.presets else None), preset
    if dataset.truth is None:
        raise ConfigurationError(
            f"{dataset.analysis.path}: preset 'oracle' feeds the methods the subject's true "
            f"geometry from the twin's truth file, and this {dataset.kind} data set has none "
            "(use preset 'paper' or 'authors_code')"
        )
    make = getattr(spec.params, "oracle", None)
    if make is None:
        return spec.presets["paper"](), "paper"
    return make(dataset.truth, side), ORACLE


def session_lengths(
    dataset: DataSet, side: str, lengths_mm=None
) -> tuple[tuple[float, float], str]:
    """The subject's ``(upper arm, forearm)`` lengths (mm) the methods get for ``side``, and
    where they come from (a sentence fragment for the output).

    In this order: ``lengths_mm`` (``(upper arm, forearm)`` for both arms, or a mapping side →
    pair; checked to be plausible, :func:`imututorial.io.lengths.check_lengths`), else the
    data set's ``lengths.csv`` (:attr:`~imututorial.io.recording.DataSet.lengths`), else the
    authors' 280/265 mm when the analysis session is the authors' ``UpS10.mat`` recognised by
    content (:func:`imututorial.io.lengths.is_authors_recording`, whatever the file is called), else
    Winter's segment-length fractions of a 1.69 m stature
    (:func:`imututorial.io.lengths.anthropometric_lengths`) with a
    :class:`~imututorial.errors.FallbackWarning` naming what was assumed.
    """
    if lengths_mm is not None:
        pair = lengths_mm.get(side) if isinstance(lengths_mm, Mapping) else lengths_mm
        if pair is not None:
            try:
                ua, fa = pair
            except (TypeError, ValueError):
                raise ConfigurationError(
                    f"lengths_mm {lengths_mm!r}: expected (upper arm, forearm) in mm, or a "
                    "mapping side -> (upper arm, forearm)"
                ) from None
            return check_lengths(ua, fa, f"lengths_mm {lengths_mm!r}"), "given"
    if dataset.lengths is not None and dataset.lengths.of(side) is not None:
        return dataset.lengths.of(side), Path(dataset.lengths.source).name
    if is_authors_recording(dataset.analysis.path):
        return AUTHORS_MM, "the authors' (their UpS10.mat, recognised by content)"
    ua, fa = anthropometric_lengths()
    where = dataset.analysis.path.parent / LENGTHS_FILE
    warnings.warn(
        f"{where}: no segment lengths of side {side} (no {LENGTHS_FILE} row, no --lengths): "
        f"assumed {ua:.0f}/{fa:.0f} mm, Winter's 0.186 H / 0.146 H of a "
        f"{FALLBACK_STATURE_M:g} m stature; measure the subject and give them",
        FallbackWarning,
        stacklevel=2,
    )
    return (ua, fa), f"assumed ({FALLBACK_STATURE_M:g} m stature)"


def oracle_lengths(dataset: DataSet, side: str) -> tuple[float, float]:
    """The subject's true ``(upper arm, forearm)`` lengths (mm) from the twin's truth
    (:func:`imututorial.methods.oracle.truth_geometry`): what the ``oracle`` preset gets."""
    # lazy: the methods import numba
    from imututorial.methods.oracle import truth_geometry

    if dataset.truth is None:
        raise ConfigurationError(f"{dataset.analysis.path}: the oracle needs a truth file")
    g = truth_geometry(dataset.truth, side)
    return 1000.0 * g.la, 1000.0 * g.lf
