"""The plain IMU table format: round trips and every bad-input case of its reader."""

from __future__ import annotations

import math
from pathlib import Path

import h5py
import numpy as np
import pytest

from imututorial.errors import ConfigurationError, DataFormatError, DataNotFoundError
from imututorial.io.imu_table import read_imu_table, write_imu_table
from imututorial.io.validation import DataRepairWarning
from imututorial.rotations import quaternion as quat

RATE = 100.0
N = 300


def _signals(n: int = N) -> dict[str, np.ndarray]:
    """A unit at rest for 1 s, then turning about z at 1 rad/s (sensor starts aligned, ENU)."""
    t = np.arange(n) / RATE
    w = np.where(t >= 1.0, 1.0, 0.0)
    ang = np.cumsum(np.r_[0.0, w[1:]]) / RATE
    q = np.stack([np.cos(ang / 2), 0 * ang, 0 * ang, np.sin(ang / 2)], axis=1)
    dip = math.radians(60.0)
    m_w = 40.0 * np.array([0.0, math.cos(dip), -math.sin(dip)])
    return {
        "time": t,
        "acc": np.tile([0.0, 0.0, 9.81], (n, 1)),
        "gyro": np.c_[0 * w, 0 * w, w],
        "mag": quat.rotate(quat.conjugate(q), m_w),
        "quat": q,
    }


def _csv(tmp_path: Path, lines_before: str = "", edit=None, name: str = "rec.csv") -> Path:
    """A CSV written like a user would: header, then rows (``edit(rows)`` changes them)."""
    s = _signals()
    header = "time," + ",".join(
        f"ua_{ch}_{ax}"
        for ch, axes in (("acc", "xyz"), ("gyro", "xyz"), ("mag", "xyz"), ("quat", "wxyz"))
        for ax in axes
    )
    rows = [
        [f"{s['time'][i]:.2f}"]
        + [f"{v:.6f}" for ch in ("acc", "gyro", "mag", "quat") for v in s[ch][i]]
        for i in range(N)
    ]
    if edit is not None:
        edit(rows)
    path = tmp_path / name
    text = lines_before + header + "\n" + "\n".join(",".join(r) for r in rows) + "\n"
    path.write_text(text, encoding="utf-8")
    return path


def _raises(path: Path, column: str | None, *words: str, **kw) -> DataFormatError:
    with pytest.raises(DataFormatError) as exc:
        read_imu_table(path, **kw)
    msg = str(exc.value)
    assert str(path) in msg, msg
    if column is not None:
        assert exc.value.field == column, msg
    for w in words:
        assert w in msg, msg
    return exc.value


# ------------------------------------------------------------------------------- good files
def test_hand_written_csv_reads_clean(tmp_path: Path) -> None:
    table = read_imu_table(_csv(tmp_path))
    assert table.repairs == () and table.n_samples == N
    assert table.dt == pytest.approx(0.01) and list(table.units) == ["ua"]
    u = table.units["ua"]
    np.testing.assert_allclose(u.quat, _signals()["quat"], atol=1e-6)
    assert u.acc.flags.writeable is False


@pytest.mark.parametrize("suffix", [".csv", ".h5"])
def test_write_read_round_trip_is_exact(tmp_path: Path, suffix: str) -> None:
    s = _signals()
    units = {"L_upper-arm": {k: s[k] for k in ("acc", "gyro", "mag", "quat")}}
    path = write_imu_table(tmp_path / f"x{suffix}", s["time"], units, metadata={"site": "lab"})
    table = read_imu_table(path)
    u = table.units["L_upper-arm"]
    for k in ("acc", "gyro", "mag"):
        np.testing.assert_array_equal(getattr(u, k), s[k])
    np.testing.assert_allclose(u.quat, s["quat"], rtol=0, atol=1e-15)  # normalised on reading
    assert table.metadata["site"] == "lab"
    with pytest.raises(ConfigurationError, match="exists"):
        write_imu_table(path, s["time"], units)


def test_unit_without_magnetometer_or_reference(tmp_path: Path) -> None:
    s = _signals()
    path = write_imu_table(
        tmp_path / "x.csv", s["time"], {"a": {"acc": s["acc"], "gyro": s["gyro"]}}
    )
    u = read_imu_table(path).units["a"]
    assert u.mag is None and u.quat is None


def test_quaternion_conventions_are_converted(tmp_path: Path) -> None:
    s = _signals()
    q = s["quat"]
    q_nwu = quat.multiply(quat.conjugate(np.array([math.sqrt(0.5), 0, 0, math.sqrt(0.5)])), q)
    xyzw = np.c_[quat.conjugate(q_nwu)[:, 1:], quat.conjugate(q_nwu)[:, :1]]  # world→sensor
    path = tmp_path / "x.csv"
    cols = {"time": s["time"], **{f"u_acc_{a}": s["acc"][:, i] for i, a in enumerate("xyz")}}
    cols.update({f"u_gyro_{a}": s["gyro"][:, i] for i, a in enumerate("xyz")})
    cols.update({f"u_quat_{i}": xyzw[:, i] for i in range(4)})
    import pandas as pd

    head = "# quat_order: xyzw\n# quat_frame: world_to_sensor\n# quat_world: NWU\n"
    path.write_text(head + pd.DataFrame(cols).to_csv(index=False), encoding="utf-8")
    got = read_imu_table(path).units["u"].quat
    np.testing.assert_allclose(quat.canonical(got), quat.canonical(q), atol=1e-12)
    # NED: a unit aligned with NED (x north, y east, z down) has, in ENU, x along +y, z along −z
    units = {"v": {"acc": s["acc"], "gyro": s["gyro"], "quat": np.tile([1.0, 0, 0, 0], (N, 1))}}
    ned = write_imu_table(tmp_path / "ned.csv", s["time"], units, metadata={"quat_world": "NED"})
    q_enu = read_imu_table(ned).units["v"].quat
    np.testing.assert_allclose(quat.rotate(q_enu[0], np.array([1.0, 0, 0])), [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(quat.rotate(q_enu[0], np.array([0, 0, 1.0])), [0, 0, -1], atol=1e-15)


def test_unnamed_quaternion_columns_need_their_order(tmp_path: Path) -> None:
    path = _csv(tmp_path)
    text = path.read_text().replace("ua_quat_w", "ua_quat_0").replace("ua_quat_x", "ua_quat_1")
    text = text.replace("ua_quat_y", "ua_quat_2").replace("ua_quat_z", "ua_quat_3")
    path.write_text(text)
    _raises(path, "quat_order", "quat_order")


# ---------------------------------------------------------------------------- bad structure
def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(DataNotFoundError, match="no such file"):
        read_imu_table(tmp_path / "nope.csv")


def test_missing_time_column(tmp_path: Path) -> None:
    path = _csv(tmp_path)
    path.write_text(path.read_text().replace("time,", "t,", 1))
    _raises(path, "time", "missing", "'time' in seconds")


def test_incomplete_axis_triple(tmp_path: Path) -> None:
    path = _csv(tmp_path)
    path.write_text(path.read_text().replace("ua_mag_z", "ua_mag_q"))
    _raises(path, "ua_mag_q", "unexpected column")
    import pandas as pd

    df = pd.read_csv(_csv(tmp_path, name="full.csv")).drop(columns=["ua_mag_z"])
    df.to_csv(path, index=False)
    _raises(path, "ua_mag", "incomplete", "axes x, y; expected x, y, z")


def test_missing_gyro(tmp_path: Path) -> None:
    s = _signals()
    path = tmp_path / "x.csv"
    path.write_text(
        "time,a_acc_x,a_acc_y,a_acc_z\n" + "\n".join(f"{t},0,0,9.81" for t in s["time"]) + "\n"
    )
    _raises(path, "a_gyro_x", "missing", "gyro")


def test_non_numeric_value_names_line(tmp_path: Path) -> None:
    def edit(rows):
        rows[7][4] = "0,01".replace(",", ";")

    path = _csv(tmp_path, "# quat_world: ENU\n", edit)
    _raises(path, "ua_gyro_x", "row(s) 7", "file line 10", "'0;01'", "expected a number")


def test_bad_metadata_value(tmp_path: Path) -> None:
    _raises(_csv(tmp_path, "# quat_world: XYZ\n"), "quat_world", "ENU, NWU, NED")


def test_not_a_hdf5_file(tmp_path: Path) -> None:
    path = tmp_path / "x.h5"
    path.write_text("hello")
    _raises(path, None, "HDF5")


def test_hdf5_bad_dataset_shape(tmp_path: Path) -> None:
    path = tmp_path / "x.h5"
    with h5py.File(path, "w") as fh:
        fh["time"] = np.arange(10) / RATE
        fh["u/acc"] = np.zeros((10, 2))
    _raises(path, "u/acc", "(n, 3)")


# ----------------------------------------------------------------------------- NaN rows
def test_nan_row_is_an_error(tmp_path: Path) -> None:
    def edit(rows):
        rows[12][2] = "nan"
        rows[13][2] = ""

    path = _csv(tmp_path, edit=edit)
    _raises(path, "ua_acc_y", "2 NaN/Inf", "row(s) 12, 13", "file line 14", "interpolate")


def test_nan_run_interpolated_on_request(tmp_path: Path) -> None:
    def edit(rows):
        rows[12][6] = "nan"

    path = _csv(tmp_path, edit=edit)
    with pytest.warns(DataRepairWarning, match="nan_interpolated"):
        table = read_imu_table(path, nan="interpolate")
    assert table.repairs[0].kind == "nan_interpolated" and table.repairs[0].rows == (12,)
    assert np.isfinite(table.units["ua"].gyro).all()


def test_long_nan_run_is_an_error_even_with_interpolation(tmp_path: Path) -> None:
    def edit(rows):
        for r in range(20, 30):
            rows[r][6] = "nan"

    _raises(_csv(tmp_path, edit=edit), "ua_gyro_z", "10 NaN/Inf rows in a row", nan="interpolate")


def test_missing_reference_rows_are_allowed(tmp_path: Path) -> None:
    def edit(rows):
        for r in (3, 4):
            rows[r][10:14] = ["nan"] * 4

    u = read_imu_table(_csv(tmp_path, edit=edit)).units["ua"]
    assert np.isnan(u.quat[3:5]).all() and np.isfinite(u.quat[5:]).all()


def test_reference_not_unit_norm(tmp_path: Path) -> None:
    def edit(rows):
        rows[50][10] = "2.0"

    _raises(_csv(tmp_path, edit=edit), "ua_quat", "norm", "row(s) 50")


# --------------------------------------------------------------------------------- time
def test_duplicated_rows_are_removed_and_reported(tmp_path: Path) -> None:
    def edit(rows):
        rows.insert(41, list(rows[40]))
        rows.insert(91, list(rows[90]))

    with pytest.warns(DataRepairWarning, match="duplicate_rows_removed"):
        table = read_imu_table(_csv(tmp_path, edit=edit))
    assert table.n_samples == N
    (r,) = table.repairs
    assert r.kind == "duplicate_rows_removed" and r.rows == (41, 91)


def test_repeated_time_with_other_values_is_an_error(tmp_path: Path) -> None:
    def edit(rows):
        rows[141][0] = rows[140][0]  # while turning: the values differ

    _raises(_csv(tmp_path, edit=edit), "time", "repeats with different values", "row(s) 141")


def test_time_going_backwards(tmp_path: Path) -> None:
    def edit(rows):
        rows[60][0], rows[61][0] = rows[61][0], rows[60][0]

    _raises(_csv(tmp_path, edit=edit), "time", "backwards", "row(s) 61", "file line 63")


def test_small_jitter_is_regularised(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    jit = rng.uniform(-0.001, 0.001, N)

    def edit(rows):
        for i, r in enumerate(rows):
            r[0] = f"{i / RATE + jit[i]:.5f}"

    with pytest.warns(DataRepairWarning, match="time_regularised"):
        table = read_imu_table(_csv(tmp_path, edit=edit))
    assert table.dt == pytest.approx(0.01, rel=0.02)
    assert table.repairs[0].kind == "time_regularised"


def test_gap_is_an_error_or_resampled(tmp_path: Path) -> None:
    def edit(rows):
        del rows[100:103]  # three lost samples

    path = _csv(tmp_path, edit=edit)
    _raises(path, "time", "1 gap(s)", "row(s) 100", "resample=True")
    with pytest.warns(DataRepairWarning, match="resampled"):
        table = read_imu_table(path, resample=True)
    assert table.n_samples == N
    np.testing.assert_allclose(np.diff(table.time), 0.01, atol=1e-12)
    ref = _signals()
    np.testing.assert_allclose(table.units["ua"].mag, ref["mag"], atol=1e-2)  # linear
    np.testing.assert_allclose(np.linalg.norm(table.units["ua"].quat, axis=1), 1.0)


def test_large_jitter_is_an_error(tmp_path: Path) -> None:
    def edit(rows):
        rows[70][0] = f"{0.703:.3f}"  # 30 % of a step late

    _raises(_csv(tmp_path, edit=edit), "time", "jitter", "tolerance 25 %")


# -------------------------------------------------------------------------------- units
def test_acc_in_g_is_detected_and_convertible(tmp_path: Path) -> None:
    def edit(rows):
        for r in rows:
            r[3] = "1.0"

    path = _csv(tmp_path, edit=edit)
    _raises(path, "ua_acc_x..z", "looks like g", "acc_unit: g")
    path = _csv(tmp_path, "# acc_unit: g\n", edit, name="g.csv")
    with pytest.warns(DataRepairWarning, match="units_converted"):
        table = read_imu_table(path)
    np.testing.assert_allclose(table.units["ua"].acc[:, 2], 9.81)


def test_acc_in_other_units_is_an_error(tmp_path: Path) -> None:
    def edit(rows):
        for r in rows:
            r[3] = "1000.0"  # mg

    exc = _raises(_csv(tmp_path, edit=edit), "ua_acc_x..z", "median |acc| is 1000")
    assert "looks like g" not in str(exc)


def test_gyro_in_deg_per_s_is_detected_and_convertible(tmp_path: Path) -> None:
    def edit(rows):
        for r in rows[100:]:
            r[6] = f"{math.degrees(1.0):.6f}"

    _raises(_csv(tmp_path, edit=edit), "ua_gyro_x..z", "deg/s", "gyro_unit: deg/s")
    path = _csv(tmp_path, "# gyro_unit: deg/s\n", edit, name="deg.csv")
    with pytest.warns(DataRepairWarning, match="units_converted"):
        table = read_imu_table(path)
    np.testing.assert_allclose(table.units["ua"].gyro[150:, 2], 1.0, atol=1e-6)


# -------------------------------------------------------------------------- plausible range
def _spike(rows):
    rows[150][5] = "1e6"


def test_out_of_range_sample_is_interpolated_with_warning(tmp_path: Path) -> None:
    with pytest.warns(DataRepairWarning, match=r"out_of_range_interpolated: ua_gyro.*rows 150"):
        table = read_imu_table(_csv(tmp_path, edit=_spike))
    assert table.units["ua"].gyro[150, 1] == pytest.approx(0.0)


def test_out_of_range_sample_rejected_or_kept(tmp_path: Path) -> None:
    path = _csv(tmp_path, edit=_spike)
    _raises(path, "ua_gyro", "beyond the plausible range", "row(s) 150", out_of_range="error")
    with pytest.warns(DataRepairWarning, match="out_of_range_kept"):
        table = read_imu_table(path, out_of_range="keep")
    assert table.units["ua"].gyro[150, 1] == 1e6


def test_bad_options(tmp_path: Path) -> None:
    path = _csv(tmp_path)
    for kw in (
        {"nan": "drop"},
        {"out_of_range": "clip"},
        {"max_nan_run": 0},
        {"jitter_tolerance": 1},
    ):
        with pytest.raises(ConfigurationError):
            read_imu_table(path, **kw)


def test_arrays_in_memory_get_the_same_checks() -> None:
    from imututorial.io.imu_table import table_from_arrays

    s = _signals()
    units = {"ua": {"acc": s["acc"], "gyro": np.degrees(s["gyro"]), "mag": s["mag"]}}
    with pytest.warns(DataRepairWarning, match="units_converted"):
        table = table_from_arrays(s["time"], units, metadata={"gyro_unit": "deg/s"})
    np.testing.assert_allclose(table.units["ua"].gyro, s["gyro"])
    t = s["time"].copy()
    t[5] = t[3]
    with pytest.raises(DataFormatError) as exc:
        table_from_arrays(t, units, metadata={"gyro_unit": "deg/s"}, name="my arrays")
    assert "my arrays" in str(exc.value) and "row(s) 5" in str(exc.value)


def test_hdf5_quaternion_order_attribute(tmp_path: Path) -> None:
    s = _signals()
    path = tmp_path / "x.hdf5"
    with h5py.File(path, "w") as fh:
        fh["time"] = s["time"]
        fh["u/acc"] = s["acc"]
        fh["u/gyro"] = s["gyro"]
        fh["u/quat"] = np.c_[s["quat"][:, 1:], s["quat"][:, :1]]
        fh["u/quat"].attrs["quat_order"] = "xyzw"
    np.testing.assert_allclose(read_imu_table(path).units["u"].quat, s["quat"], atol=1e-15)
    with h5py.File(path, "a") as fh:
        fh["u/quat"].attrs["quat_order"] = "wxzy"
    _raises(path, "u/quat", "quat_order 'wxzy'")
