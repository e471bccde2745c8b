"""`imututorial reproduce` end to end on a twin data set, and its errors."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pandas as pd
import pytest

from imututorial.cli import main
from imututorial.errors import ConfigurationError, DataNotFoundError
from imututorial.reproduce import load_dataset, protocol_for, reproduce


@pytest.fixture(scope="module")
def twin_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("twin")
    rc = main(["twin", "--out", str(out), "--seed", "2", "--runs", "L_EF,L_SF,L_SA"])
    assert rc == 0
    return out


def test_cli_reproduce_writes_tables_and_figures(twin_dir: Path, tmp_path: Path, capsys):
    out = tmp_path / "out"
    rc = main(
        [
            "reproduce",
            "--data",
            str(twin_dir),
            "--methods",
            "m3-pure,m3-perfect",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "Table 1" in text and "Table 2" in text and "twin data set" in text
    for name in (
        "table1.csv",
        "table1.md",
        "table2.csv",
        "table2.md",
        "figure7_error_over_time.png",
        "figure8_cycles.png",
    ):
        assert (out / name).stat().st_size > 0, name
    t1 = pd.read_csv(out / "table1.csv", dtype={"method": str})
    assert set(t1["method"]) == {"3-pure", "3-perfect"}
    assert set(t1["trial"]) == {"EFE", "SFE", "SAA"}
    # beside the paper's published values
    assert t1.loc[(t1.method == "3-pure") & (t1.trial == "EFE"), "E_paper"].item() == 45.7
    t2 = pd.read_csv(out / "table2.csv", dtype={"method": str})
    assert sorted(t2["cycle"].unique()) == list(range(1, 10))


def test_twin_protocol_uses_its_rest_moments(twin_dir: Path):
    ds = load_dataset(twin_dir)
    p = protocol_for(ds, "L_EF")
    assert p.npidxs is not None and len(p.npidxs) == 11  # start, 9 repetitions, end
    assert p.compidxs == (50, ds.analysis.segments["L_EF"].size)


def test_missing_data_set(tmp_path: Path, capsys):
    with pytest.raises(DataNotFoundError, match=r"TwinS10\.mat"):
        load_dataset(tmp_path)
    assert main(["reproduce", "--data", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("imututorial: error:") and "imututorial twin" in err


def test_missing_run_and_missing_pose(twin_dir: Path):
    ds = load_dataset(twin_dir)
    with pytest.raises(ConfigurationError, match="R_EF"):
        reproduce(ds, ["m3-pure"], ["R_EF"], progress=False)
    broken = dataclasses.replace(ds, calibration=ds.analysis)  # a session without seg.N/T
    with pytest.raises(ConfigurationError, match=r"q\.seg\.N"):
        reproduce(broken, ["m3-pure"], ["L_EF"], progress=False)
    with pytest.raises(ConfigurationError, match="unknown method"):
        reproduce(ds, ["m9"], ["L_EF"], progress=False)


def test_arm_frames_sit_on_the_true_arm(twin_dir: Path):
    """The units' true frames and the Vicon clusters, relative to the true shoulder, lie on
    the reference arm of aligned_arms (the cluster rides on its unit)."""
    import numpy as np

    from imututorial.reproduce import aligned_arms, arm_frames

    result = reproduce(load_dataset(twin_dir), ["m3-pure"], ["L_EF"], progress=False)
    _, (elbow, wrist) = aligned_arms(result, "L_EF")
    frames = arm_frames(result, "L_EF")
    assert {"units/L_upper_arm", "units/L_lower_arm", "vicon/L_upper_arm"} <= set(frames)
    assert not [k for k in frames if "/R_" in k]
    n = elbow.shape[0]
    for name, (pos, q, valid) in frames.items():
        assert pos.shape == (n, 3) and q.shape == (n, 4) and valid.shape == (n,), name
    upper = frames["units/L_upper_arm"][0]
    fore = frames["units/L_lower_arm"][0]

    # The upper-arm unit lies near the shoulder-elbow segment, the forearm unit near the
    # elbow-wrist segment (within 10 cm: units sit on the skin, off the bone line).
    def off_segment(p, a, b):
        ab = b - a
        s = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
        return np.linalg.norm(p - (a + s[:, None] * ab), axis=1)

    assert off_segment(upper, np.zeros_like(elbow), elbow).max() < 100.0
    assert off_segment(fore, elbow, wrist).max() < 100.0
    cluster, _, valid = frames["vicon/L_lower_arm"]
    assert np.linalg.norm(cluster[valid] - fore[valid], axis=1).max() < 100.0
