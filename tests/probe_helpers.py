"""Tiny TAG- and Calandra-like shards and encoder files for the probe and report tests.

Images are 32 px; a sample's tactile colour encodes its class so that even random frozen encoders
give features a linear classifier can separate (the label is in the pixels, never in the key)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from mvitac.model.backbones import build_backbone
from mvitac.model.encoders import save_encoders
from mvitac.shards import make_sample, schema
from shard_helpers import jpeg, write_tars

SIZE = 32
MATERIALS = (0, 7, 3, 11)  # hard, soft, hard, soft


def gaussian_blobs(n_per_class, num_classes, dim=16, seed=0, *, spread, centre_scale):
    """Features of ``num_classes`` Gaussian clusters (centres ~ N(0, centre_scale), points
    ~ N(centre, spread)), ``n_per_class`` each, and their labels."""
    rng = np.random.default_rng(seed)
    centres = rng.normal(0, centre_scale, (num_classes, dim))
    y = np.repeat(np.arange(num_classes), n_per_class)
    x = centres[y] + rng.normal(0, spread, (len(y), dim))
    return x.astype(np.float32), y


def noisy_jpeg(rgb, seed: int, size: int = SIZE) -> bytes:
    """A flat colour with mild noise (so images of one class are not identical)."""
    rng = np.random.default_rng(seed)
    image = np.clip(np.asarray(rgb, float)[None, None, :] + rng.normal(0, 8, (size, size, 3)), 0, 255)
    return jpeg(image.astype(np.uint8))


def tactile_colour(material_index: int, soft: int, rough: int | None) -> tuple[int, int, int]:
    """Red encodes the material, green hard/soft, blue rough/smooth: every task is learnable."""
    return 30 + 60 * material_index, 200 if soft else 50, 200 if rough else 50


def write_shards(directory: Path, split: str, samples: list, per_shard: int = 8) -> list[str]:
    chunks = [samples[i:i + per_shard] for i in range(0, len(samples), per_shard)]
    return [str(p) for p in write_tars(directory, split, chunks)]


def tag_samples(videos: dict[str, tuple[int, int | None]], frames: int = 4) -> list:
    """``videos`` = {video id: (material, rough_smooth or None)}; hard_soft follows the rule."""
    out = []
    for v, (video, (material, rough)) in enumerate(sorted(videos.items())):
        soft = int(material in schema.TAG_SOFT_MATERIALS)
        for f in range(frames):
            seed = v * 1000 + f
            out.append(make_sample(
                schema.tag_key(video, f),
                {schema.TACTILE: noisy_jpeg(tactile_colour(MATERIALS.index(material), soft, rough), seed),
                 schema.VISION: noisy_jpeg((120, 120, 30 + 60 * MATERIALS.index(material)), seed + 500)},
                {"dataset": "tag", "episode": video, "video_id": video, "frame": f,
                 "material": material, "hard_soft": soft,
                 "rough_smooth": rough}))
    return out


def tag_split(root: Path, split: str, first_video: int, count: int, frames: int = 4,
              rough_null_every: int = 0) -> list[str]:
    """``count`` videos with materials cycling over {0 (hard), 7 (soft), 3, 11}; rough = material
    in {0, 3}; every ``rough_null_every``-th video has a null rough_smooth label."""
    videos = {}
    for i in range(first_video, first_video + count):
        material = MATERIALS[i % 4]
        rough = int(material in (0, 3))
        if rough_null_every and i % rough_null_every == 0:
            rough = None
        videos[f"20220101_{i:06d}"] = (material, rough)
    return write_shards(root / "tag" / "by_video", split, tag_samples(videos, frames))


def calandra_split(root: Path, split: str, objects: list[str], grasps: int = 4) -> list[str]:
    """Every grasp in three phases; success alternates; the left finger's colour shows it. Each
    split's grasps come from files of its own (keys never repeat across splits)."""
    out = []
    first_file = 0 if split == "train" else 100
    for o, obj in enumerate(objects):
        f = first_file + o
        for g in range(grasps):
            success = (o + g) % 2
            for phase in schema.CALANDRA_PHASES:
                seed = o * 1000 + g * 10 + schema.CALANDRA_PHASES.index(phase)
                out.append(make_sample(
                    schema.calandra_key(f"calandra_corl2017_{f:03d}", g, phase),
                    {schema.VISION: noisy_jpeg((90, 90, 90), seed),
                     schema.TACTILE_LEFT: noisy_jpeg((40 + 160 * success, 90, 90), seed + 1),
                     schema.TACTILE_RIGHT: noisy_jpeg((60, 60, 60), seed + 2)},
                    {"dataset": "calandra", "episode": obj, "object": obj, "success": success,
                     "file": f"calandra_corl2017_{f:03d}.h5", "index": g, "phase": phase}))
    return write_shards(root / "calandra" / "objects", split, out)


def save_random_encoders(path: Path, arch: str = "tiny", tactile_channels: int = 3, seed: int = 0,
                         objective: str = "mvitac", image_size: int | None = None) -> Path:
    torch.manual_seed(seed)
    vision, tactile = build_backbone(arch, 3), build_backbone(arch, tactile_channels)
    meta = {"arch": arch, "vision_channels": 3, "tactile_channels": tactile_channels,
            "objective": objective}
    if image_size is not None:
        meta["image_size"] = image_size
    return save_encoders(path, vision, tactile, meta)
