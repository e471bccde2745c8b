"""Sphinx extension: two fixes so that every page of the built book loads without a console error.

Registered in ``_config.yml`` (``sphinx: extra_extensions``); tests/book/test_browser.py checks the
result in a real browser. With Jupyter Book 1.0.4 (Sphinx 7.4, sphinx-book-theme 1.3,
pydata-sphinx-theme 0.17, sphinx-thebe 0.3.1) every page otherwise logs two errors:

* ``Identifier 'THEBE_JS_URL' has already been declared``: sphinx-thebe's inline
  configuration script (``const THEBE_JS_URL = ...``) is added to each page twice. Repeated
  script tags (same file or same inline body, same attributes) are dropped here, keeping the
  first.
* ``Got invalid theme mode: . Resetting to auto.``: the template variable ``default_mode``
  (pydata-sphinx-theme's ``html_context``) is empty, so the page starts with an empty colour
  mode. It is set to ``"auto"`` (follow the reader's system setting, the theme's own
  fallback) unless the book sets it.
"""

from __future__ import annotations

__all__ = ["dedupe_scripts", "setup"]


def _script_key(script) -> tuple:
    # Inline scripts come with filename None (added by the builder) or "" (from the registry).
    filename = str(getattr(script, "filename", script) or "")
    attributes = getattr(script, "attributes", {}) or {}
    return (filename, tuple(sorted((k, str(v)) for k, v in attributes.items())))


def dedupe_scripts(scripts: list) -> list:
    """``scripts`` without repeated entries (same file or inline body and same attributes),
    in their order."""
    seen: set[tuple] = set()
    out = []
    for script in scripts:
        key = _script_key(script)
        if key not in seen:
            seen.add(key)
            out.append(script)
    return out


def _on_page_context(app, pagename, templatename, context, doctree) -> None:
    if "script_files" in context:
        context["script_files"] = dedupe_scripts(list(context["script_files"]))


def _on_config_inited(app, config) -> None:
    context = dict(config.html_context or {})
    if not context.get("default_mode"):
        context["default_mode"] = "auto"
        config.html_context = context


def setup(app):
    """Register the extension (Sphinx entry point)."""
    app.connect("config-inited", _on_config_inited)
    app.connect("html-page-context", _on_page_context, priority=900)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
