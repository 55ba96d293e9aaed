"""The trainer's configuration: plain dataclasses, built by the CLI or by code, stored in every
checkpoint as a dict of json types."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from ..augment import GRAYSCALE_P
from ..loss import TEMPERATURE
from ..momentum import MOMENTUM


@dataclass
class DataConfig:
    shards: list[str] = field(default_factory=list)  # paths, dirs, globs, brace patterns, URLs
    image_size: int = 224
    batch_size: int = 256  # per rank (the paper: 256 on one GPU)
    shuffle_buffer: int = 1000
    workers: int = 4
    grayscale_p: float | None = None  # None: the paper's 0.2, off for 6-channel (grasp) data
    augment_on: str = "auto"  # workers (torchvision, per sample) | device (batched) | auto
    allow_test_shards: bool = False  # pre-training on a test split leaks it into the encoders


@dataclass
class ModelConfig:
    backbone: str = "resnet18"  # "tiny" only for fast tests
    init: str = "imagenet"  # imagenet | random | path of an encoders.pt
    projection_dim: int = 128
    # SyncBatchNorm across ranks; None = on whenever world size > 1 on CUDA (the run records
    # what it resolved to)
    sync_bn: bool | None = None


@dataclass
class ObjectiveConfig:
    objective: str = "mvitac"  # mvitac | inter | intra
    lambda_inter: float = 1.0
    temperature: float = TEMPERATURE


@dataclass
class OptimConfig:
    lr: float = 1e-3  # the authors' code; the paper states 0.03 (see docs/training.md)
    weight_decay: float = 0.0
    betas: tuple[float, float] = (0.9, 0.999)
    eps: float = 1e-7
    schedule: str = "cosine"  # cosine | constant (both after a linear warmup)
    warmup_steps: int = 0
    momentum: float = MOMENTUM
    momentum_schedule: str = "constant"  # constant | cosine (to 1 at the last step)


@dataclass
class RunConfig:
    out: str = ""
    steps: int | None = None  # total optimiser steps; or derive them from epochs
    epochs: float | None = None
    checkpoint_every: int = 500
    log_every: int = 10
    seed: int = 0
    device: str = "auto"  # auto | cpu | cuda
    compile: bool = False
    amp: str = "auto"  # auto (bf16 on CUDA) | bf16 | off
    progress: bool = True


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
        kinds = {"data": DataConfig, "model": ModelConfig, "objective": ObjectiveConfig,
                 "optim": OptimConfig, "run": RunConfig}
        unknown = set(data) - set(kinds)
        if unknown:
            raise ValueError(f"unknown config sections {sorted(unknown)}")
        built = {}
        for name, kind in kinds.items():
            values = dict(data.get(name, {}))
            names = {f.name for f in dataclasses.fields(kind)}
            bad = set(values) - names
            if bad:
                raise ValueError(f"unknown {name} options {sorted(bad)}")
            if "betas" in values:
                values["betas"] = tuple(values["betas"])
            built[name] = kind(**values)
        return cls(**built)


def grayscale_probability(config: DataConfig, tactile_channels: int) -> float:
    """The paper turns grayscale off for the grasping (6-channel, Calandra) data."""
    if config.grayscale_p is not None:
        return config.grayscale_p
    return 0.0 if tactile_channels == 6 else GRAYSCALE_P


AUGMENT_ON = ("auto", "workers", "device")


def views_in_workers(config: DataConfig, device_type: str) -> bool:
    """Where the random views are made: "auto" batches them on the GPU and uses the DataLoader
    workers (per-sample torchvision transforms) on the CPU."""
    if config.augment_on not in AUGMENT_ON:
        raise ValueError(f"unknown augment_on {config.augment_on!r} ({', '.join(AUGMENT_ON)})")
    if config.augment_on == "auto":
        return device_type != "cuda"
    return config.augment_on == "workers"
