"""Rotations: pure array maths, no files (:mod:`~imututorial.rotations.quaternion`,
:mod:`~imututorial.rotations.so3`, :mod:`~imututorial.rotations.attitude`)."""
