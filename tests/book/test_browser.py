"""The built book in headless Chromium: typeset math, no raw TeX, loaded images, no broken links, nothing from a CDN.

Run after ``make book`` with ``make browser-check`` (``pytest -m browser``); needs Debian's ``chromium`` and
``chromium-driver`` (``.ci/run`` installs them). With ``BROWSER_SCREENSHOTS=1`` (``make browser-check
SCREENSHOTS=1``), a full-page screenshot of every page goes to ``book/_build/screenshots/`` for a look by eye; nothing
asserts on them, and they take a third of the check's time, so CI does not take them.
"""

from __future__ import annotations

import functools
import http.server
import os
import re
import shutil
import tempfile
import threading
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

pytestmark = pytest.mark.browser

ROOT = Path(__file__).resolve().parents[2]
HTML = ROOT / "book" / "_build" / "html"
SHOTS = ROOT / "book" / "_build" / "screenshots"
SCREENSHOTS = os.environ.get("BROWSER_SCREENSHOTS", "") not in ("", "0")
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"
PAGES = sorted(p.relative_to(HTML).as_posix() for p in HTML.rglob("*.html")
               if "_static" not in p.parts and "_sources" not in p.parts) if HTML.exists() else []
CONTENT_PAGES = [p for p in PAGES if p not in ("genindex.html", "search.html", "py-modindex.html", "index.html")]


class _Collector(HTMLParser):
    def __init__(self):
        super().__init__()
        self.links: list[tuple[str, str, dict]] = []
        self.ids: set[str] = set()

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        if tag == "a" and a.get("name"):
            self.ids.add(a["name"])
        for key in ("href", "src"):
            if a.get(key):
                self.links.append((tag, a[key], a))


@functools.lru_cache(maxsize=None)
def _parse(rel: str) -> _Collector:
    c = _Collector()
    c.feed((HTML / rel).read_text(encoding="utf-8", errors="replace"))
    return c


def test_the_book_was_built():
    assert (HTML / "index.html").exists(), "run `make book` first"
    assert len(CONTENT_PAGES) >= 5


def test_no_script_stylesheet_or_font_from_the_network():
    bad = []
    for rel in PAGES:
        for tag, url, attrs in _parse(rel).links:
            remote = url.startswith(("http://", "https://", "//"))
            if remote and (tag == "script" or (tag == "link" and attrs.get("rel") not in ("canonical",))
                           or tag == "img" or tag == "iframe"):
                bad.append(f"{rel}: <{tag}> {url}")
        text = (HTML / rel).read_text(encoding="utf-8", errors="replace")
        for m in re.finditer(r"<script[^>]*>(.*?)</script>", text, re.S):
            if re.search(r"https?://[^\s\"']+\.(js|css|woff2?|ttf)", m.group(1)):
                bad.append(f"{rel}: inline script loads {m.group(1)[:80]!r}")
    for css in HTML.rglob("*.css"):
        body = re.sub(r"/\*.*?\*/", "", css.read_text(encoding="utf-8", errors="replace"), flags=re.S)
        for m in re.finditer(r"(?:url\(\s*['\"]?|@import\s+['\"])(https?:)?//[^)'\"]+", body):
            bad.append(f"{css.relative_to(HTML)}: {m.group(0)}")
    assert not bad, "\n".join(bad)


def test_every_notebook_figure_is_in_its_page():
    """A figure cell that produced no image (e.g. a backend switched to Agg inside the kernel) would go unnoticed."""
    import json

    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
        cells = json.loads(nb.read_text())["cells"]
        expected = sum(1 for c in cells if c["cell_type"] == "code" and "figure" in c.get("metadata", {}).get("mystnb", {}))
        page = HTML / "notebooks" / f"{nb.stem}.html"
        images = [u for tag, u, _ in _parse(f"notebooks/{nb.stem}.html").links if tag == "img" and "_images" in u]
        assert page.exists() and len(images) >= expected, f"{nb.name}: {len(images)} images for {expected} figure cells"


def test_no_internal_link_is_broken():
    broken = []
    for rel in PAGES:
        base = (HTML / rel).parent
        for tag, url, _ in _parse(rel).links:
            parts = urlsplit(url)
            if parts.scheme or url.startswith(("//", "mailto:", "javascript:", "data:")):
                continue
            target = (base / unquote(parts.path)).resolve() if parts.path else (HTML / rel).resolve()
            if target.is_dir():
                target = target / "index.html"
            if not target.exists():
                broken.append(f"{rel}: {url}")
                continue
            if parts.fragment and target.suffix == ".html":
                ids = _parse(target.relative_to(HTML.resolve()).as_posix()).ids
                if unquote(parts.fragment) not in ids:
                    broken.append(f"{rel}: {url} (no anchor)")
    assert not broken, "\n".join(broken[:50])


@pytest.fixture(scope="module")
def server():
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(HTML))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    httpd.RequestHandlerClass.log_message = lambda *a, **k: None
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()


@pytest.fixture(scope="module")
def driver():
    if not Path(CHROMIUM).exists() or not Path(CHROMEDRIVER).exists():
        pytest.fail("Debian chromium and chromium-driver are needed: apt-get install -y chromium chromium-driver")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                "--disable-dev-shm-usage", f"--user-data-dir={tempfile.mkdtemp()}", "--window-size=1280,1600"):
        opts.add_argument(arg)
    d = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    d.set_script_timeout(60)
    yield d
    d.quit()


#: After the page's load event, poll (every 20 ms, for up to 3 s) for MathJax's startup promise and wait on it: true once
#: the math is typeset, false if MathJax never started (at once on a page that does not load it).
_WAIT_MATHJAX = """
const done = arguments[arguments.length - 1];
const started = () => window.MathJax && MathJax.startup && MathJax.startup.promise;
const loads = () => Array.from(document.scripts).some(s => /mathjax/i.test(s.src || ''));
let waited = 0;
const poll = () => {
  if (started()) { MathJax.startup.promise.then(() => done(true)); }
  else if (!loads() || waited >= 3000) { done(false); }
  else { waited += 20; setTimeout(poll, 20); }
};
if (document.readyState === 'complete') { poll(); } else { window.addEventListener('load', poll); }
"""

_RAW_MATH = """
const clone = document.body.cloneNode(true);
clone.querySelectorAll('pre, code, script, style, textarea, .highlight').forEach(e => e.remove());
const text = clone.textContent;
const raw = [];
for (const d of ['\\\\[', '\\\\(', '\\\\begin{']) { const i = text.indexOf(d); if (i >= 0) raw.push(text.slice(Math.max(0, i - 40), i + 40)); }
return {raw: raw, math: document.querySelectorAll('.math, span.math, div.math').length,
        typeset: document.querySelectorAll('mjx-container').length};
"""

#: The visible text outside rendered math and code: whatever MathJax typeset (mjx-container) is removed, so any TeX
#: left is raw (a $...$ that Markdown split, a BibTeX title's {$H_\infty$}, a \frac in plain text).
_VISIBLE_TEXT = """
const clone = document.body.cloneNode(true);
clone.querySelectorAll('pre, code, script, style, textarea, .highlight, mjx-container, mjx-assistive-mml, '
                       + 'noscript, .headerlink').forEach(e => e.remove());
return clone.textContent;
"""

#: TeX that must not be visible outside rendered math: a $...$ with TeX inside, or a TeX command.
RAW_TEX = re.compile(r"\$[^$\n]{0,200}?[\\^_{][^$\n]{0,200}?\$"
                     r"|\\(?:frac|tfrac|dfrac|partial|left|right|mathrm|mathbf|mathscr|mathcal|mathbb|infty|sqrt"
                     r"|begin|end|cdot|ldots|quad|text|operatorname|alpha|beta|gamma|delta|varepsilon|epsilon|lambda"
                     r"|sigma|tau|Psi|Gamma|bar|tilde|hat|top|leq|geq|le|ge|in|oplus|times|sum|int)(?![A-Za-z])")


def raw_tex(text: str) -> list[str]:
    """The snippets of ``text`` that look like unrendered TeX (with 30 characters of context)."""
    return [text[max(0, m.start() - 30):m.end() + 30].replace("\n", " ") for m in RAW_TEX.finditer(text)]


def test_raw_tex_detector():
    """The detector finds what the errata and bibliography pages once showed, and nothing in ordinary prose."""
    assert raw_tex(r"Printed. $H = \frac{\partial V}{\partial x_0}(1+f_0) - \frac14\left(")
    assert raw_tex(r"On a state space approach to nonlinear $H_\infty$ control")
    assert raw_tex(r"the cost \int x dt")
    assert not raw_tex("costs $5 and $6; a path C:\\Users; 1/2 xa^T P xa; H∞ control; L₂-gain")


_IMAGES = """
const done = arguments[arguments.length - 1];
const imgs = Array.from(document.images);
imgs.forEach(i => { i.loading = 'eager'; });
const settled = () => imgs.every(i => i.complete);
const report = () => done(imgs.filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.currentSrc || i.src));
let waited = 0;
const poll = () => { if (settled() || waited > 20000) { report(); } else { waited += 20; setTimeout(poll, 20); } };
poll();
"""


@pytest.mark.parametrize("page", CONTENT_PAGES)
def test_page_renders_offline(page, server, driver):
    driver.get(f"{server}/{page}")
    mathjax_loaded = driver.execute_async_script(_WAIT_MATHJAX)
    info = driver.execute_script(_RAW_MATH)
    if info["math"]:
        assert mathjax_loaded, f"{page}: MathJax did not load"
        assert info["typeset"] >= 1, f"{page}: {info['math']} math nodes but nothing typeset"
    assert not info["raw"], f"{page}: raw TeX left in the rendered page: {info['raw']}"
    raw = raw_tex(driver.execute_script(_VISIBLE_TEXT))
    assert not raw, f"{page}: raw TeX visible outside rendered math: {raw[:5]}"
    driver.execute_script("window.scrollTo(0, document.body.scrollHeight);")
    missing = driver.execute_async_script(_IMAGES)
    assert not missing, f"{page}: images that did not load (broken): {missing}"
    if SCREENSHOTS:
        _screenshot(driver, page)


def _screenshot(driver, page: str) -> None:
    """The whole page (up to 12000 px high) as ``book/_build/screenshots/<page>.png``."""
    SHOTS.mkdir(parents=True, exist_ok=True)
    height = driver.execute_script("return Math.min(document.documentElement.scrollHeight, 12000);")
    driver.set_window_size(1280, max(900, int(height)))
    driver.execute_script("window.scrollTo(0, 0);")
    driver.save_screenshot(str(SHOTS / (page.replace("/", "__").removesuffix(".html") + ".png")))
    driver.set_window_size(1280, 1600)


class _Text(HTMLParser):
    """The visible text of a page (scripts, styles and the search index left out)."""

    def __init__(self):
        super().__init__()
        self.parts: list[str] = []
        self._skip = 0

    def handle_starttag(self, tag, attrs):
        self._skip += tag in ("script", "style")

    def handle_endtag(self, tag):
        self._skip -= tag in ("script", "style") and self._skip > 0

    def handle_data(self, data):
        if not self._skip:
            self.parts.append(data)


@pytest.mark.skipif(not PAGES, reason="the book is not built (make book)")
def test_rendered_pages_name_only_the_papers_results():
    """Every "Theorem 3", "Lemmas 5-7", "Prop. I.1" on a rendered page is a result the paper numbers so, also where
    the HTML breaks a line or a tag between the word and the number (the sources' test sees only the sources)."""
    from orbitlib.paper.numbering import load_paper_results, named_results

    known = {(r.kind, r.number) for r in load_paper_results() if r.number}
    bad = []
    for page in CONTENT_PAGES:
        parser = _Text()
        parser.feed((HTML / page).read_text(encoding="utf-8", errors="replace"))
        text = re.sub(r"\s+", " ", " ".join(parser.parts))
        bad += [f"{page}: {kind} {num}" for kind, num in named_results(text) if (kind, num) not in known]
    assert not bad, "rendered pages name results the paper does not number so:\n" + "\n".join(sorted(set(bad)))
