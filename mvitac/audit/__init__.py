"""``mvitac audit``: how much a dataset's test splits leak into its training splits.

- ``audit_dataset(OUT/<dataset>)``: per split set and train/test pair, the episodes on both sides
  (``shared_groups``: TAG videos, Calandra objects), TAG frame distances test → nearest training
  frame of the same video, the fraction of test samples whose tactile image has a near-duplicate
  in train (``near_duplicate_fraction``, dHash), and Calandra's phases per split.
- ``audit_tag_lists(FOLDER)``: the same questions of the official TAG split files alone.
- ``audit_paths([...])`` does whichever each path calls for; ``format_audit`` prints it.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import AuditError
from ..shards.validate import find_datasets
from . import phash
from .dataset import DEFAULT_THRESHOLD, audit_dataset
from .lists import audit_tag_lists, has_lists
from .text import format_audit

AUDIT_FORMAT = 1


def audit_paths(paths, threshold: int = DEFAULT_THRESHOLD) -> dict:
    """The audit of every dataset folder (OUT/<dataset>, or OUT holding several) and every
    folder of official TAG split files among ``paths``."""
    out = {"format": AUDIT_FORMAT,
           "hash": f"dHash of the grey tactile image, {phash.SIDE}x{phash.SIDE} = {phash.BITS} "
                   "bits per image (Calandra: left and right concatenated)",
           "near_duplicate_threshold_bits": threshold, "datasets": [], "lists": []}
    for path in map(Path, paths):
        datasets = find_datasets(path)
        if datasets:
            out["datasets"] += [audit_dataset(d, threshold) for d in datasets]
        elif path.is_dir() and has_lists(path):
            out["lists"].append(audit_tag_lists(path))
        else:
            raise AuditError(f"{path}: neither a converted dataset (no manifest.json in it or its "
                             "sub-folders) nor a folder of TAG split files (train.txt, test.txt)")
    return out


__all__ = ["AuditError", "audit_dataset", "audit_paths", "audit_tag_lists", "format_audit",
           "DEFAULT_THRESHOLD"]
