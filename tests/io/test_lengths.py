"""The subject's own body: segment lengths from the session (``lengths.csv``, ``--lengths``,
``reproduce(lengths_mm=...)``), the twin's tape-measured lengths, the oracle's true ones."""

from __future__ import annotations

import dataclasses
import json
import shutil
import types
import warnings
from pathlib import Path

import numpy as np
import pytest

from imututorial.cli import main
from imututorial.errors import ConfigurationError, DataFormatError, FallbackWarning
from imututorial.io import datasets
from imututorial.io.lengths import (
    AUTHORS_MM,
    LENGTHS_FILE,
    SegmentLengths,
    anthropometric_lengths,
    is_authors_recording,
    parse_lengths,
    read_lengths,
    write_lengths,
)
from imututorial.pipelines.reproduce import (
    ORACLE,
    load_dataset,
    reproduce,
    session_lengths,
    truth_errors,
    twin_dataset,
)
from imututorial.twin import MotionOptions, TwinConfig
from imututorial.twin.body import Anthropometry
from imututorial.twin.config import profile
from imututorial.twin.subject import draw_subject
from imututorial.twin.writer import measured_lengths


@pytest.fixture(scope="module")
def twin_dir(tmp_path_factory) -> Path:
    """A short realistic twin subject (one elbow-flexion run) written as files."""
    out = tmp_path_factory.mktemp("twin")
    motion = MotionOptions(runs=("L_EF",), slow=2, fast=1, npose_settle_s=1.0)
    twin_dataset(profile("realistic", seed=4, motion=motion), out)
    return out


# ------------------------------------------------------------------------------- the file
def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def test_lengths_file_is_read_by_side(tmp_path: Path):
    f = _write(
        tmp_path / LENGTHS_FILE,
        "# tape, 24 Dec\nside,segment,length_mm,note\nL,upper_arm,312,acromion\n"
        "L,forearm,251.5,\n\nR,forearm,249\nR,upper_arm,309\n",
    )
    got = read_lengths(f)
    assert got.by_side == {"L": (312.0, 251.5), "R": (309.0, 249.0)}
    assert got.source == str(f)
    both = read_lengths(_write(tmp_path / "b.csv", "side,segment,length_mm\nboth,upper_arm,"
                               "300\nboth,forearm,240\n"))  # fmt: skip
    assert both.of("L") == both.of("R") == (300.0, 240.0)
    # what write_lengths writes, read_lengths reads back
    back = read_lengths(write_lengths(tmp_path / "w.csv", got))
    assert back.by_side == got.by_side


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("side,segment\nL,upper_arm\n", r"missing column\(s\) \['length_mm'\]"),
        ("side,segment,length_mm\nX,upper_arm,300\n", r"line 2: side.*'X': expected L, R or both"),
        ("side,segment,length_mm\nL,hand,80\n", r"line 2: segment.*expected upper_arm or forearm"),
        ("side,segment,length_mm\nL,upper_arm,0.31\nL,forearm,0.25\n", r"line 2: length_mm.*150"),
        ("side,segment,length_mm\nL,upper_arm,abc\n", r"'abc': expected a length in mm"),
        ("side,segment,length_mm\nL,upper_arm,300\nL,forearm,250\nboth,forearm,250\n", "twice"),
        ("side,segment,length_mm\nL,upper_arm,300\n", "side L has upper_arm but no forearm"),
        ("side,segment,length_mm\n", "no lengths"),
    ],
)
def test_a_bad_lengths_file_is_one_clear_error(tmp_path: Path, text: str, match: str):
    f = _write(tmp_path / LENGTHS_FILE, text)
    with pytest.raises(DataFormatError, match=match) as info:
        read_lengths(f)
    assert str(f) in str(info.value) and "\n" not in str(info.value)


def test_lengths_option_parsing():
    assert parse_lengths("312,251") == (312.0, 251.0)
    assert parse_lengths(" 300.5 , 240 ") == (300.5, 240.0)
    for bad, match in [
        ("300", "expected two lengths in mm"),
        ("300,250,10", "expected two lengths in mm"),
        ("300,", "expected two lengths in mm"),
        ("0.3,0.25", r"upper arm length '0\.3': expected a length in mm within 150-500"),
        ("300,600", r"forearm length '600'"),
        ("300,x", r"forearm length 'x'"),
        ("-300,250", "upper arm length"),
    ]:
        with pytest.raises(ConfigurationError, match=match):
            parse_lengths(bad)


def test_cli_lengths_option_errors_are_one_line(tmp_path: Path, capsys):
    rc = main(["reproduce", "--data", str(tmp_path), "--lengths", "30,25"])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("imututorial: error: --lengths '30,25'")


# -------------------------------------------------------------------- the lengths are used
def test_the_lengths_file_reaches_the_calibration(twin_dir: Path, tmp_path: Path):
    data = tmp_path / "data"
    shutil.copytree(twin_dir, data)
    _write(data / LENGTHS_FILE, "side,segment,length_mm\nL,upper_arm,333\nL,forearm,244\n")
    ds = load_dataset(data)
    assert ds.lengths.of("L") == (333.0, 244.0)
    res = reproduce(ds, ["m3-pure"], ["L_EF"], preset="paper", progress=False)
    cal = res.calibrations["L_EF"]
    assert (cal.upper_arm_length_mm, cal.forearm_length_mm) == (333.0, 244.0)
    assert res.lengths["L"] == (333.0, 244.0, LENGTHS_FILE)
    # the method's arm has these lengths (method 3 puts the elbow at la from the shoulder)
    elbow = res.trajectories[("m3-pure", "L_EF")].elbow_mm
    assert np.linalg.norm(elbow, axis=1) == pytest.approx(333.0, abs=1e-6)
    # given lengths win over the file
    res2 = reproduce(ds, ["m3-pure"], ["L_EF"], preset="paper", progress=False,
                     lengths_mm=(301.0, 255.0))  # fmt: skip
    cal2 = res2.calibrations["L_EF"]
    assert (cal2.upper_arm_length_mm, cal2.forearm_length_mm) == (301.0, 255.0)
    assert res2.lengths["L"][2] == "given"
    with pytest.raises(ConfigurationError, match=r"lengths_mm.*upper arm length 3000"):
        reproduce(ds, ["m3-pure"], ["L_EF"], progress=False, lengths_mm=(3000, 250))


def test_cli_lengths_option_reaches_the_calibration(twin_dir: Path, tmp_path: Path, capsys):
    rc = main(
        ["reproduce", "--data", str(twin_dir), "--runs", "L_EF", "--methods", "m3-pure",
         "--lengths", "318,247", "--out", str(tmp_path / "out"), "--no-progress"]
    )  # fmt: skip
    assert rc == 0
    out = capsys.readouterr().out
    assert "segment lengths L: upper arm 318 mm, forearm 247 mm (given)" in out


def test_without_lengths_the_fallback_warns_and_the_authors_files_get_theirs(
    twin_dir: Path, tmp_path: Path, monkeypatch
):
    ds = dataclasses.replace(load_dataset(twin_dir), kind="real", truth=None, lengths=None)
    ua, fa = anthropometric_lengths()
    assert (round(ua), round(fa)) == (314, 247)  # Winter's 0.186 H, 0.146 H of 1.69 m
    with pytest.warns(FallbackWarning, match=r"no segment lengths of side L.*assumed 314/247 mm"):
        assert session_lengths(ds, "L")[0] == (ua, fa)
    # a file called UpS10.mat is not the authors' recording: the content decides
    fake = tmp_path / "UpS10.mat"
    shutil.copy(twin_dir / "TwinS10.mat", fake)
    assert not is_authors_recording(fake)
    # ... and the authors' content under another name is (registry hash set to this file's)
    other = tmp_path / "renamed.mat"
    shutil.copy(fake, other)
    sha = datasets.git_blob_sha1(other)
    entry = dataclasses.replace(datasets.FILES["UpS10.mat"], git_sha1=sha)
    monkeypatch.setitem(datasets.FILES, "UpS10.mat", entry)  # the one registry every part reads
    assert is_authors_recording(other) and is_authors_recording(fake)
    authors = dataclasses.replace(ds, analysis=dataclasses.replace(ds.analysis, path=other))
    with warnings.catch_warnings():
        warnings.simplefilter("error", FallbackWarning)
        (la, lf), source = session_lengths(authors, "L")
    assert (la, lf) == AUTHORS_MM == (280.0, 265.0) and "authors'" in source


# ------------------------------------------------------------------------------- the twin
def _fake_session(config: TwinConfig):
    """What measured_lengths reads of a twin session: the subject's truth and the attrs."""
    truth = draw_subject(config).truth()
    attrs = {
        "seed": str(config.seed),
        "config": json.dumps(dataclasses.asdict(config), default=str),
    }
    return types.SimpleNamespace(name="TwinS10", truth=truth, attrs=attrs)


def test_twin_lengths_are_the_truth_with_a_tape_error():
    errors = []
    for seed in range(20):
        s = _fake_session(profile("realistic", seed=seed))
        true = (
            1000 * float(s.truth["subject/upper_arm_m"]),
            1000 * float(s.truth["subject/forearm_m"]),
        )
        got = measured_lengths(s)
        assert got == measured_lengths(s)  # reproducible from the seed
        for side in ("L", "R"):
            e = np.subtract(got.of(side), true)
            assert np.all(np.abs(e) <= 10.0 + 0.05)  # uniform ±10 mm, to 0.1 mm
            errors += list(e)
            assert got.of(side) != AUTHORS_MM
    errors = np.asarray(errors)
    # a drawn error, not a constant: spread over the ±10 mm (uniform: sd 5.8 mm)
    assert 3.0 < errors.std() < 8.0 and np.abs(errors).max() > 7.0
    # noise-free: the tape is exact; the option sets the error
    nf = _fake_session(TwinConfig.noise_free(seed=3))
    assert measured_lengths(nf).of("L") == (280.0, 265.0)
    wide = profile("realistic", seed=3)
    wide = wide.replace(subject=dataclasses.replace(wide.subject, tape_error_mm=30.0))
    narrow = measured_lengths(_fake_session(profile("realistic", seed=3)))
    d_wide = np.subtract(measured_lengths(_fake_session(wide)).of("L"), narrow.of("L"))
    assert np.abs(d_wide).max() > 0.5  # the same draw, scaled
    with pytest.raises(ConfigurationError, match="tape_error_mm"):
        dataclasses.replace(wide.subject, tape_error_mm=-1.0)


def test_twin_files_and_memory_carry_the_same_measured_lengths(twin_dir: Path):
    from imututorial.pipelines.population import memory_dataset

    ds = load_dataset(twin_dir)
    true = (
        1000 * float(ds.truth["subject/upper_arm_m"]),
        1000 * float(ds.truth["subject/forearm_m"]),
    )
    assert (twin_dir / LENGTHS_FILE).is_file()
    la, lf = ds.lengths.of("L")
    assert abs(la - true[0]) <= 10.05 and abs(lf - true[1]) <= 10.05
    assert (la, lf) != pytest.approx(true, abs=0.05)  # measured, not the truth
    assert (la, lf) != AUTHORS_MM
    motion = MotionOptions(runs=("L_EF",), slow=2, fast=1, npose_settle_s=1.0)
    mem = memory_dataset(profile("realistic", seed=4, motion=motion))
    assert mem.lengths.by_side == ds.lengths.by_side
    assert isinstance(mem.lengths, SegmentLengths)


def test_oracle_gets_the_true_lengths(twin_dir: Path):
    ds = load_dataset(twin_dir)
    true = (
        1000 * float(ds.truth["subject/upper_arm_m"]),
        1000 * float(ds.truth["subject/forearm_m"]),
    )
    res = reproduce(ds, ["m3-pure", "m4"], ["L_EF"], preset=ORACLE, progress=False)
    assert res.oracle_lengths["L"] == pytest.approx(true, abs=1e-6)
    # method 4 ran the oracle: its arm has the true lengths; method 3 (paper) the tape's
    m4 = res.trajectories[("m4", "L_EF")]
    assert np.linalg.norm(m4.elbow_mm, axis=1) == pytest.approx(true[0], abs=1e-3)
    assert np.linalg.norm(m4.wrist_mm - m4.elbow_mm, axis=1) == pytest.approx(true[1], abs=1e-3)
    m3 = res.trajectories[("m3-pure", "L_EF")]
    assert np.linalg.norm(m3.elbow_mm, axis=1) == pytest.approx(ds.lengths.of("L")[0], abs=1e-6)
    # the calibration kept is the session's (tape) one
    assert res.calibrations["L_EF"].upper_arm_length_mm == ds.lengths.of("L")[0]


def test_own_lengths_beat_the_authors_on_a_long_armed_subject():
    """A subject with long arms (upper arm 340 mm, forearm 280 mm, inside the realistic
    population's range): the wrist against the true wrist is closer with the subject's
    tape-measured lengths (346.5/275.6 mm) than with the authors' 280/265 mm. Measured (L_SF,
    E against the true wrist): method 3-pure 51.9 vs 75.0 mm, method 5 12.8 vs 39.0 mm.
    (Against the Vicon, whose "wrist" is the forearm unit's cluster near 0.92 of the forearm,
    method 4 is the exception: 35.2 vs 25.6 mm.)"""
    cfg = TwinConfig(
        seed=5,
        anthropometry=Anthropometry(upper_arm=0.34, forearm=0.28),
        motion=MotionOptions(runs=("L_SF",), slow=2, fast=1),
    )
    ds = twin_dataset(cfg)
    e = {}
    for key, lm in (("own", None), ("authors", AUTHORS_MM)):
        res = reproduce(ds, ["m3-pure", "m5"], ["L_SF"], preset="paper", progress=False,
                        lengths_mm=lm)  # fmt: skip
        t = truth_errors(res)
        e[key] = dict(zip(t.method, t.E_mm, strict=True))
    assert e["own"]["3-pure"] < e["authors"]["3-pure"] - 12.0
    assert e["own"]["5"] < e["authors"]["5"] - 15.0
