"""The trainer's configuration: plain dataclasses, built by the CLI or by code, stored in every
checkpoint as a dict of json types.

Each field the command line sets is an ``option(…)``: its help, flag and choices are spelled here
only (``mvitac-train``'s options are generated from them), and ``resumable`` says whether it may
be given with ``--resume``: SHARDS (for data that moved: same shards, new place) and options that
leave the model and objective alone. ``--steps``/``--epochs`` extend a run (the lr/momentum
schedules stretch to the new end); ``--workers``, ``--checkpoint-every`` and ``--device`` keep the
data but change its random order, so an exact continuation keeps them (docs/training.md).
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field

from ..config_fields import option
from ..errors import ConfigError
from ..model.augment import GRAYSCALE_P
from ..model.backbones import BACKBONES
from ..model.loss import TEMPERATURE
from ..model.momentum import MOMENTUM
from ..model.network import OBJECTIVES
from ..runtime.distributed import DEVICE_HELP, device_spec

AUGMENT_ON = ("auto", "workers", "device")
SCHEDULES = ("cosine", "constant")
MOMENTUM_SCHEDULES = ("constant", "cosine")
AMP = ("auto", "bf16", "off")


def _check_init(value: str) -> str:
    if value in ("imagenet", "random") or os.path.isfile(value):
        return value
    raise ValueError(f"{value!r} is neither imagenet, random nor an encoders.pt file")


@dataclass
class DataConfig:
    shards: list[str] = option(  # paths, dirs, globs, brace patterns, URLs
        factory=list, argument=True, resumable=True)
    image_size: int = option(224, "Crop size; the resize before it scales as 256/224.",
                             minimum=8, maximum=2048)
    batch_size: int = option(256, "Samples per step and rank (in-batch negatives: at least 2).",
                             minimum=2)  # the paper: 256 on one GPU
    shuffle_buffer: int = option(1000, "Samples in the shuffle buffer.", minimum=0)
    workers: int = option(4, "DataLoader workers per rank.", resumable=True, minimum=0)
    grayscale_p: float | None = option(  # None: the paper's 0.2, off for 6-channel (grasp) data
        None, "Grayscale probability [default: 0.2, 0 for 6-channel grasp data].", minimum=0,
        maximum=1)
    augment_on: str = option(
        "auto", "Make the random views per sample in the DataLoader workers (torchvision), or "
                "batched on the device; auto: device on CUDA, workers on CPU.", choices=AUGMENT_ON)
    allow_test_shards: bool = option(  # pre-training on a test split leaks it into the encoders
        False, "Train even on shards of a test split (e.g. test-000000.tar); refused by default "
               "because the probe would then evaluate on pre-training data.")


@dataclass
class ModelConfig:
    backbone: str = option("resnet18", "resnet18 (the paper's); tiny is a small CNN for tests.",
                           choices=BACKBONES)
    init: str = option("imagenet", "imagenet | random | PATH of an encoders.pt.",
                       parse=_check_init)
    projection_dim: int = 128
    # None: resolved per run as the help says; the run's config records what it resolved to
    sync_bn: bool | None = option(
        None, "SyncBatchNorm across ranks [default: on when more than one rank runs on CUDA; off, "
              "with a warning, on CPU/gloo].", flag="--sync-bn/--no-sync-bn")


@dataclass
class ObjectiveConfig:
    objective: str = option(
        "mvitac", "mvitac: L_vv + L_tt + λ(L_vt + L_tv); inter: L_vt + L_tv; intra: L_vv + L_tt.",
        choices=OBJECTIVES)
    lambda_inter: float = option(1.0, "Weight of the inter-modal terms.", minimum=0)
    temperature: float = option(TEMPERATURE, "InfoNCE temperature τ.", minimum=0,
                                min_open=True)


@dataclass
class OptimConfig:
    # the authors' code; the paper: 0.03
    lr: float = option(1e-3, "Peak learning rate (Adam).", minimum=0, min_open=True)
    weight_decay: float = option(0.0, minimum=0)
    betas: tuple[float, float] = (0.9, 0.999)
    eps: float = 1e-7
    schedule: str = option("cosine", "Learning-rate schedule after warmup.", choices=SCHEDULES)
    warmup_steps: int = option(0, minimum=0)
    momentum: float = option(MOMENTUM, "EMA momentum m of the key encoders.", minimum=0,
                             maximum=1)
    momentum_schedule: str = option("constant", "cosine: m rises to 1 at the last step.",
                                    choices=MOMENTUM_SCHEDULES)


@dataclass
class RunConfig:
    out: str = option("", "Run folder: checkpoint.pt, encoders.pt, metrics.jsonl/.csv, train.log, "
                          "TensorBoard events, loss_curve.png.",
                      cli_default=None, folder=True)
    steps: int | None = option(  # total optimiser steps; or derive them from epochs
        None, "Total optimiser steps (or give --epochs).", resumable=True, minimum=1)
    epochs: float | None = option(None, "Passes over the shards' samples (local shards only).",
                                  resumable=True, minimum=0, min_open=True)
    checkpoint_every: int = option(500, "Steps between checkpoints.", resumable=True, minimum=1)
    log_every: int = option(10, "Steps between records (metrics.jsonl and .csv, TensorBoard, the "
                                "log lines).", resumable=True, minimum=1)
    tensorboard: bool = option(True, "Write TensorBoard event files into the run folder.",
                               flag="--tensorboard/--no-tensorboard", resumable=True)
    seed: int = option(0, minimum=0)
    device: str = option("auto", DEVICE_HELP, parse=device_spec, resumable=True)
    compile: bool = option(False, "torch.compile the model.", flag="--compile/--no-compile",
                           resumable=True)
    amp: str = option("auto", "auto: bf16 autocast on CUDA, off on CPU.", choices=AMP)
    progress: bool = option(True, "Show the progress bar.", flag="--progress/--no-progress",
                            resumable=True)


@dataclass
class TrainConfig:
    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    run: RunConfig = field(default_factory=RunConfig)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "TrainConfig":
        """The config that ``to_dict`` gave (a checkpoint's, a config file's); a key that names
        no section or field is a ConfigError naming every such key."""
        unknown = unknown_keys(data)
        if unknown:
            raise ConfigError(f"unknown config keys {', '.join(unknown)}")
        built = {}
        for name, kind in SECTIONS.items():
            values = dict(data.get(name, {}))
            if "betas" in values:
                values["betas"] = tuple(values["betas"])
            built[name] = kind(**values)
        return cls(**built)


SECTIONS = {"data": DataConfig, "model": ModelConfig, "objective": ObjectiveConfig,
            "optim": OptimConfig, "run": RunConfig}


def unknown_keys(data: dict) -> list[str]:
    """The keys of a config mapping that name no section, or no field of their section
    (``optim.nesterov``), in the order they appear."""
    out = []
    for section, values in data.items():
        kind = SECTIONS.get(section)
        if kind is None:
            out.append(str(section))
        elif isinstance(values, dict):
            fields = {f.name for f in dataclasses.fields(kind)}
            out += [f"{section}.{key}" for key in values if key not in fields]
    return out


def grayscale_probability(config: DataConfig, tactile_channels: int) -> float:
    """The paper turns grayscale off for the grasping (6-channel, Calandra) data."""
    if config.grayscale_p is not None:
        return config.grayscale_p
    return 0.0 if tactile_channels == 6 else GRAYSCALE_P


def views_in_workers(config: DataConfig, device_type: str) -> bool:
    """Where the random views are made: "auto" batches them on the GPU and uses the DataLoader
    workers (per-sample torchvision transforms) on the CPU."""
    if config.augment_on not in AUGMENT_ON:
        raise ValueError(f"unknown augment_on {config.augment_on!r} ({', '.join(AUGMENT_ON)})")
    if config.augment_on == "auto":
        return device_type != "cuda"
    return config.augment_on == "workers"
