"""Training step: samples/s of a full MViTac optimiser step (``mvitac.train.loop.train_step`` +
``update_momentum``: two online towers with their four heads, two momentum towers, the four
InfoNCE terms, Adam, the EMA of every momentum pair) vs the bare cost of its backbone passes
(online vision and tactile ResNet-18 forward + backward, momentum vision and tactile forward)
at the same batch and resolution. The difference is what MViTac adds on top of the backbones.

Both run on the same in-memory batch (no data loading), interleaved. On CPU a small batch and
resolution keep it to seconds; Adam and the EMA cost the same whatever the batch, so the CPU
overhead is an upper bound of what a GPU run at batch 256 × 224 px sees (``bench/gpu.py``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import torch

from mvitac.model.momentum import update_momentum
from mvitac.model.network import MViTac, build_mvitac
from mvitac.train.config import DataConfig, ModelConfig, RunConfig, TrainConfig
from mvitac.train.loop import train_step

from .harness import bench_main
from .report import Section, Target, fmt
from .timing import interleaved, median, one_thread

OVERHEAD_TARGET = 0.15  # a step costs at most 15 % more than its backbone passes
BUDGET_S = 90.0  # repeats beyond the third only while this lasts (a loaded machine is slow)


@dataclass
class StepSize:
    arch: str = "resnet18"
    batch: int = 32
    image: int = 96
    steps: int = 1  # timed steps per repeat: many short alternating repeats resist load bursts
    repeats: int = 11


FULL = StepSize()
SMOKE = StepSize(arch="tiny", batch=4, image=32, steps=1, repeats=1)


def make_batch(batch: int, image: int, tactile_channels: int = 3, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    shape = lambda c: (batch, c, image, image)  # noqa: E731
    return tuple(torch.randn(shape(c), generator=g) for c in (3, 3, tactile_channels,
                                                              tactile_channels))


def make_model(size: StepSize) -> tuple[MViTac, torch.optim.Optimizer, TrainConfig]:
    torch.manual_seed(0)
    config = TrainConfig(data=DataConfig(image_size=size.image, batch_size=size.batch),
                         model=ModelConfig(backbone=size.arch, init="random"),
                         run=RunConfig(device="cpu", amp="off", progress=False))
    model = build_mvitac(size.arch, "random", 3, config.objective.objective)
    trainable = [p for p in model.parameters() if p.requires_grad]
    optimizer = torch.optim.Adam(trainable, lr=config.optim.lr, betas=config.optim.betas,
                                 eps=config.optim.eps)
    return model.train(), optimizer, config


def mvitac_step(model, optimizer, config, batch) -> None:
    """What one iteration of the trainer does (the loop's own functions)."""
    train_step(model, optimizer, batch, config, torch.device("cpu"))
    update_momentum(model.momentum_pairs, config.optim.momentum)


def bare_passes(model: MViTac, batch) -> None:
    """The backbones alone: online forward + backward, momentum forward without gradient."""
    vision_q, vision_k, tactile_q, tactile_k = batch
    model.zero_grad(set_to_none=True)
    features = model.vision.backbone(vision_q).sum() + model.tactile.backbone(tactile_q).sum()
    features.backward()
    with torch.no_grad():
        model.vision_momentum.backbone(vision_k)
        model.tactile_momentum.backbone(tactile_k)


def _per_call(fn, calls: int) -> float:
    start = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - start) / calls


def run(smoke: bool = False, repeats: int | None = None, workdir: str | None = None) -> Section:
    """``workdir`` is unused (no files): the same signature as the other benchmarks."""
    with one_thread():
        return _run(SMOKE if smoke else FULL, repeats)


def _run(size: StepSize, repeats: int | None) -> Section:
    repeats = repeats or size.repeats
    started = time.perf_counter()
    model, optimizer, config = make_model(size)
    batch = make_batch(size.batch, size.image)
    mvitac_step(model, optimizer, config, batch)  # warm-up (allocations, Adam state)
    bare_passes(model, batch)
    seconds = interleaved({
        "mvitac": lambda r: _per_call(lambda: mvitac_step(model, optimizer, config, batch),
                                      size.steps),
        "bare": lambda r: _per_call(lambda: bare_passes(model, batch), size.steps),
    }, repeats, budget_s=BUDGET_S)
    done = len(seconds["bare"])
    step, bare = median(seconds["mvitac"]), median(seconds["bare"])
    # where the difference goes: the optimiser and the EMA, each timed on its own
    adam = median([_per_call(optimizer.step, 1) for _ in range(3)])
    ema = median([_per_call(lambda: update_momentum(model.momentum_pairs, 0.99), 1)
                  for _ in range(3)])
    overhead = step / bare - 1
    params = sum(p.numel() for p in model.parameters() if p.requires_grad)
    rows = [
        ["MViTac step (train_step + EMA)", fmt(size.batch / step), fmt(1000 * step), "1.00"],
        ["bare backbone passes (2 fwd+bwd, 2 fwd)", fmt(size.batch / bare), fmt(1000 * bare),
         fmt(bare / step)],
        ["  of the step: Adam step alone", "", fmt(1000 * adam), ""],
        ["  of the step: EMA update alone", "", fmt(1000 * ema), ""],
    ]
    section = Section(
        "train_step", "Training step (CPU)",
        f"{size.arch}, batch {size.batch}, {size.image}×{size.image} px, 3-channel tactile, "
        f"float32 on CPU (one torch thread), {size.steps} step(s) per repeat, median of {done} "
        "interleaved repeats. "
        f"{params / 1e6:.1f} M trainable parameters (Adam) and as many momentum parameters (EMA).",
        ["variant", "samples/s", "ms/step", "time ratio (bare/step)"], rows,
        targets=[Target("step overhead over bare backbone passes", 100 * overhead,
                        100 * OVERHEAD_TARGET, unit="%", higher_is_better=False)])
    section.notes.append(
        f"a small CPU size (batch {size.batch}, {size.image} px) so that a step takes seconds; "
        "the paper trains at batch 256 × 224 px on a GPU (bench/gpu.py).")
    fastest = min(seconds["mvitac"]) / min(seconds["bare"]) - 1
    section.notes.append(
        f"spread: the {done} step times range {fmt(1000 * min(seconds['mvitac']))}–"
        f"{fmt(1000 * max(seconds['mvitac']))} ms, the bare passes "
        f"{fmt(1000 * min(seconds['bare']))}–{fmt(1000 * max(seconds['bare']))} ms; from the "
        f"fastest of each the overhead is {100 * fastest:.1f} % (other work on the machine only "
        "ever slows a run down).")
    section.notes.append(
        f"overhead {100 * overhead:.1f} %: of the {fmt(1000 * (step - bare))} ms extra per step, "
        f"Adam takes {fmt(1000 * adam)} ms and the EMA {fmt(1000 * ema)} ms (both independent of "
        "the batch size); the rest is the heads, the loss and zeroing gradients.")
    if overhead > OVERHEAD_TARGET:
        section.notes.append(
            "the CPU batch is tiny, so the per-step costs that do not scale with the batch (Adam "
            "and the EMA over all parameters) weigh far more than at the paper's batch 256 × 224 "
            "px on a GPU; bench/gpu.py measures that case.")
    section.seconds = time.perf_counter() - started
    return section


def main() -> None:
    bench_main(run, __doc__)


if __name__ == "__main__":
    main()
