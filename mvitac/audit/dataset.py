"""The leakage audit of a converted dataset folder: per split set and per train/test pair, the
episodes (TAG videos, Calandra objects) on both sides, how close TAG test frames are to training
frames of their own video, and how many test samples have a near-duplicate tactile image in train;
for Calandra, the phases each split holds, with a warning where the ``after`` frame (it shows the
grasp's outcome) is in a split."""

from __future__ import annotations

import functools
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..shards import schema
from ..shards.manifest import read_manifest
from ..shards.pipeline import read_split
from ..shards.reader import tactile_image
from . import frames, phash

DEFAULT_THRESHOLD = 12  # bits of 256 (about 5 %): a near-duplicate
TACTILE_FIELDS = {"tag": (schema.TACTILE,), "calandra": (schema.TACTILE_LEFT, schema.TACTILE_RIGHT)}


@dataclass
class SplitSamples:
    keys: list[str]
    metas: list[dict]
    hashes: np.ndarray  # N x bytes


def read_samples(dataset_dir: Path, dataset: str, split_set: str, split: str) -> SplitSamples:
    """Every sample's json and the perceptual hash of its tactile image(s)."""
    keys, metas, hashes = [], [], []
    for sample in read_split(dataset_dir, split_set, split,
                             fields=(schema.META, *TACTILE_FIELDS[dataset])):
        keys.append(sample["__key__"])
        metas.append(sample[schema.META])
        hashes.append(phash.dhash(tactile_image(sample)))
    return SplitSamples(keys, metas, np.stack(hashes) if hashes else np.zeros((0, 32), np.uint8))


def split_pairs(splits) -> list[tuple[str, str]]:
    """(train, test) pairs of a split set: each split named ``...test...`` with the split named
    the same way with ``train``."""
    names = set(splits)
    return [(s.replace("test", "train"), s) for s in sorted(names)
            if "test" in s and s.replace("test", "train") in names]


def audit_pair(dataset: str, train: SplitSamples, test: SplitSamples, threshold: int) -> dict:
    train_groups = {m["episode"] for m in train.metas}
    test_groups = {m["episode"] for m in test.metas}
    shared = sorted(train_groups & test_groups)
    distance = phash.nearest(test.hashes, train.hashes)
    near = int((distance <= threshold).sum())
    out = {"train_count": len(train.keys), "test_count": len(test.keys),
           "test_groups": len(test_groups), "shared_groups": shared,
           "shared_group_count": len(shared),
           "shared_samples": len(set(train.keys) & set(test.keys)),
           "near_duplicates": near,
           "near_duplicate_fraction": near / len(test.keys) if test.keys else 0.0}
    if len(test.keys) and len(train.keys):
        out["nearest_hamming"] = {"min": int(distance.min()), "median": float(np.median(distance)),
                                  "max": int(distance.max())}
    if dataset == "tag":
        found = frames.frame_distances(((m["video_id"], m["frame"]) for m in test.metas),
                                       ((m["video_id"], m["frame"]) for m in train.metas))
        out["frame_distance"] = frames.summary(found, len(test.keys))
    return out


def phase_warnings(split_set: str, phases: dict[str, dict[str, int]]) -> list[str]:
    """A warning for every split that holds ``after`` frames (they show the outcome)."""
    out = []
    for split, counts in sorted(phases.items()):
        if "after" not in counts:
            continue
        other = sorted(p for p in counts if p != "after")
        mixed = f", mixed with {', '.join(other)}" if other else ""
        out.append(f"{split_set}/{split}: {counts['after']:,} 'after' frames{mixed} (they show the "
                   "grasp's outcome): never a grasp-success input (mvitac-probe reads 'during' "
                   "only and skips them); a reader of this split for outcome prediction must "
                   "filter on phase")
    return out


def audit_split_set(dataset_dir: Path, dataset: str, split_set: str, splits, threshold: int) -> dict:
    @functools.cache  # each split is read once, whatever the pairs and phases ask of it
    def samples(split: str) -> SplitSamples:
        return read_samples(dataset_dir, dataset, split_set, split)

    pairs = [{"train": train, "test": test,
              **audit_pair(dataset, samples(train), samples(test), threshold)}
             for train, test in split_pairs(splits)]
    out = {"pairs": pairs, "warnings": []}
    if dataset == "calandra":
        out["phases"] = {s: dict(sorted(Counter(m.get("phase") for m in samples(s).metas).items()))
                         for s in sorted(splits)}
        out["warnings"] += phase_warnings(split_set, out["phases"])
    out["warnings"] += [f"{split_set}: {pair['shared_samples']:,} samples are in both "
                        f"{pair['train']} and {pair['test']}" for pair in pairs if pair["shared_samples"]]
    return out


def audit_dataset(dataset_dir: Path, threshold: int = DEFAULT_THRESHOLD) -> dict:
    """The audit of one dataset folder (``OUT/<dataset>``, holding manifest.json)."""
    dataset_dir = Path(dataset_dir)
    manifest = read_manifest(dataset_dir)
    dataset = manifest.dataset
    if dataset not in TACTILE_FIELDS:
        raise ValueError(f"{dataset_dir}: dataset {dataset!r} is not one the audit knows")
    sets = {name: audit_split_set(dataset_dir, dataset, name, info.splits, threshold)
            for name, info in sorted(manifest.split_sets.items())}
    return {"dataset": dataset, "dir": str(dataset_dir), "split_sets": sets}
