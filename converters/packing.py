"""Packing every split of a conversion from the staged fragments, several splits at once.

A split's shards depend on its own samples only, so splits are packed independently; the work is
reading blocks, hashing them and writing them, all of which release the GIL, so threads use cores
that one packer would leave idle (every shard byte is read, hashed and written once: ~185 KB per
640×480 TAG sample). Results come back in the splits' order, so the manifest does not depend on
which thread finished first.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from mvitac.shards import FragmentStore, pack_split, schema
from mvitac.shards.writer import ShardInfo


def usable_cores() -> int:
    """The CPUs this process may run on (its affinity mask, not the machine's count)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return cores or 1


class _Stopped(Exception):
    """Another split failed or the run was interrupted: this one stops after its current shard."""


def pack_splits(dataset_dir: Path, store: FragmentStore, jobs: list[tuple[str, str, list]], *,
                seed: int, max_count: int, max_bytes: int, part: int | None, previous: dict,
                progress, threads: int | None = None) -> list[list[ShardInfo]]:
    """The shards of every ``(split set, split, [(unit, key, episode), ...])`` job, in job order.
    ``progress(n)`` is called (from one thread at a time) after each shard of ``n`` samples."""
    stop, lock = threading.Event(), threading.Lock()

    def shard_done(n: int) -> None:
        if stop.is_set():
            raise _Stopped
        with lock:
            progress(n)

    def pack(job) -> list[ShardInfo]:
        set_name, split, entries = job
        return pack_split(store, [(u, k) for u, k, _ in entries],
                          schema.shard_set_dir(dataset_dir, set_name), split, seed=seed,
                          max_count=max_count, max_bytes=max_bytes, part=part,
                          previous=previous.get((set_name, split)), progress=shard_done)

    threads = min(len(jobs), threads or usable_cores())
    if threads <= 1:
        return [pack(job) for job in jobs]
    with ThreadPoolExecutor(threads, thread_name_prefix="pack") as pool:
        futures = [pool.submit(pack, job) for job in jobs]
        try:
            return [future.result() for future in futures]
        except BaseException:  # a split failed, or Ctrl-C: the others end at their next shard
            stop.set()
            for future in futures:
                future.cancel()
            raise
