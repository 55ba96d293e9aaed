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

import math

import numpy as np
import PIL.Image
import torch
from torch import nn
from torchvision.ops import roi_align
from torchvision.transforms import v2
from torchvision.transforms.v2 import functional as F

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
CROP_SCALE = (0.2, 1.0)
CROP_RATIO = (3 / 4, 4 / 3)  # RandomResizedCrop's default aspect-ratio range
LUMA = (0.2989, 0.587, 0.114)  # the weights of torchvision's rgb_to_grayscale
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
    return v2.Compose([resize_transform(image_size),
                       *random_view_transform(image_size, grayscale_p).transforms])


def random_view_transform(image_size: int = 224, grayscale_p: float = GRAYSCALE_P) -> v2.Compose:
    """The random part of ``train_transform``, for an image already through ``resize_transform``:
    two views of one image then share its (deterministic) resize and give the same result."""
    return v2.Compose([
        v2.RandomResizedCrop(image_size, scale=CROP_SCALE, antialias=True),
        v2.RandomHorizontalFlip(p=0.5),
        SensorGrayscale(grayscale_p),
        v2.ToDtype(torch.float32, scale=True),
        NormalizeSensors(),
    ])


def test_transform(image_size: int = 224) -> v2.Compose:
    """The deterministic evaluation transform: resize to a square 256 (scaled, as in training) →
    center crop ``image_size`` → ImageNet normalisation. Works for 3- and 6-channel images."""
    return v2.Compose([
        resize_transform(image_size),
        v2.CenterCrop(image_size),
        v2.ToDtype(torch.float32, scale=True),
        NormalizeSensors(),
    ])


test_transform.__test__ = False  # a transform, not a test: keeps pytest from collecting it on import


# --- the same views, batched on the accelerator -------------------------------------------------
#
# With ``--augment-on device`` the DataLoader workers only decode and resize (deterministic), and
# the random part runs here on whole batches: crop boxes drawn like RandomResizedCrop's, cropped
# and resized in one ``roi_align`` call (bilinear, with adaptive area sampling when shrinking),
# then flip, per-sensor grayscale and normalisation as tensor ops.


class SquareResize(nn.Module):
    """H×W×C uint8 (NumPy array or PIL image) or C×H×W tensor → C×S×S uint8 tensor: the pixels of
    ``v2.Compose([v2.ToImage(), v2.Resize((S, S), antialias=True)])``, at a third of its cost.

    ToImage copies an H×W×C array into C×H×W order and torch then resizes that planar copy; viewed
    as C×H×W without the copy, the array is channels-last, which torch's uint8 antialiased kernel
    reads directly (same arithmetic, same result). The output keeps that memory layout."""

    def __init__(self, side: int):
        super().__init__()
        self.side = side

    def forward(self, image) -> torch.Tensor:
        if isinstance(image, PIL.Image.Image):
            image = np.array(image)  # a writable copy: torch.from_numpy needs one
        if isinstance(image, np.ndarray):
            image = torch.from_numpy(image[..., None] if image.ndim == 2 else image).permute(2, 0, 1)
        image = image.as_subclass(torch.Tensor)
        return F.resize(image, [self.side, self.side], antialias=True)


def resize_transform(image_size: int) -> SquareResize:
    """The deterministic first step of the training view, run in the workers: H×W×C uint8 →
    C×S×S uint8 with S = ``resize_size(image_size)``."""
    return SquareResize(resize_size(image_size))


def sample_crop_boxes(n: int, side: int, generator: torch.Generator, scale=CROP_SCALE,
                      ratio=CROP_RATIO, tries: int = 10) -> torch.Tensor:
    """``n`` boxes (x0, y0, x1, y1) in pixels of a ``side``×``side`` image, drawn as
    RandomResizedCrop draws them: area fraction uniform in ``scale``, log aspect ratio uniform in
    ``ratio``, first of ``tries`` draws that fits, else the whole image."""
    device = generator.device
    area = side * side * torch.empty(n, tries, device=device).uniform_(*scale, generator=generator)
    log_ratio = torch.empty(n, tries, device=device).uniform_(
        math.log(ratio[0]), math.log(ratio[1]), generator=generator)
    aspect = torch.exp(log_ratio)
    w = torch.sqrt(area * aspect).round()
    h = torch.sqrt(area / aspect).round()
    fits = (w > 0) & (w <= side) & (h > 0) & (h <= side)
    first = torch.argmax(fits.int(), dim=1)  # index of the first fitting draw (0 if none)
    rows = torch.arange(n, device=device)
    w, h, found = w[rows, first], h[rows, first], fits[rows, first]
    w = torch.where(found, w, torch.full_like(w, side))
    h = torch.where(found, h, torch.full_like(h, side))
    x0 = torch.floor(torch.rand(n, device=device, generator=generator) * (side - w + 1))
    y0 = torch.floor(torch.rand(n, device=device, generator=generator) * (side - h + 1))
    return torch.stack([x0, y0, x0 + w, y0 + h], dim=1)


class BatchViews:
    """Random training views of a batch of resized uint8 images (B×C×S×S, C = 3·sensors), on
    their device: crop + resize to ``image_size``, flip p=0.5, per-sensor grayscale p=
    ``grayscale_p``, ImageNet normalisation. All randomness comes from ``generator``."""

    def __init__(self, image_size: int, grayscale_p: float = GRAYSCALE_P, scale=CROP_SCALE):
        self.image_size, self.grayscale_p, self.scale = image_size, grayscale_p, scale

    def __call__(self, images: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        n, channels, side, _ = images.shape
        _check_channels(channels)
        x = images.float().div_(255)
        boxes = sample_crop_boxes(n, side, generator, scale=self.scale)
        indexed = torch.cat([torch.arange(n, device=x.device, dtype=x.dtype)[:, None], boxes], 1)
        x = roi_align(x, indexed, output_size=self.image_size, aligned=True, sampling_ratio=-1)
        flip = torch.rand(n, device=x.device, generator=generator) < 0.5
        x = torch.where(flip[:, None, None, None], x.flip(-1), x)
        gray = torch.rand(n, device=x.device, generator=generator) < self.grayscale_p
        if self.grayscale_p > 0:
            sensors = x.view(n, channels // 3, 3, self.image_size, self.image_size)
            luma = (sensors * x.new_tensor(LUMA).view(1, 1, 3, 1, 1)).sum(2, keepdim=True)
            x = torch.where(gray[:, None, None, None], luma.expand_as(sensors).reshape_as(x), x)
        repeat = channels // 3
        mean = x.new_tensor(IMAGENET_MEAN * repeat).view(1, channels, 1, 1)
        std = x.new_tensor(IMAGENET_STD * repeat).view(1, channels, 1, 1)
        return (x - mean) / std
