"""Tiny hand-made datasets for the shard-library and engine tests (no converter involved)."""

from __future__ import annotations

import cv2
import numpy as np

from mvitac.shards import make_sample, schema


def jpeg(value: int, size: int = 16) -> bytes:
    """A small JPEG whose pixels encode ``value`` (a vertical ramp offset by it)."""
    ramp = (np.arange(size)[:, None] * 8 + value) % 256
    image = np.repeat(ramp[:, :, None], size, axis=1).repeat(3, axis=2).astype(np.uint8)
    return cv2.imencode(".jpg", image)[1].tobytes()


def video_samples(video: str, frames: int, material: int):
    """Samples of one fake TAG video: vision + tactile JPEGs and a json with labels."""
    for f in range(frames):
        yield make_sample(
            schema.tag_key(video, f),
            {schema.VISION: jpeg(f), schema.TACTILE: jpeg(f + 100)},
            {"dataset": "tag", "episode": video, "video_id": video, "frame": f,
             "material": material, "hard_soft": int(material in schema.TAG_SOFT_MATERIALS)},
        )


def convert_video(payload, skips, tick):
    """Engine convert function: payload = (video id, frames, material, bad_frames)."""
    video, frames, material, bad = payload
    for sample in video_samples(video, frames, material):
        frame = int(sample.key.rsplit("-", 1)[1])
        if frame in bad:
            skips.add("frame past end of video", f"{video}/{frame:010d}.jpg")
        else:
            yield sample
        tick(1)
