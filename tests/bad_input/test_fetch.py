"""``fetch --from-dir`` imports every good file and names every bad one; ``fetch --check`` looks
where ``--cache`` says."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import pytest

from imututorial.io.datasets import RemoteFile, import_from_dir
from tests.bad_input.harness import Snapshot, run_cli


@pytest.fixture(autouse=True)
def _no_reference_folders(monkeypatch) -> None:
    """Only the folders a case names: no ``../shared`` found behind its back."""
    monkeypatch.setenv("IMUTUTORIAL_REFERENCE_DATA", "")
    monkeypatch.delenv("IMUTUTORIAL_DATA", raising=False)


def _remote(name: str, data: bytes) -> RemoteFile:
    sha1 = hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest()
    return RemoteFile(name=name, path=f"data/{name}", git_sha1=sha1, size=len(data), role="session")


def test_import_keeps_going_past_a_bad_file(tmp_path: Path) -> None:
    registry = {
        "a.bin": _remote("a.bin", b"first"),
        "b.bin": _remote("b.bin", b"second"),
        "c.bin": _remote("c.bin", b"third"),
    }
    source = tmp_path / "mine"
    source.mkdir()
    (source / "a.bin").write_bytes(b"first")
    (source / "b.bin").write_bytes(b"corrupt")
    (source / "c.bin").write_bytes(b"third")
    report = import_from_dir(source, cache=tmp_path / "cache", files=registry, strict=False)
    assert sorted(report) == ["a.bin", "c.bin"] and list(report.rejected) == ["b.bin"]
    assert "b.bin" in report.rejected["b.bin"] and "does not match" in report.rejected["b.bin"]
    assert (tmp_path / "cache" / "c.bin").read_bytes() == b"third"
    assert not (tmp_path / "cache" / "b.bin").exists()
    with pytest.raises(Exception, match=r"b\.bin"):  # the default stays all or nothing
        import_from_dir(source, cache=tmp_path / "other", files=registry)
    assert not (tmp_path / "other").exists() or not any((tmp_path / "other").iterdir())


def test_from_dir_imports_the_good_and_names_the_bad(tmp_path: Path, ups1_path: Path) -> None:
    source = tmp_path / "mine"
    source.mkdir()
    shutil.copyfile(ups1_path, source / "UpS1.mat")
    (source / "UpS4.mat").write_bytes(b"not a recording")
    (source / "UpS10.mat").write_bytes(b"not one either")
    snap = Snapshot(tmp_path, exclude=[tmp_path / "cache"])
    result = run_cli(["fetch", "--from-dir", "mine", "--cache", "cache"], cwd=tmp_path)
    assert result.code == 2 and "Traceback" not in result.err
    errors = result.err_lines
    assert len(errors) == 2, result.err
    assert all(e.startswith("imututorial: error: ") and "not imported" in e for e in errors)
    assert any("UpS4.mat" in e for e in errors) and any("UpS10.mat" in e for e in errors)
    assert "UpS1.mat: imported, verified" in result.out
    assert (tmp_path / "cache" / "UpS1.mat").read_bytes() == ups1_path.read_bytes()
    assert not (tmp_path / "cache" / "UpS4.mat").exists()
    snap.assert_unchanged()


@pytest.mark.parametrize(
    ("setup", "contains"),
    [
        ("empty", ["--from-dir", "the folder is empty"]),
        ("unrelated", ["--from-dir", "no file of the 'recordings' data set", "UpS1.mat"]),
        ("missing", ["mine", "no such directory"]),
    ],
)
def test_from_dir_with_nothing_to_import_says_so(tmp_path: Path, setup: str, contains) -> None:
    if setup != "missing":
        (tmp_path / "mine").mkdir()
    if setup == "unrelated":
        (tmp_path / "mine" / "notes.txt").write_text("x", encoding="utf-8")
    snap = Snapshot(tmp_path)
    result = run_cli(["fetch", "--from-dir", "mine", "--cache", "cache"], cwd=tmp_path)
    result.assert_error(contains=contains, code=2)
    snap.assert_unchanged()
    assert not (tmp_path / "cache").exists() or not any((tmp_path / "cache").rglob("*"))


def test_check_looks_in_the_cache_given(tmp_path: Path) -> None:
    (tmp_path / "elsewhere").mkdir()
    snap = Snapshot(tmp_path)
    result = run_cli(["fetch", "--check", "--cache", "elsewhere"], cwd=tmp_path)
    assert result.code == 1 and "Traceback" not in result.err
    missing = [line for line in result.out.splitlines() if line.startswith("MISSING")]
    assert missing and all("elsewhere" in line for line in missing), result.out
    snap.assert_unchanged()


def test_check_finds_what_the_cache_given_holds(tmp_path: Path, ups1_path: Path) -> None:
    cache = tmp_path / "elsewhere"
    cache.mkdir()
    shutil.copyfile(ups1_path, cache / "UpS1.mat")
    result = run_cli(["fetch", "--check", "--cache", "elsewhere"], cwd=tmp_path)
    found = [line for line in result.out.splitlines() if line.startswith("found")]
    assert any("elsewhere/UpS1.mat" in line for line in found), result.out
