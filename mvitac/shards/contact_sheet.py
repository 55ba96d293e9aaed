"""A contact sheet: N samples of a split as one PNG, vision and tactile side by side, labelled,
under a title naming the dataset, split set and split, with a header over every image column
(vision / GelSight, or vision / GelSight left / GelSight right)."""

from __future__ import annotations

import itertools
from pathlib import Path

import cv2
import numpy as np

from . import schema
from .model import Manifest
from .reader import decode_sample
from .resolve import Split, resolve_split
from .tarread import read_shard

TILE_HEIGHT = 128
TEXT_BAND = 22
TITLE_BAND = 30
COLUMNS = 2
PAD = 2
COLUMN_NAMES = {schema.VISION: "vision (camera)", schema.TACTILE: "GelSight",
                schema.TACTILE_LEFT: "GelSight left (A)", schema.TACTILE_RIGHT: "GelSight right (B)"}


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


def _text(band: np.ndarray, text: str, x: int, width: int, scale: float = 0.4, centre: bool = False) -> None:
    """Write ``text`` into ``band`` within ``width`` pixels from ``x`` (shrunk to fit)."""
    size = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)[0][0]
    scale *= min(1.0, (width - 8) / max(size, 1))
    size = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)[0][0]
    left = x + (width - size) // 2 if centre else x + 4
    cv2.putText(band, text, (left, band.shape[0] - 7), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 1,
                cv2.LINE_AA)


def _fields(sample: dict) -> list[str]:
    return [f for f in schema.IMAGE_FIELDS if f in sample]


def _tile(sample: dict, labels: dict) -> np.ndarray:
    row = np.concatenate([_fit(sample[f], TILE_HEIGHT) for f in _fields(sample)], axis=1)
    band = np.full((TEXT_BAND, row.shape[1], 3), 255, np.uint8)
    _text(band, f"{sample['__key__']}: {label_text(sample[schema.META], labels)}", 0, row.shape[1])
    return np.concatenate([band, row], axis=0)


def _column_header(sample: dict, width: int) -> np.ndarray:
    """Names of the image columns of one tile (as wide as the tile plus its padding)."""
    band = np.full((TEXT_BAND, width, 3), 235, np.uint8)
    x = PAD
    for field in _fields(sample):
        w = _fit(sample[field], TILE_HEIGHT).shape[1]
        _text(band, COLUMN_NAMES[field], x, w, scale=0.45, centre=True)
        x += w
    return band


def pick_samples(split: Split, n: int) -> list[dict]:
    """The first sample of each shard in turn, then the second, ...: a spread over shards."""
    picked = []
    for group in itertools.zip_longest(*(read_shard(s) for s in split.shards)):
        picked += [decode_sample(raw) for raw in group if raw is not None][:n - len(picked)]
        if len(picked) >= n:
            break
    return picked


def contact_sheet(dataset_dir: Path, manifest: Manifest, split_set: str, split: str, n: int,
                  out: Path) -> Path:
    """Write ``n`` samples of ``split_set/split`` as a PNG grid to ``out`` (a PNG whatever
    the name's extension)."""
    samples = pick_samples(resolve_split(dataset_dir, split_set, split, manifest), n)
    if not samples:
        raise ValueError(f"{split_set}/{split} has no samples")
    tiles = [_tile(s, manifest.labels) for s in samples]
    width = max(t.shape[1] for t in tiles)
    tiles = [np.pad(t, ((0, 0), (0, width - t.shape[1]), (0, 0)), constant_values=255)
             for t in tiles]
    columns = min(COLUMNS, len(tiles))
    header = np.concatenate([_column_header(samples[0], width + 2 * PAD)] * columns, axis=1)
    rows = [header]
    for i in range(0, len(tiles), columns):
        group = tiles[i:i + columns]
        group += [np.full_like(tiles[0], 255)] * (columns - len(group))
        rows.append(np.concatenate(
            [np.pad(t, ((PAD, PAD), (PAD, PAD), (0, 0)), constant_values=200) for t in group],
            axis=1))
    title = np.full((TITLE_BAND, header.shape[1], 3), 255, np.uint8)
    _text(title, f"{manifest.dataset}: split set {split_set}, split {split} ({len(samples)} samples)", 0,
          header.shape[1], scale=0.6)
    sheet = np.concatenate([title] + rows, axis=0)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    ok, png = cv2.imencode(".png", cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError("the contact sheet could not be encoded as PNG")
    out.write_bytes(png.tobytes())  # an OSError (unwritable folder) names the path
    return out
