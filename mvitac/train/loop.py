"""The training loop: ``train(config) -> RunResult``.

One optimiser step = two views per modality → online queries and momentum keys → MViTac loss
(keys gathered over ranks) → Adam step → EMA update of every momentum pair. Rank 0 logs and writes
checkpoints. The data stream is rebuilt at every checkpoint boundary from (seed, step), so that a
run resumed from a checkpoint continues exactly as the uninterrupted run did.
"""

from __future__ import annotations

import contextlib
import json
import math
import re
import sys
import tarfile
from dataclasses import dataclass
from pathlib import Path

import torch
from torch.nn.parallel import DistributedDataParallel
from tqdm import tqdm

from .. import __version__
from ..distributed import (DistInfo, gather_keys, init_distributed, mean_across_ranks,
                           resolve_sync_bn, shutdown)
from ..encoders import save_encoders
from ..loss import mvitac_loss, term_weights
from ..provenance import dataset_of, split_names
from ..model import MViTac, build_mvitac
from ..momentum import momentum_at, update_momentum
from ..shards import expand_urls
from . import checkpoint as ckpt
from ..augment import BatchViews
from .config import TrainConfig, grayscale_probability, views_in_workers
from .data import (DataError, check_not_test_shards, count_samples, detect_tactile_channels,
                   segment_seed, train_loader)
from .metrics import LOSS_CURVE, METRICS, LossWindow, MetricsLog, plot_loss_curve

ENCODERS = "encoders.pt"
CONFIG_JSON = "config.json"


class ConfigError(ValueError):
    """A configuration that cannot run (reported to the user in one line)."""


class NonFiniteLossError(RuntimeError):
    """The loss became NaN or infinite; the run stopped before applying that step."""


@dataclass
class RunResult:
    run_dir: Path
    steps: int
    final_loss: float | None  # mean total loss of the last logged window
    checkpoint: Path
    encoders: Path
    metrics: Path
    loss_curve: Path


def lr_at(step: int, total_steps: int, base_lr: float, schedule: str, warmup_steps: int) -> float:
    """Linear warmup over ``warmup_steps``, then constant or cosine decay to 0 at the last step."""
    if step < warmup_steps:
        return base_lr * (step + 1) / warmup_steps
    if schedule == "constant":
        return base_lr
    if schedule != "cosine":
        raise ConfigError(f"unknown lr schedule {schedule!r} (cosine or constant)")
    progress = (step - warmup_steps) / max(total_steps - warmup_steps, 1)
    return base_lr * 0.5 * (1 + math.cos(math.pi * min(progress, 1.0)))


def total_steps(config: TrainConfig, dataset_samples: int | None, world_size: int) -> int:
    run = config.run
    if run.steps is not None:
        if run.steps < 1:
            raise ConfigError("--steps must be at least 1")
        return run.steps
    if run.epochs is None:
        raise ConfigError("give --steps or --epochs")
    if dataset_samples is None:
        raise ConfigError("--epochs needs local shards to count samples; give --steps for URLs")
    per_step = config.data.batch_size * world_size
    return max(math.ceil(run.epochs * dataset_samples / per_step), 1)


def _check(config: TrainConfig) -> None:
    if config.data.batch_size < 2:
        raise ConfigError("--batch-size must be at least 2 (in-batch negatives)")
    if config.run.checkpoint_every < 1 or config.run.log_every < 1:
        raise ConfigError("--checkpoint-every and --log-every must be at least 1")
    if config.objective.temperature <= 0:
        raise ConfigError("--temperature must be positive")
    if not config.data.shards:
        raise ConfigError("no shards given")
    if config.model.sync_bn is True and (config.run.device == "cpu"
                                         or not torch.cuda.is_available()):
        raise ConfigError("--sync-bn needs CUDA (torch's SyncBatchNorm does not run on the CPU)")
    if config.run.device == "cuda" and not torch.cuda.is_available():
        raise ConfigError("--device cuda was asked for but CUDA is not available")


def _autocast(device: torch.device, amp: str):
    use_bf16 = amp == "bf16" or (amp == "auto" and device.type == "cuda")
    if amp not in ("auto", "bf16", "off"):
        raise ConfigError(f"unknown --amp {amp!r} (auto, bf16 or off)")
    if not use_bf16:
        return contextlib.nullcontext()
    return torch.autocast(device.type, dtype=torch.bfloat16)


def train_step(engine, optimizer: torch.optim.Optimizer, batch, config: TrainConfig,
               device: torch.device) -> dict[str, float]:
    """Forward, loss, a finite check agreed by all ranks, backward and the optimiser step.
    Returns the loss terms averaged over ranks; raises NonFiniteLossError before any update."""
    memory_format = torch.channels_last if device.type == "cuda" else torch.contiguous_format
    views = [v.to(device, non_blocking=True, memory_format=memory_format) for v in batch]
    optimizer.zero_grad(set_to_none=True)
    with _autocast(device, config.run.amp):
        embeddings = engine(*views)
    terms = mvitac_loss(embeddings, config.objective.objective, config.objective.temperature,
                        config.objective.lambda_inter, gather=gather_keys)
    names = list(terms)
    values = mean_across_ranks(torch.stack([terms[n].float() for n in names])).tolist()
    logged = dict(zip(names, values))
    if not all(math.isfinite(v) for v in values):
        raise NonFiniteLossError(", ".join(f"{n} {v:.4g}" for n, v in logged.items()))
    terms["loss"].backward()
    optimizer.step()
    return logged


def next_batch(batches):
    """The next batch; a shard that breaks mid-stream becomes a DataError naming the problem."""
    try:
        return next(batches)
    except DataError:
        raise
    except (OSError, tarfile.TarError, ValueError) as exc:
        # from a DataLoader worker the message carries the worker's traceback: keep its last line
        lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
        last = re.sub(r"^[\w.]+(Error|Exception): ", "", lines[-1]) if lines else type(exc).__name__
        raise DataError(f"reading the training shards failed: {last}") from None


def _make_model(config: TrainConfig, tactile_channels: int, dist_info: DistInfo,
                init: str) -> MViTac:
    torch.manual_seed(config.run.seed)  # the same initial weights on every rank
    model = build_mvitac(config.model.backbone, init, tactile_channels,
                         config.objective.objective, config.model.projection_dim)
    if config.model.sync_bn and dist_info.distributed:  # resolved by _train (auto → True/False)
        model = torch.nn.SyncBatchNorm.convert_sync_batchnorm(model)
    model = model.to(dist_info.device).train()  # BatchNorm on batch statistics, both branches
    if dist_info.device.type == "cuda":
        model = model.to(memory_format=torch.channels_last)
    return model


def _wrap(model: MViTac, config: TrainConfig, dist_info: DistInfo):
    engine = model
    if dist_info.distributed:
        device_ids = [dist_info.device.index] if dist_info.device.type == "cuda" else None
        engine = DistributedDataParallel(model, device_ids=device_ids)
    if config.run.compile:
        engine = torch.compile(engine)
    return engine


def _encoder_meta(config: TrainConfig, tactile_channels: int, step: int, urls: list[str]) -> dict:
    """What the encoders come from (the probe and the report show it as provenance)."""
    return {"arch": config.model.backbone, "vision_channels": 3,
            "tactile_channels": tactile_channels, "image_size": config.data.image_size,
            "objective": config.objective.objective, "init": config.model.init, "step": step,
            "seed": config.run.seed, "pretrain_splits": split_names(urls),
            "tool_version": __version__}


def train(config: TrainConfig, resume: bool = False) -> RunResult:
    """Run (or with ``resume``, continue) the training described by ``config`` in
    ``config.run.out``. Works as one process or under torchrun (one process per rank)."""
    _check(config)
    already = torch.distributed.is_available() and torch.distributed.is_initialized()
    dist_info = init_distributed(config.run.device)
    try:
        return _train(config, dist_info, resume)
    finally:
        if not already:
            shutdown()


def _train(config: TrainConfig, dist_info: DistInfo, resume: bool) -> RunResult:
    run_dir = Path(config.run.out)
    checkpoint_path = run_dir / ckpt.CHECKPOINT
    if not resume and checkpoint_path.exists():
        raise ConfigError(f"{run_dir} already holds a run: continue it with --resume {run_dir} "
                          "or choose another --out")
    urls = expand_urls(config.data.shards)
    if not config.data.allow_test_shards:
        check_not_test_shards(urls)
    tactile_channels = detect_tactile_channels(urls)
    dataset_samples = count_samples(urls)
    steps = total_steps(config, dataset_samples, dist_info.world_size)
    device = dist_info.device
    try:
        config.model.sync_bn, warning = resolve_sync_bn(config.model.sync_bn, dist_info)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    if warning and dist_info.is_main:
        print(warning, file=sys.stderr)

    # a resumed run takes every weight from its checkpoint: no need for the original init file
    model = _make_model(config, tactile_channels, dist_info,
                        "random" if resume else config.model.init)
    trainable = [p for p in model.parameters() if p.requires_grad]
    optimizer = torch.optim.Adam(trainable, lr=config.optim.lr, betas=tuple(config.optim.betas),
                                 eps=config.optim.eps, weight_decay=config.optim.weight_decay)
    start = 0
    if resume:
        if not checkpoint_path.exists():
            raise ConfigError(f"nothing to resume: no {ckpt.CHECKPOINT} in {run_dir}")
        # on the CPU: RNG states must stay CPU tensors; load_state_dict copies weights to the device
        state = ckpt.load_checkpoint(checkpoint_path, map_location="cpu")
        model.load_state_dict(ckpt.model_state(state), strict=True)
        optimizer.load_state_dict(state["optimizer"])
        ckpt.restore_rng_states(state["rng"])
        start = state["step"]
    engine = _wrap(model, config, dist_info)

    metrics_path = run_dir / METRICS
    log = None
    if dist_info.is_main:
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / CONFIG_JSON).write_text(json.dumps(config.to_dict(), indent=2) + "\n")
        log = MetricsLog(metrics_path, resume_step=start if resume else None)

    last_saved = start if resume else None

    def save(step: int) -> None:
        nonlocal last_saved
        last_saved = step
        if dist_info.is_main:
            ckpt.save_checkpoint(checkpoint_path, config=config.to_dict(), step=step,
                                 model_state=model.state_dict(),
                                 optimizer_state=optimizer.state_dict())

    in_workers = views_in_workers(config.data, device.type)
    grayscale_p = grayscale_probability(config.data, tactile_channels)
    batch_views = None if in_workers else BatchViews(config.data.image_size, grayscale_p)
    global_batch = config.data.batch_size * dist_info.world_size
    bar = tqdm(total=steps, initial=start, desc="mvitac-train", unit="step",
               disable=not (dist_info.is_main and config.run.progress), dynamic_ncols=True)
    window, final_loss = LossWindow(), None
    step = start
    try:
        while step < steps:
            segment_end = min((step // config.run.checkpoint_every + 1) * config.run.checkpoint_every,
                              steps)
            batches = iter(train_loader(
                urls, image_size=config.data.image_size, batch_size=config.data.batch_size,
                shuffle_buffer=config.data.shuffle_buffer, workers=config.data.workers,
                grayscale_p=grayscale_p, tactile_channels=tactile_channels,
                seed=segment_seed(config.run.seed, step), rank=dist_info.rank,
                pin_memory=device.type == "cuda", views_in_workers=in_workers))
            generator = None if in_workers else torch.Generator(device).manual_seed(
                segment_seed(config.run.seed, step) * 1_009 + dist_info.rank)
            for step in range(step, segment_end):
                lr = lr_at(step, steps, config.optim.lr, config.optim.schedule,
                           config.optim.warmup_steps)
                for group in optimizer.param_groups:
                    group["lr"] = lr
                m = momentum_at(step, steps, config.optim.momentum, config.optim.momentum_schedule)
                batch = next_batch(batches)
                if batch_views is not None:
                    vision, tactile = (b.to(device, non_blocking=True) for b in batch)
                    batch = (batch_views(vision, generator), batch_views(vision, generator),
                             batch_views(tactile, generator), batch_views(tactile, generator))
                try:
                    terms = train_step(engine, optimizer, batch, config, device)
                except NonFiniteLossError as exc:
                    kept = (f"the last good checkpoint {checkpoint_path} (step {last_saved}) is kept"
                            if last_saved is not None else "no checkpoint was written yet")
                    raise NonFiniteLossError(f"non-finite loss at step {step + 1} ({exc}); "
                                             f"training stopped, {kept}") from None
                update_momentum(model.momentum_pairs, m)
                done = step + 1
                window.add(terms)
                bar.update(1)
                if done % config.run.log_every == 0 or done == steps:
                    record = window.record(done, lr=lr, momentum=m, global_batch=global_batch,
                                           dataset_samples=dataset_samples)
                    final_loss = record["loss"]
                    if log is not None:
                        log.write(record)
                    bar.set_postfix(loss=f"{record['loss']:.4f}",
                                    samples_s=f"{record['samples_per_s']:.1f}")
                if done % config.run.checkpoint_every == 0 and done < steps:
                    save(done)
            step = segment_end
            del batches
    finally:
        bar.close()

    save(steps)
    encoders_path, curve_path = run_dir / ENCODERS, run_dir / LOSS_CURVE
    if dist_info.is_main:
        save_encoders(encoders_path, model.vision.backbone, model.tactile.backbone,
                      _encoder_meta(config, tactile_channels, steps, urls))
        plot_loss_curve(metrics_path, curve_path, dataset=dataset_of(urls) or "?",
                        objective=config.objective.objective,
                        weights=term_weights(config.objective.objective,
                                             config.objective.lambda_inter))
    return RunResult(run_dir, steps, final_loss, checkpoint_path, encoders_path, metrics_path,
                     curve_path)
