"""MViTac's networks: per modality a backbone with an intra- and an inter-modal projection head,
and momentum (EMA) copies of all of them.

``MViTac.momentum_pairs`` names every (online, momentum) module pair; ``mvitac.momentum`` updates
exactly that list, so no head can be forgotten. The momentum copies start as exact copies, never
require gradients and contain no dropout.
"""

from __future__ import annotations

import copy
import os
from typing import NamedTuple

import torch
import torch.nn.functional as F
import torchvision
from torch import nn

FEATURE_DIM = 512  # ResNet-18's average-pooled features
PROJECTION_DIM = 128
OBJECTIVES = ("mvitac", "inter", "intra")
BACKBONES = ("resnet18", "tiny")


class InitError(RuntimeError):
    """Backbone weights that cannot be provided (e.g. ImageNet weights not in the torch cache)."""


class TinyCNN(nn.Module):
    """A three-conv backbone without normalisation layers, for fast tests only (not the paper's)."""

    out_dim = 64

    def __init__(self, in_channels: int = 3):
        super().__init__()
        self.features = nn.Sequential(
            nn.Conv2d(in_channels, 16, 3, stride=2, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(16, 32, 3, stride=2, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(32, self.out_dim, 3, stride=2, padding=1), nn.ReLU(inplace=True),
            nn.AdaptiveAvgPool2d(1), nn.Flatten(),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.features(x)


def build_backbone(arch: str, in_channels: int = 3) -> nn.Module:
    """A randomly initialised backbone mapping B×C×H×W images to B×``out_dim`` pooled features."""
    if arch == "tiny":
        return TinyCNN(in_channels)
    if arch != "resnet18":
        raise ValueError(f"unknown backbone {arch!r} (choose from {', '.join(BACKBONES)})")
    net = torchvision.models.resnet18(weights=None)
    if in_channels != 3:
        net.conv1 = nn.Conv2d(in_channels, 64, kernel_size=7, stride=2, padding=3, bias=False)
    net.fc = nn.Identity()
    net.out_dim = FEATURE_DIM
    return net


def imagenet_weights_path() -> str:
    """Where torchvision's weights API keeps the ResNet-18 ImageNet file."""
    url = torchvision.models.ResNet18_Weights.IMAGENET1K_V1.url
    return os.path.join(torch.hub.get_dir(), "checkpoints", os.path.basename(url))


def imagenet_state_dict() -> dict[str, torch.Tensor]:
    """ResNet-18 ImageNet weights from the torch cache, never from the network (training runs
    must not depend on a download); a missing file is an ``InitError`` that says where to put it."""
    weights = torchvision.models.ResNet18_Weights.IMAGENET1K_V1
    path = imagenet_weights_path()
    if not os.path.isfile(path):
        raise InitError(f"ImageNet weights not found: download {weights.url} to {path} "
                        "(or set TORCH_HOME), or use --init random")
    return torch.load(path, map_location="cpu", weights_only=True)


def adapt_first_conv(state_dict: dict, in_channels: int) -> dict:
    """Fit an RGB ``conv1.weight`` to ``in_channels`` = 3·k stacked sensors: the ImageNet filter
    for every RGB triplet, divided by k so that the activation scale matches the RGB network."""
    if in_channels == 3:
        return state_dict
    if in_channels % 3:
        raise ValueError(f"cannot map an RGB first conv to {in_channels} channels")
    repeat = in_channels // 3
    adapted = dict(state_dict)
    adapted["conv1.weight"] = state_dict["conv1.weight"].repeat(1, repeat, 1, 1) / repeat
    return adapted


def imagenet_backbone(in_channels: int = 3) -> nn.Module:
    net = build_backbone("resnet18", in_channels)
    state = {k: v for k, v in imagenet_state_dict().items() if not k.startswith("fc.")}
    net.load_state_dict(adapt_first_conv(state, in_channels), strict=True)
    return net


class ProjectionHead(nn.Module):
    """Linear → ReLU → Linear, L2-normalised output (the paper's 2-layer MLP, 512 → 128)."""

    def __init__(self, in_dim: int = FEATURE_DIM, out_dim: int = PROJECTION_DIM,
                 hidden_dim: int | None = None):
        super().__init__()
        hidden_dim = hidden_dim or in_dim
        self.net = nn.Sequential(nn.Linear(in_dim, hidden_dim), nn.ReLU(inplace=True),
                                 nn.Linear(hidden_dim, out_dim))

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return F.normalize(self.net(features), dim=-1)


class Tower(nn.Module):
    """One modality: a backbone and its two heads. The backbone runs once per call; both heads
    reuse its features."""

    def __init__(self, backbone: nn.Module, projection_dim: int = PROJECTION_DIM):
        super().__init__()
        self.backbone = backbone
        self.intra = ProjectionHead(backbone.out_dim, projection_dim)
        self.inter = ProjectionHead(backbone.out_dim, projection_dim)

    def forward(self, images: torch.Tensor, intra: bool = True, inter: bool = True):
        features = self.backbone(images)
        return (self.intra(features) if intra else None), (self.inter(features) if inter else None)


class Embeddings(NamedTuple):
    """L2-normalised projections of one batch: ``*_q`` online (query view), ``*_k`` momentum (key
    view, no gradient). Heads the objective does not use are None. (A NamedTuple: DDP and
    torch.compile handle its outputs natively.)"""

    vision_intra_q: torch.Tensor | None
    vision_inter_q: torch.Tensor | None
    tactile_intra_q: torch.Tensor | None
    tactile_inter_q: torch.Tensor | None
    vision_intra_k: torch.Tensor | None
    vision_inter_k: torch.Tensor | None
    tactile_intra_k: torch.Tensor | None
    tactile_inter_k: torch.Tensor | None


class MViTac(nn.Module):
    """Vision and tactile towers plus their momentum copies.

    ``objective`` decides which heads are computed: "intra" and "inter" leave the other pair of
    online heads frozen (no gradient, excluded from the optimiser) so that DDP sees no unused
    trainable parameter."""

    def __init__(self, vision_backbone: nn.Module, tactile_backbone: nn.Module,
                 objective: str = "mvitac", projection_dim: int = PROJECTION_DIM):
        super().__init__()
        if objective not in OBJECTIVES:
            raise ValueError(f"unknown objective {objective!r} (choose from {', '.join(OBJECTIVES)})")
        self.uses_intra = objective in ("mvitac", "intra")
        self.uses_inter = objective in ("mvitac", "inter")
        self.vision = Tower(vision_backbone, projection_dim)
        self.tactile = Tower(tactile_backbone, projection_dim)
        self.vision_momentum = copy.deepcopy(self.vision).requires_grad_(False)
        self.tactile_momentum = copy.deepcopy(self.tactile).requires_grad_(False)
        for tower in (self.vision, self.tactile):
            tower.intra.requires_grad_(self.uses_intra)
            tower.inter.requires_grad_(self.uses_inter)

    @property
    def momentum_pairs(self) -> list[tuple[nn.Module, nn.Module]]:
        """Every (online, momentum) pair: both backbones and all four heads."""
        pairs = []
        for online, momentum in ((self.vision, self.vision_momentum),
                                 (self.tactile, self.tactile_momentum)):
            pairs += [(online.backbone, momentum.backbone), (online.intra, momentum.intra),
                      (online.inter, momentum.inter)]
        return pairs

    def forward(self, vision_q: torch.Tensor, vision_k: torch.Tensor, tactile_q: torch.Tensor,
                tactile_k: torch.Tensor) -> Embeddings:
        heads = dict(intra=self.uses_intra, inter=self.uses_inter)
        v_intra_q, v_inter_q = self.vision(vision_q, **heads)
        t_intra_q, t_inter_q = self.tactile(tactile_q, **heads)
        with torch.no_grad():
            v_intra_k, v_inter_k = self.vision_momentum(vision_k, **heads)
            t_intra_k, t_inter_k = self.tactile_momentum(tactile_k, **heads)
        return Embeddings(v_intra_q, v_inter_q, t_intra_q, t_inter_q,
                          v_intra_k, v_inter_k, t_intra_k, t_inter_k)


def initial_backbone(init: str, arch: str, in_channels: int, modality: str) -> nn.Module:
    """A backbone for ``init`` = "random", "imagenet" or the path of an exported encoders.pt
    (``modality`` = "vision" or "tactile" picks which of its two backbones)."""
    if init == "random":
        return build_backbone(arch, in_channels)
    if init == "imagenet":
        if arch != "resnet18":
            raise InitError(f"--init imagenet needs the resnet18 backbone, not {arch!r}")
        return imagenet_backbone(in_channels)
    from .encoders import load_encoders  # encoders imports this module

    vision, tactile, meta = load_encoders(init)
    backbone = vision if modality == "vision" else tactile
    channels = meta[f"{modality}_channels"]
    if meta["arch"] != arch or channels != in_channels:
        raise InitError(f"{init}: its {modality} backbone is {meta['arch']} with {channels} "
                        f"channels, this run needs {arch} with {in_channels}")
    return backbone.train()  # load_encoders hands out eval-mode backbones (for probing)


def build_mvitac(arch: str, init: str, tactile_channels: int, objective: str,
                 projection_dim: int = PROJECTION_DIM) -> MViTac:
    return MViTac(initial_backbone(init, arch, 3, "vision"),
                  initial_backbone(init, arch, tactile_channels, "tactile"),
                  objective=objective, projection_dim=projection_dim)
