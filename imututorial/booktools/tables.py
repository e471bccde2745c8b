"""Tables as a reader sees them: human column names with units, values rounded to what the
data support.

The chapters compute with the library's column names (``E_mm``, ``E_truth_mm``); they show a
table through :func:`reader_table`, which renames the columns it knows (:data:`COLUMNS`) and
rounds each by its unit (:data:`DECIMALS`: wrist errors to 0.1 mm, correlations to 0.001,
angles to 0.1°).
"""

from __future__ import annotations

from collections.abc import Mapping

__all__ = ["COLUMNS", "DECIMALS", "reader_table"]

#: The library's column names and what a reader sees.
COLUMNS = {
    "E_mm": "E (mm)",
    "C": "C",
    "E_truth_mm": "E vs the true wrist (mm)",
    "E_mm_mean": "E, mean (mm)",
    "E_mm_sd": "E, sd (mm)",
    "dE_mean_mm": "ΔE, mean (mm)",
    "dE_sd_mm": "ΔE, sd (mm)",
    "us_per_sample": "µs per sample",
    "rmse_deg": "RMSE (°)",
    "diverged": "diverged",
}

#: Decimals by the unit in the shown name (the first unit found; 3 without a unit).
DECIMALS = {"(mm)": 1, "(°)": 1, "(µs": 0, "(s)": 2}


def _decimals(name: str) -> int:
    for unit, n in DECIMALS.items():
        if unit in name:
            return n
    return 3


def reader_table(
    df, columns: Mapping[str, str] | None = None, index: Mapping[str, str] | None = None
):
    """``df`` as shown in the book: columns renamed and rounded by their unit.

    Parameters
    ----------
    df : pandas.DataFrame
        A table with the library's column names.
    columns : mapping of str to str, optional
        Names for columns :data:`COLUMNS` does not know (or to override it); a name's unit in
        parentheses sets its rounding (:data:`DECIMALS`).
    index : mapping of str to str, optional
        Names for the index levels.

    Returns
    -------
    pandas.DataFrame
        A new table (``df`` is not changed).
    """
    names = {**COLUMNS, **dict(columns or {})}
    out = df.rename(columns=lambda c: names.get(c, c))
    if index:
        out = out.rename_axis(index=[index.get(n, n) for n in out.index.names])
    for col in out.columns:
        if out[col].dtype.kind == "f":
            out[col] = out[col].round(_decimals(str(col)))
    return out
