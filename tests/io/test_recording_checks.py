"""The UpS reader's time-order and plausible-range checks (imututorial.io.validation), on UpS1.

Bad input is built from the real static recording UpS1: read with scipy, change one value,
write with savemat (as in tests/io/test_recording.py).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.io

from imututorial.errors import DataFormatError
from imututorial.io.recording import IMU_COLUMNS, read_session
from imututorial.io.validation import (
    ACC_LIMIT_M_S2,
    GYRO_LIMIT_RAD_S,
    DataRepairWarning,
    backwards_rows,
    interpolate_rows,
    out_of_range_rows,
)

LIMB = "L_upper_arm"


@pytest.fixture(scope="module")
def ups1_q(ups1_path: Path) -> dict[str, dict[str, Any]]:
    raw = scipy.io.loadmat(ups1_path, squeeze_me=True, struct_as_record=False)
    q = raw["q"]
    return {
        "imu": {n: getattr(q.imu, n) for n in q.imu._fieldnames},
        "vic": {n: getattr(q.vic, n) for n in q.vic._fieldnames},
    }


def _with_limb(tmp_path: Path, q: dict, a: np.ndarray, name: str) -> Path:
    out = {k: dict(v) for k, v in q.items()}
    out["imu"][LIMB] = a
    path = tmp_path / name
    scipy.io.savemat(path, {"q": out}, do_compression=True)
    return path


def test_limits_are_the_documented_full_scales() -> None:
    assert GYRO_LIMIT_RAD_S == pytest.approx(np.radians(2000.0))
    assert ACC_LIMIT_M_S2 == pytest.approx(16 * 9.81, rel=1e-3)


def test_clean_file_has_no_repairs(ups1) -> None:
    assert ups1.repairs == ()


def test_backwards_time_is_an_error_naming_row(tmp_path: Path, ups1_q: dict) -> None:
    a = ups1_q["imu"][LIMB].copy()
    t_col = IMU_COLUMNS["time"]
    a[40, t_col] = a[38, t_col]  # goes back by one sample
    path = _with_limb(tmp_path, ups1_q, a, "back.mat")
    with pytest.raises(DataFormatError) as exc:
        read_session(path, backwards_time="error")
    msg = str(exc.value)
    assert str(path) in msg and exc.value.field == f"q.imu.{LIMB}"
    assert "backwards" in msg and "rows 40" in msg and "row 39" in msg


def test_backwards_time_repair_is_reported(tmp_path: Path, ups1_q: dict) -> None:
    a = ups1_q["imu"][LIMB].copy()
    t_col = IMU_COLUMNS["time"]
    a[40, t_col] = a[38, t_col]
    path = _with_limb(tmp_path, ups1_q, a, "back.mat")
    with pytest.warns(DataRepairWarning, match="backwards_time_replaced"):
        s = read_session(path)  # repair is the default, and it warns
    t = s.imu[LIMB].time
    assert np.all(np.diff(t) > 0)
    assert t[40] == pytest.approx(a[39, t_col] + 0.01)
    (r,) = s.repairs
    assert r.kind == "backwards_time_replaced" and r.rows == (40,)


def test_dropped_rows_are_not_backwards(tmp_path: Path, ups1_q: dict) -> None:
    a = ups1_q["imu"][LIMB].copy()
    a[10, :62] = 0.0  # a drop: time 0, every channel 0
    s = read_session(_with_limb(tmp_path, ups1_q, a, "drop.mat"))
    assert s.repairs == () and s.imu[LIMB].dropped[10]


def _spiked(ups1_q: dict) -> np.ndarray:
    a = ups1_q["imu"][LIMB].copy()
    a[50, IMU_COLUMNS["gyro"].start + 1] = 1e6  # 10⁶ rad/s on y
    return a


def test_gyro_spike_is_interpolated_with_a_warning(tmp_path: Path, ups1_q: dict) -> None:
    a = _spiked(ups1_q)
    path = _with_limb(tmp_path, ups1_q, a, "spike.mat")
    with pytest.warns(DataRepairWarning, match=r"out_of_range_interpolated.*rows 50"):
        s = read_session(path)
    g = ups1_q["imu"][LIMB][:, IMU_COLUMNS["gyro"]]
    expected = 0.5 * (g[49] + g[51])
    np.testing.assert_allclose(s.imu[LIMB].gyro[50], expected)
    np.testing.assert_array_equal(s.imu[LIMB].gyro[:50], g[:50])
    (r,) = s.repairs
    assert r.kind == "out_of_range_interpolated" and r.rows == (50,)
    assert "gyro" in r.field and "columns 11-13" in r.field


def test_gyro_spike_rejected_on_request(tmp_path: Path, ups1_q: dict) -> None:
    path = _with_limb(tmp_path, ups1_q, _spiked(ups1_q), "spike.mat")
    with pytest.raises(DataFormatError) as exc:
        read_session(path, out_of_range="error")
    msg = str(exc.value)
    assert str(path) in msg and "columns 11-13, gyro" in msg and "rows 50" in msg
    assert "1e+06" in msg and "plausible" in msg


def test_gyro_spike_kept_but_reported(tmp_path: Path, ups1_q: dict) -> None:
    path = _with_limb(tmp_path, ups1_q, _spiked(ups1_q), "spike.mat")
    with pytest.warns(DataRepairWarning, match="out_of_range_kept"):
        s = read_session(path, out_of_range="keep")
    assert s.imu[LIMB].gyro[50, 1] == 1e6
    assert s.repairs[0].kind == "out_of_range_kept"


def test_accelerometer_beyond_16g_is_flagged(tmp_path: Path, ups1_q: dict) -> None:
    a = ups1_q["imu"][LIMB].copy()
    a[[20, 21], IMU_COLUMNS["acc"].start] = 200.0
    path = _with_limb(tmp_path, ups1_q, a, "acc.mat")
    with pytest.warns(DataRepairWarning):
        s = read_session(path)
    (r,) = s.repairs
    assert r.rows == (20, 21) and "acc)" in r.field
    assert np.abs(s.imu[LIMB].acc).max() < 11.0


def test_segment_keeps_the_repairs(tmp_path: Path, ups1_q: dict) -> None:
    q = {k: dict(v) for k, v in ups1_q.items()}
    q["imu"][LIMB] = _spiked(ups1_q)
    q["seg"] = {"N": np.arange(1, 51)}
    path = tmp_path / "seg.mat"
    scipy.io.savemat(path, {"q": q}, do_compression=True)
    with pytest.warns(DataRepairWarning):
        s = read_session(path)
    assert s.segment("N").repairs == s.repairs


def test_bad_option_values() -> None:
    with pytest.raises(ValueError, match="out_of_range"):
        read_session("x.mat", out_of_range="clip")
    with pytest.raises(ValueError, match="backwards_time"):
        read_session("x.mat", backwards_time="ignore")


def test_helpers() -> None:
    t = np.array([0.0, 0.1, 0.1, 0.3, 0.2, 0.5])
    np.testing.assert_array_equal(backwards_rows(t), [2, 4])
    considered = np.array([True, True, False, True, True, True])
    np.testing.assert_array_equal(backwards_rows(t, considered), [4])
    a = np.array([[0.0, 1.0], [5.0, 5.0], [2.0, 3.0]])
    bad = out_of_range_rows(np.c_[a, a[:, :1]], 4.0)
    np.testing.assert_array_equal(bad, [False, True, False])
    fixed = interpolate_rows(a, bad, path="p", field="f", x=np.array([0.0, 1.0, 4.0]))
    np.testing.assert_allclose(fixed[1], [0.5, 1.5])
    with pytest.raises(DataFormatError, match="no usable row"):
        interpolate_rows(a, np.ones(3, bool), path="p", field="f")
