"""The leakage-free Touch-and-Go split: whole videos go to train or test.

One rule, used twice: ``splits/tag/make_by_video.py`` applies it to the official lists to make the
published ``splits/tag/by_video.json``, and the converter applies it to the given split files when
their videos are not in the published file (synthetic data, other captures).

The rule is ``RULE`` below (deterministic: no randomness beyond a seeded hash).
"""

from __future__ import annotations

import hashlib
from collections import Counter
from dataclasses import dataclass, field
from typing import Iterable, Mapping

from .labels import SplitLine

TEST_FRACTION = 0.25
SEED = 0
SIDES = ("train", "test")
RULE = """\
1. Order the videos by ``sha256(f"{seed}:{video_id}")``.
2. Stratify: for each material class seen in two or more videos, rarest class first (fewest
   videos, then lowest id), if no video of that class is on the test side yet, put the first
   unassigned video (in hash order) that shows it into test; then likewise for train.
3. Fill: walk the remaining videos in hash order; a video goes to test while the test side holds
   less than ``test_fraction`` of all labelled frames (counting the video at half its size), else
   to train.
4. Check that every class seen in two or more videos is on both sides; fail loudly otherwise.
"""


@dataclass
class VideoProfile:
    frames: set[str] = field(default_factory=set)  # distinct frames named by any list
    classes: Counter = field(default_factory=Counter)  # material class -> frames


def profile_videos(material_lines: Iterable[SplitLine],
                   other_lines: Iterable[SplitLine] = ()) -> dict[str, VideoProfile]:
    """Per video: the distinct frames any list names, and its material classes with frame counts."""
    profiles: dict[str, VideoProfile] = {}
    for line in material_lines:
        p = profiles.setdefault(line.video_id, VideoProfile())
        if line.frame_ref not in p.frames:
            p.classes[line.label] += 1
        p.frames.add(line.frame_ref)
    for line in other_lines:
        profiles.setdefault(line.video_id, VideoProfile()).frames.add(line.frame_ref)
    return profiles


def _hash_order(videos: Iterable[str], seed: int) -> list[str]:
    return sorted(videos, key=lambda v: (hashlib.sha256(f"{seed}:{v}".encode()).hexdigest(), v))


def assign_videos(profiles: Mapping[str, VideoProfile], *, test_fraction: float = TEST_FRACTION,
                  seed: int = SEED) -> dict[str, str]:
    """``{video_id: "train" | "test"}`` by ``RULE``."""
    order = _hash_order(profiles, seed)
    videos_of: dict[int, list[str]] = {}
    for video in order:
        for cls in sorted(profiles[video].classes):
            videos_of.setdefault(cls, []).append(video)
    shared = sorted((c for c, v in videos_of.items() if len(v) >= 2),
                    key=lambda c: (len(videos_of[c]), c))
    side: dict[str, str] = {}
    for cls in shared:
        for wanted in ("test", "train"):
            if not any(side.get(v) == wanted for v in videos_of[cls]):
                free = [v for v in videos_of[cls] if v not in side]
                if free:
                    side[free[0]] = wanted
    total = sum(len(p.frames) for p in profiles.values())
    test_frames = sum(len(profiles[v].frames) for v, s in side.items() if s == "test")
    for video in order:
        if video in side:
            continue
        size = len(profiles[video].frames)
        if test_frames + size / 2 <= test_fraction * total:
            side[video], test_frames = "test", test_frames + size
        else:
            side[video] = "train"
    missing = unstratified_classes(profiles, side)
    if missing:
        raise ValueError(f"no by-video split puts classes {missing} on both sides with this rule")
    return {v: side[v] for v in sorted(side)}


def unstratified_classes(profiles: Mapping[str, VideoProfile],
                         side: Mapping[str, str]) -> list[int]:
    """Classes seen in two or more videos that are missing from train or from test."""
    seen: dict[int, set[str]] = {}
    videos: Counter = Counter()
    for video, p in profiles.items():
        for cls in p.classes:
            seen.setdefault(cls, set()).add(side[video])
            videos[cls] += 1
    return sorted(c for c, s in seen.items() if videos[c] >= 2 and s != set(SIDES))


def per_class_counts(profiles: Mapping[str, VideoProfile], side: Mapping[str, str],
                     names: list[str] | None = None) -> dict[str, dict]:
    """``{class: {name, train_videos, test_videos, train_frames, test_frames}}``."""
    table: dict[int, dict] = {}
    for video, p in profiles.items():
        for cls, frames in p.classes.items():
            row = table.setdefault(cls, {"train_videos": 0, "test_videos": 0,
                                         "train_frames": 0, "test_frames": 0})
            row[f"{side[video]}_videos"] += 1
            row[f"{side[video]}_frames"] += frames
    return {str(cls): {"name": names[cls] if names and 0 <= cls < len(names) else None, **table[cls]}
            for cls in sorted(table)}


def split_document(profiles: Mapping[str, VideoProfile], side: Mapping[str, str], *,
                   names: list[str] | None, made_from: dict, seed: int = SEED,
                   test_fraction: float = TEST_FRACTION) -> dict:
    """The json content of a by-video split file (``splits/tag/by_video.json``)."""
    totals = {s: {"videos": sum(1 for v in side.values() if v == s),
                  "frames": sum(len(profiles[v].frames) for v, x in side.items() if x == s)}
              for s in SIDES}
    return {
        "name": "tag/by_video",
        "version": 1,
        "rule": " ".join(RULE.split()),
        "seed": seed,
        "test_fraction": test_fraction,
        "made_from": made_from,
        "totals": totals,
        "per_class": per_class_counts(profiles, side, names),
        "videos": dict(sorted(side.items())),
    }
