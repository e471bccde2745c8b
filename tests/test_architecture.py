"""The package's layout rules, read from the code by ``ast`` (no import of the package's modules).

The rules (``book/api.md`` groups the modules the same way):

1. **Layers, low to high**: core (``errors``, ``conventions``, ``arm``) → ``rotations`` → ``io`` →
   {``calibration`` | ``twin`` | ``evaluation``} → ``methods`` → ``viz`` → ``pipelines`` →
   {``booktools`` | ``exercises`` | ``course``} → ``cli``. A module imports its own package and
   lower layers only; the rooms inside ``{ }`` never import each other.
2. **Forbidden pairs**: ``methods``, ``calibration`` and ``evaluation`` never import ``twin`` (a
   method knows only what a real user knows); ``methods`` never imports ``evaluation`` (a method
   never sees the reference); rerun and matplotlib only in ``viz``, ``pipelines`` and
   ``booktools``; numba only under ``methods``.
3. **No import cycle**, even inside one package.
4. **No private name across a package boundary**: a private *name* (``from x import _y``,
   ``x._y``) only between the modules of one package; a private *module or package*
   (``methods._kernels``) only from inside the package that holds it.
5. **Imports inside functions** only for a method's dispatch to its ``_fast`` engine, the
   commands of ``cli``, and heavy libraries: third-party ones (``HEAVY``) and the rooms of ours
   that are slow to import (``SLOW_ROOMS``, measured), from another room.

Each violation prints as ``file:line → target``. ``ALLOWED`` holds the violations that are
known and not yet mended: it may only shrink (an entry that is no longer a violation fails the
test, so that it is taken out), and it ends empty.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

from tests.conftest import ROOT

PACKAGE = ROOT / "imututorial"

#: Rooms, low to high; rooms with the same number are siblings and never import each other.
LAYERS = {
    "imututorial": 0,  # the package's face: version, exception root, the moved-name aliases
    "imututorial._moved": 0,
    "imututorial.errors": 0,
    "imututorial.conventions": 0,
    "imututorial.arm": 0,
    "imututorial.rotations": 1,
    "imututorial.io": 2,
    "imututorial.calibration": 3,
    "imututorial.twin": 3,
    "imututorial.evaluation": 3,
    "imututorial.methods": 4,
    "imututorial.viz": 5,
    "imututorial.pipelines": 6,
    "imututorial.booktools": 7,
    "imututorial.exercises": 7,
    "imututorial.course": 7,
    "imututorial.cli": 8,
}
FORBIDDEN = {
    "imututorial.methods": ("imututorial.twin", "imututorial.evaluation"),
    "imututorial.calibration": ("imututorial.twin",),
    "imututorial.evaluation": ("imututorial.twin",),
}
#: Third-party libraries allowed only in some rooms.
ONLY_IN = {
    "rerun": ("imututorial.viz", "imututorial.pipelines", "imututorial.booktools"),
    "matplotlib": ("imututorial.viz", "imututorial.pipelines", "imututorial.booktools"),
    "numba": ("imututorial.methods",),
}
#: Third-party libraries that may be imported inside a function anywhere (they are heavy).
HEAVY = {
    "numba", "rerun", "matplotlib", "vqf", "imufusion", "ahrs", "requests", "pooch",
    "joblib", "dask", "distributed", "scipy", "pandas", "tqdm", "nbformat", "nbclient",
    "jupyter_cache", "sphinx", "docutils", "IPython", "myst_nb", "filterpy", "psutil",
    "nbgrader", "traitlets", "alembic",
}  # fmt: skip

#: Rooms of ours that are slow to import, so that a function may import them when it needs them
#: (rule 5, as for the heavy third-party libraries), keeping the importer light. Seconds to import
#: each after numpy and ``imututorial``, best of three, measured when the rule was written:
#: methods 0.9 (filterpy, scipy.stats; any method module imports the registry), twin 0.5
#: (scipy), viz 0.4-0.8 (matplotlib, rerun), pipelines 0.4-1.3 (they import the methods). The
#: others (calibration 0.04, calibration.camera 0.04, io.datasets 0.08) are imported at the top.
SLOW_ROOMS = {
    "imututorial.methods",
    "imututorial.twin",
    "imututorial.viz",
    "imututorial.pipelines",
}

#: Known violations, ``importer → target`` (see the module docstring): may only shrink.
ALLOWED: set[str] = set()


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def package_of(module: str) -> str:
    """The package a module's relative imports start from (a package's ``__init__``: itself)."""
    if MODULES[module].name == "__init__.py":
        return module
    return module.rpartition(".")[0]


def room(module: str) -> str:
    """The longest key of ``LAYERS`` that names the module or a package holding it."""
    name = "imututorial.cli" if module == "imututorial.__main__" else module
    while name not in LAYERS:
        if "." not in name:
            raise AssertionError(f"{module} is in no room of LAYERS")
        name = name.rpartition(".")[0]
    return name


class Import:
    def __init__(self, importer, line, target, name, in_function, type_only):
        self.importer, self.line, self.target, self.name = importer, line, target, name
        self.in_function, self.type_only = in_function, type_only

    @property
    def where(self) -> str:
        return f"{MODULES[self.importer].relative_to(ROOT)}:{self.line}"


def _resolve(importer: str, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = package_of(importer).split(".")
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, node.module] if node.module else base)


def _imports(module: str) -> list[Import]:
    tree = ast.parse(MODULES[module].read_text(encoding="utf-8"))
    found: list[Import] = []

    def visit(node, in_function, type_only):
        for child in ast.iter_child_nodes(node):
            func = in_function or isinstance(
                child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda
            )
            typing = type_only or (
                isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test)
            )
            if isinstance(child, ast.Import):
                for alias in child.names:
                    found.append(Import(module, child.lineno, alias.name, None, func, typing))
            elif isinstance(child, ast.ImportFrom):
                target = _resolve(module, child)
                for alias in child.names:
                    sub = f"{target}.{alias.name}"
                    if sub in MODULES:  # ``from package import module``
                        found.append(Import(module, child.lineno, sub, None, func, typing))
                    else:
                        found.append(Import(module, child.lineno, target, alias.name, func, typing))
            visit(child, func, typing)

    visit(tree, False, False)
    # ``alias._private`` on a module bound by an import
    bound = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.asname:
                    bound[a.asname] = a.name
        elif isinstance(node, ast.ImportFrom):
            target = _resolve(module, node)
            for a in node.names:
                if f"{target}.{a.name}" in MODULES:
                    bound[a.asname or a.name] = f"{target}.{a.name}"
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id in bound
            and _private(node.attr)
        ):
            found.append(Import(module, node.lineno, bound[node.value.id], node.attr, False, False))
    return found


def _private(name: str | None) -> bool:
    return bool(name) and name.startswith("_") and not name.startswith("__")


IMPORTS = [imp for module in MODULES for imp in _imports(module)]
OURS = [imp for imp in IMPORTS if imp.target.split(".")[0] == "imututorial"]


def _known(target: str) -> str:
    """The module an import reaches (a name imported from a module: that module)."""
    name = target
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name


def _check(rule: str, pairs: list[tuple[str, Import]]) -> None:
    """Fails on a violation not in ``ALLOWED`` and on an entry of ``ALLOWED`` that is mended."""
    violations = {f"{rule} :: {what}".replace("imututorial.", ""): imp for what, imp in pairs}
    new = sorted(f"{imp.where} → {what}" for what, imp in violations.items() if what not in ALLOWED)
    gone = sorted(e for e in ALLOWED if e.startswith(f"{rule} :: ") and e not in violations)
    assert not new, "new violations:\n  " + "\n  ".join(new)
    assert not gone, "mended, take out of ALLOWED:\n  " + "\n  ".join(gone)


def test_every_module_is_in_a_room():
    for module in MODULES:
        room(module)


def test_layers_point_down():
    bad = []
    for imp in OURS:
        target = _known(imp.target)
        a, b = room(imp.importer), room(target)
        if a == b or LAYERS[a] > LAYERS[b] or LAYERS[a] == LAYERS[b] == 0:
            continue  # own room, a lower layer, or core to core
        bad.append((f"{imp.importer} → {target}", imp))
    _check("layers", bad)


def test_forbidden_pairs():
    bad = []
    for imp in IMPORTS:
        a = room(imp.importer)
        top = imp.target.split(".")[0]
        if imp.target.startswith("imututorial"):
            b = room(_known(imp.target))
            if b in FORBIDDEN.get(a, ()):
                bad.append((f"{imp.importer} → {b}", imp))
        elif top in ONLY_IN and not any(a.startswith(r) for r in ONLY_IN[top]):
            bad.append((f"{imp.importer} → {top}", imp))
    _check("forbidden", bad)


def test_no_cycles():
    graph = defaultdict(set)
    lines = {}
    for imp in OURS:
        target = _known(imp.target)
        if target != imp.importer and target != "imututorial":
            graph[imp.importer].add(target)
            lines.setdefault((imp.importer, target), imp)
    # Tarjan's strongly connected components
    index, low, stack, on, cycles = {}, {}, [], set(), []

    def strong(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(comp)

    for v in list(MODULES):
        if v not in index:
            strong(v)
    bad = []
    for comp in cycles:
        for a in sorted(comp):
            for b in sorted(graph[a] & comp):
                bad.append((f"{a} → {b}", lines[(a, b)]))
    _check("cycle", bad)


def test_no_private_name_crosses_a_package():
    bad = []
    for imp in OURS:
        importer_pkg = package_of(imp.importer)
        target = _known(imp.target)
        # a private module or package: only from inside the package that holds it
        parts = target.split(".")
        for i, part in enumerate(parts):
            holder = ".".join(parts[:i])
            if _private(part) and not (
                importer_pkg == holder or importer_pkg.startswith(holder + ".")
            ):
                bad.append((f"{imp.importer} → {target}", imp))
                break
        # a private name: only from a private part of one's own package (``_engine``, ...)
        part = target.rpartition(".")[2]
        if _private(imp.name) and not (_private(part) and package_of(target) == importer_pkg):
            bad.append((f"{imp.importer} → {target}.{imp.name}", imp))
    _check("private", bad)


def test_imports_inside_functions_are_the_allowed_kinds():
    bad = []
    for imp in IMPORTS:
        if not imp.in_function or imp.type_only:
            continue
        if room(imp.importer) == "imututorial.cli":
            continue  # inside a command's ``run`` (so that ``imututorial --help`` starts fast)
        top = imp.target.split(".")[0]
        if top != "imututorial":
            if top in HEAVY or top not in _stdlib_and_numpy():
                continue
            bad.append((f"{imp.importer} → {top}", imp))
            continue
        target = _known(imp.target)
        a = room(imp.importer)
        if a == "imututorial.methods" and ("._fast" in target or "._kernels" in target):
            continue  # a method's dispatch to its compiled engine (and the compiled QUEST)
        if room(target) in SLOW_ROOMS and (
            room(target) != a or _other_pipeline(imp.importer, target)
        ):
            continue  # a room that is slow to import, from another room (or another pipeline)
        if a in ("imututorial.cli", "imututorial.booktools"):
            continue
        bad.append((f"{imp.importer} → {target}", imp))
    _check("lazy", bad)


def _other_pipeline(importer: str, target: str) -> bool:
    """Whether two modules are different pipelines (each slow to import: they import the
    methods), so that one may import the other when it needs it."""
    top = [m.split(".")[:3] for m in (importer, target)]
    return top[0][:2] == top[1][:2] == ["imututorial", "pipelines"] and top[0] != top[1]


def _stdlib_and_numpy():
    import sys

    return {*sys.stdlib_module_names, "numpy"}


def test_allowed_entries_name_a_known_rule():
    rules = {"layers", "forbidden", "cycle", "private", "lazy"}
    assert all(entry.split(" :: ")[0] in rules for entry in ALLOWED)


#: A function's and a module's length limits, in lines (docstrings and comments count: they are
#: what a reader scrolls). The compiled loops (``@njit``) have their own, higher limit: a
#: filter's per-sample loop reads best as one body.
FUNCTION_LINES = 100
COMPILED_FUNCTION_LINES = 300
MODULE_LINES = 900

#: The filters' own per-sample loops in the reference engines (the filterpy code the chapters
#: read): like the compiled loops, one body, under the compiled limit.
FILTER_LOOPS = {
    "imututorial/methods/m3_complementary/_reference.py:_loop_aided",
    "imututorial/methods/m4_chain_ekf/_reference.py:loop",
}

#: Known functions and modules over the limits (``path:name`` / ``path``): may only shrink.
LONG: set[str] = set()


def _compiled(node: ast.AST) -> bool:
    return any("njit" in ast.unparse(d) or "jit" in ast.unparse(d) for d in node.decorator_list)


def _long_functions() -> dict[str, str]:
    found = {}
    for path in MODULES.values():
        text = path.read_text(encoding="utf-8")
        tree = ast.parse(text)
        rel = path.relative_to(ROOT).as_posix()
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                lines = node.end_lineno - node.lineno + 1
                loop = _compiled(node) or f"{rel}:{node.name}" in FILTER_LOOPS
                limit = COMPILED_FUNCTION_LINES if loop else FUNCTION_LINES
                if lines > limit:
                    found[f"{rel}:{node.name}"] = (
                        f"{rel}:{node.lineno} {node.name} ({lines} > {limit})"
                    )
        lines = len(text.splitlines())
        if lines > MODULE_LINES and "njit" not in text:
            found[rel] = f"{rel} ({lines} lines > {MODULE_LINES})"  # a module
    return found


def test_functions_and_modules_a_screen_or_two_long():
    found = _long_functions()
    new = sorted(where for key, where in found.items() if key not in LONG)
    gone = sorted(key for key in LONG if key not in found)
    assert not new, "too long (split into named steps):\n  " + "\n  ".join(new)
    assert not gone, "mended, take out of LONG:\n  " + "\n  ".join(gone)
    for key in FILTER_LOOPS:  # each exemption still names a loop over the plain limit
        path, name = key.split(":")
        tree = ast.parse((ROOT / path).read_text(encoding="utf-8"))
        sizes = [n.end_lineno - n.lineno + 1 for n in ast.walk(tree)
                 if isinstance(n, ast.FunctionDef) and n.name == name]  # fmt: skip
        assert sizes and max(sizes) > FUNCTION_LINES, f"take {key} out of FILTER_LOOPS"


def test_the_complexity_ratchet_lists_only_todays_offenders():
    """ruff's C901 (complexity over 15) and PLR0915 (over 60 statements) are on, with the files
    that still have such a function named in ``pyproject.toml``'s per-file ignores: a file that no
    longer needs its entry must lose it (the list may only shrink). The compiled loops
    (``methods/*/_fast.py``, ``methods/_kernels``) are exempt: their limit is the length above."""
    import shutil
    import subprocess
    import sys
    import tomllib

    ruff = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
    if ruff is None:
        import pytest

        pytest.skip("ruff is not installed beside this interpreter")
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    lint = config["tool"]["ruff"]["lint"]
    assert {"C901", "PLR0915"} <= set(lint["select"])
    listed = {
        path
        for path, codes in lint.get("per-file-ignores", {}).items()
        if {"C901", "PLR0915"} & set(codes) and "*" not in path
    }
    found = subprocess.run(
        [ruff, "check", "--select", "C901,PLR0915", "--output-format", "concise", "--no-cache",
         "--config", "lint.per-file-ignores = {}", "imututorial"],
        capture_output=True, text=True, cwd=ROOT, check=False,
    ).stdout  # fmt: skip
    offenders = {
        line.split(":", 1)[0]
        for line in found.splitlines()
        if line.startswith("imututorial/") and "/_fast.py:" not in line and "/_kernels/" not in line
    }
    assert not offenders - listed, f"new offenders: {sorted(offenders - listed)}"
    mended = sorted(listed - offenders)
    assert not mended, f"mended, take out of per-file-ignores: {mended}"
