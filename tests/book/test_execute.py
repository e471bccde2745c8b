"""The chapters executed in parallel before the build (imututorial.booktools.execute): on a
small book of two chapters, one of which fails, in two worker processes."""

from __future__ import annotations

import io
import json
from pathlib import Path
from types import SimpleNamespace

import pytest

from imututorial.booktools import execute as book_execute
from imututorial.errors import ConfigurationError
from tests.conftest import ROOT

FRONT = """---
jupytext:
  text_representation:
    format_name: myst
kernelspec:
  display_name: Python 3
  language: python
  name: python3
---
"""


def _book(root: Path, cells: dict[str, str]) -> Path:
    """A book at ``root``: a root page (not a notebook) and one notebook chapter per entry."""
    (root / "book").mkdir(parents=True)
    (root / "book" / "intro.md").write_text("# Intro\n\nNo code here.\n")
    for name, code in cells.items():
        text = f"{FRONT}# {name}\n\n```{{code-cell}} ipython3\n{code}\n```\n"
        (root / "book" / f"{name}.md").write_text(text)
    chapters = "\n".join(f"      - file: book/{n}" for n in cells)
    (root / "_toc.yml").write_text(
        f"format: jb-book\nroot: book/intro\nparts:\n  - caption: C\n    chapters:\n{chapters}\n"
    )
    (root / "_config.yml").write_text("execute:\n  timeout: 60\n  run_in_temp: false\n")
    return root


@pytest.fixture(scope="module")
def small_book(tmp_path_factory):
    root = _book(
        tmp_path_factory.mktemp("book"),
        {
            "good": "from pathlib import Path\nPath('here.txt').write_text('x')\nprint(6 * 7)",
            "bad": "raise ValueError('this chapter is broken')",
        },
    )
    out = io.StringIO()
    seconds = book_execute.execute_chapters(root, jobs=2, out=out, warm_up=False)
    return root, seconds, out.getvalue()


def test_chapters_are_the_notebooks_of_the_toc_in_order(small_book):
    root, _, _ = small_book
    assert [p.name for p in book_execute.chapters(root)] == ["good.md", "bad.md"]


def test_a_missing_chapter_is_refused(tmp_path):
    root = _book(tmp_path, {"good": "1"})
    (root / "book" / "good.md").unlink()
    with pytest.raises(ConfigurationError, match=r"_toc.yml.*do not exist.*good\.md"):
        book_execute.chapters(root)


def test_run_in_temp_is_refused(tmp_path):
    root = _book(tmp_path, {"good": "1"})
    (root / "_config.yml").write_text("execute:\n  run_in_temp: true\n")
    with pytest.raises(ConfigurationError, match="run_in_temp"):
        book_execute.execute_chapters(root, jobs=1, out=io.StringIO(), warm_up=False)


def test_the_good_chapter_is_executed_in_its_folder_and_cached(small_book):
    from jupyter_cache import get_cache
    from myst_nb.core.read import myst_nb_reader_plugin

    root, seconds, out = small_book
    assert seconds["book/good.md"] > 0
    assert (root / "book" / "here.txt").read_text() == "x"  # cwd: the chapter's folder
    cache = get_cache(root / book_execute.DEFAULT_CACHE)
    # the build's lookup: the chapter read as myst-nb reads it matches the stored execution
    record = cache.match_cache_notebook(myst_nb_reader_plugin(str(root / "book" / "good.md")))
    nb = cache.get_cache_bundle(record.pk).nb
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code[0].outputs[0]["text"].strip() == "42"
    assert "book/good.md" in out


def test_a_failing_chapter_is_reported_not_cached(small_book):
    from jupyter_cache import get_cache
    from myst_nb.core.read import myst_nb_reader_plugin

    root, seconds, out = small_book
    assert seconds["book/bad.md"] is None
    assert "FAILED  book/bad.md" in out and "this chapter is broken" in out
    cache = get_cache(root / book_execute.DEFAULT_CACHE)
    with pytest.raises(KeyError):
        cache.match_cache_notebook(myst_nb_reader_plugin(str(root / "book" / "bad.md")))
    stamp = json.loads((root / book_execute.DEFAULT_CACHE / book_execute.STAMP_FILE).read_text())
    assert stamp["chapters"] == ["book/good.md"]
    assert {k: stamp[k] for k in ("code", "config", "data")} == book_execute.inputs_stamp(root)


def test_main_exits_1_when_a_chapter_fails(tmp_path, capsys):
    root = _book(tmp_path, {"bad": "1 / 0"})
    assert book_execute.main(["--root", str(root), "--jobs", "1", "--no-warm-up"]) == 1
    assert "1 chapter(s) failed: book/bad.md" in capsys.readouterr().err
    assert book_execute.main(["--root", str(root), "--jobs", "0"]) == 2


def test_a_folder_that_is_not_a_cache_is_not_emptied(tmp_path):
    root = _book(tmp_path, {"good": "1"})
    with pytest.raises(ConfigurationError, match="not a jupyter-cache folder"):
        book_execute.execute_chapters(root, cache_dir=root / "book", jobs=1, warm_up=False)
    assert (root / "book" / "good.md").is_file()


def test_the_build_uses_the_cache_only_when_told(small_book, monkeypatch):
    root, _, _ = small_book
    app = SimpleNamespace(srcdir=str(root))
    config = SimpleNamespace(nb_execution_mode="force", nb_execution_cache_path="")
    monkeypatch.delenv(book_execute.ENV_VAR, raising=False)
    book_execute._on_config_inited(app, config)
    assert config.nb_execution_mode == "force"
    monkeypatch.setenv(book_execute.ENV_VAR, str(root / "book"))
    with pytest.raises(ConfigurationError, match="not a jupyter-cache folder"):
        book_execute._on_config_inited(app, config)
    monkeypatch.setenv(book_execute.ENV_VAR, str(root / book_execute.DEFAULT_CACHE))
    (root / "data").mkdir()
    (root / "data" / "new.csv").write_text("a\n1\n")  # the inputs changed since
    try:
        with pytest.raises(ConfigurationError, match=r"other inputs \(data changed"):
            book_execute._on_config_inited(app, config)
    finally:
        (root / "data" / "new.csv").unlink()
        (root / "data").rmdir()
    assert config.nb_execution_mode == "force"
    book_execute._on_config_inited(app, config)
    assert config.nb_execution_mode == "cache"
    assert Path(config.nb_execution_cache_path) == (root / book_execute.DEFAULT_CACHE).resolve()


def test_restore_executed_writes_the_stored_execution(small_book, tmp_path):
    """What the build leaves in jupyter_execute/ in cache mode (the chapter as read, no
    outputs) is replaced by the execution stored in the cache; other notebooks stay."""
    import nbformat
    from myst_nb.core.read import myst_nb_reader_plugin

    root, _, _ = small_book
    folder = tmp_path / "jupyter_execute" / "book"
    folder.mkdir(parents=True)
    for name in ("good", "bad"):
        nb = myst_nb_reader_plugin(str(root / "book" / f"{name}.md"))
        nbformat.write(nb, folder / f"{name}.ipynb")
    replaced = book_execute.restore_executed(tmp_path, root / book_execute.DEFAULT_CACHE)
    assert [p.name for p in replaced] == ["good.ipynb"]
    good = nbformat.read(folder / "good.ipynb", as_version=4)
    cell = next(c for c in good.cells if c.cell_type == "code")
    assert cell.execution_count == 1 and cell.outputs[0]["text"].strip() == "42"
    bad = nbformat.read(folder / "bad.ipynb", as_version=4)
    assert all(not c.get("outputs") for c in bad.cells if c.cell_type == "code")


def test_the_end_of_the_build_restores_and_warns_about_chapters_it_executed(
    small_book, tmp_path, monkeypatch, caplog
):
    import nbformat
    from jupyter_cache import get_cache
    from jupyter_cache.base import CacheBundleIn
    from myst_nb.core.read import myst_nb_reader_plugin

    root, _, _ = small_book
    cache_dir = tmp_path / "cache"
    seconds = book_execute.execute_chapters(
        root, cache_dir, jobs=1, out=io.StringIO(), warm_up=False
    )
    assert seconds["book/good.md"] > 0
    folder = tmp_path / "jupyter_execute"
    folder.mkdir()
    nbformat.write(myst_nb_reader_plugin(str(root / "book" / "good.md")), folder / "good.ipynb")
    config = SimpleNamespace(execution_cache_path=str(cache_dir), output_folder=str(folder))
    app = SimpleNamespace(env=SimpleNamespace(mystnb_config=config))
    monkeypatch.setenv(book_execute.ENV_VAR, str(cache_dir))
    book_execute._on_build_finished(app, RuntimeError("the build failed"))  # restores anyway
    good = nbformat.read(folder / "good.ipynb", as_version=4)
    assert next(c for c in good.cells if c.cell_type == "code").execution_count == 1
    book_execute._on_build_finished(app, None)
    assert "executed by the build itself" not in caplog.text
    # a chapter the build had to execute itself (as myst-nb's cache mode stores it)
    other = myst_nb_reader_plugin(str(root / "book" / "bad.md"))
    other.cells[-1].source = "print('changed after the pre-execution')"
    get_cache(cache_dir).cache_notebook_bundle(
        CacheBundleIn(other, str(root / "book" / "bad.md")), check_validity=False
    )
    book_execute._on_build_finished(app, None)
    assert "1 chapter(s) were executed by the build itself" in caplog.text


def test_the_build_reads_each_chapter_as_the_pre_execution_does(tmp_path):
    """myst-nb finds a stored execution by the hash of the chapter's code cells: read with the
    book's MyST settings (as the build reads it) and with myst-nb's plugin (as the
    pre-execution reads it), every chapter of the book must give the same hash, or the build
    would execute it again."""
    import yaml
    from jupyter_cache import get_cache
    from myst_nb.core.read import myst_nb_reader_plugin, read_myst_markdown_notebook
    from myst_parser.config.main import MdParserConfig

    parse = yaml.safe_load((ROOT / "_config.yml").read_text())["parse"]
    config = MdParserConfig(enable_extensions=set(parse["myst_enable_extensions"]))
    cache = get_cache(tmp_path)
    chapters = book_execute.chapters(ROOT)
    assert len(chapters) > 10
    for path in chapters:
        as_built = read_myst_markdown_notebook(
            path.read_text(), config=config, add_source_map=True, path=path
        )
        _, built_hash = cache.create_hashed_notebook(as_built)
        _, executed_hash = cache.create_hashed_notebook(myst_nb_reader_plugin(str(path)))
        assert built_hash == executed_hash, path.name
