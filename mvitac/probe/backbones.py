"""The frozen encoders a probe reads: an exported ``encoders.pt``, or the no-pre-training
baselines ``random`` and ``imagenet``; plus the check that probing left them unchanged.

Each resolved pair carries an *identity* (file sha256, or arch + seed, or the ImageNet weights'
sha256) that keys the feature cache, so a changed encoder can never hit a stale cache entry.
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from ..errors import EncoderLoadError, InitError, ProbeError
from ..model.backbones import imagenet_weights_path
from ..model.encoders import load_encoders
from ..model.network import initial_backbone
from ..runtime.seeding import seeded
from ..shards.tario import sha256_file
from .config import ProbeConfig

BASELINES = ("random", "imagenet")
ENCODERS_FILE = "encoders.pt"  # what mvitac-train writes into its run folder
DEFAULT_IMAGE_SIZE = 224  # the paper's, for encoders that record no size (random, imagenet)


@dataclass
class Encoders:
    vision: nn.Module
    tactile: nn.Module
    source: dict  # json: kind, path/sha256 or arch/seed, meta

    def identity(self, modality: str) -> dict:
        """What determines the weights of the ``modality`` backbone (for cache keys)."""
        return {**{k: v for k, v in self.source.items() if k != "meta"}, "modality": modality}

    def backbone(self, modality: str) -> nn.Module:
        return self.vision if modality == "vision" else self.tactile


def resolve_encoders(spec: str, tactile_channels: int, arch: str = "resnet18",
                     seed: int = 0) -> Encoders:
    """Load ``spec`` (path / random / imagenet) as two frozen backbones in ``eval()``."""
    if spec in BASELINES:
        try:
            with seeded(seed, "cpu"):  # the weights are made on the CPU
                vision = initial_backbone(spec, arch, 3, "vision")
                tactile = initial_backbone(spec, arch, tactile_channels, "tactile")
        except (InitError, ValueError) as exc:  # the message names the trainer's flag
            raise ProbeError(str(exc).replace("--init random", "--encoders random")) from None
        source = {"kind": spec, "arch": arch, "tactile_channels": tactile_channels}
        if spec == "random":
            source["seed"] = seed
        else:
            source["sha256"] = sha256_file(imagenet_weights_path())
    else:
        path = Path(spec)
        if path.is_dir() and (path / ENCODERS_FILE).is_file():  # a run folder
            path = path / ENCODERS_FILE
        spec = str(path)
        try:
            vision, tactile, meta = load_encoders(path)
        except EncoderLoadError as exc:
            raise ProbeError(str(exc)) from None
        if meta["tactile_channels"] != tactile_channels:
            raise ProbeError(f"{spec}: its tactile encoder takes {meta['tactile_channels']} "
                             f"channels, this task needs {tactile_channels}")
        source = {"kind": "file", "path": str(Path(spec).resolve()), "sha256": sha256_file(spec),
                  "arch": meta["arch"], "meta": meta}
    for net in (vision, tactile):
        net.requires_grad_(False).eval()
    return Encoders(vision, tactile, source)


def snapshot(module: nn.Module) -> dict[str, torch.Tensor]:
    """Copies of every parameter and buffer (BatchNorm running stats included)."""
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def assert_unchanged(module: nn.Module, before: dict[str, torch.Tensor], what: str) -> None:
    """Raise if probing changed a frozen backbone (the published probe's BatchNorm drift)."""
    after = module.state_dict()
    changed = sorted(k for k in before if not torch.equal(before[k], after[k].detach().to(before[k].device)))
    if changed:
        raise RuntimeError(f"the frozen {what} encoder changed during probing: {changed[:8]}")


def resolve_image_size(config: ProbeConfig, source: dict) -> tuple[dict, ProbeConfig]:
    """The image size to probe at, ``{"used", "encoders_trained_at"}``: --image-size, else the
    size the encoders were trained at (recorded in encoders.pt), else DEFAULT_IMAGE_SIZE; and the
    config with that size. Warns on stderr when --image-size overrides a different recorded size."""
    requested = config.image_size
    trained_at = (source.get("meta") or {}).get("image_size")
    used = requested or trained_at or DEFAULT_IMAGE_SIZE
    if requested and trained_at and requested != trained_at:
        print(f"warning: probing at {requested} px encoders trained at {trained_at} px "
              "(--image-size overrides the size recorded in encoders.pt)", file=sys.stderr)
    return {"used": used, "encoders_trained_at": trained_at}, dataclasses.replace(config, image_size=used)
