"""Images of one synthetic Calandra grasp: the Kinect view and the two GelSight fingers.

The generative rule (documented in docs/synthetic-calandra.md):

- every object has a fixed look derived from its name: a colour and a shape for the Kinect, a
  texture (stripes, checks or dots with a frequency and an orientation) for the GelSights;
- ``before``: the gripper is high, the object stands on the table, the gels show no contact;
- ``during``: the fingers close around the object; both gels show the object's texture inside a
  contact patch whose size, brightness and centring follow the grasp's quality (a good grasp: large,
  bright, centred; a poor one: small, faint, at the edge, slipping). The outcome depends on that
  quality, on the object's success rate and on chance: touch predicts it well, not perfectly;
- ``after``: a success shows the object lifted between the fingers and the contact still on the
  gels; a failure shows an empty gripper, the object left on the table, and no contact.

Colours are asymmetric in R and B (a warm table, a bluish gel A and a warm gel B), and gel A and gel
B differ in tint, marker grid and contact position, so an RGB/BGR swap and a left/right swap are
both visible in converted data.

Nuisances like those of real sessions: each file (a recording session) has its own room lighting
(gain and colour cast of the Kinect) and gel wear (a tint drift per finger); each grasp its camera
shift, pressing depth (contact size independent of the outcome) and noise level.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import cv2
import numpy as np

from ..shards.schema import CALANDRA_PHASES as PHASES

SMALL_KINECT = (40, 110)  # H, W (real: 293 x 807, same aspect)
SMALL_GELSIGHT = (48, 64)  # H, W (real: 960 x 1280, same aspect)
REAL_KINECT = (293, 807)
REAL_GELSIGHT = (960, 1280)

SHAPES = ("disc", "box", "triangle")
TEXTURES = ("stripes", "checks", "dots")
# Saturated colours whose red and blue differ by at least 100, so a channel swap is obvious.
PALETTE = ((220, 40, 30), (30, 60, 220), (240, 160, 20), (40, 170, 230), (230, 30, 100),
           (20, 190, 140), (250, 110, 80), (90, 40, 200))
TABLE_RGB = (160, 115, 70)
WALL_RGB = (190, 195, 210)
GRIPPER_RGB = (45, 45, 50)
GEL_TINT = {"A": (90, 120, 170), "B": (175, 130, 90)}  # left bluish, right warm
GEL_MARKERS = {"A": (5, 7), "B": (4, 9)}  # marker grid rows x columns, different per finger


@dataclass(frozen=True)
class ObjectLook:
    """What an object looks like, fixed by its name (independent of the seed)."""

    name: str
    color: tuple[int, int, int]
    shape: str
    size: float  # fraction of the Kinect image height
    texture: str
    frequency: float  # texture cycles across the gel width
    angle: float  # texture orientation, radians
    success_rate: float  # probability that a grasp of it succeeds


def object_look(name: str) -> ObjectLook:
    digest = hashlib.sha256(name.encode()).digest()
    return ObjectLook(
        name=name,
        color=PALETTE[digest[0] % len(PALETTE)],
        shape=SHAPES[digest[1] % len(SHAPES)],
        size=0.22 + 0.18 * digest[2] / 255,
        texture=TEXTURES[digest[3] % len(TEXTURES)],
        frequency=3.0 + 6.0 * digest[4] / 255,
        angle=np.pi * digest[5] / 255,
        success_rate=0.25 + 0.6 * digest[6] / 255,
    )


@dataclass(frozen=True)
class Session:
    """One recording session (file): lighting and gel wear. The defaults are nuisance-free."""

    light_gain: float = 1.0
    light_cast: tuple[float, float, float] = (1.0, 1.0, 1.0)
    gel_offset: dict | None = None  # finger -> RGB tint drift; None = none

    def gel_drift(self, finger: str) -> np.ndarray:
        return np.array((self.gel_offset or {}).get(finger, (0, 0, 0)), np.float32)


IDEAL_SESSION = Session()


def draw_session(rng: np.random.Generator) -> Session:
    return Session(light_gain=float(rng.uniform(0.7, 1.25)),
                   light_cast=tuple(float(c) for c in rng.uniform(0.85, 1.15, 3)),
                   gel_offset={f: tuple(float(c) for c in rng.normal(0, 12, 3)) for f in "AB"})


@dataclass(frozen=True)
class GraspDraw:
    """The random part of one grasp: quality, outcome, placement and nuisances."""

    success: bool
    object_x: float  # object centre, fraction of the Kinect width
    slip_side: int  # -1 or +1: where a poor contact slips to
    jitter: tuple[float, float]  # contact centre jitter, fraction of the gel size
    noise_seed: int
    quality: float = 1.0  # 0..1: how centred and firm the grasp is (what touch shows)
    depth: float = 1.0  # pressing depth: scales the contact size, independent of the outcome
    camera_shift: int = 0  # Kinect shift in pixels (camera pose)
    noise: float = 3.0  # pixel noise sigma
    session: Session = IDEAL_SESSION


def success_probability(quality: float, success_rate: float) -> float:
    """Outcome model: a steep function of the grasp's quality, shifted by the object's rate."""
    logit = 14.0 * (quality - 0.5) + np.log(success_rate / (1 - success_rate))
    return float(1 / (1 + np.exp(-logit)))


def draw_grasp(look: ObjectLook, rng: np.random.Generator, session: Session | None = None,
               kinect_width: int = SMALL_KINECT[1]) -> GraspDraw:
    """One grasp; ``session`` None = an ideal capture (no nuisance), whose contact shows the
    outcome without ambiguity (quality 1 or 0)."""
    success = bool(rng.random() < look.success_rate)
    object_x = float(rng.uniform(0.3, 0.7))
    slip_side = int(rng.choice([-1, 1]))
    jitter = (float(rng.uniform(-0.05, 0.05)), float(rng.uniform(-0.05, 0.05)))
    noise_seed = int(rng.integers(2**31))
    if session is None:
        return GraspDraw(success, object_x, slip_side, jitter, noise_seed,
                         quality=1.0 if success else 0.0)
    quality = float(rng.random())
    return GraspDraw(
        success=bool(rng.random() < success_probability(quality, look.success_rate)),
        object_x=object_x, slip_side=slip_side, jitter=jitter, noise_seed=noise_seed,
        quality=quality, depth=float(rng.uniform(0.8, 1.2)),
        camera_shift=int(round(rng.uniform(-0.04, 0.04) * kinect_width)),
        noise=float(rng.uniform(2.0, 5.0)), session=session)


def _noise(shape, seed: int, amplitude: float = 3.0) -> np.ndarray:
    return np.random.default_rng(seed).normal(0, amplitude, shape).astype(np.float32)


def _shape(image: np.ndarray, look: ObjectLook, cx: int, cy: int, r: int) -> None:
    if look.shape == "disc":
        cv2.circle(image, (cx, cy), r, look.color, -1)
    elif look.shape == "box":
        cv2.rectangle(image, (cx - r, cy - r), (cx + r, cy + r), look.color, -1)
    else:
        pts = np.array([[cx, cy - r], [cx - r, cy + r], [cx + r, cy + r]], np.int32)
        cv2.fillPoly(image, [pts], look.color)


def kinect_image(look: ObjectLook, grasp: GraspDraw, phase: str, size: tuple[int, int]) -> np.ndarray:
    """H×W×3 uint8 RGB view of the scene in one phase."""
    h, w = size
    image = np.empty((h, w, 3), np.uint8)
    table_y = int(0.6 * h)
    image[:table_y] = WALL_RGB
    image[table_y:] = TABLE_RGB
    r = max(int(look.size * h / 2), 2)
    cx = int(grasp.object_x * w)
    lifted = phase == "after" and grasp.success
    on_table_y = int(0.78 * h) - r // 2
    object_y = int(0.3 * h) if lifted else on_table_y
    if phase == "after" and not grasp.success:
        cx += int(0.06 * w * grasp.slip_side)  # knocked aside by the failed grasp
    _shape(image, look, cx, object_y, r)
    # gripper: an arm from the top, a crossbar above the object and a finger on each side of it
    gripping = phase == "during" or lifted
    finger_w = max(w // 80, 1)
    gx = int(grasp.object_x * w)
    bar_y = object_y - r - 2 * finger_w if gripping else int(0.22 * h)
    finger_bottom = object_y + r // 2 if gripping else bar_y + r
    half_gap = r + finger_w + 1 if gripping else r + 2 * finger_w + max(r // 2, 2)
    cv2.rectangle(image, (gx - finger_w, 0), (gx + finger_w, bar_y), GRIPPER_RGB, -1)
    cv2.rectangle(image, (gx - half_gap - finger_w, bar_y - finger_w),
                  (gx + half_gap + finger_w, bar_y + finger_w), GRIPPER_RGB, -1)
    for side in (-1, 1):
        x = gx + side * half_gap
        cv2.rectangle(image, (x - finger_w, bar_y), (x + finger_w, finger_bottom), GRIPPER_RGB, -1)
    if grasp.camera_shift:
        image = np.roll(image, grasp.camera_shift, axis=1)
    lit = image.astype(np.float32) * (np.array(grasp.session.light_cast, np.float32)
                                      * grasp.session.light_gain)
    noisy = lit + _noise(image.shape, grasp.noise_seed + PHASES.index(phase), grasp.noise)
    return np.clip(noisy, 0, 255).astype(np.uint8)


def _texture(look: ObjectLook, xx: np.ndarray, yy: np.ndarray) -> np.ndarray:
    """Object texture in [0, 1] on normalised gel coordinates."""
    u = np.cos(look.angle) * xx + np.sin(look.angle) * yy
    v = -np.sin(look.angle) * xx + np.cos(look.angle) * yy
    f = 2 * np.pi * look.frequency
    if look.texture == "stripes":
        return 0.5 + 0.5 * np.sin(f * u)
    if look.texture == "checks":
        return (np.sign(np.sin(f * u) * np.sin(f * v)) + 1) / 2
    return ((np.sin(f * u) * np.sin(f * v)) > 0.6).astype(np.float32)


def gelsight_image(look: ObjectLook, grasp: GraspDraw, phase: str, finger: str,
                   size: tuple[int, int]) -> np.ndarray:
    """H×W×3 uint8 RGB image of gel ``finger`` ("A" left, "B" right) in one phase."""
    h, w = size
    yy, xx = np.meshgrid(np.linspace(0, 1, h, dtype=np.float32),
                         np.linspace(0, 1, w, dtype=np.float32) * (w / h), indexing="ij")
    tint = np.array(GEL_TINT[finger], np.float32) + grasp.session.gel_drift(finger)
    shade = 0.85 + 0.3 * (xx / xx.max() if finger == "A" else 1 - yy)  # light from different sides
    image = shade[..., None] * tint
    rows, cols = GEL_MARKERS[finger]
    for i in range(rows):
        for j in range(cols):
            c = (int((j + 0.5) * w / cols), int((i + 0.5) * h / rows))
            cv2.circle(image, c, max(min(h, w) // 60, 1), (25, 25, 25), -1)
    in_contact = phase == "during" or (phase == "after" and grasp.success)
    if in_contact:
        mirror = 1 if finger == "A" else -1  # the right finger sees the object mirrored
        q = grasp.quality
        radius = (0.16 + 0.18 * q) * grasp.depth
        pressure = (0.45 + 0.55 * q) * (0.8 if phase == "after" else 1.0)
        centre = (0.5 + grasp.jitter[0] + 0.32 * (1 - q) * grasp.slip_side * mirror,
                  0.5 + grasp.jitter[1])
        if finger == "B":
            radius *= 0.85
        cx, cy = centre[0] * (w / h), centre[1]
        dist = np.sqrt((xx - cx) ** 2 + (yy - cy) ** 2)
        patch = np.clip(1 - dist / radius, 0, 1) ** 0.5
        texture = _texture(look, mirror * xx, yy)
        lift = (patch * pressure * (0.4 + 0.6 * texture))[..., None]
        image = image * (1 - lift) + lift * np.array([235, 225, 215], np.float32)
    noisy = image + _noise(image.shape, grasp.noise_seed + 10 * PHASES.index(phase)
                           + (1 if finger == "A" else 2), grasp.noise)
    return np.clip(noisy, 0, 255).astype(np.uint8)
