"""A download that stalls and drops mid-file (:func:`imututorial.io.datasets.fetch`).

A real HTTP server on 127.0.0.1 (port 0, in a thread) announces the whole file, sends part of
it and then, per request, either stalls until the test releases it and drops the connection, or
drops at once, or serves the file. Nothing waits on a clock but the client's own ``timeout``
(short, given as a parameter): the stalled handler waits on an :class:`threading.Event` that
the next request or the test's teardown sets.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

from imututorial.errors import DownloadError
from imututorial.io.datasets import RemoteFile, fetch, git_blob_sha1

#: Seconds without a byte after which the client gives up on an attempt (the stall lasts until
#: released, so this is how long an attempt on a stalled server takes).
TIMEOUT = 0.5
#: Bytes sent before a stall or a drop.
SENT = 20_000
#: Upper bound of a stall should the test never release it (a safety net, never reached).
SAFETY_S = 60.0


@dataclass
class Faulty:
    """What the server does with each request, in order (``"stall"``, ``"drop"``, ``"serve"``;
    the last one repeats), and what it saw."""

    data: bytes
    plan: list[str]
    base_url: str = ""
    hits: list[str] = field(default_factory=list)
    released: threading.Event = field(default_factory=threading.Event)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def next_mode(self, path: str) -> str:
        with self.lock:
            self.hits.append(path)
            mode = self.plan[min(len(self.hits), len(self.plan)) - 1]
        return mode


def _handler(state: Faulty):
    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"

        def do_GET(self) -> None:
            # a new request: the client gave up on the stalled one, which may drop now
            state.released.set()
            mode = state.next_mode(self.path)
            if mode == "stall":
                state.released.clear()
            self.send_response(200)
            self.send_header("Content-Type", "application/octet-stream")
            self.send_header("Content-Length", str(len(state.data)))
            self.end_headers()
            if mode == "serve":
                self.wfile.write(state.data)
                self.wfile.flush()
                return
            self.wfile.write(state.data[:SENT])
            self.wfile.flush()
            if mode == "stall":
                state.released.wait(SAFETY_S)
            self.close_connection = True  # drop: the rest never comes

        def log_message(self, format: str, *args: object) -> None:
            pass

    return Handler


@contextlib.contextmanager
def serve(state: Faulty) -> Iterator[Faulty]:
    """``state``'s server on 127.0.0.1 (port 0) in a thread, until the block ends; a stalled
    handler is released then."""
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), _handler(state))
    httpd.daemon_threads = True
    state.base_url = f"http://127.0.0.1:{httpd.server_address[1]}/"
    thread = threading.Thread(
        target=httpd.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True
    )
    thread.start()
    try:
        yield state
    finally:
        state.released.set()  # let a stalled handler finish
        httpd.shutdown()
        httpd.server_close()
        thread.join(timeout=5)


def no_proxy(monkeypatch: pytest.MonkeyPatch) -> None:
    """Requests to 127.0.0.1 go straight to it, whatever proxy the environment names."""
    for var in ("http_proxy", "HTTP_PROXY", "https_proxy", "HTTPS_PROXY", "all_proxy", "ALL_PROXY"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("NO_PROXY", "127.0.0.1,localhost")


@pytest.fixture
def faulty(monkeypatch: pytest.MonkeyPatch) -> Iterator[Faulty]:
    no_proxy(monkeypatch)
    with serve(Faulty(data=os.urandom(80_000), plan=["serve"])) as state:
        yield state


def _registry(state: Faulty) -> dict[str, RemoteFile]:
    return {
        "X.mat": RemoteFile(
            "X.mat", "data/X.mat", git_blob_sha1(state.data), len(state.data), "session"
        )
    }


def _fetch(state: Faulty, cache: Path, retries: int):
    return fetch(
        "X.mat",
        cache=cache,
        files=_registry(state),
        base_url=state.base_url,
        retries=retries,
        retry_wait=0.0,
        progress=False,
        timeout=TIMEOUT,
    )


def _files(directory: Path) -> list[str]:
    """Every file under ``directory`` (relative names), hidden ones included."""
    if not directory.exists():
        return []
    return sorted(str(p.relative_to(directory)) for p in directory.rglob("*") if p.is_file())


@pytest.mark.parametrize(
    "plan",
    [["stall", "serve"], ["drop", "serve"], ["stall", "drop", "serve"]],
    ids=["stall-then-serve", "drop-then-serve", "stall-drop-then-serve"],
)
def test_a_stalled_or_dropped_download_recovers_on_retry(faulty, tmp_path, plan):
    faulty.plan = plan
    cache = tmp_path / "cache"
    report = _fetch(faulty, cache, retries=len(plan) - 1)
    assert report.downloaded == ["X.mat"]
    assert len(faulty.hits) == len(plan)
    assert report["X.mat"].read_bytes() == faulty.data  # verified: size and hash
    assert [f for f in _files(cache) if f.startswith("X.mat") or f.endswith(".part")] == ["X.mat"]


@pytest.mark.parametrize(
    ("plan", "what"),
    [
        (["stall"], "no data for 0.5 s"),
        (["drop"], f"the connection closed after {SENT:,} of 80,000 bytes"),
        (["stall", "drop"], f"the connection closed after {SENT:,} of 80,000 bytes"),
    ],
    ids=["always-stalls", "always-drops", "stalls-then-drops"],
)
def test_a_download_that_keeps_failing_gives_up_cleanly(faulty, tmp_path, plan, what):
    faulty.plan = plan
    cache = tmp_path / "cache"
    with pytest.raises(DownloadError) as info:
        _fetch(faulty, cache, retries=2)
    message = str(info.value)
    assert "\n" not in message
    url = faulty.base_url + "data/X.mat"
    assert message.startswith(f"could not download {url}: ")
    assert what in message, message
    assert message.endswith("after 3 attempts")
    assert len(faulty.hits) == 3
    # no partial file in the cache: neither under the file's name nor a temporary one
    assert [f for f in _files(cache) if "X.mat" in f or f.endswith(".part")] == []
