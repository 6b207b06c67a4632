"""Open an HTML report in headless Chromium and check it *from the browser*: every image decoded
(naturalWidth > 0), every table has body rows, no console error, no exception, no network request
outside the report's folder; optionally save a full-page screenshot.

Why the DevTools protocol (over `websockets`, already a dependency) rather than parsing the HTML:
only the browser knows whether an image actually loads and decodes and whether it logged an error.
Needs Debian's ``chromium`` (installed by ``scripts/setup.sh``).
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["BrowserCheck", "check_in_browser", "chromium_path"]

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


def check_in_browser(page: str | os.PathLike, screenshot: str | os.PathLike | None = None, width: int = 1280,
                     timeout: float = 90.0, max_height: int = 16000) -> BrowserCheck:  # fmt: skip
    """Load ``page`` (a local file) in headless Chromium and return what the browser saw."""
    exe = chromium_path()
    if exe is None:
        raise FileNotFoundError("chromium is not installed (scripts/setup.sh installs Debian's 'chromium' package)")
    page = Path(page).resolve()
    profile = Path(tempfile.mkdtemp(prefix="ragrasp-chromium-"))
    proc = subprocess.Popen([exe, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-extensions",
                             "--disable-background-networking", "--remote-debugging-port=0", f"--user-data-dir={profile}",
                             f"--window-size={width},900", "about:blank"],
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
        cdp.call("Page.navigate", url=page.as_uri())
        cdp.wait_event("Page.loadEventFired", timeout)
        probe = json.loads(cdp.call("Runtime.evaluate", expression=_PROBE, returnByValue=True)["result"]["value"])
        errors, requests = [], []
        for e in cdp.events:
            m, p = e.get("method"), e.get("params", {})
            if m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                errors.append(" ".join(str(a.get("value", a.get("description", ""))) for a in p.get("args", [])))
            elif m == "Runtime.exceptionThrown":
                errors.append(p["exceptionDetails"].get("text", "exception"))
            elif m == "Log.entryAdded" and p["entry"]["level"] == "error":
                errors.append(f"{p['entry'].get('text', '')} {p['entry'].get('url', '')}".strip())
            elif m == "Network.requestWillBeSent":
                requests.append(p["request"]["url"])
        if screenshot is not None:
            h = int(min(probe["height"], max_height))
            cdp.call("Emulation.setDeviceMetricsOverride", width=width, height=h, deviceScaleFactor=1, mobile=False)
            shot = cdp.call("Page.captureScreenshot", format="png", captureBeyondViewport=False)
            from ragrasp.atomic import atomic_path

            with atomic_path(Path(screenshot)) as tmp:
                tmp.write_bytes(base64.b64decode(shot["data"]))
        cdp.ws.close()
        return BrowserCheck(probe["imgs"], probe["tables"], errors, requests, probe["sections"], probe["title"])
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
        shutil.rmtree(profile, ignore_errors=True)
