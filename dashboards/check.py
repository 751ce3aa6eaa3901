"""Open a written dashboard site in headless Chromium and check that it works offline.

``python -m dashboards.check SITE_DIR --screenshot OUT.png`` opens every ``*.html`` page
of SITE_DIR (``index.html`` first) in Debian's ``chromium``, headless, with a fresh
profile and background networking off, and checks per page that

* the page loads (navigation succeeds, the load event fires, ``Plotly`` is defined);
* nothing is written to the console at level error, no script throws, no resource
  fails to load;
* nothing is requested from outside the site (only ``file:``, ``data:``, ``blob:`` and
  ``about:`` URLs) - plants have no internet;
* every ``.plotly-graph-div`` rendered: it holds a ``.main-svg`` with drawn content, and
  a figure with a 3-D scene also holds a WebGL canvas of non-zero size;
* every relative link of the page resolves to a file of the site.

It saves a full-page screenshot of each page: ``OUT.png`` for ``index.html`` and
``OUT-<page>.png`` beside it for the others. The exit status is 0 when every page
passed, 1 when one failed, 2 when the check could not run (no Chromium, no site).

Chromium is driven through the DevTools protocol over a websocket
(:mod:`websockets`, already a dependency of the Dagster webserver), not through
Selenium or Playwright: both need a driver or browser download that a plant PC or CI
machine without internet cannot make, while Debian's ``chromium`` package is enough here.
WebGL (the 3-D weld view) runs on SwiftShader, Chromium's CPU rasteriser, because the
check runs with ``--disable-gpu``.
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from html.parser import HTMLParser
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlsplit

__all__ = [
    "CHROMIUM_FLAGS",
    "BrowserError",
    "PageReport",
    "SiteReport",
    "broken_links",
    "check_site",
    "find_chromium",
    "main",
    "page_links",
]

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
"""Executables tried, in order, by :func:`find_chromium`."""

CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-default-apps",
    "--disable-extensions",
    "--hide-scrollbars",
    "--mute-audio",
    # WebGL without a GPU: Chromium's CPU rasteriser (needed by plotly's 3-D scenes).
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
)
"""Command-line flags of the headless browser (a fresh ``--user-data-dir`` is added)."""

_LOCAL_SCHEMES = ("file", "data", "blob", "about")

# Per plotly div: how many main svgs, drawn marks, 3-D scenes and non-empty canvases.
_RENDER_PROBE = """(() => {
  const divs = Array.from(document.querySelectorAll('.plotly-graph-div'));
  return {
    plotly: typeof window.Plotly !== 'undefined',
    title: document.title,
    divs: divs.map((d) => ({
      id: d.id,
      traces: Array.isArray(d._fullData) ? d._fullData.length : 0,
      svgs: d.querySelectorAll('.main-svg').length,
      marks: d.querySelectorAll(
        '.main-svg path, .main-svg rect, .main-svg image, .main-svg text').length,
      scenes: d._fullLayout ? Object.keys(d._fullLayout).filter(
        (k) => /^scene\\d*$/.test(k)).length : 0,
      glplots: d._fullLayout ? Object.keys(d._fullLayout).filter(
        (k) => /^scene\\d*$/.test(k) && d._fullLayout[k]._scene
          && d._fullLayout[k]._scene.glplot).length : 0,
      canvases: Array.from(d.querySelectorAll('canvas')).filter(
        (c) => c.width > 0 && c.height > 0).length,
    })),
  };
})()"""


class BrowserError(RuntimeError):
    """The browser could not be started or driven (not a failure of the site)."""


@dataclass(frozen=True)
class PageReport:
    """What the browser saw on one page.

    Attributes
    ----------
    path : Path
        The page file.
    loaded : bool
        Navigation succeeded, the load event fired and plotly.js was defined.
    console_errors : tuple of str
        Console messages at level error, uncaught exceptions, failed resource loads.
    external_requests : tuple of str
        URLs requested that are not inside the site (anything but file/data/blob/about).
    broken_links : tuple of str
        Relative links (``href``/``src``) that name no file of the site.
    charts : int
        Plotly divs on the page.
    unrendered : tuple of str
        Ids of plotly divs that did not render, each with the reason.
    screenshot : Path or None
        Where the screenshot was saved.
    """

    path: Path
    loaded: bool
    console_errors: tuple[str, ...]
    external_requests: tuple[str, ...]
    broken_links: tuple[str, ...]
    charts: int
    unrendered: tuple[str, ...]
    screenshot: Path | None = None

    @property
    def ok(self) -> bool:
        """True when the page passed every check."""
        return (
            self.loaded
            and not self.console_errors
            and not self.external_requests
            and not self.broken_links
            and not self.unrendered
        )

    def problems(self) -> list[str]:
        """One line per failed check (empty when :attr:`ok`)."""
        out = [] if self.loaded else ["page did not load (or plotly.js is not defined)"]
        out += [f"console error: {m}" for m in self.console_errors]
        out += [f"external request: {u}" for u in self.external_requests]
        out += [f"broken link: {u}" for u in self.broken_links]
        out += [f"chart not rendered: {u}" for u in self.unrendered]
        return out


@dataclass(frozen=True)
class SiteReport:
    """The reports of every page of a site."""

    site_dir: Path
    pages: tuple[PageReport, ...]
    browser: str = ""

    @property
    def ok(self) -> bool:
        """True when every page passed (and there was at least one)."""
        return bool(self.pages) and all(p.ok for p in self.pages)

    def summary(self) -> str:
        """A plain-text report, one line per page and one per problem."""
        lines = [f"{self.browser or 'browser'}: {self.site_dir}"]
        for p in self.pages:
            status = "ok" if p.ok else "FAILED"
            shot = f", screenshot {p.screenshot}" if p.screenshot else ""
            lines.append(f"  {p.path.name}: {status}, {p.charts} chart(s){shot}")
            lines += [f"    - {m}" for m in p.problems()]
        return "\n".join(lines)


# -- links ---------------------------------------------------------------------------------


class _LinkParser(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.links: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        for name, value in attrs:
            if name in ("href", "src") and value:
                self.links.append(value)


def page_links(html_text: str) -> list[str]:
    """Every ``href`` and ``src`` attribute value of an HTML document, in document order."""
    parser = _LinkParser()
    parser.feed(html_text)
    return parser.links


def broken_links(page: Path, site_dir: Path) -> list[str]:
    """The ``href``/``src`` values of ``page`` that name no file inside ``site_dir``.

    Fragments (``#top``) are ignored; a URL with a scheme other than file/data/blob/about
    counts as broken (the site must not point outside itself).
    """
    broken = []
    for link in page_links(page.read_text(encoding="utf-8")):
        parts = urlsplit(link)
        if parts.scheme or parts.netloc:  # absolute URLs are caught as external requests
            if parts.scheme not in _LOCAL_SCHEMES:
                broken.append(f"{link} (not a file of the site)")
            continue
        if not parts.path:  # "#anchor"
            continue
        target = (page.parent / unquote(parts.path)).resolve()
        if not target.is_file() or site_dir.resolve() not in target.parents:
            broken.append(link)
    return broken


# -- the browser -----------------------------------------------------------------------------


def find_chromium() -> str | None:
    """Path of a Chromium executable on ``PATH`` (see :data:`CHROMIUM_NAMES`), or None."""
    for name in CHROMIUM_NAMES:
        path = shutil.which(name)
        if path:
            return path
    return None


class _DevTools:
    """A minimal DevTools-protocol session on one page target: commands and their events."""

    def __init__(self, ws: Any, timeout_s: float) -> None:
        self._ws = ws  # a websockets.sync.client.ClientConnection
        self._timeout = timeout_s
        self._next_id = 0
        self.events: list[dict[str, Any]] = []

    def _receive(self, timeout: float) -> dict[str, Any] | None:
        try:
            return json.loads(self._ws.recv(timeout=timeout))
        except TimeoutError:
            return None

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        """Send a command and return its result; events arriving meanwhile are kept."""
        self._next_id += 1
        msg_id = self._next_id
        self._ws.send(json.dumps({"id": msg_id, "method": method, "params": params}))
        deadline = time.monotonic() + self._timeout
        while (left := deadline - time.monotonic()) > 0:
            msg = self._receive(left)
            if msg is None:
                break
            if msg.get("id") == msg_id:
                if "error" in msg:
                    raise BrowserError(f"{method}: {msg['error'].get('message', msg['error'])}")
                return msg.get("result", {})
            if "method" in msg:
                self.events.append(msg)
        raise BrowserError(f"{method}: no answer from the browser within {self._timeout:.0f} s")

    def wait_for(self, method: str, timeout_s: float) -> bool:
        """Wait until an event named ``method`` has arrived (True) or the time is up."""
        deadline = time.monotonic() + timeout_s
        while not any(e["method"] == method for e in self.events):
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            msg = self._receive(min(left, 0.5))
            if msg is not None and "method" in msg:
                self.events.append(msg)
        return True

    def drain(self, quiet_s: float = 0.2) -> None:
        """Collect the events still in flight."""
        while (msg := self._receive(quiet_s)) is not None:
            if "method" in msg:
                self.events.append(msg)


@contextlib.contextmanager
def _browser(executable: str, timeout_s: float) -> Iterator[str]:
    """Start headless Chromium on a fresh profile; yield the websocket URL of its page."""
    # ignore_cleanup_errors: a helper process of the browser may still be closing its files.
    with tempfile.TemporaryDirectory(
        prefix="linesight-chromium-", ignore_cleanup_errors=True
    ) as tmp:
        profile = Path(tmp) / "profile"
        log_path = Path(tmp) / "chromium-stderr.log"  # a file, not a pipe nobody drains
        cmd = [
            executable,
            *CHROMIUM_FLAGS,
            f"--user-data-dir={profile}",
            "--remote-debugging-port=0",
            "--remote-debugging-address=127.0.0.1",
            "about:blank",
        ]
        with log_path.open("wb") as log:
            # A session of its own, so that the browser and its helper processes (renderer,
            # GPU, zygote) can be ended together by the group id, and only they.
            try:
                proc = subprocess.Popen(
                    cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=log, start_new_session=True
                )
            except OSError as exc:
                raise BrowserError(f"cannot start {executable}: {exc}") from None
        try:
            port_file = profile / "DevToolsActivePort"
            deadline = time.monotonic() + timeout_s
            while not (port_file.is_file() and "\n" in port_file.read_text()):
                if proc.poll() is not None:
                    err = log_path.read_text(errors="replace").strip()[-800:]
                    raise BrowserError(
                        f"{executable} exited with status {proc.returncode} before opening "
                        f"its DevTools port: {err}"
                    )
                if time.monotonic() > deadline:
                    raise BrowserError(f"{executable} opened no DevTools port in {timeout_s:.0f} s")
                time.sleep(0.1)
            port = int(port_file.read_text().split()[0])
            yield _page_target(port, timeout_s)
        finally:
            _stop(proc)


def _stop(proc: subprocess.Popen) -> None:
    """End the browser's process group: wait for it to close (``Browser.close`` was sent),
    then SIGTERM, then SIGKILL what is left."""
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=3.0)
    for sig, wait_s in ((signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
        try:
            proc.wait(timeout=wait_s)
        except subprocess.TimeoutExpired:
            continue
        # the main process is gone; give its helpers a moment, then make sure
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and _group_alive(proc.pid):
            time.sleep(0.05)
        if not _group_alive(proc.pid):
            break


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover - someone else's process reused the id
        return False
    return True


def _page_target(port: int, timeout_s: float) -> str:
    """Websocket URL of the browser's first page target (from ``/json/list``)."""
    deadline = time.monotonic() + timeout_s
    opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))  # never a proxy
    while True:
        with opener.open(f"http://127.0.0.1:{port}/json/list", timeout=timeout_s) as resp:
            targets = json.loads(resp.read())
        pages = [t for t in targets if t.get("type") == "page" and "webSocketDebuggerUrl" in t]
        if pages:
            return pages[0]["webSocketDebuggerUrl"]
        if time.monotonic() > deadline:
            raise BrowserError(f"the browser on port {port} has no page target")
        time.sleep(0.1)


# -- one page --------------------------------------------------------------------------------


def _console_errors(events: Sequence[dict[str, Any]]) -> list[str]:
    errors = []
    for e in events:
        p = e.get("params", {})
        if e["method"] == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            args = p.get("args", [])
            errors.append(" ".join(str(a.get("value", a.get("description", ""))) for a in args))
        elif e["method"] == "Runtime.exceptionThrown":
            d = p.get("exceptionDetails", {})
            exc = d.get("exception", {}).get("description") or d.get("text", "exception")
            errors.append(f"uncaught {exc} ({d.get('url', '')}:{d.get('lineNumber', '?')})")
        elif e["method"] == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
            entry = p["entry"]
            errors.append(f"{entry.get('text', '')} {entry.get('url', '')}".strip())
        elif e["method"] == "Network.loadingFailed" and not p.get("canceled"):
            errors.append(f"failed to load a resource: {p.get('errorText', '')}")
    return errors


def _external_requests(events: Sequence[dict[str, Any]]) -> list[str]:
    urls = []
    for e in events:
        if e["method"] == "Network.requestWillBeSent":
            url = e["params"].get("request", {}).get("url", "")
            if urlsplit(url).scheme not in _LOCAL_SCHEMES:
                urls.append(url)
    return urls


def _unrendered(probe: dict[str, Any]) -> list[str]:
    bad = []
    for d in probe.get("divs", []):
        name = d.get("id") or "(no id)"
        if d["traces"] == 0:
            bad.append(f"{name}: plotly drew no trace")
        elif d["svgs"] == 0:
            bad.append(f"{name}: no .main-svg")
        elif d["scenes"] and (d["glplots"] < d["scenes"] or d["canvases"] == 0):
            bad.append(f"{name}: 3-D scene without a WebGL plot (is WebGL available?)")
        elif not d["scenes"] and d["marks"] == 0:
            bad.append(f"{name}: .main-svg has no drawn marks")
    return bad


def _check_page(
    cdp: _DevTools,
    page: Path,
    site_dir: Path,
    screenshot: Path | None,
    *,
    timeout_s: float,
    width: int,
) -> PageReport:
    cdp.events.clear()
    cdp.call(
        "Emulation.setDeviceMetricsOverride",
        width=width,
        height=900,
        deviceScaleFactor=1,
        mobile=False,
    )
    nav = cdp.call("Page.navigate", url=page.resolve().as_uri())
    loaded = "errorText" not in nav and cdp.wait_for("Page.loadEventFired", timeout_s)
    probe: dict[str, Any] = {"divs": []}
    deadline = time.monotonic() + timeout_s
    while loaded:
        res = cdp.call("Runtime.evaluate", expression=_RENDER_PROBE, returnByValue=True)
        probe = res.get("result", {}).get("value") or {"divs": []}
        if not probe.get("plotly") or not _unrendered(probe) or time.monotonic() > deadline:
            break
        time.sleep(0.25)  # plotly finishes drawing (fonts, WebGL) after the load event
    cdp.drain()
    loaded = loaded and bool(probe.get("plotly"))
    shot = None
    if screenshot is not None and "errorText" not in nav:
        metrics = cdp.call("Page.getLayoutMetrics")
        size = metrics.get("cssContentSize") or metrics.get("contentSize") or {}
        height = int(min(max(size.get("height", 900), 300), 12000))
        cdp.call(
            "Emulation.setDeviceMetricsOverride",
            width=width,
            height=height,
            deviceScaleFactor=1,
            mobile=False,
        )
        data = cdp.call("Page.captureScreenshot", format="png", captureBeyondViewport=True)
        screenshot.parent.mkdir(parents=True, exist_ok=True)
        screenshot.write_bytes(base64.b64decode(data["data"]))
        shot = screenshot
        cdp.drain()
    errors = _console_errors(cdp.events)
    if "errorText" in nav:
        errors.insert(0, f"navigation failed: {nav['errorText']}")
    return PageReport(
        path=page,
        loaded=loaded,
        console_errors=tuple(errors),
        external_requests=tuple(_external_requests(cdp.events)),
        broken_links=tuple(broken_links(page, site_dir)),
        charts=len(probe.get("divs", [])),
        unrendered=tuple(_unrendered(probe)) if loaded else (),
        screenshot=shot,
    )


def _screenshot_path(base: Path | None, page: Path) -> Path | None:
    if base is None:
        return None
    return (
        base
        if page.name == "index.html"
        else base.with_name(f"{base.stem}-{page.stem}{base.suffix or '.png'}")
    )


def check_site(
    site_dir: str | Path,
    *,
    screenshot: str | Path | None = None,
    chromium: str | None = None,
    timeout_s: float = 60.0,
    width: int = 1400,
) -> SiteReport:
    """Open every page of a written site in headless Chromium and check it (see the module doc).

    Parameters
    ----------
    site_dir : path
        A folder written by :func:`dashboards.html.build_site` (any folder of ``*.html``).
    screenshot : path, optional
        Where to save the screenshot of ``index.html``; the other pages go beside it as
        ``<stem>-<page>.png``.
    chromium : str, optional
        The browser executable; default :func:`find_chromium`.
    timeout_s : float
        Limit for the browser to start, each page to load and its charts to render.
    width : int
        Viewport width in CSS pixels.

    Returns
    -------
    SiteReport

    Raises
    ------
    FileNotFoundError
        When ``site_dir`` is not a folder or holds no ``*.html`` page.
    BrowserError
        When no Chromium is found or it cannot be started or driven.
    """
    site = Path(site_dir)
    if not site.is_dir():
        raise FileNotFoundError(f"{site}: not a folder (expected a site written by build_site)")
    pages = sorted(site.glob("*.html"), key=lambda p: (p.name != "index.html", p.name))
    if not pages:
        raise FileNotFoundError(f"{site}: no *.html page to check")
    executable = chromium or find_chromium()
    if executable is None:
        raise BrowserError(
            f"no Chromium found on PATH (tried {', '.join(CHROMIUM_NAMES)}); "
            "install Debian's package: apt-get install chromium"
        )
    try:
        from websockets.exceptions import ConnectionClosed
        from websockets.sync.client import connect
    except ImportError:  # pragma: no cover - websockets comes with the dev extras
        raise BrowserError(
            "the browser check needs the 'websockets' package: pip install websockets"
        ) from None
    shot_base = Path(screenshot) if screenshot is not None else None
    reports = []
    with (
        _browser(executable, timeout_s) as ws_url,
        connect(ws_url, max_size=None, proxy=None, open_timeout=timeout_s) as ws,
    ):
        cdp = _DevTools(ws, timeout_s)
        product = cdp.call("Browser.getVersion").get("product", executable)
        for domain in ("Page", "Runtime", "Log", "Network"):
            cdp.call(f"{domain}.enable")
        for page in pages:
            shot = _screenshot_path(shot_base, page)
            reports.append(_check_page(cdp, page, site, shot, timeout_s=timeout_s, width=width))
        with contextlib.suppress(BrowserError, ConnectionClosed):
            cdp.call("Browser.close")  # a clean exit; _stop ends whatever is left
    return SiteReport(site_dir=site, pages=tuple(reports), browser=product)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m dashboards.check SITE_DIR [--screenshot OUT.png]``."""
    parser = argparse.ArgumentParser(
        prog="python -m dashboards.check",
        description="Open a linesight dashboard site in headless Chromium and check it.",
    )
    parser.add_argument("site_dir", type=Path, help="folder with index.html and its pages")
    parser.add_argument(
        "--screenshot", type=Path, default=None, help="PNG of index.html; other pages beside it"
    )
    parser.add_argument(
        "--chromium", default=None, help="browser executable (default: found on PATH)"
    )
    parser.add_argument("--timeout", type=float, default=60.0, help="seconds per page (default 60)")
    args = parser.parse_args(argv)
    try:
        report = check_site(
            args.site_dir,
            screenshot=args.screenshot,
            chromium=args.chromium,
            timeout_s=args.timeout,
        )
    except (FileNotFoundError, BrowserError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(report.summary())
    return 0 if report.ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
