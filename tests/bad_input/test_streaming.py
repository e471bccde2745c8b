"""Bad input to a streamed ``imututorial track`` (``--stream``): one line, exit 2, the output
folder not made, no other file changed."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.bad_input.harness import Snapshot, run_cli

HEADER = "time,ua_acc_x,ua_acc_y,ua_acc_z,ua_gyro_x,ua_gyro_y,ua_gyro_z"
CHAIN = "segments:\n  - name: upper\n    unit: ua\n    length_m: 0.30\n"


def _files(tmp_path: Path, rows: list[str]) -> tuple[Path, Path]:
    data = tmp_path / "rec.csv"
    data.write_text("\n".join([HEADER, *rows]) + "\n", encoding="utf-8")
    chain = tmp_path / "CHAIN.yaml"
    chain.write_text(CHAIN, encoding="utf-8")
    return data, chain


def _still(n: int) -> list[str]:
    return [f"{i / 100:.2f},0.0,0.0,9.81,0.0,0.0,0.0" for i in range(n)]


def _run(tmp_path: Path, data: Path, chain: Path, *extra: str):
    out = tmp_path / "out"
    snap = Snapshot(tmp_path, exclude=[out])
    argv = ["track", "--data", str(data), "--chain", str(chain), "--out", str(out), "--stream"]
    result = run_cli([*argv, *extra], cwd=tmp_path)
    snap.assert_unchanged()
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out.")]  # no half folder
    return result


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (["--resample"], ["--resample", "whole recording"]),
        (["--hinge-placement"], ["--hinge-placement", "whole recording"]),
        (["--mag-offset", "fit"], ["--mag-offset fit", "whole recording"]),
    ],
)
def test_options_that_need_the_whole_recording(tmp_path, extra, words) -> None:
    data, chain = _files(tmp_path, _still(300))
    _run(tmp_path, data, chain, *extra).assert_error(contains=words)


def test_a_repeated_time_names_the_file_and_row(tmp_path) -> None:
    rows = _still(300)
    rows.insert(200, rows[199])  # a logger repeat
    data, chain = _files(tmp_path, rows)
    _run(tmp_path, data, chain).assert_error(contains=["rec.csv", "time", "row(s) 200", "whole"])


def test_a_nan_names_the_file_column_and_row(tmp_path) -> None:
    rows = _still(300)
    rows[250] = rows[250].replace("9.81", "nan")
    data, chain = _files(tmp_path, rows)
    _run(tmp_path, data, chain).assert_error(contains=["rec.csv", "ua_acc_z", "row(s) 250"])


def test_a_gap_in_time_names_the_file(tmp_path) -> None:
    rows = _still(300)[:150] + [r.replace(r.split(",")[0], f"{float(r.split(',')[0]) + 1:.2f}", 1)
                                for r in _still(300)[150:]]  # fmt: skip
    data, chain = _files(tmp_path, rows)
    _run(tmp_path, data, chain).assert_error(contains=["rec.csv", "time", "gap"])
