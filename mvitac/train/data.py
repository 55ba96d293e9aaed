"""The training input pipeline: resampled shards → two augmented views per modality → batches.

Reproducible by construction, so that a resumed run sees the data an uninterrupted one would:
``BatchStream`` rebuilds the stream at every checkpoint boundary, the stream for the steps starting
at ``step`` from ``segment_seed(seed, step)`` (shard draws, shuffle buffer), and every augmentation
draws from its own seeded RNG, never from torch's global one (in the workers: ``TwoViews``; on the
device: the segment's generator for ``BatchViews``), so the model never changes what is drawn.
(The number of workers does: each worker draws its own shards, so a resume reproduces the stream
exactly with the same ``workers``.)
"""

from __future__ import annotations

import os
import tarfile
from typing import Iterator, Sequence

import torch
import webdataset as wds
from torch.utils.data import DataLoader, default_collate, get_worker_info

from ..errors import DataError, MvitacError, one_line_message
from ..model.augment import BatchViews, random_view_transform, resize_transform
from ..runtime.seeding import derive_seed
from ..shards import reader, schema, shard_pipeline, tactile_image
from ..shards.intact import TarSamples
from .config import DataConfig, grayscale_probability, views_in_workers


def segment_seed(seed: int, step: int) -> int:
    """The data seed for the stream that starts at optimiser step ``step``."""
    return derive_seed("mvitac-train", seed, step)


def tactile_channels_of(sample: dict) -> int:
    if schema.TACTILE in sample:
        return 3
    if schema.TACTILE_LEFT in sample and schema.TACTILE_RIGHT in sample:
        return 6
    raise DataError(f"sample {sample.get('__key__')!r} in {sample.get('__url__')} has no tactile "
                    f"image ({schema.TACTILE}, or {schema.TACTILE_LEFT} + {schema.TACTILE_RIGHT})")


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


def detect_tactile_channels(urls: Sequence[str]) -> int:
    """3 (TAG: one GelSight) or 6 (Calandra: left + right stacked), from the first sample."""
    # read with the checks every reader makes (a cut download, a changed shard: one line)
    first = wds.DataPipeline(wds.SimpleShardList(list(urls[:1])), TarSamples.of(urls[:1]))
    try:
        sample = next(iter(first))
    except StopIteration:
        raise DataError(f"shard {urls[0]} holds no samples") from None
    except MvitacError:
        raise
    except (OSError, tarfile.TarError, ValueError) as exc:
        # webdataset's errors carry (message, stream, url) as args: keep the message; an OSError's
        # first arg is its errno, so use its text
        reason = (exc.strerror if isinstance(exc, OSError) and exc.strerror else
                  exc.args[0] if exc.args and isinstance(exc.args[0], str) else str(exc))
        raise DataError(f"cannot read shard {urls[0]}: {reason}") from None
    if schema.VISION not in sample:
        raise DataError(f"sample {sample.get('__key__')!r} in {urls[0]} has no {schema.VISION}")
    return tactile_channels_of(sample)


def count_samples(urls: Sequence[str]) -> int | None:
    """Samples in the shards (manifest or tar headers); None for remote URLs."""
    try:
        return reader.count_samples(urls)
    except ValueError as exc:
        raise DataError(str(exc)) from None


def vision_and_tactile(sample: dict, tactile_channels: int):
    """The vision image and the (3- or 6-channel) tactile image of a decoded sample, checked."""
    if schema.VISION not in sample:
        raise DataError(f"sample {sample.get('__key__')!r} in {sample.get('__url__')} has no "
                        f"{schema.VISION}")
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

    def _initial_state(self) -> torch.Tensor:
        info = get_worker_info()
        worker = info.id if info is not None else 0
        generator = torch.Generator().manual_seed(derive_seed("views", self.seed, self.rank, worker))
        return generator.get_state()

    def __call__(self, sample: dict):
        vision, tactile = vision_and_tactile(sample, self.tactile_channels)
        if self._state is None:
            self._state = self._initial_state()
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


def train_loader(urls: Sequence[str], *, image_size: int, batch_size: int, shuffle_buffer: int,
                 workers: int, grayscale_p: float, tactile_channels: int, seed: int,
                 rank: int = 0, pin_memory: bool = False, views_in_workers: bool = True
                 ) -> DataLoader:
    """An endless loader of batches (vision_q, vision_k, tactile_q, tactile_k), each B×C×S×S
    float; or, without ``views_in_workers``, (vision, tactile) resized uint8 for ``BatchViews``.
    Shards are drawn with replacement, per rank and worker, so every rank can take the same
    number of steps."""
    map_fn = (TwoViews(image_size, grayscale_p, tactile_channels, seed, rank) if views_in_workers
              else Resized(image_size, tactile_channels))
    pipeline = shard_pipeline(
        list(urls), map_fn=map_fn,
        fields=schema.IMAGE_FIELDS, resampled=True, shuffle_buffer=shuffle_buffer, seed=seed,
        batch_size=batch_size, collate_fn=collate_views, rank=rank)
    return DataLoader(pipeline, batch_size=None, num_workers=workers, pin_memory=pin_memory,
                      persistent_workers=False)


def next_batch(batches):
    """The next batch; a shard that breaks mid-stream becomes a DataError naming the problem."""
    try:
        return next(batches)
    except DataError:
        raise
    except (OSError, tarfile.TarError, ValueError) as exc:
        # from a DataLoader worker the message carries the worker's traceback: keep its last line
        raise DataError(f"reading the training shards failed: {one_line_message(exc)}") from None


class BatchStream:
    """The batches of a run's steps: ``stream(start, end)`` yields ``(step, batch)``, the batch
    being (vision_q, vision_k, tactile_q, tactile_k) on ``device``.

    The stream is rebuilt at every multiple of ``segment_steps`` (the checkpoint interval) from
    ``segment_seed(seed, step)``, so a run resumed from the checkpoint at that step sees exactly
    the batches the uninterrupted run saw."""

    def __init__(self, urls: Sequence[str], config: DataConfig, *, seed: int, rank: int,
                 device: torch.device, tactile_channels: int, segment_steps: int):
        self.urls, self.config, self.seed, self.rank = list(urls), config, seed, rank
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
        seed = segment_seed(self.seed, start)
        c = self.config
        batches = iter(train_loader(
            self.urls, image_size=c.image_size, batch_size=c.batch_size,
            shuffle_buffer=c.shuffle_buffer, workers=c.workers, grayscale_p=self.grayscale_p,
            tactile_channels=self.tactile_channels, seed=seed, rank=self.rank,
            pin_memory=self.device.type == "cuda", views_in_workers=self.in_workers))
        generator = None if self.in_workers else torch.Generator(self.device).manual_seed(
            derive_seed("device-views", seed, self.rank))
        for step in range(start, stop):
            batch = next_batch(batches)
            if self.batch_views is not None:
                vision, tactile = (b.to(self.device, non_blocking=True) for b in batch)
                views = self.batch_views
                batch = (views(vision, generator), views(vision, generator),
                         views(tactile, generator), views(tactile, generator))
            yield step, batch
