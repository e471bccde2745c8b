"""The cache of the chapters' comparison: its key, its file and its lock."""

from __future__ import annotations

import hashlib
import json
import os
from importlib import metadata
from pathlib import Path

import pandas as pd

import imututorial

try:
    import fcntl  # POSIX only: the lock is a no-op elsewhere
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None
from imututorial.io.files import atomic_write_text

#: Version of the cache file layout of
#: :func:`~imututorial.pipelines.population.compare_methods` (part of its key).
CACHE_FORMAT = 1


def code_fingerprint() -> str:
    """SHA-256 of every file of the installed ``imututorial`` package (sources and package
    data, ``__pycache__`` left out) and of the versions of the numerical libraries the
    results depend on: a cached evaluation computed by other code is never reused."""
    root = Path(imututorial.__file__).resolve().parent
    h = hashlib.sha256()
    for f in sorted(p for p in root.rglob("*") if p.is_file() and "__pycache__" not in p.parts):
        if f.suffix in (".pyc", ".pyo"):
            continue
        h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    for dist in ("numpy", "scipy", "pandas", "numba"):
        try:
            version = metadata.version(dist)
        except metadata.PackageNotFoundError:
            version = "-"
        h.update(f"{dist} {version}\n".encode())
    return h.hexdigest()


def _frame_to_json(df: pd.DataFrame) -> dict:
    return {"columns": list(df.columns), "data": {c: df[c].tolist() for c in df.columns}}


def _frame_from_json(obj: dict) -> pd.DataFrame:
    return pd.DataFrame({c: obj["data"][c] for c in obj["columns"]}, columns=obj["columns"])


def _read_cache(path: Path, key: dict):
    """The cached payload at ``path`` if it was computed for exactly ``key``, else None."""
    try:
        payload = json.loads(path.read_text())
    except (OSError, ValueError):
        return None  # absent or unreadable: computed again (and rewritten)
    if not isinstance(payload, dict) or payload.get("key") != key:
        return None  # another key (other code, data or settings): never reused
    return payload


class _FileLock:
    """An exclusive lock on ``path`` while computing (POSIX ``flock``; no lock elsewhere), so
    that two chapters executed at the same time compute one evaluation once."""

    def __init__(self, path: Path):
        self.path, self.fd = path, None

    def __enter__(self):
        if fcntl is None:  # pragma: no cover - not POSIX
            return self
        self.fd = os.open(self.path, os.O_CREAT | os.O_RDWR, 0o644)
        fcntl.flock(self.fd, fcntl.LOCK_EX)
        return self

    def __exit__(self, *exc):
        if self.fd is not None:
            fcntl.flock(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)
        return False


def cache_key(settings: dict, base) -> dict:
    """The key of a comparison: the cache format, its ``settings``, a digest of the twin
    configuration ``base`` and :func:`code_fingerprint`."""
    return {
        "format": CACHE_FORMAT,
        **settings,
        "config": hashlib.sha256(repr(base).encode()).hexdigest(),
        "code": code_fingerprint(),
    }


def cache_file(cache_dir: str | Path, key: dict) -> Path:
    """The file of ``key`` in the folder ``cache_dir`` (made if absent)."""
    folder = Path(cache_dir)
    folder.mkdir(parents=True, exist_ok=True)
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
    return folder / f"comparison-{digest}.json"


def cached_payload(path: Path, key: dict, compute) -> tuple[dict, bool]:
    """``(payload, cached)``: the payload stored at ``path`` for ``key``, or ``compute()``
    written there atomically, under a lock so that it is computed once."""
    with _FileLock(path.with_suffix(".lock")):
        payload = _read_cache(path, key)
        if payload is not None:
            return payload, True
        payload = compute()

        atomic_write_text(path, json.dumps(payload, allow_nan=True))
    return payload, False
