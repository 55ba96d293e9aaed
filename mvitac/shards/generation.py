"""The generation a reader started with: the shards its dataset's manifest listed at that moment.

A conversion never rewrites a listed shard: shard names carry their content, the next generation is
written beside the published one, and the previous generation's shards are removed only after the
new manifest has replaced the old (``converters/publish.py``). A reader therefore reads exactly the
shards it started with, or finds one of them gone; then its dataset was converted again meanwhile,
and the reader stops with one line instead of carrying on with another generation's samples.

Every reader goes through ``tarread`` and ``pipeline.open_ahead``, which call ``reconverted`` /
``instead`` for a listed shard that is gone (validate too).
"""

from __future__ import annotations

from pathlib import Path

from ..errors import DatasetReconvertedError
from . import schema
from .model import is_remote


def reconverted(path: Path) -> DatasetReconvertedError | None:
    """For a shard of a dataset folder that is gone: the error saying the folder was converted
    again (its manifest no longer lists the shard); None when it still does (a shard lost some
    other way) or the folder has no readable manifest."""
    from .manifest import load_manifest_file

    path = Path(path)
    dataset_dir = path.parent.parent
    try:
        manifest = load_manifest_file(dataset_dir / schema.MANIFEST)
    except (OSError, ValueError):
        return None
    entry = manifest.split_sets.get(path.parent.name)
    if entry and any(s.name == path.name for info in entry.splits.values() for s in info.shards):
        return None
    return DatasetReconvertedError(
        f"{dataset_dir} was converted again while this read it: {path.parent.name}/{path.name}, "
        "a shard of the generation it started with, is gone; start again to read the new one")


def instead(url: str, error: BaseException) -> BaseException:
    """The error to raise for a shard ``url`` that failed to open with ``error``."""
    if isinstance(error, FileNotFoundError) and not is_remote(str(url)):
        return reconverted(Path(str(url))) or error
    return error
