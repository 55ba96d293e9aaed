"""What every reader receives: a ``ShardSet`` (shards, each with what its manifest vouches for)
or a ``Split`` of a dataset folder, resolved once, at the boundary, from what a user names: a
folder and a split (names checked by ``Manifest.split``), or shard paths, globs, folders and URLs.
A shard path is looked up in its dataset folder's manifest (``D/<split-set>/<name>.tar`` →
``D/manifest.json``; as given made absolute, else where a symlink points); a shard none lists is
"unlisted" (a local tar's count from its headers, a URL's unknown). A dataset folder at a URL
(``https://``, ``s3://``, ``gs://``, ``hf://datasets/``) resolves the same way through its remote
manifest (``remote_dataset``).
"""

from __future__ import annotations

import glob
import os
from pathlib import Path
from typing import Iterable, Iterator

from ..errors import UnlistedShardError
from . import schema
from .manifest import conversion_unfinished, read_manifest
from .model import Manifest, Shard, ShardSet, Split, is_remote
from .remote import is_dataset_url, join_url
from .remote_dataset import GLOB, RemoteManifests, read_remote_manifest
from .tarread import scan_shard


def dataset_folder(folder: str | os.PathLike) -> Path | str:
    """A dataset folder as given: a local path, or a URL kept as text (a ``Path`` would fold
    ``https://`` into ``https:/``)."""
    return str(folder) if is_dataset_url(folder) else Path(folder)


def read_dataset_manifest(folder: str | os.PathLike) -> Manifest:
    """The manifest of a dataset folder, local or at a URL."""
    folder = dataset_folder(folder)
    return read_remote_manifest(folder) if isinstance(folder, str) else read_manifest(folder)


def resolve_split(dataset_dir: Path | str, split_set: str, split: str,
                  manifest: Manifest | None = None) -> Split:
    """The split ``split_set/split`` of ``dataset_dir``, local or at a URL (its manifest is read
    unless given)."""
    dataset_dir = dataset_folder(dataset_dir)
    manifest = read_dataset_manifest(dataset_dir) if manifest is None else manifest
    set_name = manifest.split_set_name(split_set, dataset_dir)
    info = manifest.split(set_name, split, dataset_dir)
    if isinstance(dataset_dir, str):
        urls = [join_url(dataset_dir.rstrip("/"), set_name, s.name) for s in info.shards]
        dataset_dir = dataset_dir.rstrip("/")
    else:
        urls = [str(schema.shard_set_dir(dataset_dir, set_name) / s.name) for s in info.shards]
    shards = tuple(Shard(url, s.count, s.bytes, s.sha256, manifest.dataset, dataset_dir)
                   for url, s in zip(urls, info.shards))
    return Split(shards, dataset_dir, manifest.dataset, set_name, split, info.episodes,
                 manifest.fields)


def resolve_splits(dataset_dir: Path, manifest: Manifest) -> Iterator[Split]:
    """Every split of the dataset, sorted by split set and split."""
    for set_name, split, _ in manifest.splits():
        yield resolve_split(dataset_dir, set_name, split, manifest)


def resolve_shards(specs: str | os.PathLike | Iterable[str]) -> ShardSet:
    """Shard paths, folders, globs, brace patterns or URLs → the ``ShardSet`` to read. A shard
    its dataset's manifest lists carries the manifest's count, size and sha256; a local tar no
    manifest lists, the count of its tar headers (read with every check); a URL, nothing. A
    shard of a folder whose first conversion is in progress or was interrupted is a
    FileNotFoundError, and one inside a dataset folder that its manifest does not list an
    ``UnlistedShardError``: either may be of another generation than the manifest's."""
    manifests: dict[Path, Manifest | None] = {}
    remote = RemoteManifests()
    shards = []
    for url in expand_urls(specs, remote):
        if is_dataset_url(url):
            shards.append(remote.shard(url))
            continue
        shard = None if is_remote(url) else _listed(url, manifests)
        if shard is None and not is_remote(url) and os.path.isfile(url):
            shard = Shard(url, len(scan_shard(Shard(url))))
        shards.append(shard or Shard(url))
    return ShardSet(tuple(shards))


def _listed(url: str, manifests: dict[Path, Manifest | None]) -> Shard | None:
    """The shard as its dataset's manifest lists it; None outside any dataset folder. One inside
    a dataset folder that its manifest does not list is refused (``UnlistedShardError``): a
    conversion in progress is writing it, or a killed one left it; another generation's."""
    inside = None
    for where in dict.fromkeys((Path(os.path.abspath(url)), Path(url).resolve())):
        dataset_dir = where.parent.parent
        if dataset_dir not in manifests:
            try:
                manifests[dataset_dir] = read_manifest(dataset_dir)
            except (FileNotFoundError, ValueError, OSError):
                if conversion_unfinished(dataset_dir):
                    raise
                manifests[dataset_dir] = None
        manifest = manifests[dataset_dir]
        entry = manifest.split_sets.get(where.parent.name) if manifest else None
        for s in (s for info in (entry.splits.values() if entry else ()) for s in info.shards):
            if s.name == where.name:
                return Shard(url, s.count, s.bytes, s.sha256, manifest.dataset, dataset_dir)
        inside = inside or (dataset_dir if manifest is not None else None)
    if inside is not None:
        raise UnlistedShardError(f"{url} is not listed in {inside / schema.MANIFEST}: a conversion "
                                 "in progress is writing it or left it behind, so it is no part "
                                 "of the dataset; pass the shards the manifest lists (wait for a "
                                 "conversion to finish)")
    return None


def expand_urls(specs: str | os.PathLike | Iterable[str],
                remote: RemoteManifests | None = None) -> list[str]:
    """Shard paths, directories (all ``*.tar`` inside), globs, brace patterns or URLs → a list.
    A glob or split-set folder at a dataset URL is matched against its manifest (``remote``)."""
    from braceexpand import braceexpand

    if isinstance(specs, (str, os.PathLike)):
        specs = [specs]
    remote = remote or RemoteManifests()
    urls: list[str] = []
    for spec in specs:
        for item in braceexpand(str(spec)):
            listed = remote.expand(item) if is_dataset_url(item) else None
            if listed is not None:
                urls.extend(listed)
            elif is_remote(item):
                urls.append(item)
            elif os.path.isdir(item):
                found = sorted(str(p) for p in Path(item).glob("*.tar"))
                hint = None if found else dataset_folder_hint(Path(item))
                if hint:
                    raise FileNotFoundError(hint)
                urls.extend(found)
            elif any(c in item for c in GLOB):
                urls.extend(sorted(glob.glob(item)))
            else:
                urls.append(item)
    if not urls:
        raise FileNotFoundError(f"no shards match {list(specs)!r}")
    return urls


def dataset_folder_hint(folder: Path) -> str | None:
    """The error for a dataset folder (or a folder of datasets) given where shards are expected:
    what is inside and an example of what to pass; None for any other folder."""
    if not (folder / schema.MANIFEST).is_file():
        inside = sorted(p.name for p in folder.iterdir() if (p / schema.MANIFEST).is_file())
        if not inside:
            return None
        return (f"{folder} holds dataset folders ({', '.join(n + '/' for n in inside)}), not shards; "
                f"pass one split's shards, e.g. '{folder}/{inside[0]}/<split-set>/<split>-*.tar'")
    try:
        splits = [(s, split) for s, split, _ in read_manifest(folder).splits()]
    except (OSError, ValueError):
        splits = []
    listed = "; ".join(f"{name}/ ({', '.join(sp for s, sp in splits if s == name)})"
                       for name in dict.fromkeys(s for s, _ in splits))
    example = next((f"{folder}/{s}/{split}-*.tar" for s, split in splits
                    if "train" in split.split("_")), f"{folder}/<split-set>/<split>-*.tar")
    return (f"{folder} is a dataset folder; its shards are in its split-set folders: "
            f"{listed or 'none listed'}. Pass one split's shards, e.g. '{example}'")
