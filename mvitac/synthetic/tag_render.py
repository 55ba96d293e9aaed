"""Pixels of the synthetic Touch-and-Go frames: what a camera and a GelSight sensor would see.

The generative rule (documented in ``docs/synthetic-tag.md``): a material is a structure (a layout
of gratings and a profile) that a mirror image or a change of scale leaves as it is; its scale is
drawn per touch. The camera sees the texture over the whole scene, painted in a two-colour palette
drawn per touch independently of the material, at a contrast fixed by the palette alone (the
pattern is standardised per frame), so that the image's colour statistics carry no label; what the
camera shares with touch is structure: layout, profile and (rough) grain. The GelSight sees no
colour, only the texture's relief inside a contact blob, lit by three coloured lights from
different sides (as a real GelSight). Softness widens and blurs the blob, roughness raises the
relief and adds grain.

Nuisances like those of real captures, independent between the two sensors so that only the
material links them: per video (``Session``) the room lighting (gain, colour cast, a light
gradient), the gel's wear (tint drift, missing markers, a worn patch) and each sensor's noise level;
per touch (``Pose``) the camera's angle and distance to the surface, the sensor's angle and where
it presses, the pressing depth and the surface's texture scale. Patterns are large (a few cycles
per frame) so they survive mp4 compression.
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
# GelSight-style lighting: each colour channel is lit from its own side (unit x, y directions).
GEL_LIGHTS = np.array([[1.0, 0.0], [-0.5, 0.87], [-0.5, -0.87]], dtype=np.float32)
RENDER_WIDTH = 160  # larger frames are drawn at this width and scaled up (the patterns are coarse)
MARKER_GRID = 8  # markers every 1/8 of the width
GEL_ZOOM = 2.0  # the gel sees the surface closer than the camera: twice the cycles per width


@dataclass(frozen=True)
class Texture:
    """What a material looks like, in both modalities: its structure, never its colour nor its
    scale. ``angles``: the orientations of its gratings (one: stripes; two: a weave), each
    symmetric under a mirror image; ``ridged``: thin raised lines instead of a smooth wave."""

    angles: tuple[float, ...]
    ridged: bool = False
    cycles: float = 3.5  # gratings' cycles across the frame width before the touch's scale


LAYOUTS = ((0.0,), (math.pi / 2,), (0.0, math.pi / 2), (math.pi / 4, 3 * math.pi / 4))
RIDGE_POWER = 6  # ridges: the wave raised to this power, narrow bright lines


@dataclass(frozen=True)
class Palette:
    """The two colours the camera sees a touch's texture in, drawn per touch independently of
    the material (RGB, 0..255): colour statistics tell nothing about the label."""

    colour_a: tuple[float, float, float] = (150.0, 150.0, 150.0)
    colour_b: tuple[float, float, float] = (70.0, 70.0, 70.0)


NEUTRAL_PALETTE = Palette()  # the ideal set: every touch in the same grey palette


@dataclass(frozen=True)
class Session:
    """One video's capture conditions (the defaults are an ideal, nuisance-free capture)."""

    light_gain: float = 1.0  # exposure of the camera
    light_cast: tuple[float, float, float] = (1.0, 1.0, 1.0)  # colour of the room light
    light_slope: tuple[float, float] = (0.0, 0.0)  # brightness gradient across the frame
    vision_noise: float = 5.0  # camera pixel noise, sigma in grey levels
    gel_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # tint drift of a worn gel
    missing_markers: frozenset = frozenset()  # marker indices worn off the gel
    wear: tuple[float, float, float] = (0.5, 0.5, 0.0)  # worn patch: centre x, y, strength
    tactile_noise: float = 4.0


@dataclass(frozen=True)
class Pose:
    """One touch's geometry (the defaults: frontal camera, centred press, full depth)."""

    camera_angle: float = 0.0  # radians added to the texture's orientation in the camera
    camera_zoom: float = 1.0  # >1: the camera is farther away, more cycles in view
    sensor_angle: float = 0.0  # radians added in the gel
    sensor_offset: tuple[float, float] = (0.0, 0.0)  # press point, fraction of the frame
    depth: float = 1.0  # pressing depth: scales the contact's size and strength
    scale: float = 1.0  # the touched surface's texture scale (cycles), seen by camera and sensor


IDEAL_SESSION, FRONTAL_POSE = Session(), Pose()


def draw_session(rng: np.random.Generator) -> Session:
    markers = MARKER_GRID * MARKER_GRID
    return Session(
        light_gain=float(rng.uniform(0.6, 1.3)),
        light_cast=tuple(float(c) for c in rng.uniform(0.75, 1.25, 3)),
        light_slope=tuple(float(s) for s in rng.uniform(-0.35, 0.35, 2)),
        vision_noise=float(rng.uniform(3.0, 12.0)),
        gel_offset=tuple(float(c) for c in rng.normal(0.0, 14.0, 3)),
        missing_markers=frozenset(rng.choice(markers, int(rng.integers(0, markers // 4)),
                                             replace=False).tolist()),
        wear=(float(rng.uniform(0.2, 0.8)), float(rng.uniform(0.2, 0.8)),
              float(rng.uniform(0.0, 0.6))),
        tactile_noise=float(rng.uniform(2.0, 9.0)),
    )


def draw_pose(rng: np.random.Generator) -> Pose:
    return Pose(camera_angle=float(rng.uniform(-0.35, 0.35)),
                camera_zoom=float(rng.uniform(0.8, 1.25)),
                sensor_angle=float(rng.uniform(-0.2, 0.2)),
                sensor_offset=tuple(float(o) for o in rng.uniform(-0.15, 0.15, 2)),
                depth=float(rng.uniform(0.5, 1.3)),
                scale=float(rng.uniform(0.7, 1.5)))


def draw_palette(rng: np.random.Generator) -> Palette:
    """A touch's two colours: any hue, saturation and brightness, whatever the material."""
    hue_a, hue_b = rng.uniform(0, 1, 2)
    colour_a = colorsys.hsv_to_rgb(hue_a, rng.uniform(0.2, 0.9), rng.uniform(0.45, 0.95))
    colour_b = colorsys.hsv_to_rgb(hue_b, rng.uniform(0.2, 0.9), rng.uniform(0.1, 0.6))
    return Palette(tuple(255 * c for c in colour_a), tuple(255 * c for c in colour_b))


# The default pool's eight materials get the eight structures (layout + 4 if ridged), so that
# each layout holds one hard and one soft material and the ridged ones are half hard, half soft,
# half rough: a structure's parts give no other label away. Other materials reuse them.
STRUCTURE_OF = {0: 4, 7: 0, 1: 5, 8: 1, 3: 2, 11: 6, 4: 3, 13: 7}


def material_texture(material: int) -> Texture:
    """The texture of material ``material``: a layout (vertical or horizontal stripes, a square or
    a diagonal weave) and a profile (smooth or ridged). Both survive a mirror image and a change of
    scale, as a real material's look does, so that a crop or a flip of the image keeps its class."""
    structure = STRUCTURE_OF.get(material, material % 8)
    return Texture(LAYOUTS[structure % 4], ridged=structure >= 4)


def is_soft(material: int) -> bool:
    return material in TAG_SOFT_MATERIALS


@functools.lru_cache(maxsize=4)
def _grid(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    return tuple(np.mgrid[0:height, 0:width].astype(np.float32))


def _phase(width: int, height: int, angle: float, cycles: float, phase: float) -> np.ndarray:
    y, x = _grid(width, height)
    u = (x * math.cos(angle) + y * math.sin(angle)) / width
    return 2 * math.pi * cycles * u + phase


def _grating(width: int, height: int, texture: Texture, phase: float, angle: float = 0.0,
             zoom: float = 1.0) -> np.ndarray:
    """The texture's height map in [0, 1], HxW float32: the mean of its gratings."""
    total = 0.0
    for k, own in enumerate(texture.angles):
        wave = 0.5 + 0.5 * np.sin(_phase(width, height, own + angle, texture.cycles * zoom,
                                         phase + 1.3 * k))
        total = total + (wave ** RIDGE_POWER if texture.ridged else wave)
    return total / len(texture.angles)


def _relief_shading(width: int, height: int, texture: Texture, phase: float, angle: float,
                    zoom: float) -> np.ndarray:
    """HxWx3: the height map's slope seen under the three coloured lights (GelSight
    photometric shading), scaled so that a smooth stripe's slope has amplitude 1."""
    height_map = _grating(width, height, texture, phase, angle, zoom)
    dy, dx = np.gradient(height_map.astype(np.float32))
    period = width / (texture.cycles * zoom)  # pixels per cycle
    scale = period / math.pi  # a 0.5 + 0.5 sin wave has slope amplitude pi / period
    if texture.ridged:
        scale /= 1.6  # ridges are steeper: keep their shading in the smooth one's range
    return scale * (dx[..., None] * GEL_LIGHTS[:, 0] + dy[..., None] * GEL_LIGHTS[:, 1])


def _paint(pattern: np.ndarray, palette: Palette) -> np.ndarray:
    """The pattern standardised (zero mean, unit std over the frame) and painted between the
    palette's colours: a pure grating spans exactly b..a, whatever its contrast or grain, so each
    channel's mean and std are the palette's alone."""
    a = np.array(palette.colour_a, dtype=np.float32)
    b = np.array(palette.colour_b, dtype=np.float32)
    standard = (pattern - pattern.mean()) / max(float(pattern.std()), 1e-6)
    return (a + b) / 2 + standard[..., None] * ((a - b) / (2 * math.sqrt(2)))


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


def _grain(width: int, height: int, rng: np.random.Generator, sigma: float) -> np.ndarray:
    """Coarse random bumps (8 px cells), coarse enough to survive compression."""
    grain = rng.normal(0.0, sigma, (max(1, height // 8), max(1, width // 8))).astype(np.float32)
    return cv2.resize(grain, (width, height), interpolation=cv2.INTER_NEAREST)


def _lighting(image: np.ndarray, session: Session) -> np.ndarray:
    h, w = image.shape[:2]
    y, x = _grid(w, h)
    ramp = 1 + session.light_slope[0] * (x / w - 0.5) + session.light_slope[1] * (y / h - 0.5)
    cast = np.array(session.light_cast, np.float32) * session.light_gain
    return image * ramp[..., None] * cast


def vision_frame(width: int, height: int, material: int | None, *, rough: bool, t: float,
                 rng: np.random.Generator, session: Session = IDEAL_SESSION,
                 pose: Pose = FRONTAL_POSE, palette: Palette = NEUTRAL_PALETTE) -> np.ndarray:
    """RGB uint8 HxWx3 of the camera. ``material`` None = the camera is between surfaces (a neutral
    grey scene); ``t`` is time in the segment, which drifts the texture (camera motion); the
    texture is painted in the touch's ``palette``."""
    size, (w, h) = (width, height), render_size(width, height)
    if material is None:
        base = np.full((h, w, 3), 96.0, dtype=np.float32)
        image = base + 20 * _grating(w, h, Texture((0.3,), cycles=1.5), t)[..., None]
        return _finish(_lighting(image, session), size, rng, session.vision_noise)
    texture = material_texture(material)
    wave = _grating(w, h, texture, phase=0.8 * t + rng.uniform(-0.3, 0.3),
                    angle=pose.camera_angle, zoom=pose.camera_zoom * pose.scale)
    pattern = wave - 0.5
    if rough:  # coarse grain on the texture; the standardisation in _paint keeps the contrast
        pattern = pattern + _grain(w, h, rng, 0.18)
    image = _paint(pattern, palette) * rng.uniform(0.9, 1.1)  # exposure flicker
    return _finish(_lighting(image, session), size, rng, session.vision_noise)


def _gel(width: int, height: int, session: Session) -> np.ndarray:
    """The untouched gel: tint (drifting with wear), its marker grid and a worn, duller patch."""
    image = np.broadcast_to(GEL_RGB + np.array(session.gel_offset, np.float32),
                            (height, width, 3)).copy()
    _markers(image, session.missing_markers)
    wx, wy, strength = session.wear
    if strength > 0:
        y, x = _grid(width, height)
        patch = np.exp(-(((x / width - wx) ** 2 + (y / height - wy) ** 2) / 0.03))
        image += (strength * 45.0 * patch)[..., None]
    return image


def tactile_frame(width: int, height: int, material: int | None, *, rough: bool, pressure: float,
                  rng: np.random.Generator, session: Session = IDEAL_SESSION,
                  pose: Pose = FRONTAL_POSE) -> np.ndarray:
    """RGB uint8 HxWx3 of the GelSight. ``pressure`` in [0, 1] scales the contact blob; ``material``
    None or pressure 0 = no contact (the bare gel with its marker dots)."""
    size, (width, height) = (width, height), render_size(width, height)
    image = _gel(width, height, session)
    if material is not None and pressure > 0:
        texture = material_texture(material)
        soft = is_soft(material)
        depth = pose.depth * (0.6 + 0.4 * pressure)
        radius = min(width, height) * (0.38 if soft else 0.27) * depth
        blur = radius * (0.4 if soft else 0.12)
        cx = width * (0.5 + pose.sensor_offset[0] + rng.uniform(-0.03, 0.03))
        cy = height * (0.5 + pose.sensor_offset[1] + rng.uniform(-0.03, 0.03))
        y, x = _grid(width, height)
        distance = np.sqrt((x - cx) ** 2 + (y - cy) ** 2)
        mask = 1.0 / (1.0 + np.exp((distance - radius) / max(blur, 0.5)))  # soft-edged disc
        # The gel sees relief, not colour: the texture as a height map, lit from three sides.
        amplitude = 1.0 if rough else 0.6
        shading = amplitude * _relief_shading(width, height, texture, rng.uniform(-0.3, 0.3),
                                              pose.sensor_angle, GEL_ZOOM * pose.scale)
        if rough:
            shading += _grain(width, height, rng, 0.5)[..., None]
        if soft:  # a soft surface yields: a shallow, smoothed imprint instead of crisp relief
            sigma = max(1.0, width / 40)
            shading = 0.7 * cv2.GaussianBlur(shading.astype(np.float32), (0, 0), sigma)
        contact = GEL_RGB * 1.25 * (1.0 + 0.55 * shading)
        strength = min(1.0, 0.55 + 0.45 * depth) * mask[..., None]
        image = image * (1 - strength) + contact * strength
    return _finish(image, size, rng, session.tactile_noise)


def _markers(image: np.ndarray, missing: frozenset = frozenset()) -> None:
    """The GelSight marker grid: dark dots every ~1/8 of the width, some worn off."""
    h, w = image.shape[:2]
    step = max(4, w // MARKER_GRID)
    radius = max(1, w // 64)
    index = 0
    for cy in range(step // 2, h, step):
        for cx in range(step // 2, w, step):
            if index not in missing:
                cv2.circle(image, (cx, cy), radius, (40.0, 40.0, 40.0), -1)
            index += 1
