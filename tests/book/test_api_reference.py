"""The API reference chapter (book/api.md) covers every public module of the package.

Its pages are generated from the docstrings by Sphinx autosummary when the book is built
(into the git-ignored ``book/_api``); this test keeps the list of modules true.
"""

from __future__ import annotations

import importlib
import pkgutil
import re

import yaml

import imututorial
from tests.conftest import ROOT

API = ROOT / "book" / "api.md"
#: Modules left out of the reference on purpose (shadowed by a function of the same name:
#: ``imututorial.twin.simulate`` is the function; its module's public names are re-exported
#: by ``imututorial.twin``).
NOT_LISTED = {"imututorial.__main__", "imututorial.twin.simulate"}


def _public_modules() -> set[str]:
    out = set()
    for info in pkgutil.walk_packages(imututorial.__path__, "imututorial."):
        if not any(part.startswith("_") for part in info.name.split(".")[1:]):
            out.add(info.name)
    return out


def _listed() -> list[str]:
    text = API.read_text()
    blocks = re.findall(
        r"```\{eval-rst\}\n\.\. autosummary::\n   :toctree: _api\n\n(.*?)```", text, re.S
    )
    return [line.strip() for block in blocks for line in block.splitlines() if line.strip()]


def test_every_public_module_is_in_the_reference():
    listed = _listed()
    assert len(listed) == len(set(listed)), "a module is listed twice"
    assert set(listed) == _public_modules() - NOT_LISTED
    for name in listed:
        importlib.import_module(name)  # autodoc imports it


def test_reference_pages_are_built_not_committed():
    toc = yaml.safe_load((ROOT / "_toc.yml").read_text())
    chapters = [c for part in toc["parts"] for c in part["chapters"]]
    api = next(c for c in chapters if c["file"] == "book/api")
    assert api["sections"] == [{"glob": "book/_api/*"}]
    assert "book/_api/" in (ROOT / ".gitignore").read_text().splitlines()
    assert "{doc}`conventions`" in API.read_text()  # the conventions page is linked
    config = yaml.safe_load((ROOT / "_config.yml").read_text())["sphinx"]
    assert {"sphinx.ext.autodoc", "sphinx.ext.autosummary", "sphinx.ext.napoleon"} <= set(
        config["extra_extensions"]
    )
    assert config["config"]["autosummary_generate"] is True
