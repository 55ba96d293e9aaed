"""Small synthetic shards and configs for the trainer tests (written directly with the shard
library, independent of the converters)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from mvitac.shards import make_sample, schema
from mvitac.train import DataConfig, ModelConfig, RunConfig, TrainConfig
from shard_helpers import jpeg, write_tars


def pattern(rng: np.random.Generator, size: int) -> np.ndarray:
    """A smooth random colour pattern (compresses well, survives JPEG)."""
    coarse = rng.integers(0, 256, (4, 4, 3), dtype=np.uint8)
    return cv2.resize(coarse, (size, size), interpolation=cv2.INTER_LINEAR)


def write_shards(directory: Path, dataset: str, samples: int = 24, shards: int = 3,
                 size: int = 40, seed: int = 0) -> list[Path]:
    """``samples`` samples dealt round robin over ``shards`` tars: TAG-like (vision + tactile)
    for dataset "tag", Calandra-like (vision + left + right) for "calandra"."""
    rng = np.random.default_rng(seed)
    made = []
    for i in range(samples):
        vision = pattern(rng, size)
        if dataset == "tag":
            key = schema.tag_key(f"20220601_1820{i % 4:02d}", i)
            images = {schema.VISION: jpeg(vision), schema.TACTILE: jpeg(255 - vision)}
            meta = {"dataset": "tag", "episode": key[:15], "material": i % 20}
        else:
            key = schema.calandra_key("calandra_corl2017_000", i, "during")
            images = {schema.VISION: jpeg(vision), schema.TACTILE_LEFT: jpeg(255 - vision),
                      schema.TACTILE_RIGHT: jpeg(pattern(rng, size))}
            meta = {"dataset": "calandra", "episode": f"object_{i % 3}", "is_gripping": i % 2}
        made.append(make_sample(key, images, meta))
    return write_tars(directory, "train", [made[k::shards] for k in range(shards)])


def tiny_config(out: Path, shards, *, steps: int = 3, batch_size: int = 4, **run) -> TrainConfig:
    """A seconds-long CPU configuration: the tiny CNN, 32 px crops, no workers."""
    return TrainConfig(
        data=DataConfig(shards=[str(s) for s in shards], image_size=32, batch_size=batch_size,
                        shuffle_buffer=8, workers=0),
        model=ModelConfig(backbone="tiny", init="random", projection_dim=16),
        run=RunConfig(out=str(out), steps=steps, checkpoint_every=run.pop("checkpoint_every", 100),
                      log_every=1, progress=False, device="cpu", **run),
    )
