"""Deterministic, atomic tar files: the byte-level part of writing shards.

Why not ``webdataset.TarWriter`` (which, set up with user="", group="", mode=0o644, mtime=0 and
USTAR, writes the same bytes): importing webdataset imports torch (measured: +3.7 s and ~0.5 GB
peak RSS per converter process, and the Calandra memory test fails), and converters must stay
free of torch. This module is the standard library's ``tarfile`` plus what webdataset lacks
anyway: the atomic rename, the sha256 and the member offsets.

Every member gets the same metadata (mtime 0, uid/gid 0, no user names, mode 0644) and members are
written in the order given, so the same samples give byte-identical tars. A tar appears under its
final name only once it is complete (write to a hidden temporary file, fsync, rename).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import tarfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

TMP_PREFIX = ".tmp-"


@dataclass(frozen=True)
class Sample:
    """One WebDataset sample: its key and ``field -> bytes`` (``vision.jpg``, ``json``, ...)."""

    key: str
    fields: dict[str, bytes]

    def nbytes(self) -> int:
        return sum(len(v) for v in self.fields.values())


def member_info(name: str, size: int) -> tarfile.TarInfo:
    info = tarfile.TarInfo(name)
    info.size = size
    info.mtime = 0
    info.mode = 0o644
    info.uid = info.gid = 0
    info.uname = info.gname = ""
    return info


def tar_size(field_sizes) -> int:
    """Bytes a sample with these field sizes occupies in a tar: a 512-byte header per member
    plus its data padded to 512 bytes."""
    return sum(512 + (size + 511) // 512 * 512 for size in field_sizes)


class _HashingFile(io.RawIOBase):
    """A write-only file that hashes and counts what passes through it."""

    def __init__(self, raw):
        self.raw, self.sha, self.count = raw, hashlib.sha256(), 0

    def writable(self) -> bool:
        return True

    def tell(self) -> int:  # tarfile asks once, at open
        return self.count

    def write(self, data) -> int:
        self.raw.write(data)
        self.sha.update(data)
        self.count += len(data)
        return len(data)


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a hidden temporary path beside ``path``; rename it to ``path`` only on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{TMP_PREFIX}{path.name}.{os.getpid()}")
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as e:
        if e.filename is None:  # write() and fsync() name no file (e.g. disk full): name it
            raise OSError(e.errno, e.strerror, str(path)) from e
        raise
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def write_bytes_atomic(path: Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())


class TarWriter:
    """Stream samples into ``path`` atomically. Use as a context manager; ``offsets`` maps each key
    to ``{field: (data offset, size)}`` so the tar can later be read back member by member."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.offsets: dict[str, dict[str, tuple[int, int]]] = {}
        self.sha256 = ""
        self.nbytes = 0

    def __enter__(self) -> "TarWriter":
        self._atomic = atomic_path(self.path)
        self._tmp = self._atomic.__enter__()
        self._file = open(self._tmp, "wb")
        self._hashing = _HashingFile(self._file)
        self._tar = tarfile.open(fileobj=self._hashing, mode="w", format=tarfile.USTAR_FORMAT)
        return self

    def write(self, sample: Sample) -> None:
        if sample.key in self.offsets:
            raise ValueError(f"duplicate sample key {sample.key!r} in {self.path.name}")
        entry = {}
        for field in sorted(sample.fields):
            data = sample.fields[field]
            self._tar.addfile(member_info(f"{sample.key}.{field}", len(data)), io.BytesIO(data))
            entry[field] = (self._hashing.count - (len(data) + 511) // 512 * 512, len(data))
        self.offsets[sample.key] = entry

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            self._tar.close()
            self._file.flush()
            if exc_type is None:
                os.fsync(self._file.fileno())
        finally:
            self._file.close()
        if exc_type is None:
            self.sha256, self.nbytes = self._hashing.sha.hexdigest(), self._hashing.count
        self._atomic.__exit__(exc_type, exc, tb)


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    sha = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            sha.update(block)
    return sha.hexdigest()


def iter_tar_samples(path: Path) -> Iterator[Sample]:
    """Group a tar's members into samples by key (the name up to the first dot), in tar order.
    Raises ``ValueError`` for members that are not regular files or that repeat a key."""
    with tarfile.open(path, mode="r:") as tar:
        key, fields, seen = None, {}, set()
        for member in tar:
            if not member.isfile():
                raise ValueError(f"member {member.name!r} is not a regular file")
            base = os.path.basename(member.name)
            k, dot, field = base.partition(".")
            if not dot:
                raise ValueError(f"member {member.name!r} has no field suffix")
            if k != key:
                if key is not None:
                    yield Sample(key, fields)
                if k in seen:
                    raise ValueError(f"key {k!r} occurs twice")
                seen.add(k)
                key, fields = k, {}
            fields[field] = tar.extractfile(member).read()
        if key is not None:
            yield Sample(key, fields)
