"""The built book in a real browser: Debian's chromium driven by Playwright for Python.

Runs against ``_build/html`` (``make test`` builds the book strictly before pytest), served by
a 127.0.0.1 HTTP server in a thread. Every request to any other host is recorded and aborted.

* every page (``PAGE_BATCH`` at a time, each in a tab of its own): loads with no console
  error, requests nothing but the local server, has its math typeset by the offline MathJax
  (``mjx-container``), loads every image, shows no unrendered glue;
* every embedded rerun viewer: the click loads the viewer, which fetches its recording
  (HTTP 200). Software rendering on 2 cores draws only after 10-45 s, so the full check (a
  screenshot of the viewer is not blank: enough pixels in the recordings' colours in the 3-D
  view) runs on two pages only, a method chapter and the paper-numbers chapter; their
  screenshots are written to ``_build/screenshots/``;
* the search page finds "QUEST".

Without ``_build/html`` the tests skip (fail when the environment variable ``CI`` is set: CI
must have built the book); without ``/usr/bin/chromium`` (``sudo apt-get install chromium``)
they skip. Timings and the pages checked are written to ``_build/screenshots/browser.json``.
"""

from __future__ import annotations

import functools
import http.server
import io
import json
import os
import re
import threading
import time
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

import numpy as np
import pytest

from imututorial.viz.rerun import _COLORS
from tests.conftest import ROOT

pytestmark = pytest.mark.browser

HTML = ROOT / "_build" / "html"
SCREENSHOTS = ROOT / "_build" / "screenshots"
CHROMIUM = Path("/usr/bin/chromium")
#: Chromium flags: software WebGL (SwiftShader), and no background traffic of its own.
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-default-apps",
    "--disable-domain-reliability",
    "--disable-sync",
    "--no-first-run",
    "--no-default-browser-check",
    "--metrics-recording-only",
]
#: The pages whose viewer is checked down to the drawn canvas (the rest: recording fetched):
#: a method chapter and the paper-numbers chapter (which has a recording only with the
#: authors' data; another chapter's viewer stands in without it, see _canvas_pages).
CANVAS_PAGES = ("book/method1-kf-quest.html", "book/paper-numbers.html")
#: Pages loaded at once by the page check, each in a tab of its own: a page spends much of its
#: load waiting (scripts, MathJax's fonts, images), so a few overlap well on two cores.
PAGE_BATCH = 4
#: Milliseconds a page of a batch may take to load, and then to typeset its math.
PAGE_TIMEOUT_MS = 60_000
#: Seconds allowed for a viewer to fetch its recording, and then to draw it.
FETCH_TIMEOUT_S = 150.0
DRAW_TIMEOUT_S = 90.0
#: A drawn 3-D view has at least this many pixels in the recordings' own colours (arms, wrist
#: paths, skeleton: imututorial.viz.rerun._COLORS, within 30 of each RGB value); the viewer's
#: interface has none (its blue selection highlight is 44 away from the nearest, and the
#: blueprint collapses the side panels anyway). Measured: an empty recording 0, method 1 >500.
MIN_COLOURED_PIXELS = 150
PALETTE = np.array([c for k, c in _COLORS.items() if k != "Vicon"], dtype=float)
GLUE_LEFTOVER = re.compile(r"\{glue(?::\w+)?\}|:glue:|glue:text")

REPORT: dict = {"pages": {}, "viewers": {}}


def _pages() -> list[str]:
    if not HTML.is_dir():
        return []
    skip = ("_rerun", "_static", "_sources", "_images")
    return sorted(
        p.relative_to(HTML).as_posix()
        for p in HTML.rglob("*.html")
        if p.relative_to(HTML).parts[0] not in skip and p.name != "search.html"
    )


def _viewer_pages() -> list[str]:
    return [p for p in _pages() if 'class="imututorial-rerun"' in (HTML / p).read_text()]


def _canvas_pages() -> list[str]:
    viewers = _viewer_pages()
    chosen = [p for p in CANVAS_PAGES if p in viewers]
    chosen += [p for p in viewers if p not in chosen][: max(0, 2 - len(chosen))]
    return chosen


def _ids(values):
    return values or ["no-book"]


@pytest.fixture(scope="module")
def built() -> Path:
    if not (HTML / "index.html").is_file():
        reason = f"no built book at {HTML}: run `make book` (or the strict build of `make test`)"
        if os.environ.get("CI"):
            pytest.fail(f"CI must build the book before the browser test: {reason}")
        pytest.skip(reason)
    return HTML


@pytest.fixture(scope="module")
def server(built):
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):
            pass

    httpd = http.server.ThreadingHTTPServer(
        ("127.0.0.1", 0), functools.partial(Quiet, directory=str(built))
    )
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()
    httpd.server_close()


@pytest.fixture(scope="module")
def browser(built):
    if not CHROMIUM.exists():
        pytest.skip(f"no {CHROMIUM}: install Debian's chromium (`sudo apt-get install chromium`)")
    sync_api = pytest.importorskip("playwright.sync_api")
    started = time.perf_counter()
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield b
        b.close()
    REPORT["total_s"] = round(time.perf_counter() - started, 1)
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    (SCREENSHOTS / "browser.json").write_text(json.dumps(REPORT, indent=1))


class Visit:
    """One browser page with every request, response and console error recorded."""

    def __init__(self, browser, base: str):
        self.base = base
        self.context = browser.new_context(viewport={"width": 1280, "height": 900})
        self.page = self.context.new_page()
        self.requests: list[str] = []
        self.foreign: list[str] = []
        self.responses: dict[str, int] = {}
        self.errors: list[str] = []
        self.context.route("**/*", self._route)
        self.page.on("request", lambda r: self.requests.append(r.url))
        self.page.on("response", lambda r: self.responses.__setitem__(r.url, r.status))
        self.page.on(
            "console",
            lambda m: self.errors.append(f"console: {m.text[:300]}") if m.type == "error" else None,
        )
        self.page.on("pageerror", lambda e: self.errors.append(f"page error: {e}"))
        self.page.on("requestfailed", self._failed)

    def _route(self, route):
        url = route.request.url
        if url.startswith(self.base + "/") or url.startswith(("data:", "blob:")):
            route.continue_()
        else:
            self.foreign.append(url)
            route.abort()

    def _failed(self, request):
        if request.url.startswith(self.base):
            self.errors.append(f"request failed: {request.url} ({request.failure})")

    def goto(self, path: str):
        self.page.goto(f"{self.base}/{path}", wait_until="load")

    def close(self):
        self.context.close()

    def assert_clean(self, what: str):
        assert not self.foreign, f"{what}: requests to other hosts: {sorted(set(self.foreign))}"
        bad = {u: s for u, s in self.responses.items() if s >= 400}
        assert not bad, f"{what}: HTTP errors {bad}"
        assert not self.errors, f"{what}: " + "\n".join(self.errors)


def _inspect(visit: Visit, path: str, built: Path) -> dict:
    """What test_page asserts of ``path``, read from a visit whose navigation has started."""
    page = visit.page
    page.wait_for_load_state("load", timeout=PAGE_TIMEOUT_MS)
    source = (built / path).read_text()
    has_math = bool(re.search(r'class="math[ "]', source))
    if has_math:
        page.wait_for_selector("mjx-container", state="attached", timeout=PAGE_TIMEOUT_MS)
    broken = page.evaluate(
        """async () => {
            const imgs = Array.from(document.images);
            imgs.forEach(i => { i.loading = "eager"; });
            const settle = i => new Promise(r => {
                i.addEventListener("load", r);
                i.addEventListener("error", r);
            });
            await Promise.all(imgs.map(i => i.complete ? null : settle(i)));
            return imgs.filter(i => !(i.naturalWidth > 0)).map(i => i.currentSrc || i.src);
        }"""
    )
    return {
        "has_math": has_math,
        "math": page.locator("mjx-container").count(),
        "images": page.evaluate("() => document.images.length"),
        "broken": broken,
        "leftover": GLUE_LEFTOVER.findall(page.inner_text("body")),
    }


@pytest.fixture(scope="module")
def page_checks(built, server, browser) -> dict[str, dict]:
    """Every page visited, PAGE_BATCH at a time (one tab each, in a context of its own): for
    each, what test_page asserts, or the error that stopped its inspection."""
    checks: dict[str, dict] = {}
    pages = _pages()
    for k in range(0, len(pages), PAGE_BATCH):
        started = time.perf_counter()
        visits = {path: Visit(browser, server) for path in pages[k : k + PAGE_BATCH]}
        try:
            failed = {}
            for path, visit in visits.items():
                try:
                    visit.page.goto(f"{server}/{path}", wait_until="commit")
                except Exception as exc:  # reported by this page's test, the others go on
                    failed[path] = f"{type(exc).__name__}: {exc}"
            for path, visit in visits.items():
                if path in failed:
                    checks[path] = {"failed": failed[path]}
                    continue
                try:
                    checks[path] = _inspect(visit, path, built)
                except Exception as exc:  # a timeout: reported by this page's test
                    checks[path] = {"failed": f"{type(exc).__name__}: {exc}"}
                # the batch's pages load together: the time is since the batch started
                checks[path]["seconds_in_batch"] = round(time.perf_counter() - started, 1)
            # late console errors (scripts that run after load)
            next(iter(visits.values())).page.wait_for_timeout(300)
            for path, visit in visits.items():
                checks[path]["foreign"] = sorted(set(visit.foreign))
                checks[path]["http_errors"] = {u: c for u, c in visit.responses.items() if c >= 400}
                checks[path]["errors"] = list(visit.errors)
                checks[path]["requests"] = len(visit.requests)
        finally:
            for visit in visits.values():
                visit.close()
    return checks


@pytest.mark.parametrize("path", _ids(_pages()))
def test_page(path, page_checks):
    """Loads cleanly, math typeset, images loaded, no glue left over."""
    check = page_checks[path]
    assert "failed" not in check, f"{path}: {check.get('failed')}"
    assert not check["foreign"], f"{path}: requests to other hosts: {check['foreign']}"
    assert not check["http_errors"], f"{path}: HTTP errors {check['http_errors']}"
    assert not check["errors"], f"{path}: " + "\n".join(check["errors"])
    assert not check["broken"], f"{path}: images that did not load: {check['broken']}"
    assert not check["leftover"], (
        f"{path}: unrendered glue in the page text: {check['leftover'][:5]}"
    )
    if check["has_math"]:
        assert check["math"] > 0, f"{path}: math in the source but nothing typeset"
    keys = ("seconds_in_batch", "math", "images", "requests")
    REPORT["pages"][path] = {k: check[k] for k in keys}


def _coloured_pixels(png: bytes) -> tuple[int, float]:
    """(pixels in the recordings' colours in the 3-D view, the left 55 % below the viewer's
    top bar; grey-level std of the whole screenshot)."""
    from PIL import Image

    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)
    h, w, _ = rgb.shape
    view = rgb[int(0.08 * h) : int(0.9 * h), : int(0.55 * w)]
    distance = np.sqrt(((view[:, :, None, :] - PALETTE[None, None]) ** 2).sum(axis=-1))
    return int((distance.min(axis=-1) < 30).sum()), float(rgb.mean(axis=2).std())


@pytest.mark.parametrize("path", _ids(_viewer_pages()))
def test_viewer(path, built, server, browser):
    """The click loads the viewer, which fetches the recording; on two pages it draws."""
    started = time.perf_counter()
    visit = Visit(browser, server)
    record: dict = {}
    try:
        visit.goto(path)
        page = visit.page
        boxes = page.locator(".imututorial-rerun")
        assert boxes.count() >= 1, f"{path}: no embedded viewer"
        for k in range(boxes.count()):
            box = boxes.nth(k)
            rrd = box.get_attribute("data-rrd")
            assert (built / rrd).is_file(), f"{path}: {rrd} is not published at the HTML root"
            assert page.locator("iframe").count() == k, "a viewer loaded before its click"
            box.locator("button").click()
            frame_el = box.locator("iframe")
            frame_el.wait_for(state="attached", timeout=10_000)
            src = frame_el.get_attribute("src")
            url = parse_qs(urlsplit(src).query)["url"][0]
            assert url == f"{server}/{rrd}", f"{path}: viewer opened on {url}"
            clicked = time.perf_counter()
            while url not in visit.responses:
                assert time.perf_counter() - clicked < FETCH_TIMEOUT_S, (
                    f"{path}: the viewer did not fetch {rrd} within {FETCH_TIMEOUT_S:.0f} s"
                )
                page.wait_for_timeout(500)
            assert visit.responses[url] == 200, f"{path}: {url} returned {visit.responses[url]}"
            record["fetched_s"] = round(time.perf_counter() - clicked, 1)
            if path in _canvas_pages():
                frame_el.scroll_into_view_if_needed()
                coloured, std = 0, 0.0
                while coloured < MIN_COLOURED_PIXELS:
                    assert time.perf_counter() - clicked < FETCH_TIMEOUT_S + DRAW_TIMEOUT_S, (
                        f"{path}: the viewer of {rrd} drew nothing (coloured pixels {coloured}, "
                        f"std {std:.1f})"
                    )
                    page.wait_for_timeout(2000)
                    coloured, std = _coloured_pixels(frame_el.screenshot())
                page.wait_for_timeout(2000)  # let the time series finish drawing
                coloured, std = _coloured_pixels(frame_el.screenshot())
                record.update(drawn_s=round(time.perf_counter() - clicked, 1), coloured=coloured)
                assert std > 10, f"{path}: the viewer is nearly uniform (std {std:.1f})"
                SCREENSHOTS.mkdir(parents=True, exist_ok=True)
                page.screenshot(path=str(SCREENSHOTS / f"{Path(path).stem}-viewer.png"))
        visit.assert_clean(path)
        record["seconds"] = round(time.perf_counter() - started, 1)
        record["check"] = "canvas" if path in _canvas_pages() else "recording fetched"
        REPORT["viewers"][path] = record
    finally:
        visit.close()


def test_every_recording_is_embedded(built):
    """Each recording published with the book is shown by a viewer on some page."""
    recordings = sorted(p.name for p in built.glob("*.rrd"))
    assert recordings, f"no .rrd published at {built}"
    embedded = set()
    for page in _pages():
        embedded.update(re.findall(r'data-rrd="([^"]+)"', (built / page).read_text()))
    assert set(recordings) <= embedded, f"not embedded: {sorted(set(recordings) - embedded)}"
    assert CANVAS_PAGES[0] in _viewer_pages(), f"{CANVAS_PAGES[0]} has no viewer"
    assert len(_canvas_pages()) == 2


def test_search_finds_quest(built, server, browser):
    visit = Visit(browser, server)
    try:
        visit.goto("search.html?q=QUEST")
        visit.page.wait_for_selector("#search-results ul.search li", timeout=30_000)
        hits = visit.page.locator("#search-results ul.search li a").evaluate_all(
            "links => links.map(a => a.getAttribute('href'))"
        )
        visit.assert_clean("search.html")
        assert any("method1-kf-quest" in h for h in hits), f"search hits: {hits}"
    finally:
        visit.close()
