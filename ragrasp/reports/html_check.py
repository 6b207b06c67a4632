"""Open an HTML report in headless Chromium and check it *from the browser*: every image decoded
(naturalWidth > 0), every table has body rows, no console error, no exception, no network request
outside the report's folder; optionally save a full-page screenshot.

Why the DevTools protocol (over `websockets`, already a dependency) rather than parsing the HTML:
only the browser knows whether an image actually loads and decodes and whether it logged an error.
Needs Debian's ``chromium`` (installed by ``scripts/setup.sh``). WebGL (the 3D grasp viewer) runs on
SwiftShader, Chromium's CPU renderer, so the check needs no GPU. `browser_page` keeps a page open for
further questions (`BrowserPage.evaluate`, `BrowserPage.screenshot` of a region): the viewer test looks
at its canvas with the hand shown and hidden.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["BrowserCheck", "BrowserPage", "browser_page", "check_in_browser", "chromium_path"]

#: Chromium flags: headless, no profile state, nothing fetched by the browser itself, WebGL on SwiftShader.
_FLAGS = ("--headless", "--no-sandbox", "--no-first-run", "--disable-extensions", "--disable-background-networking",
          "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--remote-debugging-port=0")  # fmt: skip

_PROBE = """(() => {
  const imgs = [...document.images].map(i => ({src: i.getAttribute('src'), ok: i.complete && i.naturalWidth > 0}));
  const tables = [...document.querySelectorAll('table')].map(t => t.querySelectorAll('tbody tr').length);
  return JSON.stringify({imgs, tables, height: document.documentElement.scrollHeight, title: document.title,
                         sections: [...document.querySelectorAll('h2')].map(h => h.textContent)});
})()"""


@dataclass
class BrowserCheck:
    images: list[dict]
    table_rows: list[int]
    console_errors: list[str] = field(default_factory=list)
    requests: list[str] = field(default_factory=list)
    sections: list[str] = field(default_factory=list)
    title: str = ""

    @property
    def broken_images(self) -> list[str]:
        return [i["src"] for i in self.images if not i["ok"]]

    @property
    def empty_tables(self) -> int:
        return sum(1 for n in self.table_rows if n == 0)


def chromium_path() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(name)
        if found:
            return found
    return None


class _Cdp:
    def __init__(self, url: str):
        from websockets.sync.client import connect

        self.ws = connect(url, max_size=64 * 2**20, open_timeout=30)
        self.next_id, self.events = 0, []

    def call(self, method: str, timeout: float = 60.0, **params) -> dict:
        self.next_id += 1
        my = self.next_id
        self.ws.send(json.dumps({"id": my, "method": method, "params": params}))
        end = time.monotonic() + timeout
        while True:
            msg = json.loads(self.ws.recv(timeout=max(0.1, end - time.monotonic())))
            if msg.get("id") == my:
                if "error" in msg:
                    raise RuntimeError(f"CDP {method}: {msg['error']}")
                return msg.get("result", {})
            self.events.append(msg)

    def wait_event(self, name: str, timeout: float = 60.0) -> None:
        end = time.monotonic() + timeout
        if any(e.get("method") == name for e in self.events):
            return
        while time.monotonic() < end:
            msg = json.loads(self.ws.recv(timeout=max(0.1, end - time.monotonic())))
            self.events.append(msg)
            if msg.get("method") == name:
                return
        raise TimeoutError(f"no {name} within {timeout} s")


class BrowserPage:
    """An open page in headless Chromium (see `browser_page`)."""

    def __init__(self, cdp: _Cdp, width: int):
        self.cdp, self.width = cdp, width

    def evaluate(self, expression: str, timeout: float = 60.0):
        """The JSON-able value of ``expression`` in the page (a thrown error raises RuntimeError)."""
        res = self.cdp.call("Runtime.evaluate", timeout, expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in res:
            raise RuntimeError(f"in the page: {res['exceptionDetails'].get('exception', {}).get('description', res)}")
        return res["result"].get("value")

    def wait_for(self, expression: str, timeout: float = 60.0) -> None:
        """Poll until ``expression`` is truthy in the page."""
        end = time.monotonic() + timeout
        while not self.evaluate(expression):
            if time.monotonic() > end:
                raise TimeoutError(f"the page did not reach {expression!r} within {timeout} s")
            time.sleep(0.1)

    def screenshot(self, clip: dict | None = None) -> bytes:
        """PNG bytes of the viewport, or of ``clip`` ({x, y, width, height} in CSS pixels)."""
        params = {"format": "png", "captureBeyondViewport": False}
        if clip is not None:
            params["clip"] = {**clip, "scale": 1}
        return base64.b64decode(self.cdp.call("Page.captureScreenshot", **params)["data"])

    def console_errors(self) -> list[str]:
        """Console errors, uncaught exceptions and failed loads the page logged so far."""
        errors = []
        for e in self.cdp.events:
            m, p = e.get("method"), e.get("params", {})
            if m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                errors.append(" ".join(str(a.get("value", a.get("description", ""))) for a in p.get("args", [])))
            elif m == "Runtime.exceptionThrown":
                d = p["exceptionDetails"]
                errors.append(d.get("exception", {}).get("description") or d.get("text", "exception"))
            elif m == "Log.entryAdded" and p["entry"]["level"] == "error":
                errors.append(f"{p['entry'].get('text', '')} {p['entry'].get('url', '')}".strip())
        return errors

    def requests(self) -> list[str]:
        return [e["params"]["request"]["url"] for e in self.cdp.events if e.get("method") == "Network.requestWillBeSent"]


@contextmanager
def browser_page(url: str, width: int = 1280, height: int = 900, timeout: float = 90.0) -> Iterator[BrowserPage]:
    """Headless Chromium with ``url`` (a page file path or an http URL) loaded; closed on exit."""
    exe = chromium_path()
    if exe is None:
        raise FileNotFoundError("chromium is not installed (scripts/setup.sh installs Debian's 'chromium' package)")
    if "://" not in str(url):
        url = Path(url).resolve().as_uri()
    profile = Path(tempfile.mkdtemp(prefix="ragrasp-chromium-"))
    proc = subprocess.Popen([exe, *_FLAGS, f"--user-data-dir={profile}", f"--window-size={width},{height}", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        port_file, end = profile / "DevToolsActivePort", time.monotonic() + timeout
        while not port_file.exists() or not port_file.read_text().strip():
            if time.monotonic() > end or proc.poll() is not None:
                raise RuntimeError(f"chromium did not start (exit {proc.poll()})")
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        import httpx

        targets = httpx.get(f"http://127.0.0.1:{port}/json/list", timeout=30).json()
        cdp = _Cdp(next(t for t in targets if t["type"] == "page")["webSocketDebuggerUrl"])
        for domain in ("Page", "Runtime", "Log", "Network"):
            cdp.call(f"{domain}.enable")
        cdp.call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)
        cdp.call("Page.navigate", url=str(url))
        cdp.wait_event("Page.loadEventFired", timeout)
        try:
            yield BrowserPage(cdp, width)
        finally:
            cdp.ws.close()
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
        shutil.rmtree(profile, ignore_errors=True)


def check_in_browser(page: str | os.PathLike, screenshot: str | os.PathLike | None = None, width: int = 1280,
                     timeout: float = 90.0, max_height: int = 16000) -> BrowserCheck:  # fmt: skip
    """Load ``page`` (a local file) in headless Chromium and return what the browser saw."""
    with browser_page(page, width=width, timeout=timeout) as bp:
        probe = json.loads(bp.evaluate(_PROBE))
        errors, requests = bp.console_errors(), bp.requests()
        if screenshot is not None:
            h = int(min(probe["height"], max_height))
            bp.cdp.call("Emulation.setDeviceMetricsOverride", width=width, height=h, deviceScaleFactor=1, mobile=False)
            shot = bp.screenshot()
            from ragrasp.atomic import atomic_path

            with atomic_path(Path(screenshot)) as tmp:
                tmp.write_bytes(shot)
        return BrowserCheck(probe["imgs"], probe["tables"], errors, requests, probe["sections"], probe["title"])
