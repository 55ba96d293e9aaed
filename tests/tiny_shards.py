"""The one way the tests make tiny shards by hand: JPEG bytes from an RGB array, and tars of
given samples written with the shard library's own writer (no converter involved)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from mvitac.shards import TarWriter, schema
from mvitac.shards.tario import Sample


def jpeg(rgb: np.ndarray, quality: int = 95) -> bytes:
    """RGB uint8 array → JPEG bytes, as a converter stores an image (OpenCV, BGR inside)."""
    ok, data = cv2.imencode(".jpg", cv2.cvtColor(np.asarray(rgb, np.uint8), cv2.COLOR_RGB2BGR),
                            [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    return data.tobytes()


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
