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

from torchvision.transforms import v2

from mvitac.augment import GRAYSCALE_P, resize_size, train_transform
from mvitac.shards import shard_pipeline
from mvitac.train.data import IMAGE_FIELDS, TwoViews, collate_views, train_loader

from .common import Scratch, Section, Target, bench_main, fmt, interleaved, median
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


class ResizeOnce:
    """What-if for ``mvitac.train.data.TwoViews`` (not the trainer's code): turn each decoded
    image into a contiguous C×H×W tensor before the deterministic square resize (TwoViews resizes
    once per image too, but from the H×W×C array's non-contiguous view). Same augmentation, same
    random draws."""

    def __init__(self, image_size: int):
        side = resize_size(image_size)
        self.resize = v2.Resize((side, side), antialias=True)

    def __call__(self, sample: dict) -> dict:
        out = dict(sample)
        for field in IMAGE_FIELDS:
            if field in sample:
                chw = torch.from_numpy(sample[field]).permute(2, 0, 1).contiguous()
                out[field] = self.resize(chw)
        return out


def resize_once_loader(shards, size: LoaderSize, workers: int) -> DataLoader:
    """``train_loader``'s pipeline with ResizeOnce before the views (same parameters)."""
    views = TwoViews(size.image, GRAYSCALE_P, 3, seed=0)
    views.resize = lambda image: image  # ResizeOnce below already did the (shared) resize
    prepare = ResizeOnce(size.image)
    pipeline = shard_pipeline([str(s) for s in shards], map_fn=lambda s: views(prepare(s)),
                              fields=IMAGE_FIELDS, resampled=True, shuffle_buffer=100, seed=0,
                              batch_size=size.batch, collate_fn=collate_views)
    return DataLoader(pipeline, batch_size=None, num_workers=workers)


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


def per_sample_costs(vision_path: str, image_size: int, calls: int = 10) -> dict[str, float]:
    """Milliseconds of each step of one sample, in-process on one thread (best of 3)."""
    from mvitac.shards import decode_image

    transform = train_transform(image_size, GRAYSCALE_P)
    data = Path(vision_path).read_bytes()
    array, pil = decode_image(data), Image.open(vision_path).convert("RGB")
    steps = {"decode (OpenCV, shards)": lambda: decode_image(data),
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


def run(smoke: bool = False, repeats: int | None = None, workdir: str | None = None) -> Section:
    size = SMOKE if smoke else FULL
    repeats = repeats or size.repeats
    started = time.perf_counter()
    with Scratch(workdir) as root:
        frames = write_frame_set(Path(root) / "loader", samples=size.samples, width=size.width,
                                 height=size.height, resized_short_side=size.resized)
        pairs = frames.paths()
        if size.batch * (size.batches + 1) > len(pairs):  # the per-file epoch must not run out
            raise ValueError("loader benchmark: too few samples for the timed batches")
        variants = {}
        for w in size.workers:
            variants[f"shards/{w}"] = lambda r, w=w: samples_per_second(
                lambda n: shard_loader(frames.shards, size, n), size, w)
            variants[f"files/{w}"] = lambda r, w=w: samples_per_second(
                lambda n: per_file_loader(pairs, size, n), size, w)
            variants[f"resized/{w}"] = lambda r, w=w: samples_per_second(
                lambda n: shard_loader(frames.resized_shards, size, n), size, w)
            variants[f"once/{w}"] = lambda r, w=w: samples_per_second(
                lambda n: resize_once_loader(frames.shards, size, n), size, w)
            variants[f"once-resized/{w}"] = lambda r, w=w: samples_per_second(
                lambda n: resize_once_loader(frames.resized_shards, size, n), size, w)
        rates = interleaved(variants, repeats)
        costs = per_sample_costs(pairs[0][0], size.image)
    rows, targets = [], []
    for w in size.workers:
        shards, files = median(rates[f"shards/{w}"]), median(rates[f"files/{w}"])
        resized, once = median(rates[f"resized/{w}"]), median(rates[f"once/{w}"])
        both = median(rates[f"once-resized/{w}"])
        rows.append([f"{w}", fmt(files), fmt(shards), fmt(shards / files), fmt(resized),
                     fmt(resized / files), fmt(once), fmt(once / files), fmt(both),
                     fmt(both / files)])
        targets.append(Target(f"loader vs per-file baseline, {w} worker(s), same JPEGs",
                              shards / files, PER_WORKER_TARGET))
        targets.append(Target(f"loader vs per-file baseline, {w} worker(s), shards at "
                              f"--resize {size.resized}", resized / files, PER_WORKER_TARGET))
    section = Section(
        "loader", "Loader: augmented samples/s",
        f"{size.samples} TAG-like pairs, {size.width}×{size.height} JPEG (quality 95), four "
        f"views per sample (2 vision + 2 tactile) at {size.image} px, batch {size.batch}, "
        f"{size.batches} timed batches after the first, median of {repeats} interleaved "
        "repeats. shards: mvitac.train.data.train_loader over 4 shards (OpenCV decode); "
        "per-file: PIL.Image.open per frame file + the same train_transform, shuffled "
        "DataLoader.",
        ["workers", "per-file samples/s", "shards samples/s (same JPEGs)", "ratio",
         f"shards at --resize {size.resized} samples/s", "ratio",
         "what-if: resize once, same JPEGs", "ratio",
         f"what-if: resize once, --resize {size.resized}", "ratio"], rows, targets=targets)
    section.notes.append(
        f"'same JPEGs': the shards hold the very bytes of the frame files; 'shards at --resize "
        f"{size.resized}': the same frames as `mvitac-convert --resize {size.resized}` stores "
        f"them (short side {size.resized}, the converter's own resize and JPEG code); the "
        f"training crops are then made from a {size.resized}-px image, not the full frame.")
    shards_ms = 2 * costs["decode (OpenCV, shards)"] + 4 * costs[
        "one view from the NumPy array (shards)"]
    files_ms = 2 * costs["decode (PIL, per-file)"] + 4 * costs[
        "one view from the PIL image (per-file)"]
    section.notes.append(
        "per-sample work, in-process on one thread (best of 3): "
        + ", ".join(f"{name} {ms:.2f} ms" for name, ms in costs.items())
        + f"; two decodes + four views = {shards_ms:.1f} ms from shards vs {files_ms:.1f} ms "
        "per file. Decoding and augmenting are nearly all of it in both pipelines; opening a "
        "frame file on a local disk with a warm page cache is cheap, so the shard format alone "
        "cannot double the rate here (its gain is on network or cold storage, which this "
        "machine does not have).")
    section.notes.append(
        "'what-if: resize once': the trainer's pipeline with one change that is not in "
        "mvitac/train/data.py (bench/loader.py ResizeOnce): each decoded image becomes a "
        "contiguous C×H×W tensor before its resize. TwoViews already resizes each image once and "
        "shares it between the two views (it used to resize per view); it still hands the "
        "H×W×C NumPy array to v2.ToImage, so the resize reads a non-contiguous tensor.")
    section.seconds = time.perf_counter() - started
    return section


def main() -> None:
    bench_main(run, __doc__)


if __name__ == "__main__":
    main()
