"""What a manifest must hold for the readers to use it: a manifest is data from whoever made the
folder, so a wrong shape is a ``ValueError`` naming the first thing wrong, never an
AttributeError, KeyError or TypeError halfway through a reader. Optional parts are checked when
present."""

from __future__ import annotations


def _count(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _strings(value: object) -> bool:
    return isinstance(value, list) and all(isinstance(v, str) for v in value)


def _shard_ok(shard: object) -> bool:
    return (isinstance(shard, dict) and isinstance(shard.get("name"), str)
            and _count(shard.get("count")) and isinstance(shard.get("sha256"), str)
            and _count(shard.get("bytes", 0)))


def _top_problem(manifest: dict) -> str | None:
    for name in ("dataset", "tool_version"):
        if not isinstance(manifest.get(name), str):
            return f"it has no {name!r} string"
    if not _strings(manifest.get("fields")):
        return "it has no 'fields' list"
    if not isinstance(manifest.get("options"), dict):
        return "it has no 'options' object"
    labels = manifest.get("labels")
    if not isinstance(labels, dict) or not all(_strings(v) for v in labels.values()):
        return "its 'labels' is not an object of lists of names"
    skipped = manifest.get("skipped", {})
    counts = skipped.get("counts", {}) if isinstance(skipped, dict) else None
    if not isinstance(counts, dict) or not all(_count(n) for n in counts.values()):
        return "its 'skipped' is not an object with 'counts' of numbers"
    if not isinstance(manifest.get("split_sets"), dict):
        return "it has no 'split_sets' object"
    return None


def _split_problem(name: str, info: object) -> str | None:
    if not isinstance(info, dict) or not _count(info.get("count")):
        return f"split {name} has no 'count'"
    if not _count(info.get("episodes", 0)) or not isinstance(info.get("episode_ids", []), list):
        return f"split {name} has an 'episodes' that is no number or 'episode_ids' that is no list"
    shards = info.get("shards")
    if not isinstance(shards, list):
        return f"split {name} has no 'shards' list"
    bad = next((s for s in shards if not _shard_ok(s)), None)
    if bad is not None:
        return f"split {name} lists a shard without a name, count and sha256: {str(bad)[:80]}"
    return None


def shape_problem(manifest: object) -> str | None:
    """What is wrong with a parsed manifest, or None when the readers can use it."""
    if not isinstance(manifest, dict):
        return f"it is a json {type(manifest).__name__}, not an object"
    problem = _top_problem(manifest)
    if problem:
        return problem
    for set_name, entry in manifest["split_sets"].items():
        splits = entry.get("splits") if isinstance(entry, dict) else None
        if not isinstance(splits, dict):
            return f"split set {set_name!r} has no 'splits' object"
        disjoint = entry.get("disjoint", [])
        if not isinstance(disjoint, list) or not all(_strings(p) and len(p) == 2 for p in disjoint):
            return f"split set {set_name!r} has a 'disjoint' that is no list of split pairs"
        unknown = sorted({s for pair in disjoint for s in pair} - set(splits))
        if unknown:  # a rule about a split that is not there checks nothing
            return f"split set {set_name!r} declares disjoint a split it does not hold: {unknown[0]!r}"
        for split, info in splits.items():
            problem = _split_problem(f"{set_name}/{split}", info)
            if problem:
                return problem
    return None
