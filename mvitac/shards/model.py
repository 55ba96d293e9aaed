"""The model of a dataset: the typed ``Manifest`` (``manifest.json``, docs/shards.md, parsed and
checked once: it is data from whoever made the folder, so ``from_json`` checks all a reader relies
on, names that become paths included, and raises one ``ManifestError`` naming the first thing
wrong) and what every reader receives, made by ``resolve``: a ``ShardSet``, shards each with what
its manifest vouches for, or a ``Split`` of a dataset folder."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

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


def _need(ok: bool, problem: str) -> None:
    if not ok:
        raise _Bad(problem)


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


@dataclass(frozen=True)
class SplitInfo:
    count: int
    episodes: int
    episode_ids: tuple[str, ...]
    shards: tuple[ShardInfo, ...]


@dataclass(frozen=True)
class SplitSet:
    splits: dict[str, SplitInfo]
    disjoint: tuple[tuple[str, str], ...] = ()  # pairs of splits that share no episode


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
        matches = [s for s in self.split_sets if normalise(s) == normalise(name)]
        if name in self.split_sets or len(matches) == 1:
            return name if name in self.split_sets else matches[0]
        raise UnknownSplitError(f"no split set {name!r}{f' in {where}' if where else ''}; it "
                                f"has: {', '.join(sorted(self.split_sets)) or 'none'}")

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

    @classmethod
    def from_json(cls, data: object, where: object) -> "Manifest":
        """The manifest in parsed json ``data`` (read from ``where``), checked."""
        if isinstance(data, dict) and data.get("format_version") not in schema.READABLE_FORMATS:
            raise ManifestError(f"{where}: format_version {data.get('format_version')!r}, this "
                                f"mvitac reads {' and '.join(map(str, schema.READABLE_FORMATS))}")
        try:
            manifest = _manifest(data)
        except _Bad as bad:
            raise ManifestError(f"{where}: not a manifest mvitac can read: {bad}") from None
        for set_name, entry in manifest.split_sets.items():  # names that become paths
            names = [("the split set", set_name)] + [("the split", s) for s in entry.splits]
            names += [("the shard", s.name) for info in entry.splits.values() for s in info.shards]
            for what, name in names:
                if not is_plain_name(name):
                    raise UnsafeNameError(f"{where} names {what} {name!r}, which is not a plain "
                                          "name inside the dataset folder: refusing to use it")
        return manifest


def _shard(data: object, where: str) -> ShardInfo:
    _need(isinstance(data, dict) and isinstance(data.get("name"), str) and _count(data.get("count"))
          and isinstance(data.get("sha256"), str) and _count(data.get("bytes", 0)),
          f"split {where} lists a shard without a name, count and sha256: {str(data)[:80]}")
    return ShardInfo(data["name"], data["count"], data.get("bytes", 0), data["sha256"],
                     data.get("plan"))


def _split(data: object, where: str) -> SplitInfo:
    _need(isinstance(data, dict) and _count(data.get("count")), f"split {where} has no 'count'")
    _need(_count(data.get("episodes", 0)) and _strings(data.get("episode_ids", [])),
          f"split {where} has an 'episodes' that is no number or 'episode_ids' that is no list")
    _need(isinstance(data.get("shards"), list), f"split {where} has no 'shards' list")
    return SplitInfo(data["count"], data.get("episodes", 0), tuple(data.get("episode_ids", [])),
                     tuple(_shard(s, where) for s in data["shards"]))


def _split_set(name: str, data: object) -> SplitSet:
    splits = data.get("splits") if isinstance(data, dict) else None
    _need(isinstance(splits, dict), f"split set {name!r} has no 'splits' object")
    disjoint = data.get("disjoint", [])
    _need(isinstance(disjoint, list) and all(_strings(p) and len(p) == 2 for p in disjoint),
          f"split set {name!r} has a 'disjoint' that is no list of split pairs")
    unknown = sorted({s for pair in disjoint for s in pair} - set(splits))
    _need(not unknown, f"split set {name!r} declares disjoint a split it does not hold: "
                       f"{', '.join(map(repr, unknown))}")  # such a rule checks nothing
    return SplitSet({split: _split(info, f"{name}/{split}") for split, info in splits.items()},
                    tuple((a, b) for a, b in disjoint))


def _manifest(data: object) -> Manifest:
    _need(isinstance(data, dict), f"it is a json {type(data).__name__}, not an object")
    for name in ("dataset", "tool_version"):
        _need(isinstance(data.get(name), str), f"it has no {name!r} string")
    _need(_strings(data.get("fields")), "it has no 'fields' list")
    _need(isinstance(data.get("options"), dict), "it has no 'options' object")
    labels = data.get("labels")
    _need(isinstance(labels, dict) and all(_strings(v) for v in labels.values()),
          "its 'labels' is not an object of lists of names")
    skipped = data.get("skipped", {})
    counts = skipped.get("counts", {}) if isinstance(skipped, dict) else None
    _need(isinstance(counts, dict) and all(_count(n) for n in counts.values()),
          "its 'skipped' is not an object with 'counts' of numbers")
    _need(isinstance(data.get("split_sets"), dict), "it has no 'split_sets' object")
    return Manifest(
        data["dataset"], data["tool_version"], tuple(data["fields"]),
        {k: tuple(v) for k, v in labels.items()}, data["options"],
        {name: _split_set(name, entry) for name, entry in data["split_sets"].items()},
        dict(counts), dict(skipped.get("examples", {})), list(data.get("sources", [])),
        tuple(data.get("notes", [])), data.get("parts"),
        {k: v for k, v in data.items() if k not in ENGINE_KEYS}, data.get("tool", "mvitac"))


def is_remote(url: str | os.PathLike) -> bool:
    """A URL with a scheme or a ``pipe:`` command (opened by WebDataset; it cannot be listed,
    hashed or matched to a manifest), not a local path."""
    return "://" in str(url) or str(url).startswith("pipe:")


@dataclass(frozen=True)
class Shard:
    url: str  # a local path or a URL
    count: int | None = None  # samples; None: unknown (a URL no manifest lists)
    bytes: int | None = None  # file size its manifest records (None: unlisted)
    sha256: str | None = None
    dataset: str | None = None  # the dataset of the manifest that lists it
    dataset_dir: Path | str | None = None  # a URL (text) for a dataset folder at one

    @property
    def listed(self) -> bool:
        """A manifest lists it: its size, count and sha256 are the manifest's."""
        return self.dataset is not None

    @property
    def path(self) -> Path:
        return Path(self.url)


@dataclass(frozen=True)
class ShardSet:
    """Shards in reading order."""

    shards: tuple[Shard, ...]

    @property
    def count(self) -> int | None:
        """Samples in all shards; None when some shard's count is unknown."""
        counts = [s.count for s in self.shards]
        return None if None in counts else sum(counts)

    @property
    def urls(self) -> list[str]:
        return [s.url for s in self.shards]

    @property
    def datasets(self) -> dict[str, Path]:
        """``{dataset: folder}`` of the manifests that list any of the shards."""
        return {s.dataset: s.dataset_dir for s in self.shards if s.listed}

    @property
    def name(self) -> str:
        return f"{len(self.shards)} shards"


@dataclass(frozen=True)
class Split(ShardSet):
    """One split as its manifest describes it; ``shards`` in manifest order."""

    dataset_dir: Path | str = field(default=Path("."))  # a URL (text) for a remote folder
    dataset: str = ""  # "tag" or "calandra"
    split_set: str = ""  # the on-disk name, e.g. "by_video"
    split: str = ""
    episodes: int = 0
    fields: tuple[str, ...] = ()  # the manifest's: every sample holds exactly these

    @property
    def wids_index(self) -> Path:
        return schema.wids_index_path(self.dataset_dir, self.split_set, self.split)

    @property
    def name(self) -> str:
        return f"{self.split_set}/{self.split}"
