"""One shard at a URL as a read-only stream, checked against its manifest as it is read.

- When it is opened, before any sample: the object's size against the manifest's (a shard cut
  short, or replaced by one of another size, stops here) and that it exists at all.
- As it is read: the bytes arrive in chunks (``CHUNK``), one fetched ahead in a thread, each a
  range request with the timeouts and retries of ``remote``; a chunk of the wrong length (the
  object changed while it was read) is an error. A server that ignores range requests (``python
  -m http.server``) sends the whole object for the first one, which is then read from memory.
- When its last chunk arrives, before the bytes in it are handed on: the sha256 of the whole
  object against the manifest's. The last chunk holds at least the last ``TAIL`` bytes (or a
  whole chunk, if smaller), so a tar reader reaches it when it reads the end-of-archive block;
  ``finish()`` reads whatever is left and checks, for a reader that stops at the last member.

A same-size change is therefore caught at the end of that shard: the samples before it were
handed on, then the run stops with one line naming the URL; never fewer samples and no silent
mix. (The sample count is the tar reader's check.)
"""

from __future__ import annotations

import hashlib
from concurrent.futures import Future, ThreadPoolExecutor

from ..errors import ShardChangedError
from .remote import read_remote_bytes, remote_size

CHUNK = 8 << 20
TAIL = 64 << 10
_VALIDATE = "check the upload against the manifest: 'mvitac publish' verifies it"


class RemoteShardStream:
    """``read(n)`` over the shard at ``url``; ``size``/``sha256`` are the manifest's (None:
    unchecked)."""

    def __init__(self, url: str, *, size: int | None, sha256: str | None, chunk: int = CHUNK):
        self.url, self.expected_sha256, self.chunk = url, sha256, max(chunk, 1)
        self.tail = min(TAIL, self.chunk)
        self.size = remote_size(url)  # a missing object is a RemoteError naming the url
        if size is not None and self.size != size:
            raise ShardChangedError(f"shard {url} is {self.size:,} bytes, its manifest says "
                                    f"{size:,}: it was cut short or changed ({_VALIDATE})")
        self.hash = hashlib.sha256()
        self.offset = self.fetched = 0  # bytes handed on / requested
        self.buffer, self.position = b"", 0
        self.closed = False
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="mvitac-fetch")
        self._pending: tuple[tuple[int, int], Future] | None = self._request()
        if self.size == 0:
            self._verify()

    # -- fetching ---------------------------------------------------------------------------------
    def _request(self) -> tuple[tuple[int, int], Future] | None:
        if self.fetched >= self.size:
            return None
        start = self.fetched
        end = min(start + self.chunk, self.size)
        if self.size - end < self.tail:  # the end-of-archive block and what follows: one chunk
            end = self.size
        self.fetched = end
        return (start, end), self._pool.submit(read_remote_bytes, self.url, start, end)

    def _next_chunk(self) -> bool:
        if self._pending is None:
            return False
        (start, end), future = self._pending
        data = future.result()  # a fetch's error, raised here
        if len(data) != end - start:
            if start != 0 or len(data) != self.size:
                raise ShardChangedError(f"shard {self.url}: bytes {start:,}..{end:,} came back as "
                                        f"{len(data):,} bytes: it changed while it was read")
            self.fetched = self.size  # a server that ignores range requests sent it whole
        self.buffer, self.position = data, 0
        self.hash.update(self.buffer)
        self._pending = self._request()
        if self._pending is None:  # every byte hashed: check before handing on the last ones
            self._verify()
        return True

    def _verify(self) -> None:
        digest = self.hash.hexdigest()
        if self.expected_sha256 is not None and digest != self.expected_sha256:
            raise ShardChangedError(f"shard {self.url} has sha256 {digest[:16]}…, its manifest "
                                    f"says {self.expected_sha256[:16]}…: it changed since it "
                                    f"was written ({_VALIDATE})")

    # -- the stream -------------------------------------------------------------------------------
    def read(self, n: int = -1) -> bytes:
        if self.closed:
            raise ValueError(f"read from the closed stream of {self.url}")
        want = self.size - self.offset if n is None or n < 0 else n
        parts = []
        while want > 0 and (self.position < len(self.buffer) or self._next_chunk()):
            part = self.buffer[self.position:self.position + want]
            self.position += len(part)
            want -= len(part)
            parts.append(part)
        data = b"".join(parts)
        self.offset += len(data)
        return data

    def finish(self) -> None:
        """Read to the end (the checks above run); for a reader done with the last member."""
        while self.read(1 << 20):
            pass

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return False

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            if self._pending is not None:
                self._pending[1].cancel()
            self._pool.shutdown(wait=False)
            self.buffer = b""

    def __enter__(self) -> "RemoteShardStream":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
