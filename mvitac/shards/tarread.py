"""The one tar reader. Every reader of shards (the trainer, the probe, ``mvitac.data``,
``read_split``, ``validate``, ``inspect``) reads them here, with every check on:

- the file's size against its manifest's when the shard is opened, its sample count when it has
  been read to its end (a copy cut at a member boundary is a valid, shorter tar to ``tarfile``);
- members that are plain files with plain names (``<key>.<field>``), no field twice in a sample,
  no key twice in a shard, no field type outside ``schema.SAFE_EXTENSIONS`` (never pickle);
- a byte cap per member, from its header, before it is read; an image member's pixel count from
  its JPEG or PNG header (any other format is refused), before anything decodes it;
- compressed tars are refused: mvitac writes plain ustar tars, and a member's size in a
  compressed stream says nothing about what reading it costs.

Headers are parsed here (ustar, 512-byte blocks) rather than by ``tarfile``, which reads an
extended header of any length into memory before a caller sees it. Members a reader does not
want (images of samples another reader takes, images during a json-only scan) are skipped
unread: a seek in a local file. No torch, no webdataset: ``validate`` stays light.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import BinaryIO, Callable, Iterator, NamedTuple

from ..errors import ShardChangedError, UnsafeFieldError, UnsafeShardError
from . import schema
from .reader import image_problem
from .shard_set import Shard
from .tario import Sample
from .urls import is_remote

BLOCK = 512
_COMPRESSED = {b"\x1f\x8b": "gzip", b"BZh": "bzip2", b"\xfd7zXZ\x00": "xz",
               b"\x28\xb5\x2f\xfd": "zstd", b"\x04\x22\x4d\x18": "lz4"}
_REGULAR = (b"0", b"\0")
VALIDATE = "run 'mvitac validate' on the dataset folder, then convert or copy it again"


class Member(NamedTuple):
    offset: int  # of its data in the file
    size: int
    data: bytes | None  # None: skipped unread


def open_shard(url: str) -> BinaryIO:
    """A local shard opened for reading, or a URL through webdataset's opener (``pipe:``,
    ``http://``, ...)."""
    if is_remote(url):
        from webdataset.gopen import gopen  # imports torch: only for URLs

        return gopen(url)
    return open(url, "rb")


def check_size(shard: Shard) -> None:
    """A listed shard whose file size differs from the manifest's was cut short or changed."""
    if not shard.bytes or not os.path.isfile(shard.url):
        return  # an older manifest without sizes; a missing file fails where it is opened
    size = os.path.getsize(shard.url)
    if size != shard.bytes:
        raise ShardChangedError(f"shard {shard.url} is {size:,} bytes, its manifest says "
                                f"{shard.bytes:,}: it was cut short or changed since it was "
                                f"written ({VALIDATE})")


def check_count(shard: Shard, count: int) -> None:
    if shard.count is not None and count != shard.count:
        raise ShardChangedError(f"shard {shard.url} holds {count:,} samples, {shard.expected} "
                                f"{shard.count:,} ({VALIDATE})")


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
        self.stream, self.url, self.offset = stream, url, 0
        try:
            self.file_size = os.fstat(stream.fileno()).st_size if stream.seekable() else None
        except (AttributeError, OSError, ValueError):
            self.file_size = None
        self._unread = 0

    def _cut(self) -> ShardChangedError:
        return ShardChangedError(f"cannot read shard {self.url}: it ends inside a member at byte "
                                 f"{self.offset:,} (cut short)")

    def _read(self, n: int) -> bytes:
        chunks, left = [], n
        while left and (chunk := self.stream.read(left)):
            chunks.append(chunk)
            left -= len(chunk)
        self.offset += n - left
        return b"".join(chunks)

    def _skip(self, n: int) -> None:
        if self.file_size is None:
            while n:
                got = len(self._read(min(n, 1 << 20)))
                if not got:
                    raise self._cut()
                n -= got
            return
        if self.offset + n > self.file_size:
            raise self._cut()
        self.offset = self.stream.seek(n, os.SEEK_CUR)

    def data(self) -> bytes:
        data = self._read(self._unread)
        if len(data) < self._unread:
            raise self._cut()
        self._unread = 0
        return data

    def _header(self, block: bytes) -> tuple[str, int]:
        stored = _number(block[148:156])
        if stored != sum(block[:148]) + 8 * 32 + sum(block[156:]):
            raise ShardChangedError(f"cannot read shard {self.url}: no tar header at byte "
                                    f"{self.offset - BLOCK:,} (not a tar, or damaged)")
        name = block[:100].split(b"\0", 1)[0]
        prefix = block[345:500].split(b"\0", 1)[0] if block[257:262] == b"ustar" else b""
        name = (prefix + b"/" + name if prefix else name).decode("utf-8", "replace")
        if block[156:157] not in _REGULAR:
            raise UnsafeShardError(f"shard {self.url}: member {name!r} is not a regular file (a "
                                   "link, folder or extended header; mvitac reads ustar files)")
        return name, _number(block[124:136]) or 0

    def __iter__(self) -> Iterator[tuple[str, int, int]]:
        while True:
            first, block = self.offset == 0, self._read(BLOCK)
            if first:
                kind = next((k for magic, k in _COMPRESSED.items() if block.startswith(magic)), None)
                if kind:
                    raise UnsafeShardError(f"shard {self.url} is a {kind}-compressed tar: mvitac "
                                           "reads plain (uncompressed) tar shards only")
            if not block or block == bytes(BLOCK):
                return  # the archive's end (or a file that ends at a member boundary)
            if len(block) < BLOCK:
                raise self._cut()
            name, size = self._header(block)
            self._unread, offset = size, self.offset
            yield name, size, offset
            self._skip(self._unread + (-size % BLOCK))
            self._unread = 0


def _field_of(name: str, size: int, url: str) -> tuple[str, str]:
    """(key, field) of a member, checked: a plain name with a field type mvitac reads, under
    the byte cap of its type."""
    if "/" in name or name.startswith(".."):
        raise UnsafeShardError(f"shard {url}: member {name!r} is a path, not a plain name")
    key, dot, field = name.partition(".")
    if not dot or not key:
        raise UnsafeShardError(f"shard {url}: member {name!r} has no <key>.<field> name")
    ext = field.rsplit(".", 1)[-1].lower()
    if ext not in schema.SAFE_EXTENSIONS:
        raise UnsafeFieldError(f"refusing field {field!r} of sample {key!r} in shard {url}: only "
                               f"{', '.join(schema.SAFE_EXTENSIONS)} are read (never pickle)")
    cap = schema.MAX_MEMBER_BYTES if ext in schema.IMAGE_EXTENSIONS + ("npy",) else schema.MAX_TEXT_BYTES
    if size > cap:
        raise UnsafeShardError(f"shard {url}: member {name!r} is {size:,} bytes, over the "
                               f"{cap:,}-byte cap of a .{ext} member (refused unread)")
    return key, field


def _samples(tar: _Tar, url: str,
             want: Callable[[int, str], bool]) -> Iterator[tuple[str, dict[str, Member]]]:
    """``(key, {field: Member})`` per sample; ``want(position, field)`` says whose bytes to read."""
    key, fields, seen, position = None, {}, set(), -1
    for name, size, offset in tar:
        k, field = _field_of(name, size, url)
        if k != key:
            if key is not None:
                yield key, fields
            if k in seen:
                raise ShardChangedError(f"sample key {k!r} appears twice in shard {url} (not a "
                                        f"shard mvitac wrote, or a changed one: {VALIDATE})")
            seen.add(k)
            key, fields, position = k, {}, position + 1
        if field in fields:
            raise ShardChangedError(f"cannot read shard {url}: member {name!r} occurs twice")
        fields[field] = Member(offset, size, tar.data() if want(position, field) else None)
    if key is not None:
        yield key, fields


def check_images(raw: dict) -> dict:
    """Every image member of a raw sample has a JPEG or PNG header within the pixel cap."""
    for field, data in raw.items():
        if not field.startswith("__") and field.rsplit(".", 1)[-1].lower() in schema.IMAGE_EXTENSIONS:
            problem = image_problem(data)
            if problem:
                raise UnsafeShardError(f"sample {raw['__key__']!r} ({raw['__url__']}): {field}: "
                                       f"{problem}")
    return raw


def read_shard(shard: Shard, *, take: Callable[[int], bool] | None = None,
               fields: tuple[str, ...] | None = None,
               stream: BinaryIO | None = None) -> Iterator[dict]:
    """Raw samples (``{"__key__", "__url__", field: bytes}``) of one shard, checked. ``take``:
    which positions (0, 1, ... within the shard) to yield, the others are skipped unread;
    ``fields``: which members to read (default all). ``stream``: the shard already opened."""
    check_size(shard)
    if stream is None and shard.listed and not os.path.isfile(shard.url):
        raise ShardChangedError(f"shard {shard.url} is missing: its manifest lists it ({VALIDATE})")
    count = 0
    with contextlib.closing(stream or open_shard(shard.url)) as opened:
        def want(position: int, field: str) -> bool:
            return (take is None or take(position)) and (fields is None or field in fields)

        for key, members in _samples(_Tar(opened, shard.url), shard.url, want):
            count += 1
            if take is None or take(count - 1):
                yield check_images({"__key__": key, "__url__": shard.url,
                                    **{f: m.data for f, m in members.items() if m.data is not None}})
    check_count(shard, count)


def scan_shard(shard: Shard) -> list[tuple[str, dict[str, Member]]]:
    """Every sample's key and members (offsets and sizes, nothing read) of a local shard, checked
    like ``read_shard``: the index of random access and the count of an unlisted tar."""
    check_size(shard)
    with open(shard.url, "rb") as f:
        samples = list(_samples(_Tar(f, shard.url), shard.url, lambda position, field: False))
    check_count(shard, len(samples))
    return samples


def read_members(path: str | Path, members: dict[str, Member]) -> dict[str, bytes]:
    """The bytes of one sample's members, by their offsets (random access)."""
    with open(path, "rb") as f:
        out = {}
        for field, member in members.items():
            f.seek(member.offset)
            out[field] = f.read(member.size)
            if len(out[field]) < member.size:
                raise ShardChangedError(f"cannot read shard {path}: it ends inside member "
                                        f"{field!r} (cut short; {VALIDATE})")
        return out


def iter_tar_samples(path: str | Path) -> Iterator[Sample]:
    """The samples of a tar, in tar order, read with every check (no manifest involved)."""
    for raw in read_shard(Shard(str(path))):
        yield Sample(raw.pop("__key__"), {k: v for k, v in raw.items() if k != "__url__"})
