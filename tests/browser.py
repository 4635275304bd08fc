"""A real headless Chromium (Debian's) driven over the DevTools protocol: open a local page, wait for
its script, and evaluate JavaScript in it (what the user's slider moves do, and reading back what the
page drew)."""

from __future__ import annotations

import contextlib
import json
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path


def chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        exe = shutil.which(name)
        if exe:
            return exe
    return None


class Page:
    def __init__(self, ws):
        self.ws, self.n = ws, 0

    def call(self, method: str, **params) -> dict:
        self.n += 1
        self.ws.send(json.dumps({"id": self.n, "method": method, "params": params}))
        while True:
            m = json.loads(self.ws.recv())
            if m.get("id") == self.n:
                if "error" in m:
                    raise RuntimeError(f"{method}: {m['error']}")
                return m["result"]

    def evaluate(self, expression: str):
        r = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"the page's script failed: {r['exceptionDetails']}")
        return r["result"].get("value")

    def console_errors(self) -> list:
        return self.evaluate("window.__errors || []")


@contextlib.contextmanager
def open_page(path: Path, ready: str = "!!window.echovox", timeout: float = 60.0):
    """Opens ``path`` in a fresh headless Chromium with networking off; yields a Page once ``ready``
    (a JavaScript expression) is true."""
    import websocket

    exe = chromium()
    if exe is None:
        raise RuntimeError("chromium not found")
    profile = tempfile.mkdtemp(prefix="echovox-chromium-")
    proc = subprocess.Popen(
        [
            exe,
            "--headless=new",
            "--no-sandbox",
            "--disable-gpu",
            "--no-first-run",
            "--proxy-server=127.0.0.1:9",  # nothing reachable: the page must work offline
            "--remote-debugging-port=0",
            f"--user-data-dir={profile}",
            "about:blank",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    ws = None
    try:
        port_file = Path(profile) / "DevToolsActivePort"
        end = time.monotonic() + timeout
        while not (port_file.exists() and port_file.read_text().strip()):
            if time.monotonic() > end or proc.poll() is not None:
                raise RuntimeError("chromium did not start its DevTools endpoint")
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        tabs = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{port}/json", timeout=10).read())
        url = next(t["webSocketDebuggerUrl"] for t in tabs if t["type"] == "page")
        ws = websocket.create_connection(url, timeout=timeout, suppress_origin=True)
        page = Page(ws)
        page.call("Page.enable")
        page.call("Page.navigate", url=Path(path).resolve().as_uri())
        while not page.evaluate(f"document.readyState === 'complete' && ({ready})"):
            if time.monotonic() > end:
                raise RuntimeError(f"the page did not get ready ({ready})")
            time.sleep(0.1)
        yield page
    finally:
        if ws is not None:
            ws.close()
        proc.kill()
        proc.wait()
        shutil.rmtree(profile, ignore_errors=True)
