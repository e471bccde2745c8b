"""rerun's web viewer for the book: extraction from the rerun binary, the offline patch, the
embedding helper and the blueprints sent with the recordings (no browser here: see
test_browser.py)."""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from imututorial.booktools import pages as book_pages
from imututorial.booktools import viewer as book_viewer
from imututorial.errors import ConfigurationError, DataNotFoundError
from imututorial.viz.rerun import save_arm_recording, viewer


@pytest.fixture(scope="module")
def extracted(tmp_path_factory):
    """The viewer taken from the binary once, with the server process recorded."""
    started: list[subprocess.Popen] = []
    real_popen = subprocess.Popen

    class Recording(real_popen):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            started.append(self)

    mp = pytest.MonkeyPatch()
    mp.setattr(book_viewer.subprocess, "Popen", Recording)
    try:
        cache = tmp_path_factory.mktemp("viewer-cache")
        folder = book_viewer.extract_viewer(cache)
    finally:
        mp.undo()
    return cache, folder, started


def test_extraction_takes_every_file_and_stops_the_server(extracted):
    cache, folder, started = extracted
    assert folder == cache / f"rerun-{book_viewer.rerun_version()}"
    for name in book_viewer.VIEWER_FILES:
        assert (folder / name).stat().st_size > 0, name
    assert (folder / "re_viewer_bg.wasm").read_bytes()[:4] == b"\0asm"
    assert (folder / "re_viewer_bg.wasm").stat().st_size > 1_000_000
    assert len(started) == 1
    proc = started[0]
    assert proc.args[0] == str(book_viewer.rerun_binary())
    assert "--serve-web" in proc.args and "127.0.0.1" in proc.args
    assert proc.poll() is not None, "the rerun server is still running"
    with pytest.raises(ProcessLookupError):
        os.killpg(proc.pid, 0)  # nothing left of its process group (no child either)
    assert not [p for p in cache.iterdir() if p.name.startswith(".")], "temporary folder left"


def test_index_html_is_offline(extracted):
    _, folder, _ = extracted
    html = (folder / "index.html").read_text()
    assert "fonts.googleapis.com" not in html and "fonts.gstatic.com" not in html
    assert "fifteen-thirtyeight" not in html
    csp = re.search(r'<meta http-equiv="Content-Security-Policy" content="([^"]+)"', html)
    assert csp, "no Content-Security-Policy"
    policy = dict(d.strip().split(" ", 1) for d in csp.group(1).split(";"))
    assert policy["connect-src"].split() == ["'self'", "blob:", "data:"]
    assert policy["default-src"] == "'self'"
    # The CSP comes before any script; the fetch guard before the viewer's script.
    assert html.index("Content-Security-Policy") < html.index("<script")
    assert html.index("window.fetch = function") < html.index('src="re_viewer.js"')
    assert "check_for_updates_on_startup: false," in html
    assert not re.findall(r'<(?:link|script|img)\b[^>]*\b(?:href|src)="(?:https?:)?//', html)


def test_second_extraction_uses_the_cache(extracted, monkeypatch):
    cache, folder, _ = extracted

    def refuse(*args, **kwargs):
        raise AssertionError("the cache was not used")

    monkeypatch.setattr(book_viewer, "_serve_and_download", refuse)
    assert book_viewer.extract_viewer(cache) == folder


def test_a_damaged_cache_is_extracted_again(extracted, tmp_path):
    _, folder, _ = extracted
    copy = tmp_path / folder.name
    copy.mkdir()
    for p in folder.iterdir():
        (copy / p.name).write_bytes(p.read_bytes())
    (copy / "re_viewer.js").write_text("truncated")
    assert book_viewer.extract_viewer(tmp_path) == copy
    assert (copy / "re_viewer.js").read_bytes() == (folder / "re_viewer.js").read_bytes()
    (copy / "COMPLETE.json").unlink()  # an interrupted copy: no stamp
    assert book_viewer.extract_viewer(tmp_path) == copy
    assert (copy / "COMPLETE.json").is_file()


def test_patch_fails_loudly_on_an_unexpected_index_html():
    with pytest.raises(book_viewer.ViewerExtractionError, match="Google Fonts"):
        book_viewer.patch_index_html("<html><head>\n</head></html>")


def test_a_failing_server_fails_loudly(tmp_path, monkeypatch):
    fake = tmp_path / "rerun"
    fake.write_text("#!/bin/sh\necho 'no web viewer in this build' >&2\nexit 3\n")
    fake.chmod(0o755)
    monkeypatch.setattr(book_viewer, "rerun_binary", lambda: fake)
    with pytest.raises(book_viewer.ViewerExtractionError, match="exited with 3"):
        book_viewer.extract_viewer(tmp_path / "cache", timeout=10)
    assert not list((tmp_path / "cache").iterdir())


def test_duplicate_scripts_are_dropped():
    from sphinx.builders.html._assets import _JavaScript

    scripts = [
        _JavaScript("_static/a.js"),
        _JavaScript(None, body="const X = 1;"),
        _JavaScript("", body="const X = 1;"),
        _JavaScript("_static/a.js"),
        _JavaScript(None, body="const Y = 2;"),
    ]
    kept = book_pages.dedupe_scripts(scripts)
    assert [(s.filename, s.attributes) for s in kept] == [
        ("_static/a.js", {}),
        (None, {"body": "const X = 1;"}),
        (None, {"body": "const Y = 2;"}),
    ]


# ------------------------------------------------------------------- viewer() and blueprints
@pytest.fixture(scope="module")
def arm_rrd(tmp_path_factory) -> Path:
    n = 300
    t = np.arange(n) / 100
    elbow = np.stack([np.zeros(n), np.zeros(n), np.full(n, -300.0)], axis=1)
    wrist = elbow + np.stack([250 * np.sin(t), np.zeros(n), -250 * np.cos(t)], axis=1)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    valid = np.arange(n) < 200  # the cluster is lost for the last 100 rows
    frames = {
        "units/L_upper_arm": (elbow / 2, q, np.ones(n, bool)),
        "vicon/L_upper_arm": (elbow / 2 + 20, q, valid),
    }
    out = tmp_path_factory.mktemp("rrd") / "arm.rrd"
    return save_arm_recording(
        out, {"1": (elbow + 5, wrist + 10)}, reference=(elbow, wrist), frames=frames
    )


def test_viewer_html_is_click_to_load(arm_rrd):
    html = viewer(arm_rrd)._repr_html_()
    assert 'data-rrd="arm.rrd"' in html
    assert "<button" in html and "<iframe" not in html  # nothing loads before the click
    assert 'document.createElement("iframe")' in html
    assert "encodeURIComponent(rrd)" in html and "new URL(box.dataset.rrd, root)" in html
    assert "_rerun/index.html" in html
    assert "imututorial view" in repr(viewer(arm_rrd))


def test_viewer_rejects_bad_input(tmp_path, arm_rrd):
    with pytest.raises(DataNotFoundError, match=r"missing\.rrd"):
        viewer(tmp_path / "missing.rrd")
    other = tmp_path / "table.csv"
    other.write_text("a\n")
    with pytest.raises(ConfigurationError, match=r"\.rrd"):
        viewer(other)
    with pytest.raises(ConfigurationError, match="height"):
        viewer(arm_rrd, height=10)


def _views(path: Path) -> dict[str, tuple[str, str]]:
    """View display name -> (class, origin) of the recording's blueprint."""
    reader = RrdReader(str(path))
    (blueprint,) = reader.blueprints()
    views = {}
    for chunk in reader.stream(store=blueprint).to_chunks():
        rows = chunk.to_record_batch().to_pylist()
        for row in rows:
            if "ViewBlueprint:class_identifier" in row:
                views[row["ViewBlueprint:display_name"][0]] = (
                    row["ViewBlueprint:class_identifier"][0],
                    row["ViewBlueprint:space_origin"][0],
                )
    return views


def test_arm_recording_opens_on_the_arm_beside_the_errors(arm_rrd):
    assert _views(arm_rrd) == {
        "3-D arm": ("3D", "world"),
        "wrist error (mm)": ("TimeSeries", "errors"),
    }
    reader = RrdReader(str(arm_rrd))
    entities = {c.entity_path for c in reader.stream(store=reader.blueprints()[0]).to_chunks()}
    assert any(e.endswith("/EyeControls3D") for e in entities), "3-D view not framed"


def test_arm_recording_draws_the_frames(arm_rrd, tmp_path):
    entities = {c.entity_path for c in RrdReader(str(arm_rrd)).stream().to_chunks()}
    assert {"/world/units/L_upper_arm", "/world/vicon/L_upper_arm"} <= entities
    n = 300
    bad = {"units/x": (np.zeros((n, 3)), np.zeros((n, 3)), np.ones(n, bool))}
    arm = (np.zeros((n, 3)), np.ones((n, 3)))
    with pytest.raises(ConfigurationError, match="frame 'units/x'"):
        save_arm_recording(tmp_path / "bad.rrd", {"1": arm}, reference=arm, frames=bad)
    assert not list(tmp_path.glob("*.rrd")) and not list(tmp_path.glob(".*.tmp"))


def test_rerun_itself_accepts_the_recording_with_its_blueprint(arm_rrd, tmp_path):
    """What `imututorial view` opens: rerun's own checker reads the file (both stores)."""
    env = {**os.environ, "HOME": str(tmp_path)}  # no analytics config in the user's home
    done = subprocess.run(
        [str(book_viewer.rerun_binary()), "rrd", "verify", str(arm_rrd)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "verified without error" in done.stdout + done.stderr
