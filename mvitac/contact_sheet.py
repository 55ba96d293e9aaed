"""A contact sheet: N samples of a split as one PNG, vision and tactile side by side, labelled."""

from __future__ import annotations

import itertools
from pathlib import Path

import cv2
import numpy as np

from .shards import schema
from .shards.manifest import shard_paths
from .shards.reader import decode_sample
from .shards.tario import iter_tar_samples

TILE_HEIGHT = 128
TEXT_BAND = 22
COLUMNS = 2


def label_text(meta: dict, labels: dict) -> str:
    """Short human-readable labels of one sample, e.g. ``wood | hard | rough``."""
    parts = []
    for name, vocab in labels.items():
        value = meta.get(name)
        if isinstance(value, int) and 0 <= value < len(vocab):
            parts.append(vocab[value])
    for extra in ("object", "phase"):
        if meta.get(extra):
            parts.append(str(meta[extra]))
    return " | ".join(parts) or "no labels"


def _fit(image: np.ndarray, height: int) -> np.ndarray:
    h, w = image.shape[:2]
    return cv2.resize(image, (max(1, round(w * height / h)), height), interpolation=cv2.INTER_AREA)


def _tile(sample: dict, labels: dict) -> np.ndarray:
    images = [sample[f] for f in schema.IMAGE_FIELDS if f in sample]
    row = np.concatenate([_fit(im, TILE_HEIGHT) for im in images], axis=1)
    band = np.full((TEXT_BAND, row.shape[1], 3), 255, np.uint8)
    text = f"{sample['__key__']}: {label_text(sample[schema.META], labels)}"
    scale = 0.4
    width = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)[0][0]
    scale *= min(1.0, (row.shape[1] - 8) / width)  # shrink long labels to fit the tile
    cv2.putText(band, text, (4, TEXT_BAND - 7), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 1,
                cv2.LINE_AA)
    return np.concatenate([band, row], axis=0)


def pick_samples(paths: list[Path], n: int) -> list[dict]:
    """The first sample of each shard in turn, then the second, ...: a spread over shards."""
    iterators = [iter_tar_samples(p) for p in paths]
    picked = []
    for group in itertools.zip_longest(*iterators):
        for raw in group:
            if raw is not None and len(picked) < n:
                picked.append(decode_sample({"__key__": raw.key, **raw.fields}))
        if len(picked) >= n:
            break
    return picked


def contact_sheet(dataset_dir: Path, manifest: dict, split_set: str, split: str, n: int,
                  out: Path) -> Path:
    """Write ``n`` samples of ``split_set/split`` as a PNG grid to ``out``."""
    samples = pick_samples(shard_paths(dataset_dir, manifest, split_set, split), n)
    if not samples:
        raise ValueError(f"{split_set}/{split} has no samples")
    tiles = [_tile(s, manifest.get("labels", {})) for s in samples]
    width = max(t.shape[1] for t in tiles)
    tiles = [np.pad(t, ((0, 0), (0, width - t.shape[1]), (0, 0)), constant_values=255)
             for t in tiles]
    rows = []
    for i in range(0, len(tiles), COLUMNS):
        group = tiles[i:i + COLUMNS]
        group += [np.full_like(tiles[0], 255)] * (COLUMNS - len(group))
        rows.append(np.concatenate(
            [np.pad(t, ((2, 2), (2, 2), (0, 0)), constant_values=200) for t in group], axis=1))
    sheet = np.concatenate(rows, axis=0)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    return out
