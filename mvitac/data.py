"""The public dataset API: one split of a converted dataset folder as a PyTorch dataset.

    from mvitac.data import load_split
    train = load_split("OUT/tag", "by_video", "train", task="material")
    loader = torch.utils.data.DataLoader(train, batch_size=32, num_workers=4)

Each sample is ``{"key": str, "vision": tensor, "tactile": tensor, "label": int}`` (``label`` only
with a task; ``tactile`` has 6 channels for Calandra: left then right finger), which
``default_collate`` batches. Samples whose task label is null are dropped and counted
(``dataset.dropped``). Counts come from the manifest; with a task, the labelled ones are found by
reading the json members once (images are not read). By default the split streams (an
``IterableDataset`` whose shards are divided between DDP ranks and DataLoader workers without
duplicates; ``len()`` is this rank's or worker's share); ``access="map"`` gives random access
through wids, over the shards the manifest lists (use a ``DistributedSampler`` under DDP).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import random
import shutil
import tempfile
import weakref
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch
from torch.utils.data import Dataset, IterableDataset, get_worker_info

from .errors import ShardChangedError, UnknownSplitError
from .runtime.distributed import rank_and_world
from .runtime.seeding import derive_seed
from .shards import schema
from .shards.generation import instead
from .shards.intact import TarSamples, check_count, check_size
from .shards.manifest import read_manifest
from .shards.reader import decode_sample, sample_meta, tactile_image
from .shards.resolve import Split, resolve_split
from .shards.summary import listed_meta
from .shards.tasks import Task, check_dataset, get_task, task_labels

MODALITIES = ("vision", "tactile")
__all__ = ["load_split", "resolve_split", "SplitDataset", "IndexedSplit", "UnknownSplitError",
           "ShardChangedError", "to_tensor", "MODALITIES"]


def to_tensor(image: np.ndarray) -> torch.Tensor:
    """H×W×C uint8 → C×H×W float32 in [0, 1] (the default transform)."""
    return torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1))).float().div_(255)


@dataclass
class SampleMaker:
    """Raw WebDataset sample (field → bytes) → the API's sample; None when the label is null."""

    modalities: tuple[str, ...]
    fields: tuple[str, ...]
    transform: Callable | dict
    task: Task | None = None

    def __call__(self, raw: dict) -> dict | None:
        out = {"key": raw["__key__"]}
        if self.task is not None:
            label = sample_meta(raw[schema.META])[self.task.label]
            if label is None:
                return None
            out["label"] = int(label)
        decoded = decode_sample(raw, self.fields)  # refuses unsafe members, decodes only fields
        for modality in self.modalities:
            image = decoded[schema.VISION] if modality == "vision" else tactile_image(decoded)
            fn = self.transform.get(modality, to_tensor) if isinstance(self.transform, dict) \
                else self.transform
            out[modality] = fn(image)
        return out


@dataclass
class Labelled:
    """Which samples of each shard carry the task's label (positions within the shard)."""

    positions: list[list[int]]
    dropped: dict = field(default_factory=dict)


def labelled_positions(split: Split, task: Task) -> Labelled:
    """Read the json members once (images are skipped) to find the samples with a label; a
    missing label key or a value outside the task's classes is an error (``task_labels``)."""
    positions, dropped = [], Counter()
    for shard in split.shards:
        metas = list(listed_meta([shard]))  # checked against the manifest's size and count
        phases = {m.get("phase") for m in metas} - {task.phase}
        if task.phase is not None and phases:
            raise ValueError(f"{split.name} holds phase {sorted(map(str, phases))[0]!r}; task "
                             f"{task.name} reads the {task.phase} phase only (a *_{task.phase} split)")
        keep, _, excluded = task_labels(metas, task, f" in {shard.path}")
        positions.append(keep)
        dropped.update(excluded)
    return Labelled(positions, dict(dropped))


class SplitDataset(IterableDataset):
    """A split as a stream. Shard ``i`` goes to rank ``i % world_size``; a rank's shards are dealt
    to its DataLoader workers the same way, so every sample is read once per epoch overall."""

    def __init__(self, split: Split, maker: SampleMaker, labelled: Labelled | None, *,
                 rank: int, world_size: int, shuffle: bool = False, seed: int = 0):
        self.split, self.maker, self.rank, self.world_size = split, maker, rank, world_size
        self.counts = ([len(p) for p in labelled.positions] if labelled
                       else [s.count for s in split.shards])
        self.dropped = labelled.dropped if labelled else {}
        self.shuffle, self.seed, self.epoch = shuffle, seed, 0

    def set_epoch(self, epoch: int) -> None:
        """A new shuffle order per epoch (with ``shuffle``), as with a DistributedSampler."""
        self.epoch = epoch

    def _mine(self) -> list[int]:
        mine = list(range(self.rank, len(self.split.shards), self.world_size))
        info = get_worker_info()
        return mine if info is None else mine[info.id::info.num_workers]

    def __len__(self) -> int:
        return sum(self.counts[i] for i in self._mine())

    def __iter__(self):
        import webdataset as wds

        shards = self._mine()
        info = get_worker_info()
        rng = random.Random(derive_seed("split", self.seed, self.epoch, self.rank,
                                        info.id if info else 0))
        if self.shuffle:
            rng.shuffle(shards)
        stages = [wds.SimpleShardList([self.split.urls[i] for i in shards]),
                  TarSamples({self.split.urls[i]: self.split.shards[i] for i in shards})]
        if self.shuffle:
            stages.append(wds.shuffle(1000, initial=100, rng=rng))
        for raw in wds.DataPipeline(*stages):
            sample = self.maker(raw)
            if sample is not None:
                yield sample


class _ReadInPlace:
    """wids' ``localname``: wids copies each shard into a cache folder (and locks beside the copy);
    a symlink there to the shard itself lets it read the shard in place without copying it or
    writing into the dataset folder."""

    def __init__(self):
        self.dir = tempfile.mkdtemp(prefix="mvitac-wids-")
        weakref.finalize(self, _remove_dir, self.dir, os.getpid())

    def __call__(self, url: str) -> str:
        # only shard files the manifest lists come here: a missing one must not make wids fetch
        # the url (it runs "pipe:" urls as shell commands)
        if not os.path.isfile(url):
            raise instead(url, FileNotFoundError(f"shard {url} is missing"))
        digest = hashlib.sha256(url.encode()).hexdigest()[:16]
        link = os.path.join(self.dir, f"{digest}-{os.path.basename(url)}")
        if not os.path.lexists(link):
            os.symlink(os.path.abspath(url), link)
        return link


def _remove_dir(path: str, owner: int) -> None:
    if os.getpid() == owner:  # not from a forked DataLoader worker
        shutil.rmtree(path, ignore_errors=True)


class IndexedSplit(Dataset):
    """A split with random access (``dataset[i]``) through its wids index; ``len()`` is the whole
    split's (labelled) count."""

    def __init__(self, split: Split, maker: SampleMaker, labelled: Labelled | None):
        import wids

        self.split, self.maker = split, maker
        # the shard list comes from the manifest (names checked to lie inside the folder), never
        # from the .wids.json beside it: that file is data too, and wids runs a "pipe:" url in it
        shards = [{"url": str(s.path), "nsamples": s.count} for s in split.shards]
        with contextlib.redirect_stderr(io.StringIO()):  # wids prints a banner on every open
            self.wids = wids.ShardListDataset(shards, localname=_ReadInPlace(),
                                              dataset_name=split.name, transformations=[])
        starts = np.cumsum([0] + [s.count for s in split.shards])
        self.indices = (np.concatenate([np.asarray(p, dtype=np.int64) + starts[i]
                                        for i, p in enumerate(labelled.positions)])
                        if labelled else np.arange(split.count))
        self.dropped = labelled.dropped if labelled else {}
        self._counted: set[str] = set()  # shards whose sample count matched the manifest's

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, index: int) -> dict:
        position = int(self.indices[index])
        shard, _, desc = self.wids.get_shard(position)
        if desc["url"] not in self._counted:  # else an index would land in the wrong sample
            check_count(desc["url"], len(shard), desc["nsamples"])
            self._counted.add(desc["url"])
        raw = self.wids[position]
        # wids names fields ".vision.jpg" and hands out file-like views of the mapped tar
        fields = {k.lstrip("."): v.read() if hasattr(v, "read") else bytes(v)
                  for k, v in raw.items() if not k.startswith("__")}
        sample = self.maker({"__key__": raw["__key__"], **fields})
        assert sample is not None  # unlabelled samples are not indexed
        return sample


def _fields(split: Split, fields: Sequence[str], modalities: Sequence[str]) -> tuple[str, ...]:
    wanted = []
    for modality in modalities:
        if modality not in MODALITIES:
            raise ValueError(f"unknown modality {modality!r} (choose from {', '.join(MODALITIES)})")
        if modality == "vision":
            wanted.append(schema.VISION)
        elif schema.TACTILE in fields:
            wanted.append(schema.TACTILE)
        else:
            wanted += [schema.TACTILE_LEFT, schema.TACTILE_RIGHT]
    missing = sorted(set(wanted) - set(fields))
    if missing:
        raise ValueError(f"{split.dataset_dir} has no {', '.join(missing)} (fields: {', '.join(fields)})")
    return tuple(wanted)


def load_split(folder: str | Path, split_set: str, split: str, *, task: str | None = None,
               modalities: Sequence[str] = MODALITIES, transform: Callable | dict = to_tensor,
               access: str = "stream", shuffle: bool = False, seed: int = 0,
               rank: int | None = None, world_size: int | None = None):
    """One split of the dataset folder ``folder`` (``OUT/tag``) as a torch dataset.

    - ``split_set``: ``by_video`` (or ``by-video``), ``official``, ``mvitac-40``, ...; a wrong name
      is an ``UnknownSplitError`` that lists the valid ones.
    - ``task``: ``material``, ``hard_soft``, ``rough_smooth`` (TAG) or ``grasp`` (Calandra, a
      ``*_during`` split): adds the integer ``label`` and drops samples whose label is null.
    - ``transform``: applied to each H×W×C uint8 RGB image (or a dict per modality); default
      ``to_tensor``.
    - ``access``: ``"stream"`` (an IterableDataset) or ``"map"`` (random access via wids).
    - ``rank``/``world_size``: default from torch.distributed or RANK/WORLD_SIZE (stream only).
    """
    folder = Path(folder)
    manifest = read_manifest(folder)
    resolved = resolve_split(folder, split_set, split, manifest)
    for shard in resolved.shards:  # a cut or changed shard fails here, not halfway through
        check_size(shard)
    fields = manifest["fields"]
    the_task = None
    if task is not None:
        the_task = get_task(task)
        check_dataset(the_task, resolved.dataset, folder)
    maker = SampleMaker(tuple(modalities), _fields(resolved, fields, modalities), transform, the_task)
    labelled = labelled_positions(resolved, the_task) if the_task else None
    if access == "map":
        return IndexedSplit(resolved, maker, labelled)
    if access != "stream":
        raise ValueError(f"access must be 'stream' or 'map', not {access!r}")
    r, w = rank_and_world(rank, world_size)
    return SplitDataset(resolved, maker, labelled, rank=r, world_size=w, shuffle=shuffle, seed=seed)
