"""Sphinx extension: rerun's web viewer, served offline with the built book.

Registered in ``_config.yml`` (``sphinx: extra_extensions``). At the start of an HTML build it
takes the web viewer's static files (``index.html``, ``re_viewer.js``, ``re_viewer_bg.wasm``,
``favicon.ico``) from the ``rerun`` binary of the installed rerun-sdk: the binary is started
with ``--serve-web`` on 127.0.0.1, the files are downloaded from it and it is stopped again
(with its whole process group). ``index.html`` is then made offline:

* the Google Fonts links and the analytics script tag for app.rerun.io are removed;
* a Content-Security-Policy limits every fetch, script, style, image, font and worker to the
  page's own origin (plus ``blob:``/``data:``);
* the viewer's own option ``check_for_updates_on_startup`` is set to false (no release check
  against api.github.com);
* a guard answers every ``fetch`` to another origin with an empty 204 response without
  sending it: the viewer's usage analytics (tel.rerun.io) has no opt-out in the web viewer, and
  a blocked request would print errors in the browser console.

The patched files are cached in ``_build/rerun-viewer-cache/rerun-<version>/`` (one folder per
rerun-sdk version), so repeated builds do not start the binary again, and are copied into the
HTML output as ``_rerun/`` when the build finishes. Any failure stops the build with an
:class:`sphinx.errors.ExtensionError` naming what went wrong.

Pages embed a recording with :func:`imututorial.viz.rerun.viewer`.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.metadata
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

__all__ = [
    "OUTPUT_DIR",
    "VIEWER_FILES",
    "ViewerExtractionError",
    "extract_viewer",
    "patch_index_html",
    "rerun_binary",
    "setup",
]

#: Folder of the viewer in the HTML output (``_build/html/_rerun``).
OUTPUT_DIR = "_rerun"
#: The files the viewer's ``index.html`` loads (``sw.js`` is served too but never registered).
VIEWER_FILES = ("index.html", "re_viewer.js", "re_viewer_bg.wasm", "favicon.ico")
#: Name of the file that marks a complete cache folder (JSON: file -> sha256).
_STAMP = "COMPLETE.json"

#: Content-Security-Policy of the viewer's page: nothing but its own origin.
CSP = (
    "default-src 'self'; "
    "script-src 'self' 'unsafe-inline' 'wasm-unsafe-eval'; "
    "style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data: blob:; "
    "font-src 'self' data:; "
    "connect-src 'self' blob: data:; "
    "worker-src 'self' blob:; "
    "media-src 'self' blob: data:; "
    "object-src 'none'; "
    "base-uri 'self'; "
    "form-action 'none'"
)

#: Answers a fetch to another origin with an empty response instead of sending it.
_FETCH_GUARD = """<script>
      // imututorial: this copy of the viewer is served with an offline book. Requests to
      // other origins (usage analytics, release check, examples manifest) are answered here
      // with an empty 204 response and never sent; the Content-Security-Policy above blocks
      // anything else.
      (function () {
        const ownFetch = window.fetch.bind(window);
        window.fetch = function (input, init) {
          const href = input instanceof Request ? input.url : String(input);
          const url = new URL(href, location.href);
          const local = url.protocol === "blob:" || url.protocol === "data:";
          if (url.origin !== location.origin && !local) {
            return Promise.resolve(new Response(null, { status: 204, statusText: "offline" }));
          }
          return ownFetch(input, init);
        };
      })();
    </script>"""


class ViewerExtractionError(RuntimeError):
    """The viewer's files could not be taken from the rerun binary."""


def rerun_version() -> str:
    """The installed rerun-sdk version (the cache key)."""
    return importlib.metadata.version("rerun-sdk")


def rerun_binary() -> Path:
    """The real ``rerun`` executable of the installed rerun-sdk (not the Python wrapper).

    Raises
    ------
    ViewerExtractionError
        The rerun-sdk has no ``rerun_cli/rerun`` binary.
    """
    import rerun_cli

    path = Path(rerun_cli.__file__).resolve().parent / "rerun"
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise ViewerExtractionError(f"no executable rerun binary at {path} (rerun-sdk install?)")
    return path


def patch_index_html(html: str) -> str:
    """Make the viewer's ``index.html`` offline (see the module docstring).

    Raises
    ------
    ViewerExtractionError
        A part this patch expects is missing (a different viewer version: check the patch),
        or an external resource is still loaded after patching.
    """
    out, n_fonts = re.subn(
        r'\s*<link\b[^>]*\bhref="https://fonts\.(?:googleapis|gstatic)\.com[^"]*"[^>]*/?>',
        "",
        html,
    )
    if n_fonts == 0:
        raise ViewerExtractionError("index.html: no Google Fonts links found to remove")
    out, n_tracker = re.subn(
        r'\s*if \(window\.location\.hostname == "app\.rerun\.io"\) \{.*?\n\s*\}\n',
        "\n",
        out,
        count=1,
        flags=re.S,
    )
    if n_tracker != 1 or "fifteen-thirtyeight" in out:
        raise ViewerExtractionError("index.html: the app.rerun.io analytics block was not found")
    out, n_opt = re.subn(
        r"(\n(\s*)enable_history: true,)",
        r"\1\n\2check_for_updates_on_startup: false,",
        out,
        count=1,
    )
    if n_opt != 1:
        raise ViewerExtractionError("index.html: the viewer's options object was not found")
    head = f'<head>\n    <meta http-equiv="Content-Security-Policy" content="{CSP}" />\n'
    head += f"    {_FETCH_GUARD}\n"
    out, n_head = re.subn(r"<head>\n", lambda _: head, out, count=1)
    if n_head != 1:
        raise ViewerExtractionError("index.html: no <head> element")
    external = re.findall(r'<(?:link|script|img)\b[^>]*\b(?:href|src)="(https?:)?//[^"]*"', out)
    if external:
        raise ViewerExtractionError(f"index.html still loads external resources: {external}")
    return out


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(proc: subprocess.Popen) -> None:
    """Stop the server and every process it started (its own process group)."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
    # Children that outlived the leader are still in its group.
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)


def _download(url: str, dest: Path) -> None:
    with urllib.request.urlopen(url, timeout=60) as r, dest.open("wb") as f:
        shutil.copyfileobj(r, f)


def _serve_and_download(binary: Path, dest: Path, *, timeout: float) -> None:
    """Run ``rerun --serve-web`` on free 127.0.0.1 ports and download the viewer into dest."""
    with tempfile.TemporaryDirectory(prefix="imututorial-rerun-home-") as home:
        # A throw-away home with analytics disabled: the server sends nothing and writes no
        # configuration into the user's home.
        config = Path(home, ".config", "rerun")
        config.mkdir(parents=True)
        (config / "analytics.json").write_text(
            json.dumps(
                {
                    "analytics_enabled": False,
                    "analytics_id": "0" * 32,
                    "metadata": {},
                    "config_file_path": str(config / "analytics.json"),
                    "data_dir_path": str(Path(home, ".local", "share", "rerun", "analytics")),
                }
            )
        )
        env = {
            **os.environ,
            "HOME": home,
            "XDG_CONFIG_HOME": str(Path(home, ".config")),
            "XDG_DATA_HOME": str(Path(home, ".local", "share")),
            "RUST_LOG": "warn",
        }
        web_port, grpc_port = _free_port(), _free_port()
        cmd = [
            str(binary),
            "--serve-web",
            "--bind",
            "127.0.0.1",
            "--web-viewer-port",
            str(web_port),
            "--port",
            str(grpc_port),
        ]
        log = Path(home, "serve.log")
        with log.open("wb") as log_file:
            proc = subprocess.Popen(
                cmd,
                stdin=subprocess.DEVNULL,
                stdout=log_file,
                stderr=subprocess.STDOUT,
                env=env,
                start_new_session=True,  # its own process group, stopped as a whole
            )
        try:
            base = f"http://127.0.0.1:{web_port}/"
            deadline = time.monotonic() + timeout
            while True:
                if proc.poll() is not None:
                    raise ViewerExtractionError(
                        f"{' '.join(cmd)} exited with {proc.returncode}: "
                        f"{log.read_text(errors='replace')[-2000:]}"
                    )
                try:
                    _download(base + "index.html", dest / "index.html")
                    break
                except (urllib.error.URLError, ConnectionError, TimeoutError) as err:
                    if time.monotonic() > deadline:
                        raise ViewerExtractionError(
                            f"the rerun web viewer did not answer on {base} within {timeout:.0f} s"
                            f" ({err})"
                        ) from err
                    time.sleep(0.25)
            for name in VIEWER_FILES[1:]:
                try:
                    _download(base + name, dest / name)
                except urllib.error.URLError as err:
                    raise ViewerExtractionError(f"{base}{name}: {err}") from err
        finally:
            _stop(proc)


def _check(dest: Path) -> None:
    wasm = (dest / "re_viewer_bg.wasm").read_bytes()[:4]
    if wasm != b"\0asm":
        raise ViewerExtractionError(f"{dest / 're_viewer_bg.wasm'} is not WebAssembly")
    if "re_viewer.js" not in (dest / "index.html").read_text(encoding="utf-8"):
        raise ViewerExtractionError(f"{dest / 'index.html'} does not load re_viewer.js")
    if (dest / "re_viewer.js").stat().st_size < 10_000:
        raise ViewerExtractionError(f"{dest / 're_viewer.js'} is too small to be the viewer")


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def extract_viewer(cache_dir: str | Path, *, timeout: float = 60.0) -> Path:
    """The patched viewer files for the installed rerun-sdk, extracted once and cached.

    Parameters
    ----------
    cache_dir
        Folder of the cache; the files go to ``cache_dir/rerun-<version>/``.
    timeout
        Seconds to wait for the rerun binary's web server.

    Returns
    -------
    Path
        The folder holding :data:`VIEWER_FILES` (checked: complete and unchanged).

    Raises
    ------
    ViewerExtractionError
        The binary is missing, does not serve the viewer, or its files are not as expected.
    """
    cache_dir = Path(cache_dir)
    target = cache_dir / f"rerun-{rerun_version()}"
    if _complete(target):
        return target
    if target.exists():  # incomplete or changed: extract again
        shutil.rmtree(target)
    cache_dir.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}-", dir=cache_dir))
    try:
        _serve_and_download(rerun_binary(), tmp, timeout=timeout)
        index = tmp / "index.html"
        index.write_text(patch_index_html(index.read_text(encoding="utf-8")), encoding="utf-8")
        _check(tmp)
        (tmp / _STAMP).write_text(
            json.dumps({name: _sha256(tmp / name) for name in VIEWER_FILES}, indent=1)
        )
        tmp.chmod(0o755)
        try:
            tmp.replace(target)
        except OSError:
            if not _complete(target):  # not another build's complete copy: a real error
                raise
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    shutil.rmtree(tmp, ignore_errors=True)  # only left when another build was first
    return target


def _complete(folder: Path) -> bool:
    """Whether ``folder`` holds every viewer file, unchanged since its stamp was written."""
    try:
        expected = json.loads((folder / _STAMP).read_text())
        return all(_sha256(folder / name) == expected.get(name) for name in VIEWER_FILES)
    except (OSError, ValueError):
        return False


# ------------------------------------------------------------------------------- Sphinx
def _cache_dir(app) -> Path:
    configured = app.config.imututorial_viewer_cache
    if configured:
        return Path(app.confdir, configured)
    return Path(app.outdir).parent / "rerun-viewer-cache"


def _on_builder_inited(app) -> None:
    from sphinx.errors import ExtensionError

    if app.builder.format != "html":
        return
    try:
        extract_viewer(_cache_dir(app))
    except (ViewerExtractionError, OSError, subprocess.SubprocessError) as err:
        raise ExtensionError(
            f"imututorial.booktools.viewer: could not take rerun's web viewer from the "
            f"rerun-sdk {rerun_version()}: {err}"
        ) from err


def _on_build_finished(app, exception) -> None:
    if exception is not None or app.builder.format != "html":
        return
    source = extract_viewer(_cache_dir(app))  # cached at builder-inited: checked, not re-made
    out = Path(app.outdir, OUTPUT_DIR)
    out.mkdir(parents=True, exist_ok=True)
    for name in VIEWER_FILES:
        shutil.copyfile(source / name, out / name)


def setup(app):
    """Register the extension (Sphinx entry point)."""
    app.add_config_value("imututorial_viewer_cache", None, "env")
    app.connect("builder-inited", _on_builder_inited)
    app.connect("build-finished", _on_build_finished)
    return {"version": rerun_version(), "parallel_read_safe": True, "parallel_write_safe": True}
