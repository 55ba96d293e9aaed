"""The dataset card ``README.md``: a Hugging Face dataset card generated from the manifest.

Its YAML front matter declares one *config* per split set (and per task or phase where a split set
holds several train/test pairs), each naming exactly the manifest's shards of its train and test
sides, plus the column types (``dataset_info.features``), so that
``datasets.load_dataset("OUT/tag", "by_video")`` gives the manifest's splits and counts and never
infers a type from a null label. The body carries the licence terms and the citations.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from . import schema
from .card_text import SOURCES, body_lines
from .model import Manifest
from .tario import write_bytes_atomic

SIDES = ("train", "test")


@dataclass(frozen=True)
class Config:
    name: str  # e.g. "by_video", "official_material", "mvitac-40_during"
    split_set: str
    splits: dict  # Hugging Face split name ("train", "test") -> manifest split name
    default: bool = False


def hf_configs(manifest: Manifest) -> list[Config]:
    """One config per (split set, group): a split ``material_train`` or ``train_during`` is the
    ``train`` side of group ``material`` or ``during``; plain ``train``/``test`` form the split
    set's own config. A split with neither side in its name is a config of its own."""
    groups: dict[tuple[str, str], dict] = {}
    for set_name, split, _ in manifest.splits():
        tokens = split.split("_")
        side = next((t for t in SIDES if t in tokens), None)
        if side is None:
            groups[(set_name, split)] = {split: split}
            continue
        group = "_".join(t for t in tokens if t != side)
        groups.setdefault((set_name, group), {})[side] = split
    configs = [Config(f"{s}_{g}" if g else s, s, dict(sorted(sides.items(), key=_side_order)))
               for (s, g), sides in groups.items()]
    default = _default(manifest.dataset, [c.name for c in configs])
    return [Config(c.name, c.split_set, c.splits, c.name == default) for c in configs]


def _side_order(item) -> int:
    return SIDES.index(item[0]) if item[0] in SIDES else len(SIDES)


def _default(dataset: str, names: list[str]) -> str | None:
    """The leakage-free TAG split; Calandra's during phase (the grasp-outcome probe's input)."""
    preferred = [n for n in names if n == "by_video" or n.endswith("_during")]
    return (preferred or names or [None])[0]


def _q(value) -> str:
    return json.dumps(value)  # a JSON string is a valid YAML scalar


def _feature_lines(name: str, kind, indent: str) -> list[str]:
    if not isinstance(kind, (dict, list)):
        return [f"{indent}- name: {_q(name)}", f"{indent}  dtype: {kind}"]
    record = kind if isinstance(kind, dict) else kind[0]  # a struct, or a list of records
    lines = [f"{indent}- name: {_q(name)}", f"{indent}  {'struct' if isinstance(kind, dict) else 'list'}:"]
    for key, sub in record.items():
        lines += _feature_lines(key, sub, indent + "  ")
    return lines


def features(manifest: Manifest) -> dict:
    """Column name -> type of the rows ``datasets`` reads from these shards."""
    cols: dict = {"__key__": "string", "__url__": "string"}
    for field in manifest.fields:
        if field == schema.META:
            cols[field] = schema.JSON_TYPES.get(manifest.dataset)
        elif field.rsplit(".", 1)[-1] in ("jpg", "jpeg", "png"):
            cols[field] = "image"
    return {k: v for k, v in cols.items() if v is not None}


def _size_category(n: int) -> str:
    for bound, name in ((1_000, "n<1K"), (10_000, "1K<n<10K"), (100_000, "10K<n<100K"),
                        (1_000_000, "100K<n<1M")):
        if n < bound:
            return name
    return "1M<n<10M"


def front_matter(manifest: Manifest) -> list[str]:
    source = SOURCES.get(manifest.dataset, SOURCES["unknown"])
    splits = manifest.split_sets
    total = max((sum(i.count for i in e.splits.values()) for e in splits.values()), default=0)
    lines = ["---", f"license: {source['license']}", f"pretty_name: {_q(source['pretty_name'])}",
             "task_categories:"] + [f"- {t}" for t in source["task_categories"]]
    lines += ["tags:"] + [f"- {t}" for t in source["tags"]]
    lines += ["size_categories:", f"- {_size_category(total)}", "configs:"]
    configs = hf_configs(manifest)
    for c in configs:
        lines += [f"- config_name: {_q(c.name)}"] + (["  default: true"] if c.default else [])
        lines.append("  data_files:")
        for hf_split, split in c.splits.items():
            lines += [f"  - split: {hf_split}", "    path:"]
            lines += ["    - " + _q(f"{c.split_set}/{shard.name}")
                      for shard in splits[c.split_set].splits[split].shards]
    lines.append("dataset_info:")
    for c in configs:
        lines += [f"- config_name: {_q(c.name)}", "  features:"]
        for name, kind in features(manifest).items():
            lines += _feature_lines(name, kind, "  ")
        lines.append("  splits:")
        for hf_split, split in c.splits.items():  # datasets checks num_examples when loading
            info = splits[c.split_set].splits[split]
            lines += [f"  - name: {hf_split}", f"    num_examples: {info.count}",
                      f"    num_bytes: {sum(s.bytes for s in info.shards)}"]
    return lines + ["---"]


def build_card(manifest: Manifest) -> str:
    return "\n".join(front_matter(manifest) + body_lines(manifest, hf_configs(manifest))) + "\n"


def write_card(dataset_dir: Path, manifest: Manifest) -> Path:
    """Write ``README.md`` beside the manifest (before it: the manifest is the commit record)."""
    path = Path(dataset_dir) / schema.CARD
    write_bytes_atomic(path, build_card(manifest).encode())
    return path
