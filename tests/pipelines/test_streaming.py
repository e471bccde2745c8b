"""A recording tracked in pieces (``imututorial track --stream``) equals the same recording
tracked whole: every output row bit for bit, the RMSE to rounding."""

from __future__ import annotations

import math
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import pytest

from imututorial import cli
from imututorial.errors import DataFormatError
from imututorial.io.chain import chain_from_dict
from imututorial.io.imu_stream import count_rows, read_imu_chunks
from imututorial.io.imu_table import read_imu_table, write_imu_table
from imututorial.pipelines.streaming import track_streamed
from imututorial.pipelines.tracking import (
    calibrate_chain,
    method_params,
    output_columns,
    track_chain,
)
from imututorial.rotations import quaternion as quat

N = 420  # rows: 1 s of rest, then turning
PIECE = 137  # rows per piece: the last piece shorter; the rest (100 rows) in the first


def _moving_units(path: Path) -> Path:
    """Two units at rest for 1 s, then turning about changing axes; noisy, with references."""
    t = np.arange(N) / 100
    rng = np.random.default_rng(7)
    dip = math.radians(60)
    m_w = 40 * np.array([0.0, math.cos(dip), -math.sin(dip)])
    units = {}
    for k, name in enumerate(("a", "b")):
        w = np.where(
            t[:, None] >= 1.0, np.column_stack([np.sin(t + k), np.cos(2 * t), 0.5 + 0 * t]), 0.0
        )
        q = quat.integrate_sequence(np.array([1.0, 0, 0, 0]), w, 0.01)
        g_s = quat.rotate(quat.conjugate(q), np.array([0.0, 0.0, 9.81]))
        m_s = quat.rotate(quat.conjugate(q), m_w)
        units[name] = {
            "acc": g_s + rng.normal(0, 0.02, (N, 3)),
            "gyro": w + rng.normal(0, 0.002, (N, 3)),
            "mag": m_s + rng.normal(0, 0.2, (N, 3)),
            "quat": q,
        }
    return write_imu_table(path, t, units)


CHAIN = {
    "segments": [
        {"name": "upper", "unit": "a", "length_m": 0.3,
         "placement": {"q_segment_sensor": [1, 0, 0, 0]}},
        {"name": "lower", "parent": "upper", "unit": "b", "length_m": 0.25,
         "placement": {"q_segment_sensor": [1, 0, 0, 0]}},
    ]
}  # fmt: skip


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    return _moving_units(tmp_path_factory.mktemp("stream") / "moving.h5")


def _whole(path: Path, method: str):
    table = read_imu_table(path)
    chain = chain_from_dict(CHAIN)
    res = track_chain(table, chain, calibrate_chain(table, chain), method)
    return res, output_columns(res)


@pytest.mark.parametrize("method", ["m1", "m2", "m3-pure", "m3-perfect", "m4", "m5"])
def test_streamed_equals_whole(recording: Path, tmp_path: Path, method: str) -> None:
    res, (orient, pos) = _whole(recording, method)
    out = tmp_path / "out"
    done = track_streamed(
        recording, chain_from_dict(CHAIN), method, method_params(method), out, chunk_rows=PIECE
    )
    assert done.n_samples == N
    assert sorted(p.name for p in out.iterdir()) == [
        "errors.csv",
        "imututorial-manifest.json",
        "track.h5",
    ]
    with h5py.File(out / "track.h5", "r") as fh:
        np.testing.assert_array_equal(fh["time"][()], res.time)
        assert list(fh["orientations"].attrs["columns"]) == list(orient)
        np.testing.assert_array_equal(
            fh["orientations"][()], np.column_stack(list(orient.values()))
        )
        assert list(fh["positions"].attrs["columns"]) == list(pos)
        np.testing.assert_array_equal(fh["positions"][()], np.column_stack(list(pos.values())))
        assert fh.attrs["method"] == method
    err = pd.read_csv(out / "errors.csv", comment="#").set_index("segment")
    for seg, e in res.rmse.items():
        assert err.loc[seg, "n_scored"] == e["n_scored"] == N
        for k in ("total_deg", "heading_deg", "inclination_deg"):
            assert err.loc[seg, k] == pytest.approx(e[k], rel=1e-9)


def test_pieces_of_a_csv_equal_the_whole_table(recording: Path, tmp_path: Path) -> None:
    whole = read_imu_table(recording)
    csv = tmp_path / "moving.csv"
    write_imu_table(
        csv, whole.time, {u: {"acc": s.acc, "gyro": s.gyro, "mag": s.mag, "quat": s.quat}
                          for u, s in whole.units.items()}
    )  # fmt: skip
    assert count_rows(csv) == count_rows(recording) == N
    for path in (recording, csv):
        whole = read_imu_table(path)
        pieces = list(read_imu_chunks(path, chunk_rows=PIECE))
        assert [p.n_samples for p in pieces] == [137, 137, 137, 9]
        # a one-row tail joins the piece before (a piece needs two rows for its time checks)
        assert [p.n_samples for p in read_imu_chunks(path, chunk_rows=N - 1)] == [N]
        assert all(p.dt == whole.dt for p in pieces)
        for u, s in whole.units.items():
            for ch in ("acc", "gyro", "mag", "quat"):
                got = np.concatenate([getattr(p.units[u], ch) for p in pieces])
                np.testing.assert_array_equal(got, getattr(s, ch), err_msg=f"{path.name} {u} {ch}")


def test_the_command_streams_on_request(recording: Path, tmp_path: Path, capsys) -> None:
    chain = tmp_path / "CHAIN.yaml"
    chain.write_text(
        "segments:\n  - name: upper\n    unit: a\n    length_m: 0.3\n"
        "  - name: lower\n    parent: upper\n    unit: b\n    length_m: 0.25\n",
        encoding="utf-8",
    )
    out = tmp_path / "out"
    argv = ["track", "--data", str(recording), "--chain", str(chain), "--out", str(out)]
    assert cli.main([*argv, "--stream"]) == 0
    printed = capsys.readouterr().out
    assert f"{N} samples at 100 Hz" in printed and "streamed" in printed
    assert "lower: RMSE total" in printed
    assert sorted(p.name for p in out.iterdir()) == [
        "errors.csv",
        "imututorial-manifest.json",
        "track.h5",
    ]
    whole = tmp_path / "whole"
    assert (
        cli.main(["track", "--data", str(recording), "--chain", str(chain), "--out", str(whole)])
        == 0
    )
    q = pd.read_csv(whole / "orientations.csv", comment="#")
    with h5py.File(out / "track.h5", "r") as fh:
        np.testing.assert_array_equal(fh["orientations"][()], q.drop(columns="time").to_numpy())


def test_a_bad_row_in_a_later_piece_is_named_by_its_file_row_and_nothing_is_written(
    recording: Path, tmp_path: Path
) -> None:
    whole = read_imu_table(recording)
    csv = tmp_path / "bad.csv"
    acc = np.array(whole.units["a"].acc)
    acc[350, 1] = np.nan  # in the third piece of 137 rows
    units = {u: {"acc": s.acc, "gyro": s.gyro, "mag": s.mag} for u, s in whole.units.items()}
    units["a"]["acc"] = acc
    write_imu_table(csv, whole.time, units)
    with pytest.raises(DataFormatError, match=r"a_acc_y.*row\(s\) 350; file line 353"):
        list(read_imu_chunks(csv, chunk_rows=PIECE))
    out = tmp_path / "out"
    with pytest.raises(DataFormatError, match=r"row\(s\) 350"):
        track_streamed(
            csv, chain_from_dict(CHAIN), "m1", method_params("m1"), out, chunk_rows=PIECE
        )
    assert not out.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".out")]
    # interpolated within its piece, the repair names the file's rows
    pieces = list(read_imu_chunks(csv, chunk_rows=PIECE, nan="interpolate"))
    rows = [r.rows for p in pieces for r in p.repairs if r.kind == "nan_interpolated"]
    assert rows == [(350,)]
