"""Backbones: building them (ResNet-18, or a tiny CNN for tests), ImageNet weights from the torch
cache and the first-conv adaptation for stacked sensors. The encoders file (``encoders.py``) and
the model (``model.py``) build on this module, which imports neither of them.
"""

from __future__ import annotations

import os

import torch
import torchvision
from torch import nn

from ..errors import InitError

FEATURE_DIM = 512  # ResNet-18's average-pooled features
BACKBONES = ("resnet18", "tiny")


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
