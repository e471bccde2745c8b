"""The kernels the methods' fast engines share, and the numba cache they compile into.

The fast engines (``engine="fast"``) are per-sample loops compiled with numba. Private: a
method's public :func:`track` chooses its engine. Each engine does the arithmetic of
the method's filterpy implementation (the one the chapters read) in the same order, so the two
give the same trajectory to rounding; ``tests/methods/test_contract.py`` checks it for every
method, preset and split run, and ``tests/methods/test_fast_kernels.py`` checks each shared kernel
of :mod:`~imututorial.methods._kernels.linalg` against the library function it copies.

Compiled code is cached on disk (numba's ``cache=True``), so only the first process after an
install or a change compiles. numba keys a cached function on its own file only, so a kernel
edited in ``linalg.py`` would leave stale compiled loops behind in the modules that call it.
Unless ``NUMBA_CACHE_DIR`` is set, importing this package therefore sets it to a folder named by
a hash of every file under ``imututorial/methods`` that holds compiled code (a file that names
``njit``: these kernels, each method's ``_fast`` engine, wherever it lives),
``$XDG_CACHE_HOME/imututorial/numba/<hash>`` (default ``~/.cache``): any change gives a fresh
cache. The variable is inherited by worker processes (joblib, Dask, notebook kernels), which
then share the one cache.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path


def _cache_dir() -> Path:
    """The numba cache folder for the current source of the compiled code."""
    methods = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for path in sorted(methods.rglob("*.py")):
        text = path.read_bytes()
        if b"njit" in text:
            digest.update(path.relative_to(methods).as_posix().encode() + b"\0" + text)
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "imututorial" / "numba" / digest.hexdigest()[:16]


if not os.environ.get("NUMBA_CACHE_DIR"):
    os.environ["NUMBA_CACHE_DIR"] = str(_cache_dir())
    if "numba" in sys.modules:  # numba read its configuration already
        from numba.core import config as _numba_config

        _numba_config.reload_config()
