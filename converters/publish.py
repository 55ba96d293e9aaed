"""Publishing a generation of a dataset folder: commit its manifest, then drop what no manifest lists.

Shards are named by their content (``schema.shard_name``), so a conversion writes the new
generation's shards beside the published ones without touching them; ``manifest.json`` switches
readers from one generation to the next in one atomic rename. Only then do the files that no
manifest of the folder lists any more go: earlier generations' shards, the indexes of splits no
longer made, temporaries of killed runs. A reader still reading the old generation either finishes
the shards it has open or stops with one line (``mvitac.shards.generation``), never reads a mix.
The caller holds the folder (``mvitac.runtime.lock``): nobody else writes it meanwhile.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

from mvitac.shards import Manifest, schema
from mvitac.shards.croissant import write_croissant
from mvitac.shards.manifest import load_manifest_file, write_card, write_manifest
from mvitac.shards.tario import TMP_PREFIX
from mvitac.shards.wids_index import write_wids_indexes

PART_MANIFESTS = "manifest.part-*-of-*.json"


def commit_manifest(dataset_dir: Path, manifest: dict, name: str, *, whole: bool,
                    drop_parts: bool = False) -> Manifest:
    """Write ``name`` (atomically): the generation is published from this instant. For a whole
    dataset (``whole``: a whole run or a merge) the card, croissant.json and wids indexes follow
    it, so that they never name shards no manifest lists, and then the earlier generations go; ``drop_parts``
    also retires the job-array parts' manifests (a whole run replaces what parts wrote).
    Returns the manifest as readers will read it."""
    dataset_dir = Path(dataset_dir)
    typed = Manifest.from_json(manifest, dataset_dir / name)  # checked before anything is written
    write_manifest(dataset_dir, manifest, name)
    if whole:
        write_readers_files(dataset_dir, typed)
        prune(dataset_dir, drop_parts=drop_parts)
    return typed


def write_readers_files(dataset_dir: Path, manifest: Manifest) -> None:
    """The files derived from a whole dataset's manifest: its card, croissant.json, wids indexes."""
    write_card(dataset_dir, manifest)
    write_croissant(dataset_dir, manifest)
    write_wids_indexes(dataset_dir, manifest)


def manifests_here(dataset_dir: Path) -> list[Path]:
    dataset_dir = Path(dataset_dir)
    return [p for p in [dataset_dir / schema.MANIFEST, *sorted(dataset_dir.glob(PART_MANIFESTS))]
            if p.is_file()]


def listed_files(dataset_dir: Path) -> set[str] | None:
    """Every shard and wids index (``<split-set>/<name>``) that a manifest of the folder lists;
    None when one of them cannot be read (then nothing can be known to be unlisted)."""
    keep: set[str] = set()
    for path in manifests_here(dataset_dir):
        try:
            manifest = load_manifest_file(path)
        except (OSError, ValueError):
            return None
        for set_name, split, info in manifest.splits():
            keep.add(f"{set_name}/{split}{schema.WIDS_INDEX_SUFFIX}")
            keep.update(f"{set_name}/{s.name}" for s in info.shards)
    return keep


def _ours(name: str) -> bool:
    """A file a conversion writes in a split-set folder (a shard of any format, a wids index, a
    temporary); anything else there is left alone."""
    return (schema.SHARD_RE.match(name) is not None or name.endswith(schema.WIDS_INDEX_SUFFIX)
            or name.startswith(TMP_PREFIX))


def prune(dataset_dir: Path, drop_parts: bool = False) -> list[Path]:
    """Remove what no manifest of ``dataset_dir`` lists; returns the removed paths."""
    dataset_dir = Path(dataset_dir)
    if drop_parts:
        for path in dataset_dir.glob(PART_MANIFESTS):
            path.unlink()
    keep = listed_files(dataset_dir)
    if keep is None:
        return []
    removed = []
    for folder in sorted(p for p in dataset_dir.iterdir() if p.is_dir()):
        if folder.name.startswith("."):  # staging, and nothing a reader reads
            continue
        for path in sorted(folder.iterdir()):
            if path.is_file() and _ours(path.name) and f"{folder.name}/{path.name}" not in keep:
                path.unlink()
                removed.append(path)
        with contextlib.suppress(OSError):  # only an emptied folder goes
            folder.rmdir()
    # temporaries of killed runs; the hidden manifest copies that format 1 retracted
    for path in [*dataset_dir.glob(f"{TMP_PREFIX}*"), *dataset_dir.glob(".manifest*.retracted")]:
        path.unlink(missing_ok=True)
        removed.append(path)
    return removed


def previous_shards(dataset_dir: Path) -> dict:
    """``{(split set, split): {shard place: ShardInfo}}`` of the format-2 shards that the folder's
    manifests list: a rerun keeps those whose plan and bytes are unchanged."""
    found: dict = {}
    for path in manifests_here(dataset_dir):
        try:
            manifest = load_manifest_file(path)
        except (OSError, ValueError):  # unreadable: its shards are written again
            continue
        for set_name, split, info in manifest.splits():
            places = found.setdefault((set_name, split), {})
            for shard in info.shards:
                stem = schema.stem_of(shard.name)
                if stem is not None:
                    places.setdefault(stem, shard)
    return found
