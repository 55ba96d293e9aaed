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

from .schema import DIGEST_CHARS

TMP_PREFIX = ".tmp-"


@dataclass(frozen=True)
class Sample:
    """One WebDataset sample: its key and ``field -> bytes`` (``vision.jpg``, ``json``, ...)."""

    key: str
    fields: dict[str, bytes]

    def nbytes(self) -> int:
        return sum(len(v) for v in self.fields.values())


HEADER = 512  # a USTAR member header; the data follows it, padded to a multiple of 512


def padded(size: int) -> int:
    return (size + 511) // 512 * 512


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
    return sum(HEADER + padded(size) for size in field_sizes)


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


def fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` durable (the new name survives a power cut)."""
    fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def temporary_path(path: Path) -> Path:
    """The hidden name ``path`` is written under until it is complete (``.tmp-<name>.<pid>``)."""
    return path.with_name(f"{TMP_PREFIX}{path.name}.{os.getpid()}")


def remove_temporaries(folder: Path) -> list[Path]:
    """The hidden temporaries (``.tmp-<name>.<pid>``) that killed writers left in ``folder``;
    call it only while holding the folder (``runtime.lock``), when nobody else writes there."""
    removed = sorted(Path(folder).glob(f"{TMP_PREFIX}*")) if Path(folder).is_dir() else []
    for path in removed:
        path.unlink(missing_ok=True)
    return removed


def _named(e: OSError, path: Path) -> OSError:
    if e.filename is None:  # write() and fsync() name no file (e.g. disk full): name it
        return OSError(e.errno, e.strerror, str(path))
    return e


@contextlib.contextmanager
def atomic_path(path: Path, durable: bool = False) -> Iterator[Path]:
    """Yield a hidden temporary path beside ``path``; rename it to ``path`` only on success
    (``durable``: and fsync the folder after the rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_path(path)
    try:
        yield tmp
        os.replace(tmp, path)
        if durable:
            fsync_dir(path.parent)
    except OSError as e:
        raise _named(e, path) from e
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def write_bytes_atomic(path: Path, data: bytes, durable: bool = True) -> None:
    with atomic_path(path, durable) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            if durable:
                os.fsync(f.fileno())


class TarWriter:
    """Stream samples into ``path`` atomically. Use as a context manager; ``offsets`` maps each key
    to ``{field: (data offset, size)}`` so the tar can later be read back member by member.

    ``durable=False`` skips the fsyncs: for staging files that a rerun re-verifies by their
    sha256 before reusing them (``FragmentStore``), so a power loss cannot leave a bad one.
    ``by_digest``: the file's final name is ``path``'s stem, ``-``, the first
    ``schema.DIGEST_CHARS`` hex digits of its sha256 and its suffix (``path`` is then set to it),
    so that a name always stands for the same bytes."""

    def __init__(self, path: Path, durable: bool = True, by_digest: bool = False):
        self.path = Path(path)
        self.durable, self.by_digest = durable, by_digest
        self.offsets: dict[str, dict[str, tuple[int, int]]] = {}
        self.sha256 = ""
        self.nbytes = 0
        self._tar: tarfile.TarFile | None = None
        self._copied = False

    def __enter__(self) -> "TarWriter":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = temporary_path(self.path)
        self._file = open(self._tmp, "wb")
        self._hashing = _HashingFile(self._file)
        return self

    def _tarfile(self) -> tarfile.TarFile:
        # opened lazily: at open, tarfile takes the position so far, which the archive's end
        # padding is counted from (members copied in by ``copy_sample`` included)
        if self._tar is None:
            self._tar = tarfile.open(fileobj=self._hashing, mode="w", format=tarfile.USTAR_FORMAT)
        return self._tar

    def _check_key(self, key: str) -> None:
        if key in self.offsets:
            raise ValueError(f"duplicate sample key {key!r} in {self.path.name}")

    def write(self, sample: Sample) -> None:
        if self._copied:
            raise ValueError("write() after copy_sample(): one kind of writing per tar")
        self._check_key(sample.key)
        tar, entry = self._tarfile(), {}
        for field in sorted(sample.fields):
            data = sample.fields[field]
            tar.addfile(member_info(f"{sample.key}.{field}", len(data)), io.BytesIO(data))
            entry[field] = (self._hashing.count - padded(len(data)), len(data))
        self.offsets[sample.key] = entry

    def copy_sample(self, key: str, block: bytes, fields: dict[str, tuple[int, int]]) -> None:
        """Append a sample's members exactly as another tar of this writer holds them: ``block``
        runs from its first member's header to its last member's padding, ``fields`` gives each
        field's data offset within ``block`` and size (``FragmentStore.read_block``). The bytes
        are the ones ``write`` would produce for the same sample, at one write instead of a
        tarfile call per member."""
        if self._tar is not None:
            raise ValueError("copy_sample() after write(): one kind of writing per tar")
        self._check_key(key)
        start = self._hashing.count
        self._hashing.write(block)
        self._copied = True
        self.offsets[key] = {f: (start + offset, size) for f, (offset, size) in fields.items()}

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None:
                self._finish()
        finally:
            self._file.close()  # after a failed write: no archive end, the temporary file goes
            with contextlib.suppress(FileNotFoundError):
                self._tmp.unlink()
        if isinstance(exc, OSError) and exc.filename is None:
            raise _named(exc, self.path) from exc

    def _finish(self) -> None:
        """The archive's end, the data on disk, then the final name."""
        try:
            self._tarfile().close()
            self._file.flush()
            if self.durable:
                os.fsync(self._file.fileno())
            self.sha256, self.nbytes = self._hashing.sha.hexdigest(), self._hashing.count
            if self.by_digest:
                digest = self.sha256[:DIGEST_CHARS]
                self.path = self.path.with_name(f"{self.path.stem}-{digest}{self.path.suffix}")
            os.replace(self._tmp, self.path)
            if self.durable:
                fsync_dir(self.path.parent)
        except OSError as e:
            raise _named(e, self.path) from e


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    sha = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            sha.update(block)
    return sha.hexdigest()
