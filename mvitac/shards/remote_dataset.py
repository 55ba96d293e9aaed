"""A dataset folder at a URL, resolved from its manifest as a local one is: the manifest is read
remotely, and every shard's URL is the folder's URL joined with the split set's and the shard's
names from the manifest (checked to be plain names: never a path, never a ``pipe:`` command),
each with the count, size and sha256 that the manifest vouches for."""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import ManifestError, RemoteNotFoundError
from . import schema
from .manifest import parse_manifest
from .model import Manifest
from .remote import join_url, read_remote_bytes
from .remote_stream import RemoteShardStream


@dataclass(frozen=True)
class RemoteShard:
    url: str
    count: int
    bytes: int
    sha256: str

    def open(self) -> RemoteShardStream:
        return RemoteShardStream(self.url, size=self.bytes or None, sha256=self.sha256)


@dataclass(frozen=True)
class RemoteSplit:
    folder: str  # the dataset folder's URL
    dataset: str
    split_set: str
    split: str
    shards: tuple[RemoteShard, ...]

    @property
    def count(self) -> int:
        return sum(s.count for s in self.shards)

    @property
    def urls(self) -> list[str]:
        return [s.url for s in self.shards]

    @property
    def name(self) -> str:
        return f"{self.split_set}/{self.split}"


def read_remote_manifest(folder: str) -> Manifest:
    """The manifest of the dataset folder at ``folder``, checked as a local one is."""
    url = join_url(folder, schema.MANIFEST)
    try:
        data = read_remote_bytes(url)
    except RemoteNotFoundError:
        raise ManifestError(f"no {schema.MANIFEST} at {folder} (not a dataset folder, or its "
                            "upload is not finished: 'mvitac publish' writes it last)") from None
    return parse_manifest(data, url)


def resolve_remote_split(folder: str, split_set: str, split: str,
                         manifest: Manifest | None = None) -> RemoteSplit:
    """The split ``split_set/split`` of the dataset folder at ``folder``."""
    manifest = read_remote_manifest(folder) if manifest is None else manifest
    set_name = manifest.split_set_name(split_set, folder)
    info = manifest.split(set_name, split, folder)  # names checked plain by the manifest
    shards = tuple(RemoteShard(join_url(folder, set_name, s.name), s.count, s.bytes, s.sha256)
                   for s in info.shards)
    return RemoteSplit(folder.rstrip("/"), manifest.dataset, set_name, split, shards)
