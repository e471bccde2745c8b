"""Sphinx extension: what a reader takes away from a chapter page.

Registered in ``_config.yml`` (``sphinx: extra_extensions``); tests/book/test_browser.py checks
the result in a real browser.

* **The chapter as a notebook.** Every chapter (a MyST notebook, ``book/*.md``) is written at
  build time as a paired ``.ipynb`` with jupytext (no outputs: a reader runs it), next to the
  page's sources (``_sources/<page>.ipynb``), and the page's download button offers it.
* **One URL for the repository.** ``repository.url`` of ``_config.yml`` drives the
  repository button and the launch buttons (Binder, Colab): while it is empty both are
  hidden, so the book never links to a placeholder.
* **The palette in the page.** Every page carries the series colours of
  :mod:`imututorial.viz.palette` (``<meta name="imututorial-palette">``, ``key:#rrggbb``
  pairs separated by ``;``), which the browser test reads.
"""

from __future__ import annotations

import html
from pathlib import Path

__all__ = ["palette_meta", "setup", "write_notebook"]

#: The ``name`` of the palette's ``<meta>`` tag.
PALETTE_META = "imututorial-palette"


def palette_meta() -> str:
    """The ``<meta>`` tag that carries :data:`imututorial.viz.palette.SERIES`."""
    from imututorial.viz.palette import SERIES

    content = ";".join(f"{k}:{v}" for k, v in SERIES.items())
    return f'<meta name="{PALETTE_META}" content="{html.escape(content)}" />\n'


def _is_myst_notebook(source: Path) -> bool:
    if source.suffix != ".md" or not source.is_file():
        return False
    head = source.read_text(encoding="utf-8")[:600]
    return head.startswith("---") and "kernelspec:" in head


def write_notebook(source: str | Path, target: str | Path) -> Path:
    """Write the MyST notebook ``source`` as the notebook ``target`` (jupytext; no outputs)."""
    import jupytext

    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    notebook = jupytext.read(Path(source), fmt="md:myst")
    jupytext.write(notebook, target, fmt="ipynb")
    return target


def _on_config_inited(app, config) -> None:
    options = dict(config.html_theme_options or {})
    if str(options.get("repository_url") or "").strip():
        options["use_repository_button"] = True
    else:
        options["use_repository_button"] = False
        options["use_issues_button"] = False
        options["use_edit_page_button"] = False
        options["launch_buttons"] = {}
    config.html_theme_options = options


def _on_page_context(app, pagename, templatename, context, doctree) -> None:
    context["metatags"] = context.get("metatags", "") + palette_meta()
    if doctree is None or app.builder.format != "html":
        return
    source = Path(app.env.doc2path(pagename))
    if _is_myst_notebook(source):
        write_notebook(source, Path(app.outdir) / "_sources" / f"{pagename}.ipynb")
        context["ipynb_source"] = f"{pagename}.ipynb"


def setup(app):
    """Register the extension (Sphinx entry point)."""
    app.connect("config-inited", _on_config_inited)
    # before sphinx-book-theme's header buttons (priority 501), which read ipynb_source
    app.connect("html-page-context", _on_page_context, priority=400)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
