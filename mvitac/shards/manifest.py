"""``manifest.json``, what a dataset folder holds and how it was made (docs/shards.md): writers
build its json (``new_manifest``, ``add_split``) and commit it (``converters/publish.py``);
readers get the typed, checked ``Manifest`` (``model``) from ``read_manifest``. Shard names carry
their digest, ``<split>-NNNNNN-<sha256[:12]>.tar`` (format 2; format 1 had none). The card is in
``card``."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

from .. import __version__
from ..errors import ManifestError
from . import schema
from .card import write_card  # noqa: F401  (the card lives in card.py; kept importable here)
from .model import Manifest
from .tario import write_bytes_atomic

MAX_SKIP_EXAMPLES = 20


class SkipLog:
    """Counts every input that did not become a sample, by reason, with a few examples each."""

    def __init__(self):
        self.counts: Counter[str] = Counter()
        self.examples: dict[str, list[str]] = {}

    def add(self, reason: str, example: str, n: int = 1) -> None:
        self.counts[reason] += n
        examples = self.examples.setdefault(reason, [])
        if len(examples) < MAX_SKIP_EXAMPLES:
            examples.append(example)

    def merge(self, other: "SkipLog | dict") -> None:
        if isinstance(other, dict):
            other = SkipLog.from_json(other)
        for reason, n in other.counts.items():
            self.counts[reason] += n
            room = MAX_SKIP_EXAMPLES - len(self.examples.setdefault(reason, []))
            self.examples[reason].extend(other.examples.get(reason, [])[:max(room, 0)])

    def total(self) -> int:
        return sum(self.counts.values())

    def to_json(self) -> dict:
        return {"counts": dict(sorted(self.counts.items())),
                "examples": {r: self.examples[r] for r in sorted(self.examples)}}

    @classmethod
    def from_json(cls, data: dict) -> "SkipLog":
        log = cls()
        log.counts.update(data.get("counts", {}))
        log.examples = {r: list(v) for r, v in data.get("examples", {}).items()}
        return log

    def summary_lines(self) -> list[str]:
        return [f"  skipped {n:>8,}  {reason}" for reason, n in sorted(self.counts.items())]


def new_manifest(dataset: str, *, options: dict, sources: list, fields: list[str],
                 labels: dict) -> dict:
    return {
        "format_version": schema.FORMAT_VERSION,
        "tool": "mvitac",
        "tool_version": __version__,
        "dataset": dataset,
        "options": options,
        "sources": sources,
        "fields": sorted(fields),
        "labels": labels,
        "split_sets": {},
        "skipped": SkipLog().to_json(),
        "notes": [],
    }


def add_split(manifest: dict, split_set: str, split: str, shards: list, episodes,
              disjoint: list[list[str]] | None = None) -> None:
    """Record one split: its shards (ShardInfo or json) and the episode ids it contains."""
    entry = manifest["split_sets"].setdefault(split_set, {"disjoint": [], "splits": {}})
    if disjoint is not None:
        entry["disjoint"] = disjoint
    shard_dicts = [s if isinstance(s, dict) else s.to_json() for s in shards]
    entry["splits"][split] = {
        "count": sum(s["count"] for s in shard_dicts),
        "episodes": len(set(episodes)),
        "episode_ids": sorted(set(episodes)),
        "shards": shard_dicts,
    }


def write_manifest(dataset_dir: Path, manifest: dict, name: str = schema.MANIFEST) -> Path:
    path = Path(dataset_dir) / name
    write_bytes_atomic(path, (json.dumps(manifest, indent=2, sort_keys=True) + "\n").encode())
    return path


def conversion_unfinished(dataset_dir: Path) -> bool:
    """A conversion started here and has not written its first manifest yet (running or killed):
    it holds the folder, or its staging folder is there."""
    from ..runtime.lock import holder

    dataset_dir = Path(dataset_dir)
    return (holder(dataset_dir) is not None
            or any(p.is_dir() for p in dataset_dir.glob(".staging*")))


def read_manifest(dataset_dir: Path) -> Manifest:
    """The dataset folder's manifest, checked; ``FileNotFoundError`` when it has none (saying so
    when a conversion is in progress or was interrupted there)."""
    path = Path(dataset_dir) / schema.MANIFEST
    if not path.is_file():
        if conversion_unfinished(dataset_dir):
            raise FileNotFoundError(f"{dataset_dir}: conversion in progress or interrupted (no "
                                    f"{schema.MANIFEST} yet): rerun it")
        raise FileNotFoundError(f"no {schema.MANIFEST} in {dataset_dir}")
    return load_manifest_file(path)


def load_manifest_file(path: Path) -> Manifest:
    """A manifest file (``manifest.json`` or a job-array part's), checked: a
    ``ManifestError`` naming the file for one that is not json, of another format version or of
    a wrong shape."""
    return parse_manifest(Path(path).read_bytes(), path)


def parse_manifest(data: bytes | str, path: object) -> Manifest:
    """A manifest's text (from a file or a URL, named ``path`` in errors), checked."""
    try:
        data = json.loads(data)
    except (ValueError, RecursionError) as e:  # not json (or nested too deep to parse)
        raise ManifestError(f"{path}: not a manifest: {e}") from None
    return Manifest.from_json(data, path)
