"""The methods' compiled engines that do not yet live in their method's package (``_fast.py``
beside the method's reference). The kernels they share and the numba cache are
:mod:`imututorial.methods._kernels`."""
