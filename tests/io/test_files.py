"""imututorial.io.files: atomic writes with the user's umask, paths as chapters print them."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from imututorial.io.files import (
    atomic_write_bytes,
    atomic_write_text,
    current_umask,
    shown_path,
    temp_file_beside,
)


@pytest.fixture
def umask():
    """Set the process umask for one test and restore it afterwards."""
    old = os.umask(0o022)
    os.umask(old)

    def set_mask(mask: int) -> None:
        os.umask(mask)

    yield set_mask
    os.umask(old)


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.mark.parametrize(("mask", "mode"), [(0o022, 0o644), (0o027, 0o640), (0o002, 0o664)])
def test_atomic_write_gets_the_users_umask(tmp_path: Path, umask, mask: int, mode: int) -> None:
    umask(mask)
    assert current_umask() == mask
    path = atomic_write_text(tmp_path / "table.csv", "a,b\n1,2\n")
    assert _mode(path) == mode and path.read_text() == "a,b\n1,2\n"
    # replacing a file keeps the rule (the new file's mode, not 0600)
    atomic_write_bytes(path, b"x")
    assert _mode(path) == mode and path.read_bytes() == b"x"
    assert [p.name for p in tmp_path.iterdir()] == ["table.csv"]  # no temporary file left


def test_temp_file_beside(tmp_path: Path, umask) -> None:
    umask(0o077)
    fd, tmp = temp_file_beside(tmp_path / "out.mat", suffix=".part")
    os.close(fd)
    assert tmp.parent == tmp_path and tmp.name.startswith(".out.mat.") and tmp.suffix == ".part"
    assert _mode(tmp) == 0o600  # umask 077: the user only, as any new file of theirs


def test_shown_path_relative_only_inside_the_working_folder(tmp_path: Path, monkeypatch) -> None:
    work = tmp_path / "work"
    (work / "data").mkdir(parents=True)
    monkeypatch.chdir(work)
    assert shown_path(work / "data" / "UpS1.mat") == "data/UpS1.mat"
    assert shown_path("data/UpS1.mat") == "data/UpS1.mat"
    assert shown_path(work) == "."
    # outside the working folder: absolute, wherever the folders are
    assert shown_path(tmp_path / "shared" / "x.csv") == (tmp_path / "shared" / "x.csv").as_posix()
    assert shown_path("/etc/hosts") == "/etc/hosts"
    # the same rule from any start, and the shown form always names the same file
    for start in (work, work / "data", tmp_path, Path("/")):
        for target in (work / "data" / "UpS1.mat", tmp_path / "elsewhere" / "f.csv"):
            shown = shown_path(target, start=start)
            assert ".." not in Path(shown).parts
            assert (start / shown).resolve() == target.resolve()
    with pytest.raises(ValueError, match="up must be"):
        shown_path(work, up=-1)


def test_shown_path_relative_to_the_book(tmp_path: Path, monkeypatch) -> None:
    book = tmp_path / "repo" / "book"
    book.mkdir(parents=True)
    shared = tmp_path / "shared" / "data" / "model_res.mat"
    assert shown_path(shared.parent, start=book, up=2) == "../../shared/data"
    assert shown_path(tmp_path / "repo" / "data", start=book, up=2) == "../data"
    monkeypatch.chdir(book)
    assert shown_path(book / "_generated" / "x.rrd", up=2) == "_generated/x.rrd"
    # more than two folders up: absolute
    far = book / "a" / "b" / "c"
    far.mkdir(parents=True)
    assert shown_path(tmp_path / "repo", start=far, up=2) == (tmp_path / "repo").as_posix()
