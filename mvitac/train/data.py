"""The training input pipeline: the rank's share of the shards, epoch after epoch (every sample
once per epoch: ``mvitac.shards.pipeline``) → two augmented views per modality → batches.

Reproducible by construction, so that a resumed run sees the data an uninterrupted one would
(with the same ``workers``): each epoch's order comes from (seed, epoch, rank, worker);
``BatchStream`` rebuilds the stream at every checkpoint boundary, from that step's batch on; every
augmentation draws from its own RNG seeded from ``segment_seed(seed, step)`` (``TwoViews`` in the
workers, the segment's generator for ``BatchViews`` on the device), never torch's global one.
Every rank takes the same number of steps from its endless stream: none waits for another.
"""

from __future__ import annotations

import os
from typing import Iterator, Sequence

import torch
from torch.utils.data import DataLoader, default_collate, get_worker_info

from ..errors import DataError, one_line_message
from ..model.augment import BatchViews, random_view_transform, resize_transform
from ..runtime.seeding import derive_seed
from ..shards import ShardSet, resolve_shards, schema, tactile_image
from ..shards.pipeline import SampleStream, decoded
from ..shards.tarread import read_shard
from .config import DataConfig, grayscale_probability, views_in_workers


def segment_seed(seed: int, step: int) -> int:
    """The data seed for the stream that starts at optimiser step ``step``."""
    return derive_seed("mvitac-train", seed, step)


def tactile_channels_of(sample: dict) -> int:
    """3 (TAG: one GelSight) or 6 (Calandra: left + right stacked); a DataError for a sample
    without its vision or its tactile image."""
    where = f"sample {sample.get('__key__')!r} in {sample.get('__url__')}"
    if schema.VISION not in sample:
        raise DataError(f"{where} has no {schema.VISION}")
    if schema.TACTILE in sample:
        return 3
    if schema.TACTILE_LEFT in sample and schema.TACTILE_RIGHT in sample:
        return 6
    raise DataError(f"{where} has no tactile image ({schema.TACTILE}, or {schema.TACTILE_LEFT} + "
                    f"{schema.TACTILE_RIGHT})")


def check_not_test_shards(urls: Sequence[str]) -> None:
    """Refuse shards of a test split (by the schema's shard names: ``test-…``, ``material_test-…``,
    ``test_during-…``): a split-set folder holds every split, and pre-training on its test side
    leaks the test set into the encoders that the probe then evaluates."""
    tests = [u for u in urls
             if (m := schema.SHARD_RE.match(os.path.basename(u))) and "test" in m["split"].split("_")]
    if tests:
        raise DataError(f"{len(tests)} of the shards belong to a test split (e.g. {tests[0]}); "
                        "pass the training split only (e.g. 'OUT/tag/by_video/train-*.tar') or "
                        "--allow-test-shards")


def detect_tactile_channels(shards: ShardSet) -> int:
    """The run's tactile channels (``tactile_channels_of``), from the first sample."""
    first = shards.shards[0]
    sample = next(iter(read_shard(first)), None)  # an OSError names the file
    if sample is None:
        raise DataError(f"shard {first.url} holds no samples")
    return tactile_channels_of(sample)  # read_shard's __url__ is first.url


def check_ranks(shards: ShardSet, world_size: int) -> None:
    """Every rank needs a sample: a rank without any would never take its steps (and the others
    would wait for it at the first all-gather)."""
    if SampleStream(shards, world=world_size).workers_with_samples(1) == 0:
        raise DataError(f"{shards.count} samples cannot feed {world_size} ranks (some would get "
                        "none): give more shards or fewer ranks")


def vision_and_tactile(sample: dict, tactile_channels: int):
    """The vision image and the (3- or 6-channel) tactile image of a decoded sample, checked."""
    channels = tactile_channels_of(sample)
    if channels != tactile_channels:
        raise DataError(f"sample {sample.get('__key__')!r} in {sample.get('__url__')} has "
                        f"{channels}-channel tactile input, the run has {tactile_channels}"
                        " (mixing TAG and Calandra shards in one run is not supported)")
    return sample[schema.VISION], tactile_image(sample)


class Resized:
    """Decoded sample → (vision, tactile) resized to the square pre-crop size, uint8: the
    deterministic part of the views, for ``--augment-on device`` (``BatchViews`` does the rest)."""

    def __init__(self, image_size: int, tactile_channels: int):
        self.resize = resize_transform(image_size)
        self.tactile_channels = tactile_channels

    def __call__(self, sample: dict):
        vision, tactile = vision_and_tactile(sample, self.tactile_channels)
        return (self.resize(vision).as_subclass(torch.Tensor),
                self.resize(tactile).as_subclass(torch.Tensor))


class TwoViews:
    """Decoded sample → (vision view 1, vision view 2, tactile view 1, tactile view 2).

    The transforms draw from a private RNG state seeded from (seed, rank, worker); it is swapped
    into torch's global generator only for the duration of the call."""

    def __init__(self, image_size: int, grayscale_p: float, tactile_channels: int, seed: int,
                 rank: int = 0):
        self.resize = resize_transform(image_size)  # once per image, shared by its two views
        self.view = random_view_transform(image_size, grayscale_p)
        self.tactile_channels = tactile_channels
        self.seed, self.rank = seed, rank
        self._state: torch.Tensor | None = None

    def __call__(self, sample: dict):
        vision, tactile = vision_and_tactile(sample, self.tactile_channels)
        if self._state is None:  # first call, in its worker
            info = get_worker_info()
            worker = info.id if info is not None else 0
            seed = derive_seed("views", self.seed, self.rank, worker)
            self._state = torch.Generator().manual_seed(seed).get_state()
        outside = torch.get_rng_state()
        torch.set_rng_state(self._state)
        try:
            vision, tactile = self.resize(vision), self.resize(tactile)
            views = (self.view(vision), self.view(vision), self.view(tactile), self.view(tactile))
        finally:
            self._state = torch.get_rng_state()
            torch.set_rng_state(outside)
        return views


def collate_views(samples: list[tuple]) -> tuple[torch.Tensor, ...]:
    # default_collate stacks straight into shared memory inside a worker, sparing the copy that
    # sending a batch (~40 MB of float views at 224 px) would otherwise make
    return tuple(default_collate(samples))


def train_loader(shards: ShardSet | Sequence[str], *, image_size: int, batch_size: int,
                 shuffle_buffer: int, workers: int, grayscale_p: float, tactile_channels: int,
                 seed: int, rank: int = 0, world_size: int = 1, start: int = 0,
                 pin_memory: bool = False, views_in_workers: bool = True) -> DataLoader:
    """An endless loader of batches (vision_q, vision_k, tactile_q, tactile_k), each B×C×S×S
    float; or, without ``views_in_workers``, (vision, tactile) resized uint8 for ``BatchViews``.
    It starts at the rank's ``start``-th batch; its views are drawn from
    ``segment_seed(seed, start)``."""
    views_seed = segment_seed(seed, start)
    map_fn = (TwoViews(image_size, grayscale_p, tactile_channels, views_seed, rank)
              if views_in_workers else Resized(image_size, tactile_channels))
    stream = SampleStream(shards if isinstance(shards, ShardSet) else resolve_shards(shards),
                          prepare=decoded(schema.IMAGE_FIELDS, map_fn), rank=rank,
                          world=world_size, shuffle=shuffle_buffer, seed=seed, endless=True,
                          start=start, batch_size=batch_size)
    return DataLoader(stream, batch_size=batch_size, collate_fn=collate_views,
                      num_workers=stream.workers_with_samples(workers), pin_memory=pin_memory,
                      persistent_workers=False)


def next_batch(batches):
    """The next batch; a shard that breaks mid-stream becomes a DataError naming the problem."""
    try:
        return next(batches)
    except DataError:
        raise
    except StopIteration:
        raise DataError("the training shards ran out of samples") from None
    except (OSError, ValueError) as exc:
        # from a DataLoader worker the message carries the worker's traceback: keep its last line
        raise DataError(f"reading the training shards failed: {one_line_message(exc)}") from None


class BatchStream:
    """The batches of a run's steps: ``stream(start, end)`` yields ``(step, batch)``, the batch
    being (vision_q, vision_k, tactile_q, tactile_k) on ``device``.

    The stream is rebuilt at every multiple of ``segment_steps`` (the checkpoint interval) from
    ``segment_seed(seed, step)``, so a run resumed from the checkpoint at that step sees exactly
    the batches the uninterrupted run saw."""

    def __init__(self, shards: ShardSet, config: DataConfig, *, seed: int, rank: int,
                 world_size: int, device: torch.device, tactile_channels: int, segment_steps: int):
        self.shards, self.config, self.seed, self.rank = shards, config, seed, rank
        self.world_size = world_size
        self.device, self.tactile_channels = device, tactile_channels
        self.segment_steps = segment_steps
        self.in_workers = views_in_workers(config, device.type)
        self.grayscale_p = grayscale_probability(config, tactile_channels)
        self.batch_views = (None if self.in_workers
                            else BatchViews(config.image_size, self.grayscale_p))

    def __call__(self, start: int, end: int) -> Iterator[tuple[int, tuple[torch.Tensor, ...]]]:
        step = start
        while step < end:
            stop = min((step // self.segment_steps + 1) * self.segment_steps, end)
            yield from self._segment(step, stop)
            step = stop

    def _segment(self, start: int, stop: int):
        c = self.config
        batches = iter(train_loader(
            self.shards, image_size=c.image_size, batch_size=c.batch_size,
            shuffle_buffer=c.shuffle_buffer, workers=c.workers, grayscale_p=self.grayscale_p,
            tactile_channels=self.tactile_channels, seed=self.seed, rank=self.rank,
            world_size=self.world_size, start=start, pin_memory=self.device.type == "cuda",
            views_in_workers=self.in_workers))
        generator = None if self.in_workers else torch.Generator(self.device).manual_seed(
            derive_seed("device-views", segment_seed(self.seed, start), self.rank))
        for step in range(start, stop):
            batch = next_batch(batches)
            if self.batch_views is not None:
                vision, tactile = (b.to(self.device, non_blocking=True) for b in batch)
                views = self.batch_views
                batch = (views(vision, generator), views(vision, generator),
                         views(tactile, generator), views(tactile, generator))
            yield step, batch
