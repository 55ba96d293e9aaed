"""Pixels of the synthetic Touch-and-Go frames: what a camera and a GelSight sensor would see.

The generative rule (documented in ``docs/synthetic-tag.md``): a material is a grating with its own
orientation, spatial frequency and two-colour palette. The vision frame shows the material's grating
over the whole scene (the camera looks at the surface); the tactile frame shows a grey-green gel
whose contact blob carries the same grating. Softness widens and blurs the blob, roughness raises
the grating's contrast and adds grain. Camera drift, pressure changes and sensor noise make every
frame different. Patterns are large (a few cycles per frame) so they survive mp4 compression.
"""

from __future__ import annotations

import colorsys
import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from mvitac.shards.schema import TAG_SOFT_MATERIALS

GEL_RGB = np.array([118, 140, 124], dtype=np.float32)  # the grey-green of an untouched gel
RENDER_WIDTH = 160  # larger frames are drawn at this width and scaled up (the patterns are coarse)


@dataclass(frozen=True)
class Texture:
    """What a material looks like, in both modalities."""

    angle: float  # grating orientation, radians
    cycles: float  # grating cycles across the frame width
    colour_a: tuple[float, float, float]  # RGB, 0..255
    colour_b: tuple[float, float, float]


def material_texture(material: int, num_materials: int = 20) -> Texture:
    """The texture of material ``material``: orientation spread over half a turn, three spatial
    frequencies and a hue per class, so that any two classes differ in at least two of them."""
    angle = math.pi * (material * 7 % num_materials) / num_materials
    cycles = (2.5, 4.0, 6.0)[material % 3]
    hue = material / num_materials
    colour_a = tuple(255 * c for c in colorsys.hsv_to_rgb(hue, 0.75, 0.9))
    colour_b = tuple(255 * c for c in colorsys.hsv_to_rgb((hue + 0.5) % 1, 0.35, 0.35))
    return Texture(angle, cycles, colour_a, colour_b)


def is_soft(material: int) -> bool:
    return material in TAG_SOFT_MATERIALS


@functools.lru_cache(maxsize=4)
def _grid(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    return y, x


def _grating(width: int, height: int, texture: Texture, phase: float) -> np.ndarray:
    """A sinusoidal grating in [0, 1], HxW float32."""
    y, x = _grid(width, height)
    u = (x * math.cos(texture.angle) + y * math.sin(texture.angle)) / width
    return 0.5 + 0.5 * np.sin(2 * math.pi * texture.cycles * u + phase)


def _paint(wave: np.ndarray, texture: Texture) -> np.ndarray:
    a = np.array(texture.colour_a, dtype=np.float32)
    b = np.array(texture.colour_b, dtype=np.float32)
    return b + wave[..., None] * (a - b)


def render_size(width: int, height: int) -> tuple[int, int]:
    """Where the pattern is drawn: the frame size, or a smaller one with the same aspect ratio."""
    if width <= RENDER_WIDTH:
        return width, height
    return RENDER_WIDTH, max(1, round(height * RENDER_WIDTH / width))


def _finish(image: np.ndarray, size: tuple[int, int], rng: np.random.Generator,
            noise: float) -> np.ndarray:
    """Scale the drawn pattern to the frame size and add per-pixel sensor noise."""
    if image.shape[1::-1] != size:
        image = cv2.resize(image, size, interpolation=cv2.INTER_LINEAR)
    image = image + noise * rng.standard_normal(image.shape, dtype=np.float32)
    return np.clip(image, 0, 255).astype(np.uint8)


def vision_frame(width: int, height: int, material: int | None, *, rough: bool, t: float,
                 rng: np.random.Generator) -> np.ndarray:
    """RGB uint8 HxWx3 of the camera. ``material`` None = the camera is between surfaces (a neutral
    grey scene); ``t`` is time in the segment, which drifts the grating (camera motion)."""
    size, (w, h) = (width, height), render_size(width, height)
    if material is None:
        base = np.full((h, w, 3), 96.0, dtype=np.float32)
        return _finish(base + 20 * _grating(w, h, Texture(0.3, 1.5, (1, 1, 1), (0, 0, 0)),
                                            t)[..., None], size, rng, 6.0)
    texture = material_texture(material)
    wave = _grating(w, h, texture, phase=0.8 * t + rng.uniform(-0.3, 0.3))
    contrast = 1.0 if rough else 0.7
    image = _paint(0.5 + contrast * (wave - 0.5), texture)
    image *= rng.uniform(0.9, 1.1)  # exposure flicker
    return _finish(image, size, rng, 10.0 if rough else 5.0)


def tactile_frame(width: int, height: int, material: int | None, *, rough: bool, pressure: float,
                  rng: np.random.Generator) -> np.ndarray:
    """RGB uint8 HxWx3 of the GelSight. ``pressure`` in [0, 1] scales the contact blob; ``material``
    None or pressure 0 = no contact (the bare gel with its marker dots)."""
    size, (width, height) = (width, height), render_size(width, height)
    image = np.broadcast_to(GEL_RGB, (height, width, 3)).copy()
    _markers(image)
    if material is not None and pressure > 0:
        texture = material_texture(material)
        soft = is_soft(material)
        radius = min(width, height) * (0.42 if soft else 0.26) * (0.6 + 0.4 * pressure)
        blur = radius * (0.45 if soft else 0.12)
        cx = width / 2 + rng.uniform(-0.05, 0.05) * width
        cy = height / 2 + rng.uniform(-0.05, 0.05) * height
        y, x = _grid(width, height)
        distance = np.sqrt((x - cx) ** 2 + (y - cy) ** 2)
        mask = 1.0 / (1.0 + np.exp((distance - radius) / max(blur, 0.5)))  # soft-edged disc
        amplitude = 1.0 if rough else 0.6
        wave = _grating(width, height, texture, phase=rng.uniform(-0.3, 0.3))
        contact = _paint(0.5 + amplitude * (wave - 0.5), texture)
        if rough:  # grain: coarse random bumps, coarse enough to survive compression
            grain = rng.normal(0.0, 40.0, (max(1, height // 8), max(1, width // 8)))
            contact += cv2.resize(grain.astype(np.float32), (width, height),
                                  interpolation=cv2.INTER_NEAREST)[..., None]
        strength = (0.55 + 0.45 * pressure) * mask[..., None]
        image = image * (1 - strength) + contact * strength
    return _finish(image, size, rng, 4.0)


def _markers(image: np.ndarray) -> None:
    """The GelSight marker grid: dark dots every ~1/8 of the width."""
    h, w = image.shape[:2]
    step = max(4, w // 8)
    radius = max(1, w // 64)
    for cy in range(step // 2, h, step):
        for cx in range(step // 2, w, step):
            cv2.circle(image, (cx, cy), radius, (40.0, 40.0, 40.0), -1)
