"""Hashing and verification: git blob SHA-1s, remembered per file, checked against a registry."""

from __future__ import annotations

import hashlib
import os
import threading
from pathlib import Path
from typing import IO

from imututorial.errors import DataNotFoundError, VerificationError

from ._registry import FILES, RemoteFile, _lookup

_CHUNK_SIZE = 1 << 20  # bytes read at a time when hashing or copying


def git_blob_sha1(path_or_bytes: str | os.PathLike[str] | bytes | bytearray | memoryview) -> str:
    """Compute the git blob SHA-1 of a file or of bytes.

    This is ``sha1(b"blob %d\\0" % len(data) + data)``, the identifier ``git hash-object``
    prints. Files are read in chunks, so large files are never held in memory.

    Parameters
    ----------
    path_or_bytes
        A path to a file, or the content itself as a bytes-like object.

    Returns
    -------
    str
        The hash as 40 lowercase hexadecimal digits.

    Raises
    ------
    DataNotFoundError
        If the path does not exist or is not a regular file.
    VerificationError
        If the file changed size while it was being read.
    """
    if isinstance(path_or_bytes, bytes | bytearray | memoryview):
        data = memoryview(path_or_bytes).cast("B")
        digest = hashlib.sha1(b"blob %d\0" % data.nbytes)
        digest.update(data)
        return digest.hexdigest()
    path = Path(path_or_bytes)
    try:
        handle = path.open("rb")
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError) as exc:
        raise DataNotFoundError(f"{path}: no such file") from exc
    with handle:
        return _hash_stream(handle, os.fstat(handle.fileno()).st_size, path)


def _hash_stream(handle: IO[bytes], size: int, label: Path, out: IO[bytes] | None = None) -> str:
    """Hash ``size`` bytes of ``handle`` as a git blob, optionally copying them to ``out``."""
    digest = hashlib.sha1(b"blob %d\0" % size)
    read = 0
    while chunk := handle.read(_CHUNK_SIZE):
        digest.update(chunk)
        read += len(chunk)
        if out is not None:
            out.write(chunk)
    if read != size:
        raise VerificationError(
            f"{label}: the file changed while it was read ({size} bytes expected, {read} read)"
        )
    return digest.hexdigest()


_memo_lock = threading.Lock()
_hash_memo: dict[tuple[str, int, int], str] = {}


def _stat_key(path: Path) -> tuple[str, int, int]:
    st = path.stat()
    return (str(path.resolve()), st.st_size, st.st_mtime_ns)


def _memo_sha1(path: Path) -> str:
    """Return the git blob SHA-1 of ``path``, remembered per (path, size, mtime)."""
    key = _stat_key(path)
    with _memo_lock:
        known = _hash_memo.get(key)
    if known is not None:
        return known
    sha1 = git_blob_sha1(path)
    with _memo_lock:
        _hash_memo[key] = sha1
    return sha1


def known_file(path: str | os.PathLike[str]) -> str | None:
    """The registry name of the authors' file that ``path`` is, recognised by its content
    (git blob SHA-1 against :data:`FILES`, remembered per path, size and mtime), whatever the
    file is called; ``None`` for any other file or a path that is not a file."""
    path = Path(path)
    if not path.is_file():
        return None
    by_hash = {f.git_sha1: name for name, f in FILES.items()}
    size = path.stat().st_size
    if not any(f.size in (None, size) for f in FILES.values()):
        return None
    return by_hash.get(_memo_sha1(path))


def _remember(path: Path, sha1: str) -> None:
    with _memo_lock:
        _hash_memo[_stat_key(path)] = sha1


def _problem(path: Path, remote: RemoteFile, *, full: bool) -> str | None:
    """Describe how ``path`` differs from ``remote``, or return ``None`` if it matches.

    With ``full`` the hash is computed even when the size already differs, so the message can
    name the actual hash.
    """
    size = path.stat().st_size
    size_ok = remote.size is None or size == remote.size
    if not size_ok and not full:
        return f"size {size} bytes instead of {remote.size}"
    actual = _memo_sha1(path)
    if size_ok and actual == remote.git_sha1:
        return None
    expected_size = "" if remote.size is None else f", {remote.size} bytes"
    return f"expected git blob SHA-1 {remote.git_sha1}{expected_size}; got {actual}, {size} bytes"


def _verification_error(label: str | Path, remote: RemoteFile, problem: str) -> VerificationError:
    return VerificationError(f"{remote.name} ({label}) does not match the registry: {problem}")


def verify_file(path: str | os.PathLike[str], remote: RemoteFile | str) -> Path:
    """Check that a file has the registered size and git blob SHA-1.

    Parameters
    ----------
    path
        The file to check.
    remote
        Its registry entry, or a name of :data:`FILES`.

    Returns
    -------
    Path
        ``path``, when it matches.

    Raises
    ------
    DataNotFoundError
        If ``path`` is not a file.
    VerificationError
        If the size or the hash differs; the message names the expected and the actual hash.
    """
    entry = _lookup(remote, FILES) if isinstance(remote, str) else remote
    file = Path(path)
    if not file.is_file():
        raise DataNotFoundError(f"{file}: no such file")
    problem = _problem(file, entry, full=True)
    if problem is not None:
        raise _verification_error(file, entry, problem)
    return file


def _matches(path: Path, remote: RemoteFile) -> bool:
    return path.is_file() and _problem(path, remote, full=False) is None
