"""The public dataset API: one split of a converted dataset folder as a PyTorch dataset.

    from mvitac.data import load_split
    train = load_split("OUT/tag", "by_video", "train", task="material")
    loader = torch.utils.data.DataLoader(train, batch_size=32, num_workers=4)

Each sample is ``{"key", "vision", "tactile", "label"}`` (``label`` with a task; Calandra's tactile
tensor stacks both fingers, 6 channels), which ``default_collate`` batches; null labels are dropped
and counted (``dataset.dropped``), found by reading the json members once. The split streams (each
sample once per epoch for any DDP ranks × DataLoader workers; ``len()`` is this rank's share) or,
with ``access="map"``, gives random access; both read through ``mvitac.shards.pipeline``.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, NamedTuple, Sequence

import numpy as np
import torch
from torch.utils.data import Dataset

from .errors import ShardChangedError, UnknownSplitError
from .runtime.distributed import rank_and_world
from .shards import schema
from .shards.pipeline import SampleIndex, SampleStream
from .shards.reader import decode_sample, raw_meta, tactile_image
from .shards.resolve import Split, dataset_folder, resolve_split
from .shards.tarread import read_shard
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
            label = raw_meta(raw)[self.task.label]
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


class Labelled(NamedTuple):
    """Which samples of each shard carry the task's label (positions within the shard)."""

    positions: list[list[int]]
    dropped: dict


def labelled_positions(split: Split, task: Task) -> Labelled:
    """Read the json members once (images are skipped unread) to find the samples with a label;
    a missing label key or a value outside the task's classes is an error (``task_labels``)."""
    positions, dropped = [], Counter()
    for shard in split.shards:
        metas = [raw_meta(raw) for raw in read_shard(shard, fields=(schema.META,))]
        phases = {m.get("phase") for m in metas} - {task.phase}
        if task.phase is not None and phases:
            raise ValueError(f"{split.name} holds phase {sorted(map(str, phases))[0]!r}; task "
                             f"{task.name} reads the {task.phase} phase only (a *_{task.phase} split)")
        keep, _, excluded = task_labels(metas, task, f" in {shard.url}")
        positions.append(keep)
        dropped.update(excluded)
    return Labelled(positions, dict(dropped))


class SplitDataset(SampleStream):
    """A split as a stream (``pipeline.SampleStream``): every sample read once per epoch by one
    (rank, DataLoader worker), for any number of each; ``len()`` is this rank's share."""

    def __init__(self, split: Split, maker: SampleMaker, labelled: Labelled | None, *,
                 rank: int, world_size: int, shuffle: bool = False, seed: int = 0):
        super().__init__(split, prepare=maker, rank=rank, world=world_size,
                         kept=labelled.positions if labelled else None,
                         shuffle=1000 if shuffle else 0, seed=seed)
        self.split, self.dropped = split, labelled.dropped if labelled else {}


class IndexedSplit(Dataset):
    """A split with random access (``dataset[i]``); ``len()`` is the whole split's (labelled)
    count. Reads the shards in place through ``pipeline.SampleIndex``: the shard list comes
    from the manifest (never from the ``.wids.json`` beside it, which wids would follow to a
    ``pipe:`` url) and every check of the stream applies."""

    def __init__(self, split: Split, maker: SampleMaker, labelled: Labelled | None):
        self.split, self.maker, self.index = split, maker, SampleIndex(split)
        self.indices = (np.concatenate([np.asarray(p, dtype=np.int64) + self.index.starts[i]
                                        for i, p in enumerate(labelled.positions)])
                        if labelled else np.arange(split.count))
        self.dropped = labelled.dropped if labelled else {}

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, index: int) -> dict:
        sample = self.maker(self.index.raw(int(self.indices[index])))
        assert sample is not None  # unlabelled samples are not indexed
        return sample


def _fields(split: Split, modalities: Sequence[str]) -> tuple[str, ...]:
    """The image fields the modalities read, checked against the split's."""
    unknown = [m for m in modalities if m not in MODALITIES]
    if unknown:
        raise ValueError(f"unknown modality {unknown[0]!r} (choose from {', '.join(MODALITIES)})")
    tactile = ([schema.TACTILE] if schema.TACTILE in split.fields
               else [schema.TACTILE_LEFT, schema.TACTILE_RIGHT])
    wanted = [schema.VISION] * ("vision" in modalities) + tactile * ("tactile" in modalities)
    missing = sorted(set(wanted) - set(split.fields))
    if missing:
        raise ValueError(f"{split.dataset_dir} has no {', '.join(missing)} (fields: "
                         f"{', '.join(split.fields)})")
    return tuple(wanted)


def load_split(folder: str | Path, split_set: str, split: str, *, task: str | None = None,
               modalities: Sequence[str] = MODALITIES, transform: Callable | dict = to_tensor,
               access: str = "stream", shuffle: bool = False, seed: int = 0,
               rank: int | None = None, world_size: int | None = None):
    """One split of the dataset folder ``folder`` (``OUT/tag``, or its URL: ``https://…``,
    ``s3://…``, ``gs://…``, ``hf://datasets/<user>/<repo>/…``) as a torch dataset; a remote
    shard's size, sha256 and count are checked as it streams.

    - ``split_set``: ``by_video`` (or ``by-video``), ``official``, ``mvitac-40``, ...; a wrong name
      is an ``UnknownSplitError`` that lists the valid ones.
    - ``task``: ``material``, ``hard_soft``, ``rough_smooth`` (TAG) or ``grasp`` (Calandra, a
      ``*_during`` split): adds the integer ``label`` and drops samples whose label is null.
    - ``transform``: applied to each H×W×C uint8 RGB image (or a dict per modality); default
      ``to_tensor``.
    - ``access``: ``"stream"`` (an IterableDataset) or ``"map"`` (random access, ``dataset[i]``).
    - ``rank``/``world_size``: default from torch.distributed or RANK/WORLD_SIZE (stream only).
    """
    folder = dataset_folder(folder)  # a local path or a URL (https://, s3://, gs://, hf://)
    resolved = resolve_split(folder, split_set, split)
    the_task = None
    if task is not None:
        the_task = get_task(task)
        check_dataset(the_task, resolved.dataset, folder)
    maker = SampleMaker(tuple(modalities), _fields(resolved, modalities), transform, the_task)
    labelled = labelled_positions(resolved, the_task) if the_task else None
    if access == "map":
        return IndexedSplit(resolved, maker, labelled)
    if access != "stream":
        raise ValueError(f"access must be 'stream' or 'map', not {access!r}")
    r, w = rank_and_world(rank, world_size)
    return SplitDataset(resolved, maker, labelled, rank=r, world_size=w, shuffle=shuffle, seed=seed)
