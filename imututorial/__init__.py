"""imututorial: IMU-based upper-limb motion tracking, after Filippeschi et al. (2017).

The package's folders are its layers, low to high (``book/api.md`` has a section for each):
:mod:`~imututorial.rotations` (quaternions, SO(3), attitude), :mod:`~imututorial.io` (readers,
formats, published data), :mod:`~imututorial.calibration`, :mod:`~imututorial.twin` and
:mod:`~imututorial.evaluation` (Sec. 4 alignment and indices), :mod:`~imututorial.methods`,
:mod:`~imututorial.viz`, :mod:`~imututorial.pipelines` (studies and end-to-end runs),
:mod:`~imututorial.booktools` and :mod:`~imututorial.exercises`, and :mod:`~imututorial.cli`.
:mod:`~imututorial.conventions` (frames, quaternion order, units), :mod:`~imututorial.errors`
and :mod:`~imututorial.arm` (the types between calibration and the methods) sit at the top.
The module paths from before this layout (a top-level ``recording``, ...) still import, with a
warning, for one release (:mod:`imututorial._moved`). Importing the package makes its warnings
(repairs, fallbacks) show as one line ``imututorial: warning: ...``
(:func:`imututorial.errors.install_warning_format`).
"""

from imututorial import _moved
from imututorial.errors import DataFormatError, ImututorialError, install_warning_format

_moved.install()
install_warning_format()

__version__ = "0.1.0"
__all__ = ["DataFormatError", "ImututorialError", "__version__"]
