"""Image transforms: the two random training views of the paper's appendix and the deterministic
test transform the probe uses.

Inputs are decoded shard images, H×W×C uint8 RGB (C = 3, or 6 for Calandra's stacked left/right
GelSight). Sizes follow the paper's 256 → 224 ratio, scaled to ``image_size`` so that CPU runs can
use small images (64 px → resize to 73).

Six-channel images are two RGB sensors side by side in the channel axis. Geometric transforms apply
to the stacked tensor, so both fingers get the same crop and flip; grayscale converts each sensor
on its own (never averaging one sensor into the other); normalisation repeats the ImageNet
mean/std per sensor.
"""

from __future__ import annotations

import torch
from torch import nn
from torchvision.transforms import v2
from torchvision.transforms.v2 import functional as F

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
CROP_SCALE = (0.2, 1.0)
GRAYSCALE_P = 0.2


def resize_size(image_size: int) -> int:
    """The pre-crop resize: 256 for 224 px crops, the same ratio for other sizes."""
    return round(image_size * 256 / 224)


def _check_channels(channels: int) -> None:
    if channels % 3:
        raise ValueError(f"images must have 3 or 6 channels (RGB per sensor), got {channels}")


class NormalizeSensors(nn.Module):
    """ImageNet normalisation for any number of stacked RGB sensors (the mean/std repeated)."""

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        channels = image.shape[-3]
        _check_channels(channels)
        repeat = channels // 3
        return F.normalize(image, list(IMAGENET_MEAN) * repeat, list(IMAGENET_STD) * repeat)


class SensorGrayscale(nn.Module):
    """With probability ``p``, turn every RGB sensor of the image gray (one draw for all sensors),
    keeping the channel count."""

    def __init__(self, p: float):
        super().__init__()
        self.p = p

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        if self.p <= 0 or torch.rand(()) >= self.p:
            return image
        _check_channels(image.shape[-3])
        sensors = image.split(3, dim=-3)
        return torch.cat([F.rgb_to_grayscale(s, num_output_channels=3) for s in sensors], dim=-3)


def train_transform(image_size: int = 224, grayscale_p: float = GRAYSCALE_P) -> v2.Compose:
    """One random view: resize to a square 256 (scaled) → RandomResizedCrop (scale 0.2–1) →
    horizontal flip p=0.5 → grayscale p=``grayscale_p`` (0 for grasp data) → ImageNet
    normalisation. Randomness comes from torch's global RNG."""
    side = resize_size(image_size)
    return v2.Compose([
        v2.ToImage(),
        v2.Resize((side, side), antialias=True),
        v2.RandomResizedCrop(image_size, scale=CROP_SCALE, antialias=True),
        v2.RandomHorizontalFlip(p=0.5),
        SensorGrayscale(grayscale_p),
        v2.ToDtype(torch.float32, scale=True),
        NormalizeSensors(),
    ])


def test_transform(image_size: int = 224) -> v2.Compose:
    """The deterministic evaluation transform: resize to a square 256 (scaled, as in training) →
    center crop ``image_size`` → ImageNet normalisation. Works for 3- and 6-channel images."""
    side = resize_size(image_size)
    return v2.Compose([
        v2.ToImage(),
        v2.Resize((side, side), antialias=True),
        v2.CenterCrop(image_size),
        v2.ToDtype(torch.float32, scale=True),
        NormalizeSensors(),
    ])


test_transform.__test__ = False  # a transform, not a test: keeps pytest from collecting it on import
