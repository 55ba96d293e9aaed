"""Loader: augmented training samples/s (two views × two modalities, 224 px crops) from shards
through the trainer's own input pipeline (``mvitac.train.data.train_loader``) vs a per-file
baseline written like the published loaders: a map-style Dataset over extracted JPEG frames in
folders, read with PIL, the same torchvision v2 augmentations (``mvitac.augment.train_transform``),
a shuffling DataLoader. Same JPEG bytes, batch size and workers; 1 and 2 workers.

Each measurement starts fresh loaders, drops the first batch (worker start-up, shuffle buffer
fill) and times the next ones.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from itertools import islice
from pathlib import Path

import torch
from PIL import Image
from torch.utils.data import DataLoader, Dataset

from mvitac.augment import GRAYSCALE_P, train_transform
from mvitac.train.data import train_loader

from .common import Scratch, Section, Target, bench_argv, fmt, interleaved, median, print_section
from .data import write_frame_set

PER_WORKER_TARGET = 2.0  # issue 7: ≥ 2× the per-file baseline per worker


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


FULL = LoaderSize()
SMOKE = LoaderSize(samples=12, width=64, height=48, image=32, batch=4, batches=2, workers=(1,),
                   repeats=1)


class PerFileViews(Dataset):
    """The published loaders' way: open both frame files with PIL per sample, augment twice."""

    def __init__(self, pairs: list[tuple[str, str]], image_size: int, grayscale_p: float):
        self.pairs = pairs
        self.transform = train_transform(image_size, grayscale_p)

    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, index: int):
        vision_path, tactile_path = self.pairs[index]
        vision = Image.open(vision_path).convert("RGB")
        tactile = Image.open(tactile_path).convert("RGB")
        return (self.transform(vision), self.transform(vision),
                self.transform(tactile), self.transform(tactile))


def per_file_loader(pairs, size: LoaderSize, workers: int) -> DataLoader:
    return DataLoader(PerFileViews(pairs, size.image, GRAYSCALE_P), batch_size=size.batch,
                      shuffle=True, num_workers=workers, drop_last=True,
                      persistent_workers=False, generator=torch.Generator().manual_seed(0))


def shard_loader(shards, size: LoaderSize, workers: int) -> DataLoader:
    return train_loader([str(s) for s in shards], image_size=size.image, batch_size=size.batch,
                        shuffle_buffer=100, workers=workers, grayscale_p=GRAYSCALE_P,
                        tactile_channels=3, seed=0)


def samples_per_second(make_loader, size: LoaderSize, workers: int) -> float:
    """Throughput of batches 2 … 1 + ``size.batches`` of a fresh loader."""
    loader = make_loader(workers)
    batches = iter(loader)
    first = next(batches)
    assert first[0].shape[-1] == size.image
    start = time.perf_counter()
    count = 0
    for batch in islice(batches, size.batches):
        count += batch[0].shape[0]
    seconds = time.perf_counter() - start
    del batches
    return count / seconds


def run(smoke: bool = False, repeats: int | None = None, workdir: str | None = None) -> Section:
    size = SMOKE if smoke else FULL
    repeats = repeats or size.repeats
    started = time.perf_counter()
    with Scratch(workdir) as root:
        frames = write_frame_set(Path(root) / "loader", samples=size.samples, width=size.width,
                                 height=size.height)
        pairs = frames.paths()
        if size.batch * (size.batches + 1) > len(pairs):  # the per-file epoch must not run out
            raise ValueError("loader benchmark: too few samples for the timed batches")
        variants = {}
        for w in size.workers:
            variants[f"shards/{w}"] = lambda r, w=w: samples_per_second(
                lambda n: shard_loader(frames.shards, size, n), size, w)
            variants[f"files/{w}"] = lambda r, w=w: samples_per_second(
                lambda n: per_file_loader(pairs, size, n), size, w)
        rates = interleaved(variants, repeats)
    rows, targets = [], []
    for w in size.workers:
        shards, files = median(rates[f"shards/{w}"]), median(rates[f"files/{w}"])
        rows.append([f"{w}", fmt(shards), fmt(files), fmt(shards / files)])
        targets.append(Target(f"loader vs per-file baseline, {w} worker(s)", shards / files,
                              PER_WORKER_TARGET))
    section = Section(
        "loader", "Loader: augmented samples/s",
        f"{size.samples} TAG-like pairs, {size.width}×{size.height} JPEG (quality 95), four "
        f"views per sample (2 vision + 2 tactile) at {size.image} px, batch {size.batch}, "
        f"{size.batches} timed batches after the first, median of {repeats} interleaved "
        "repeats. shards: mvitac.train.data.train_loader over 4 shards (OpenCV decode); "
        "per-file: PIL.Image.open per frame file + the same train_transform, shuffled "
        "DataLoader.",
        ["workers", "shards samples/s", "per-file samples/s", "ratio"], rows, targets=targets)
    section.seconds = time.perf_counter() - started
    return section


def main() -> None:
    args = bench_argv(__doc__.splitlines()[0]).parse_args()
    print_section(run(args.smoke, args.repeats, args.workdir))


if __name__ == "__main__":
    main()
