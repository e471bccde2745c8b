"""Output folders: a user's file is never taken, an earlier run's outputs only with --force, and
an interruption or a full disk leaves the previous outputs as they were, with nothing beside."""

from __future__ import annotations

import errno
import json
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from imututorial.io.outputs import MANIFEST_NAME, OutputFolder, read_manifest
from tests.bad_input.harness import Snapshot, run_cli
from tests.bad_input.test_args import WRITERS, _command
from tests.conftest import ROOT


def _earlier_outputs(out: Path) -> None:
    with OutputFolder(out) as folder:
        folder.write_text("table1.csv", "a,b\n1,2\n")


def _tree(folder: Path) -> list[str]:
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*"))


@pytest.mark.parametrize("command", WRITERS)
def test_earlier_outputs_need_force(tmp_path: Path, command: str) -> None:
    argv = _command(command, tmp_path)
    _earlier_outputs(tmp_path / "run")
    snap = Snapshot(tmp_path)
    result = run_cli([*argv, "--out", "run"], cwd=tmp_path)
    result.assert_error(contains=["--out", "run", "earlier run", "--force"])
    assert "force=True" not in result.err and "overwrite=True" not in result.err
    snap.assert_unchanged()


@pytest.mark.parametrize("force", [False, True], ids=["plain", "force"])
@pytest.mark.parametrize("command", WRITERS)
def test_a_user_file_in_out_stops_the_command(tmp_path: Path, command: str, force: bool) -> None:
    argv = _command(command, tmp_path)
    _earlier_outputs(tmp_path / "run")
    (tmp_path / "run" / "important.txt").write_text("mine\n", encoding="utf-8")
    snap = Snapshot(tmp_path)
    result = run_cli([*argv, "--out", "run", *(["--force"] if force else [])], cwd=tmp_path)
    result.assert_error(contains=["run/important.txt", "not written by imututorial"])
    assert result.out == ""
    snap.assert_unchanged()


def test_track_out_dot_force_keeps_the_users_files(tmp_path: Path) -> None:
    argv = _command("track", tmp_path)
    (tmp_path / "important.txt").write_text("mine\n", encoding="utf-8")
    snap = Snapshot(tmp_path)
    result = run_cli([*argv, "--out", ".", "--force"], cwd=tmp_path)
    result.assert_error(contains=["CHAIN.yaml", "not written by imututorial", "and 2 more"])
    snap.assert_unchanged()
    assert _tree(tmp_path) == ["CHAIN.yaml", "important.txt", "mine.csv"]


def test_an_edited_output_is_the_users(tmp_path: Path) -> None:
    argv = _command("paper-tables", tmp_path)
    _earlier_outputs(tmp_path / "run")
    (tmp_path / "run" / "table1.csv").write_text("my notes\n", encoding="utf-8")
    snap = Snapshot(tmp_path)
    result = run_cli([*argv, "--out", "run", "--force"], cwd=tmp_path)
    result.assert_error(contains=["run/table1.csv", "changed since imututorial wrote it"])
    snap.assert_unchanged()


def test_a_folder_inside_out_is_the_users(tmp_path: Path) -> None:
    _earlier_outputs(tmp_path / "run")
    (tmp_path / "run" / "notes").mkdir()
    with pytest.raises(Exception, match="notes: not written by imututorial"):
        with OutputFolder(tmp_path / "run", force=True):
            raise AssertionError("not reached: refused on entering")


def test_manifest_lists_what_was_written_and_force_replaces_only_that(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with OutputFolder(out) as folder:
        folder.write_text("a.csv", "1\n")
        folder.write_bytes("b.png", b"\x89PNG")
    assert folder.written == [out / "a.csv", out / "b.png"]
    listed = read_manifest(out)
    assert listed["a.csv"]["size"] == 2 and set(listed) == {"a.csv", "b.png"}
    assert json.loads((out / MANIFEST_NAME).read_text())["written_by"].startswith("imututorial")
    with OutputFolder(out, force=True) as folder:
        folder.write_text("a.csv", "2\n")
    assert _tree(out) == ["a.csv", MANIFEST_NAME]  # b.png was ours and is not in the new set
    assert (out / "a.csv").read_text() == "2\n" and set(read_manifest(out)) == {"a.csv"}
    assert _tree(tmp_path) == ["run", *(f"run/{n}" for n in _tree(out))]  # nothing beside


def test_an_empty_existing_folder_takes_the_outputs(tmp_path: Path) -> None:
    (tmp_path / "run").mkdir()
    with OutputFolder(tmp_path / "run") as folder:
        folder.write_text("a.csv", "1\n")
    assert _tree(tmp_path / "run") == ["a.csv", MANIFEST_NAME]


def _fail_midway(monkeypatch, exc: BaseException) -> None:
    """The second file written through OutputFolder fails half-way with ``exc``."""
    original = OutputFolder.write_bytes
    calls = []

    def write_bytes(self, name: str, data: bytes):
        calls.append(name)
        if len(calls) == 2:
            self.file(name).write_bytes(data[: len(data) // 2])
            raise exc
        return original(self, name, data)

    monkeypatch.setattr(OutputFolder, "write_bytes", write_bytes)


@pytest.mark.parametrize(
    "fault",
    [OSError(errno.ENOSPC, "No space left on device"), KeyboardInterrupt()],
    ids=["enospc", "ctrl-c"],
)
def test_a_fault_mid_write_leaves_the_previous_outputs(tmp_path: Path, monkeypatch, fault) -> None:
    out = tmp_path / "run"
    with OutputFolder(out) as folder:
        folder.write_text("a.csv", "old a\n")
        folder.write_text("b.csv", "old b\n")
    before = {p: p.read_bytes() for p in out.iterdir()}
    _fail_midway(monkeypatch, fault)
    with pytest.raises(type(fault)) as caught:
        with OutputFolder(out, force=True) as folder:
            folder.write_text("a.csv", "new a\n")
            folder.write_text("b.csv", "new b\n" * 1000)
    assert {p: p.read_bytes() for p in out.iterdir()} == before
    assert _tree(tmp_path) == ["run", *(f"run/{n}" for n in _tree(out))]  # no staging folder
    if isinstance(fault, OSError):
        assert caught.value.errno == errno.ENOSPC and caught.value.filename == str(out)


@pytest.mark.parametrize(
    ("fault", "code", "text"),
    [
        (OSError(errno.ENOSPC, "No space left on device"), 1, "No space left on device"),
        (KeyboardInterrupt(), 130, "interrupted"),
    ],
    ids=["enospc", "ctrl-c"],
)
def test_track_fault_mid_write_keeps_the_earlier_run(
    tmp_path: Path, monkeypatch, fault, code: int, text: str
) -> None:
    """A real run, then a second one whose recording (the last file) fails half-way."""
    argv = [*_command("track", tmp_path), "--out", "run"]
    assert run_cli(argv, cwd=tmp_path).code == 0
    before = {p.name: p.read_bytes() for p in (tmp_path / "run").iterdir()}
    snap = Snapshot(tmp_path)

    import imututorial.viz.rerun as rerun_module

    def save_chain_recording(path, *args, **kwargs):
        Path(path).write_bytes(b"half a recording")
        raise fault

    monkeypatch.setattr(rerun_module, "save_chain_recording", save_chain_recording)
    result = run_cli([*argv, "--force", "--set", "tau=4"], cwd=tmp_path)
    assert result.code == code, result.err
    lines = [line for line in result.err_lines if not line.startswith("imututorial: warning:")]
    assert len(lines) == 1 and text in lines[0] and "Traceback" not in result.err
    if code == 1:
        assert lines[0].startswith("imututorial: error: run: ") and "as they were" in lines[0]
    snap.assert_unchanged()
    assert {p.name: p.read_bytes() for p in (tmp_path / "run").iterdir()} == before


FULL_DISK = textwrap.dedent(
    """
    import errno, sys
    from pathlib import Path
    from imututorial.io.outputs import OutputFolder

    disk = Path(sys.argv[1])
    out = disk / "run"
    with OutputFolder(out) as folder:
        folder.write_text("a.csv", "old\\n")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    try:
        with OutputFolder(out, force=True) as folder:
            folder.write_text("a.csv", "new\\n")
            folder.write_bytes("big.bin", bytes(1 << 20))  # more than the disk holds
    except OSError as exc:
        assert exc.errno == errno.ENOSPC, exc
    else:
        raise SystemExit("no full disk")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in disk.iterdir()) == ["run"], list(disk.iterdir())
    print("ok")
    """
)


def test_a_real_full_disk_leaves_the_previous_outputs(tmp_path: Path) -> None:
    """On a 256-KiB tmpfs in a mount namespace of its own (needs unshare and mount)."""
    if shutil.which("unshare") is None or shutil.which("mount") is None:
        pytest.skip("no unshare/mount: cannot make a small disk here")
    disk = tmp_path / "disk"
    disk.mkdir()
    script = tmp_path / "full_disk.py"
    script.write_text(FULL_DISK, encoding="utf-8")
    shell = 'mount -t tmpfs -o size=256k tmpfs "$1" || exit 77; exec "$2" "$3" "$1"'
    for how in (["unshare", "-m"], ["unshare", "-rm"]):
        proc = subprocess.run(
            [*how, "sh", "-c", shell, "sh", str(disk), sys.executable, str(script)],
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
            env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin:/usr/sbin:/sbin"},
        )
        if proc.returncode != 77 and "unshare:" not in proc.stderr:
            break  # the script ran on the small disk
    else:
        pytest.skip(f"mounting a small tmpfs is not allowed here: {proc.stderr.strip()[:200]}")
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr
    assert list(disk.iterdir()) == []  # the tmpfs went with its namespace
