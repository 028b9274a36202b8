"""index.html in a real browser (issue 37, item 4): headless Chromium, driven by Selenium
through the system's chromedriver, opens the page of a small results folder and that of
the committed ``results/paper/``, served over http://127.0.0.1. Every image loads, the
console has no error, every link resolves, the page at 1280 px wide overflows nowhere
outside the table boxes (``.scroll``), and a full-page screenshot is saved (to
$FDI_BENCH_SCREENSHOT if set; the committed page's beside it, named ``*-paper``) for a
person to look at.

Skipped, with the reason, only where Chromium, its driver or Selenium cannot be had; CI's
``.ci/run`` installs Debian's ``chromium`` and ``chromium-driver`` where they are missing.

One test, over two folders, on purpose: under pytest-xdist each test of a module may land
on its own worker, and every worker would then run the CLI and start a browser of its own.
"""

from __future__ import annotations

import functools
import http.server
import os
import shutil
import tempfile
import threading
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from fdi_bench.cli import main

from .test_html import SCEN, SUITE  # the same short back-motor fault and suite

WIDTH = 1280

# Known-good flags for headless Chromium here; --no-sandbox only as root (Chromium's
# sandbox refuses to start as root). Without the background-networking ones Chromium
# tries to reach Google's services and the closed network's refusals land in the log.
FLAGS = [
    "--headless=new",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-dev-shm-usage",
]


def _binary(*names: str) -> str | None:
    for name in names:
        for found in (f"/usr/bin/{name}", shutil.which(name)):
            if found and os.access(found, os.X_OK):
                return found
    return None


COMMITTED = Path(__file__).resolve().parents[2] / "results" / "paper"


@pytest.fixture(scope="module", params=["small", "committed"])
def folder(request, tmp_path_factory):
    """A small results folder with its figures drawn, written by the CLI in-process; and
    the committed ``results/paper/`` (the default suite's page, forty figures), read only."""
    if request.param == "committed":
        return COMMITTED
    root = tmp_path_factory.mktemp("browser-page")
    (root / "short.toml").write_text(SCEN)
    (root / "suite.toml").write_text(SUITE)
    out = root / "out"
    args = ["run", str(root / "suite.toml"), "--out", str(out), "--jobs", "1"]
    with pytest.MonkeyPatch.context() as mp:  # the conftest's store is per test, not module
        mp.setenv("FDI_BENCH_CACHE_DIR", str(root / "user-cache"))
        assert main([*args, "--no-progress", "--format", "csv"]) == 0
    assert list(out.glob("*.png")), "the run drew no figures"
    return out


class _Quiet(http.server.SimpleHTTPRequestHandler):
    """Serves the folder silently, noting each request's path and status (the page names
    its icon inline, so the browser asks for no /favicon.ico that would be a 404)."""

    def log_message(self, format, *args):
        pass

    def log_request(self, code="-", size="-"):
        self.server.served.append((self.path, int(code) if str(code).isdigit() else code))


@pytest.fixture(scope="module")
def server(folder):
    """The folder over http://127.0.0.1 (a missing file is then a network error in the
    console, as on a real server); yields its base URL and the (path, status) served."""
    handler = functools.partial(_Quiet, directory=str(folder))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    httpd.served = []
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{httpd.server_address[1]}/", httpd.served
    finally:
        httpd.shutdown()
        httpd.server_close()


@pytest.fixture(scope="module")
def driver():
    webdriver = pytest.importorskip(
        "selenium.webdriver", reason="selenium is not installed (the `test` extra has it)"
    )
    from selenium.webdriver.chrome.service import Service

    chromium = _binary("chromium", "chromium-browser")
    chromedriver = _binary("chromedriver")
    if chromium is None or chromedriver is None:
        missing = [n for n, p in (("chromium", chromium), ("chromedriver", chromedriver)) if not p]
        pytest.skip(
            f"no {' and no '.join(missing)} on this machine (Debian: apt-get install chromium "
            "chromium-driver; .ci/run installs them where it can)"
        )
    profile = tempfile.mkdtemp(prefix="fdi-bench-chromium-")
    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for flag in FLAGS + [f"--user-data-dir={profile}", f"--window-size={WIDTH},900"]:
        options.add_argument(flag)
    if os.geteuid() == 0:
        options.add_argument("--no-sandbox")
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    # Both paths given, so Selenium Manager (which would download a driver) is not asked.
    d = webdriver.Chrome(service=Service(executable_path=chromedriver), options=options)
    d.set_page_load_timeout(30)
    try:
        yield d
    finally:
        d.quit()
        shutil.rmtree(profile, ignore_errors=True)


def _set_viewport(driver, width: int, height: int) -> None:
    """Size the window so that the viewport (window.innerWidth/innerHeight) is width x
    height: the window's own frame, if any, is added on."""
    driver.set_window_size(width, height)
    inner = driver.execute_script("return [window.innerWidth, window.innerHeight]")
    if inner != [width, height]:
        driver.set_window_size(2 * width - inner[0], 2 * height - inner[1])


# Every element's right edge against the viewport's, outside the table boxes: an element
# inside a `.scroll` box scrolls within it (the box itself must fit). The edge is
# documentElement.clientWidth: window.innerWidth (1280) less a vertical scrollbar, if
# any, the width past which a horizontal scrollbar appears. Only the outermost
# overflowing element of a branch is named (its children overflow with it).
_OVERFLOW_JS = """
const edge = document.documentElement.clientWidth;
const over = new Set();
const named = [];
for (const el of document.querySelectorAll('body *')) {
  const box = el.parentElement && el.parentElement.closest('.scroll');
  if (box) continue;
  const r = el.getBoundingClientRect();
  if ((r.width === 0 && r.height === 0) || r.right <= edge + 0.5) continue;
  over.add(el);
  if (over.has(el.parentElement)) continue;
  let name = el.tagName.toLowerCase();
  if (el.id) name += '#' + el.id;
  if (typeof el.className === 'string' && el.className.trim())
    name += '.' + el.className.trim().split(/\\s+/).join('.');
  const text = (el.textContent || el.getAttribute('src') || '').trim().slice(0, 50);
  named.push(`${name} (right edge ${Math.round(r.right)} px, width ${Math.round(r.width)} px`
             + `${text ? ', "' + text + '"' : ''})`);
}
return [edge, named];
"""

_LINKS_JS = """
const refs = [];
for (const el of document.querySelectorAll('a[href], img[src], link[href], script[src]')) {
  const attr = el.hasAttribute('href') ? 'href' : 'src';
  refs.push([el.tagName.toLowerCase(), el.getAttribute(attr), el[attr]]);
}
return refs;
"""


def _status(url: str) -> int:
    try:
        with urllib.request.urlopen(urllib.request.Request(url, method="HEAD"), timeout=10) as r:
            return r.status
    except urllib.error.HTTPError as e:
        return e.code


def _overflow(driver) -> str | None:
    """What sticks out on the right at the current width, in words; None if nothing."""
    width = driver.execute_script("return document.documentElement.scrollWidth")
    edge, overflowing = driver.execute_script(_OVERFLOW_JS)
    if width <= edge and not overflowing:
        return None
    return (
        f"the page is {width} px wide (viewport {edge} px without its scrollbar); outside "
        f"the table boxes these overflow: {'; '.join(overflowing) or 'none named'}"
    )


def test_the_page_in_a_real_browser(driver, server, folder, tmp_path):
    base, served = server
    _set_viewport(driver, WIDTH, 900)
    driver.get(base + "index.html")
    assert driver.execute_script("return window.innerWidth") == WIDTH
    problems = []

    # The page as it comes, before anything is unfolded: nothing overflows at 1280 px.
    if (words := _overflow(driver)) is not None:
        problems.append(f"at {WIDTH} px as the page opens, {words}")

    # The images are loading="lazy", some inside folded <details>: unfold every one,
    # bring each image into view, then wait until all are done.
    from selenium.webdriver.support.ui import WebDriverWait

    folded = driver.execute_script(
        "const f = Array.from(document.querySelectorAll('details:not([open])'));"
        "f.forEach(d => { d.dataset.folded = ''; d.open = true; }); return f.length"
    )
    driver.execute_script(
        "for (const i of document.images) { i.scrollIntoView(); }"
        "window.scrollTo(0, document.documentElement.scrollHeight);"
    )
    WebDriverWait(driver, 15).until(
        lambda d: d.execute_script("return Array.from(document.images).every(i => i.complete)")
    )
    images = driver.execute_script(
        "return Array.from(document.images).map(i => [i.getAttribute('src'), i.naturalWidth])"
    )
    driver.execute_script("window.scrollTo(0, 0)")
    if (words := _overflow(driver)) is not None:
        problems.append(f"at {WIDTH} px with its {folded} folded table(s) open, {words}")
    driver.execute_script(  # folded again, as the page comes, for the screenshot
        "document.querySelectorAll('details[data-folded]').forEach(d => { d.open = false; })"
    )

    # The screenshot before the checks below, so that a failing one still leaves it.
    shot = Path(os.environ.get("FDI_BENCH_SCREENSHOT") or tmp_path / "index-1280.png")
    if folder == COMMITTED:  # never written into the checkout; beside the small one's
        shot = shot.with_name(f"{shot.stem}-{folder.name}{shot.suffix}")
    shot.parent.mkdir(parents=True, exist_ok=True)
    height = driver.execute_script("return document.documentElement.scrollHeight")
    _set_viewport(driver, WIDTH, height)
    assert driver.get_screenshot_as_file(str(shot)), f"no screenshot written to {shot}"
    print(f"screenshot of index.html at {WIDTH} px wide: {shot}")
    _set_viewport(driver, WIDTH, 900)
    driver.execute_script("window.scrollTo(0, 0)")

    # Images: there are some, each loaded, and every figure of the folder is on the page
    # (as an image, or through a link from its thumbnail).
    if not images:
        problems.append("no <img> on the page, though the run drew figures")
    problems += [f"image {src} did not load (natural width {w})" for src, w in images if w <= 0]

    asked = list(served)  # what the browser itself asked for, before the checks' own
    refs = driver.execute_script(_LINKS_JS)
    reached = {raw for _, raw, _ in refs}
    problems += [
        f"figure {p.name} is not on the page"
        for p in sorted(folder.glob("*.png"))
        if p.name not in reached
    ]

    # Links: an anchor names an element on the page; anything else is a file of the
    # folder that the server has (HTTP 200).
    for tag, raw, resolved in refs:
        if raw.startswith("#"):
            if raw != "#" and not driver.execute_script(
                "return document.getElementById(arguments[0]) !== null", raw[1:]
            ):
                problems.append(f"<{tag}> {raw}: no element with id {raw[1:]!r}")
        elif raw.startswith("data:"):
            continue  # inline content: nothing from elsewhere
        elif not resolved.startswith(base):
            problems.append(f"<{tag}> {raw}: leads outside the folder ({resolved})")
        elif (code := _status(resolved.split("#")[0])) != 200:
            problems.append(f"<{tag}> {raw}: HTTP {code}")
    problems += [f"the browser asked for {p}: HTTP {c}" for p, c in asked if c not in (200, 204)]

    # The console: no error (a missing file shows here as a failed network request).
    logs = driver.get_log("browser")
    problems += [f"console {e['level']}: {e['message']}" for e in logs if e["level"] == "SEVERE"]
    assert not problems, "\n".join(problems)
