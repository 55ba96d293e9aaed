"""What a manifest must hold for the readers to use it: a manifest is data from whoever made the
folder, so a wrong shape is a ``ValueError`` naming the first thing missing, never an
AttributeError or KeyError halfway through a reader."""

from __future__ import annotations


def _count(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _shard_ok(shard: object) -> bool:
    return (isinstance(shard, dict) and isinstance(shard.get("name"), str)
            and _count(shard.get("count")) and isinstance(shard.get("sha256"), str)
            and _count(shard.get("bytes", 0)))


def shape_problem(manifest: object) -> str | None:
    """What is missing from a parsed manifest, or None when the readers can use it."""
    if not isinstance(manifest, dict):
        return f"it is a json {type(manifest).__name__}, not an object"
    if not isinstance(manifest.get("dataset"), str):
        return "it names no 'dataset'"
    fields = manifest.get("fields")
    if not isinstance(fields, list) or not all(isinstance(f, str) for f in fields):
        return "it has no 'fields' list"
    labels = manifest.get("labels", {})
    if not isinstance(labels, dict) or not all(isinstance(v, list) for v in labels.values()):
        return "its 'labels' is not an object of lists"
    sets = manifest.get("split_sets")
    if not isinstance(sets, dict):
        return "it has no 'split_sets' object"
    for set_name, entry in sets.items():
        splits = entry.get("splits") if isinstance(entry, dict) else None
        if not isinstance(splits, dict):
            return f"split set {set_name!r} has no 'splits' object"
        for split, info in splits.items():
            shards = info.get("shards") if isinstance(info, dict) else None
            if not isinstance(shards, list):
                return f"split {set_name}/{split} has no 'shards' list"
            bad = next((s for s in shards if not _shard_ok(s)), None)
            if bad is not None:
                return (f"split {set_name}/{split} lists a shard without a name, count and "
                        f"sha256: {str(bad)[:80]}")
    return None
