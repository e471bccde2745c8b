"""imututorial.io_utils: atomic writes with the user's umask, paths as chapters print them."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from imututorial.io_utils import (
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


def test_shown_path_relative_to_the_book(tmp_path: Path, monkeypatch) -> None:
    book = tmp_path / "repo" / "book"
    book.mkdir(parents=True)
    shared = tmp_path / "shared" / "data" / "model_res.mat"
    assert shown_path(shared.parent, start=book) == "../../shared/data"
    assert shown_path(tmp_path / "repo" / "data" / "recordings", start=book) == "../data/recordings"
    monkeypatch.chdir(book)
    assert shown_path(book / "_generated" / "x.rrd") == "_generated/x.rrd"
    # far away from the book: under the home folder as ~/..., else absolute
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    far = book / "a" / "b" / "c"
    far.mkdir(parents=True)
    cache = tmp_path / "home" / ".cache" / "imututorial"
    assert shown_path(cache, start=far) == "~/.cache/imututorial"
    assert shown_path("/etc/hosts", start=far) == "/etc/hosts"


def test_figure_png_gives_the_image_and_closes_the_figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from imututorial.io_utils import figure_png

    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    data = figure_png(fig, dpi=50)
    assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 100
    assert not plt.fignum_exists(fig.number)
