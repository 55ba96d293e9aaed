"""Real servers on 127.0.0.1 for the remote-folder tests: an HTTP file server (range requests,
as object stores and CDNs serve them) that can be told to misbehave per file, and moto's
S3-compatible server. Nothing leaves the machine."""

from __future__ import annotations

import os
import re
import threading
import time
import urllib.request
from contextlib import contextmanager
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import unquote, urlsplit


@dataclass
class Faults:
    """What the server does wrong, by path below its root (``tag/by_video/train-000000.tar``)."""

    slow: dict[str, float] = field(default_factory=dict)  # seconds before answering a GET
    drops: dict[str, int] = field(default_factory=dict)  # GETs to cut off halfway (then fine)
    gone: set[str] = field(default_factory=set)  # 404 although the file exists
    no_ranges: bool = False  # answer every GET with the whole file, as python -m http.server does
    requests: list[tuple[str, str, str]] = field(default_factory=list)  # (method, path, range)


def _handler(root: Path, faults: Faults):
    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"

        def log_message(self, *args):  # quiet
            pass

        def _file(self) -> tuple[str, Path | None]:
            rel = unquote(urlsplit(self.path).path).lstrip("/")
            path = (root / rel).resolve()
            ok = path.is_file() and root.resolve() in path.parents and rel not in faults.gone
            return rel, path if ok else None

        def _not_found(self):
            self.send_response(404)
            self.send_header("Content-Length", "0")
            self.end_headers()

        def do_HEAD(self):
            rel, path = self._file()
            faults.requests.append(("HEAD", rel, ""))
            if path is None:
                return self._not_found()
            self.send_response(200)
            self.send_header("Content-Length", str(path.stat().st_size))
            self.send_header("Accept-Ranges", "bytes")
            self.end_headers()

        def do_GET(self):
            rel, path = self._file()
            wanted = self.headers.get("Range", "")
            faults.requests.append(("GET", rel, wanted))
            if path is None:
                return self._not_found()
            time.sleep(faults.slow.get(rel, 0))
            size = path.stat().st_size
            match = re.fullmatch(r"bytes=(\d+)-(\d*)", wanted)
            start, end = 0, size
            if match and not faults.no_ranges:
                start = int(match[1])
                end = min(int(match[2]) + 1, size) if match[2] else size
                self.send_response(206)
                self.send_header("Content-Range", f"bytes {start}-{end - 1}/{size}")
            else:
                self.send_response(200)
            with open(path, "rb") as f:
                f.seek(start)
                body = f.read(end - start)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            if faults.drops.get(rel, 0) > 0:
                faults.drops[rel] -= 1
                self.wfile.write(body[:len(body) // 2])
                self.wfile.flush()
                self.close_connection = True
                self.connection.shutdown(2)  # the connection drops mid-body
                return
            self.wfile.write(body)

    return Handler


class _QuietServer(ThreadingHTTPServer):
    def handle_error(self, request, client_address):  # a client that gave up (timed out)
        pass


@contextmanager
def http_server(root: Path):
    """``(base URL, Faults)`` of a server of the files under ``root``."""
    faults = Faults()
    server = _QuietServer(("127.0.0.1", 0), _handler(Path(root), faults))
    server.daemon_threads = True
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}", faults
    finally:
        server.shutdown()
        server.server_close()


S3_ENV = {"AWS_ACCESS_KEY_ID": "testing", "AWS_SECRET_ACCESS_KEY": "testing",
          "AWS_DEFAULT_REGION": "us-east-1", "AWS_SESSION_TOKEN": "testing"}


@contextmanager
def s3_server(monkeypatch, bucket: str = "bucket"):
    """A local S3-compatible server (moto), the environment pointing at it as a user's would
    (``AWS_ENDPOINT_URL``, credentials); yields a boto3 client for arranging objects."""
    import boto3
    from moto.server import ThreadedMotoServer

    server = ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    host, port = server.get_host_and_port()
    endpoint = f"http://{host}:{port}"
    for name, value in {**S3_ENV, "AWS_ENDPOINT_URL": endpoint}.items():
        monkeypatch.setenv(name, value)
    for name in ("AWS_PROFILE", "AWS_ENDPOINT_URL_S3", "AWS_CONFIG_FILE"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("AWS_SHARED_CREDENTIALS_FILE", os.devnull)
    # moto keeps its state per process, not per server: start from an empty one
    urllib.request.urlopen(urllib.request.Request(f"{endpoint}/moto-api/reset", method="POST"))
    client = boto3.client("s3", endpoint_url=endpoint)
    client.create_bucket(Bucket=bucket)
    try:
        yield client
    finally:
        server.stop()


def upload_folder(client, folder: Path, bucket: str, prefix: str) -> None:
    """``folder`` as-is under ``s3://bucket/prefix`` (what ``aws s3 sync`` does)."""
    for path in sorted(Path(folder).rglob("*")):
        if path.is_file():
            client.upload_file(str(path), bucket, f"{prefix}/{path.relative_to(folder).as_posix()}")


def read_keys(shards, chunk: int | None = None) -> list[str]:
    """The sample keys of remote shards (``Shard``s that ``resolve_split`` made from the remote
    manifest), read by the checked tar reader (``tarread.read_shard``) through the checked
    ``RemoteShardStream`` it opens (or one fetching ``chunk`` bytes a request)."""
    from mvitac.shards.remote_stream import RemoteShardStream
    from mvitac.shards.tarread import read_shard

    keys = []
    for shard in shards:
        stream = (RemoteShardStream(shard.url, size=shard.bytes, sha256=shard.sha256, chunk=chunk)
                  if chunk else None)
        keys += [raw["__key__"] for raw in read_shard(shard, fields=(), stream=stream)]
    return keys
