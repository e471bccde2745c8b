"""The ``authors_code`` ablation: method 5's ``authors_code`` preset with each of its departures
from the ``paper`` preset switched off alone."""

from __future__ import annotations

from collections.abc import Iterable

import pandas as pd

from imututorial.evaluation.alignment import Mode
from imututorial.io.recording import DataSet

from ._run import reproduce
from ._windows import PAPER_RUNS


def authors_code_ablation(
    dataset: DataSet,
    runs: Iterable[str] = PAPER_RUNS,
    *,
    mode: Mode = "proper",
    indices: str = "auto",
    npose_convention: str | None = None,
) -> pd.DataFrame:
    """Method 5's ``authors_code`` preset with each of its departures from the ``paper``
    preset switched off alone (:func:`imututorial.methods.m5_dh_ukf.authors_code_departures`),
    scored like Table 1.

    Every variant runs through :func:`reproduce` (same calibration, windows, N/T convention
    and Vicon comparison as the preset itself; ``mode``, ``indices`` and
    ``npose_convention`` are passed on). Returns one row per variant, index ``switched_off``:
    first ``"none"`` (``authors_code`` itself), then each departure's parameter name. Columns
    (two levels): ``("value", "authors_code")`` and ``("value", "paper")``, the parameter's
    two values as text; ``("E_mm", run)``, E against the Vicon wrist per run (mm); and
    ``("dE_mm", run)``, the variant minus ``authors_code`` (negative where the departure
    switched off had cost accuracy).
    """
    # lazy: the methods import numba
    from imututorial.methods.m5_dh_ukf import (
        Params,
        authors_code_ablation_params,
        authors_code_departures,
    )

    runs = list(runs)
    departures = authors_code_departures()
    variants = {"none": Params.authors_code(), **authors_code_ablation_params()}
    rows = []
    for name, p in variants.items():
        res = reproduce(
            dataset,
            ["m5"],
            runs,
            preset="authors_code",
            mode=mode,
            indices=indices,
            npose_convention=npose_convention,
            progress=False,
            params={"m5": p},
        )
        E = {e.run: float(e.evaluation.E) for e in res.evaluations}
        a, b = departures.get(name, ("", ""))
        rows.append(
            {
                ("value", "authors_code"): str(a),
                ("value", "paper"): str(b),
                **{("E_mm", run): E[run] for run in runs},
            }
        )
    for row in rows:
        row.update({("dE_mm", run): row[("E_mm", run)] - rows[0][("E_mm", run)] for run in runs})
    out = pd.DataFrame(rows, index=pd.Index(list(variants), name="switched_off"))
    out.columns = pd.MultiIndex.from_tuples(out.columns)
    return out
