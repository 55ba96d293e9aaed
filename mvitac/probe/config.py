"""The probe's configuration: one dataclass, built by the CLI or by code (the demo)."""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field
from pathlib import Path


class ProbeError(ValueError):
    """A user mistake or unusable input, reported as one line (the CLI turns it into a
    ClickException)."""


def default_cache_dir() -> Path:
    """``$MVITAC_FEATURE_CACHE``, else ``$XDG_CACHE_HOME/mvitac/features`` (``~/.cache/...``)."""
    if os.environ.get("MVITAC_FEATURE_CACHE"):
        return Path(os.environ["MVITAC_FEATURE_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "mvitac" / "features"


@dataclass
class ProbeConfig:
    encoders: str  # an encoders.pt (or the run folder holding it), "random" or "imagenet"
    train: list[str]  # shard specs (paths, dirs, globs, braces)
    test: list[str]
    task: str  # material | hard_soft | rough_smooth | grasp
    modality: str = "tactile"  # tactile | tactile+vision
    out: str | None = None  # results.json goes here
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])  # classifier seeds
    epochs: int = 60  # paper
    lr: float = 1e-4  # paper
    batch_size: int = 256
    dropout: float = 0.2  # paper
    image_size: int | None = None  # None: the encoders' training size (encoders.pt), else 224
    val_fraction: float | None = None  # validation carved from train by episode
    supervised: bool = False
    method: str | None = None  # row label in the report; derived when None
    cache_dir: str | None = None  # None: default_cache_dir(); "" disables the cache
    arch: str = "resnet18"  # for random / imagenet encoders ("tiny" only for tests)
    encoder_seed: int = 0  # weights of --encoders random
    device: str = "auto"
    workers: int = 2
    extract_batch_size: int = 64
    progress: bool = True

    def to_dict(self) -> dict:
        return asdict(self)

    def resolved_cache_dir(self) -> Path | None:
        if self.cache_dir == "":
            return None
        return Path(self.cache_dir) if self.cache_dir else default_cache_dir()


def resolve_device(device: str):
    import torch

    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ProbeError(f"--device {device}: CUDA is not available")
    return torch.device(device)
