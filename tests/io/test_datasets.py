"""Tests of imututorial.io.datasets: hashing, cache location, download, import and look-up.

Downloads are tested against a real HTTP server on 127.0.0.1 serving files made here; only the
test marked ``network`` touches the internet (and only with ``IMUTUTORIAL_NETWORK_TESTS=1``).
"""

from __future__ import annotations

import hashlib
import os
import socket
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import partial
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

from imututorial.errors import (
    ConfigurationError,
    DataNotFoundError,
    DownloadError,
    ImututorialError,
    VerificationError,
)
from imututorial.io import datasets
from imututorial.io.datasets import (
    FILES,
    FetchReport,
    RemoteFile,
    _cache,  # the parts whose names the tests replace: a name is patched where it is looked up
    _verify,
    cache_dir,
    fetch,
    git_blob_sha1,
    import_from_dir,
    locate,
)
from tests.conftest import ROOT

SHARED_DATA = ROOT.parent / "shared" / "data"
needs_shared = pytest.mark.skipif(
    not SHARED_DATA.is_dir(),
    reason=f"the authors' files are not available at {SHARED_DATA}",
)


# --------------------------------------------------------------------------------------------
# a local HTTP server laid out like the repository


@dataclass
class Server:
    root: Path
    base_url: str
    hits: list[str] = field(default_factory=list)
    fail_next: dict[str, int] = field(default_factory=dict)  # path -> status, once

    def count(self, path: str) -> int:
        return sum(1 for hit in self.hits if hit == "/" + path)


def _handler(server_state: Server):
    class Handler(SimpleHTTPRequestHandler):
        def do_GET(self) -> None:
            server_state.hits.append(self.path)
            status = server_state.fail_next.pop(self.path.lstrip("/"), None)
            if status is not None:
                self.send_error(status)
                return
            super().do_GET()

        def log_message(self, format: str, *args: object) -> None:
            pass

    return partial(Handler, directory=str(server_state.root))


@pytest.fixture
def server(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Server]:
    for var in ("http_proxy", "HTTP_PROXY", "https_proxy", "HTTPS_PROXY", "all_proxy", "ALL_PROXY"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("NO_PROXY", "127.0.0.1,localhost")
    root = tmp_path / "remote"
    root.mkdir()
    state = Server(root=root, base_url="")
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
        httpd.shutdown()
        httpd.server_close()
        thread.join(timeout=5)


def _publish(root: Path, path: str, data: bytes) -> Path:
    file = root / path
    file.parent.mkdir(parents=True, exist_ok=True)
    file.write_bytes(data)
    return file


@pytest.fixture
def content() -> dict[str, bytes]:
    return {
        "X.mat": os.urandom(70_000),
        "Y.mat": os.urandom(5_000),
    }


@pytest.fixture
def registry(content: dict[str, bytes]) -> dict[str, RemoteFile]:
    return {
        "X.mat": RemoteFile(
            "X.mat", "data/X.mat", git_blob_sha1(content["X.mat"]), len(content["X.mat"]), "session"
        ),
        # size unknown, as for most of the real sessions
        "Y.mat": RemoteFile(
            "Y.mat", "matlab/Y.mat", git_blob_sha1(content["Y.mat"]), None, "results"
        ),
    }


@pytest.fixture
def remote(server: Server, content: dict[str, bytes], registry: dict[str, RemoteFile]) -> Server:
    for name, data in content.items():
        _publish(server.root, registry[name].path, data)
    return server


@pytest.fixture
def cache(tmp_path: Path) -> Path:
    return tmp_path / "cache"


def _fetch(server: Server, registry, cache: Path, names=None, **kwargs) -> FetchReport:
    kwargs.setdefault("base_url", server.base_url)
    kwargs.setdefault("progress", False)
    kwargs.setdefault("retry_wait", 0.0)
    kwargs.setdefault("timeout", 5.0)
    return fetch(names, cache=cache, files=registry, **kwargs)


def _visible(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir()) if directory.exists() else []


# --------------------------------------------------------------------------------------------
# registry and hashing


def test_registry_matches_readme() -> None:
    assert len(FILES) == 7
    assert {f.name for f in FILES.values()} == {
        "UpS1.mat",
        "UpS4.mat",
        "UpS8.mat",
        "UpS10.mat",
        "UpS12.mat",
        "UpS20.mat",
        "model_res_290715_1314.mat",
    }
    for key, entry in FILES.items():
        assert key == entry.name
        assert len(entry.git_sha1) == 40
        int(entry.git_sha1, 16)
        assert entry.path.endswith("/" + entry.name)
    assert FILES["UpS1.mat"].size == 135549
    assert FILES["UpS10.mat"].git_sha1 == "29fa5702510d45a897ff48ca87fe198c15703b1b"
    assert FILES["model_res_290715_1314.mat"].path == "matlab/model_res_290715_1314.mat"
    assert FILES["model_res_290715_1314.mat"].size == 2463754
    assert datasets.DEFAULT_BASE_URL == (
        "https://github.com/eruffaldi/imu_comparison_data/raw/"
        "1713319596bbdd99dab850a65a8a24aafe81f228/"
    )
    assert FILES["UpS10.mat"].url() == datasets.DEFAULT_BASE_URL + "data/UpS10.mat"
    assert FILES["UpS10.mat"].url("http://m.example/x") == "http://m.example/x/data/UpS10.mat"


def test_git_blob_sha1_known_values(tmp_path: Path) -> None:
    # `git hash-object` of the empty file and of "hello\n"
    assert git_blob_sha1(b"") == "e69de29bb2d1d6434b8b29ae775ad8c2e48c5391"
    assert git_blob_sha1(b"hello\n") == "ce013625030ba8dba906f756967f9e9ca394464a"
    data = os.urandom(3 * _verify._CHUNK_SIZE + 17)  # several chunks
    file = tmp_path / "f.bin"
    file.write_bytes(data)
    expected = hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest()
    assert git_blob_sha1(file) == expected
    assert git_blob_sha1(str(file)) == expected
    assert git_blob_sha1(bytearray(data)) == expected
    with pytest.raises(DataNotFoundError):
        git_blob_sha1(tmp_path / "absent")


@needs_shared
def test_git_blob_sha1_of_the_authors_files() -> None:
    assert git_blob_sha1(SHARED_DATA / "UpS1.mat") == "b6ec1d07e04fd99051468b0bd3eec2ee105c3744"
    assert (
        git_blob_sha1(SHARED_DATA / "model_res_290715_1314.mat")
        == "02da2c74f303609765c96c7e279fd6d9d2d05800"
    )
    for name in ("UpS1.mat", "model_res_290715_1314.mat"):
        assert datasets.verify_file(SHARED_DATA / name, name) == SHARED_DATA / name


# --------------------------------------------------------------------------------------------
# cache location


def test_cache_dir_precedence(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("IMUTUTORIAL_DATA", str(tmp_path / "from-env"))
    assert cache_dir(tmp_path / "explicit") == tmp_path / "explicit"
    assert cache_dir() == tmp_path / "from-env"
    monkeypatch.setenv("IMUTUTORIAL_DATA", "")  # empty counts as unset
    assert cache_dir() != tmp_path / "from-env"
    monkeypatch.delenv("IMUTUTORIAL_DATA")
    checkout = tmp_path / "checkout"
    monkeypatch.setattr(_cache, "_source_checkout_root", lambda: checkout)
    assert cache_dir() == checkout / "data" / "recordings"
    monkeypatch.setattr(_cache, "_source_checkout_root", lambda: None)
    assert cache_dir() == Path(_cache.pooch.os_cache("imututorial")).absolute()


def test_source_checkout_detection(tmp_path: Path) -> None:
    package = tmp_path / "proj" / "imututorial"
    package.mkdir(parents=True)
    assert _cache._source_checkout_root(package) is None
    (tmp_path / "proj" / "pyproject.toml").write_text("[project]\n")
    assert _cache._source_checkout_root(package) == tmp_path / "proj"


def test_env_var_selects_fetch_cache(
    remote: Server, registry, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    target = tmp_path / "env-cache"
    monkeypatch.setenv("IMUTUTORIAL_DATA", str(target))
    report = fetch(["X.mat"], base_url=remote.base_url, files=registry, progress=False)
    assert report["X.mat"] == target / "X.mat"
    assert (target / "X.mat").is_file()


# --------------------------------------------------------------------------------------------
# fetch


def test_fetch_downloads_and_verifies(
    remote: Server, registry, cache: Path, content: dict[str, bytes]
) -> None:
    report = _fetch(remote, registry, cache)
    assert isinstance(report, dict)
    assert report.paths == {"X.mat": cache / "X.mat", "Y.mat": cache / "Y.mat"}
    assert report.downloaded == ["X.mat", "Y.mat"]
    assert report.cached == [] and report.moved_aside == {}
    for name, data in content.items():
        assert (cache / name).read_bytes() == data
    assert _visible(cache) == ["X.mat", "Y.mat"]  # no temporary files left
    assert remote.count("data/X.mat") == 1 and remote.count("matlab/Y.mat") == 1


def test_second_fetch_uses_the_cache(remote: Server, registry, cache: Path) -> None:
    _fetch(remote, registry, cache, "X")  # by stem
    hits = len(remote.hits)
    report = _fetch(remote, registry, cache, ["X.mat", "matlab/Y.mat"])  # by name and by path
    assert report.cached == ["X.mat"]
    assert report.downloaded == ["Y.mat"]
    assert len(remote.hits) == hits + 1
    assert remote.count("data/X.mat") == 1
    again = _fetch(remote, registry, cache)
    assert again.cached == ["X.mat", "Y.mat"] and again.downloaded == []
    assert len(remote.hits) == hits + 1


def test_corrupted_download_is_rejected(remote: Server, registry, cache: Path) -> None:
    good = (remote.root / "data/X.mat").read_bytes()
    bad = bytes(b ^ 0x5A for b in good)  # same size, wrong bytes
    _publish(remote.root, "data/X.mat", bad)
    with pytest.raises(VerificationError) as info:
        _fetch(remote, registry, cache, "X.mat")
    message = str(info.value)
    assert "X.mat" in message
    assert registry["X.mat"].git_sha1 in message
    assert git_blob_sha1(bad) in message
    assert _visible(cache) == []
    assert remote.count("data/X.mat") == 1  # a wrong file is not retried


def test_truncated_download_is_rejected(remote: Server, registry, cache: Path) -> None:
    full = (remote.root / "data/X.mat").read_bytes()
    _publish(remote.root, "data/X.mat", full[:1000])
    with pytest.raises(VerificationError, match=r"1000 bytes") as info:
        _fetch(remote, registry, cache, "X.mat")
    assert str(len(full)) in str(info.value)
    assert git_blob_sha1(full[:1000]) in str(info.value)
    assert _visible(cache) == []
    # size unknown: the hash alone catches it
    y = (remote.root / "matlab/Y.mat").read_bytes()
    _publish(remote.root, "matlab/Y.mat", y[:-1])
    with pytest.raises(VerificationError, match=registry["Y.mat"].git_sha1):
        _fetch(remote, registry, cache, "Y.mat")
    assert _visible(cache) == []


def test_missing_file_raises_download_error(server: Server, registry, cache: Path) -> None:
    with pytest.raises(DownloadError) as info:
        _fetch(server, registry, cache, "X.mat", retries=2)
    message = str(info.value)
    assert "404" in message
    assert server.base_url + "data/X.mat" in message
    assert info.value.status == 404
    assert isinstance(info.value, ImututorialError)
    assert server.count("data/X.mat") == 3  # 1 + retries
    assert _visible(cache) == []


def test_server_error_is_retried(remote: Server, registry, cache: Path) -> None:
    remote.fail_next["data/X.mat"] = 500
    report = _fetch(remote, registry, cache, "X.mat", retries=1)
    assert report.downloaded == ["X.mat"]
    assert remote.count("data/X.mat") == 2
    remote.fail_next["matlab/Y.mat"] = 503
    with pytest.raises(DownloadError, match="503"):
        _fetch(remote, registry, cache, "Y.mat", retries=0)


def test_connection_refused_raises_download_error(registry, cache: Path) -> None:
    with socket.socket() as sock:  # a port nobody listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    with pytest.raises(DownloadError, match=f"127.0.0.1:{port}"):
        fetch(
            "X.mat",
            cache=cache,
            files=registry,
            base_url=f"http://127.0.0.1:{port}",
            retries=1,
            retry_wait=0.0,
            progress=False,
            timeout=2.0,
        )


def test_base_url_mirror(server: Server, registry, cache: Path, content) -> None:
    mirror = server.root / "mirror" / "v1"
    for name, data in content.items():
        _publish(mirror, registry[name].path, data)
    report = _fetch(server, registry, cache, base_url=server.base_url + "mirror/v1")
    assert report.downloaded == ["X.mat", "Y.mat"]
    assert server.count("mirror/v1/data/X.mat") == 1
    assert server.count("mirror/v1/matlab/Y.mat") == 1


def test_progress_bar(remote: Server, registry, cache: Path, capsys) -> None:
    _fetch(remote, registry, cache, "X.mat", progress=True)
    err = capsys.readouterr().err
    assert "100%" in err and "70.0k" in err  # tqdm's bar for the 70 000 bytes
    assert (cache / "X.mat").is_file()


def test_wrong_file_in_cache_is_kept_aside(
    remote: Server, registry, cache: Path, content: dict[str, bytes]
) -> None:
    cache.mkdir()
    user_data = b"my own notes, not a recording"
    (cache / "X.mat").write_bytes(user_data)
    with pytest.warns(UserWarning, match="corrupt-"):
        report = _fetch(remote, registry, cache, "X.mat")
    assert report.downloaded == ["X.mat"]
    assert (cache / "X.mat").read_bytes() == content["X.mat"]
    aside = report.moved_aside["X.mat"]
    assert aside.parent == cache and aside.name.startswith("X.mat.corrupt-")
    assert aside.read_bytes() == user_data


def test_wrong_file_in_cache_stays_if_download_fails(server: Server, registry, cache: Path) -> None:
    cache.mkdir()
    (cache / "X.mat").write_bytes(b"user data")
    with pytest.raises(DownloadError):
        _fetch(server, registry, cache, "X.mat", retries=0)
    assert (cache / "X.mat").read_bytes() == b"user data"
    assert _visible(cache) == ["X.mat"]


def test_fetch_rejects_bad_arguments(registry, cache: Path) -> None:
    with pytest.raises(ConfigurationError, match=r"unknown data file 'Z\.mat'"):
        fetch("Z.mat", cache=cache, files=registry)
    with pytest.raises(ConfigurationError, match="retries"):
        fetch("X.mat", cache=cache, files=registry, retries=-1)
    with pytest.raises(ConfigurationError, match="base_url"):
        fetch("X.mat", cache=cache, files=registry, base_url="/some/dir", progress=False)


# --------------------------------------------------------------------------------------------
# import_from_dir


def _user_dir(tmp_path: Path, content: dict[str, bytes], registry) -> Path:
    """A user's directory: X.mat flat, Y.mat as in the repository (matlab/Y.mat)."""
    user = tmp_path / "user"
    _publish(user, "X.mat", content["X.mat"])
    _publish(user, registry["Y.mat"].path, content["Y.mat"])
    for file in user.rglob("*.mat"):
        file.chmod(0o444)
    return user


def _snapshot(directory: Path) -> dict[str, tuple[bytes, int]]:
    return {
        str(p.relative_to(directory)): (p.read_bytes(), p.stat().st_mtime_ns)
        for p in sorted(directory.rglob("*"))
        if p.is_file()
    }


def test_import_from_dir_good(tmp_path: Path, content, registry, cache: Path) -> None:
    user = _user_dir(tmp_path, content, registry)
    before = _snapshot(user)
    report = import_from_dir(user, cache=cache, files=registry)
    assert report.downloaded == ["X.mat", "Y.mat"] and report.missing == []
    assert (cache / "X.mat").read_bytes() == content["X.mat"]
    assert (cache / "Y.mat").read_bytes() == content["Y.mat"]
    assert _visible(cache) == ["X.mat", "Y.mat"]
    assert _snapshot(user) == before
    again = import_from_dir(user, "X.mat", cache=cache, files=registry)
    assert again.cached == ["X.mat"] and again.downloaded == []


def test_import_from_dir_bad_copies_nothing(tmp_path: Path, content, registry, cache: Path) -> None:
    user = _user_dir(tmp_path, content, registry)
    bad = user / "matlab" / "Y.mat"
    bad.chmod(0o644)
    bad.write_bytes(b"not the results")
    before = _snapshot(user)
    with pytest.raises(VerificationError, match=r"Y\.mat") as info:
        import_from_dir(user, cache=cache, files=registry)
    assert registry["Y.mat"].git_sha1 in str(info.value)
    assert git_blob_sha1(b"not the results") in str(info.value)
    assert _visible(cache) == []  # X.mat, which is good, is not copied either
    assert _snapshot(user) == before


def test_import_from_dir_missing(tmp_path: Path, content, registry, cache: Path) -> None:
    user = tmp_path / "user"
    _publish(user, "X.mat", content["X.mat"])
    report = import_from_dir(user, cache=cache, files=registry)
    assert report.paths == {"X.mat": cache / "X.mat"}
    assert report.missing == ["Y.mat"]
    with pytest.raises(DataNotFoundError, match=r"Y\.mat"):
        import_from_dir(user, ["Y.mat"], cache=cache, files=registry)
    with pytest.raises(DataNotFoundError):
        import_from_dir(tmp_path / "nowhere", cache=cache, files=registry)


def test_import_keeps_wrong_cached_file(tmp_path: Path, content, registry, cache: Path) -> None:
    user = _user_dir(tmp_path, content, registry)
    cache.mkdir()
    (cache / "X.mat").write_bytes(b"old")
    with pytest.warns(UserWarning):
        report = import_from_dir(user, "X.mat", cache=cache, files=registry)
    assert report.moved_aside["X.mat"].read_bytes() == b"old"
    assert (cache / "X.mat").read_bytes() == content["X.mat"]


# --------------------------------------------------------------------------------------------
# locate


def test_locate(tmp_path: Path, content, registry, cache: Path, monkeypatch) -> None:
    user = _user_dir(tmp_path, content, registry)
    wrong = tmp_path / "wrong"
    _publish(wrong, "X.mat", b"wrong")
    assert locate("X.mat", cache=cache, files=registry) is None
    assert locate("X.mat", search=[wrong], cache=cache, files=registry) is None
    assert locate("X.mat", search=[wrong, user], cache=cache, files=registry) == user / "X.mat"
    assert locate("Y.mat", search=[user], cache=cache, files=registry) == user / "matlab/Y.mat"
    import_from_dir(user, "X.mat", cache=cache, files=registry)
    assert locate("X.mat", search=[user], cache=cache, files=registry) == cache / "X.mat"
    with pytest.raises(ConfigurationError):
        locate("nothing.mat", files=registry)


def test_locate_remembers_verification(tmp_path: Path, content, registry, monkeypatch) -> None:
    folder = tmp_path / "folder"
    file = _publish(folder, "X.mat", content["X.mat"])
    calls: list[Path] = []
    real = datasets.git_blob_sha1

    def counting(path):
        calls.append(Path(path))
        return real(path)

    monkeypatch.setattr(_verify, "git_blob_sha1", counting)
    cache = tmp_path / "empty-cache"
    assert locate("X.mat", search=[folder], cache=cache, files=registry) == file
    assert locate("X.mat", search=[folder], cache=cache, files=registry) == file
    assert calls == [file]
    # a changed file (new size / mtime) is verified again, and now fails
    data = content["X.mat"]
    file.write_bytes(data[:-1] + bytes([data[-1] ^ 0xFF]))  # same size, other content
    os.utime(file, ns=(1, 1))
    assert locate("X.mat", search=[folder], cache=cache, files=registry) is None
    assert len(calls) == 2


@needs_shared
def test_locate_authors_files_in_shared() -> None:
    assert locate("UpS1.mat", search=[SHARED_DATA], cache=SHARED_DATA / "no-cache") == (
        SHARED_DATA / "UpS1.mat"
    )


# --------------------------------------------------------------------------------------------
# the real repository (opt-in)


def _github_reachable() -> bool:
    try:
        with socket.create_connection(("github.com", 443), timeout=3):
            return True
    except OSError:
        return False


@pytest.mark.network
@pytest.mark.skipif(
    os.environ.get("IMUTUTORIAL_NETWORK_TESTS") != "1",
    reason="network test; set IMUTUTORIAL_NETWORK_TESTS=1 to run it",
)
def test_real_download_of_ups1(tmp_path: Path) -> None:
    if not _github_reachable():
        pytest.skip("github.com is not reachable")
    report = fetch("UpS1.mat", cache=tmp_path, progress=False, retries=1)
    path = report["UpS1.mat"]
    assert path == tmp_path / "UpS1.mat"
    assert path.stat().st_size == 135549
    assert git_blob_sha1(path) == FILES["UpS1.mat"].git_sha1
