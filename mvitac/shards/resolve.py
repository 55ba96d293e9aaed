"""One split of a dataset folder, resolved from its manifest: shard paths, counts and sha256.

Everything that reads a split (the public ``mvitac.data`` API, the trainer, the probe, ``validate``
and ``inspect``) goes through ``resolve_split``, so split names are checked in one place (with an
error that lists the valid ones) and counts and hashes come from the manifest, which vouches for
them, instead of being rescanned. Split-set names are accepted with ``-`` or ``_`` (``by-video``
is ``by_video``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

from ..errors import UnknownSplitError, UnlistedShardError, UnsafeNameError
from . import schema
from .urls import is_remote


def is_plain_name(name: object) -> bool:
    """A name of a file or folder directly inside a folder: no folder part, not ``.``/``..``."""
    return (isinstance(name, str) and bool(name) and name not in (".", "..")
            and not any(c in name for c in "/\\\0"))


def plain_name(name: object, what: str, dataset_dir: Path) -> str:
    """``name`` if it names something inside the dataset folder (no folder part, not ``..``):
    a manifest is data from whoever made the folder, and its names become paths."""
    if not is_plain_name(name):
        raise UnsafeNameError(f"{dataset_dir}/manifest.json names {what} {name!r}, which is not a "
                              "plain name inside the dataset folder: refusing to use it")
    return name


@dataclass(frozen=True)
class Shard:
    path: Path
    count: int
    bytes: int
    sha256: str


@dataclass(frozen=True)
class Split:
    """One split as its manifest describes it. ``shards`` are in manifest order."""

    dataset_dir: Path
    dataset: str  # "tag" or "calandra"
    split_set: str  # the on-disk name, e.g. "by_video"
    split: str
    shards: tuple[Shard, ...]
    episodes: int

    @property
    def count(self) -> int:
        return sum(s.count for s in self.shards)

    @property
    def paths(self) -> list[Path]:
        return [s.path for s in self.shards]

    @property
    def urls(self) -> list[str]:
        return [str(s.path) for s in self.shards]

    @property
    def wids_index(self) -> Path:
        return schema.wids_index_path(self.dataset_dir, self.split_set, self.split)

    @property
    def name(self) -> str:
        return f"{self.split_set}/{self.split}"


def normalise(name: str) -> str:
    """The spelling-independent form of a split-set name (``by-video`` and ``by_video`` agree)."""
    return name.replace("-", "_")


def split_set_name(manifest: dict, name: str, where: object = "") -> str:
    """The on-disk name of split set ``name`` (either spelling), or a clear error."""
    sets = manifest["split_sets"]
    if name in sets:
        return name
    matches = [s for s in sets if normalise(s) == normalise(name)]
    if len(matches) == 1:
        return matches[0]
    place = f" in {where}" if where else ""
    raise UnknownSplitError(f"no split set {name!r}{place}; it has: {', '.join(sorted(sets)) or 'none'}")


def resolve_split(dataset_dir: Path, split_set: str, split: str, manifest: dict | None = None) -> Split:
    """The split ``split_set/split`` of ``dataset_dir`` (its manifest is read unless given)."""
    from .manifest import read_manifest

    dataset_dir = Path(dataset_dir)
    manifest = read_manifest(dataset_dir) if manifest is None else manifest
    set_name = split_set_name(manifest, split_set, dataset_dir)
    splits = manifest["split_sets"][set_name]["splits"]
    if split not in splits:
        raise UnknownSplitError(f"no split {split!r} in {dataset_dir}/{set_name}; it has: "
                                f"{', '.join(sorted(splits))}")
    info = splits[split]
    plain_name(set_name, "the split set", dataset_dir)
    plain_name(split, "the split", dataset_dir)
    directory = schema.shard_set_dir(dataset_dir, set_name)
    shards = tuple(Shard(directory / plain_name(s["name"], "the shard", dataset_dir), s["count"],
                         s.get("bytes", 0), s["sha256"]) for s in info["shards"])
    return Split(dataset_dir, manifest["dataset"], set_name, split, shards, info.get("episodes", 0))


def shard_paths(dataset_dir: Path, manifest: dict, split_set: str, split: str) -> list[Path]:
    """Paths of one split's shards, in manifest order (``resolve_split`` gives counts and sha256
    too; a wrong name is an ``UnknownSplitError`` listing the valid ones)."""
    return resolve_split(dataset_dir, split_set, split, manifest).paths


def resolve_splits(dataset_dir: Path, manifest: dict) -> Iterator[Split]:
    """Every split of the dataset, sorted by split set and split."""
    for set_name, entry in sorted(manifest["split_sets"].items()):
        for split in sorted(entry["splits"]):
            yield resolve_split(dataset_dir, set_name, split, manifest)


def shards_of_urls(urls: Sequence[str]) -> list[Shard | None]:
    """For each local shard path, what its dataset's manifest says about it (count, sha256), or
    None where no manifest lists it (a loose tar, a URL, a renamed file). The manifest of a shard
    ``D/<split-set>/<name>.tar`` is ``D/manifest.json``."""
    return [shard for _, shard, _ in _lookup(urls)]


def dataset_of_urls(urls: Sequence[str]) -> dict[str, str]:
    """``{dataset name: dataset folder}`` of the manifests that list any of ``urls``."""
    out: dict[str, str] = {}
    for manifest, shard, dataset_dir in _lookup(urls):
        if shard is not None:
            out.setdefault(manifest["dataset"], str(dataset_dir))
    return out


def _lookup(urls: Sequence[str]) -> list[tuple[dict | None, Shard | None, Path | None]]:
    """(manifest, its entry for the url, the dataset folder) per url. Raises FileNotFoundError
    for a shard of a dataset folder whose first conversion is in progress or was interrupted,
    and ``UnlistedShardError`` for one in a dataset folder that its manifest does not list:
    either may be of another generation than the manifest's."""
    manifests: dict[Path, dict | None] = {}
    found = []
    for url in urls:
        if is_remote(url):
            found.append((None, None, None))
            continue
        # as given made absolute ("train-*.tar" run in the split-set folder), else where a
        # symlink points (a folder of links to shards)
        inside = None
        for where in dict.fromkeys((Path(os.path.abspath(url)), Path(url).resolve())):
            dataset_dir = where.parent.parent
            manifest = _manifest_of(dataset_dir, manifests)
            shard = _listed(manifest, where, Path(url))
            if shard is not None:
                break
            inside = inside or (dataset_dir if manifest is not None else None)
        if shard is None and inside is not None:
            raise UnlistedShardError(f"{url} is not listed in {inside / schema.MANIFEST}: a "
                                     "conversion in progress is writing it or left it behind, "
                                     "so it is no part of the dataset; pass the shards the "
                                     "manifest lists (wait for a conversion to finish)")
        found.append((manifest, shard, dataset_dir))
    return found


def _manifest_of(dataset_dir: Path, manifests: dict[Path, dict | None]) -> dict | None:
    from .manifest import conversion_unfinished, read_manifest

    if dataset_dir not in manifests:
        try:
            manifests[dataset_dir] = read_manifest(dataset_dir)
        except (FileNotFoundError, ValueError, OSError):
            if conversion_unfinished(dataset_dir):
                raise
            manifests[dataset_dir] = None
    return manifests[dataset_dir]


def _listed(manifest: dict | None, where: Path, path: Path) -> Shard | None:
    """The manifest's entry for the shard at ``where`` (absolute), as a Shard at ``path``."""
    if manifest is None:
        return None
    entry = manifest["split_sets"].get(where.parent.name)
    for info in (entry or {}).get("splits", {}).values():
        for s in info["shards"]:
            if s["name"] == where.name:
                return Shard(path, s["count"], s.get("bytes", 0), s["sha256"])
    return None


def manifest_count(urls: Sequence[str]) -> int | None:
    """Samples in ``urls`` as their manifests record them; None unless a manifest lists every one
    (then the caller counts some other way)."""
    shards = shards_of_urls(urls)
    return None if not shards or any(s is None for s in shards) else sum(s.count for s in shards)
