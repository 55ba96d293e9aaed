"""A local stand-in for object storage: an HTTP server on 127.0.0.1 that waits ``latency``
seconds before the first byte of every response (like an object store's time to first byte),
then streams the file. It serves one folder, only on the loopback address, and shuts itself down
after ``lifetime`` seconds even if nobody stops it."""

from __future__ import annotations

import functools
import threading
import time
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path


class _Handler(SimpleHTTPRequestHandler):
    def do_GET(self) -> None:
        time.sleep(self.server.latency)
        try:
            super().do_GET()
        except (BrokenPipeError, ConnectionResetError):
            pass  # the loader stopped reading a shard when the timed batches were done

    def log_message(self, *args) -> None:  # no per-request lines on the bench's output
        pass


class LatencyServer:
    def __init__(self, root: Path, latency: float = 0.02, lifetime: float = 900.0):
        handler = functools.partial(_Handler, directory=str(root))
        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), handler)
        self.httpd.daemon_threads = True
        self.httpd.latency = latency
        self.root = Path(root)
        self._timer = threading.Timer(lifetime, self.httpd.shutdown)
        self._timer.daemon = True

    def url(self, path: Path) -> str:
        relative = Path(path).resolve().relative_to(self.root.resolve())
        return f"http://127.0.0.1:{self.httpd.server_address[1]}/{relative.as_posix()}"

    def __enter__(self) -> "LatencyServer":
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()
        self._timer.start()
        return self

    def __exit__(self, *exc) -> None:
        self._timer.cancel()
        self.httpd.shutdown()
        self.httpd.server_close()
