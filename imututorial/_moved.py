"""Old module paths that moved when the package took its layered layout (kept one release).

``MOVED`` maps each old dotted name to the module that now holds the code. Importing an old
name (``import imututorial.recording``, ``from imututorial import quaternion``,
``mock.patch("imututorial.reproduce.X")``) gives the very same module object as the new name,
with one :class:`DeprecationWarning` per old name; pickles carry the new name. Nothing inside
the repository uses an old name (``tests/test_moved.py``).
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

__all__ = ["MOVED", "install"]

#: Old dotted module name -> new dotted module name.
MOVED: dict[str, str] = {
    "imututorial.quaternion": "imututorial.rotations.quaternion",
    "imututorial.so3": "imututorial.rotations.so3",
    "imututorial.attitude": "imututorial.rotations.attitude",
    "imututorial.matfile": "imututorial.io.matfile",
    "imututorial.validation": "imututorial.io.validation",
    "imututorial.recording": "imututorial.io.recording",
    "imututorial.imu_table": "imututorial.io.imu_table",
    "imututorial.chain": "imututorial.io.chain",
    "imututorial.results": "imututorial.io.results",
    "imututorial.paper": "imututorial.io.paper",
    "imututorial.survey": "imututorial.io.survey",
    "imututorial.signals": "imututorial.io.signals",
    "imututorial.io_utils": "imututorial.io.files",
    "imututorial.datasets": "imututorial.io.datasets",
    "imututorial.camera": "imututorial.calibration.camera",
    "imututorial.alignment": "imututorial.evaluation.alignment",
    "imututorial.metrics": "imututorial.evaluation.metrics",
    "imututorial.experiment": "imututorial.evaluation.experiment",
    "imututorial.kinematics": "imututorial.methods.kinematics",
    "imututorial.reproduce": "imututorial.pipelines.reproduce",
    "imututorial.tracking": "imututorial.pipelines.tracking",
    "imututorial.population": "imututorial.pipelines.population",
    "imututorial.budget": "imututorial.pipelines.budget",
    "imututorial.fragility": "imututorial.pipelines.fragility",
    "imututorial.speed": "imututorial.pipelines.speed",
    "imututorial.broad": "imututorial.pipelines.broad",
    "imututorial.protocol": "imututorial.pipelines.protocol",
    "imututorial.viz.book_execute": "imututorial.booktools.execute",
    "imututorial.viz.book_viewer": "imututorial.booktools.viewer",
    "imututorial.viz.book_pages": "imututorial.booktools.pages",
}


class _Alias(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """A finder that answers for the old names and loads the new module in their place."""

    def find_spec(self, name, path=None, target=None):
        if name not in MOVED:
            return None
        return importlib.util.spec_from_loader(name, self)

    def create_module(self, spec):
        new = MOVED[spec.name]
        warnings.warn(
            f"{spec.name} is now {new}: the old name goes in the next release",
            DeprecationWarning,
            stacklevel=2,
        )
        module = importlib.import_module(new)
        self._real = module.__spec__  # importlib replaces __spec__ after this returns
        return module

    def exec_module(self, module):
        module.__spec__ = self._real  # the module keeps its own name and spec


def install() -> None:
    """Put the alias finder first on ``sys.meta_path`` (once)."""
    if not any(isinstance(f, _Alias) for f in sys.meta_path):
        sys.meta_path.insert(0, _Alias())
