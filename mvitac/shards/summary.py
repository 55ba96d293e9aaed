"""Summaries of a converted dataset for ``mvitac inspect``: counts and label histograms."""

from __future__ import annotations

import tarfile
from collections import Counter
from pathlib import Path
from typing import Iterator

from . import schema
from .intact import check_count, check_size
from .reader import sample_meta
from .resolve import Shard, resolve_splits


def iter_meta(paths: list[Path]) -> Iterator[dict]:
    """The json of every sample in ``paths``, reading only the json members (images are skipped
    by seeking, so this is cheap even for large shards); a key whose json appears twice in a
    shard is a ValueError."""
    for path in paths:
        try:
            with tarfile.open(path, mode="r:") as tar:
                keys = set()
                for member in tar:
                    if member.name.endswith("." + schema.META):
                        if not member.isfile():  # a link or device: nothing to read
                            raise ValueError(f"member {member.name!r} is not a regular file")
                        key = member.name[:-len(schema.META) - 1]
                        if key in keys:
                            raise ValueError(f"sample key {key!r} appears twice")
                        keys.add(key)
                        yield sample_meta(tar.extractfile(member).read())
        except (OSError, tarfile.TarError, ValueError) as e:
            raise ValueError(f"cannot read {path}: {getattr(e, 'strerror', None) or e} "
                             "(run 'mvitac validate' on the dataset)") from None


def label_histograms(manifest: dict, metas) -> dict[str, Counter]:
    """Counts per value of every label the manifest names (None counted as 'unknown')."""
    names = list(manifest.get("labels", {}))
    hist = {name: Counter() for name in names}
    for meta in metas:
        for name in names:
            value = meta.get(name)
            vocab = manifest["labels"][name]
            if value is None:
                hist[name]["unknown"] += 1
            elif isinstance(value, int) and 0 <= value < len(vocab):
                hist[name][vocab[value]] += 1
            else:
                hist[name][str(value)] += 1
    return hist


def listed_meta(shards: list[Shard]) -> Iterator[dict]:
    """``iter_meta`` over shards a manifest lists, each checked against it (``intact``): else
    the histograms of a cut or changed shard would not add up to the counts printed beside."""
    for shard in shards:
        check_size(shard)
        count = 0
        for meta in iter_meta([shard.path]):
            count += 1
            yield meta
        check_count(shard.path, count, shard.count)


def summary_rows(dataset_dir: Path, manifest: dict):
    """(split set, split, shards, samples, episodes, histograms) per split."""
    for split in resolve_splits(dataset_dir, manifest):  # counts from the manifest, labels read
        hist = label_histograms(manifest, listed_meta(list(split.shards)))
        yield split.split_set, split.split, len(split.shards), split.count, split.episodes, hist


def format_summary(dataset_dir: Path, manifest: dict) -> str:
    lines = [f"{manifest['dataset']}: {dataset_dir}  (format {manifest['format_version']}, "
             f"mvitac {manifest['tool_version']})",
             f"{'split set':<12} {'split':<16} {'shards':>6} {'samples':>9} {'episodes':>8}"]
    hist_lines = []
    for set_name, split, n_shards, count, episodes, hist in summary_rows(dataset_dir, manifest):
        lines.append(f"{set_name:<12} {split:<16} {n_shards:>6} {count:>9,} {episodes:>8}")
        for name, counter in hist.items():
            if counter and set(counter) != {"unknown"}:
                values = ", ".join(f"{v}: {n}" for v, n in sorted(counter.items()))
                hist_lines.append(f"  {set_name}/{split} {name}: {values}")
    skipped = manifest.get("skipped", {}).get("counts", {})
    lines += ["", "label histograms:"] + hist_lines
    lines += ["", f"skipped inputs: {sum(skipped.values()):,}"]
    lines += [f"  {reason}: {n:,}" for reason, n in sorted(skipped.items())]
    return "\n".join(lines)
