"""Bad input, faults: a mirror that drops every download mid-file (``imututorial fetch
--mirror``) ends in one line naming the address and what happened, exit 2, and leaves no
file in the cache or anywhere else."""

from __future__ import annotations

import pytest

from imututorial.io.datasets import FILES
from tests.bad_input.harness import Snapshot, run_cli
from tests.io.test_datasets_faults import SENT, Faulty, no_proxy, serve

NAME = "UpS1.mat"


@pytest.mark.parametrize("retries", [0, 1])
def test_fetch_from_a_mirror_that_drops_mid_file(tmp_path, monkeypatch, retries):
    no_proxy(monkeypatch)
    remote = FILES[NAME]
    size = remote.size or 80_000
    cache = tmp_path / "cache"
    snap = Snapshot(tmp_path)
    with serve(Faulty(data=bytes(size), plan=["drop"])) as state:
        argv = ["fetch", NAME, "--mirror", state.base_url, "--cache", str(cache)]
        result = run_cli([*argv, "--retries", str(retries), "--no-progress"], cwd=tmp_path)
    url = state.base_url + remote.path
    tries = f"after {retries + 1} attempt{'s' if retries else ''}"
    result.assert_error(contains=[url, f"closed after {SENT:,} of {size:,} bytes", tries], code=2)
    assert len(state.hits) == retries + 1
    partial = [p for p in cache.rglob("*") if p.is_file() and p.name != "NOTICE.md"]
    assert partial == []
    changed = [c for c in snap.changed() if not c.startswith("cache/")]
    assert changed == []
