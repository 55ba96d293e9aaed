"""The typed manifest: ``manifest.json`` parsed and checked once, into frozen dataclasses.

A manifest is data from whoever made the folder, so ``Manifest.from_json`` checks everything a
reader relies on (types, counts, names that become paths) and raises one ``ManifestError``
naming the first thing wrong; code past it never meets a KeyError or a name like ``../x``.
Writers build the json as before (``manifest.new_manifest``, ``add_split``); ``to_json`` of
each part gives back the json it was read from, key for key (docs/shards.md is the format).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..errors import ManifestError, UnknownSplitError, UnsafeNameError
from . import schema

# top-level keys the engine owns; any other (a converter's report) is kept in ``extras``
ENGINE_KEYS = ("format_version", "tool", "tool_version", "dataset", "options", "sources", "fields",
               "labels", "split_sets", "skipped", "notes", "parts")


def is_plain_name(name: object) -> bool:
    """A name of a file or folder directly inside a folder: no folder part, not ``.``/``..``."""
    return (isinstance(name, str) and bool(name) and name not in (".", "..")
            and not any(c in name for c in "/\\\0"))


def normalise(name: str) -> str:
    """The spelling-independent form of a split-set name (``by-video`` and ``by_video`` agree)."""
    return name.replace("-", "_")


class _Bad(Exception):
    """What is wrong, raised while parsing; ``from_json`` names the file."""


def _count(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _strings(value: object) -> bool:
    return isinstance(value, list) and all(isinstance(v, str) for v in value)


@dataclass(frozen=True)
class ShardInfo:
    """A shard as its manifest lists it (and as the packer records it)."""

    name: str
    count: int
    bytes: int
    sha256: str
    plan: str | None = None  # digest of the planned contents: same plan + sha256 = kept on rerun

    def to_json(self) -> dict:
        out = {"name": self.name, "count": self.count, "bytes": self.bytes, "sha256": self.sha256}
        return out if self.plan is None else {**out, "plan": self.plan}

    @classmethod
    def parse(cls, data: object, where: str) -> "ShardInfo":
        if not (isinstance(data, dict) and isinstance(data.get("name"), str)
                and _count(data.get("count")) and isinstance(data.get("sha256"), str)
                and _count(data.get("bytes", 0))):
            raise _Bad(f"split {where} lists a shard without a name, count and sha256: "
                       f"{str(data)[:80]}")
        return cls(data["name"], data["count"], data.get("bytes", 0), data["sha256"],
                   data.get("plan"))


@dataclass(frozen=True)
class SplitInfo:
    count: int
    episodes: int
    episode_ids: tuple[str, ...]
    shards: tuple[ShardInfo, ...]

    @classmethod
    def parse(cls, data: object, where: str) -> "SplitInfo":
        if not isinstance(data, dict) or not _count(data.get("count")):
            raise _Bad(f"split {where} has no 'count'")
        if not _count(data.get("episodes", 0)) or not _strings(data.get("episode_ids", [])):
            raise _Bad(f"split {where} has an 'episodes' that is no number or 'episode_ids' "
                       "that is no list of names")
        if not isinstance(data.get("shards"), list):
            raise _Bad(f"split {where} has no 'shards' list")
        return cls(data["count"], data.get("episodes", 0), tuple(data.get("episode_ids", [])),
                   tuple(ShardInfo.parse(s, where) for s in data["shards"]))


@dataclass(frozen=True)
class SplitSet:
    splits: dict[str, SplitInfo]
    disjoint: tuple[tuple[str, str], ...] = ()  # pairs of splits that share no episode

    @classmethod
    def parse(cls, name: str, data: object) -> "SplitSet":
        splits = data.get("splits") if isinstance(data, dict) else None
        if not isinstance(splits, dict):
            raise _Bad(f"split set {name!r} has no 'splits' object")
        disjoint = data.get("disjoint", [])
        if not isinstance(disjoint, list) or not all(_strings(p) and len(p) == 2 for p in disjoint):
            raise _Bad(f"split set {name!r} has a 'disjoint' that is no list of split pairs")
        unknown = sorted({s for pair in disjoint for s in pair} - set(splits))
        if unknown:  # a rule about a split that is not there checks nothing
            raise _Bad(f"split set {name!r} declares disjoint a split it does not hold: "
                       f"{unknown[0]!r}")
        return cls({split: SplitInfo.parse(info, f"{name}/{split}") for split, info in splits.items()},
                   tuple((a, b) for a, b in disjoint))


@dataclass(frozen=True)
class Manifest:
    """What a dataset folder holds and how it was made (docs/shards.md, "manifest.json")."""

    dataset: str
    tool_version: str
    fields: tuple[str, ...]
    labels: dict[str, tuple[str, ...]]
    options: dict
    split_sets: dict[str, SplitSet]
    skipped: dict[str, int] = field(default_factory=dict)  # reason -> inputs skipped
    skip_examples: dict[str, list] = field(default_factory=dict)
    sources: list = field(default_factory=list)
    notes: tuple[str, ...] = ()
    parts: dict | None = None  # job-array conversions: {"num_parts", "part"}
    extras: dict = field(default_factory=dict)  # a converter's own top-level keys (reports)
    tool: str = "mvitac"
    format_version: int = schema.FORMAT_VERSION

    def split_set_name(self, name: str, where: object = "") -> str:
        """The on-disk name of split set ``name`` (either spelling), or an error listing them."""
        if name in self.split_sets:
            return name
        matches = [s for s in self.split_sets if normalise(s) == normalise(name)]
        if len(matches) == 1:
            return matches[0]
        place = f" in {where}" if where else ""
        raise UnknownSplitError(f"no split set {name!r}{place}; it has: "
                                f"{', '.join(sorted(self.split_sets)) or 'none'}")

    def split(self, split_set: str, split: str, where: object = "") -> SplitInfo:
        """One split (split-set name in either spelling), or an error listing the valid ones."""
        set_name = self.split_set_name(split_set, where)
        splits = self.split_sets[set_name].splits
        if split not in splits:
            raise UnknownSplitError(f"no split {split!r} in {where}/{set_name}; it has: "
                                    f"{', '.join(sorted(splits))}")
        return splits[split]

    def splits(self):
        """``(split set, split, SplitInfo)`` for every split, sorted by name."""
        for set_name, entry in sorted(self.split_sets.items()):
            for split, info in sorted(entry.splits.items()):
                yield set_name, split, info

    def shard(self, split_set: str, name: str) -> ShardInfo | None:
        """The entry of shard ``name`` in folder ``split_set``, if the manifest lists it."""
        entry = self.split_sets.get(split_set)
        return next((s for info in (entry.splits.values() if entry else ()) for s in info.shards
                     if s.name == name), None)

    @classmethod
    def from_json(cls, data: object, where: object) -> "Manifest":
        """The manifest in parsed json ``data`` (read from ``where``), checked."""
        if isinstance(data, dict) and data.get("format_version") != schema.FORMAT_VERSION:
            raise ManifestError(f"{where}: format_version {data.get('format_version')!r}, this "
                                f"mvitac reads {schema.FORMAT_VERSION}")
        try:
            manifest = _parse(data)
        except _Bad as bad:
            raise ManifestError(f"{where}: not a manifest mvitac can read: {bad}") from None
        _check_names(manifest, where)
        return manifest


def _parse(data: object) -> Manifest:
    if not isinstance(data, dict):
        raise _Bad(f"it is a json {type(data).__name__}, not an object")
    for name in ("dataset", "tool_version"):
        if not isinstance(data.get(name), str):
            raise _Bad(f"it has no {name!r} string")
    if not _strings(data.get("fields")):
        raise _Bad("it has no 'fields' list")
    if not isinstance(data.get("options"), dict):
        raise _Bad("it has no 'options' object")
    labels = data.get("labels")
    if not isinstance(labels, dict) or not all(_strings(v) for v in labels.values()):
        raise _Bad("its 'labels' is not an object of lists of names")
    skipped = data.get("skipped", {})
    counts = skipped.get("counts", {}) if isinstance(skipped, dict) else None
    if not isinstance(counts, dict) or not all(_count(n) for n in counts.values()):
        raise _Bad("its 'skipped' is not an object with 'counts' of numbers")
    if not isinstance(data.get("split_sets"), dict):
        raise _Bad("it has no 'split_sets' object")
    return Manifest(
        data["dataset"], data["tool_version"], tuple(data["fields"]),
        {k: tuple(v) for k, v in labels.items()}, data["options"],
        {name: SplitSet.parse(name, entry) for name, entry in data["split_sets"].items()},
        dict(counts), dict(skipped.get("examples", {})), list(data.get("sources", [])),
        tuple(data.get("notes", [])), data.get("parts"),
        {k: v for k, v in data.items() if k not in ENGINE_KEYS}, data.get("tool", "mvitac"))


def _check_names(manifest: Manifest, where: object) -> None:
    """Split-set, split and shard names become paths: each must name something inside the
    dataset folder."""
    for set_name, entry in manifest.split_sets.items():
        names = [("the split set", set_name)] + [("the split", s) for s in entry.splits]
        names += [("the shard", s.name) for info in entry.splits.values() for s in info.shards]
        for what, name in names:
            if not is_plain_name(name):
                raise UnsafeNameError(f"{where} names {what} {name!r}, which is not a plain name "
                                      "inside the dataset folder: refusing to use it")
