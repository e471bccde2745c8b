"""Evaluation against the reference (paper Sec. 4): :mod:`~imututorial.evaluation.alignment`,
:mod:`~imututorial.evaluation.metrics` (the indices E and C) and
:mod:`~imututorial.evaluation.experiment` (Tables 1 and 2). A method never imports it."""
