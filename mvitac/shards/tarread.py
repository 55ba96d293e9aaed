"""The one tar reader: every reader of shards (trainer, probe, ``mvitac.data``, ``validate``,
``inspect``) reads them here, with every check of docs/shards.md "What readers take in" on.
Headers are parsed here (ustar blocks), not by ``tarfile``, which reads an extended header of any
length into memory first; members a reader does not want are skipped unread (a seek)."""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path
from typing import BinaryIO, Callable, Iterator, NamedTuple

from ..errors import DownloadError, RemoteError, ShardChangedError, UnsafeFieldError, UnsafeShardError
from . import schema
from .generation import instead, reconverted
from .model import Shard, is_remote
from .reader import image_problem
from .remote import is_dataset_url
from .tario import Sample

BLOCK = 512
_COMPRESSED = {b"\x1f\x8b": "gzip", b"BZh": "bzip2", b"\xfd7zXZ\x00": "xz",
               b"\x28\xb5\x2f\xfd": "zstd", b"\x04\x22\x4d\x18": "lz4"}
VALIDATE = "run 'mvitac validate' on the dataset folder, then convert or copy it again"


class Member(NamedTuple):
    offset: int  # of its data in the file
    size: int
    data: bytes | None  # None: skipped unread


def open_shard(shard: Shard) -> BinaryIO:
    """A local shard; one at a dataset URL as a stream that checks the size and sha256 its
    manifest records (``remote_stream``; unchecked when no manifest lists it); a ``pipe:``
    command through webdataset's opener."""
    if is_dataset_url(shard.url):
        from .remote_stream import RemoteShardStream

        return RemoteShardStream(shard.url, size=shard.bytes, sha256=shard.sha256)
    if is_remote(shard.url):
        from webdataset.gopen import gopen  # imports torch: only for pipes

        return gopen(shard.url)
    return open(shard.url, "rb")


def opened_local(shard: Shard) -> BinaryIO:
    """A local shard opened for reading; one gone because its folder was converted again is that
    one-line error (``generation``)."""
    try:
        return open(shard.url, "rb")
    except FileNotFoundError as error:
        raise instead(shard.url, error) from None


def download_error(url: str, error: OSError) -> DownloadError:
    """One line for a ``pipe:`` shard whose command failed: webdataset reports it as the whole
    command line, the exit status inside."""
    reason = str(error.args[0] if error.args else error)
    found = re.search(r"exit (\d+)", reason)
    said = f"its command exited with status {found[1]}" if found else (error.strerror or reason)
    return DownloadError(f"cannot read shard {url}: {said}")


def check_size(shard: Shard) -> None:
    """A listed shard whose file size differs from the manifest's was cut short or changed."""
    size = os.path.getsize(shard.url) if shard.bytes and os.path.isfile(shard.url) else shard.bytes
    if size != shard.bytes:
        raise ShardChangedError(f"shard {shard.url} is {size:,} bytes, its manifest says "
                                f"{shard.bytes:,}: it was cut short or changed since it was "
                                f"written ({VALIDATE})")


def _number(field: bytes) -> int | None:
    if field[:1] and field[0] & 0x80:  # base-256 (GNU), for sizes over 8 GiB
        return int.from_bytes(field[1:], "big")
    try:
        return int(field.strip(b"\0 ") or b"0", 8)
    except ValueError:
        return None


class _Tar:
    """The members of one opened tar: iterating yields ``(name, size, offset)``; a member whose
    ``data()`` the consumer does not ask for before the next one is skipped unread."""

    def __init__(self, stream: BinaryIO, url: str):
        self.stream, self.url, self.offset, self._unread = stream, url, 0, 0
        try:  # a local file: skip by seeking, and know where it ends
            self.end = os.fstat(stream.fileno()).st_size if stream.seekable() else None
        except (AttributeError, OSError, ValueError):
            self.end = None

    def _cut(self) -> ShardChangedError:
        return ShardChangedError(f"cannot read shard {self.url}: it ends inside a member at byte "
                                 f"{self.offset:,} (cut short)")

    def _read(self, n: int) -> bytes:
        chunks = []
        while n and (chunk := self.stream.read(n)):
            chunks.append(chunk)
            n -= len(chunk)
            self.offset += len(chunk)
        return b"".join(chunks)

    def _skip(self, n: int) -> None:
        if self.end is not None and self.offset + n <= self.end:
            self.offset = self.stream.seek(n, os.SEEK_CUR)
        elif self.end is not None or len(self._read(n)) < n:  # past the end, or a stream
            raise self._cut()

    def data(self) -> bytes:
        size, self._unread = self._unread, 0
        data = self._read(size)
        if len(data) < size:
            raise self._cut()
        return data

    def __iter__(self) -> Iterator[tuple[str, int, int]]:
        while True:
            first, block = self.offset == 0, self._read(BLOCK)
            kind = next((k for magic, k in _COMPRESSED.items() if block.startswith(magic)), None)
            if first and kind:
                raise UnsafeShardError(f"shard {self.url} is a {kind}-compressed tar: mvitac "
                                       "reads plain (uncompressed) tar shards only")
            if not block or block == bytes(BLOCK):
                return  # the archive's end (or a file that ends at a member boundary)
            if len(block) < BLOCK:
                raise self._cut()
            if _number(block[148:156]) != sum(block[:148]) + 8 * 32 + sum(block[156:]):
                raise ShardChangedError(f"cannot read shard {self.url}: no tar header at byte "
                                        f"{self.offset - BLOCK:,} (not a tar, or damaged)")
            name = block[:100].split(b"\0", 1)[0]
            prefix = block[345:500].split(b"\0", 1)[0] if block[257:262] == b"ustar" else b""
            name = (prefix + b"/" + name if prefix else name).decode("utf-8", "replace")
            if block[156:157] not in (b"0", b"\0"):
                raise UnsafeShardError(f"shard {self.url}: member {name!r} is not a regular file "
                                       "(a link, folder or extended header: mvitac reads ustar)")
            size = self._unread = _number(block[124:136]) or 0
            yield name, size, self.offset
            self._skip(self._unread + (-size % BLOCK))


def _field_of(name: str, size: int, url: str) -> tuple[str, str]:
    """(key, field) of a member: a plain name, a field type mvitac reads, under its byte cap."""
    key, dot, field = name.partition(".")
    if "/" in name or name.startswith("..") or not (dot and key):
        raise UnsafeShardError(f"shard {url}: member {name!r} is a path or has no "
                               "<key>.<field> name, not a plain name")
    ext = field.rsplit(".", 1)[-1].lower()
    if ext not in schema.SAFE_EXTENSIONS:
        raise UnsafeFieldError(f"refusing field {field!r} of sample {key!r} in shard {url}: only "
                               f"{', '.join(schema.SAFE_EXTENSIONS)} are read (never pickle)")
    cap = schema.MAX_MEMBER_BYTES if ext in schema.IMAGE_EXTENSIONS + ("npy",) else schema.MAX_TEXT_BYTES
    if size > cap:
        raise UnsafeShardError(f"shard {url}: member {name!r} is {size:,} bytes, over the "
                               f"{cap:,}-byte cap of a .{ext} member (refused unread)")
    return key, field


def _samples(tar: _Tar, want: Callable[[int, str], bool]) -> Iterator[tuple[str, dict[str, Member]]]:
    """``(key, {field: Member})`` per sample; ``want(position, field)``: whose bytes to read."""
    key, fields, seen = None, {}, set()
    for name, size, offset in tar:
        k, field = _field_of(name, size, tar.url)
        if k != key:
            if key is not None:
                yield key, fields
            if k in seen:
                raise ShardChangedError(f"sample key {k!r} appears twice in shard {tar.url} (not "
                                        f"a shard mvitac wrote, or a changed one: {VALIDATE})")
            seen.add(k)
            key, fields = k, {}
        if field in fields:
            raise ShardChangedError(f"cannot read shard {tar.url}: member {name!r} occurs twice")
        fields[field] = Member(offset, size, tar.data() if want(len(seen) - 1, field) else None)
    if key is not None:
        yield key, fields


def check_images(raw: dict) -> dict:
    """Every image member of a raw sample has a JPEG or PNG header within the pixel cap."""
    for field, data in raw.items():
        problem = (not field.startswith("__") and field.rsplit(".", 1)[-1].lower()
                   in schema.IMAGE_EXTENSIONS and image_problem(data))
        if problem:
            raise UnsafeShardError(f"sample {raw['__key__']!r} ({raw['__url__']}): {field}: {problem}")
    return raw


def _count_checked(shard: Shard, samples: Iterator) -> Iterator:
    count = 0
    for count, sample in enumerate(samples, 1):
        yield sample
    if shard.count is not None and count != shard.count:
        said = "its manifest says" if shard.listed else "its tar headers said"
        raise ShardChangedError(f"shard {shard.url} holds {count:,} samples, {said} "
                                f"{shard.count:,} ({VALIDATE})")


def _to_the_end(samples: Iterator, stream: BinaryIO) -> Iterator:
    """The samples, then the stream read to its end: a remote shard's sha256 is checked there,
    also when the tar ends before the file does."""
    yield from samples
    if hasattr(stream, "finish"):
        stream.finish()


def read_shard(shard: Shard, *, take: Callable[[int], bool] | None = None,
               fields: tuple[str, ...] | None = None,
               stream: BinaryIO | None = None) -> Iterator[dict]:
    """Raw samples (``{"__key__", "__url__", field: bytes}``) of one shard, checked. ``take``:
    which positions (0, 1, ... in the shard) to yield, the others skipped unread; ``fields``:
    which members to read (default all); ``stream``: the shard already opened."""
    check_size(shard)
    local = not is_remote(shard.url)
    if stream is None and shard.listed and local and not os.path.isfile(shard.url):
        raise reconverted(Path(shard.url)) or ShardChangedError(
            f"shard {shard.url} is missing: its manifest lists it ({VALIDATE})")
    opened = stream or open_shard(shard)
    try:
        def want(position: int, field: str) -> bool:
            return (take is None or take(position)) and (fields is None or field in fields)

        samples = _count_checked(shard, _to_the_end(_samples(_Tar(opened, shard.url), want), opened))
        for position, (key, members) in enumerate(samples):
            if take is None or take(position):
                yield check_images({"__key__": key, "__url__": shard.url, **{
                    f: m.data for f, m in members.items() if m.data is not None}})
    except OSError as error:  # a pipe: command that failed
        if local or isinstance(error, RemoteError):
            raise
        raise download_error(shard.url, error) from None
    finally:
        _close(opened, shard.url, ending=sys.exc_info()[0] is not None)


def _close(stream: BinaryIO, url: str, ending: bool) -> None:
    """Close a shard's stream. webdataset's pipe to ``curl`` raises here when the download
    failed: that is the error, unless another one (or the reader stopping early) ends the read."""
    try:
        stream.close()
    except OSError as error:
        if not ending:
            raise download_error(url, error) if is_remote(url) else error from None


def scan_shard(shard: Shard) -> list[tuple[str, dict[str, Member]]]:
    """Every sample's key and members (offsets and sizes, nothing read) of a local shard, with
    the checks of ``read_shard``: the index of random access, the count of an unlisted tar."""
    check_size(shard)
    with opened_local(shard) as f:
        return list(_count_checked(shard, _samples(_Tar(f, shard.url), lambda *_: False)))


def iter_tar_samples(path: str | Path) -> Iterator[Sample]:
    """The samples of a tar, in tar order, read with every check (no manifest involved)."""
    for raw in read_shard(Shard(str(path))):
        yield Sample(raw.pop("__key__"), {k: v for k, v in raw.items() if k != "__url__"})
