"""What every reader receives (``resolve`` makes them): a ``ShardSet``, shards each with what its
manifest vouches for, or a ``Split`` of a dataset folder."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from . import schema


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
    dataset_dir: Path | None = None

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

    dataset_dir: Path = field(default=Path("."))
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
