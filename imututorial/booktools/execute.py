"""Execute the book's chapters in parallel before the build, and let the build use them.

Jupyter Book 1 (myst-nb) executes the chapters one after the other while it reads them, so a
build of this book keeps one core busy for minutes. This module splits that in two steps, which
``make book`` and ``make test`` run:

1. ``python -m imututorial.booktools.execute [--jobs N]`` executes every notebook chapter of
   ``_toc.yml``, ``N`` at a time (default: the cores this process may use, at most 4), each in
   its own folder with the timeout and ``allow_errors`` of ``_config.yml``, as myst-nb does, and
   stores each executed notebook in a jupyter-cache folder (``_build/.jupyter_cache``, emptied
   first), with a stamp of what the executions depended on (the package's code, ``_config.yml``,
   the files under ``data/``). Its first task compiles the methods' fast engines into numba's
   cache (:func:`imututorial.pipelines.speed.warm_engines`) while the other workers start on the
   chapters in the order of the table of contents (the first ones use no filter), so that the
   chapters load the compiled kernels instead of each compiling them. It prints a line per chapter;
   when a chapter fails it prints the cell's traceback, finishes the other chapters and exits with
   status 1, storing nothing of the failed chapter (``make`` then stops: no book is built).
2. The build runs with the environment variable ``IMUTUTORIAL_BOOK_EXECUTED`` naming that folder.
   This module is also a Sphinx extension (``_config.yml``, ``sphinx: extra_extensions``): with
   the variable set, it checks the stamp (a stale folder is refused) and switches myst-nb to its
   ``cache`` mode on that folder, so the build takes each chapter's outputs from step 1 (myst-nb
   matches them by the chapter's code cells). A chapter that is not there (its code changed
   since, or myst-nb read it differently) is executed by the build itself, and the extension
   then warns (a strict build fails). Without the variable the extension does nothing and
   ``execute_notebooks: force`` of ``_config.yml`` applies: every chapter runs during the
   build, one after the other.

myst-nb 1.4 in cache mode writes each chapter to ``_build/jupyter_execute/`` as it read it,
without outputs; at the end of the build, failed or not, the extension writes the executed
notebooks there instead (:func:`restore_executed`), so that folder holds the executed chapters
in both modes (tests/book/test_notebooks.py reads it). Either way every number of the book is
computed from the code and data it is published with.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path

from imututorial.errors import ConfigurationError

__all__ = [
    "ENV_VAR",
    "chapters",
    "execute_chapters",
    "inputs_stamp",
    "main",
    "restore_executed",
    "setup",
]

#: Environment variable naming the jupyter-cache folder filled by :func:`execute_chapters`.
ENV_VAR = "IMUTUTORIAL_BOOK_EXECUTED"
#: Where :func:`main` keeps the executed chapters, relative to the book's root.
DEFAULT_CACHE = Path("_build") / ".jupyter_cache"
#: The stamp file :func:`execute_chapters` writes into the cache folder.
STAMP_FILE = "imututorial-stamp.json"


def _toc_files(entries: list) -> list[str]:
    """The ``file`` entries of a table of contents list, depth first (sections included;
    ``glob`` and ``url`` entries name no single file and are left out)."""
    files = []
    for entry in entries or []:
        if "file" in entry:
            files.append(entry["file"])
        files += _toc_files(entry.get("sections", []))
        files += _toc_files(entry.get("chapters", []))
    return files


def chapters(root: str | Path = ".") -> list[Path]:
    """The pages of ``root/_toc.yml`` (root first, then the parts' chapters and their sections,
    in order) that are notebooks (their front matter has a ``kernelspec``)."""
    import yaml

    root = Path(root)
    toc = yaml.safe_load((root / "_toc.yml").read_text())
    files = [toc["root"], *_toc_files(toc.get("parts", [])), *_toc_files(toc.get("chapters", []))]
    paths = [root / f"{f}.md" if not Path(f).suffix else root / f for f in files]
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        raise ConfigurationError(f"{root / '_toc.yml'} lists chapters that do not exist: {missing}")
    return [p for p in paths if "kernelspec:" in p.read_text().split("\n---", 2)[0]]


def _execution_settings(root: Path) -> tuple[int, bool]:
    """(timeout in s, allow_errors) from the ``execute`` block of ``root/_config.yml``; the
    settings this module does not apply as myst-nb would are refused."""
    import yaml

    where = root / "_config.yml"
    execute = (yaml.safe_load(where.read_text()) or {}).get("execute", {})
    if execute.get("run_in_temp"):
        raise ConfigurationError(
            f"{where}: execute.run_in_temp is true; the chapters are executed in their own "
            "folder here (they write to book/_generated)"
        )
    if execute.get("exclude_patterns"):
        raise ConfigurationError(f"{where}: execute.exclude_patterns is not supported here")
    mode = execute.get("execute_notebooks", "force")
    if mode not in ("force", "cache", "auto"):
        raise ConfigurationError(
            f"{where}: execute.execute_notebooks is {mode!r}; executing the chapters before the "
            "build needs 'force' (or 'cache'/'auto')"
        )
    return int(execute.get("timeout", 30)), bool(execute.get("allow_errors", False))


def inputs_stamp(root: str | Path) -> dict[str, str]:
    """What the chapters' execution depends on besides their own code: the package
    (:func:`imututorial.pipelines.population.code_fingerprint`: its files and the numerical
    libraries' versions), ``root/_config.yml`` and the files under ``root/data`` (path, size and
    modification time; the recordings there are large)."""

    from imututorial.pipelines.population import code_fingerprint

    root = Path(root)
    data = hashlib.sha256()
    for f in sorted(p for p in (root / "data").rglob("*") if p.is_file()):
        st = f.stat()
        data.update(f"{f.relative_to(root).as_posix()} {st.st_size} {st.st_mtime_ns}\n".encode())
    config = hashlib.sha256((root / "_config.yml").read_bytes()).hexdigest()
    return {"code": code_fingerprint(), "config": config, "data": data.hexdigest()}


def _execute_one(path: str, timeout: int, allow_errors: bool) -> tuple[str, float, str | None]:
    """Execute chapter ``path`` in its folder as myst-nb does; (notebook JSON, seconds, the
    traceback or None). Runs in a worker process."""
    import nbformat
    from jupyter_cache.executors.utils import single_nb_execution
    from myst_nb.core.read import myst_nb_reader_plugin

    nb = myst_nb_reader_plugin(path)
    result = single_nb_execution(
        nb, cwd=str(Path(path).parent), timeout=timeout, allow_errors=allow_errors
    )
    return nbformat.writes(result.nb), result.time, result.exc_string


def _warm_up() -> tuple[str, float, str | None]:
    """Compile the fast engines into numba's cache; ("", seconds, the error or None). Runs in
    a worker process."""
    started = time.perf_counter()
    try:
        from imututorial.pipelines.speed import warm_engines

        warm_engines()
    except Exception as exc:  # the chapters then compile for themselves (and report errors)
        return "", time.perf_counter() - started, f"{type(exc).__name__}: {exc}"
    return "", time.perf_counter() - started, None


def _empty_cache_folder(cache_dir: Path) -> None:
    """Remove ``cache_dir`` if it is a jupyter-cache folder or empty; refuse anything else."""

    if not cache_dir.exists():
        return
    if not cache_dir.is_dir() or (
        any(cache_dir.iterdir()) and not (cache_dir / "global.db").is_file()
    ):
        raise ConfigurationError(
            f"cache folder {cache_dir}: exists and is not a jupyter-cache folder (no global.db); "
            "name a new or an earlier cache folder"
        )
    shutil.rmtree(cache_dir)


def _cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def execute_chapters(
    root: str | Path = ".",
    cache_dir: str | Path | None = None,
    jobs: int | None = None,
    out=None,
    warm_up: bool = True,
) -> dict[str, float | None]:
    """Execute every notebook chapter of the book at ``root``, ``jobs`` at a time (default: the
    cores this process may use, at most 4), in the order of the table of contents, into the
    jupyter-cache ``cache_dir`` (default ``root/_build/.jupyter_cache``; emptied first, and
    refused if it exists and is not one), after compiling the fast engines (``warm_up``, the
    first task; its failure is only reported). Writes :func:`inputs_stamp` and the chapters
    stored into the folder's ``imututorial-stamp.json``; progress lines go to ``out``
    (default standard output).

    Returns each chapter's execution time in seconds (``None`` for a chapter that failed; its
    traceback is written to ``out``).
    """

    import nbformat
    from jupyter_cache import get_cache
    from jupyter_cache.base import CacheBundleIn

    from imututorial.io.files import atomic_write_text

    out = sys.stdout if out is None else out
    root = Path(root).resolve()
    cache_dir = Path(cache_dir).resolve() if cache_dir is not None else root / DEFAULT_CACHE
    jobs = min(4, _cpu_count()) if jobs is None else jobs
    if jobs < 1:
        raise ConfigurationError(f"jobs={jobs}: expected a positive number of processes")
    timeout, allow_errors = _execution_settings(root)
    paths = chapters(root)
    _empty_cache_folder(cache_dir)
    cache_dir.mkdir(parents=True)
    stamp = inputs_stamp(root)
    cache = get_cache(cache_dir)
    seconds: dict[str, float | None] = {}
    started = time.perf_counter()
    print(f"Executing {len(paths)} chapters, {jobs} at a time, into {cache_dir}", file=out)
    with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn")) as pool:
        futures = {pool.submit(_warm_up): None} if warm_up else {}
        for p in paths:
            futures[pool.submit(_execute_one, str(p), timeout, allow_errors)] = p.relative_to(root)
        for future in as_completed(futures):
            try:
                text, took, error = future.result()
            except Exception as exc:  # the worker itself failed (kernel died, bad file)
                text, took, error = None, None, f"{type(exc).__name__}: {exc}"
            if futures[future] is None:
                what = f"failed ({error}); the chapters compile them" if error else "compiled"
                print(f"  {took or 0:6.1f} s  (the fast engines: {what})", file=out, flush=True)
                continue
            name = futures[future].as_posix()
            if error is not None:
                seconds[name] = None
                print(f"  FAILED  {name}\n{error}", file=out, flush=True)
                continue
            nb = nbformat.reads(text, as_version=4)
            cache.cache_notebook_bundle(
                CacheBundleIn(nb, str(root / name), data={"execution_seconds": took}),
                check_validity=False,
                overwrite=True,
            )
            seconds[name] = took
            print(f"  {took:6.1f} s  {name}", file=out, flush=True)
    wall = time.perf_counter() - started
    total = sum(s for s in seconds.values() if s is not None)
    print(f"Executed in {wall:.0f} s of wall time ({total:.0f} s of chapter time)", file=out)
    stored = sorted(k for k, v in seconds.items() if v is not None)
    stamp["chapters"] = stored
    atomic_write_text(cache_dir / STAMP_FILE, json.dumps(stamp, indent=1) + "\n")
    return seconds


def main(argv: list[str] | None = None) -> int:
    """Command line: execute the chapters (``--help``); status 1 when a chapter failed."""
    parser = argparse.ArgumentParser(
        prog="python -m imututorial.booktools.execute",
        description="Execute the book's chapters in parallel into a jupyter-cache folder; "
        f"then build with {ENV_VAR}=FOLDER so that the build uses them.",
    )
    parser.add_argument("--root", default=".", help="the book's root (with _toc.yml)")
    parser.add_argument(
        "--cache", default=None, help=f"cache folder (default ROOT/{DEFAULT_CACHE.as_posix()})"
    )
    parser.add_argument(
        "--jobs", type=int, default=None, help="chapters at a time (default: cores, at most 4)"
    )
    parser.add_argument(
        "--no-warm-up",
        action="store_true",
        help="do not compile the fast engines first (each chapter compiles what it uses)",
    )
    args = parser.parse_args(argv)
    try:
        seconds = execute_chapters(args.root, args.cache, args.jobs, warm_up=not args.no_warm_up)
    except ConfigurationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    failed = [k for k, v in seconds.items() if v is None]
    if failed:
        print(f"error: {len(failed)} chapter(s) failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


def restore_executed(output_folder: str | Path, cache_dir: str | Path) -> list[Path]:
    """Replace each notebook below ``output_folder`` that matches an execution stored in the
    jupyter-cache ``cache_dir`` by that execution (its code cells with their outputs), written
    atomically; returns the notebooks replaced. (Sphinx has copied its download files before
    this runs; the book offers no ``.ipynb`` download.)"""
    import nbformat
    from jupyter_cache import get_cache

    from imututorial.io.files import atomic_write_text

    cache = get_cache(cache_dir)
    replaced = []
    for path in sorted(Path(output_folder).rglob("*.ipynb")):
        nb = nbformat.read(path, as_version=4)
        try:
            _, merged = cache.merge_match_into_notebook(nb)
        except KeyError:  # not a stored execution (the chapter changed since, or no chapter)
            continue
        atomic_write_text(path, nbformat.writes(merged))
        replaced.append(path)
    return replaced


def _read_stamp(folder: Path) -> dict:

    try:
        return json.loads((folder / STAMP_FILE).read_text())
    except (OSError, ValueError) as exc:
        raise ConfigurationError(
            f"{ENV_VAR}={folder}: no readable {STAMP_FILE} there ({exc}); run "
            "`python -m imututorial.booktools.execute` first, or unset the variable"
        ) from None


def _on_config_inited(app, config) -> None:
    folder = os.environ.get(ENV_VAR)
    if not folder:
        return
    path = Path(folder).resolve()
    if not (path / "global.db").is_file():
        raise ConfigurationError(
            f"{ENV_VAR}={folder}: {path} is not a jupyter-cache folder (no global.db); run "
            "`python -m imututorial.booktools.execute` first, or unset the variable"
        )
    stamp = _read_stamp(path)
    now = inputs_stamp(app.srcdir)
    stale = [k for k in now if stamp.get(k) != now[k]]
    if stale:
        raise ConfigurationError(
            f"{ENV_VAR}={folder}: the chapters there were executed with other inputs "
            f"({', '.join(stale)} changed since); run `python -m imututorial.booktools.execute` "
            "again, or unset the variable"
        )
    config.nb_execution_mode = "cache"
    config.nb_execution_cache_path = str(path)


def _on_build_finished(app, exception) -> None:
    if not os.environ.get(ENV_VAR):
        return
    from jupyter_cache import get_cache
    from sphinx.util import logging

    config = getattr(app.env, "mystnb_config", None)
    if config is None:  # the build failed before myst-nb was set up
        return
    cache_dir = Path(config.execution_cache_path)
    restore_executed(config.output_folder, cache_dir)  # also after a failed build
    if exception is not None:
        return
    stored = len(_read_stamp(cache_dir).get("chapters", []))
    records = len(get_cache(cache_dir).list_cache_records())
    if records > stored:
        logging.getLogger(__name__).warning(
            f"{records - stored} chapter(s) were executed by the build itself, not taken from "
            f"{cache_dir}: their code changed after `python -m imututorial.booktools.execute`, "
            "or myst-nb read them differently (see 'Executing notebook' above)"
        )


def setup(app):
    """Register the extension (Sphinx entry point)."""
    app.connect("config-inited", _on_config_inited)
    app.connect("build-finished", _on_build_finished)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}


if __name__ == "__main__":
    sys.exit(main())
