"""Execute the book's chapters in parallel before the build, and let the build use them.

Jupyter Book 1 (myst-nb) executes the chapters one after the other while it reads them, so a
build of this book keeps one core busy for minutes. This module splits that in two steps, which
``make book`` and ``make test`` run:

1. ``python -m imututorial.viz.book_execute [--jobs N]`` executes every notebook chapter of
   ``_toc.yml``, ``N`` at a time (default: the machine's cores, at most 4), each in its own folder
   with the timeout of ``_config.yml``, exactly as myst-nb would, and stores each executed
   notebook in a jupyter-cache folder (``_build/.jupyter_cache``, emptied first). Its first task
   compiles the methods' fast engines into numba's cache (:func:`imututorial.speed.warm_engines`)
   while the other workers start on the chapters (the first in the table of contents use no
   filter), so that the chapters load the compiled kernels instead of each compiling them. It
   prints a line per chapter, and when a chapter fails it prints the cell's traceback, goes on
   with the others and exits with status 1: nothing of a failed chapter is stored.
2. The build runs with the environment variable ``IMUTUTORIAL_BOOK_EXECUTED`` naming that folder.
   This module is also a Sphinx extension (``_config.yml``, ``sphinx: extra_extensions``): with
   the variable set, it switches myst-nb to its ``cache`` mode on that folder, so the build takes
   each chapter's outputs from step 1 (it matches them by the chapter's code cells); a chapter
   whose code changed since is executed by the build itself. Without the variable the extension
   does nothing and ``execute_notebooks: force`` of ``_config.yml`` applies: every chapter runs
   during the build, as before. myst-nb 1.4 in cache mode writes each chapter to
   ``_build/jupyter_execute/`` as it read it, without outputs; at the end of the build the
   extension writes the executed notebooks there instead (:func:`restore_executed`), so that
   folder holds the executed chapters in both modes (tests/test_notebooks.py reads it).

Either way every number of the book is computed by the build command that publishes it; the
cache lives for one build (``make`` empties it first).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from imututorial.errors import ConfigurationError

__all__ = ["ENV_VAR", "chapters", "execute_chapters", "main", "restore_executed", "setup"]

#: Environment variable naming the jupyter-cache folder filled by :func:`execute_chapters`.
ENV_VAR = "IMUTUTORIAL_BOOK_EXECUTED"
#: Where :func:`main` keeps the executed chapters, relative to the book's root.
DEFAULT_CACHE = Path("_build") / ".jupyter_cache"
#: jupyter-cache reader of MyST text notebooks (myst-nb's plugin; the build reads them alike).
_MYST_READER = {"name": "myst_nb_md", "type": "plugin"}


def chapters(root: str | Path = ".") -> list[Path]:
    """The chapters of ``root/_toc.yml`` (root first, then each part's chapters in order) that
    are notebooks (their front matter has a ``kernelspec``)."""
    import yaml

    root = Path(root)
    toc = yaml.safe_load((root / "_toc.yml").read_text())
    files = [toc["root"]] + [c["file"] for part in toc.get("parts", []) for c in part["chapters"]]
    paths = [root / f"{f}.md" for f in files]
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        raise ConfigurationError(f"{root / '_toc.yml'} lists chapters that do not exist: {missing}")
    return [p for p in paths if "kernelspec:" in p.read_text().split("\n---", 2)[0]]


def _execution_settings(root: Path) -> tuple[int, bool]:
    """(timeout in s, allow_errors) from the ``execute`` block of ``root/_config.yml``."""
    import yaml

    execute = (yaml.safe_load((root / "_config.yml").read_text()) or {}).get("execute", {})
    if execute.get("run_in_temp"):
        raise ConfigurationError(
            f"{root / '_config.yml'}: execute.run_in_temp is true; the chapters are executed in "
            "their own folder here (they write to book/_generated)"
        )
    return int(execute.get("timeout", 30)), bool(execute.get("allow_errors", False))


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
        from imututorial.speed import warm_engines

        warm_engines()
    except Exception as exc:  # the chapters then compile for themselves (and report errors)
        return "", time.perf_counter() - started, f"{type(exc).__name__}: {exc}"
    return "", time.perf_counter() - started, None


def execute_chapters(
    root: str | Path = ".",
    cache_dir: str | Path | None = None,
    jobs: int | None = None,
    out=sys.stdout,
    warm_up: bool = True,
) -> dict[str, float | None]:
    """Execute every notebook chapter of the book at ``root``, ``jobs`` at a time, into the
    jupyter-cache ``cache_dir`` (default ``root/_build/.jupyter_cache``; emptied first), after
    compiling the fast engines (``warm_up``, the first task; its failure is only reported).

    Returns each chapter's execution time in seconds (``None`` for a chapter that failed; its
    traceback is written to ``out``). Chapters are started in the order of the table of
    contents, the longest of the previous run (``cache_dir/../book-execution-seconds.json``)
    first when that file exists.
    """
    import json
    import shutil
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from multiprocessing import get_context

    import nbformat
    from jupyter_cache import get_cache
    from jupyter_cache.base import CacheBundleIn

    from imututorial.io_utils import atomic_write_text

    root = Path(root).resolve()
    cache_dir = Path(cache_dir) if cache_dir is not None else root / DEFAULT_CACHE
    jobs = min(4, os.cpu_count() or 1) if jobs is None else jobs
    if jobs < 1:
        raise ConfigurationError(f"jobs={jobs}: expected a positive number of processes")
    timeout, allow_errors = _execution_settings(root)
    paths = chapters(root)
    history = cache_dir.parent / "book-execution-seconds.json"
    if history.is_file():
        before = json.loads(history.read_text())
        paths.sort(key=lambda p: -(before.get(p.relative_to(root).as_posix()) or 0.0))
    shutil.rmtree(cache_dir, ignore_errors=True)
    cache_dir.mkdir(parents=True)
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
    done = {k: v for k, v in seconds.items() if v is not None}
    atomic_write_text(history, json.dumps(dict(sorted(done.items())), indent=1) + "\n")
    return seconds


def main(argv: list[str] | None = None) -> int:
    """Command line: execute the chapters (``--help``); status 1 when a chapter failed."""
    parser = argparse.ArgumentParser(
        prog="python -m imututorial.viz.book_execute",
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
    atomically; returns the notebooks replaced."""
    import nbformat
    from jupyter_cache import get_cache

    from imututorial.io_utils import atomic_write_text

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


def _on_build_finished(app, exception) -> None:
    if exception is not None or not os.environ.get(ENV_VAR):
        return
    config = app.env.mystnb_config
    restore_executed(config.output_folder, config.execution_cache_path)


def _on_config_inited(app, config) -> None:
    folder = os.environ.get(ENV_VAR)
    if not folder:
        return
    path = Path(folder).resolve()
    if not (path / "global.db").is_file():
        raise ConfigurationError(
            f"{ENV_VAR}={folder}: {path} is not a jupyter-cache folder (no global.db); run "
            "`python -m imututorial.viz.book_execute` first, or unset the variable"
        )
    config.nb_execution_mode = "cache"
    config.nb_execution_cache_path = str(path)


def setup(app):
    """Register the extension (Sphinx entry point)."""
    app.connect("config-inited", _on_config_inited)
    app.connect("build-finished", _on_build_finished)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}


if __name__ == "__main__":
    sys.exit(main())
