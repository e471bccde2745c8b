"""Every public module keeps the public names it had before the package took its layered layout
(``tests/data/public_names.csv``, frozen then): while the old paths are kept, moving or splitting
a module must not drop a name a user imports. A name may be added; dropping one means changing
the frozen copy on purpose."""

from __future__ import annotations

import csv
import importlib
from collections import defaultdict

import pytest

from tests.conftest import ROOT

FROZEN = ROOT / "tests" / "data" / "public_names.csv"


def _frozen() -> dict[str, set[str]]:
    names = defaultdict(set)
    with FROZEN.open(newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            names[row["module"]].add(row["name"])
    return names


@pytest.mark.parametrize("module", sorted(_frozen()))
def test_a_public_module_keeps_its_names(module):
    mod = importlib.import_module(module)
    expected = _frozen()[module]
    listed = set(getattr(mod, "__all__", expected))
    missing = sorted(n for n in expected if n not in listed or not hasattr(mod, n))
    assert not missing, f"{module} lost {missing}"
