"""Loader: augmented training samples/s (two views × two modalities, 224 px crops) from shards
through the trainer's own input pipeline (``mvitac.train.data.train_loader``) vs a per-file
baseline written like the published loaders: a map-style Dataset over extracted JPEG frames in
folders, read with PIL, the same torchvision v2 augmentations (``mvitac.model.augment.train_transform``),
a shuffling DataLoader. Same JPEG bytes, batch size and workers; 1 and 2 workers.

Two storages: the local disk with a warm page cache (both sides do the same decode work there),
and what people train from: HTTP with object-storage latency (``bench.http_store``: 127.0.0.1,
20 ms to first byte per request), shards streamed one request per shard against the per-file
baseline fetching each frame by its own request. Plus the CPU cost per sample in the workers with
``--augment-on device`` (the workers only decode and resize; the views are made on the GPU).

Each measurement starts fresh loaders, drops the first batch (worker start-up, shuffle buffer
fill) and times the next ones.
"""

from __future__ import annotations

import io
import os
import time
import urllib.request
from dataclasses import dataclass
from itertools import islice
from pathlib import Path

import torch
from PIL import Image
from torch.utils.data import DataLoader, Dataset

from mvitac.model.augment import GRAYSCALE_P, resize_transform, train_transform
from mvitac.shards import shard_pipeline
from mvitac.shards.schema import IMAGE_FIELDS
from mvitac.train.data import Resized, TwoViews, train_loader

from .data import write_frame_set
from .harness import Scratch, bench_main
from .http_store import LatencyServer
from .report import Section, Target, fmt
from .timing import interleaved, median

HTTP_TARGET = 5.0  # ≥ 5× the per-file baseline per worker over object-storage latency
LATENCY = 0.020  # seconds to first byte per request


@dataclass
class LoaderSize:
    samples: int = 160
    width: int = 640
    height: int = 480
    image: int = 224
    batch: int = 16
    batches: int = 8  # timed batches after the dropped first one
    workers: tuple[int, ...] = (1, 2)
    repeats: int = 3
    resized: int = 256  # short side of the second shard set (the paper resizes to 256 anyway)


FULL = LoaderSize()
SMOKE = LoaderSize(samples=12, width=64, height=48, image=32, batch=4, batches=2, workers=(1,),
                   repeats=1, resized=37)


class PerFileViews(Dataset):
    """The published loaders' way: open both frame files with PIL per sample, augment twice."""

    def __init__(self, pairs: list[tuple[str, str]], image_size: int, grayscale_p: float):
        self.pairs = pairs
        self.transform = train_transform(image_size, grayscale_p)

    def __len__(self) -> int:
        return len(self.pairs)

    def open(self, path: str) -> Image.Image:
        return Image.open(path).convert("RGB")

    def __getitem__(self, index: int):
        vision_path, tactile_path = self.pairs[index]
        vision, tactile = self.open(vision_path), self.open(tactile_path)
        return (self.transform(vision), self.transform(vision),
                self.transform(tactile), self.transform(tactile))


class PerFileHTTPViews(PerFileViews):
    """The same, each frame file fetched by its own HTTP request (``pairs`` hold URLs)."""

    def open(self, url: str) -> Image.Image:
        with urllib.request.urlopen(url, timeout=60) as response:
            return Image.open(io.BytesIO(response.read())).convert("RGB")


class PerFileHTTPResized(PerFileHTTPViews):
    """``--augment-on device`` for the per-file way: fetch, decode and resize each frame; the
    views are left to the device, as in the trainer's device mode."""

    def __init__(self, pairs, image_size: int, grayscale_p: float):
        super().__init__(pairs, image_size, grayscale_p)
        self.resize = resize_transform(image_size)

    def __getitem__(self, index: int):
        return tuple(self.resize(self.open(url)) for url in self.pairs[index])


def per_file_loader(pairs, size: LoaderSize, workers: int, views=PerFileViews) -> DataLoader:
    return DataLoader(views(pairs, size.image, GRAYSCALE_P), batch_size=size.batch,
                      shuffle=True, num_workers=workers, drop_last=True,
                      persistent_workers=False, generator=torch.Generator().manual_seed(0))


def shard_loader(shards, size: LoaderSize, workers: int, device: bool = False) -> DataLoader:
    return train_loader([str(s) for s in shards], image_size=size.image, batch_size=size.batch,
                        shuffle_buffer=100, workers=workers, grayscale_p=GRAYSCALE_P,
                        tactile_channels=3, seed=0, views_in_workers=not device)


def samples_per_second(make_loader, size: LoaderSize, workers: int) -> float:
    """Throughput of batches 2 … 1 + ``size.batches`` of a fresh loader."""
    loader = make_loader(workers)
    batches = iter(loader)
    first = next(batches)
    assert first[0].shape[0] == size.batch
    start = time.perf_counter()
    count = 0
    for batch in islice(batches, size.batches):
        count += batch[0].shape[0]
    seconds = time.perf_counter() - start
    del batches
    return count / seconds


def per_sample_costs(vision_path: str, image_size: int, calls: int = 10) -> dict[str, float]:
    """Milliseconds of each step of one sample, in-process on one thread (best of 3)."""
    from mvitac.shards import decode_image

    transform = train_transform(image_size, GRAYSCALE_P)
    data = Path(vision_path).read_bytes()
    array, pil = decode_image(data), Image.open(vision_path).convert("RGB")
    steps = {"decode (simplejpeg, shards)": lambda: decode_image(data),
             "decode (PIL, per-file)": lambda: Image.open(vision_path).convert("RGB"),
             "one view from the NumPy array (shards)": lambda: transform(array),
             "one view from the PIL image (per-file)": lambda: transform(pil)}
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as in a DataLoader worker
    try:
        with torch.random.fork_rng(devices=[]):
            out = {}
            for name, fn in steps.items():
                fn()
                best = float("inf")
                for _ in range(3):
                    start = time.perf_counter()
                    for _ in range(calls):
                        fn()
                    best = min(best, (time.perf_counter() - start) / calls)
                out[name] = 1000 * best
    finally:
        torch.set_num_threads(threads)
    return out


def device_mode_cpu(shards, size: LoaderSize, samples: int = 24) -> dict[str, float]:
    """CPU milliseconds per sample of the workers' map function, in-process on one thread:
    ``--augment-on workers`` (decode + two views per modality) vs ``--augment-on device``
    (decode + the deterministic resize only)."""
    out = {}
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as in a DataLoader worker
    try:
        for mode, map_fn in (("workers", TwoViews(size.image, GRAYSCALE_P, 3, seed=0)),
                             ("device", Resized(size.image, 3))):
            pipeline = shard_pipeline([str(s) for s in shards], map_fn=map_fn,
                                      fields=IMAGE_FIELDS, endless=True, shuffle_buffer=0,
                                      seed=0)
            items = iter(pipeline)
            next(items)
            start = time.process_time()
            for _ in islice(items, samples):  # consuming the samples is the measured work
                continue
            out[mode] = 1000 * (time.process_time() - start) / samples
    finally:
        torch.set_num_threads(threads)
    return out


def _variants(frames, pairs, server: LatencyServer, size: LoaderSize) -> dict:
    urls = [(server.url(Path(v)), server.url(Path(t))) for v, t in pairs]
    shard_urls = [server.url(s) for s in frames.shards]
    resized_urls = [server.url(s) for s in frames.resized_shards]
    variants = {}
    for w in size.workers:
        variants[f"shards/{w}"] = lambda r, w=w: samples_per_second(
            lambda n: shard_loader(frames.shards, size, n), size, w)
        variants[f"files/{w}"] = lambda r, w=w: samples_per_second(
            lambda n: per_file_loader(pairs, size, n), size, w)
        variants[f"resized/{w}"] = lambda r, w=w: samples_per_second(
            lambda n: shard_loader(frames.resized_shards, size, n), size, w)
        variants[f"http-shards/{w}"] = lambda r, w=w: samples_per_second(
            lambda n: shard_loader(shard_urls, size, n), size, w)
        variants[f"http-resized/{w}"] = lambda r, w=w: samples_per_second(
            lambda n: shard_loader(resized_urls, size, n), size, w)
        variants[f"http-files/{w}"] = lambda r, w=w: samples_per_second(
            lambda n: per_file_loader(urls, size, n, views=PerFileHTTPViews), size, w)
        variants[f"device-shards/{w}"] = lambda r, w=w: samples_per_second(
            lambda n: shard_loader(shard_urls, size, n, device=True), size, w)
        variants[f"device-files/{w}"] = lambda r, w=w: samples_per_second(
            lambda n: per_file_loader(urls, size, n, views=PerFileHTTPResized), size, w)
    return variants


def run(smoke: bool = False, repeats: int | None = None, workdir: str | None = None) -> Section:
    size = SMOKE if smoke else FULL
    repeats = repeats or size.repeats
    started, load = time.perf_counter(), os.getloadavg()[0]
    with Scratch(workdir) as root:
        frames = write_frame_set(Path(root) / "loader", samples=size.samples, width=size.width,
                                 height=size.height, resized_short_side=size.resized)
        pairs = frames.paths()
        if size.batch * (size.batches + 1) > len(pairs):  # the per-file epoch must not run out
            raise ValueError("loader benchmark: too few samples for the timed batches")
        with LatencyServer(Path(root) / "loader", latency=LATENCY) as server:
            rates = interleaved(_variants(frames, pairs, server, size), repeats)
        costs = per_sample_costs(pairs[0][0], size.image)
        cpu = device_mode_cpu(frames.shards, size)
    rows, targets = [], []
    for w in size.workers:
        rate = {k.split("/")[0]: median(v) for k, v in rates.items() if k.endswith(f"/{w}")}
        rows.append([f"{w}", fmt(rate["files"]), fmt(rate["shards"]),
                     fmt(rate["shards"] / rate["files"]), fmt(rate["resized"]),
                     fmt(rate["resized"] / rate["files"]), fmt(rate["http-files"] / w),
                     fmt(rate["http-shards"] / w),
                     fmt(rate["http-shards"] / rate["http-files"]),
                     fmt(rate["http-resized"] / w),
                     fmt(rate["http-resized"] / rate["http-files"]),
                     fmt(rate["device-files"] / w), fmt(rate["device-shards"] / w),
                     fmt(rate["device-shards"] / rate["device-files"])])
        http = f"over HTTP ({1000 * LATENCY:.0f} ms first byte), {w} worker(s)"
        targets.append(Target(f"loader vs per-file baseline {http}, views in the workers",
                              rate["http-shards"] / rate["http-files"], HTTP_TARGET))
        targets.append(Target(f"loader vs per-file baseline {http}, --augment-on device",
                              rate["device-shards"] / rate["device-files"], HTTP_TARGET))
        targets.append(Target(f"loader on shards converted with --resize {size.resized} vs "
                              f"per-file baseline {http}, views in the workers",
                              rate["http-resized"] / rate["http-files"], HTTP_TARGET))
    section = Section(
        "loader", "Loader: augmented samples/s",
        f"{size.samples} TAG-like pairs, {size.width}×{size.height} JPEG (quality 95), four "
        f"views per sample (2 vision + 2 tactile) at {size.image} px, batch {size.batch}, "
        f"{size.batches} timed batches after the first, median of {repeats} interleaved "
        "repeats. shards: mvitac.train.data.train_loader over 4 shards (simplejpeg decode; over HTTP "
        "webdataset streams each shard with one request); per-file: PIL.Image.open per frame "
        "file (over HTTP: one urllib request per frame file) + the same train_transform, "
        f"shuffled DataLoader. Load average (1 min) at the start: {load:.1f} on "
        f"{len(os.sched_getaffinity(0))} cores (a shared machine).",
        ["workers", "local per-file samples/s", "local shards samples/s", "ratio",
         f"local shards at --resize {size.resized} samples/s", "ratio",
         "HTTP per-file samples/s per worker", "HTTP shards samples/s per worker", "ratio",
         f"HTTP shards at --resize {size.resized} per worker", "ratio",
         "HTTP per-file, device mode, per worker", "HTTP shards, device mode, per worker",
         "ratio"],
        rows, targets=targets)
    shards_ms = 2 * costs["decode (simplejpeg, shards)"] + 4 * costs[
        "one view from the NumPy array (shards)"]
    files_ms = 2 * costs["decode (PIL, per-file)"] + 4 * costs[
        "one view from the PIL image (per-file)"]
    section.notes.append(
        "local disk, warm page cache: both sides decode and augment the same JPEGs, so the "
        "format alone cannot make a large difference there; per-sample work in-process on one "
        "thread (best of 3): " + ", ".join(f"{name} {ms:.2f} ms" for name, ms in costs.items())
        + f"; two decodes + four views = {shards_ms:.1f} ms from shards vs {files_ms:.1f} ms "
        "per file.")
    section.notes.append(
        f"over HTTP each per-file sample waits for two requests ({2 * 1000 * LATENCY:.0f} ms of "
        "first-byte latency, in sequence in its worker) on top of the same work; a shard pays "
        f"one request for its {size.samples // 4} samples. The ratio is capped by the work per "
        "sample, which both sides still do. Shards converted with --resize "
        f"{size.resized} cut the decode part of that work (the views start with a resize to a "
        f"square {size.resized} anyway, so they see the same pixels up to one resampling and one "
        "JPEG re-encode); the per-file baseline reads the frames as extracted "
        f"({size.width}×{size.height}).")
    section.notes.append(
        f"CPU per sample in a worker (one thread, from local shards): --augment-on workers "
        f"{cpu['workers']:.1f} ms (decode + 2×2 views), --augment-on device {cpu['device']:.1f} "
        "ms (decode + the deterministic resize; the views are made on the GPU), i.e. "
        f"{1000 / cpu['device']:.0f} samples/s per core for a GPU run.")
    section.seconds = time.perf_counter() - started
    return section


def main() -> None:
    bench_main(run, __doc__)


if __name__ == "__main__":
    main()
