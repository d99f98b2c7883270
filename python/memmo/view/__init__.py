"""`memmo view`: a browser 3-D viewer (meshcat's three.js viewer) for libraries, grids and runs.

    memmo view out/library/talos-arm6-avoid.parquet           # serves http://127.0.0.1:7000/
    memmo view out/mpc/avoid-arm6-memory --port 8080
    memmo view out/grid/talos-arm6-avoid --export grid.html   # a self-contained page, no server

From Python: ``memmo.view.page(path)`` returns the page (str), ``memmo.view.serve(path, port)``
serves it until interrupted, ``memmo.view.export(path, file)`` writes it.
"""

from __future__ import annotations

import argparse
import errno
import json
import sys
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Optional, Sequence
from urllib.parse import parse_qs, urlparse

from ._scene import ViewError, detect, open_view, viewer_js

__all__ = ["ViewError", "detect", "page", "export", "make_server", "serve", "main"]

_TEMPLATE = Path(__file__).with_name("page.html")


def _render(view, exported: bool, embed: Optional[list[int]] = None) -> str:
    data = view.page_data(embed=embed)
    data["exported"] = exported
    blob = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    html = _TEMPLATE.read_text()
    html = html.replace("__TITLE__", data["title"])
    html = html.replace("/*MESHCAT_JS*/", viewer_js().replace("</script", "<\\/script"))
    return html.replace("/*MEMMO_DATA*/", blob)


def page(path, exported: bool = False, embed_limit: int = 40) -> str:
    """The viewer page of a library file, grid folder or run folder."""
    view = open_view(Path(path))
    embed = None
    if exported and view.kind == "library":
        ids = [t["id"] for t in view.ok]
        step = max(1, len(ids) // max(embed_limit, 1))
        embed = ids[::step][:embed_limit]
    return _render(view, exported, embed)


def export(path, out, embed_limit: int = 40) -> Path:
    """Writes the self-contained page (meshcat's viewer, the meshes and the data inlined)."""
    out = Path(out)
    if out.parent and not out.parent.is_dir():
        raise ViewError(f"the folder of {out} does not exist")
    out.write_text(page(path, exported=True, embed_limit=embed_limit))
    return out


class _Handler(BaseHTTPRequestHandler):
    view = None
    html = b""
    lock = threading.Lock()

    def log_message(self, fmt, *args):  # quiet: one line per request is noise in a terminal
        pass

    def _send(self, code: int, body: bytes, ctype: str):
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def _json(self, code: int, obj):
        self._send(code, json.dumps(obj, allow_nan=False).encode(), "application/json")

    def do_GET(self):
        url = urlparse(self.path)
        args = {k: v[-1] for k, v in parse_qs(url.query).items()}
        try:
            if url.path in ("/", "/index.html"):
                return self._send(200, self.html, "text/html; charset=utf-8")
            if url.path == "/api/trajectory" and self.view.kind == "library":
                with self.lock:
                    return self._json(200, self.view.trajectory(int(args["id"])))
            if url.path == "/api/solve" and self.view.kind == "grid":
                with self.lock:
                    return self._json(200, self.view.solve(int(args["target"]), args.get("method", "static")))
            if url.path == "/api/health":
                return self._json(200, {"kind": self.view.kind})
            return self._json(404, {"error": f"no such page: {url.path}"})
        except (BrokenPipeError, ConnectionResetError):  # the page went away before the answer
            return None
        except (KeyError, ValueError) as e:
            return self._json(400, {"error": f"bad request: {e}"})
        except ViewError as e:
            return self._json(400, {"error": str(e)})
        except Exception as e:  # a solver error: tell the page, keep serving
            return self._json(500, {"error": f"{type(e).__name__}: {e}"})


def make_server(path, port: int = 7000, host: str = "127.0.0.1") -> ThreadingHTTPServer:
    """A server (not yet serving) for the page of `path`; ``server.server_port`` is the port."""
    view = open_view(Path(path))
    handler = type("Handler", (_Handler,), {"view": view, "html": _render(view, False).encode()})
    try:
        server = ThreadingHTTPServer((host, port), handler)
    except OSError as e:
        if e.errno == errno.EADDRINUSE:
            raise ViewError(f"port {port} on {host} is in use (pick another with --port)") from None
        raise ViewError(f"cannot listen on {host}:{port}: {e.strerror}") from None
    server.daemon_threads = True
    return server


def serve(path, port: int = 7000, host: str = "127.0.0.1") -> None:
    server = make_server(path, port, host)
    print(f"memmo view: {detect(Path(path))} {path} at http://{host}:{server.server_port}/ (Ctrl-C to stop)", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()


def _port(s: str) -> int:
    try:
        p = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {s!r}") from None
    if not 0 <= p <= 65535:
        raise argparse.ArgumentTypeError(f"port {p} is out of 0..65535")
    return p


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise ViewError(message)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """`memmo view PATH [--port P] [--export FILE.html]`; returns the exit code."""
    ap = _Parser(prog="memmo view", description="Browser 3-D viewer of a library file, a grid folder "
                 "(memmo grid) or a closed-loop run folder (memmo mpc / memmo walk).")
    ap.add_argument("path", help="library .parquet, grid folder or run folder")
    ap.add_argument("--port", type=_port, default=7000, help="port on 127.0.0.1 (default 7000; 0: any free port)")
    ap.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    ap.add_argument("--export", metavar="FILE.html", help="write a self-contained page instead of serving")
    ap.add_argument("--embed", type=int, default=40, help="trajectories a library's exported page embeds (40)")
    try:
        a = ap.parse_args(list(sys.argv[1:] if argv is None else argv))
        if a.export:
            out = export(a.path, a.export, embed_limit=a.embed)
            print(f"memmo view: wrote {out}")
        else:
            serve(a.path, a.port, a.host)
        return 0
    except ViewError as e:
        print(f"memmo: {e}", file=sys.stderr)
        return 2
