"""Packing splits in threads: the same shards as one packer, and a failure that stops them all."""

from __future__ import annotations

import json
import os
import signal

import pytest

from mvitac.converters.packing import pack_splits
from mvitac.shards import FragmentStore
from mvitac.shards.tario import TMP_PREFIX, sha256_file
from shard_helpers import tar_fields, video_samples

VIDEOS = [f"2022010{i}_000000" for i in range(4)]


def staged(tmp_path) -> FragmentStore:
    store = FragmentStore(tmp_path / "staging")
    for i, video in enumerate(VIDEOS):
        store.write(video, list(video_samples(video, 9, i)))
    return store


def jobs(store: FragmentStore) -> list:
    """Six splits over two split sets that draw on the same fragments (as the official set's
    material and rough splits do), of different sizes."""
    entries = [(u, k, u) for u in VIDEOS for k in store.keys(u)]
    return [("official", "material_train", entries[:20]), ("official", "material_test", entries[20:]),
            ("official", "rough_train", entries[::2]), ("official", "rough_test", entries[1::2]),
            ("by_video", "train", entries[:30]), ("by_video", "test", entries[30:])]


def pack(store, out, threads, progress=lambda n: None, the_jobs=None):
    return pack_splits(out, store, the_jobs or jobs(store), seed=0, max_count=4, max_bytes=1 << 30,
                       part=None, previous={}, progress=progress, threads=threads)


def shard_files(out):
    return {str(p.relative_to(out)): sha256_file(p) for p in sorted(out.rglob("*.tar"))}


def test_threads_give_the_shards_one_packer_gives(tmp_path):
    store = staged(tmp_path)
    counted = []
    serial = pack(store, tmp_path / "serial", threads=1)
    threaded = pack(store, tmp_path / "threaded", threads=4, progress=counted.append)
    assert threaded == serial  # names, counts, bytes, sha256 and plans, in the jobs' order
    assert shard_files(tmp_path / "threaded") == shard_files(tmp_path / "serial")
    assert sum(counted) == sum(len(e) for *_, e in jobs(store)) == 3 * 36
    assert len(counted) == sum(len(infos) for infos in threaded)  # one call per shard
    for (set_name, split, entries), infos in zip(jobs(store), threaded):
        keys = list(tar_fields(tmp_path / "threaded" / set_name / info.name for info in infos))
        assert sorted(keys) == sorted(k for _, k, _ in entries), (set_name, split)


def test_a_failing_split_fails_the_packing_and_leaves_no_partial_shard(tmp_path):
    store = staged(tmp_path)
    index = json.loads(store.index_path(VIDEOS[3]).read_text())
    index["offsets"][next(iter(index["offsets"]))]["vision.jpg"][0] += 1 << 20  # past the tar's end
    store.index_path(VIDEOS[3]).write_text(json.dumps(index))
    store = FragmentStore(tmp_path / "staging")  # reads the damaged index
    with pytest.raises(ValueError, match="shorter than its index"):
        pack(store, tmp_path / "out", threads=3)
    assert not [p for p in (tmp_path / "out").rglob("*") if p.name.startswith(TMP_PREFIX)]


def test_ctrl_c_stops_every_packing_thread_after_its_current_shard(tmp_path):
    """SIGINT reaches the main thread while the packers run: it raises KeyboardInterrupt there,
    and every thread ends after the shard it is writing (no temporary file is left) instead of
    packing its split to the end."""
    store = staged(tmp_path)
    calls = []

    def progress(n):
        calls.append(n)
        if len(calls) == 3:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        pack_splits(tmp_path / "out", store, jobs(store), seed=0, max_count=1, max_bytes=1 << 30,
                    part=None, previous={}, progress=progress, threads=3)
    total_shards = 3 * 36  # one sample per shard
    assert len(calls) < total_shards / 2
    assert len(list((tmp_path / "out").rglob("*.tar"))) < total_shards / 2
    assert not [p for p in (tmp_path / "out").rglob("*") if p.name.startswith(TMP_PREFIX)]
