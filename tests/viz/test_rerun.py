"""Session recordings for the rerun viewer, read back with rerun's own reader (headless)."""

from __future__ import annotations

import dataclasses
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from imututorial import cli
from imututorial.cli import view as view_command
from imututorial.conventions import MM_PER_M, xyzw_from_wxyz
from imututorial.errors import ConfigurationError, DataFormatError
from imututorial.io.recording import Session, read_session
from imututorial.twin import TwinConfig, read_truth, simulate_all, write_sessions
from imututorial.viz.rerun import save_session_recording
from tests.conftest import ROOT

SHARED_DATA = ROOT.parent / "shared" / "data"
LIMBS = (
    "R_Shoulder",
    "Pelvis",
    "R_lower_arm",
    "L_upper_arm",
    "Trunk",
    "cam_imu",
    "R_upper_arm",
    "L_lower_arm",
    "L_Shoulder",
)
SKELETON = ("L_arm", "R_arm", "shoulders", "trunk")


@pytest.fixture(autouse=True)
def _no_viewer(monkeypatch):
    """Fail loudly if anything tries to start a viewer."""

    def refuse(*args, **kwargs):
        raise AssertionError(f"a viewer would have been started: {args}")

    monkeypatch.setattr(view_command.subprocess, "call", refuse)


@pytest.fixture(scope="module")
def twin_dir(tmp_path_factory) -> Path:
    cfg = TwinConfig.noise_free()
    cfg = cfg.replace(motion=dataclasses.replace(cfg.motion, runs=("L_EF",)))
    out = tmp_path_factory.mktemp("twin")
    write_sessions(simulate_all(cfg), out)
    return out


@pytest.fixture(scope="module")
def twin_mat(twin_dir) -> Path:
    return twin_dir / "TwinS10.mat"


@pytest.fixture(scope="module")
def twin_session(twin_mat) -> Session:
    return read_session(twin_mat)


@pytest.fixture(scope="module")
def twin_truth(twin_mat) -> dict:
    return read_truth(twin_mat.with_name("TwinS10_truth.h5"))


def _read(path: Path) -> dict[str, list]:
    """Entity path (without the leading '/') -> record batches of its chunks."""
    out: dict[str, list] = defaultdict(list)
    for chunk in RrdReader(str(path)).stream().to_chunks():
        batch = chunk.to_record_batch()
        assert batch.num_rows == chunk.num_rows
        out[chunk.entity_path.lstrip("/")].append(batch)
    return dict(out)


def _column(entities: dict[str, list], entity: str, component: str):
    """(time in s, values) of one component of one entity, over all its chunks."""
    times, values = [], []
    for batch in entities[entity]:
        if component in batch.schema.names:
            col = batch.column("time").to_numpy(zero_copy_only=False)
            times.append(col / np.timedelta64(1, "s"))
            values += batch.column(component).to_pylist()
    assert times, f"{entity} has no {component}"
    return np.concatenate(times), values


def _check_layout(entities: dict[str, list], session: Session, *, truth: bool) -> None:
    for name in session.vicon:
        assert f"world/vicon/{name}" in entities
    for limb in LIMBS:
        for channel in ("acc", "gyro", "mag"):
            assert f"imu/{limb}/{channel}" in entities
        if truth:
            assert f"world/units/{limb}" in entities
    for name in SKELETON:
        assert (f"world/skeleton/{name}" in entities) == truth


def test_cli_save_twin_session(twin_mat, twin_session, tmp_path, capsys) -> None:
    out = tmp_path / "twin.rrd"
    assert cli.main(["view", str(twin_mat), "--save", str(out)]) == 0
    assert "ground truth" in capsys.readouterr().out
    assert out.is_file() and not list(tmp_path.glob(".*.tmp"))
    entities = _read(out)
    _check_layout(entities, twin_session, truth=True)
    n = twin_session.n_samples
    t, acc = _column(entities, "imu/L_lower_arm/acc", "Scalars:scalars")
    assert t.size == n
    assert t.min() == 0.0
    assert t.max() == pytest.approx((n - 1) / twin_session.sample_rate, abs=1e-6)
    assert np.allclose(np.array(acc), twin_session.imu["L_lower_arm"].acc)
    t_skel, strips = _column(entities, "world/skeleton/L_arm", "LineStrips3D:strips")
    duration = (n - 1) / twin_session.sample_rate
    assert t_skel.size <= duration * 25 + 1
    assert t_skel.max() > duration - 0.05
    assert np.array(strips[0][0]).shape == (3, 3)  # shoulder, elbow, wrist


def test_cli_segment_rows(twin_mat, twin_session, tmp_path) -> None:
    out = tmp_path / "ef.rrd"
    assert cli.main(["view", str(twin_mat), "--save", str(out), "--segment", "L_EF"]) == 0
    entities = _read(out)
    m = len(twin_session.segments["L_EF"])
    assert m < twin_session.n_samples
    for limb in LIMBS:
        t, _ = _column(entities, f"imu/{limb}/gyro", "Scalars:scalars")
        assert t.size == m
    assert t.min() == 0.0 and t.max() == pytest.approx((m - 1) / 100.0, abs=1e-6)
    t, _ = _column(entities, "world/vicon/L_lower_arm", "Transform3D:translation")
    assert t.size == m


def test_poses_are_metres_and_xyzw(twin_session, twin_truth, tmp_path) -> None:
    out = save_session_recording(
        tmp_path / "direct.rrd", twin_session, truth=twin_truth, segment="L_EF", max_rate_hz=10
    )
    entities = _read(out)
    rows = twin_session.segments["L_EF"]
    cluster = twin_session.vicon["L_lower_arm"]
    _, translation = _column(entities, "world/vicon/L_lower_arm", "Transform3D:translation")
    _, quaternion = _column(entities, "world/vicon/L_lower_arm", "Transform3D:quaternion")
    assert np.allclose(np.array(translation)[:, 0], cluster.position_mm[rows] / MM_PER_M, atol=1e-5)
    assert np.allclose(np.array(quaternion)[:, 0], xyzw_from_wxyz(cluster.q_wb[rows]), atol=1e-6)
    _, unit_pos = _column(entities, "world/units/L_lower_arm", "Transform3D:translation")
    truth_pos = twin_truth["units/L_lower_arm/position_m"][rows]
    assert np.allclose(np.array(unit_pos)[:, 0], truth_pos, atol=1e-5)
    t_skel, strips = _column(entities, "world/skeleton/L_arm", "LineStrips3D:strips")
    assert np.allclose(np.diff(t_skel), 0.1)  # decimated to 10 Hz
    wrist = np.array([s[0][2] for s in strips])
    assert np.allclose(wrist, twin_truth["points/L_wrist_m"][rows][::10], atol=1e-5)


def test_invalid_vicon_rows_are_cleared(twin_session, tmp_path) -> None:
    c = twin_session.vicon["L_upper_arm"]
    valid = c.valid.copy()
    valid[100:300] = False
    vicon = dict(twin_session.vicon)
    vicon["L_upper_arm"] = dataclasses.replace(c, valid=valid)
    session = dataclasses.replace(twin_session, vicon=vicon)
    entities = _read(save_session_recording(tmp_path / "gaps.rrd", session))
    t, _ = _column(entities, "world/vicon/L_upper_arm", "Transform3D:translation")
    assert t.size == valid.sum()
    # the point and the axes change where the validity changes: at rows 0, 100 and 300
    t, points = _column(entities, "world/vicon/L_upper_arm", "Points3D:positions")
    assert np.allclose(t, [0.0, 1.0, 3.0])
    assert [len(p) for p in points] == [1, 0, 1]
    _, axes = _column(entities, "world/vicon/L_upper_arm", "TransformAxes3D:axis_length")
    assert [a[0] > 0 for a in axes] == [True, False, True]


def test_bad_arguments(twin_session, twin_truth, twin_dir, tmp_path, capsys) -> None:
    with pytest.raises(ConfigurationError, match="max_rate_hz"):
        save_session_recording(tmp_path / "x.rrd", twin_session, max_rate_hz=0)
    calibration_truth = read_truth(twin_dir / "TwinS4_truth.h5")
    with pytest.raises(ConfigurationError, match="not this session's truth"):
        save_session_recording(tmp_path / "x.rrd", twin_session, truth=calibration_truth)
    with pytest.raises(DataFormatError, match="no such segment"):
        save_session_recording(tmp_path / "x.rrd", twin_session, truth=twin_truth, segment="N")
    assert not list(tmp_path.iterdir())
    mat = str(twin_dir / "TwinS10.mat")
    assert cli.main(["view", mat, "--save", str(tmp_path / "x.rrd"), "--segment", "R_SF"]) == 2
    assert cli.main(["view", mat, "--save", str(tmp_path / "x.txt")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2 and all(line.startswith("imututorial: error: ") for line in lines)


def test_view_bad_input(tmp_path, capsys) -> None:
    missing = tmp_path / "nope.mat"
    assert cli.main(["view", str(missing)]) == 2
    assert "no such file" in capsys.readouterr().err
    text = tmp_path / "notes.txt"
    text.write_text("x")
    assert cli.main(["view", str(text)]) == 2
    err = capsys.readouterr().err
    assert ".rrd" in err and ".mat" in err and len(err.strip().splitlines()) == 1
    not_mat = tmp_path / "fake.mat"
    not_mat.write_text("not a mat file")
    assert cli.main(["view", str(not_mat), "--save", str(tmp_path / "x.rrd")]) == 2
    assert not (tmp_path / "x.rrd").exists()


def test_view_without_save_opens_a_temporary_recording(twin_mat, monkeypatch) -> None:
    seen = []

    def fake_call(cmd):
        seen.append(cmd)
        assert Path(cmd[-1]).is_file()  # the recording exists while the viewer runs
        return 0

    monkeypatch.setattr(view_command.subprocess, "call", fake_call)
    assert cli.main(["view", str(twin_mat), "--segment", "L_EF", "--web"]) == 0
    (cmd,) = seen
    assert cmd[1:4] == ["--serve-web", "--bind", "127.0.0.1"]
    assert cmd[-1].endswith("TwinS10-L_EF.rrd")
    assert not Path(cmd[-1]).exists()  # removed after the viewer exits


def test_real_session_without_truth(tmp_path) -> None:
    mat = SHARED_DATA / "UpS1.mat"
    if not mat.is_file():
        pytest.skip(f"the real recording UpS1.mat is not in {SHARED_DATA}")
    out = tmp_path / "ups1.rrd"
    assert cli.main(["view", str(mat), "--save", str(out)]) == 0
    session = read_session(mat)
    entities = _read(out)
    _check_layout(entities, session, truth=False)
    t, _ = _column(entities, "imu/L_lower_arm/acc", "Scalars:scalars")
    assert t.size == session.n_samples - int(session.imu["L_lower_arm"].dropped.sum())
    # real data: the unit frames are drawn at the Vicon clusters mounted on them
    for limb in LIMBS:
        assert f"world/units/{limb}" in entities
    t, _ = _column(entities, "world/vicon/Back_vic", "Transform3D:translation")
    assert t.size == session.vicon["Back_vic"].valid.sum()


def test_session_recording_opens_on_the_skeleton_beside_the_signals(
    twin_session, twin_truth, tmp_path
) -> None:
    """The blueprint: the 3-D world (skeleton, units, Vicon clusters) beside one tab per IMU
    channel, restricted to the limbs of the segment's side, with the 3-D view framed."""
    out = save_session_recording(
        tmp_path / "bp.rrd", twin_session, truth=twin_truth, segment="L_EF"
    )
    reader = RrdReader(str(out))
    (blueprint,) = reader.blueprints()
    views, contents, entities = {}, [], set()
    for chunk in reader.stream(store=blueprint).to_chunks():
        entities.add(chunk.entity_path)
        for row in chunk.to_record_batch().to_pylist():
            if "ViewBlueprint:class_identifier" in row:
                views[row["ViewBlueprint:display_name"][0]] = (
                    row["ViewBlueprint:class_identifier"][0],
                    row["ViewBlueprint:space_origin"][0],
                )
            for key, value in row.items():
                if key.endswith(":query") and value:
                    contents.extend(value)
    assert views == {
        "skeleton, units and Vicon clusters": ("3D", "world"),
        "acc (m/s²)": ("TimeSeries", "imu"),
        "gyro (rad/s)": ("TimeSeries", "imu"),
        "mag (a.u.)": ("TimeSeries", "imu"),
    }
    assert any(e.endswith("/EyeControls3D") for e in entities)
    shown = " ".join(contents)
    assert "imu/L_lower_arm/gyro" in shown and "imu/R_lower_arm" not in shown
