"""GPU: loader-only, model-only and end-to-end training samples/s at 224 px, bf16, batch 256, on
one CUDA GPU (named in the output). A few minutes in all.

- loader-only: ``mvitac.train.data.train_loader`` (the trainer's pipeline: the rank's share of the shards →
  decode → 2 views × 2 modalities → batches, pinned memory) over synthetic 640×480 TAG-like
  shards, batches pulled as fast as the workers make them.
- model-only: ``mvitac.train.loop.train_step`` + ``update_momentum`` (ResNet-18 towers,
  channels-last, bf16 autocast) on a batch that already sits on the GPU.
- end-to-end: the loader feeding the step, as ``mvitac-train`` runs it.

Target: end-to-end ≥ 0.9 × model-only (the loader keeps the GPU busy).
Run: ``python -m bench.gpu [--workers N]``; without CUDA it stops with a one-line message.
"""

from __future__ import annotations

import os
import sys
import time
from itertools import islice
from pathlib import Path

from .harness import Scratch, bench_argv
from .machine import machine
from .report import Section, Target, fmt, print_section

END_TO_END_TARGET = 0.9
IMAGE, BATCH = 224, 256


def require_cuda():
    import torch

    if not torch.cuda.is_available():
        sys.exit(f"bench/gpu.py needs a CUDA GPU: torch.cuda.is_available() is False on this "
                 f"machine (torch {torch.__version__}, CUDA build {torch.version.cuda}); the CPU "
                 "benchmarks are python -m bench.run_all")
    return torch


def _rate(batches, steps: int, step_fn, sync) -> float:
    """Samples/s over ``steps`` batches after ``warmup`` ones."""
    for batch in islice(batches, 3):  # warm-up: workers, cuDNN autotuning, allocator
        step_fn(batch)
    sync()
    start, count = time.perf_counter(), 0
    for batch in islice(batches, steps):
        step_fn(batch)
        count += batch[0].shape[0]
    sync()
    return count / (time.perf_counter() - start)


def run(smoke: bool = False, repeats: int | None = None, workdir: str | None = None,
        workers: int | None = None, samples: int = 2048, steps: int = 30,
        device: str = "cuda") -> Section:
    """``device="cpu"`` with ``smoke`` only exercises the code (tests); figures need CUDA."""
    if device == "cuda":
        torch = require_cuda()
    else:
        import torch
    from mvitac.model.momentum import update_momentum
    from mvitac.model.network import build_mvitac
    from mvitac.train.config import DataConfig, ModelConfig, RunConfig, TrainConfig
    from mvitac.train.data import train_loader
    from mvitac.train.loop import train_step

    from .data import write_frame_set

    arch, image, batch_size = ("tiny", 32, 4) if smoke else ("resnet18", IMAGE, BATCH)
    if smoke:
        samples, steps = 16, 1
    if workers is None:
        workers = max(1, min(len(os.sched_getaffinity(0)) - 2, 16))
    device = torch.device(device)
    card = torch.cuda.get_device_name(device) if device.type == "cuda" else "CPU (smoke only)"
    started = time.perf_counter()
    torch.backends.cudnn.benchmark = True
    with Scratch(workdir) as root:
        width, height = (64, 48) if smoke else (640, 480)
        frames = write_frame_set(Path(root) / "gpu", samples=samples, width=width, height=height,
                                 videos=16, shards=4 if smoke else max(16, workers))
        urls = [str(p) for p in frames.shards]

        def loader():
            return iter(train_loader(urls, image_size=image, batch_size=batch_size,
                                     shuffle_buffer=1000, workers=workers, grayscale_p=0.2,
                                     tactile_channels=3, seed=0,
                                     pin_memory=device.type == "cuda"))

        config = TrainConfig(data=DataConfig(image_size=image, batch_size=batch_size),
                             model=ModelConfig(backbone=arch, init="random"),
                             run=RunConfig(device=device.type, progress=False,
                                           amp="bf16" if device.type == "cuda" else "off"))
        torch.manual_seed(0)
        model = build_mvitac(arch, "random", 3, "mvitac").to(device)
        model = model.to(memory_format=torch.channels_last).train()
        optimizer = torch.optim.Adam([p for p in model.parameters() if p.requires_grad],
                                     lr=config.optim.lr, betas=config.optim.betas,
                                     eps=config.optim.eps)

        def step(batch):
            train_step(model, optimizer, batch, config, device)
            update_momentum(model.momentum_pairs, config.optim.momentum)

        sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
        loader_only = _rate(loader(), steps, lambda b: None, lambda: None)
        resident = tuple(v.to(device, non_blocking=True) for v in next(loader()))
        model_only = _rate(iter(lambda: resident, None), steps, step, sync)
        end_to_end = _rate(loader(), steps, step, sync)
    rows = [["loader only", fmt(loader_only), fmt(loader_only / model_only)],
            ["model only (batch resident on the GPU)", fmt(model_only), "1.00"],
            ["end to end (loader → step)", fmt(end_to_end), fmt(end_to_end / model_only)]]
    info = machine()
    section = Section(
        "gpu", f"GPU: {card}",
        f"{card}; {info['cpu']}, {info['cores']} cores, {workers} loader workers; {arch} "
        f"MViTac, {image} px, bf16 autocast, channels-last, batch {batch_size}; {steps} timed "
        f"batches after 3 warm-up ones; {samples} synthetic {width}×{height} TAG-like samples in "
        f"{len(urls)} shards.",
        ["variant", "samples/s", "ratio to model-only"], rows,
        targets=[Target("end-to-end vs model-only", end_to_end / model_only, END_TO_END_TARGET)])
    if loader_only < model_only:
        section.notes.append(
            f"the loader makes {fmt(loader_only)} samples/s with {workers} workers, less than the "
            f"model consumes ({fmt(model_only)}): end to end is bound by JPEG decoding and the "
            "four augmentations per sample on the CPU cores.")
    section.seconds = time.perf_counter() - started
    return section


def main() -> None:
    parser = bench_argv(__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=None,
                        help="loader workers [default: usable cores − 2, at most 16]")
    parser.add_argument("--samples", type=int, default=2048, help="synthetic samples in the shards")
    parser.add_argument("--steps", type=int, default=30, help="timed batches per variant")
    args = parser.parse_args()
    print_section(run(args.smoke, args.repeats, args.workdir, args.workers, args.samples,
                      args.steps))


if __name__ == "__main__":
    main()
