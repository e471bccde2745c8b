"""Tests of imututorial.io.recording and imututorial.io.matfile on the real UpS1 recording.

UpS1 is the 1-s static recording of the sensors and clusters lying on a table (digest §1.4).
Bad input is built from the real file: read with scipy, change one thing, write with savemat.
"""

from __future__ import annotations

import datetime as dt
import shutil
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pandas as pd
import pytest
import scipy.io

from imututorial.errors import DataFormatError, DataNotFoundError
from imututorial.io import recording
from imututorial.io.matfile import load_mat
from imututorial.io.recording import (
    IMU_COLUMNS,
    LIMB_MATRIX_COLUMNS,
    ImuStream,
    Session,
    read_session,
    vicon_cluster_from_matrix,
)
from imututorial.rotations.quaternion import conjugate, rotate

LIMB_IDS = {
    "R_Shoulder": "GWAXWGN",
    "Pelvis": "LVQBICJ",
    "R_lower_arm": "PPEIVDY",
    "L_upper_arm": "TAHWRAG",
    "Trunk": "TNRISWC",
    "cam_imu": "UVRKOKR",
    "R_upper_arm": "XADLTMY",
    "L_lower_arm": "ZOBROGT",
    "L_Shoulder": "GDVFNDU",
}
VICON_OBJECTS = list(recording.VICON_OBJECTS)  # the real files' order
#: The Vicon objects sitting on the IMUs (the two ``*_vic`` objects are extra markers).
BODY_CLUSTERS = VICON_OBJECTS[:9]


# --------------------------------------------------------------------------------------------
# helpers: rebuild the real file as plain dicts, write modified copies


def _struct_to_dict(s: Any) -> dict[str, Any]:
    return {name: getattr(s, name) for name in s._fieldnames}


@pytest.fixture(scope="module")
def ups1_q(ups1_path: Path) -> dict[str, dict[str, Any]]:
    """``q`` of UpS1 as nested dicts, ready for ``scipy.io.savemat``."""
    raw = scipy.io.loadmat(ups1_path, squeeze_me=True, struct_as_record=False)
    q = raw["q"]
    return {"imu": _struct_to_dict(q.imu), "vic": _struct_to_dict(q.vic)}


def _write(tmp_path: Path, name: str, q: dict[str, Any]) -> Path:
    path = tmp_path / name
    scipy.io.savemat(path, {"q": q}, do_compression=True)
    return path


def _modified(q: dict[str, dict[str, Any]], group: str, field: str, value: Any) -> dict:
    out = {k: dict(v) for k, v in q.items()}
    out[group][field] = value
    return out


def _assert_names(exc: pytest.ExceptionInfo, path: Path, field: str | None) -> None:
    msg = str(exc.value)
    assert str(path) in msg, msg
    if field is not None:
        assert exc.value.field == field
        assert f"'{field}'" in msg, msg


# --------------------------------------------------------------------------------------------
# the real UpS1


def test_ups1_shape_and_names(ups1: Session) -> None:
    assert ups1.n_samples == 100
    assert ups1.sample_rate == 100.0
    assert list(ups1.imu) == list(LIMB_IDS)
    assert list(ups1.vicon) == VICON_OBJECTS
    assert len(ups1.vicon) == 11
    assert ups1.segments == {}  # UpS1 has no q.seg
    assert len(ups1.labels) == 62 == LIMB_MATRIX_COLUMNS - 1
    # column c carries labels[c] (no +1 offset); the host time column 62 has no label
    assert ups1.labels[IMU_COLUMNS["time"]] == "timestamp"
    assert ups1.labels[IMU_COLUMNS["mag"]] == ("magx", "magy", "magz")
    assert ups1.labels[IMU_COLUMNS["acc"]] == ("accx", "accy", "accz")
    assert ups1.labels[IMU_COLUMNS["gyro"]] == ("gyrox", "gyroy", "gyroz")
    assert ups1.labels[IMU_COLUMNS["quat"]] == ("quat_w", "quat_x", "quat_y", "quat_z")
    assert ups1.labels[IMU_COLUMNS["freq"]] == "freq"
    for c in ups1.vicon.values():
        assert c.n_samples == 100


def test_ups1_sensor_ids(ups1: Session) -> None:
    assert {limb: s.sensor_id for limb, s in ups1.imu.items()} == LIMB_IDS
    for limb, s in ups1.imu.items():
        assert s.limb == limb


def test_ups1_clock_100hz(ups1: Session) -> None:
    for s in ups1.imu.values():
        assert s.time[0] == pytest.approx(22.9698, abs=1e-9)
        assert s.time[-1] == pytest.approx(23.9598, abs=1e-9)
        np.testing.assert_allclose(np.diff(s.time), 0.01, atol=1e-6)
        assert not s.dropped.any()
        assert s.with_drops_filled() is s


def test_ups1_static_accelerometer_gyro_magnetometer(ups1: Session) -> None:
    for limb, s in ups1.imu.items():
        acc_norm = np.linalg.norm(s.acc, axis=1)
        assert 9.5 < acc_norm.mean() < 9.9, limb  # scale error up to 2.5 %
        assert 0.05 < acc_norm.std() < 0.15, limb  # sample noise ≈ 0.09 m/s²
        # lying on the table, z up: +g on the z axis (specific force)
        assert s.acc[:, 2].mean() > 9.2, limb
        assert np.all(np.abs(s.gyro.mean(axis=0)) < 0.02), limb
        mag_norm = np.linalg.norm(s.mag, axis=1).mean()
        assert 80.0 < mag_norm < 84.1, limb
        assert 26.0 < s.temperature.mean() < 29.5, limb


def _decimals(text: str) -> int:
    return len(text.split(".", 1)[1]) if "." in text else 0


def test_ups1_matches_static_summary_csv(ups1: Session, shared_csv) -> None:
    """Every per-sensor number of UpS1_static_summary.csv, to its printed precision."""
    text = pd.read_csv(shared_csv("UpS1_static_summary.csv"), dtype=str)
    assert list(text["limb"]) == list(LIMB_IDS)
    checked = 0
    for _, row in text.iterrows():
        s = ups1.imu[row["limb"]]
        c = ups1.vicon[row["limb"]]
        assert row["sensor_id"] == s.sensor_id
        raw_quat = conjugate(s.q_ws_onboard)  # the file's onboard (w, x, y, z), world→sensor
        ours = {
            "n": s.n_samples,
            "t0_s": s.time[0],
            "t1_s": s.time[-1],
            "acc_norm": np.linalg.norm(s.acc, axis=1).mean(),
            "acc2_norm": np.linalg.norm(s.acc2, axis=1).mean(),
            "mag_norm": np.linalg.norm(s.mag, axis=1).mean(),
            "temperature_C": s.temperature.mean(),
        }
        for i, ax in enumerate("xyz"):
            ours[f"acc_mean_{ax}"] = s.acc[:, i].mean()
            ours[f"gyro_mean_{ax}"] = s.gyro[:, i].mean()
            ours[f"gyro_std_{ax}"] = s.gyro[:, i].std()  # population std (ddof 0)
            ours[f"mag_mean_{ax}"] = s.mag[:, i].mean()
            ours[f"vicon_{ax}_mm"] = c.position_mm[:, i].mean()
        for i, comp in enumerate("wxyz"):
            ours[f"quat_{comp}"] = raw_quat[:, i].mean()
            ours[f"vicon_q{comp}"] = c.q_wb[:, i].mean()
        assert set(ours) == set(text.columns) - {"limb", "sensor_id"}
        for col, value in ours.items():
            printed = row[col]
            # half a unit of the last printed digit, plus float noise
            tol = 0.5 * 10.0 ** -_decimals(printed) + 1e-9
            assert abs(value - float(printed)) <= tol, (row["limb"], col, value, printed)
            checked += 1
    assert checked == 9 * 30


def test_ups1_onboard_quaternion_maps_gravity_up(ups1: Session) -> None:
    """R(q_ws)·acc is vertical up and R(q_ws)·mag points north and down (digest §1.3)."""
    for limb, s in ups1.imu.items():
        np.testing.assert_allclose(np.linalg.norm(s.q_ws_onboard, axis=1), 1.0, atol=1e-9)
        acc_w = rotate(s.q_ws_onboard, s.acc)
        cos_up = acc_w[:, 2] / np.linalg.norm(acc_w, axis=1)
        angle = np.degrees(np.arccos(np.clip(cos_up, -1, 1)))
        assert angle.max() < 10.0, limb
        assert acc_w[:, 2].mean() == pytest.approx(9.6, abs=0.25), limb
        mag_w = rotate(s.q_ws_onboard, s.mag).mean(axis=0)
        # onboard world: x = magnetic north, y = west, z = up; field (≈43, 0, ≈−70)
        assert mag_w[0] == pytest.approx(43.0, abs=2.0), limb
        assert abs(mag_w[1]) < 1.0, limb
        assert mag_w[2] == pytest.approx(-70.0, abs=3.0), limb
        inclination = np.degrees(np.arctan2(-mag_w[2], mag_w[0]))
        assert inclination == pytest.approx(58.0, abs=2.0), limb
        # the file's quaternion (world→sensor) is the inverse: it maps world up onto acc
        back = rotate(conjugate(s.q_ws_onboard), acc_w)
        np.testing.assert_allclose(back, s.acc, atol=1e-9)


def test_ups1_vicon_clusters_on_table_identity(ups1: Session) -> None:
    ys = []
    for name in BODY_CLUSTERS:
        c = ups1.cluster(name)
        assert c.valid.all(), name
        assert np.all(np.abs(c.q_wb[:, 0]) > 0.9999), name  # within ≈ 1.6° of identity
        assert np.all(np.abs(c.q_wb[:, 1:]) < 0.01), name
        assert 940.0 < c.position_mm[:, 2].mean() < 970.0, name  # table height
        ys.append(c.position_mm[:, 1].mean())
    # in a row along y from cam_imu (−302 mm) to Pelvis (+636 mm)
    assert ys[0] == pytest.approx(-302.37, abs=0.01)
    assert ys[-1] == pytest.approx(636.08, abs=0.01)
    assert max(ys) == ys[-1] and min(ys) == ys[0]


def test_ups1_extra_markers_tracked_only_in_first_row(ups1: Session) -> None:
    """Back_vic/Pelvis_vic: valid in row 0 only; later rows repeat the last value (stale)."""
    for name in ("Back_vic", "Pelvis_vic"):
        c = ups1.cluster(name)  # one valid row is enough to be usable
        assert np.flatnonzero(c.valid).tolist() == [0]
        np.testing.assert_array_equal(c.position_mm, np.broadcast_to(c.position_mm[0], (100, 3)))
        assert 530.0 < c.position_mm[0, 2] < 540.0


def test_ups1_host_time_is_2012_08_29_utc(ups1: Session) -> None:
    first = next(iter(ups1.imu.values())).host_time_us
    assert first.dtype == np.int64
    assert first[0] == 1346246157766688
    for s in ups1.imu.values():
        np.testing.assert_array_equal(s.host_time_us, first)  # same in every unit's row
    when = dt.datetime.fromtimestamp(first[0] / 1e6, tz=dt.UTC)
    assert when.date() == dt.date(2012, 8, 29)
    assert (when.hour, when.minute, when.second) == (13, 15, 57)
    steps = np.diff(first)
    assert np.all(steps > 0)
    assert np.median(steps) == pytest.approx(10_000, rel=0.05)  # 100 Hz host clock


def test_ups1_arrays_are_read_only(ups1: Session) -> None:
    s = ups1.imu["Trunk"]
    with pytest.raises(ValueError):
        s.acc[0, 0] = 0.0
    with pytest.raises(ValueError):
        ups1.vicon["Trunk"].position_mm[0, 0] = 0.0


# --------------------------------------------------------------------------------------------
# synthetic streams and sessions


def _stream(time: np.ndarray) -> ImuStream:
    n = time.size
    rows = np.arange(n, dtype=float)[:, None]
    return ImuStream(
        limb="L_upper_arm",
        sensor_id="TAHWRAG",
        time=time,
        acc=rows + np.array([0.1, 0.2, 9.8]),
        acc2=rows + np.array([0.0, 0.0, 9.8]),
        gyro=rows * 0.001 + np.zeros(3),
        mag=rows + np.array([40.0, 0.0, -70.0]),
        q_ws_onboard=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
        temperature=25.0 + rows[:, 0],
        hw_dropcount=np.arange(n),
        sw_dropcount=np.zeros(n, dtype=np.int64),
        host_time_us=1_000_000 + 10_000 * np.arange(n, dtype=np.int64),
    )


def test_with_drops_filled_repeats_previous_row() -> None:
    time = np.array([1.00, 1.01, 0.0, 0.0, 1.04, 0.0, 1.06])
    s = _stream(time)
    np.testing.assert_array_equal(s.dropped, [False, False, True, True, False, True, False])
    f = s.with_drops_filled()
    assert f is not s
    assert not f.dropped.any()
    np.testing.assert_allclose(f.time, [1.00, 1.01, 1.02, 1.03, 1.04, 1.05, 1.06], atol=1e-12)
    src = [0, 1, 1, 1, 4, 4, 6]  # the last good row of each row
    for name in ("acc", "acc2", "gyro", "mag", "temperature", "hw_dropcount", "host_time_us"):
        np.testing.assert_array_equal(getattr(f, name), getattr(s, name)[src], err_msg=name)
    assert f.limb == s.limb and f.sensor_id == s.sensor_id
    assert not f.acc.flags.writeable


def test_first_row_time_zero_is_not_a_drop() -> None:
    s = _stream(np.array([0.0, 0.01, 0.02]))
    assert not s.dropped.any()
    assert s.with_drops_filled() is s


def test_stream_select() -> None:
    s = _stream(np.array([1.00, 1.01, 1.02, 1.03]))
    part = s.select(slice(1, 3))
    assert part.n_samples == 2
    np.testing.assert_array_equal(part.time, [1.01, 1.02])
    np.testing.assert_array_equal(part.acc, s.acc[1:3])


def test_segment_of_session_with_seg(tmp_path: Path, ups1_q: dict, ups1: Session) -> None:
    q = {**ups1_q, "seg": {"N": np.arange(1, 11), "L_EF": np.arange(21, 51), "one": 100}}
    s = read_session(_write(tmp_path, "UpS_seg.mat", q))
    assert list(s.segments) == ["N", "L_EF", "one"]
    np.testing.assert_array_equal(s.segments["N"], np.arange(0, 10))  # 0-based
    run = s.segment("L_EF")
    assert run.n_samples == 30
    assert run.segments == {}
    assert list(run.imu) == list(ups1.imu) and list(run.vicon) == list(ups1.vicon)
    np.testing.assert_array_equal(run.imu["Trunk"].acc, ups1.imu["Trunk"].acc[20:50])
    np.testing.assert_array_equal(run.imu["Trunk"].time, ups1.imu["Trunk"].time[20:50])
    np.testing.assert_array_equal(
        run.vicon["L_lower_arm"].position_mm, ups1.vicon["L_lower_arm"].position_mm[20:50]
    )
    assert s.segment("one").n_samples == 1
    assert s.segment("one").imu["Pelvis"].time[0] == pytest.approx(23.9598)
    with pytest.raises(DataFormatError) as exc:
        s.segment("T")
    _assert_names(exc, s.path, "q.seg.T")
    assert "N, L_EF, one" in str(exc.value)


def test_segment_of_session_without_seg(ups1: Session) -> None:
    with pytest.raises(DataFormatError) as exc:
        ups1.segment("L_EF")
    _assert_names(exc, ups1.path, "q.seg.L_EF")
    assert "none" in str(exc.value)


def test_segment_indices_out_of_range(tmp_path: Path, ups1_q: dict) -> None:
    path = _write(tmp_path, "UpS_seg0.mat", {**ups1_q, "seg": {"N": np.arange(0, 10)}})
    with pytest.raises(DataFormatError) as exc:
        read_session(path)
    _assert_names(exc, path, "q.seg.N")
    assert "1..100" in str(exc.value)


# --------------------------------------------------------------------------------------------
# bad input: one test each; the message names the file and the field


def test_savemat_round_trip_is_identical(tmp_path: Path, ups1_q: dict, ups1_path: Path) -> None:
    """The rebuild used by the bad-input tests changes nothing when left unmodified."""
    path = _write(tmp_path, "UpS1_copy.mat", ups1_q)
    original, copy = load_mat(ups1_path), load_mat(path)

    def same(a: Any, b: Any, where: str) -> None:
        assert type(a) is type(b), where
        if isinstance(a, dict):
            assert list(a) == list(b), where
            for k in a:
                same(a[k], b[k], f"{where}.{k}")
        elif isinstance(a, np.ndarray):
            assert a.dtype == b.dtype and a.shape == b.shape, where
            np.testing.assert_array_equal(a, b, err_msg=where)
        else:
            assert a == b, where

    same(original, copy, "")
    s0, s1 = read_session(ups1_path), read_session(path)
    assert s1.labels == s0.labels
    for limb in s0.imu:
        for name in ("time", "acc", "gyro", "mag", "q_ws_onboard", "host_time_us"):
            np.testing.assert_array_equal(getattr(s1.imu[limb], name), getattr(s0.imu[limb], name))
    for obj in s0.vicon:
        np.testing.assert_array_equal(s1.vicon[obj].position_mm, s0.vicon[obj].position_mm)
        np.testing.assert_array_equal(s1.vicon[obj].valid, s0.vicon[obj].valid)


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "UpS10.mat"
    with pytest.raises(DataNotFoundError) as exc:
        read_session(path)
    assert str(path) in str(exc.value)
    assert "no such file" in str(exc.value)


def test_text_file_is_not_a_mat_file(tmp_path: Path) -> None:
    path = tmp_path / "UpS1.mat"
    path.write_text("sample,acc_x\n1,9.81\n")
    with pytest.raises(DataFormatError) as exc:
        read_session(path)
    _assert_names(exc, path, None)
    assert exc.value.field is None  # the file as a whole
    assert "not a MATLAB .mat file" in str(exc.value)


def test_truncated_mat_file(tmp_path: Path, ups1_path: Path) -> None:
    copy = tmp_path / "UpS1_full.mat"
    shutil.copyfile(ups1_path, copy)
    data = copy.read_bytes()
    path = tmp_path / "UpS1_half.mat"
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DataFormatError) as exc:
        read_session(path)
    _assert_names(exc, path, None)
    assert exc.value.field is None
    assert "truncated or corrupt" in str(exc.value)


def test_missing_q(tmp_path: Path) -> None:
    path = tmp_path / "noq.mat"
    scipy.io.savemat(path, {"x": np.eye(2)})
    with pytest.raises(DataFormatError) as exc:
        read_session(path)
    _assert_names(exc, path, "q")


def test_missing_q_imu(tmp_path: Path, ups1_q: dict) -> None:
    path = _write(tmp_path, "noimu.mat", {"vic": ups1_q["vic"]})
    with pytest.raises(DataFormatError) as exc:
        read_session(path)
    _assert_names(exc, path, "q.imu")


def test_missing_q_vic(tmp_path: Path, ups1_q: dict) -> None:
    path = _write(tmp_path, "novic.mat", {"imu": ups1_q["imu"]})
    with pytest.raises(DataFormatError) as exc:
        read_session(path)
    _assert_names(exc, path, "q.vic")


def test_limb_matrix_with_62_columns(tmp_path: Path, ups1_q: dict) -> None:
    q = _modified(ups1_q, "imu", "Trunk", ups1_q["imu"]["Trunk"][:, :62])
    path = _write(tmp_path, "cols62.mat", q)
    with pytest.raises(DataFormatError) as exc:
        read_session(path)
    _assert_names(exc, path, "q.imu.Trunk")
    assert "(n, 63)" in str(exc.value) and "(100, 62)" in str(exc.value)


def test_limb_matrix_with_nan_rows(tmp_path: Path, ups1_q: dict) -> None:
    a = ups1_q["imu"]["L_lower_arm"].copy()
    a[[3, 7], 5] = np.nan
    path = _write(tmp_path, "nanimu.mat", _modified(ups1_q, "imu", "L_lower_arm", a))
    with pytest.raises(DataFormatError) as exc:
        read_session(path)
    _assert_names(exc, path, "q.imu.L_lower_arm")
    assert "2 row(s)" in str(exc.value) and "3, 7" in str(exc.value)


def test_limb_named_but_missing(tmp_path: Path, ups1_q: dict) -> None:
    q = {k: dict(v) for k, v in ups1_q.items()}
    del q["imu"]["Pelvis"]
    path = _write(tmp_path, "nopelvis.mat", q)
    with pytest.raises(DataFormatError) as exc:
        read_session(path)
    _assert_names(exc, path, "q.imu.Pelvis")


def test_vicon_matrix_with_nan(tmp_path: Path, ups1_q: dict) -> None:
    a = ups1_q["vic"]["Pelvis"].copy()
    a[10, 2] = np.nan
    path = _write(tmp_path, "nanvic.mat", _modified(ups1_q, "vic", "Pelvis", a))
    with pytest.raises(DataFormatError) as exc:
        read_session(path)
    _assert_names(exc, path, "q.vic.Pelvis")
    assert "0-based rows 10" in str(exc.value)


def test_vicon_rows_disagree_with_imu(tmp_path: Path, ups1_q: dict) -> None:
    q = _modified(ups1_q, "vic", "Trunk", ups1_q["vic"]["Trunk"][:90])
    path = _write(tmp_path, "short.mat", q)
    with pytest.raises(DataFormatError) as exc:
        read_session(path)
    _assert_names(exc, path, "q.vic.Trunk")
    assert "90 rows" in str(exc.value)


def test_vicon_cluster_all_invalid(tmp_path: Path, ups1_q: dict) -> None:
    a = ups1_q["vic"]["Trunk"].copy()
    a[:, 0] = 0.0
    path = _write(tmp_path, "invalid.mat", _modified(ups1_q, "vic", "Trunk", a))
    s = read_session(path)  # reading is fine: the cluster is just never tracked
    assert not s.vicon["Trunk"].valid.any()
    with pytest.raises(DataFormatError) as exc:
        s.cluster("Trunk")
    _assert_names(exc, path, "q.vic.Trunk")
    assert "all 100 rows are invalid" in str(exc.value)
    assert s.cluster("Pelvis").valid.all()


def test_unknown_vicon_cluster(ups1: Session) -> None:
    with pytest.raises(DataFormatError) as exc:
        ups1.cluster("L_hand")
    _assert_names(exc, ups1.path, "q.vic.L_hand")
    assert "cam_imu" in str(exc.value)


def test_vicon_matrix_checks() -> None:
    good = np.tile([1.0, 10.0, 20.0, 30.0, 1.0, 0.0, 0.0, 0.0], (4, 1))
    c = vicon_cluster_from_matrix(good, name="X")
    assert c.name == "X" and c.valid.all()
    bad_flag = good.copy()
    bad_flag[1, 0] = 0.5
    with pytest.raises(DataFormatError, match="valid flag"):
        vicon_cluster_from_matrix(bad_flag, path="f.mat", field="q.vic.X")
    bad_quat = good.copy()
    bad_quat[2, 4] = 0.5
    with pytest.raises(DataFormatError, match="unit quaternions") as exc:
        vicon_cluster_from_matrix(bad_quat, path="f.mat", field="q.vic.X")
    assert exc.value.field == "q.vic.X"
    # invalid rows may hold zeros: their quaternion becomes the identity
    zeros = good.copy()
    zeros[3] = 0.0
    c = vicon_cluster_from_matrix(zeros)
    np.testing.assert_array_equal(c.valid, [True, True, True, False])
    np.testing.assert_array_equal(c.q_wb[3], [1.0, 0.0, 0.0, 0.0])


# --------------------------------------------------------------------------------------------
# MATLAB v7.3 (HDF5)


def _matlab_header(version: bytes = b"MATLAB 7.3 MAT-file") -> bytes:
    text = version + b", Platform: GLNXA64, Created on: Wed Aug 29 13:15:57 2012 HDF5 schema 1.00 ."
    return text.ljust(116, b" ") + b"\x00" * 8 + b"\x00\x02" + b"IM"


def _h5_write(f: h5py.File, group: h5py.Group, name: str, value: Any) -> None:
    """Write ``value`` the way MATLAB v7.3 does (transposed, with MATLAB_class attributes)."""
    if isinstance(value, dict):
        g = group.create_group(name)
        g.attrs["MATLAB_class"] = np.bytes_("struct")
        fields = np.empty(len(value), dtype=object)  # MATLAB records the field order
        for i, k in enumerate(value):
            fields[i] = np.array(list(k), dtype="S1")
        g.attrs.create("MATLAB_fields", fields, dtype=h5py.vlen_dtype(np.dtype("S1")))
        for k, v in value.items():
            _h5_write(f, g, k, v)
        return
    if isinstance(value, str):
        codes = np.array([ord(ch) for ch in value], dtype=np.uint16)[:, None]  # 1×n -> (n, 1)
        d = group.create_dataset(name, data=codes)
        d.attrs["MATLAB_class"] = np.bytes_("char")
        return
    value = np.asarray(value)
    if value.dtype == object:  # a cell array
        cells = np.atleast_2d(value) if value.ndim < 2 else value
        refs_group = f.require_group("#refs#")
        refs = np.empty(cells.shape[::-1], dtype=h5py.ref_dtype)
        for (i, j), item in np.ndenumerate(cells):
            key = f"c{len(refs_group)}"
            _h5_write(f, refs_group, key, item)
            refs[j, i] = refs_group[key].ref
        d = group.create_dataset(name, data=refs)
        d.attrs["MATLAB_class"] = np.bytes_("cell")
        return
    d = group.create_dataset(name, data=np.atleast_2d(value).T)
    d.attrs["MATLAB_class"] = np.bytes_("double")


def _write_v73(path: Path, variables: dict[str, Any]) -> Path:
    with h5py.File(path, "w", userblock_size=512) as f:
        for name, value in variables.items():
            _h5_write(f, f, name, value)
    with path.open("r+b") as fh:
        fh.write(_matlab_header())
    return path


def test_v73_session_reads_like_v5(tmp_path: Path, ups1_q: dict, ups1: Session) -> None:
    """A v7.3 (HDF5) UpS file written like MATLAB does gives the same session as the v5 one."""
    path = _write_v73(tmp_path / "UpS1_v73.mat", {"q": ups1_q})
    assert path.read_bytes()[:19] == b"MATLAB 7.3 MAT-file"
    tree = load_mat(path)
    assert list(tree["q"]["imu"]["limbs"]) == list(LIMB_IDS)
    assert tree["q"]["imu"]["R_Shoulder"].shape == (100, 63)  # MATLAB orientation restored
    s = read_session(path)
    assert list(s.imu) == list(ups1.imu) and list(s.vicon) == list(ups1.vicon)
    assert s.labels == ups1.labels
    for limb in ups1.imu:
        assert s.imu[limb].sensor_id == ups1.imu[limb].sensor_id
        for name in ("time", "acc", "gyro", "mag", "q_ws_onboard", "host_time_us"):
            np.testing.assert_array_equal(getattr(s.imu[limb], name), getattr(ups1.imu[limb], name))
    for obj in ups1.vicon:
        np.testing.assert_array_equal(s.vicon[obj].position_mm, ups1.vicon[obj].position_mm)
        np.testing.assert_array_equal(s.vicon[obj].q_wb, ups1.vicon[obj].q_wb)


def test_v73_and_v5_flatten_2d_cells_alike(tmp_path: Path) -> None:
    """A 2×3 cell comes back in MATLAB's (column-major) order from both readers."""
    cell = np.array([["a", "b", "c"], ["d", "e", "f"]], dtype=object)
    v5 = tmp_path / "cell_v5.mat"
    scipy.io.savemat(v5, {"c": cell})
    v73 = _write_v73(tmp_path / "cell_v73.mat", {"c": cell})
    assert load_mat(v5)["c"] == ["a", "d", "b", "e", "c", "f"]
    assert load_mat(v73)["c"] == load_mat(v5)["c"]


def test_v73_truncated(tmp_path: Path, ups1_q: dict) -> None:
    full = _write_v73(tmp_path / "full_v73.mat", {"q": ups1_q})
    data = full.read_bytes()
    path = tmp_path / "half_v73.mat"
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DataFormatError) as exc:
        load_mat(path)
    _assert_names(exc, path, None)
    assert "v7.3" in str(exc.value)
