"""``mvitac publish DATASET_DIR DEST``: a converted dataset folder copied to ``s3://…``, ``gs://…``
or ``hf://datasets/<user>/<repo>[/<path>]``, and the copy checked against the manifest.

The order keeps the manifest the commit record, as on a local disk: the shards, the wids
indexes, the card and ``croissant.json`` go first; then every shard is read back and checked
(size and sha256, ``RemoteShardStream``) and every other file compared byte for byte; only then
is ``manifest.json`` uploaded (and read back). Until then a reader of DEST finds no manifest
and reads nothing. A second run after an interruption uploads only what is not there yet with
its size; a DEST that holds another dataset's manifest is refused (published files never
change). Calandra's licence (CC BY-NC-ND 4.0) limits redistribution of the converted shards,
so publishing them needs ``accept_calandra_licence``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ..errors import FolderBusyError, LicenceError, ManifestError, RemoteError, RemoteNotFoundError
from ..runtime.lock import holder
from . import schema
from .card import build_card
from .croissant import CROISSANT, build_croissant
from .manifest import read_manifest
from .model import Manifest
from .remote import filesystem, join_url, read_remote_bytes, retried, scheme_of
from .remote_stream import RemoteShardStream
from .resolve import resolve_splits
from .wids_index import wids_index

CALANDRA_FLAG = "--i-accept-calandra-licence"
CALANDRA_TERMS = (
    "the Calandra grasping data is CC BY-NC-ND 4.0: NoDerivatives allows sharing only the data "
    "as released, and these shards are re-encoded and re-packed; publish them only where the "
    "licensors allow it (e.g. a private bucket of your own group, non-commercial), and say so "
    f"with {CALANDRA_FLAG}")


@dataclass
class Published:
    dest: str
    uploaded: int  # files
    kept: int  # already there with their size (an earlier, interrupted run)
    bytes: int  # uploaded
    verified: int  # files checked after the upload (every file)


def _derived_files(dataset_dir: Path, manifest: Manifest) -> dict[str, bytes]:
    """The files made from the manifest, as they must be (relative path -> expected content)."""
    expected = {schema.CARD: build_card(manifest).encode(),
                CROISSANT: build_croissant(manifest)}
    for split in resolve_splits(dataset_dir, manifest):
        expected[split.wids_index.relative_to(dataset_dir).as_posix()] = wids_index(split)
    return expected


def _check_derived(dataset_dir: Path, manifest: Manifest) -> list[str]:
    """The card, croissant.json and the wids indexes exist and match the manifest; their
    relative paths."""
    derived = _derived_files(dataset_dir, manifest)
    for rel, wanted in derived.items():
        path = dataset_dir / rel
        try:
            data = path.read_bytes()
            same = data == wanted if isinstance(wanted, bytes) else json.loads(data) == wanted
        except (OSError, ValueError):
            same = False
        if not same:
            raise ManifestError(f"{path} is missing or differs from the manifest: run 'mvitac "
                                f"index {dataset_dir}' first, which writes it from the manifest")
    return list(derived)


def _plan(dataset_dir: Path, manifest: Manifest) -> list[tuple[str, dict | None]]:
    """(relative path, its manifest entry for a shard) of every file but the manifest."""
    shards = [(f"{split.split_set}/{shard.path.name}",
               {"bytes": shard.bytes, "sha256": shard.sha256})
              for split in resolve_splits(dataset_dir, manifest) for shard in split.shards]
    return shards + [(rel, None) for rel in _check_derived(dataset_dir, manifest)]


def _remote_manifest(dest: str) -> bytes | None:
    try:
        return read_remote_bytes(join_url(dest, schema.MANIFEST))
    except RemoteNotFoundError:
        return None


def _remote_size(fs, path: str, url: str) -> int | None:
    try:
        return retried("asking for its size", url, lambda: fs.size(path))
    except FileNotFoundError:
        return None


def _upload(fs, local: Path, remote: str, url: str) -> None:
    retried("uploading", url, lambda: fs.put_file(str(local), remote))


def _verify(url: str, local: Path, shard: dict | None) -> None:
    if shard is not None:
        with RemoteShardStream(url, size=shard["bytes"] or None, sha256=shard["sha256"]) as s:
            s.finish()
    elif read_remote_bytes(url) != local.read_bytes():
        raise RemoteError(f"{url}: the uploaded copy differs from {local}")


def publish(dataset_dir: Path, dest: str, *, accept_calandra_licence: bool = False,
            progress: Callable[[int], None] | None = None) -> Published:
    """Upload ``dataset_dir`` to ``dest`` and verify it (above); ``progress(n)`` after each
    file with its size."""
    dataset_dir = Path(dataset_dir)
    local_manifest = (dataset_dir / schema.MANIFEST).read_bytes() if \
        (dataset_dir / schema.MANIFEST).is_file() else None
    writer = holder(dataset_dir)
    if writer is not None:  # it may replace the generation being uploaded
        raise FolderBusyError(f"not publishing {dataset_dir}: {writer.describe()} is in progress; "
                              "publish after it finishes")
    manifest = read_manifest(dataset_dir)  # a folder mid-conversion is refused here
    if manifest.dataset == "calandra" and not accept_calandra_licence:
        raise LicenceError(f"not publishing {dataset_dir}: {CALANDRA_TERMS}")
    if scheme_of(dest) not in ("s3", "gs", "hf"):
        raise RemoteError(f"{dest}: publish to s3://, gs:// or hf://datasets/<user>/<repo> (an "
                          "https:// server is read-only to mvitac; copy the folder there as-is)")
    plan = _plan(dataset_dir, manifest)
    dest = dest.rstrip("/")
    fs, root = filesystem(dest)
    fs.invalidate_cache()  # sizes from the server, not from a listing cached earlier
    there = _remote_manifest(dest)
    if there is not None and there != local_manifest:
        raise RemoteError(f"{dest} already holds a dataset whose manifest.json differs from "
                          f"{dataset_dir}'s: published files never change, publish to a new folder")
    result = Published(dest, 0, 0, 0, 0)
    for rel, shard in plan:
        local, remote = dataset_dir / rel, f"{root.rstrip('/')}/{rel}"
        size = local.stat().st_size
        if _remote_size(fs, remote, join_url(dest, rel)) == size:
            result.kept += 1
        else:
            _upload(fs, local, remote, join_url(dest, rel))
            result.uploaded, result.bytes = result.uploaded + 1, result.bytes + size
        if progress:
            progress(size)
    for rel, shard in plan:  # read back before the manifest makes the copy a dataset
        _verify(join_url(dest, rel), dataset_dir / rel, shard)
        result.verified += 1
    if there is None:
        _upload(fs, dataset_dir / schema.MANIFEST, f"{root.rstrip('/')}/{schema.MANIFEST}",
                join_url(dest, schema.MANIFEST))
        result.uploaded += 1
        result.bytes += len(local_manifest or b"")
    _verify(join_url(dest, schema.MANIFEST), dataset_dir / schema.MANIFEST, None)
    result.verified += 1
    return result
