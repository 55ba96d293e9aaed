"""Tiny hand-made datasets for the shard-library and engine tests (no converter involved)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mvitac.shards import (
    FragmentStore,
    add_split,
    make_sample,
    new_manifest,
    pack_split,
    schema,
    write_card,
    write_manifest,
)
from tiny_shards import jpeg as tiny_jpeg


def shard_file(directory, stem: str) -> Path:
    """The one shard at place ``stem`` (``train-000000``) in ``directory``: format 2 names carry
    the shard's digest after it (``train-000000-<sha256[:12]>.tar``)."""
    found = [p for p in sorted(Path(directory).glob(f"{stem}-*.tar"))
             if schema.stem_of(p.name) == stem]
    assert len(found) == 1, (stem, found)
    return found[0]


def jpeg(value: int, size: int = 16) -> bytes:
    """A small JPEG whose pixels encode ``value`` (a vertical ramp offset by it)."""
    ramp = (np.arange(size)[:, None] * 8 + value) % 256
    image = np.repeat(ramp[:, :, None], size, axis=1).repeat(3, axis=2).astype(np.uint8)
    return tiny_jpeg(image)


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


VIDEOS = {"20220101_000000": 0, "20220102_000000": 7, "20220103_000000": 3}


def pack_dataset(dataset_dir, samples_by_video: dict, splits: dict, *, labels: dict, seed=0,
                 max_count=4, disjoint=None, card=False) -> dict:
    """The one tiny-dataset factory: stage each video's samples, pack the ``by_video`` splits
    ``{split: [video, ...]}``, write the manifest (and the dataset card)."""
    store = FragmentStore(dataset_dir)
    for video, samples in samples_by_video.items():
        store.write(video, samples)
    manifest = new_manifest("tag", options={}, sources=[], fields=["json", "tactile.jpg", "vision.jpg"],
                            labels=labels)
    for split, videos in splits.items():
        sel = [(v, k) for v in videos for k in store.keys(v)]
        shards = pack_split(store, sel, dataset_dir / "by_video", split, seed=seed,
                            max_count=max_count, max_bytes=1 << 30)
        add_split(manifest, "by_video", split, shards, list(videos), disjoint=disjoint)
    if card:
        write_card(dataset_dir, manifest)
    write_manifest(dataset_dir, manifest)
    return manifest


def build(dataset_dir, order=VIDEOS, max_count=4, seed=0, train=("20220101_000000", "20220102_000000")):
    """Three fake videos (staged in ``order``), a train/test split, a manifest."""
    return pack_dataset(dataset_dir, {v: video_samples(v, 6, VIDEOS[v]) for v in order},
                        {"train": train, "test": [v for v in VIDEOS if v not in train]},
                        labels={"hard_soft": list(schema.HARD_SOFT_NAMES)}, seed=seed,
                        max_count=max_count, disjoint=[["train", "test"]])
