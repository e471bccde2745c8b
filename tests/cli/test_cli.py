"""Tests of the command line (imututorial.cli), run in-process except for ``python -m``."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from imututorial.cli import build_parser, main
from imututorial.io.files import shown_path
from tests.conftest import ROOT

REPO = ROOT


def _one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("imututorial: error: "), err
    assert "Traceback" not in err
    return lines[0]


def test_paper_tables(results_path: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "tables"
    assert main(["paper-tables", "--results", str(results_path), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    text = captured.out
    assert captured.err == ""
    assert f"Regenerated from the authors' stored results: {shown_path(results_path)}" in text
    assert "Table 1 (whole trial)" in text and "Table 2 (cycles 1-9)" in text
    assert "36 of 40 cells round to the paper's printed value" in text
    assert "4 more agree only if the paper truncated" in text
    assert "75.72" in text and "89.26" in text and "136.89" in text
    assert sorted(p.name for p in out.iterdir()) == [
        "imututorial-manifest.json",
        "table1.csv",
        "table1.md",
        "table2.csv",
        "table2.md",
    ]
    t1 = pd.read_csv(out / "table1.csv", dtype={"method": str})
    assert t1["E_mm"].round(4).tolist() == [75.7188, 89.2565]


def test_paper_tables_improper_mode(results_path: Path, tmp_path: Path, capsys) -> None:
    rc = main(
        [
            "paper-tables",
            "--results",
            str(results_path),
            "--out",
            str(tmp_path),
            "--mode",
            "improper",
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "alignment mode 'improper'" in text
    assert "94.49" in text and "82.26" in text
    assert "36 of 40 cells round" not in text  # the reflection does not reproduce the paper


def test_paper_tables_summary_counts_truncated_cells_only(
    results_path: Path, tmp_path: Path, capsys
) -> None:
    rc = main(
        [
            "paper-tables",
            "--results",
            str(results_path),
            "--out",
            str(tmp_path),
            "--mode",
            "improper",
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "0 of 40 cells round" in text  # every cell differs under the reflection
    assert "0 more agree only if the paper truncated" in text
    assert "40 differ" in text


def test_paper_tables_text_file_as_results(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "results.mat"
    bad.write_text("not a MATLAB file\n")
    rc = main(["paper-tables", "--results", str(bad), "--out", str(tmp_path / "out")])
    assert rc == 2
    captured = capsys.readouterr()
    line = _one_error_line(captured.err)
    assert str(bad) in line and "not a MATLAB .mat file" in line
    assert not (tmp_path / "out").exists()


def test_paper_tables_missing_results(tmp_path: Path, capsys) -> None:
    missing = tmp_path / "model_res_290715_1314.mat"
    rc = main(["paper-tables", "--results", str(missing), "--out", str(tmp_path / "out")])
    assert rc == 2
    line = _one_error_line(capsys.readouterr().err)
    assert str(missing) in line and "no such file" in line


def test_fetch_from_empty_dir(tmp_path: Path, capsys) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    cache = tmp_path / "cache"
    rc = main(["fetch", "--from-dir", str(empty), "--cache", str(cache), "UpS10.mat"])
    assert rc == 2
    captured = capsys.readouterr()
    line = _one_error_line(captured.err)
    assert "UpS10.mat is not in" in line and str(empty) in line
    assert not cache.exists() or not any(cache.iterdir())  # nothing imported


def test_fetch_from_missing_dir(tmp_path: Path, capsys) -> None:
    rc = main(["fetch", "--from-dir", str(tmp_path / "nope"), "--cache", str(tmp_path / "c")])
    assert rc == 2
    line = _one_error_line(capsys.readouterr().err)
    assert "no such directory" in line


def test_view_missing_file(tmp_path: Path, capsys) -> None:
    missing = tmp_path / "run.rrd"
    assert main(["view", str(missing)]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert str(missing) in line


def test_view_not_a_recording(tmp_path: Path, capsys) -> None:
    other = tmp_path / "notes.txt"
    other.write_text("x")
    assert main(["view", str(other)]) == 2
    assert ".rrd" in _one_error_line(capsys.readouterr().err)


def test_usage_error_exits_2(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["paper-tables", "--mode", "sideways"])
    assert exc.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


def test_python_m_help() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "imututorial", "--help"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("usage: imututorial")
    for command in ("paper-tables", "fetch", "view"):
        assert command in proc.stdout


@pytest.mark.parametrize("inside", [False, True])
def test_twin_out_existing_file(tmp_path: Path, capsys, inside: bool) -> None:
    existing = tmp_path / "notes.txt"
    existing.write_text("keep me\n")
    out = existing / "twin" if inside else existing
    assert main(["twin", "--out", str(out), "--runs", "L_EF"]) == 2
    captured = capsys.readouterr()
    line = _one_error_line(captured.err)
    assert str(out) in line and "is a file" in line
    assert "folder" in line and captured.out == ""
    assert existing.read_text() == "keep me\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


# Options several subcommands share; imututorial.cli._args defines each once (add_selection_args,
# add_study_seed, add_no_progress, add_output_args). --out is shared by name only: its
# default is each command's own output folder.
SHARED_OPTIONS = {
    "methods": ("reproduce", "evaluate", "budget"),
    "runs": ("reproduce", "evaluate", "budget"),
    "seed": ("evaluate", "budget"),
    "no_progress": ("fetch", "reproduce", "evaluate", "budget"),
}
REQUIRED_ARGS = {"reproduce": ["--data", "sessions"]}


def _parse(command: str, *extra: str) -> dict:
    return vars(build_parser().parse_args([command, *REQUIRED_ARGS.get(command, []), *extra]))


def test_shared_options_parse_to_the_same_defaults() -> None:
    commands = sorted({c for cs in SHARED_OPTIONS.values() for c in cs})
    parsed = {c: _parse(c) for c in commands}
    for dest, cs in SHARED_OPTIONS.items():
        values = {c: parsed[c][dest] for c in cs}
        assert len(set(values.values())) == 1, (dest, values)
    assert parsed["budget"]["methods"] is None and parsed["budget"]["runs"] is None
    assert parsed["evaluate"]["seed"] == 0 and parsed["fetch"]["no_progress"] is False
    given = ("--methods", "m1,m4", "--runs", "L_SF", "--no-progress")
    values = {
        c: {d: _parse(c, *given)[d] for d in ("methods", "runs", "no_progress")}
        for c in SHARED_OPTIONS["methods"]
    }
    assert all(
        v == {"methods": "m1,m4", "runs": "L_SF", "no_progress": True} for v in values.values()
    ), values
    assert _parse("evaluate", "--seed", "7")["seed"] == _parse("budget", "--seed", "7")["seed"] == 7
    outs = {c: parsed[c]["out"] for c in ("reproduce", "evaluate", "budget")}
    assert outs == {
        "reproduce": "_build/reproduce",
        "evaluate": "_build/population",
        "budget": "_build/budget",
    }


def test_shared_options_have_one_definition() -> None:
    """Same option strings, help, type, default and action class in every subcommand."""
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for dest, commands in SHARED_OPTIONS.items():
        shapes = set()
        for command in commands:
            action = next(a for a in sub.choices[command]._actions if a.dest == dest)
            shapes.add(
                (
                    type(action),
                    tuple(action.option_strings),
                    action.help,
                    action.type,
                    action.default,
                    action.metavar,
                    action.choices,
                )
            )
        assert len(shapes) == 1, (dest, shapes)
