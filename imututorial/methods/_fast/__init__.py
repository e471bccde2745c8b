"""The methods' fast engines (``engine="fast"``): per-sample loops compiled with numba.

Private: a method's public :func:`track` chooses its engine. Each engine does the arithmetic of
the method's filterpy implementation (the one the chapters read) in the same order, so the two
give the same trajectory to rounding; ``tests/test_methods_contract.py`` checks it for every
method, preset and split run, and ``tests/test_fast_kernels.py`` checks each shared kernel of
:mod:`~imututorial.methods._fast.kernels` against the library function it copies.

Compiled code is cached on disk (numba's ``cache=True``), so only the first process after an
install or a change compiles. numba keys a cached function on its own file only, so a kernel
edited in ``kernels.py`` would leave stale compiled loops behind in the modules that call it.
Unless ``NUMBA_CACHE_DIR`` is set, importing this package therefore sets it to a folder named by
a hash of every file of this package, ``$XDG_CACHE_HOME/imututorial/numba/<hash>`` (default
``~/.cache``): any change gives a fresh cache. The variable is inherited by worker processes
(joblib, Dask, notebook kernels), which then share the one cache.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path


def _cache_dir() -> Path:
    """The numba cache folder for the current source of this package."""
    digest = hashlib.sha256()
    for path in sorted(Path(__file__).parent.glob("*.py")):
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "imututorial" / "numba" / digest.hexdigest()[:16]


if not os.environ.get("NUMBA_CACHE_DIR"):
    os.environ["NUMBA_CACHE_DIR"] = str(_cache_dir())
    if "numba" in sys.modules:  # numba read its configuration already
        from numba.core import config as _numba_config

        _numba_config.reload_config()
