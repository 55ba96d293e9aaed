"""The training loop: ``train(config) -> RunResult``.

One optimiser step = two views per modality → online queries and momentum keys → MViTac loss
(keys gathered over ranks) → Adam step → EMA update of every momentum pair. Rank 0 logs and writes
checkpoints. ``setup`` builds the run's state (``Run``); ``BatchStream`` (data.py) rebuilds the data
stream at every checkpoint boundary from (seed, step), so that a run resumed from a checkpoint
continues exactly as the uninterrupted run did; ``_steps`` is the step loop.
"""

from __future__ import annotations

import contextlib
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import torch
from torch.nn.parallel import DistributedDataParallel
from tqdm import tqdm

from .. import __version__
from ..config_fields import check_fields
from ..errors import ConfigError, DataError, NonFiniteLossError
from ..model.encoders import save_encoders
from ..model.loss import mvitac_loss, term_weights
from ..model.momentum import update_momentum
from ..model.network import MViTac, build_mvitac
from ..report.provenance import dataset_of, split_names
from ..runtime.distributed import (
    DistInfo,
    gather_keys,
    init_distributed,
    mean_across_ranks,
    resolve_sync_bn,
    shutdown,
)
from ..runtime.lock import hold
from ..shards import ShardSet, resolve_shards
from ..shards.tario import remove_temporaries
from . import checkpoint as ckpt
from .config import SECTIONS, TrainConfig
from .data import BatchStream, check_not_test_shards, check_ranks, detect_tactile_channels
from .logs import RunLog, note_stopped, progress_bar_shown, stopped_line
from .metrics import LOSS_CURVE, METRICS, LossWindow, plot_loss_curve
from .schedules import lr_at, momentum_at

ENCODERS = "encoders.pt"
CONFIG_JSON = "config.json"


@dataclass
class RunResult:
    run_dir: Path
    steps: int
    final_loss: float | None  # mean total loss of the last logged window
    checkpoint: Path
    encoders: Path
    metrics: Path
    loss_curve: Path


def total_steps(config: TrainConfig, dataset_samples: int | None, world_size: int) -> int:
    run = config.run
    if run.steps is not None:
        return run.steps
    if run.epochs is None:
        raise ConfigError("give --steps or --epochs")
    if dataset_samples is None:
        raise ConfigError("--epochs needs local shards to count samples; give --steps for URLs")
    per_step = config.data.batch_size * world_size
    return max(math.ceil(run.epochs * dataset_samples / per_step), 1)


def _check(config: TrainConfig) -> None:
    for section in SECTIONS:  # bounds and choices from the options' metadata, as on the CLI
        check_fields(getattr(config, section), ConfigError)
    if not config.data.shards:
        raise ConfigError("no shards given")
    if config.model.sync_bn is True and (config.run.device == "cpu"
                                         or not torch.cuda.is_available()):
        raise ConfigError("--sync-bn needs CUDA (torch's SyncBatchNorm does not run on the CPU)")
    if config.run.device == "cuda" and not torch.cuda.is_available():
        raise ConfigError("--device cuda was asked for but CUDA is not available")


def _autocast(device: torch.device, amp: str):
    if amp == "bf16" or (amp == "auto" and device.type == "cuda"):
        return torch.autocast(device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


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


def _make_model(config: TrainConfig, tactile_channels: int, dist_info: DistInfo,
                init: str) -> MViTac:
    torch.manual_seed(config.run.seed)  # the same initial weights on every rank
    model = build_mvitac(config.model.backbone, init, tactile_channels,
                         config.objective.objective, config.model.projection_dim)
    if config.model.sync_bn and dist_info.distributed:  # resolved by setup (auto → True/False)
        model = torch.nn.SyncBatchNorm.convert_sync_batchnorm(model)
    model = model.to(dist_info.device).train()  # BatchNorm on batch statistics, both branches
    if dist_info.device.type == "cuda":
        model = model.to(memory_format=torch.channels_last)
    return model


def _adam(params: list, config: TrainConfig) -> torch.optim.Adam:
    """Adam, with torch's fused kernel where it has one for the parameters' device: one pass over
    all parameters instead of several small ops per tensor (the two ResNet-18s' update on one CPU
    core: 0.19 s per step → 0.035 s). Deterministic either way; the two differ in rounding."""
    optim = config.optim
    options = dict(lr=optim.lr, betas=tuple(optim.betas), eps=optim.eps,
                   weight_decay=optim.weight_decay)
    try:
        return torch.optim.Adam(params, fused=True, **options)
    except (RuntimeError, TypeError, ValueError):  # no fused kernel for this device or torch
        return torch.optim.Adam(params, **options)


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


@dataclass
class Run:
    """A run's state, built once by ``setup``: the data it reads, the model, the optimiser, where
    it starts and what it writes."""

    config: TrainConfig
    dist: DistInfo
    run_dir: Path
    shards: ShardSet
    tactile_channels: int
    steps: int  # the last step
    start: int  # the first step (the checkpoint's, when resumed)
    model: MViTac
    engine: torch.nn.Module  # the model as the step runs it (DDP, compiled)
    optimizer: torch.optim.Optimizer
    log: RunLog | None  # rank 0 only
    last_saved: int | None  # the step of the checkpoint on disk

    @property
    def checkpoint_path(self) -> Path:
        return self.run_dir / ckpt.CHECKPOINT

    def save(self, step: int) -> None:
        """The checkpoint after ``step`` steps (written by rank 0)."""
        self.last_saved = step
        if self.dist.is_main:
            ckpt.save_checkpoint(self.checkpoint_path, config=self.config.to_dict(), step=step,
                                 model_state=self.model.state_dict(),
                                 optimizer_state=self.optimizer.state_dict())


def _resolve_sync_bn(config: TrainConfig, dist_info: DistInfo) -> None:
    try:
        config.model.sync_bn, warning = resolve_sync_bn(config.model.sync_bn, dist_info)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    if warning and dist_info.is_main:
        print(warning, file=sys.stderr)


def _restore(path: Path, model: MViTac, optimizer: torch.optim.Optimizer) -> int:
    """Weights, optimiser and RNG states from the checkpoint at ``path``; returns its step."""
    if not path.exists():
        raise ConfigError(f"nothing to resume: no {ckpt.CHECKPOINT} in {path.parent}")
    # on the CPU: RNG states must stay CPU tensors; load_state_dict copies weights to the device
    try:
        state = ckpt.load_checkpoint(path, map_location="cpu")
        model.load_state_dict(ckpt.model_state(state), strict=True)
        optimizer.load_state_dict(state["optimizer"])
    except (ValueError, KeyError) as exc:
        raise ConfigError(f"cannot resume from {path}: {exc}") from None
    except RuntimeError as exc:  # load_state_dict: missing keys or other shapes
        raise ConfigError(f"the run in {path.parent} has a model these shards do not fit (TAG "
                          "and Calandra shards have 3 and 6 tactile channels): "
                          f"{str(exc).splitlines()[0]}") from None
    ckpt.restore_rng_states(state["rng"])
    return state["step"]


def setup(config: TrainConfig, dist_info: DistInfo, resume: bool,
          held: contextlib.ExitStack) -> Run:
    """Check the shards, hold the run folder (into ``held``), count the steps, build (or restore)
    the model and optimiser and open the metrics log."""
    run_dir = Path(config.run.out)
    shards = resolve_shards(config.data.shards)
    if not config.data.allow_test_shards:
        check_not_test_shards(shards.urls)
    datasets = shards.datasets  # by their manifests: a mix would surface only when drawn
    if len(datasets) > 1:
        raise DataError(f"the shards come from {' and '.join(sorted(datasets))} datasets "
                        f"({', '.join(sorted(map(str, datasets.values())))}): one run trains on one")
    held.enter_context(holding_run_folder(config, dist_info))
    if not resume and (run_dir / ckpt.CHECKPOINT).exists():
        raise ConfigError(f"{run_dir} already holds a run: continue it with --resume {run_dir} "
                          "or choose another --out")
    try:
        return _build(config, dist_info, resume, shards)
    except BaseException as exc:  # held: this run's train.log is the one to say why
        if dist_info.is_main:
            note_stopped(run_dir, exc)
        raise


def _build(config: TrainConfig, dist_info: DistInfo, resume: bool, shards: ShardSet) -> Run:
    """The model, optimiser and log of a run whose folder is held."""
    run_dir = Path(config.run.out)
    tactile_channels = detect_tactile_channels(shards)
    check_ranks(shards, dist_info.world_size)
    steps = total_steps(config, shards.count, dist_info.world_size)
    _resolve_sync_bn(config, dist_info)
    # a resumed run takes every weight from its checkpoint: no need for the original init file
    model = _make_model(config, tactile_channels, dist_info,
                        "random" if resume else config.model.init)
    optimizer = _adam([p for p in model.parameters() if p.requires_grad], config)
    start = _restore(run_dir / ckpt.CHECKPOINT, model, optimizer) if resume else 0
    if start > steps:  # the weights are step ``start``'s: calling them ``steps`` would be false
        raise ConfigError(f"the run in {run_dir} has done {start} steps already; resuming can only "
                          f"continue it (give more than {start} steps, not {steps})")
    engine = _wrap(model, config, dist_info)
    log = None
    if dist_info.is_main:
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / CONFIG_JSON).write_text(json.dumps(config.to_dict(), indent=2) + "\n")
        log = RunLog(run_dir, steps=steps, resume_step=start if resume else None,
                     tensorboard=config.run.tensorboard)
        log.line(_start_line(config, shards.urls, shards.count, steps, start, dist_info))
    return Run(config, dist_info, run_dir, shards, tactile_channels, steps, start, model, engine,
               optimizer, log, last_saved=start if resume else None)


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


def _step(run: Run, batch, step: int) -> dict[str, float]:
    """``train_step``, with a non-finite loss reported at its step with the checkpoint kept."""
    try:
        return train_step(run.engine, run.optimizer, batch, run.config, run.dist.device)
    except NonFiniteLossError as exc:
        kept = (f"the last good checkpoint {run.checkpoint_path} (step {run.last_saved}) is kept"
                if run.last_saved is not None else "no checkpoint was written yet")
        raise NonFiniteLossError(f"non-finite loss at step {step + 1} ({exc}); "
                                 f"training stopped, {kept}") from None


@contextlib.contextmanager
def holding_run_folder(config: TrainConfig, dist_info: DistInfo):
    """Rank 0's hold on the run folder for the whole run (the only rank that writes there): a
    second run on the same ``--out`` is refused in one line naming this one. Temporaries that a
    killed run left (``.tmp-checkpoint.pt.<pid>``) are removed once it is held."""
    if not dist_info.is_main:
        yield
        return
    run_dir = Path(config.run.out)
    with hold(run_dir, "a training run by mvitac-train", echo=print,
              advice="wait for it to finish, or choose another --out"):
        remove_temporaries(run_dir)
        yield


def _train(config: TrainConfig, dist_info: DistInfo, resume: bool) -> RunResult:
    with contextlib.ExitStack() as held:  # the run folder, from setup to the end
        run = setup(config, dist_info, resume, held)
        try:
            final_loss = _steps(run)
            result = _finish(run, final_loss)
        except BaseException as exc:  # the run's own log says how it ended, also when it failed
            if run.log is not None:
                run.log.line(stopped_line(exc))
                run.log.close()
            raise
        if run.log is not None:
            loss = "n/a" if final_loss is None else f"{final_loss:.4f}"
            run.log.line(f"finished: {run.steps} steps, final loss {loss}; wrote {result.encoders}")
            run.log.close()
        return result


def _steps(run: Run) -> float | None:
    """The step loop from ``run.start`` to ``run.steps``; returns the last record's loss."""
    config, dist_info = run.config, run.dist
    optim, run_config = config.optim, config.run
    stream = BatchStream(run.shards, config.data, seed=run_config.seed, rank=dist_info.rank,
                         world_size=dist_info.world_size, device=dist_info.device,
                         tactile_channels=run.tactile_channels,
                         segment_steps=run_config.checkpoint_every)
    global_batch = config.data.batch_size * dist_info.world_size
    window, final_loss = LossWindow(), None
    bar = tqdm(total=run.steps, initial=run.start, desc="mvitac-train", unit="step",
               disable=not progress_bar_shown(run_config.progress, dist_info.is_main),
               dynamic_ncols=True)
    with bar:
        for step, batch in stream(run.start, run.steps):
            lr = lr_at(step, run.steps, optim.lr, optim.schedule, optim.warmup_steps)
            for group in run.optimizer.param_groups:
                group["lr"] = lr
            m = momentum_at(step, run.steps, optim.momentum, optim.momentum_schedule)
            terms = _step(run, batch, step)
            update_momentum(run.model.momentum_pairs, m)
            window.add(terms)
            bar.update(1)
            done = step + 1
            if done % run_config.log_every == 0 or done == run.steps:
                record = window.record(done, lr=lr, momentum=m, global_batch=global_batch,
                                       dataset_samples=run.shards.count)
                final_loss = record["loss"]
                if run.log is not None:
                    run.log.record(record)
                bar.set_postfix(loss=f"{record['loss']:.4f}",
                                samples_s=f"{record['samples_per_s']:.1f}")
            if done % run_config.checkpoint_every == 0 and done < run.steps:
                run.save(done)
    run.save(run.steps)
    return final_loss


def _start_line(config: TrainConfig, urls: list[str], samples: int | None, steps: int, start: int,
                dist_info: DistInfo) -> str:
    """The first line a run logs: what it trains on, how long, where."""
    began = f"resumed at step {start}" if start else "started"
    data = f"{len(urls)} shards" + (f", {samples:,} samples" if samples else "")
    return (f"{began}: mvitac {__version__}, {data} ({dataset_of(urls) or '?'}), {steps} steps, "
            f"batch {config.data.batch_size} x {dist_info.world_size} ranks, objective "
            f"{config.objective.objective}, device {dist_info.device}")


def _finish(run: Run, final_loss: float | None) -> RunResult:
    """Rank 0 writes the encoders and the loss curve; the result names every file of the run."""
    config, steps = run.config, run.steps
    encoders_path, curve_path = run.run_dir / ENCODERS, run.run_dir / LOSS_CURVE
    metrics_path = run.run_dir / METRICS
    if run.dist.is_main:
        save_encoders(encoders_path, run.model.vision.backbone, run.model.tactile.backbone,
                      _encoder_meta(config, run.tactile_channels, steps, run.shards.urls))
        plot_loss_curve(metrics_path, curve_path, dataset=dataset_of(run.shards.urls) or "?",
                        objective=config.objective.objective,
                        weights=term_weights(config.objective.objective,
                                             config.objective.lambda_inter))
    return RunResult(run.run_dir, steps, final_loss, run.checkpoint_path, encoders_path,
                     metrics_path, curve_path)
