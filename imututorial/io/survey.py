"""The paper's survey (Appendix A) as data: Table A1, the summary of IHMT methods, and Table A2,
the list of its abbreviations.

* :func:`load_table_a1` reads ``data/survey_table_a1.csv`` (70 methods, one row each, in the
  paper's order). Multi-valued cells (the columns in :data:`A1_MULTI_VALUED`) become lists of
  str; ``ref`` and ``year`` become int; the RMSE and correlation cells are parsed into numbers
  (``rmse_values``, ``rmse_unit``, ``rmse_deg``, ``rmse_mm``, ``correlation_values``, ...).
* :func:`load_table_a2`, :func:`abbreviations` and :func:`expand` read
  ``data/survey_table_a2.csv`` (77 abbreviations).
* :func:`parse_quantities` is the small number-with-unit parser used for the RMSE cells.
* :func:`sensor_count` reads the number of inertial units a method uses from its Sensors cell.

The CSV files store each multi-valued cell as one string whose values are separated by
:data:`SEPARATOR` (``" | "``): a separator stands for each comma and each line break inside the
printed cell. Empty strings stand for the paper's ``"-"`` (not available) and for the few cells
the paper leaves blank (listed in the file's description in ``data/datapackage.json``, which
also gives every column's meaning).

**RMSE units.** Table A1 prints its RMSE values without units; Appendix A states that
"angular variables are reported in degrees whereas position are reported in millimetres. Drift
are reported in meters per seconds." :func:`load_table_a1` therefore assigns units from the
label of each value (``"knee fle 4.4"`` -> degrees, ``"wrist pos 5"`` -> mm) by the rules of
:data:`RMSE_UNIT_RULES`, falling back to the row's ``measure`` and then ``target`` cells for an
unlabelled value (``"1.0"`` with measure ``"roll"``). Such units are flagged
``Quantity.unit_inferred``; a unit printed next to a number always wins.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from imututorial.errors import ConfigurationError, DataFormatError
from imututorial.io import paper

__all__ = [
    "A1_COLUMNS",
    "A1_HEADINGS",
    "A1_MULTI_VALUED",
    "A2_COLUMNS",
    "EXTRA_ABBREVIATIONS",
    "INERTIAL_SENSORS",
    "PLAIN_WORDS",
    "RMSE_UNIT_RULES",
    "SEPARATOR",
    "TABLE_A1_FILE",
    "TABLE_A2_FILE",
    "UNIT_ALIASES",
    "Quantity",
    "UnitRule",
    "abbreviations",
    "abbreviations_by_category",
    "expand",
    "load_table_a1",
    "load_table_a2",
    "normalise_category",
    "normalise_unit",
    "parse_quantities",
    "sensor_count",
]

TABLE_A1_FILE = "survey_table_a1.csv"
TABLE_A2_FILE = "survey_table_a2.csv"
#: Separator of the values of a multi-valued cell in the CSV files.
SEPARATOR = " | "

#: Table A1's column headings as printed, by CSV column (in the paper's order).
A1_HEADINGS: dict[str, str] = {
    "ref": "Ref.",
    "year": "Year",
    "body": "Body",
    "application": "Application",
    "target": "Target",
    "focus": "Focus",
    "sensors": "Sensors",
    "kinematics_constraints": "Kinematics & Constraints",
    "parameters": "Parameters",
    "sensor_fusion": "Sensor Fusion Technique",
    "calibration": "Calibration",
    "validation": "Validation",
    "measure": "Measure",
    "rmse": "RMSE",
    "correlation": "Correlation",
    "notes": "Notes",
}
#: The CSV columns of Table A1, in order.
A1_COLUMNS: tuple[str, ...] = tuple(A1_HEADINGS)
#: Table A1 columns holding several values (lists of str after loading), all but ref and year.
A1_MULTI_VALUED: tuple[str, ...] = tuple(c for c in A1_COLUMNS if c not in ("ref", "year"))
#: The CSV columns of Table A2, ``category`` (multi-valued, the Table A1 columns where the
#: abbreviation is used, the paper's "Categories"), ``abbreviation``, ``meaning`` (the paper's
#: "Full Name") and ``description``.
A2_COLUMNS: tuple[str, ...] = ("category", "abbreviation", "meaning", "description")

#: Printed spellings of Table A2's categories that differ from Table A1's headings.
_CATEGORY_VARIANTS: dict[str, str] = {
    "ref": "ref",
    "measures": "measure",
    "kinematics and constraints": "kinematics_constraints",
    "sensor fusion": "sensor_fusion",
}

#: Terms used in Table A1's sensor-fusion and validation columns that Table A2 does not list,
#: with their meaning (from the paper's text where it gives one).
EXTRA_ABBREVIATIONS: dict[str, str] = {
    "TRIAD": "TRIAD attitude determination algorithm (paper Sec. 2.2.2, ref. [61])",
    "inv": "inverse (in 'inv kin', inverse kinematics)",
    "kin": "kinematics (in 'inv kin', inverse kinematics)",
    "vert": "vertical (Table A2 lists the abbreviation as 'ver')",
    "MIMUs": "magnetic and inertial measurement units, (m)IMUs (paper Sec. 1)",
    "MTX": "Xsens MTx inertial units (paper Sec. 2.3)",
    "MVN": "Xsens MVN inertial motion capture suit (paper Sec. 2.3, ref. [64])",
    "XsensMVN": "Xsens MVN inertial motion capture suit (paper Sec. 2.3, ref. [64])",
    "vs": "versus",
    "auto": "automatic",
}
#: Plain English words of those columns (not abbreviations).
PLAIN_WORDS: frozenset[str] = frozenset(
    {
        "box",
        "comparison",
        "double",
        "experts",
        "known",
        "like",
        "line",
        "manual",
        "model",
        "path",
        "platform",
        "robot",
        "static",
        "table",
        "tilt",
    }
)

#: Unit spellings (lower case) -> normalised unit. Other units are kept as printed.
UNIT_ALIASES: dict[str, str] = {
    "°": "deg",
    "º": "deg",
    "deg": "deg",
    "degs": "deg",
    "degree": "deg",
    "degrees": "deg",
    "rad": "rad",
    "rads": "rad",
    "radian": "rad",
    "radians": "rad",
    "mm": "mm",
    "millimetre": "mm",
    "millimetres": "mm",
    "millimeter": "mm",
    "millimeters": "mm",
    "cm": "cm",
    "centimetre": "cm",
    "centimetres": "cm",
    "centimeter": "cm",
    "centimeters": "cm",
    "m": "m",
    "metre": "m",
    "metres": "m",
    "meter": "m",
    "meters": "m",
    "%": "%",
    "percent": "%",
}
#: Conversion factors of the normalised units to degrees and to millimetres.
_TO_DEG: dict[str, float] = {"deg": 1.0, "rad": 180.0 / math.pi}
_TO_MM: dict[str, float] = {"mm": 1.0, "cm": 10.0, "m": 1000.0}


@dataclass(frozen=True)
class UnitRule:
    """One rule of the paper's RMSE unit convention, applied to a value's label.

    Attributes
    ----------
    pattern
        Regular expression searched in the label (e.g. ``"knee fle"``).
    unit
        Unit of the values whose label matches, or ``None`` where the paper states no unit.
    reason
        Why (quoted from or referring to Appendix A).
    """

    pattern: str
    unit: str | None
    reason: str

    def matches(self, label: str) -> bool:
        """Whether ``label`` matches this rule."""
        return re.search(self.pattern, label) is not None


#: The paper's RMSE unit convention (Appendix A), as label rules tried in order.
RMSE_UNIT_RULES: tuple[UnitRule, ...] = (
    UnitRule(r"\bdrift\b", "m/s", "'Drift are reported in meters per seconds'"),
    UnitRule(r"\b(?:vel|mag)\b", None, "velocity, magnetic field: the paper states no unit"),
    UnitRule(
        r"\b(?:pos|len|length|distance|traj)\b",
        "mm",
        "'position are reported in millimetres' (distances and lengths taken as positions)",
    ),
    UnitRule(
        r"\b(?:ori|fle|abd|ab|rot|pro|ret|ele|twi|incli|quat|ang|angle)\b|\b(?:roll|pitch|yaw)",
        "deg",
        "'Angular variables are reported in degrees' (orientations, joint angles, quaternion "
        "errors)",
    ),
)


@dataclass(frozen=True)
class Quantity:
    """A number read from text, with its unit, qualifier and range bounds.

    Attributes
    ----------
    value
        The number, or the midpoint of a range.
    unit
        Normalised unit (``"deg"``, ``"rad"``, ``"mm"``, ``"cm"``, ``"m"``, ``"%"``), the
        printed unit when it is not in :data:`UNIT_ALIASES` (e.g. ``"m/s"``), or ``None``.
    qualifier
        ``"<"``, ``"<="``, ``">"``, ``">="``, ``"~"`` (for ``~``/``≈``) or ``None``.
    low, high
        The bounds of a range as printed (``None`` for a single number).
    label
        The text before the number, e.g. ``"knee fle"`` in ``"knee fle 4.4"``.
    text
        The matched text (number, range and unit).
    unit_inferred
        True when the unit was not printed but assigned by the paper's convention.
    """

    value: float
    unit: str | None = None
    qualifier: str | None = None
    low: float | None = None
    high: float | None = None
    label: str = ""
    text: str = ""
    unit_inferred: bool = False

    @property
    def is_range(self) -> bool:
        """Whether the quantity is a range ``low-high``."""
        return self.low is not None and self.high is not None

    @property
    def numbers(self) -> tuple[float, ...]:
        """The printed numbers, ``(low, high)`` for a range, else ``(value,)``."""
        if self.low is not None and self.high is not None:
            return (self.low, self.high)
        return (self.value,)

    def converted(self, target: str) -> float:
        """``value`` in ``"deg"`` or ``"mm"``; NaN when the unit does not convert to it.

        Raises
        ------
        ConfigurationError
            ``target`` is neither ``"deg"`` nor ``"mm"``.
        """
        if target == "deg":
            factors = _TO_DEG
        elif target == "mm":
            factors = _TO_MM
        else:
            raise ConfigurationError(f"target unit must be 'deg' or 'mm', not {target!r}")
        factor = factors.get(self.unit or "")
        return float("nan") if factor is None else self.value * factor


# --------------------------------------------------------------------------------------------
# Parser
# --------------------------------------------------------------------------------------------

_NUMBER = r"(?:\d+(?:\.\d*)?|\.\d+)"
_QUANTITY_RE = re.compile(
    rf"""
    (?P<qual><=|>=|≤|≥|<|>|~|≈)?[ \t]*
    (?P<sign>(?<![\w.])[-−])?
    (?<![\d.])(?P<a>{_NUMBER})
    (?:
        [ \t]*(?P<ua>[°º%]|[A-Za-zµ]+)?[ \t]*
        (?:[-–—−]|\bto\b)[ \t]*
        (?P<b>{_NUMBER})
    )?
    """,
    re.VERBOSE,
)
_UNIT_RE = re.compile(r"[ \t]*(?P<u>[°º][A-Za-z]?(?:/[A-Za-z]+)?|%|[A-Za-zµ]+(?:/[A-Za-zµ]+)*)")
_TERMINAL_RE = re.compile(r"[ \t]*(?:$|[,;|)\]])")
_QUALIFIERS = {"≤": "<=", "≥": ">=", "≈": "~"}
_LABEL_STRIP = " \t,;:|-–—"


def normalise_unit(unit: str) -> str:
    """The normalised spelling of ``unit`` (see :data:`UNIT_ALIASES`), else ``unit`` unchanged."""
    return UNIT_ALIASES.get(unit.strip().lower(), unit.strip())


def _unit_after(text: str, pos: int) -> tuple[str | None, int]:
    """The unit printed right after position ``pos`` and the position after it.

    A known unit (:data:`UNIT_ALIASES`) is always taken. An unknown token is taken as a raw unit
    only when it ends the value (end of text or a separator follows) and is short (at most three
    letters) or contains a non-letter (``"m/s"``, ``"°C"``), so that a following label such as
    ``"knee"`` is not mistaken for a unit.
    """
    m = _UNIT_RE.match(text, pos)
    if m is None:
        return None, pos
    token = m.group("u")
    if token.lower() in UNIT_ALIASES:
        return UNIT_ALIASES[token.lower()], m.end()
    if _TERMINAL_RE.match(text, m.end()) and (len(token) <= 3 or not token.isalpha()):
        return token, m.end()
    return None, pos


def parse_quantities(text: str) -> list[Quantity]:
    """Read every number of ``text``, with its qualifier, range bounds, unit and label.

    Parameters
    ----------
    text
        E.g. ``"2.4°"``, ``"<5 deg"``, ``"2-5°"``, ``"3.1 cm, 0.05 rad"``,
        ``"knee fle 1.4–2.1"``.

    Returns
    -------
    list of Quantity
        In text order; empty when ``text`` holds no number (e.g. ``"<OMC prec"``).

    Notes
    -----
    * A range is two numbers joined by ``-``, ``–``, ``—``, ``−`` or ``to``; its ``value`` is
      the midpoint and the bounds are kept in ``low``/``high``. A unit may follow either or both
      bounds (``"2°-5°"``, ``"2-5 deg"``); the one after the upper bound wins.
    * A ``-`` is a minus sign only when it does not follow a word or number (``"-3 deg"``).
    * Qualifiers ``<``, ``<=``/``≤``, ``>``, ``>=``/``≥``, ``~``/``≈`` may precede the number.
    * Units are normalised through :data:`UNIT_ALIASES`; unknown units are kept as printed (see
      ``_unit_after`` for when a token counts as a unit). The function never raises on
      unparseable text: it skips it.
    * The label is the text between the previous quantity (or the start) and the number,
      stripped of spaces and separators (``"quat ori6"`` -> label ``"quat ori"``, value 6).
    """
    out: list[Quantity] = []
    pos = 0
    while True:
        m = _QUANTITY_RE.search(text, pos)
        if m is None:
            return out
        sign = -1.0 if m.group("sign") else 1.0
        a = sign * float(m.group("a"))
        unit, end = _unit_after(text, m.end())
        low = high = None
        value = a
        if m.group("b") is not None:
            low, high = a, float(m.group("b"))
            value = (low + high) / 2.0
            if unit is None and m.group("ua"):
                unit = normalise_unit(m.group("ua"))
        qualifier = m.group("qual")
        out.append(
            Quantity(
                value=value,
                unit=unit,
                qualifier=_QUALIFIERS.get(qualifier, qualifier) if qualifier else None,
                low=low,
                high=high,
                label=text[pos : m.start()].strip(_LABEL_STRIP),
                text=text[m.start() : end].strip(),
            )
        )
        pos = max(end, m.end())


# --------------------------------------------------------------------------------------------
# Sensors
# --------------------------------------------------------------------------------------------

#: The inertial (and magnetic) sensors of Table A1's Sensors column, as printed.
INERTIAL_SENSORS: tuple[str, ...] = ("acc", "gyro", "mag")
_SENSOR_ITEM_RE = re.compile(r"^(?P<n>\d+)\s+(?:\d+d\s+)?(?P<kind>acc|gyro|mag)$")


def sensor_count(row_or_text: pd.Series | Mapping | Sequence[str] | str) -> int | None:
    """The number of inertial units a method of Table A1 uses, read from its Sensors cell.

    Appendix A: in the Sensors column "each sensor is preceded by the numbers of units that are
    used" (``"2 acc | 2 gyro | 2 mag"``). The count is the largest number printed before an
    inertial or magnetic sensor (:data:`INERTIAL_SENSORS`, with or without a dimension such as
    ``"2d"``): ``"2 2d acc | 1 gyro"`` -> 2 (two units, one of them with a gyroscope),
    ``"7 acc | 7 gyro | 3 UWB"`` -> 7. Other devices (``"3 UWB"``, ``"5 enc"``, ``"EMG"``,
    ``"magnetic coil"``, ``"mech track wrist pos"``) are not counted.

    Parameters
    ----------
    row_or_text
        A row of :func:`load_table_a1` (or any mapping with a ``"sensors"`` entry), the list of
        the cell's values, or the cell as text (values separated by ``" | "``, commas or line
        breaks, as in the CSV file or the paper).

    Returns
    -------
    int or None
        ``None`` when no inertial sensor has a number: the cell is empty (``"-"`` in the paper,
        refs [80] and [109]) or gives the count as a symbol (``"n acc"``, ref [66]).

    Raises
    ------
    ConfigurationError
        ``row_or_text`` is none of the accepted types, or a mapping without ``"sensors"``.
    """
    if isinstance(row_or_text, str):
        items = re.split(r"[|,\n]", row_or_text)
    elif isinstance(row_or_text, pd.Series | Mapping):
        if "sensors" not in row_or_text:
            raise ConfigurationError("sensor_count: the row has no 'sensors' entry")
        return sensor_count(row_or_text["sensors"])
    elif isinstance(row_or_text, Sequence | np.ndarray):
        items = [str(v) for v in row_or_text]
    else:
        raise ConfigurationError(
            "sensor_count: expected a Table A1 row, a list of Sensors values or the cell text, "
            f"not {type(row_or_text).__name__}"
        )
    counts = [
        int(m.group("n"))
        for item in items
        if (m := _SENSOR_ITEM_RE.match(" ".join(item.split()))) is not None
    ]
    return max(counts) if counts else None


# --------------------------------------------------------------------------------------------
# Reading the files
# --------------------------------------------------------------------------------------------


def _resolve(path: str | Path | None, name: str) -> Path:
    return paper.data_dir() / name if path is None else Path(path)


def _read_csv(path: Path, columns: Sequence[str], what: str) -> pd.DataFrame:
    if not path.is_file():
        raise DataFormatError(path, None, f"missing: {what}")
    try:
        # plain CSV, header on the first line ("#" is data, not a comment); the meaning of
        # each column is in data/datapackage.json
        raw = pd.read_csv(path, dtype=str, keep_default_na=False, na_filter=False, encoding="utf-8")
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise DataFormatError(path, None, f"not a readable CSV file ({exc})") from exc
    if tuple(raw.columns) != tuple(columns):
        raise DataFormatError(
            path, None, f"expected the columns {list(columns)}, found {list(raw.columns)}"
        )
    return raw.apply(lambda col: col.str.strip())


def _split(cell: str) -> list[str]:
    return [v.strip() for v in cell.split("|") if v.strip()]


def _to_int(path: Path, raw: pd.DataFrame, column: str) -> list[int]:
    out = []
    for i, text in enumerate(raw[column]):
        if not re.fullmatch(r"\d+", text):
            raise DataFormatError(path, column, f"row {i + 1}: expected an integer, found {text!r}")
        out.append(int(text))
    return out


def _rule_unit(label: str) -> tuple[bool, str | None]:
    for rule in RMSE_UNIT_RULES:
        if rule.matches(label):
            return True, rule.unit
    return False, None


def _convention_unit(label: str, contexts: Iterable[Sequence[str]]) -> tuple[bool, str | None]:
    """The unit of an RMSE value by the paper's convention: from its label, else from the
    first context (the row's measures, then targets) whose items all give one same unit."""
    found, unit = _rule_unit(label)
    if found:
        return True, unit
    for items in contexts:
        results = [_rule_unit(item) for item in items]
        units = {u for _, u in results}
        if results and all(ok for ok, _ in results) and len(units) == 1:
            return True, units.pop()
    return False, None


def _rmse_quantities(items: Sequence[str], contexts: Sequence[Sequence[str]]) -> list[Quantity]:
    out = []
    for item in items:
        for q in parse_quantities(item):
            if q.unit is None:
                found, unit = _convention_unit(q.label, contexts)
                if found and unit is not None:
                    q = replace(q, unit=unit, unit_inferred=True)
            out.append(q)
    return out


def _common_unit(quantities: Sequence[Quantity]) -> str | None:
    units = {q.unit for q in quantities}
    if not units:
        return None
    return units.pop() if len(units) == 1 else "mixed"


def _mean_converted(quantities: Sequence[Quantity], target: str) -> float:
    values = [q.converted(target) for q in quantities]
    values = [v for v in values if not math.isnan(v)]
    return float(np.mean(values)) if values else float("nan")


def _flat(quantities: Sequence[Quantity]) -> list[float]:
    return [x for q in quantities for x in q.numbers]


def load_table_a1(path: str | Path | None = None) -> pd.DataFrame:
    """Table A1 of the paper, "Summary of IHMT methods": one row per method.

    Parameters
    ----------
    path
        The CSV file; default ``paper.data_dir() / "survey_table_a1.csv"``.

    Returns
    -------
    pandas.DataFrame
        In the paper's order, with the columns :data:`A1_COLUMNS`: ``ref`` and ``year`` as int,
        the columns of :data:`A1_MULTI_VALUED` as lists of str (empty list for an empty cell),
        and the derived columns

        ``rmse_quantities``
            list of :class:`Quantity`, one per number or range of the RMSE cell, with the unit
            of the paper's convention where none is printed (see the module docstring);
        ``rmse_values``
            list of float, the printed numbers (both bounds of a range);
        ``rmse_units``
            list of the quantities' units (``None`` where none applies);
        ``rmse_unit``
            the unit shared by all quantities, ``"mixed"`` when they differ, ``None`` when the
            cell has no number or no unit applies;
        ``rmse_unit_inferred``
            True when a unit was assigned by convention rather than printed (every row with
            RMSE values in the paper's table);
        ``rmse_deg``, ``rmse_mm``
            mean of the quantities that convert to degrees (deg, rad) or to millimetres (mm,
            cm, m), each taken at its ``value`` (the midpoint of a range); NaN when none;
        ``correlation_quantities``, ``correlation_values``
            the same for the correlation cell (no units).

    Raises
    ------
    DataFormatError
        The file is missing, not CSV, lacks the expected columns, or ``ref``/``year`` is not
        an integer.
    """
    path = _resolve(path, TABLE_A1_FILE)
    raw = _read_csv(path, A1_COLUMNS, "the paper's Table A1")
    out = pd.DataFrame(
        {
            "ref": _to_int(path, raw, "ref"),
            "year": _to_int(path, raw, "year"),
            **{c: [_split(v) for v in raw[c]] for c in A1_MULTI_VALUED},
        },
        columns=list(A1_COLUMNS),
    )
    rmse = [
        _rmse_quantities(items, (measure, target))
        for items, measure, target in zip(out["rmse"], out["measure"], out["target"], strict=True)
    ]
    corr = [[q for item in items for q in parse_quantities(item)] for items in out["correlation"]]
    out["rmse_quantities"] = rmse
    out["rmse_values"] = [_flat(qs) for qs in rmse]
    out["rmse_units"] = [[q.unit for q in qs] for qs in rmse]
    # object dtype: keep None (a str column would turn it into NaN)
    out["rmse_unit"] = pd.Series([_common_unit(qs) for qs in rmse], index=out.index, dtype=object)
    out["rmse_unit_inferred"] = [any(q.unit_inferred for q in qs) for qs in rmse]
    out["rmse_deg"] = [_mean_converted(qs, "deg") for qs in rmse]
    out["rmse_mm"] = [_mean_converted(qs, "mm") for qs in rmse]
    out["correlation_quantities"] = corr
    out["correlation_values"] = [_flat(qs) for qs in corr]
    return out


def normalise_category(category: str) -> str:
    """The Table A1 column (e.g. ``"sensor_fusion"``) of a category name.

    Accepts the CSV column names, Table A1's headings and Table A2's printed spellings
    (``"Sensor Fusion technique"``, ``"Measures"``, ``"notes"``, a trailing comma), case
    insensitively.

    Raises
    ------
    ConfigurationError
        Not a category of the paper's tables.
    """
    key = category.strip().rstrip(",").strip().lower()
    known = {c: c for c in A1_COLUMNS}
    known.update({h.lower(): c for c, h in A1_HEADINGS.items()})
    known.update(_CATEGORY_VARIANTS)
    if key not in known:
        raise ConfigurationError(
            f"unknown category {category!r}: expected one of {list(A1_COLUMNS)}"
        )
    return known[key]


def load_table_a2(path: str | Path | None = None) -> pd.DataFrame:
    """Table A2 of the paper, "List of abbreviations": one row per abbreviation.

    Parameters
    ----------
    path
        The CSV file; default ``paper.data_dir() / "survey_table_a2.csv"``.

    Returns
    -------
    pandas.DataFrame
        Columns :data:`A2_COLUMNS`, in the paper's order: ``category`` as a list of Table A1
        column names (normalised by :func:`normalise_category`; empty for ``GN``, whose
        Categories cell is empty in the paper), ``abbreviation`` as printed (``"opt/OPT"``
        names two spellings), ``meaning`` (the paper's "Full Name"; empty where it prints "-")
        and ``description`` (empty where the paper prints "-" or has no cell).

    Raises
    ------
    DataFormatError
        The file is missing, not CSV, lacks the expected columns, has an empty abbreviation
        or an unknown category.
    """
    path = _resolve(path, TABLE_A2_FILE)
    raw = _read_csv(path, A2_COLUMNS, "the paper's Table A2")
    categories = []
    for i, cell in enumerate(raw["category"]):
        try:
            categories.append([normalise_category(c) for c in _split(cell)])
        except ConfigurationError as exc:
            raise DataFormatError(path, "category", f"row {i + 1}: {exc}") from exc
    for i, abbreviation in enumerate(raw["abbreviation"]):
        if not abbreviation:
            raise DataFormatError(path, "abbreviation", f"row {i + 1}: empty abbreviation")
    out = raw.copy()
    out["category"] = categories
    return out


def _spellings(abbreviation: str) -> list[str]:
    """The spellings of a printed abbreviation: ``"opt/OPT"`` -> ``["opt", "OPT"]``."""
    return [s.strip() for s in abbreviation.split("/") if s.strip()]


def _text(row: pd.Series) -> str:
    """The expansion of a Table A2 row: its meaning, else (printed "-") its description."""
    return str(row["meaning"] or row["description"])


def abbreviations(path: str | Path | None = None) -> dict[str, str]:
    """Table A2 as a mapping abbreviation -> meaning (case sensitive: ``mag`` is the
    magnetometer, ``MAG`` a magnetic tracking system).

    ``"opt/OPT"`` gives the two keys ``opt`` and ``OPT``. Where the paper prints "-" as the full
    name (``xd``, ``MAG``) the description is used. The paper has no abbreviation with two
    meanings; if the file had one, this function raises and
    :func:`abbreviations_by_category` (keyed by (category, abbreviation)) must be used.

    Raises
    ------
    DataFormatError
        The file cannot be read (see :func:`load_table_a2`) or an abbreviation has two
        different meanings.
    """
    path = _resolve(path, TABLE_A2_FILE)
    out: dict[str, str] = {}
    for _, row in load_table_a2(path).iterrows():
        for key in _spellings(row["abbreviation"]):
            if key in out and out[key] != _text(row):
                raise DataFormatError(
                    path,
                    "abbreviation",
                    f"{key!r} has two meanings; use abbreviations_by_category()",
                )
            out[key] = _text(row)
    return out


def abbreviations_by_category(path: str | Path | None = None) -> dict[tuple[str, str], str]:
    """Table A2 as a mapping (category, abbreviation) -> meaning.

    One key per listed category (Table A1 column names); an abbreviation without categories
    (``GN`` in the paper) is keyed with the category ``""``.
    """
    out: dict[tuple[str, str], str] = {}
    for _, row in load_table_a2(path).iterrows():
        for key in _spellings(row["abbreviation"]):
            for category in row["category"] or [""]:
                out[(category, key)] = _text(row)
    return out


def expand(
    abbreviation: str, category: str | None = None, *, path: str | Path | None = None
) -> str:
    """The meaning of an abbreviation of Table A1, per Table A2.

    Parameters
    ----------
    abbreviation
        As printed, case sensitive (``"UKF"``, ``"lin acc"``, ``"opt"``). A dimension prefix
        such as ``"2d"`` expands as Table A2's ``xd``.
    category
        Optionally restrict to the abbreviations Table A2 lists under this category (a Table A1
        column, see :func:`normalise_category`); an abbreviation listed under no category
        (``GN``) matches every category.
    path
        The Table A2 CSV file; default ``paper.data_dir() / "survey_table_a2.csv"``.

    Raises
    ------
    ConfigurationError
        Unknown abbreviation or category, or the abbreviation is not listed under
        ``category``.
    """
    wanted = normalise_category(category) if category is not None else None
    table = load_table_a2(path)
    keys = [abbreviation]
    if re.fullmatch(r"\d+d", abbreviation):
        keys.append("xd")
    for key in keys:
        hits = [row for _, row in table.iterrows() if key in _spellings(row["abbreviation"])]
        if not hits:
            continue
        chosen = [r for r in hits if wanted is None or not r["category"] or wanted in r["category"]]
        if not chosen:
            listed = sorted({c for r in hits for c in r["category"]})
            raise ConfigurationError(
                f"abbreviation {abbreviation!r} is not listed under category {category!r} in "
                f"Table A2 (listed under {listed})"
            )
        return _text(chosen[0])
    raise ConfigurationError(f"unknown abbreviation {abbreviation!r}: not in the paper's Table A2")
