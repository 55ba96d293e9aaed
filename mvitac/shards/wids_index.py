"""wids shard indexes (``wids-shard-index-v1``): one per split, for map-style random access.

``wids.ShardListDataset("OUT/tag/by_video/train.wids.json")`` indexes the split's samples 0..N-1
in manifest order. The index sits beside the shards and names them relative to itself, so a
moved, copied or renamed dataset folder still indexes only its own shards. Counts and sizes come
from the manifest (no shard is read).
"""

from __future__ import annotations

import json
from pathlib import Path

from .model import Manifest
from .resolve import Split, resolve_splits
from .tario import write_bytes_atomic

KIND = "wids-shard-index-v1"


def wids_index(split: Split) -> dict:
    return {
        "__kind__": KIND,
        "wids_version": 1,
        "name": f"{split.dataset}/{split.split_set}/{split.split}",
        "shardlist": [{"url": s.path.name, "nsamples": s.count, "filesize": s.bytes,
                       "sha256": s.sha256} for s in split.shards],
    }


def write_wids_indexes(dataset_dir: Path, manifest: Manifest) -> list[Path]:
    """Write ``<split-set>/<split>.wids.json`` for every split of the manifest."""
    written = []
    for split in resolve_splits(dataset_dir, manifest):
        path = split.wids_index
        path.parent.mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(path, (json.dumps(wids_index(split), indent=1) + "\n").encode())
        written.append(path)
    return written
