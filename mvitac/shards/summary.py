"""Summaries of a converted dataset for ``mvitac inspect``: counts and label histograms."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from . import schema
from .model import Manifest
from .reader import raw_meta
from .resolve import resolve_splits
from .tarread import read_shard


def label_histograms(manifest: Manifest, metas) -> dict[str, Counter]:
    """Counts per value of every label the manifest names (None counted as 'unknown')."""
    hist = {name: Counter() for name in manifest.labels}
    for meta in metas:
        for name, vocab in manifest.labels.items():
            value = meta.get(name)
            if value is None:
                hist[name]["unknown"] += 1
            elif isinstance(value, int) and 0 <= value < len(vocab):
                hist[name][vocab[value]] += 1
            else:
                hist[name][str(value)] += 1
    return hist


def format_summary(dataset_dir: Path, manifest: Manifest) -> str:
    lines = [f"{manifest.dataset}: {dataset_dir}  (format {manifest.format_version}, "
             f"mvitac {manifest.tool_version})",
             f"{'split set':<12} {'split':<16} {'shards':>6} {'samples':>9} {'episodes':>8}"]
    hist_lines = []
    for split in resolve_splits(dataset_dir, manifest):  # counts from the manifest, labels read
        # every json, checked against the manifest as always (images skipped unread): else the
        # histograms of a cut or changed shard would not add up to the counts beside them
        hist = label_histograms(manifest, (raw_meta(raw) for shard in split.shards
                                           for raw in read_shard(shard, fields=(schema.META,))))
        lines.append(f"{split.split_set:<12} {split.split:<16} {len(split.shards):>6} "
                     f"{split.count:>9,} {split.episodes:>8}")
        for name, counter in hist.items():
            if counter and set(counter) != {"unknown"}:
                values = ", ".join(f"{v}: {n}" for v, n in sorted(counter.items()))
                hist_lines.append(f"  {split.name} {name}: {values}")
    skipped = manifest.skipped
    lines += ["", "label histograms:"] + hist_lines
    lines += ["", f"skipped inputs: {sum(skipped.values()):,}"]
    lines += [f"  {reason}: {n:,}" for reason, n in sorted(skipped.items())]
    return "\n".join(lines)
