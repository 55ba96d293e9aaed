"""Any number of DDP ranks and DataLoader workers: every sample read exactly once per epoch by
the data API (stream and map access), ``read_split``, the trainer's stream and the probe, with
``len()`` exact on every rank, on demo-sized splits (one shard each: fewer shards than readers)
and on many small shards. Keys are counted against the shards read with plain tarfile."""

from __future__ import annotations

from collections import Counter

import pytest
from torch.utils.data import DataLoader

from mvitac.data import load_split
from mvitac.shards import Shard, ShardSet, read_split, resolve_split
from mvitac.shards.pipeline import SampleStream, decoded
from shard_helpers import convert_tag, manifest_paths, split_info, tar_samples

LAYOUTS = {"demo": ("--shard-max-count", "1000"), "small": ("--shard-max-count", "7")}


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    return {name: convert_tag(tmp_path_factory.mktemp(name), *args) for name, args in LAYOUTS.items()}


def test_the_demo_layout_has_fewer_shards_than_readers(folders):
    assert len(split_info(folders["demo"], "by_video", "train")["shards"]) == 1
    assert len(split_info(folders["small"], "by_video", "train")["shards"]) > 6


@pytest.mark.parametrize("counts", [[5], [3, 1], [7, 7, 7], [2, 9, 4, 1, 6], [1]])
def test_ranks_and_workers_deal_every_position_once_with_counts_from_the_manifest(counts):
    shards = ShardSet(tuple(Shard(f"s{i}.tar", n) for i, n in enumerate(counts)))
    for world in (1, 2, 3, 4):
        dealt = Counter()
        for rank in range(world):
            stream = SampleStream(shards, rank=rank, world=world)
            for workers in (1, 2, 3):
                mine = Counter()
                for worker in range(workers):
                    pieces = stream.pieces(worker, workers)
                    assert pieces  # every reader reads: a shard, or its share of one
                    got = [(j, p) for j, stride, offset in pieces
                           for p in range(offset, counts[j], stride)]
                    assert stream.count(pieces) == len(got)
                    mine.update(got)
                assert max(mine.values(), default=1) == 1 and sum(mine.values()) == len(stream)
            dealt.update(mine)
        assert dealt == Counter((j, p) for j, n in enumerate(counts) for p in range(n)), world


def keys(dataset, workers: int, batch_size: int = 4) -> list[str]:
    return [k for batch in DataLoader(dataset, batch_size=batch_size, num_workers=workers)
            for k in batch["key"]]


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
@pytest.mark.parametrize("world", [1, 3])
@pytest.mark.parametrize("workers", [0, 2])
def test_load_split_reads_every_sample_once_with_exact_lengths(folders, layout, world, workers,
                                                              monkeypatch):
    folder = folders[layout]
    expected = tar_samples(manifest_paths(folder, "by_video", "train"))
    labelled = {k for k, m in expected.items() if m["rough_smooth"] is not None}
    seen, seen_labelled = [], []
    for rank in range(world):
        monkeypatch.setenv("RANK", str(rank))  # the environment a launcher sets
        monkeypatch.setenv("WORLD_SIZE", str(world))
        plain = load_split(folder, "by_video", "train", modalities=["tactile"])
        task = load_split(folder, "by_video", "train", task="rough_smooth", modalities=["tactile"],
                          shuffle=True, seed=1)
        got, got_labelled = keys(plain, workers), keys(task, workers)
        assert len(got) == len(plain) and len(got_labelled) == len(task)  # len() is the rank's
        if layout == "demo":  # one shard: the ranks share its samples, one in ``world`` each
            assert abs(len(got) - len(expected) / world) < 1
        seen += got
        seen_labelled += got_labelled
    assert sorted(seen) == sorted(expected) and sorted(seen_labelled) == sorted(labelled)


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_map_access_and_read_split_under_workers(folders, layout):
    folder = folders[layout]
    expected = sorted(tar_samples(manifest_paths(folder, "by_video", "test")))
    indexed = load_split(folder, "by_video", "test", task="material", access="map")
    assert sorted(keys(indexed, 2, batch_size=5)) == expected == sorted(
        s["__key__"] for s in DataLoader(read_split(folder, "by_video", "test", fields=["json"]),
                                         batch_size=None, num_workers=2))


class KeyOf:
    def __call__(self, sample: dict) -> str:
        return sample["__key__"]


def training_batches(split, rank: int, world: int, workers: int, start: int, n: int) -> list:
    stream = SampleStream(split, prepare=decoded(["json"], KeyOf()), rank=rank, world=world,
                          endless=True, shuffle=5, seed=3, start=start, batch_size=2)
    batches = iter(DataLoader(stream, batch_size=2, collate_fn=list, num_workers=workers))
    return [next(batches) for _ in range(n)]


def test_the_training_stream_reads_every_sample_once_per_epoch_and_resumes(folders):
    """One shard, 3 ranks × 2 workers: worker w hands on batches w, w + 2, ... (the DataLoader
    takes them in turn), epoch after epoch of its share; a stream started at batch k continues
    the uninterrupted one exactly."""
    split = resolve_split(folders["demo"], "by_video", "train")
    every = Counter()
    for rank in range(3):
        batches = training_batches(split, rank, 3, 2, 0, 40)
        stream = SampleStream(split, rank=rank, world=3)
        for worker in range(2):
            mine = [k for batch in batches[worker::2] for k in batch]
            share = stream.count(stream.pieces(worker, 2))
            assert len(set(mine[:share])) == share and mine[share:2 * share] != mine[:share]
            assert sorted(mine[share:2 * share]) == sorted(mine[:share])  # the next epoch
            every.update(mine[:share])
        assert training_batches(split, rank, 3, 2, 5, 6) == batches[5:11]
    assert every == Counter(list(tar_samples(split.urls)))


def test_the_trainer_refuses_ranks_that_would_get_no_sample(tmp_path):
    from mvitac.train.data import DataError, check_ranks
    from shard_helpers import build

    build(tmp_path / "tag", max_count=1000)
    split = resolve_split(tmp_path / "tag", "by_video", "test")  # 6 samples, one shard
    check_ranks(split, 6)
    with pytest.raises(DataError, match="6 samples cannot feed 7 ranks"):
        check_ranks(split, 7)


def test_the_probe_reads_a_single_shard_with_two_workers(tmp_path):
    from mvitac.model.backbones import build_backbone
    from mvitac.probe.features import extract_features
    from mvitac.shards import resolve_shards
    from mvitac.shards.tasks import get_task
    from probe_helpers import tag_split

    shards = resolve_shards(tag_split(tmp_path, "train", 0, 2, frames=3))  # 6 samples, 1 shard
    assert len(shards.shards) == 1
    fs = extract_features({"tactile": build_backbone("tiny", 3)}, shards, get_task("material"), 32,
                          workers=2, progress=False)
    assert fs.keys == sorted(tar_samples(shards.urls))
