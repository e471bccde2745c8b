"""The methods' fast engines (``engine="fast"``): per-sample loops compiled with numba.

Private: a method's public :func:`track` chooses its engine. Each engine does the arithmetic of
the method's filterpy implementation (the one the chapters read) in the same order, so the two
give the same trajectory to rounding; ``tests/test_methods_contract.py`` checks it for every
method, preset and split run, and ``tests/test_fast_kernels.py`` checks each shared kernel of
:mod:`~imututorial.methods._fast.kernels` against the library function it copies.

Compiled code is cached on disk (numba's ``cache=True``, in ``__pycache__`` beside these files,
or in ``NUMBA_CACHE_DIR``), so only the first process after an install or a change compiles.
"""
