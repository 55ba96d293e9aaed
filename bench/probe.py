"""Probe: the cached-feature linear probe (``mvitac.probe.probe``: frozen features extracted once,
then 60 epochs of the linear classifier on them) vs re-encoding every epoch (the published
probes run the frozen encoder over the training images in every epoch): time ratio and accuracy
difference.

The baseline uses the probe's own pieces (``extract_features``, ``LinearClassifier``, the paper's
Adam, the same seeded batch order), so the only difference is that it extracts the training
features again in every epoch; as extraction is deterministic (eval mode, test transform) both
should reach the same accuracy. Both extract in-process (no DataLoader workers), so worker
start-up does not inflate the baseline's per-epoch cost.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from mvitac.probe import ProbeConfig, get_task, probe
from mvitac.probe.backbones import resolve_encoders
from mvitac.probe.features import extract_features
from mvitac.probe.linear import PAPER_ADAM, LinearClassifier, LinearOptions, linear_epoch, predict
from mvitac.shards import resolve_shards
from mvitac.shards.tasks import task_labels

from .data import write_frame_set
from .harness import Scratch, bench_main
from .report import Section, Target, fmt
from .timing import interleaved, median, one_thread, timed

SPEEDUP_TARGET = 10.0  # cached features: ≥ 10× faster than re-encoding every epoch
ACCURACY_TARGET = 1.0  # and ≤ 1 point apart


@dataclass
class ProbeSize:
    arch: str = "resnet18"
    train: int = 48
    test: int = 32
    width: int = 320
    height: int = 240
    image: int = 64
    epochs: int = 60  # the paper's
    batch: int = 16
    repeats: int = 3


FULL = ProbeSize()
SMOKE = ProbeSize(arch="tiny", train=8, test=8, width=64, height=48, image=32, epochs=2, batch=4,
                  repeats=1)
TASK = "material"  # 8 of the 20 classes in the synthetic frames: harder than hard/soft


def cached_probe(train_dir: Path, test_dir: Path, cache: Path, size: ProbeSize) -> float:
    """The probe as users run it, with the paper's protocol (the classifier the baseline
    re-implements: raw features, fixed epochs); returns its test accuracy."""
    config = ProbeConfig(encoders="random", arch=size.arch, train=[str(train_dir)],
                         test=[str(test_dir)], task=TASK, seeds=[0], protocol="paper", epochs=size.epochs,
                         batch_size=size.batch, image_size=size.image, cache_dir=str(cache),
                         device="cpu", workers=0, progress=False)
    return probe(config)["accuracy"]["mean"]


def reencoding_probe(train_dir: Path, test_dir: Path, size: ProbeSize, seed: int = 0) -> float:
    """The same classifier and schedule, with the training features re-extracted every epoch."""
    task = get_task(TASK)
    encoders = resolve_encoders("random", task.tactile_channels, size.arch, 0)
    backbones = {"tactile": encoders.tactile}
    options = LinearOptions(size.epochs, batch_size=size.batch)

    def labelled(urls):
        with torch.random.fork_rng(devices=[]):  # the loader's seed draw must not shift the
            fs = extract_features(backbones, resolve_shards(urls), task, size.image, batch_size=64, workers=0,
                                  progress=False)  # classifier's RNG stream (as in train_linear)
        idx, labels, _ = task_labels(fs.metas, task)
        return fs.features["tactile"][idx], np.asarray(labels, np.int64)

    train_urls = [str(p) for p in sorted(Path(train_dir).glob("*.tar"))]
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model, optimizer, generator = None, None, torch.Generator().manual_seed(seed)
        loss_fn = nn.CrossEntropyLoss()
        for _ in range(options.epochs):
            features, labels = labelled(train_urls)  # the encoder runs again, every epoch
            x, y = torch.from_numpy(features), torch.from_numpy(labels)
            if model is None:
                model = LinearClassifier(x.shape[1], task.num_classes, options.dropout)
                optimizer = torch.optim.Adam(model.parameters(), lr=options.lr, **PAPER_ADAM)
            linear_epoch(model, optimizer, loss_fn, x, y, options.batch_size, generator)
    test_x, test_y = labelled([str(p) for p in sorted(Path(test_dir).glob("*.tar"))])
    return float(np.mean(predict(model, test_x) == test_y))


def run(smoke: bool = False, repeats: int | None = None, workdir: str | None = None) -> Section:
    with one_thread():
        return _run(SMOKE if smoke else FULL, repeats, workdir)


def _run(size: ProbeSize, repeats: int | None, workdir: str | None) -> Section:
    repeats = repeats or size.repeats
    started = time.perf_counter()
    with Scratch(workdir) as root:
        root = Path(root) / "probe"
        train = write_frame_set(root / "train", samples=size.train, width=size.width,
                                height=size.height, shards=2, split="train", seed=0)
        test = write_frame_set(root / "test", samples=size.test, width=size.width,
                               height=size.height, shards=1, split="test", seed=1)
        train_dir, test_dir = train.shards[0].parent, test.shards[0].parent
        accuracy: dict[str, float] = {}

        def measure(name, fn):
            def once(r):
                seconds, acc = timed(fn, r)
                accuracy[name] = acc
                return seconds
            return once

        # warm-up (first-call costs of the libraries), which also fills the warm cache
        cached_probe(train_dir, test_dir, root / "cache-warm", size)
        seconds = interleaved({
            "cached": measure("cached", lambda r: cached_probe(train_dir, test_dir,
                                                               root / f"cache-{r}", size)),
            "reencode": measure("reencode", lambda r: reencoding_probe(train_dir, test_dir, size)),
        }, repeats)
        warm, warm_acc = timed(
            lambda r: cached_probe(train_dir, test_dir, root / "cache-warm", size), 0)
    cached, reencode = median(seconds["cached"]), median(seconds["reencode"])
    gap = 100 * abs(accuracy["cached"] - accuracy["reencode"])
    rows = [
        ["cached features (cold cache: extract once)", fmt(cached), fmt(100 * accuracy["cached"]),
         fmt(reencode / cached)],
        ["cached features (warm cache: no extraction)", fmt(warm), fmt(100 * warm_acc),
         fmt(reencode / warm)],
        ["re-encoding every epoch (baseline)", fmt(reencode), fmt(100 * accuracy["reencode"]),
         "1.00"],
    ]
    section = Section(
        "probe", "Probe: cached features vs re-encoding every epoch",
        f"task {TASK}, frozen random-init {size.arch} tactile encoder, {size.train} train / "
        f"{size.test} test TAG-like samples ({size.width}×{size.height} JPEG, {size.image} px "
        f"center crop), {size.epochs} epochs, batch {size.batch}, in-process extraction on one "
        f"torch thread; "
        f"median of {repeats} interleaved repeats (the warm-cache row: one run).",
        ["variant", "seconds", "test accuracy %", "speed-up vs baseline"], rows,
        targets=[Target("cached probe speed-up (cold cache)", reencode / cached, SPEEDUP_TARGET),
                 Target("accuracy difference", gap, ACCURACY_TARGET, unit="points",
                        higher_is_better=False)])
    section.notes.append(
        "the speed-up grows with the number of epochs and the encoder's cost: the cached probe "
        "encodes every training image once, the baseline once per epoch; a warm cache (a second "
        "seed, another probe of the same encoder) skips extraction entirely.")
    section.seconds = time.perf_counter() - started
    return section


def main() -> None:
    bench_main(run, __doc__)


if __name__ == "__main__":
    main()
