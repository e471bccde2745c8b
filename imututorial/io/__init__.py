"""Data in: readers, file formats and published data.

The sessions (:mod:`~imututorial.io.recording`, :mod:`~imututorial.io.matfile`,
:mod:`~imututorial.io.validation`), other recordings (:mod:`~imututorial.io.imu_table`,
:mod:`~imututorial.io.chain`, :mod:`~imututorial.io.signals`), the authors' stored results
(:mod:`~imututorial.io.results`), the paper's published data (:mod:`~imututorial.io.paper`,
:mod:`~imututorial.io.survey`), segment lengths (:mod:`~imututorial.io.lengths`), downloads
(:mod:`~imututorial.io.datasets`) and file helpers (:mod:`~imututorial.io.files`).
"""
