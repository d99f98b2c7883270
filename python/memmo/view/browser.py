"""A headless Chromium driven through the DevTools protocol (a small websocket client), to look
at `memmo view` pages without a window: the tests and the README's screenshots use it.

    with Browser() as b:                       # Debian's chromium (or $MEMMO_CHROMIUM)
        b.open("http://127.0.0.1:7000/")
        b.wait("window.memmo && window.memmo.ready")
        png = b.screenshot()                   # PNG bytes

WebGL runs on SwiftShader (the CPU), so no GPU or display is needed.
"""

from __future__ import annotations

import base64
import itertools
import json
import os
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any, Optional

FLAGS = [
    "--headless=new", "--no-sandbox", "--no-first-run", "--no-default-browser-check", "--disable-extensions",
    "--disable-background-networking", "--disable-dev-shm-usage", "--hide-scrollbars", "--mute-audio",
    "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist",
]


def chromium_path() -> str:
    for c in (os.environ.get("MEMMO_CHROMIUM"), "chromium", "chromium-browser"):
        if c and shutil.which(c):
            return shutil.which(c)
    raise FileNotFoundError("chromium is not installed (apt-get install -y chromium; scripts/setup does it)")


class BrowserError(RuntimeError):
    pass


class Browser:
    def __init__(self, width: int = 1280, height: int = 800, timeout: float = 60.0):
        from websockets.sync.client import connect

        self._dir = tempfile.mkdtemp(prefix="memmo-chromium-")
        self._proc = subprocess.Popen(
            [chromium_path(), *FLAGS, f"--window-size={width},{height}", "--remote-debugging-port=0",
             f"--user-data-dir={self._dir}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        port_file = Path(self._dir) / "DevToolsActivePort"
        deadline = time.monotonic() + timeout
        while not port_file.is_file() or not port_file.read_text().strip():
            if self._proc.poll() is not None or time.monotonic() > deadline:
                self.close()
                raise BrowserError("chromium did not start its DevTools endpoint")
            time.sleep(0.05)
        port = int(port_file.read_text().split()[0])
        targets = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10))
        page = next(t for t in targets if t.get("type") == "page")
        self._ws = connect(page["webSocketDebuggerUrl"], max_size=None, open_timeout=timeout).__enter__()
        self._ids = itertools.count(1)
        self.timeout = timeout
        self.width, self.height = width, height
        self.call("Page.enable")
        self.call("Runtime.enable")
        self.call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)

    def call(self, method: str, **params) -> dict:
        """One DevTools command; returns its result (events meanwhile are dropped)."""
        i = next(self._ids)
        self._ws.send(json.dumps({"id": i, "method": method, "params": params}))
        while True:
            msg = json.loads(self._ws.recv(timeout=self.timeout))
            if msg.get("id") == i:
                if "error" in msg:
                    raise BrowserError(f"{method}: {msg['error'].get('message')}")
                return msg.get("result", {})

    def eval(self, expr: str, await_promise: bool = True) -> Any:
        r = self.call("Runtime.evaluate", expression=expr, returnByValue=True, awaitPromise=await_promise)
        if "exceptionDetails" in r:
            d = r["exceptionDetails"]
            raise BrowserError(f"{expr[:60]}: {d.get('exception', {}).get('description') or d.get('text')}")
        return r.get("result", {}).get("value")

    def open(self, url: str) -> None:
        self.call("Page.navigate", url=url)

    def wait(self, expr: str, timeout: Optional[float] = None) -> Any:
        deadline = time.monotonic() + (timeout or self.timeout)
        while True:
            try:
                v = self.eval(f"Boolean({expr})")
            except BrowserError:
                v = False
            if v:
                return v
            if time.monotonic() > deadline:
                err = None
                try:
                    err = self.eval("window.memmo && window.memmo.error")
                except BrowserError:
                    pass
                raise BrowserError(f"timed out waiting for {expr}" + (f" (page error: {err})" if err else ""))
            time.sleep(0.1)

    def screenshot(self) -> bytes:
        return base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])

    def close(self) -> None:
        ws = getattr(self, "_ws", None)
        if ws is not None:
            try:
                ws.close()
            except Exception:
                pass
        if self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def shoot(path, png, sample: Optional[int] = None, setup: Optional[str] = None, width: int = 1280, height: int = 800) -> Path:
    """Serves the `memmo view` page of `path` on a free port, opens it in headless Chromium and
    writes a screenshot to `png`: at `sample` (default: the first; -1: the last), after the
    JavaScript `setup` (e.g. choosing a trajectory) when given."""
    import threading

    from . import make_server

    server = make_server(path, port=0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        with Browser(width, height) as b:
            b.open(f"http://127.0.0.1:{server.server_port}/")
            b.wait("window.memmo && window.memmo.ready", timeout=120)
            if setup:
                b.eval(setup)
            if sample is not None:
                b.eval(f"window.memmo.setSample({sample} < 0 ? window.memmo.nSamples() + ({sample}) : {sample})")
            b.eval("window.memmo.rendered()")
            Path(png).write_bytes(b.screenshot())
    finally:
        server.shutdown()
        server.server_close()
    return Path(png)


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(prog="python -m memmo.view.browser", description="Screenshot of a memmo view page")
    ap.add_argument("path")
    ap.add_argument("png")
    ap.add_argument("--sample", type=int, default=None, help="sample to show (-1: the last)")
    ap.add_argument("--setup", default=None, help="JavaScript run on the page first")
    a = ap.parse_args()
    print(shoot(a.path, a.png, a.sample, a.setup))
