"""Frozen-encoder features of a shard set, extracted once and cached on disk.

Extraction runs each backbone in ``eval()`` under ``torch.no_grad()`` on the deterministic test
transform (resize 256-scaled → center crop → normalise), so BatchNorm uses its running statistics
and never updates them, and dropout (if a backbone has any) is off.

The cache holds one entry per *stream* (tactile or vision backbone) and shard set: a float32
``.npy`` (read with ``allow_pickle=False``) and a ``.json`` with the sample keys, their labels
(the sample json) and how many samples the phase filter excluded. The entry's name is a sha256 of
everything the features depend on: the backbone's identity (encoder file sha256, or baseline arch
and seed), every shard's sha256, the transform and image size, and the fields and phase read.
Remote shards (URLs) cannot be hashed, so they are never cached.
"""

from __future__ import annotations

import hashlib
import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader
from tqdm import tqdm

from ..errors import ProbeError, ShardError, reraise_one_line
from ..model.augment import resize_size, test_transform
from ..shards import ShardSet, schema
from ..shards.model import is_remote
from ..shards.pipeline import SampleStream
from ..shards.reader import decode_sample, raw_meta, tactile_image
from ..shards.tario import sha256_file, write_bytes_atomic
from ..shards.tarread import check_size
from ..shards.tasks import Task

CACHE_FORMAT = 1
STREAMS = ("tactile", "vision")


@dataclass
class FeatureSet:
    """Features of the samples of a shard set that the task reads, sorted by key."""

    keys: list[str]
    metas: list[dict]  # each sample's json
    features: dict[str, np.ndarray] = field(default_factory=dict)  # stream -> N×D float32
    excluded: dict[str, int] = field(default_factory=dict)  # reason -> count (phase filter)
    cache: dict[str, str] = field(default_factory=dict)  # stream -> "hit" | "miss" | "off"


def shard_fingerprints(shards: ShardSet) -> list[dict]:
    """``[{"url", "sha256"}]`` per shard; sha256 is None for a URL no manifest lists. A shard its dataset's
    manifest lists takes the manifest's sha256 (``mvitac validate`` checks it) instead of being
    re-hashed, once its size matches the manifest's (so a cut shard is found on a cache hit too)."""
    out = []
    for shard in shards.shards:
        if not is_remote(shard.url) and not shard.path.is_file():
            raise ProbeError(f"no shard at {shard.url}")
        check_size(shard)
        sha = shard.sha256 if shard.listed or is_remote(shard.url) else sha256_file(shard.url)
        out.append({"url": shard.url, "sha256": sha})
    return out


def extraction_options(task: Task, image_size: int) -> dict:
    """What, besides weights and shards, the features depend on."""
    return {"transform": "test_transform: resize (square) + center crop + ImageNet normalise",
            "image_size": image_size, "resize": resize_size(image_size), "phase": task.phase,
            "tactile_fields": list(task.tactile_fields)}


def cache_key(identity: dict, fingerprints: list[dict], options: dict, stream: str) -> str | None:
    if any(f["sha256"] is None for f in fingerprints):
        return None
    blob = json.dumps({"format": CACHE_FORMAT, "stream": stream, "encoder": identity,
                       "shards": [f["sha256"] for f in fingerprints], "options": options},
                      sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def check_phase(meta: dict, task: Task, where) -> None:
    if task.phase is not None and "phase" not in meta:
        raise ProbeError(f"sample {meta.get('key')!r} in {where} has no 'phase': task {task.name} "
                         f"needs {task.dataset} shards ({', '.join(task.tactile_fields)})")


def refuse_shared_samples(train_keys, test_keys) -> None:
    """Test samples that are also training samples (train and test of two split sets, e.g.
    by_video/train with official/material_test) would score what the classifier was fit on."""
    shared = sorted(set(train_keys) & set(test_keys))
    if shared:
        raise ProbeError(f"{len(shared):,} test samples are training samples too (e.g. "
                         f"{shared[0]!r}): give the train and test splits of one split set")


class _Prepare:
    """Raw sample → {key, meta, images | None}; runs in DataLoader workers. Samples of another
    phase are passed on without decoding their images, so that the main process counts them."""

    def __init__(self, task: Task, streams: Sequence[str], image_size: int):
        self.task, self.streams = task, tuple(streams)
        self.transform = test_transform(image_size)

    def __call__(self, raw: dict) -> dict:
        key, meta = raw["__key__"], raw_meta(raw)
        check_phase(meta, self.task, raw.get("__url__"))
        if self.task.phase is not None and meta["phase"] != self.task.phase:
            return {"key": key, "meta": meta, "images": None}
        needed = set(self.task.tactile_fields) | ({schema.VISION} if "vision" in self.streams else set())
        missing = sorted(needed - set(raw))
        if missing:
            raise ProbeError(f"sample {key!r} in {raw.get('__url__')} lacks {', '.join(missing)} "
                             f"(task {self.task.name} reads {self.task.dataset} shards)")
        decoded = decode_sample(raw, sorted(needed))
        images = {s: self.transform(decoded[schema.VISION] if s == "vision" else tactile_image(decoded))
                  for s in self.streams}
        return {"key": key, "meta": meta, "images": images}


def extract_features(backbones: dict[str, nn.Module], shards: ShardSet, task: Task,
                     image_size: int, batch_size: int = 64, device="cpu", workers: int = 0,
                     progress: bool = True) -> FeatureSet:
    """Run each ``backbones[stream]`` over the task's samples of ``shards`` (eval, no grad)."""
    streams = list(backbones)
    for net in backbones.values():
        net.eval()
    samples = SampleStream(shards, prepare=_Prepare(task, streams, image_size))
    loader = DataLoader(samples, batch_size=None, num_workers=workers)
    keys, metas, chunks, pending = [], [], {s: [] for s in streams}, []
    excluded: dict[str, int] = {}

    def flush():
        with torch.no_grad():
            for stream in streams:
                batch = torch.stack([p["images"][stream] for p in pending]).to(device)
                chunks[stream].append(backbones[stream](batch).float().cpu().numpy())
        pending.clear()

    bar = tqdm(total=shards.count, desc="features", unit="sample", disable=not progress,
               leave=False)
    for item in reraise_one_line(loader, (ProbeError, ShardError)):  # errors from workers: one line
        bar.update(1)
        if item["images"] is None:
            reason = f"phase is {item['meta'].get('phase')!r}, task {task.name} uses {task.phase!r}"
            excluded[reason] = excluded.get(reason, 0) + 1
            continue
        keys.append(item["key"])
        metas.append(item["meta"])
        pending.append(item)
        if len(pending) >= batch_size:
            flush()
    if pending:
        flush()
    bar.close()
    if len(set(keys)) != len(keys):
        raise ProbeError(f"duplicate sample keys in {shards.urls[:3]}...")
    order = np.argsort(np.array(keys, dtype=object), kind="stable") if keys else np.array([], int)
    features = {}
    for stream in streams:
        dim = getattr(backbones[stream], "out_dim", 0)
        stacked = np.concatenate(chunks[stream]) if chunks[stream] else np.zeros((0, dim), np.float32)
        features[stream] = np.ascontiguousarray(stacked[order], dtype=np.float32)
    return FeatureSet([keys[i] for i in order], [metas[i] for i in order], features,
                      dict(sorted(excluded.items())))


def _save_entry(cache_dir: Path, key: str, features: np.ndarray, fs: FeatureSet, info: dict) -> None:
    buffer = io.BytesIO()
    np.save(buffer, features, allow_pickle=False)
    write_bytes_atomic(cache_dir / f"{key}.npy", buffer.getvalue())
    record = {"format": CACHE_FORMAT, **info, "keys": fs.keys, "metas": fs.metas,
              "excluded": fs.excluded}
    write_bytes_atomic(cache_dir / f"{key}.json", json.dumps(record, sort_keys=True).encode())


def _load_entry(cache_dir: Path, key: str):
    npy, meta = cache_dir / f"{key}.npy", cache_dir / f"{key}.json"
    if not (npy.is_file() and meta.is_file()):
        return None
    try:
        record = json.loads(meta.read_text())
        features = np.load(npy, allow_pickle=False)
    except (OSError, ValueError):  # a truncated or foreign file: extract again
        return None
    if record.get("format") != CACHE_FORMAT or len(features) != len(record["keys"]):
        return None
    return features, record


def load_features(backbones: dict[str, nn.Module], identities: dict[str, dict],
                  shards: ShardSet, task: Task, image_size: int, cache_dir: Path | None,
                  fingerprints: list[dict] | None = None, **extract_kwargs) -> FeatureSet:
    """Features of ``shards`` for every stream, from the cache where present; the streams that
    miss are extracted in one pass and stored."""
    fingerprints = fingerprints if fingerprints is not None else shard_fingerprints(shards)
    options = extraction_options(task, image_size)
    keys = {s: (cache_key(identities[s], fingerprints, options, s) if cache_dir else None)
            for s in backbones}
    entries = {s: _load_entry(Path(cache_dir), key) for s, key in keys.items() if key}
    hits = {s: entry for s, entry in entries.items() if entry is not None}
    records = [r for _, r in hits.values()]
    if any(r["keys"] != records[0]["keys"] for r in records):
        hits = {}  # entries disagree on the samples: recompute everything
    missing = {s: net for s, net in backbones.items() if s not in hits}
    if missing:
        fs = extract_features(missing, shards, task, image_size, **extract_kwargs)
        if hits and next(iter(hits.values()))[1]["keys"] != fs.keys:
            raise ProbeError("cached features and the shards disagree on the samples; clear "
                             f"{cache_dir}")
    else:
        first = next(iter(hits.values()))[1]
        fs = FeatureSet(first["keys"], first["metas"], {}, first["excluded"])
    for stream in backbones:
        if stream in hits:
            fs.features[stream] = hits[stream][0]
            fs.cache[stream] = "hit"
        elif keys[stream]:
            Path(cache_dir).mkdir(parents=True, exist_ok=True)
            _save_entry(Path(cache_dir), keys[stream], fs.features[stream], fs,
                        {"stream": stream, "encoder": identities[stream], "shards": fingerprints,
                         "options": options})
            fs.cache[stream] = "miss"
        else:
            fs.cache[stream] = "off"
    return fs
