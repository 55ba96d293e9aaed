"""Merging the part manifests of a job-array conversion (``--num-parts N``) into ``manifest.json``."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from mvitac.errors import ConversionError
from mvitac.runtime.lock import hold
from mvitac.shards import Manifest, SkipLog, schema
from mvitac.shards.manifest import load_manifest_file

from .engine import PART_MANIFEST_RE, check_not_empty, skip_log
from .publish import commit_manifest

MergeExtras = Callable[[list[Manifest]], dict]


def merge_parts(dataset_dir: Path, merge_extras: dict[str, MergeExtras] | None = None,
                allow_empty_splits: bool = False) -> Manifest:
    """Merge ``manifest.part-III-of-NNN.json`` files into ``manifest.json`` (and the card).

    Top-level keys that a converter adds to its manifest (reports, exclusions) are merged by
    ``merge_extras[dataset](parts) -> {key: merged value}`` where the converter knows how; any other
    such key is kept as is when every part agrees, else as ``{"parts": [value of each part]}``.
    Holds the folder meanwhile: no part may be running."""
    dataset_dir = Path(dataset_dir)
    with hold(dataset_dir, "a merge by mvitac-convert merge",
              advice="merge once every part has finished"):
        return _merge(dataset_dir, merge_extras, allow_empty_splits)


def _merge(dataset_dir: Path, merge_extras: dict[str, MergeExtras] | None,
           allow_empty_splits: bool) -> Manifest:
    found = {}
    for p in dataset_dir.glob("manifest.part-*-of-*.json"):
        m = PART_MANIFEST_RE.match(p.name)
        if m:
            found[(int(m[1]), int(m[2]))] = p
    if not found:
        raise ConversionError(f"no part manifests (manifest.part-III-of-NNN.json) in {dataset_dir}")
    totals = {n for _, n in found}
    if len(totals) != 1:
        raise ConversionError(f"part manifests disagree on the number of parts: {sorted(totals)}")
    (num_parts,) = totals
    missing = sorted(set(range(num_parts)) - {i for i, _ in found})
    if missing:
        raise ConversionError(f"missing parts {missing} of {num_parts} in {dataset_dir}")
    try:
        parts = [load_manifest_file(found[(i, num_parts)]) for i in range(num_parts)]
    except ValueError as exc:  # a damaged part manifest: rerun that part
        raise ConversionError(f"{exc} (rerun that part)") from None
    merged = _merge_manifests(parts, (merge_extras or {}).get(parts[0].dataset))
    check_not_empty({n: {k: v["count"] for k, v in e["splits"].items()}
                     for n, e in merged["split_sets"].items()}, merged["skipped"],
                    allow_empty_splits)
    return commit_manifest(dataset_dir, merged, schema.MANIFEST, whole=True)


def _same(part: Manifest) -> dict:
    """What every part must share; options differ by 'part'."""
    return {"options": {k: v for k, v in part.options.items() if k != "part"},
            "dataset": part.dataset, "format_version": part.format_version,
            "fields": part.fields, "labels": part.labels}


def _merge_manifests(parts: list[Manifest], merge_extras: MergeExtras | None = None) -> dict:
    first = parts[0]
    for other in parts[1:]:
        for field, value in _same(other).items():
            if value != _same(first)[field]:
                raise ConversionError(f"part manifests differ in {field!r}; convert all parts "
                                      "with the same options")
    merged = {"format_version": first.format_version, "tool": first.tool,
              "tool_version": first.tool_version, "dataset": first.dataset,
              "fields": list(first.fields), "labels": {k: list(v) for k, v in first.labels.items()},
              "options": _same(first)["options"]}
    for key in sorted({k for p in parts for k in p.extras}):
        values = [p.extras.get(key) for p in parts]
        merged[key] = values[0] if all(v == values[0] for v in values) else {"parts": values}
    if merge_extras is not None:
        merged.update(merge_extras(parts))
    merged["split_sets"], skips, sources, notes = {}, SkipLog(), [], []
    for part in parts:
        skips.merge(skip_log(part))
        sources += [s for s in part.sources if s not in sources]
        notes += [n for n in part.notes if n not in notes]
        for set_name, entry in part.split_sets.items():
            target = merged["split_sets"].setdefault(set_name, {
                "disjoint": [list(p) for p in entry.disjoint], "splits": {}})
            for split, info in entry.splits.items():
                t = target["splits"].setdefault(split, {"shards": [], "episode_ids": []})
                t["shards"] += [s.to_json() for s in info.shards]
                t["episode_ids"] = sorted(set(t["episode_ids"]) | set(info.episode_ids))
    for entry in merged["split_sets"].values():
        for info in entry["splits"].values():
            info["count"] = sum(s["count"] for s in info["shards"])
            info["episodes"] = len(info["episode_ids"])
    merged.update(skipped=skips.to_json(), sources=sources, notes=notes,
                  parts={"num_parts": len(parts), "part": None, "merged": True})
    return merged
