"""The old module paths (before the layered layout) still reach the same module objects, with
one warning; nothing inside the repository uses them."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from imututorial._moved import MOVED
from tests.conftest import ROOT

OLD = re.compile(
    r"(?<![\w.])(" + "|".join(re.escape(o) for o in sorted(MOVED, key=len, reverse=True)) + r")\b"
)
FROM_OLD = re.compile(
    r"from imututorial(\.viz)? import \(?[^)\n]*\b("
    + "|".join(o.rsplit(".", 1)[1] for o in MOVED)
    + r")\b"
)


def _run(code: str) -> str:
    """Runs ``code`` in a fresh interpreter (the old names are imported there for the first
    time) and returns what it printed."""
    done = subprocess.run(
        [sys.executable, "-W", "always::DeprecationWarning", "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    )
    return done.stdout + done.stderr


def test_an_old_name_is_the_new_module():
    out = _run(
        """
        import importlib, warnings
        from unittest import mock
        from imututorial._moved import MOVED
        for old, moved in MOVED.items():
            parent, leaf = old.rsplit(".", 1)
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                a = importlib.import_module(old)
                b = getattr(importlib.import_module(parent), leaf, None)
                c = importlib.import_module(old)  # a second import warns no more
            new = importlib.import_module(moved)
            assert a is new and c is new and (b is None or b is new), (old, a, b, new)
            assert a.__name__ == a.__spec__.name == moved
            said = [str(w.message) for w in caught if w.category is DeprecationWarning]
            assert said == [f"{old} is now {moved}: the old name goes in the next release"], said
            name = next(n for n in vars(new) if not n.startswith("__"))
            with mock.patch(f"{old}.{name}", "patched"):
                assert getattr(new, name) == "patched"
            print("ok", old)
        """
    )
    assert out.split().count("ok") == len(MOVED), out


def test_importing_the_package_warns_about_nothing():
    out = _run(
        """
        import warnings
        warnings.simplefilter("error")
        import imututorial, imututorial.pipelines.reproduce, imututorial.cli
        print("ok")
        """
    )
    assert out.strip() == "ok", out


def _repository_files():
    listed = subprocess.run(
        ["git", "ls-files", "imututorial", "tests", "benchmarks", "book", "README.md",
         "DEVELOPERS.md", "Makefile", "_config.yml", "pyproject.toml", "data"],
        capture_output=True, text=True, cwd=ROOT, check=False,
    ).stdout.split()  # fmt: skip
    if not listed:
        pytest.skip("not a git checkout: the repository's own files cannot be listed")
    own = {Path(__file__).name, "_moved.py"}
    for name in listed:
        path = ROOT / name
        if path.name in own or not path.is_file():
            continue
        try:
            yield name, path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue


def test_nothing_in_the_repository_uses_an_old_path():
    found = []
    for name, text in _repository_files():
        for number, line in enumerate(text.splitlines(), 1):
            if OLD.search(line) or FROM_OLD.search(line):
                found.append(f"{name}:{number}: {line.strip()}")
    assert not found, "old module paths in use:\n" + "\n".join(found)


def test_the_new_modules_exist():
    for new in MOVED.values():
        assert importlib.util.find_spec(new) is not None, new
