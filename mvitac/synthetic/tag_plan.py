"""The scene plan of a synthetic Touch-and-Go set: videos, their touch segments and labels.

Pure data, no pixels: ``generate_tag`` renders it, and tests read it as the ground truth.
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass

import numpy as np

# Four hard and four soft materials, half of each rough: every label is balanced.
DEFAULT_MATERIALS = (0, 1, 3, 4, 7, 8, 11, 13)
ROUGH_MATERIALS = frozenset({0, 3, 8, 13, 5, 14, 15, 16, 17})  # concrete, wood, fabric, grass, ...
INCONCLUSIVE_EDGE = 2  # frames at each end of a touch that label.txt marks -1 (inconclusive)
MIN_FRAMES = 20


@dataclass(frozen=True)
class Segment:
    """One touch: the camera looks at ``material`` over ``[start, stop)``; the sensor touches it
    over ``[contact_start, contact_stop)``."""

    material: int
    rough: bool
    start: int
    stop: int
    contact_start: int
    contact_stop: int
    material_split: str  # "train" or "test" (the official material split is by touch)
    # Annotation mistakes: (frame, material label, rough label) of frames labelled wrongly.
    mislabelled: tuple[tuple[int, int, int], ...] = ()

    def labels(self, frame: int) -> tuple[int, int]:
        """(material, rough) as annotated for ``frame``: the truth, or the annotator's mistake."""
        for wrong_frame, material, rough in self.mislabelled:
            if wrong_frame == frame:
                return material, rough
        return self.material, int(self.rough)

    def labelled_frames(self) -> range:
        """Contact frames with a conclusive label (the ends are inconclusive, -1)."""
        return range(self.contact_start + INCONCLUSIVE_EDGE, self.contact_stop - INCONCLUSIVE_EDGE)

    def pressure(self, frame: int) -> float:
        """0 outside contact; a smooth press-and-release inside."""
        if not self.contact_start <= frame < self.contact_stop:
            return 0.0
        span = self.contact_stop - self.contact_start
        return math.sin(math.pi * (frame - self.contact_start + 0.5) / span)


@dataclass(frozen=True)
class VideoPlan:
    video_id: str
    vision_frames: int
    tactile_frames: int
    segments: tuple[Segment, ...]
    rough_split: str | None  # "train"/"test" when the video is in the rough split, else None

    def segment_at(self, frame: int) -> Segment | None:
        return next((seg for seg in self.segments if seg.start <= frame < seg.stop), None)


def video_ids(count: int, rng: np.random.Generator) -> list[str]:
    """Distinct, sorted ``YYYYMMDD_HHMMSS`` ids in May-June 2022, like the real capture times."""
    ids, t = [], dt.datetime(2022, 5, 10, 9, 0, 0)
    for _ in range(count):
        t += dt.timedelta(hours=int(rng.integers(3, 40)), seconds=int(rng.integers(0, 3600)))
        ids.append(t.strftime("%Y%m%d_%H%M%S"))
    return ids


def plan_videos(videos: int, frames: int, *, seed: int = 0, segments: int = 3,
                materials: tuple[int, ...] = DEFAULT_MATERIALS,
                rough_test_fraction: float = 0.25,
                material_test_fraction: float = 0.25,
                label_noise: float = 0.0) -> list[VideoPlan]:
    """Plan ``videos`` videos of about ``frames`` frames each.

    Materials are dealt to the touch segments from a seeded permutation, cycling, so every class
    appears in several videos (small sets use the first ``slots // 2`` materials only). The
    official-style material split assigns whole touches (not videos) to test, per class; the
    rough split takes every other video (all of them below 4 videos) and assigns whole videos,
    at least one to each side.
    One video in three has fewer tactile than vision frames, one in three the reverse.
    ``label_noise``: the probability that a labelled frame's material (another class of the pool)
    or its rough flag (flipped), each drawn on its own, is annotated wrongly."""
    if videos < 2:
        raise ValueError("need at least 2 videos")
    if frames < MIN_FRAMES * segments:
        raise ValueError(f"need at least {MIN_FRAMES * segments} frames for {segments} touches")
    rng = np.random.default_rng(seed)
    ids = video_ids(videos, rng)
    slots = videos * segments
    # Every class needs two touches or more to appear in both material lists: small sets use
    # fewer classes.
    materials = tuple(materials[:max(2, min(len(materials), slots // 2))])
    rounds = -(-slots // len(materials))  # enough shuffled decks of materials for every slot
    deal = [materials[i] for i in
            np.concatenate([rng.permutation(len(materials)) for _ in range(rounds)])]
    test_slots = _test_touches(deal[:slots], material_test_fraction, rng)
    rough_videos = list(range(0, videos, 2)) if videos >= 4 else list(range(videos))
    n_test = min(len(rough_videos) - 1, max(1, round(rough_test_fraction * len(rough_videos))))
    rough_test = set(rng.choice(rough_videos, n_test, replace=False).tolist())
    annotator = np.random.default_rng([seed, 6])  # its own stream: the plan ignores label_noise
    plans = []
    for v, video_id in enumerate(ids):
        drop = int(rng.integers(2, 8))
        vision = frames - (drop if v % 3 == 2 else 0)
        tactile = frames - (drop if v % 3 == 1 else 0)
        usable = min(vision, tactile)
        bounds = np.linspace(0, usable, segments + 1).round().astype(int)
        segs = []
        for s in range(segments):
            start, stop = int(bounds[s]), int(bounds[s + 1])
            span = stop - start
            material = int(deal[v * segments + s])
            contact_start, contact_stop = start + span // 5, stop - span // 5
            wrong = _mislabel(material, range(contact_start + INCONCLUSIVE_EDGE,
                                              contact_stop - INCONCLUSIVE_EDGE),
                              materials, label_noise, annotator)
            segs.append(Segment(
                material=material, rough=material in ROUGH_MATERIALS, start=start, stop=stop,
                contact_start=contact_start, contact_stop=contact_stop,
                material_split="test" if v * segments + s in test_slots else "train",
                mislabelled=wrong))
        rough_split = ("test" if v in rough_test else "train") if v in rough_videos else None
        plans.append(VideoPlan(video_id, vision, tactile, tuple(segs), rough_split))
    return plans


def _test_touches(deal: list[int], fraction: float, rng: np.random.Generator) -> set[int]:
    """Slots whose touch goes to the material test list: per class a ``fraction`` of its touches
    (at least one when the class has two or more), chosen at random."""
    test = set()
    for material in sorted(set(deal)):
        slots = [i for i, m in enumerate(deal) if m == material]
        if len(slots) >= 2:
            n = max(1, round(fraction * len(slots)))
            test.update(rng.choice(slots, n, replace=False).tolist())
    return test


def _mislabel(material: int, frames: range, pool: tuple[int, ...], noise: float,
              rng: np.random.Generator) -> tuple[tuple[int, int, int], ...]:
    """The frames of one touch that the annotator got wrong, with their wrong labels."""
    if noise <= 0:
        return ()
    rough = int(material in ROUGH_MATERIALS)
    others = [m for m in pool if m != material]
    wrong = []
    for frame in frames:
        bad_material, bad_rough = rng.random(2) < noise
        if bad_material or bad_rough:
            label = int(rng.choice(others)) if bad_material and others else material
            wrong.append((frame, label, 1 - rough if bad_rough else rough))
    return tuple(wrong)
