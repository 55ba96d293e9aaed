"""Dataset folders at URLs, resolved from their manifests as local ones are (``resolve``): the
manifest is read remotely, and every shard's URL is the folder's URL joined with the split set's and
the shard's names from the manifest (checked to be plain names: never a path, never a ``pipe:``
command), each with the count, size and sha256 that the manifest vouches for. Object stores cannot
be listed like a disk (and HTTP servers not at all), so a glob or a split-set folder at a URL is
matched against the names its manifest lists."""

from __future__ import annotations

import fnmatch

from ..errors import ManifestError, RemoteNotFoundError, UnlistedShardError
from . import schema
from .manifest import parse_manifest
from .model import Manifest, Shard
from .remote import join_url, read_remote_bytes

GLOB = "*?["


def read_remote_manifest(folder: str) -> Manifest:
    """The manifest of the dataset folder at ``folder``, checked as a local one is."""
    url = join_url(folder, schema.MANIFEST)
    try:
        data = read_remote_bytes(url)
    except RemoteNotFoundError:
        raise ManifestError(f"no {schema.MANIFEST} at {folder} (not a dataset folder, or its "
                            "upload is not finished: 'mvitac publish' writes it last)") from None
    return parse_manifest(data, url)


class RemoteManifests:
    """The manifests of the dataset folders that shard URLs lie in, each read once."""

    def __init__(self):
        self._read: dict[str, Manifest | None] = {}

    def of(self, folder: str) -> Manifest | None:
        """The manifest at ``folder``; None when there is none (a URL outside a dataset folder)."""
        if folder not in self._read:
            try:
                self._read[folder] = read_remote_manifest(folder)
            except ManifestError as error:
                if not str(error).startswith(f"no {schema.MANIFEST} at "):
                    raise  # there, but not a manifest: refuse rather than read unchecked
                self._read[folder] = None
        return self._read[folder]

    def expand(self, url: str) -> list[str] | None:
        """A glob (``…/official/material_train-*.tar``) or a split-set folder (``…/official/``)
        at a URL → the listed shards it names, sorted; None for a URL that names one shard."""
        folder, set_name, pattern = _parts(url.rstrip("/") + ("/*.tar" if url.endswith("/") else ""))
        if not any(c in pattern for c in GLOB):
            return None
        manifest = self.of(folder)
        if manifest is None or set_name not in manifest.split_sets:
            raise FileNotFoundError(f"{url}: a URL can be globbed only inside a split-set folder "
                                    f"of a dataset folder (<folder>/<split-set>/<pattern>), and "
                                    f"{join_url(folder, schema.MANIFEST)} lists no split set "
                                    f"{set_name!r}")
        names = sorted({s.name for info in manifest.split_sets[set_name].splits.values()
                        for s in info.shards if fnmatch.fnmatchcase(s.name, pattern)})
        return [join_url(folder, set_name, name) for name in names]

    def shard(self, url: str) -> Shard:
        """The shard at ``url`` as its dataset's manifest lists it; unlisted (nothing known)
        outside a dataset folder; ``UnlistedShardError`` inside one that does not list it."""
        folder, set_name, name = _parts(url)
        manifest = self.of(folder) if folder else None
        if manifest is None:
            return Shard(url)
        entry = manifest.split_sets.get(set_name)
        for s in (s for info in (entry.splits.values() if entry else ()) for s in info.shards):
            if s.name == name:
                return Shard(url, s.count, s.bytes, s.sha256, manifest.dataset, folder)
        raise UnlistedShardError(f"{url} is not listed in {join_url(folder, schema.MANIFEST)}: "
                                 "it is no part of the dataset there; pass the shards it lists")


def _parts(url: str) -> tuple[str, str, str]:
    """``<folder>/<split-set>/<name>`` → the three ("" for a folder the URL is too short for)."""
    scheme, _, path = url.partition("://")
    pieces = path.rsplit("/", 2)
    if len(pieces) < 3 or not pieces[0]:
        return "", "", pieces[-1]
    return f"{scheme}://{pieces[0]}", pieces[1], pieces[2]
