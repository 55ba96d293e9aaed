"""The one pipeline constructor: every stream of samples (``load_split``, ``read_split``, the
trainer, the probe) is a ``SampleStream`` over a ``ShardSet``, read through ``tarread``.

Who reads what (``share``): shards are split among ranks, then a rank's share among its workers:
whole shards when there are enough, else a shard's samples in turn (the others' skipped unread).
Every sample is read once per epoch for any ranks × workers, and each reader's count follows from
the manifest, so ``len()`` is exact (a rank's does not depend on its workers)."""

from __future__ import annotations

import contextlib
import functools
import itertools
import random
import warnings
from bisect import bisect_right
from pathlib import Path
from typing import Callable, Iterable, Iterator, Sequence

from torch.utils.data import IterableDataset, get_worker_info

from ..errors import RemoteError
from ..runtime.distributed import rank_and_world
from ..runtime.seeding import derive_seed
from .generation import instead
from .model import is_remote
from .reader import decode_sample
from .resolve import ShardSet, resolve_shards, resolve_split
from .tarread import check_images, check_size, open_shard, opened_local, read_shard, scan_shard

Piece = tuple[int, int, int]  # (shard index, stride, offset): positions offset, offset + stride, ...


def share(pieces: Sequence[Piece], readers: int, reader: int) -> list[Piece]:
    """What reader ``reader`` of ``readers`` reads of ``pieces``: whole pieces dealt in turn when
    there are enough, else one piece shared by its readers sample by sample."""
    if not pieces:
        return []
    if len(pieces) >= readers:
        return list(pieces[reader::readers])
    index = reader % len(pieces)
    shard, stride, offset = pieces[index]
    sharing = len(range(index, readers, len(pieces)))
    return [(shard, stride * sharing, offset + stride * (reader // len(pieces)))]


def open_ahead(shards: Iterable[dict], open_url: Callable) -> Iterator[dict]:
    """Shards (``{"url", ...}``) with their ``stream``, one opened ahead: while shard k is read
    the next one's request is under way (over HTTP its time to first byte passes meanwhile). An
    opening error is raised in its shard's turn, naming the URL; the shard opened ahead is
    closed when the consumer stops early."""
    def opened(shard: dict) -> dict:
        try:
            return dict(shard, stream=open_url(shard["url"]))
        except Exception as error:  # raised again in this shard's turn
            replaced = instead(shard["url"], error)  # gone: the folder was converted again?
            if replaced is error:
                error.args = (*error.args, shard["url"])
            return dict(shard, error=replaced)

    pending = None
    try:
        for current in itertools.chain(map(opened, shards), [None]):
            current, pending = pending, current
            if current is not None and "error" in current:
                raise current["error"]
            if current is not None:
                yield current
    finally:
        if pending is not None and "stream" in pending:
            with contextlib.suppress(OSError):  # a failed download says so when it is read
                pending["stream"].close()


def _decoded(fields: Sequence[str] | None, map_fn: Callable | None, raw: dict):
    sample = decode_sample(raw, fields)
    return sample if map_fn is None else map_fn(sample)


def decoded(fields: Sequence[str] | None = None, map_fn: Callable | None = None) -> Callable:
    """Raw sample → decoded ``fields`` (all by default) → ``map_fn``. (No lambda in a stream:
    DataLoader workers started by spawn get it pickled.)"""
    return functools.partial(_decoded, fields, map_fn)


def _in_piece(position: int, stride: int, offset: int) -> bool:
    return position >= offset and (position - offset) % stride == 0


class SampleStream(IterableDataset):
    """A rank's share of a ``ShardSet``, dealt to its DataLoader workers, as ``prepare(raw)``
    items (None: dropped), optionally shuffled and endless; ``len()`` is the rank's number.

    ``kept``: per shard, the positions to read (e.g. the samples with a task's label), the others
    skipped unread. An endless stream continues after ``start`` batches of ``batch_size`` (the
    DataLoader's batches)."""

    def __init__(self, shards: ShardSet, *, prepare: Callable[[dict], object] | None = None,
                 rank: int = 0, world: int = 1, kept: Sequence[Sequence[int]] | None = None,
                 shuffle: int = 0, seed: int = 0, endless: bool = False, start: int = 0,
                 batch_size: int = 1):
        for shard in shards.shards:  # a cut or changed copy fails here, not halfway through
            check_size(shard)
        self.shards, self.prepare = shards, prepare or decoded()
        self.rank, self.world, self.kept = rank, world, kept
        self.shuffle, self.seed, self.epoch, self.endless = shuffle, seed, 0, endless
        self.start, self.batch_size = start, batch_size

    def set_epoch(self, epoch: int) -> None:
        """A new shuffle order per epoch (with ``shuffle``), as with a DistributedSampler."""
        self.epoch = epoch

    def pieces(self, worker: int = 0, workers: int = 1, rank: int | None = None) -> list[Piece]:
        whole = [(i, 1, 0) for i in range(len(self.shards.shards))]
        return share(share(whole, self.world, self.rank if rank is None else rank), workers, worker)

    def count(self, pieces: Sequence[Piece]) -> int | None:
        """Items the pieces hold (before ``prepare`` drops any); None when a shard's is unknown."""
        if self.kept is not None:
            return sum(_in_piece(p, s, o) for j, s, o in pieces for p in self.kept[j])
        counts = [self.shards.shards[j].count for j, _, _ in pieces]
        return None if None in counts else sum(len(range(o, n, s)) for (_, s, o), n in zip(pieces, counts))

    def __len__(self) -> int:
        n = self.count(self.pieces())
        if n is None:
            raise TypeError(f"the length of {self.shards.name} is unknown (shards no manifest lists)")
        return n

    def workers_with_samples(self, workers: int) -> int:
        """The most workers (at most ``workers``) that each get a sample on every rank: an endless
        worker without any would never hand on a batch. ``workers`` when counts are unknown."""
        for w in range(workers, 0, -1):
            counts = [self.count(self.pieces(i, w, r)) for r in range(self.world) for i in range(w)]
            if None in counts or min(counts) > 0:
                return w
        return 0

    def __iter__(self):
        info = get_worker_info()
        worker, workers = (info.id, info.num_workers) if info is not None else (0, 1)
        worker = (worker + self.start) % workers  # the DataLoader's first batch is batch ``start``
        pieces = self.pieces(worker, workers)
        raw = (self._endless(pieces, worker, workers) if self.endless
               else self._epoch(pieces, self.epoch, worker))
        return (item for item in map(self.prepare, raw) if item is not None)

    def _epoch(self, pieces: list[Piece], epoch: int, worker: int) -> Iterator[dict]:
        rng = random.Random(derive_seed("split", self.seed, epoch, self.rank, worker))
        if self.shuffle:
            pieces = rng.sample(pieces, len(pieces))
        raw = self._read(pieces)
        if self.shuffle:
            import webdataset as wds

            raw = wds.shuffle(self.shuffle, min(self.shuffle, 100), rng=rng)(raw)
        return raw

    def _read(self, pieces: list[Piece]) -> Iterator[dict]:
        shards = self.shards.shards
        by_url = {shard.url: shard for shard in shards}  # opened with what its manifest vouches for
        for opened in open_ahead(({"url": shards[j].url, "piece": (j, s, o)} for j, s, o in pieces),
                                 open_url=lambda url: open_shard(by_url[url])):
            j, stride, offset = opened["piece"]
            kept = None if self.kept is None else set(self.kept[j])
            yield from read_shard(shards[j], stream=opened["stream"], take=lambda p: _in_piece(
                p, stride, offset) and (kept is None or p in kept))

    def _endless(self, pieces: list[Piece], worker: int, workers: int) -> Iterator[dict]:
        """Epoch after epoch, from this worker's first sample after ``start`` batches (the
        DataLoader takes batches from its workers in turn)."""
        skip = len(range(worker, self.start, workers)) * self.batch_size
        epoch, known = self.epoch, self.count(pieces)
        if known:
            epoch, skip = epoch + skip // known, skip % known
        while True:
            seen = 0
            for raw in self._epoch(pieces, epoch, worker):
                seen += 1
                if skip:
                    skip -= 1
                    continue
                yield raw
            if not seen:
                return  # nothing to read here: end instead of spinning
            epoch, skip = epoch + 1 + skip // seen, skip % seen

def shard_pipeline(shards: ShardSet | str | Iterable[str], *, fields: Sequence[str] | None = None,
                   map_fn: Callable | None = None, shuffle_buffer: int = 0, seed: int = 0,
                   endless: bool = False, split_by_node: bool = True, rank: int | None = None,
                   world_size: int | None = None, resampled: bool | None = None) -> SampleStream:
    """A ``SampleStream`` of decoded samples (``fields`` only; then ``map_fn``) over ``shards``
    (a ShardSet, or paths, folders, globs, brace patterns and URLs, resolved here), split among
    DDP ranks (given, else torch.distributed or RANK/WORLD_SIZE) unless ``split_by_node`` is False.
    Batch it with a DataLoader. ``resampled`` is the old name of ``endless``."""
    if resampled is not None:
        warnings.warn("shard_pipeline(resampled=) is deprecated: use endless=", DeprecationWarning, 2)
        endless = resampled
    shard_set = shards if isinstance(shards, ShardSet) else resolve_shards(shards)
    r, w = rank_and_world(rank, world_size) if split_by_node else (0, 1)
    return SampleStream(shard_set, prepare=decoded(fields, map_fn), rank=r, world=w,
                        shuffle=shuffle_buffer, seed=seed, endless=endless)


def read_split(dataset_dir: Path, split_set: str, split: str, fields: Sequence[str] | None = None):
    """Iterate one split of a converted dataset in manifest order, decoded (no shuffling); its
    ``len()`` is the manifest's count. For PyTorch training or evaluation (tensors, integer
    labels, DDP) use ``mvitac.data.load_split``."""
    return SampleStream(resolve_split(dataset_dir, split_set, split), prepare=decoded(fields))


class SampleIndex:
    """Random access to the samples of local shards by position (0..count-1, in order): each
    shard's members are scanned once per process (with every check of ``tarread``), then a
    sample is its members read at their offsets, image headers checked."""

    def __init__(self, shards: ShardSet):
        for shard in shards.shards:
            if is_remote(shard.url):
                raise RemoteError(f"{shard.url}: random access (access='map') reads local shards; "
                                  "stream it (access='stream') or copy the folder first")
            check_size(shard)
        self.shards, self._scanned = shards, {}
        self.starts = list(itertools.accumulate((s.count for s in shards.shards), initial=0))

    def __len__(self) -> int:
        return self.starts[-1]

    def raw(self, position: int) -> dict:
        j = bisect_right(self.starts, position) - 1
        shard = self.shards.shards[j]
        if j not in self._scanned:  # the count must match: else positions land in other samples
            self._scanned[j] = scan_shard(shard)
        key, members = self._scanned[j][position - self.starts[j]]
        raw = {"__key__": key, "__url__": shard.url}
        with opened_local(shard) as f:  # its size was checked: every member the scan saw is there
            for field, member in members.items():
                f.seek(member.offset)
                raw[field] = f.read(member.size)
        return check_images(raw)
