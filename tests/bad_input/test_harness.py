"""The battery's harness itself: one error line is caught, a changed file is named."""

from __future__ import annotations

from pathlib import Path

from tests.bad_input.harness import Snapshot, run_cli


def test_unknown_command_is_a_usage_error(tmp_path: Path) -> None:
    result = run_cli(["no-such-command"], cwd=tmp_path)
    assert result.code == 2


def test_snapshot_names_a_changed_file(tmp_path: Path) -> None:
    (tmp_path / "keep.txt").write_text("mine")
    (tmp_path / "out").mkdir()
    snap = Snapshot(tmp_path, exclude=[tmp_path / "out"])
    (tmp_path / "out" / "ours.csv").write_text("x")
    assert snap.changed() == []
    (tmp_path / "keep.txt").write_text("changed")
    assert snap.changed() == ["keep.txt"]
