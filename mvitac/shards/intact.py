"""Shards read as their manifest lists them, or an error: never silently fewer or repeated samples.

A tar cut short at a member boundary (an interrupted copy or download) reads as a shorter valid
tar, and a key that appears twice reads as two samples; both would change a training run or a
probe's table without a word. So every reader of shards goes through ``TarSamples.of(urls)`` (or
``StreamSamples`` after its own opener), which, for each shard that a dataset's manifest
lists, checks the file's size when the pipeline is built and the number of samples and their
distinct keys as the shard is read. Shards no manifest lists (loose tars, remote URLs) are read
as they are; ``mvitac validate`` checks every byte against the manifest's sha256.
"""

from __future__ import annotations

import os
import tarfile
from typing import Iterable, Iterator, Mapping, Sequence

from ..errors import DownloadError, ShardChangedError
from .generation import instead
from .resolve import Shard, shards_of_urls
from .urls import download_error, is_remote

_VALIDATE = "run 'mvitac validate' on the dataset folder, then convert or copy it again"


def check_size(shard: Shard) -> None:
    """A shard whose file size differs from the manifest's was cut short or changed."""
    if not shard.bytes or not os.path.isfile(shard.path):
        return  # an older manifest without sizes; a missing file fails where it is opened
    size = os.path.getsize(shard.path)
    if size != shard.bytes:
        raise ShardChangedError(f"shard {shard.path} is {size:,} bytes, its manifest says "
                                f"{shard.bytes:,}: it was cut short or changed since it was "
                                f"written ({_VALIDATE})")


def listed_shards(urls: Sequence[str]) -> dict[str, Shard]:
    """``{url: Shard}`` for the urls a manifest lists, each checked by ``check_size``."""
    urls = [str(u) for u in urls]
    listed = {url: shard for url, shard in zip(urls, shards_of_urls(urls)) if shard is not None}
    for shard in listed.values():
        check_size(shard)
    return listed


def check_count(url: object, count: int, listed: int) -> None:
    """A shard read to its end held ``count`` samples; its manifest lists ``listed``."""
    if count != listed:
        raise ShardChangedError(f"shard {url} holds {count:,} samples, its manifest says "
                                f"{listed:,} ({_VALIDATE})")


def _counted(samples: Iterable[dict], url: str, shard: Shard | None) -> Iterator[dict]:
    count, keys = 0, set()
    for sample in samples:
        key = sample["__key__"]
        if key in keys:
            raise ShardChangedError(f"sample key {key!r} appears twice in shard {url} (not a "
                                    f"shard mvitac wrote, or a changed one: {_VALIDATE})")
        keys.add(key)
        count += 1
        yield sample
    if shard is not None:
        check_count(url, count, shard.count)


class StreamSamples:
    """A pipeline stage: opened shards (``{"url", "stream"}``) → samples, grouped by key within
    each shard (as ``wds.tarfile_to_samples`` does), checked against ``listed``. A shard's count
    is checked when it has been read to its end, not when a reader stops early. (A class, not a
    closure: DataLoader workers started by spawn get it pickled.)"""

    def __init__(self, listed: Mapping[str, Shard]):
        self.listed = dict(listed)

    def __call__(self, shards: Iterable[dict]) -> Iterator[dict]:
        from webdataset.tariterators import group_by_keys, tar_file_expander

        for shard in shards:
            url = shard["url"]
            try:
                yield from _counted(group_by_keys(tar_file_expander([shard])), url,
                                    self.listed.get(url))
            except ShardChangedError:
                raise
            except (ValueError, tarfile.TarError, OSError) as exc:
                raise _unreadable(url, exc) from None


def _unreadable(url: str, exc: Exception) -> Exception:
    """The one-line error for a shard that does not read: a download cut short or refused
    (``curl`` failed: the error names its exit status, whichever layer raised it), a member twice
    or cut (``ShardChangedError``); a local file's OSError is itself."""
    # webdataset appends the stream and url to the args: keep the message
    reason = exc.args[0] if exc.args and isinstance(exc.args[0], str) else exc
    if is_remote(url) and (isinstance(exc, OSError) or "exit " in str(reason)):
        return DownloadError(download_error(url, str(reason)))
    if isinstance(exc, OSError):
        return exc
    return ShardChangedError(f"cannot read shard {url}: {reason}")


class TarSamples(StreamSamples):
    """``wds.tarfile_to_samples()`` with the checks above: shard urls → samples."""

    @classmethod
    def of(cls, urls: Sequence[str]) -> "TarSamples":
        """For (a subset of) ``urls``, sizes checked now, in the process that builds the
        pipeline."""
        return cls(listed_shards(urls))

    def __call__(self, shards: Iterable[dict]) -> Iterator[dict]:
        from webdataset.tariterators import url_opener

        return super().__call__(url_opener(shards, handler=_reconverted_or_raise))


def _reconverted_or_raise(error: Exception) -> bool:
    """``url_opener``'s handler (it appends the url to the args): a listed shard gone because its
    folder was converted again is that one-line error (``generation``)."""
    raise instead(error.args[-1], error)
