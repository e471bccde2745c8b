"""Studies and end-to-end runs: the reproduction (:mod:`~imututorial.pipelines.reproduce`,
:mod:`~imututorial.pipelines.protocol`), own recordings (:mod:`~imututorial.pipelines.tracking`),
populations, error budgets, fragility, speed and the BROAD benchmark."""
