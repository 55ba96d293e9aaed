"""Distances in frames between test frames and the training frames of their own video (TAG):
how far a test frame is from the nearest frame the classifier was trained on."""

from __future__ import annotations

import bisect
from typing import Iterable

import numpy as np


def frame_distances(test: Iterable[tuple[str, int]], train: Iterable[tuple[str, int]]) -> list[int]:
    """For each (video, frame) of ``test`` whose video has training frames, the distance in frames
    to the nearest of them (0: the frame itself is in train)."""
    by_video: dict[str, list[int]] = {}
    for video, frame in train:
        by_video.setdefault(video, []).append(frame)
    for frames in by_video.values():
        frames.sort()
    out = []
    for video, frame in test:
        frames = by_video.get(video)
        if not frames:
            continue
        i = bisect.bisect_left(frames, frame)
        out.append(min(abs(frame - frames[j]) for j in (i - 1, i) if 0 <= j < len(frames)))
    return out


def summary(distances: list[int], test_count: int) -> dict:
    """Summary statistics of ``frame_distances`` over ``test_count`` test frames."""
    d = np.asarray(distances, dtype=np.int64)
    out = {"test_frames": test_count, "in_videos_with_training_frames": len(d)}
    if len(d):
        out.update(min=int(d.min()), median=float(np.median(d)), mean=float(d.mean()),
                   max=int(d.max()),
                   **{f"within_{k}": int((d <= k).sum()) for k in (0, 1, 5, 30)})
    return out
