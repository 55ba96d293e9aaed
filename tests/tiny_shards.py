"""The one way the tests make tiny shards by hand: JPEG bytes from an RGB array, and tars of
given samples written with the shard library's own writer (no converter involved)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import simplejpeg

from mvitac.shards import TarWriter, schema
from mvitac.shards.tario import Sample


def jpeg(rgb: np.ndarray, quality: int = 95) -> bytes:
    """RGB uint8 array → JPEG bytes, as a converter stores an image (libjpeg-turbo through
    simplejpeg, 4:2:0 chroma)."""
    return simplejpeg.encode_jpeg(np.ascontiguousarray(rgb, np.uint8), quality=quality,
                                  colorspace="RGB", colorsubsampling="420")


def write_tars(directory: Path, split: str, chunks: Sequence[Sequence[Sample]]) -> list[Path]:
    """One tar per chunk of samples: ``directory/<split>-000000.tar``, ``-000001``, ..."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for index, chunk in enumerate(chunks):
        path = directory / schema.shard_name(split, index)
        with TarWriter(path) as writer:
            for sample in chunk:
                writer.write(sample)
        paths.append(path)
    return paths
