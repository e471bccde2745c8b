"""The paper's Tables A1 and A2 (data/survey_table_a*.csv) and their loader, imututorial.io.survey.

Spot checks are against the paper text (../shared/paper/filippeschi2017-sensors.txt, Table A1
from line 44, Table A2 from line 8815); the transcription check re-reads that file when it is
available beside the checkout.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pandas as pd
import pytest

from imututorial.errors import ConfigurationError, DataFormatError
from imututorial.io import paper, survey
from imututorial.io.survey import Quantity, parse_quantities

#: The 70 reference numbers of Table A1, in the paper's (chronological) order.
PAPER_REFS = [
    30, 31, 10, 32, 57, 95, 84, 75, 36, 88, 96, 97, 50, 38, 54, 99, 14, 92, 37, 48,
    43, 76, 63, 98, 103, 64, 94, 58, 112, 114, 67, 69, 87, 80, 18, 45, 41, 59, 40, 68,
    49, 39, 53, 100, 77, 81, 44, 66, 104, 107, 108, 47, 65, 42, 60, 93, 79, 70, 55, 89,
    109, 78, 113, 110, 90, 86, 51, 91, 85, 105,
]  # fmt: skip


@pytest.fixture(scope="module")
def a1() -> pd.DataFrame:
    return survey.load_table_a1()


@pytest.fixture(scope="module")
def a2() -> pd.DataFrame:
    return survey.load_table_a2()


def row(a1: pd.DataFrame, ref: int) -> pd.Series:
    rows = a1[a1["ref"] == ref]
    assert len(rows) == 1, ref
    return rows.iloc[0]


# --------------------------------------------------------------------------------------------
# Table A1: shape
# --------------------------------------------------------------------------------------------


def test_a1_rows_and_columns(a1: pd.DataFrame) -> None:
    assert len(a1) == 70
    assert tuple(a1.columns[:16]) == survey.A1_COLUMNS
    assert list(survey.A1_HEADINGS.values()) == [
        "Ref.", "Year", "Body", "Application", "Target", "Focus", "Sensors",
        "Kinematics & Constraints", "Parameters", "Sensor Fusion Technique", "Calibration",
        "Validation", "Measure", "RMSE", "Correlation", "Notes",
    ]  # fmt: skip


def test_a1_refs_unique_and_in_paper_order(a1: pd.DataFrame) -> None:
    assert a1["ref"].is_unique  # the paper has no duplicate reference in Table A1
    assert list(a1["ref"]) == PAPER_REFS
    assert list(a1["year"]) == sorted(a1["year"])  # "sorted in chronological order"
    assert a1["year"].between(1999, 2016).all()


def test_a1_types(a1: pd.DataFrame) -> None:
    assert a1["ref"].dtype.kind == "i" and a1["year"].dtype.kind == "i"
    for column in survey.A1_MULTI_VALUED:
        for cell in a1[column]:
            assert isinstance(cell, list), column
            assert all(isinstance(v, str) and v and v == v.strip() for v in cell), column
            assert "-" not in cell, column  # the paper's "-" is an empty cell


def test_a1_csv_format() -> None:
    path = paper.data_dir() / survey.TABLE_A1_FILE
    text = path.read_text(encoding="utf-8")
    assert text.splitlines()[0] == ",".join(survey.A1_COLUMNS)  # plain CSV: header first
    # the separator is documented in the sidecar, for every multi-valued column
    meanings = paper.field_descriptions(survey.TABLE_A1_FILE)
    assert all('" | "' in meanings[c] for c in survey.A1_MULTI_VALUED)
    raw = pd.read_csv(path, dtype=str, keep_default_na=False)
    assert raw.shape == (70, 16)
    assert not (raw == "-").any().any()


# --------------------------------------------------------------------------------------------
# Table A1: spot checks against the paper text
# --------------------------------------------------------------------------------------------


def test_first_row_ref30(a1: pd.DataFrame) -> None:
    r = a1.iloc[0]
    assert (r["ref"], r["year"], r["body"]) == (30, 1999, ["attitude"])
    assert r["sensors"] == ["1 acc", "1 gyro", "1 mag"]
    assert r["sensor_fusion"] == ["CF", "GN opt"]
    assert r["calibration"] == ["no"]
    assert r["validation"] == ["1", "tilt table"]
    assert r["rmse"] == ["1.0"] and r["correlation"] == []  # correlation printed "-"
    assert r["rmse_values"] == [1.0] and r["rmse_unit"] == "deg"  # measure "roll"
    assert r["rmse_deg"] == 1.0 and math.isnan(r["rmse_mm"])
    assert r["notes"] == ["initial condition study", "120 s valid trial", "lin acc negl"]


def test_last_row_ref105(a1: pd.DataFrame) -> None:
    r = a1.iloc[-1]
    assert (r["ref"], r["year"], r["body"]) == (105, 2016, ["lower limbs"])
    assert r["target"] == ["link ori", "pelvis pos"]
    assert r["sensors"] == ["7 acc", "7 gyro", "3 UWB"]
    assert r["sensor_fusion"] == ["KF"]
    # the paper lists 5 measures (yaw first) but only 4 RMSE values: kept as printed
    assert r["measure"] == ["yaw", "ankle fle", "knee fle", "hip fle", "hip abd"]
    assert r["rmse"][0] == "ankle fle 1.4–2.1" and len(r["rmse"]) == 4
    first = r["rmse_quantities"][0]
    assert (first.label, first.low, first.high, first.unit) == ("ankle fle", 1.4, 2.1, "deg")
    assert r["rmse_values"] == [1.4, 2.1, 3.5, 4.5, 2.7, 3.4, 2.9, 3.7]
    assert r["notes"][-1] == "100s ascending valid trial"


def test_ref32_merged_target_and_dash(a1: pd.DataFrame) -> None:
    r = row(a1, 32)
    assert (r["year"], r["body"], r["application"]) == (2004, ["upper limbs"], [])
    assert r["target"] == ["arm ori", "forearm ori", "wrist pos"]
    assert r["sensor_fusion"] == ["KF", "QUEST"]
    assert r["validation"] == ["1", "hor line vert line"]
    assert r["rmse"] == [] and r["rmse_unit"] is None


def test_ref95_mixed_units(a1: pd.DataFrame) -> None:
    r = row(a1, 95)
    assert (r["year"], r["body"]) == (2005, ["upper limbs", "lower limbs"])
    assert r["sensor_fusion"] == ["KF"]
    assert r["rmse_unit"] == "mixed"
    assert r["rmse_units"] == ["deg"] * 3 + ["m/s"] * 3  # drifts: "meters per seconds"
    assert r["rmse_deg"] == pytest.approx(2.0)  # inclinations 1, 2, 3
    assert math.isnan(r["rmse_mm"])


def test_ref37_lower_limb_angles(a1: pd.DataFrame) -> None:
    r = row(a1, 37)
    assert (r["year"], r["body"], r["focus"]) == (2008, ["lower limbs"], ["calibration"])
    assert r["sensor_fusion"] == []
    assert len(r["measure"]) == 9 and r["rmse"][-1] == "ankle rot 21.7"
    assert r["rmse_values"][-1] == 21.7 and r["rmse_unit"] == "deg"


def test_ref49_ukf_upper_limb(a1: pd.DataFrame) -> None:
    r = row(a1, 49)
    assert (r["year"], r["body"], r["sensor_fusion"]) == (2011, ["upper limbs"], ["UKF"])
    assert r["sensors"] == ["2 acc", "2 gyro", "2 mag"]
    assert r["rmse"][-1] == "elbow pro 13.06"
    assert r["correlation"][3] == "elbow fle 0.887"
    assert r["correlation_values"] == [0.999, 0.999, 0.997, 0.887, 0.964]


def test_ref67_position_in_mm(a1: pd.DataFrame) -> None:
    r = row(a1, 67)
    assert (r["year"], r["sensor_fusion"]) == (2010, ["NR opt", "inv kin"])
    assert r["parameters"] == ["link len", "sens pos"]
    assert r["rmse"] == ["wrist pos 5"]
    assert (r["rmse_unit"], r["rmse_mm"]) == ("mm", 5.0) and math.isnan(r["rmse_deg"])


def test_ref47_angles_and_positions(a1: pd.DataFrame) -> None:
    r = row(a1, 47)
    assert (r["year"], r["body"], r["sensor_fusion"]) == (2013, ["upper limbs"], ["UKF"])
    assert r["rmse"][-1] == "wrist pos 103.6"
    assert r["rmse_mm"] == pytest.approx((34.1 + 65.5 + 103.6) / 3)
    assert r["correlation"] == ["ang 0.63-0.99", "pos 0.97-0.99"]
    assert r["correlation_values"] == [0.63, 0.99, 0.97, 0.99]


def test_ref69_localization(a1: pd.DataFrame) -> None:
    r = row(a1, 69)
    assert (r["year"], r["body"], r["application"]) == (2010, ["pose"], ["localization"])
    assert r["sensor_fusion"] == ["EKF", "INS"]
    assert r["rmse_values"] == [450.0, 1350.0] and r["rmse_unit"] == "mm"
    assert {"ZUPT", "ZARU", "HDR"} <= set(r["notes"])


def test_ref91_assessment(a1: pd.DataFrame) -> None:
    r = row(a1, 91)
    assert (r["year"], r["body"], r["focus"]) == (2016, ["full body"], ["assessment"])
    assert r["sensor_fusion"] == [] and r["sensors"][0] == "12 acc"
    assert r["rmse"][2] == "shoulder ori 19.7–40.2"
    assert r["correlation"][3] == "neck ori 0.84-0.98"


def test_ref89_triad(a1: pd.DataFrame) -> None:
    r = row(a1, 89)
    assert (r["year"], r["sensors"], r["sensor_fusion"]) == (2014, ["7 acc"], ["TRIAD like"])
    assert r["calibration"] == ["static", "n pose", "seat pose"]
    assert r["rmse"][0] == "hip fle 0.2–0.4" and r["rmse_deg"] == pytest.approx(0.7)


def test_ref51_split_paragraph_merged(a1: pd.DataFrame) -> None:
    r = row(a1, 51)
    assert (r["year"], r["sensor_fusion"]) == (2016, ["EKF", "OPT"])
    assert r["validation"] == ["1", "sim sens meas", "1", "OMC"]
    # printed as two lines "arm ori qi" / "1.63–4.66" in the flattened text: one value
    assert len(r["rmse"]) == 9 and r["rmse"][3] == "arm ori qi 1.63–4.66"
    assert r["kinematics_constraints"] == ["kinematic chain", "rot mat", "quat ori", "free seg"]


def test_odd_cells_kept_as_printed(a1: pd.DataFrame) -> None:
    assert row(a1, 50)["rmse"] == ["<OMC prec"]
    assert row(a1, 50)["rmse_values"] == [] and math.isnan(row(a1, 50)["rmse_deg"])
    assert row(a1, 86)["rmse"] == ["quat ori6"]  # printed without a space
    assert row(a1, 86)["rmse_deg"] == 6.0
    assert row(a1, 86)["notes"][-1] == "similar to [32]"
    assert row(a1, 58)["correlation"] == ["0.939 0.999"]
    assert row(a1, 58)["correlation_values"] == [0.939, 0.999]
    assert row(a1, 48)["rmse"] == ["0.2—3.2"]  # em dash in the paper
    assert row(a1, 84)["notes"] == ["linear acc noise"]  # printed "linear acc noise,"
    assert row(a1, 100)["rmse"][-1] == "yaw 1.5–3.1"  # not "yawSC" in the paper
    assert row(a1, 65)["target"] == []  # blank in the paper
    assert row(a1, 113)["sensors"] == ["5 acc", "5 gyro", "5 mag", "5 enc"]
    assert row(a1, 81)["rmse_units"] == [None, None]  # magnetic field: no unit stated


def test_rmse_units_by_convention(a1: pd.DataFrame) -> None:
    has_rmse = a1["rmse_values"].map(len) > 0
    assert has_rmse.sum() == 51
    inferred = a1.loc[has_rmse, "rmse_unit_inferred"]
    # no unit is printed in Table A1: all come from the convention, except [81] (magnetic
    # field, for which the paper states no unit)
    assert list(a1.loc[has_rmse & ~a1["rmse_unit_inferred"], "ref"]) == [81]
    assert inferred.sum() == 50
    allowed = {"deg", "mm", "m/s", None}
    assert {u for units in a1["rmse_units"] for u in units} <= allowed
    angles = a1["rmse_deg"].dropna()
    # 51 rows with values minus 7 without any angle ([65], [66], [67], [69], [81], [104], [113])
    assert len(angles) == 44 and angles.between(0.5, 16.5).all()
    assert a1.loc[angles.idxmax(), "ref"] == 54  # "elbow fle 8–25"


def test_cells_appear_in_paper_text(a1: pd.DataFrame, shared_dir: Path) -> None:
    source = shared_dir / "paper" / "filippeschi2017-sensors.txt"
    if not source.is_file():
        pytest.skip(f"{source} not available")
    lines = source.read_text(encoding="utf-8").replace("\xa0", " ").splitlines()
    table = "\n".join(lines[43:7145])
    cells = set(re.findall(r"^[^\t\n].*$", table, flags=re.MULTILINE))
    for _, r in a1.iterrows():
        assert f"[{r['ref']}]" in cells and str(r["year"]) in cells
        for column in survey.A1_MULTI_VALUED:
            for value in r[column]:
                if (r["ref"], value) == (51, "arm ori qi 1.63–4.66"):
                    continue
                assert value in table, (r["ref"], column, value)
            if column in ("rmse", "correlation"):  # one printed line per value
                assert all(v in cells for v in r[column] if r["ref"] != 51), r["ref"]


# --------------------------------------------------------------------------------------------
# Abbreviations
# --------------------------------------------------------------------------------------------


def test_a2_rows(a2: pd.DataFrame) -> None:
    assert len(a2) == 77
    assert tuple(a2.columns) == survey.A2_COLUMNS
    assert a2["abbreviation"].is_unique
    assert list(a2["abbreviation"].iloc[[0, 1, -1]]) == ["ori", "pos", "UWB"]
    ukf = a2[a2["abbreviation"] == "UKF"].iloc[0]
    assert ukf["meaning"] == "Unscented Kalman Filter"
    assert ukf["category"] == ["parameters", "sensor_fusion"]
    gn = a2[a2["abbreviation"] == "GN"].iloc[0]
    assert gn["category"] == [] and gn["description"] == "referred to Gauss-Newton optimization"
    assert a2[a2["abbreviation"] == "pro"].iloc[0]["description"] == ""
    assert a2[a2["abbreviation"] == "len"].iloc[0]["category"] == [
        "parameters", "measure", "rmse", "notes",
    ]  # fmt: skip


def test_abbreviations_mapping() -> None:
    mapping = survey.abbreviations()
    assert len(mapping) == 78  # "opt/OPT" gives two keys
    assert mapping["OMC"] == "optical motion capture"
    assert mapping["mag"] == "magnetometer"
    assert mapping["MAG"] == "Motion tracking system based on magnetic field measurement"
    assert mapping["opt"] == mapping["OPT"] == "optimization"
    assert mapping["lin acc"] == "linear acceleration"
    assert mapping["PGM"] == "probabilistic grpahical models"  # verbatim


def test_expand() -> None:
    assert survey.expand("EKF") == "Extended Kalman Filter"
    assert survey.expand("KF", category="Sensor Fusion Technique") == "Kalman Filter"
    assert survey.expand("KF", category="sensor_fusion") == "Kalman Filter"
    assert survey.expand("GN", category="sensor_fusion") == "Gauss-Newton"  # no category
    assert survey.expand("2d").startswith("x axes sensor")
    with pytest.raises(ConfigurationError, match="unknown abbreviation"):
        survey.expand("XYZ")
    with pytest.raises(ConfigurationError, match="not listed under"):
        survey.expand("UKF", category="validation")
    with pytest.raises(ConfigurationError, match="unknown category"):
        survey.expand("UKF", category="colour")


def _words(value: str, multiword: list[str]) -> list[str]:
    for term in multiword:
        value = re.sub(rf"\b{re.escape(term)}\b", " ", value)
    return [w for w in value.split() if not w.isdigit()]


@pytest.mark.parametrize("column", ["sensor_fusion", "validation"])
def test_abbreviations_used_in_a1_are_known(a1: pd.DataFrame, column: str) -> None:
    mapping = survey.abbreviations()
    multiword = [k for k in mapping if " " in k]
    unknown = {
        (int(ref), word)
        for ref, values in zip(a1["ref"], a1[column], strict=True)
        for value in values
        for word in _words(value, multiword)
        if word not in mapping
        and word not in survey.EXTRA_ABBREVIATIONS
        and word not in survey.PLAIN_WORDS
    }
    assert not unknown
    # the allow-lists hold no term that Table A2 does define
    assert not (set(survey.EXTRA_ABBREVIATIONS) | survey.PLAIN_WORDS) & set(mapping)


def test_abbreviation_conflict(tmp_path: Path) -> None:
    path = tmp_path / "a2.csv"
    path.write_text(
        "category,abbreviation,meaning,description\n"
        "Sensors,X,first,\nValidation | notes,X,second,\n",
        encoding="utf-8",
    )
    with pytest.raises(DataFormatError, match="two meanings"):
        survey.abbreviations(path)
    assert survey.abbreviations_by_category(path) == {
        ("sensors", "X"): "first",
        ("validation", "X"): "second",
        ("notes", "X"): "second",
    }


# --------------------------------------------------------------------------------------------
# Errors of the loaders
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("loader", [survey.load_table_a1, survey.load_table_a2])
def test_missing_file(loader, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(DataFormatError, match="missing"):
        loader(tmp_path / "nothing.csv")
    monkeypatch.setattr(paper, "data_dir", lambda: tmp_path)
    with pytest.raises(DataFormatError, match="missing") as info:
        loader()
    assert info.value.path.parent == tmp_path


@pytest.mark.parametrize("loader", [survey.load_table_a1, survey.load_table_a2])
def test_wrong_columns(loader, tmp_path: Path) -> None:
    path = tmp_path / "table.csv"
    path.write_text("ref,year,body\n1,2000,attitude\n", encoding="utf-8")
    with pytest.raises(DataFormatError, match="expected the columns") as info:
        loader(path)
    assert info.value.path == path and info.value.field is None


def test_empty_file(tmp_path: Path) -> None:
    path = tmp_path / "empty.csv"
    path.write_text("", encoding="utf-8")
    with pytest.raises(DataFormatError, match="not a readable CSV"):
        survey.load_table_a1(path)


def test_bad_integer_and_category(tmp_path: Path) -> None:
    source = paper.data_dir() / survey.TABLE_A1_FILE
    bad = tmp_path / "a1.csv"
    bad.write_text(source.read_text(encoding="utf-8").replace("\n30,1999,", "\n[30],1999,"))
    with pytest.raises(DataFormatError, match="expected an integer") as info:
        survey.load_table_a1(bad)
    assert info.value.field == "ref"
    a2 = tmp_path / "a2.csv"
    a2.write_text("category,abbreviation,meaning,description\nColour,X,y,\n", encoding="utf-8")
    with pytest.raises(DataFormatError, match="unknown category") as info:
        survey.load_table_a2(a2)
    assert info.value.field == "category"


# --------------------------------------------------------------------------------------------
# parse_quantities
# --------------------------------------------------------------------------------------------


def one(text: str) -> Quantity:
    quantities = parse_quantities(text)
    assert len(quantities) == 1, quantities
    return quantities[0]


@pytest.mark.parametrize(
    ("text", "value", "unit"),
    [
        ("2.4°", 2.4, "deg"),
        ("2.4 °", 2.4, "deg"),
        ("3 deg", 3.0, "deg"),
        ("3 degrees", 3.0, "deg"),
        ("0.05 rad", 0.05, "rad"),
        ("12 mm", 12.0, "mm"),
        ("3.1 cm", 3.1, "cm"),
        ("1.5 m", 1.5, "m"),
        ("7%", 7.0, "%"),
        ("7 percent", 7.0, "%"),
        ("4.4", 4.4, None),
    ],
)
def test_parse_units(text: str, value: float, unit: str | None) -> None:
    q = one(text)
    assert (q.value, q.unit, q.qualifier, q.is_range) == (value, unit, None, False)


@pytest.mark.parametrize("text", ["2-5°", "2–5°", "2—5 deg", "2 to 5 deg", "2°-5°", "2 - 5°"])
def test_parse_ranges(text: str) -> None:
    q = one(text)
    assert (q.low, q.high, q.value, q.unit) == (2.0, 5.0, 3.5, "deg")
    assert q.is_range and q.numbers == (2.0, 5.0)


QUALIFIED = [("<5 deg", "<"), ("< 5 deg", "<"), ("≤5°", "<="), (">5°", ">"), (">=5 deg", ">=")]
QUALIFIED += [("~5 deg", "~"), ("≈5°", "~")]


@pytest.mark.parametrize(("text", "qualifier"), QUALIFIED)
def test_parse_qualifiers(text: str, qualifier: str) -> None:
    q = one(text)
    assert (q.value, q.unit, q.qualifier) == (5.0, "deg", qualifier)


def test_parse_multiple_values_and_labels() -> None:
    qs = parse_quantities("knee fle 4.4°, knee rot 2.7 deg; hip 3 cm")
    assert [(q.label, q.value, q.unit) for q in qs] == [
        ("knee fle", 4.4, "deg"),
        ("knee rot", 2.7, "deg"),
        ("hip", 3.0, "cm"),
    ]
    assert [q.value for q in parse_quantities("0.939 0.999")] == [0.939, 0.999]
    # a following label is not taken for a unit
    assert [(q.value, q.unit) for q in parse_quantities("4.4 knee rot 2.7")] == [
        (4.4, None),
        (2.7, None),
    ]
    assert one("quat ori6").label == "quat ori"


def test_parse_unknown_units_and_no_number() -> None:
    assert one("5 m/s").unit == "m/s"
    assert one("3 deg/s").unit == "deg/s"
    assert one("12 Nm").unit == "Nm"
    assert one("20 °C").unit == "°C"
    assert parse_quantities("<OMC prec") == []
    assert parse_quantities("") == []
    assert parse_quantities("n.a.") == []


def test_parse_signs() -> None:
    assert one("-3 deg").value == -3.0
    assert one("−3 deg").value == -3.0  # minus sign
    q = one("knee-5°")
    assert (q.label, q.value) == ("knee", 5.0)


def test_quantity_conversion() -> None:
    assert one("0.5 rad").converted("deg") == pytest.approx(28.6479, abs=1e-4)
    assert one("3.1 cm").converted("mm") == pytest.approx(31.0)
    assert one("1.5 m").converted("mm") == pytest.approx(1500.0)
    assert math.isnan(one("2 deg").converted("mm"))
    assert math.isnan(one("7%").converted("deg"))
    with pytest.raises(ConfigurationError):
        one("2 deg").converted("inch")
    assert survey.normalise_unit("Degrees") == "deg"
    assert survey.normalise_unit("furlong") == "furlong"


# --------------------------------------------------------------------------------------------
# sensor_count
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("1 acc | 1 gyro | 1 mag", 1),
        ("17 acc, 17 gyro, 17 mag", 17),  # as printed in the paper
        ("2 2d acc | 1 gyro", 2),  # dimension prefix; the largest count wins
        ("1 2d acc | 1 1d gyro | mech track wrist pos", 1),
        ("2 gyro", 2),
        ("7 acc | 7 gyro | 3 UWB", 7),  # UWB tags are not inertial units
        ("5 acc\n5 gyro\n5 mag\n5 enc", 5),
        ("1 acc | 1 gyro | 1 mag | magnetic coil", 1),
        ("3 UWB", None),
        ("n acc | n gyro | n mag", None),
        ("", None),
    ],
)
def test_sensor_count_of_text(text: str, expected: int | None) -> None:
    assert survey.sensor_count(text) == expected


def test_sensor_count_of_rows(a1: pd.DataFrame) -> None:
    assert survey.sensor_count(row(a1, 49)) == 2
    assert survey.sensor_count(["21 acc", "21 gyro", "21 mag", "2 goniometers"]) == 21
    assert survey.sensor_count({"sensors": ["4 acc", "4 gyro"]}) == 4
    counts = {int(r["ref"]): survey.sensor_count(r) for _, r in a1.iterrows()}
    assert [ref for ref, n in counts.items() if n is None] == [80, 66, 109]
    assert counts[88] == 2 and counts[105] == 7 and counts[14] == 18
    assert max(counts.values(), key=lambda n: n or 0) == 21  # [107] and [108]
    assert sum(n == 1 for n in counts.values()) == 26
    with pytest.raises(ConfigurationError, match="no 'sensors'"):
        survey.sensor_count({"ref": 1})
    with pytest.raises(ConfigurationError, match="expected a Table A1 row"):
        survey.sensor_count(3)
