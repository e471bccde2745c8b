"""Tests of ``imututorial fetch --source zenodo`` against a mock of Zenodo's REST API.

The mock runs on 127.0.0.1 and answers ``GET /api/records?q=...`` (the search),
``GET /api/records/<id>`` (one record) and ``GET /files/<id>/<key>`` (the content), in the
layout of Zenodo's API: ``hits.hits[]`` with ``id``, ``conceptrecid``, ``metadata.title``,
``metadata.related_identifiers`` and ``files[]`` with ``key``, ``size``, ``checksum``
(``"md5:<hex>"``) and ``links.self``.
"""

from __future__ import annotations

import hashlib
import json
import os
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, urlparse

import pytest

from imututorial.cli import main
from imututorial.errors import ConfigurationError, DataNotFoundError, VerificationError
from imututorial.io import datasets
from imututorial.io.datasets import RemoteFile, fetch_zenodo, git_blob_sha1, zenodo_record
from tests.conftest import ROOT

SHARED_DATA = ROOT.parent / "shared" / "data"
DOI = "10.3390/s17061257"


@dataclass
class MockZenodo:
    base: str = ""
    records: list[dict] = field(default_factory=list)
    content: dict[str, bytes] = field(default_factory=dict)  # "<id>/<key>" -> bytes
    queries: list[str] = field(default_factory=list)

    @property
    def api(self) -> str:
        return self.base + "/api"

    def add(
        self,
        record_id: int,
        files: dict[str, bytes],
        *,
        concept: int | None = None,
        doi: str = DOI,
        md5: dict[str, str] | None = None,
    ) -> dict:
        entries = []
        for key, data in files.items():
            self.content[f"{record_id}/{key}"] = data
            digest = (md5 or {}).get(key, hashlib.md5(data).hexdigest())
            entries.append(
                {
                    "key": key,
                    "size": len(data),
                    "checksum": f"md5:{digest}",
                    "links": {"self": f"{self.base}/files/{record_id}/{key}"},
                }
            )
        record = {
            "id": record_id,
            "conceptrecid": str(concept or record_id),
            "metadata": {
                "title": f"record {record_id}",
                "related_identifiers": [
                    {"identifier": doi, "relation": "isSupplementTo", "scheme": "doi"}
                ],
            },
            "links": {"html": f"{self.base}/records/{record_id}"},
            "files": entries,
        }
        self.records.append(record)
        return record


def _handler(state: MockZenodo):
    class Handler(BaseHTTPRequestHandler):
        def _send(self, status: int, body: bytes, kind: str) -> None:
            self.send_response(status)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def do_GET(self) -> None:
            url = urlparse(self.path)
            parts = url.path.strip("/").split("/")
            if url.path == "/api/records":
                query = parse_qs(url.query).get("q", [""])[0]
                state.queries.append(query)
                hits = [r for r in state.records if DOI in query]
                body = json.dumps({"hits": {"hits": hits, "total": len(hits)}})
                self._send(200, body.encode(), "application/json")
            elif parts[:2] == ["api", "records"] and len(parts) == 3:
                found = [r for r in state.records if str(r["id"]) == parts[2]]
                if found:
                    self._send(200, json.dumps(found[0]).encode(), "application/json")
                else:
                    self._send(404, b'{"status": 404}', "application/json")
            elif parts[0] == "files" and "/".join(parts[1:]) in state.content:
                self._send(200, state.content["/".join(parts[1:])], "application/octet-stream")
            else:
                self._send(404, b"not found", "text/plain")

        def log_message(self, format: str, *args: object) -> None:
            pass

    return Handler


@pytest.fixture
def zenodo(monkeypatch: pytest.MonkeyPatch) -> Iterator[MockZenodo]:
    for var in ("http_proxy", "HTTP_PROXY", "https_proxy", "HTTPS_PROXY", "all_proxy", "ALL_PROXY"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("NO_PROXY", "127.0.0.1,localhost")
    state = MockZenodo()
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), _handler(state))
    httpd.daemon_threads = True
    state.base = f"http://127.0.0.1:{httpd.server_address[1]}"
    thread = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.02})
    thread.daemon = True
    thread.start()
    try:
        yield state
    finally:
        httpd.shutdown()
        httpd.server_close()
        thread.join(timeout=5)


@pytest.fixture
def content() -> dict[str, bytes]:
    return {"X.mat": os.urandom(30_000), "Y.mat": os.urandom(2_000)}


@pytest.fixture
def registry(content: dict[str, bytes]) -> dict[str, RemoteFile]:
    return {
        name: RemoteFile(name, f"data/{name}", git_blob_sha1(data), len(data), "session")
        for name, data in content.items()
    }


def _fetch(zenodo: MockZenodo, registry, cache: Path, names=None, **kwargs):
    return fetch_zenodo(
        names, api=zenodo.api, files=registry, cache=cache, progress=False, retry_wait=0, **kwargs
    )


def test_good_record(zenodo: MockZenodo, registry, content, tmp_path: Path) -> None:
    zenodo.add(7001, {"X.mat": content["X.mat"], "README.txt": b"about the data\n"})
    zenodo.add(7002, {"X.mat": content["X.mat"]}, doi="10.1000/another-paper")
    cache = tmp_path / "cache"
    report = _fetch(zenodo, registry, cache)
    assert zenodo.queries == [
        f'metadata.related_identifiers.identifier:"{DOI}" OR related.identifier:"{DOI}"'
    ]
    assert report.record.id == "7001"
    assert report.downloaded == ["X.mat"] and report.missing == ["Y.mat"]
    assert report.unregistered == ["README.txt"]
    assert (cache / "X.mat").read_bytes() == content["X.mat"]
    assert not (cache / "README.txt").exists()
    again = _fetch(zenodo, registry, cache, ["X.mat"])
    assert again.cached == ["X.mat"]
    with pytest.raises(DataNotFoundError, match=r"Y\.mat is not in Zenodo record 7001"):
        _fetch(zenodo, registry, cache, ["Y.mat"])


def test_wrong_checksum_is_rejected(zenodo: MockZenodo, registry, content, tmp_path) -> None:
    zenodo.add(7001, {"X.mat": content["X.mat"]}, md5={"X.mat": "0" * 32})
    cache = tmp_path / "cache"
    with pytest.raises(VerificationError, match=r"Zenodo publishes md5:0{32}"):
        _fetch(zenodo, registry, cache)
    assert sorted(p.name for p in cache.iterdir()) == []


def test_file_that_differs_from_the_github_copy_is_rejected(
    zenodo: MockZenodo, registry, tmp_path: Path
) -> None:
    zenodo.add(7001, {"X.mat": b"another export of the session"})  # its own md5 is right
    with pytest.raises(VerificationError, match="not the GitHub copy"):
        _fetch(zenodo, registry, tmp_path / "cache")
    assert not (tmp_path / "cache" / "X.mat").exists()


def test_no_record(zenodo: MockZenodo, registry, content, tmp_path: Path) -> None:
    with pytest.raises(DataNotFoundError, match=r"no Zenodo record .* references doi"):
        _fetch(zenodo, registry, tmp_path / "cache")
    zenodo.add(7001, {"other.csv": b"1,2\n"})  # references the DOI, but none of our files
    with pytest.raises(DataNotFoundError, match="imututorial fetch"):
        _fetch(zenodo, registry, tmp_path / "cache")


def test_several_records_are_refused_until_one_is_chosen(
    zenodo: MockZenodo, registry, content, tmp_path: Path
) -> None:
    zenodo.add(7001, {"X.mat": content["X.mat"]})
    zenodo.add(8001, {"X.mat": content["X.mat"], "Y.mat": content["Y.mat"]})
    with pytest.raises(ConfigurationError, match=r"2 Zenodo records .*7001.*8001.*--record"):
        _fetch(zenodo, registry, tmp_path / "cache")
    report = _fetch(zenodo, registry, tmp_path / "cache", record="8001")
    assert report.record.id == "8001" and report.downloaded == ["X.mat", "Y.mat"]
    with pytest.raises(DataNotFoundError, match="HTTP 404"):
        _fetch(zenodo, registry, tmp_path / "cache", record="9999")


def test_versions_of_one_record_count_once(
    zenodo: MockZenodo, registry, content, monkeypatch: pytest.MonkeyPatch
) -> None:
    zenodo.add(7001, {"X.mat": content["X.mat"]}, concept=7000)
    zenodo.add(7005, {"X.mat": content["X.mat"]}, concept=7000)
    monkeypatch.setenv("IMUTUTORIAL_ZENODO_API", zenodo.api)  # the API base from the env
    record = zenodo_record(files=registry)
    assert record.id == "7005" and record.files[0].md5 == hashlib.md5(content["X.mat"]).hexdigest()


@pytest.mark.skipif(
    not (SHARED_DATA / "UpS1.mat").is_file(), reason=f"no UpS1.mat in {SHARED_DATA}"
)
def test_cli_source_zenodo(zenodo: MockZenodo, tmp_path: Path, capsys) -> None:
    zenodo.add(7001, {"UpS1.mat": (SHARED_DATA / "UpS1.mat").read_bytes()})
    cache = tmp_path / "cache"
    argv = ["fetch", "UpS1.mat", "--source", "zenodo", "--zenodo-api", zenodo.api]
    assert main([*argv, "--cache", str(cache), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "Zenodo record 7001" in out and "UpS1.mat: downloaded, verified" in out
    assert datasets.verify_file(cache / "UpS1.mat", "UpS1.mat")
    assert main(["fetch", "broad", "--source", "zenodo", "--cache", str(cache)]) == 2
    assert "recordings only" in capsys.readouterr().err
