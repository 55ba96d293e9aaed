"""Writing shard sets: staging fragments per unit of work, then packing them into shards.

Conversion runs in two steps so that it is parallel, resumable and deterministic at once:

1. Each unit of work (a TAG video, a Calandra file) becomes one *fragment*: a tar of all the samples
   that unit contributes, written atomically under ``<dataset>/.staging/``. Workers write fragments
   in any order; a rerun skips fragments that are complete.
2. ``pack_split`` orders the selected samples by a seeded hash of their keys (a shuffle that does not
   depend on which worker finished first, and spreads every video or object over many shards), cuts
   them into shards by count and size, and writes each shard atomically under a name that carries
   its digest. A shard whose plan and bytes are unchanged since the last run is kept as it is.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import threading
from pathlib import Path
from typing import Iterable, Sequence

from . import schema
from .model import ShardInfo
from .tario import HEADER, Sample, TarWriter, padded, sha256_file, tar_size, write_bytes_atomic

STAGING = ".staging"


def encode_meta(meta: dict) -> bytes:
    """Canonical json bytes (sorted keys, no spaces) so equal labels give equal bytes."""
    return json.dumps(meta, sort_keys=True, separators=(",", ":"), ensure_ascii=True).encode()


def make_sample(key: str, images: dict[str, bytes], meta: dict) -> Sample:
    """A sample with image fields and the json metadata; ``meta`` gets ``key`` filled in."""
    schema.check_key(key)
    fields = dict(images)
    fields[schema.META] = encode_meta({**meta, "key": key})
    return Sample(key, fields)


class FragmentStore:
    """Staged per-unit tars under ``<dataset_dir>/<name>`` (``.staging``) with a json index each.

    A fragment is complete when its index exists: the tar is renamed into place first, the index
    last, both atomically, so an interrupted unit is simply redone. Fragments are not fsynced
    (they are a cache, written at the speed of the page cache): a fragment left by an earlier
    run is reused only after ``verify`` finds its tar still hashing to the sha256 its index
    recorded, which a power loss during the earlier run could not fake."""

    def __init__(self, dataset_dir: Path, name: str = STAGING):
        self.root = Path(dataset_dir) / name
        self._index_cache: dict[str, dict] = {}
        self._open: dict[str, object] = {}
        self._lock = threading.Lock()

    @staticmethod
    def _safe(unit: str) -> str:
        return re.sub(r"[^A-Za-z0-9_\-]", "_", unit)

    def tar_path(self, unit: str) -> Path:
        return self.root / f"{self._safe(unit)}.tar"

    def index_path(self, unit: str) -> Path:
        return self.root / f"{self._safe(unit)}.json"

    def done(self, unit: str) -> bool:
        return self.index_path(unit).exists() and self.tar_path(unit).exists()

    def verify(self, unit: str) -> bool:
        """A complete fragment whose index parses and whose tar hashes to the recorded sha256;
        anything else is removed (the unit is then staged again)."""
        if not self.done(unit):
            return False
        try:
            index = json.loads(self.index_path(unit).read_text())
            good = index.get("sha256") == sha256_file(self.tar_path(unit))
        except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
            good = False
        if not good:
            self._index_cache.pop(unit, None)
            self.index_path(unit).unlink(missing_ok=True)
            self.tar_path(unit).unlink(missing_ok=True)
        return good

    def write(self, unit: str, samples: Iterable[Sample], report=None) -> dict:
        """Stream ``samples`` into the unit's fragment. ``report`` (skips, counts; a dict, or a
        callable that returns one once the samples are consumed) is stored with it and returned by
        ``index`` so that a resumed run can still account for every input."""
        self.root.mkdir(parents=True, exist_ok=True)
        with TarWriter(self.tar_path(unit), durable=False) as tw:
            for sample in samples:
                tw.write(sample)
        report = report() if callable(report) else report
        index = {"unit": unit, "sha256": tw.sha256, "offsets": tw.offsets, "report": report or {}}
        write_bytes_atomic(self.index_path(unit), json.dumps(index, sort_keys=True).encode(),
                           durable=False)
        self._index_cache[unit] = index
        return index

    def index(self, unit: str) -> dict:
        if unit not in self._index_cache:
            self._index_cache[unit] = json.loads(self.index_path(unit).read_text())
        return self._index_cache[unit]

    def keys(self, unit: str) -> list[str]:
        return list(self.index(unit)["offsets"])

    def _fd(self, unit: str) -> int:
        # positional reads (os.pread) on one descriptor per fragment: threads packing different
        # splits read the same fragment at once without sharing a file position
        with self._lock:
            handle = self._open.get(unit)
            if handle is None:
                handle = self._open[unit] = open(self.tar_path(unit), "rb")
            return handle.fileno()

    def read_block(self, unit: str, key: str) -> tuple[bytes, dict[str, tuple[int, int]]]:
        """A sample's members as the fragment holds them, headers and padding included, in one
        read (its members are consecutive: ``TarWriter`` writes a sample at once), with each
        field's data offset within the block (``TarWriter.copy_sample``)."""
        offsets = self.index(unit)["offsets"][key]
        start = min(offset for offset, _ in offsets.values()) - HEADER
        end = max(offset + padded(size) for offset, size in offsets.values())
        block = os.pread(self._fd(unit), end - start, start)
        if len(block) != end - start:
            raise ValueError(f"staged fragment {self.tar_path(unit)} is shorter than its index")
        return block, {f: (offset - start, size) for f, (offset, size) in offsets.items()}

    def close(self) -> None:
        with self._lock:
            for handle in self._open.values():
                handle.close()
            self._open.clear()

    def remove(self) -> None:
        self.close()
        shutil.rmtree(self.root, ignore_errors=True)


def shuffle_order(key: str, seed: int) -> str:
    """Sort key of the seeded shuffle: stable per key, independent of processing order."""
    return hashlib.sha256(f"{seed}:{key}".encode()).hexdigest()


def plan_shards(sizes: Sequence[int], max_count: int, max_bytes: int) -> list[range]:
    """Cut a sequence of sample sizes into consecutive shards of at most ``max_count`` samples and
    ``max_bytes`` bytes (a single larger sample still gets a shard of its own)."""
    if max_count < 1 or max_bytes < 1:
        raise ValueError("shard limits must be positive")
    shards, start, total = [], 0, 0
    for i, size in enumerate(sizes):
        if i > start and (i - start >= max_count or total + size > max_bytes):
            shards.append(range(start, i))
            start, total = i, 0
        total += size
    if start < len(sizes):
        shards.append(range(start, len(sizes)))
    return shards


def pack_split(store: FragmentStore, selection: Iterable[tuple[str, str]], directory: Path, split: str,
               *, seed: int, max_count: int, max_bytes: int, part: int | None = None,
               previous: dict[str, ShardInfo] | None = None, progress=None) -> list[ShardInfo]:
    """Write the samples ``selection`` = [(unit, key), ...] as the shards of one split.

    Each shard is named by its place and its content (``schema.shard_name``), so it never replaces
    a file of another content: the shards of the generation readers are reading stay as they are
    until the new manifest no longer lists them. ``previous`` maps shard places
    (``schema.shard_stem``) to manifest entries of earlier runs: a shard with the same plan whose
    file still hashes to the recorded sha256 is kept, not written again."""
    items = sorted(set(selection), key=lambda uk: (shuffle_order(uk[1], seed), uk[1]))
    keys = [k for _, k in items]
    if len(set(keys)) != len(keys):
        raise ValueError(f"split {split!r}: the same key is selected from two fragments")
    sizes = [_staged_tar_size(store, unit, key) for unit, key in items]
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    infos = []
    for index, span in enumerate(plan_shards(sizes, max_count, max_bytes)):
        stem = schema.shard_stem(split, index, part)
        chunk = [items[i] for i in span]
        plan = _plan_digest(store, chunk)
        old = (previous or {}).get(stem)
        if old and old.plan == plan and _intact(directory / old.name, old.sha256):
            infos.append(old)
        else:
            with TarWriter(directory / f"{stem}.tar", by_digest=True) as tw:
                for unit, key in chunk:
                    tw.copy_sample(key, *store.read_block(unit, key))
            infos.append(ShardInfo(tw.path.name, len(chunk), tw.nbytes, tw.sha256, plan))
        if progress is not None:
            progress(len(chunk))
    return infos


def _intact(path: Path, sha256: str) -> bool:
    return path.is_file() and sha256_file(path) == sha256


def _staged_tar_size(store: FragmentStore, unit: str, key: str) -> int:
    return tar_size(size for _, size in store.index(unit)["offsets"][key].values())


def _plan_digest(store: FragmentStore, chunk: list[tuple[str, str]]) -> str:
    sha = hashlib.sha256()
    for unit, key in chunk:
        sha.update(f"{key}\0{store.index(unit)['sha256']}\n".encode())
    return sha.hexdigest()
