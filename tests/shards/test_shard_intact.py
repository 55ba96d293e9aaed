"""A shard that is not what its manifest lists is an error in every reader, never silently fewer
or repeated samples: a copy cut at a member boundary (which plain tarfile reads as a shorter,
valid tar), a manifest whose size matches but whose count does not, a key repeated later in a
shard. Intact shards read whole, read again (resampled) or read in part raise nothing."""

from __future__ import annotations

import shutil
from itertools import islice

import pytest
from click.testing import CliRunner

from mvitac.cli.main import main as mvitac_command
from mvitac.cli.probe import main as probe_command
from mvitac.cli.train import main as train_main
from mvitac.data import load_split
from mvitac.errors import ShardChangedError
from mvitac.shards import read_split, shard_pipeline
from shard_helpers import (
    convert_tag,
    manifest_json,
    manifest_paths,
    match_manifest,
    read_tar,
    rewrite_shard,
    tar_fields,
    write_tar,
)

SPLIT = ("by_video", "train")


@pytest.fixture(scope="module")
def converted(tmp_path_factory):
    return convert_tag(tmp_path_factory.mktemp("intact"))


@pytest.fixture
def dataset(converted, tmp_path):
    folder = tmp_path / "tag"
    shutil.copytree(converted, folder)
    return folder


def cut_after_samples(shard, keep: int) -> int:
    """Cut ``shard`` right after the last member of its ``keep``-th sample; returns the new size
    (each member: a 512-byte header and its data padded to 512 bytes)."""
    members = read_tar(shard)
    keys = list(dict.fromkeys(name.partition(".")[0] for name, _ in members))
    kept = [data for name, data in members if name.partition(".")[0] in keys[:keep]]
    end = sum(512 + -(-len(data) // 512) * 512 for data in kept)
    shard.write_bytes(shard.read_bytes()[:end])
    return end


def set_manifest_shard(folder, name: str, **values) -> None:
    """Make the manifest's entry of shard ``name`` match its file, with these ``values`` (its
    split's count follows)."""
    match_manifest(folder, folder / SPLIT[0] / name, **values)


def listed_count(folder, name: str) -> int:
    return next(s["count"] for info in manifest_json(folder)["split_sets"][SPLIT[0]]["splits"].values()
                for s in info["shards"] if s["name"] == name)


def _run_train(shards: str, tmp_path, workers: int):
    return train_main([shards, "--steps", "40", "--batch-size",
                       "4", "--image-size", "32", "--workers", str(workers), "--backbone", "tiny",
                       "--init", "random", "--device", "cpu", "--out", str(tmp_path / "run"),
                       "--no-progress"])


def run_probe(dataset, tmp_path, train: str, *cache: str):
    """mvitac-probe on random encoders (no cache unless ``cache`` gives ``--cache-dir DIR``)."""
    return CliRunner().invoke(probe_command, [
        "--encoders", "random", "--arch", "tiny", "--train", train,
        "--test", str(dataset / SPLIT[0] / "test-*.tar"), "--task", "material", "--out",
        str(tmp_path / "probe"), "--seeds", "0", "--epochs", "1", "--workers", "0",
        "--image-size", "32", *(cache or ["--no-cache"]), "--device", "cpu", "--batch-size", "8"])


def test_a_cut_shard_still_reads_as_a_valid_tar_without_the_check(dataset):
    # the premise: plain tarfile (as webdataset uses it) sees no error in a cut at a member
    # boundary, only fewer samples
    shard = manifest_paths(dataset, *SPLIT)[0]
    cut_after_samples(shard, 3)
    assert len(tar_fields([shard])) == 3 < listed_count(dataset, shard.name)


def test_every_reader_refuses_a_shard_cut_at_a_member_boundary(dataset, tmp_path, capsys):
    shard = manifest_paths(dataset, *SPLIT)[0]
    cut_after_samples(shard, 3)
    readers = [lambda: load_split(dataset, *SPLIT), lambda: load_split(dataset, *SPLIT, access="map"),
               lambda: read_split(dataset, *SPLIT),
               lambda: shard_pipeline([str(p) for p in manifest_paths(dataset, *SPLIT)])]
    for make in readers:
        with pytest.raises(ShardChangedError, match=rf"{shard.name} is [\d,]+ bytes, its manifest"):
            make()
    assert _run_train(str(dataset / SPLIT[0] / "train-*.tar"), tmp_path, workers=0) == 1
    err = capsys.readouterr().err
    assert "cut short or changed" in err and "Traceback" not in err
    inspected = CliRunner().invoke(mvitac_command, ["inspect", str(dataset), "--sheet",
                                                    str(tmp_path / "sheet.png")])
    assert inspected.exit_code == 1 and "cut short or changed" in inspected.output
    assert "label histograms" not in inspected.output  # they would not add up to the counts


@pytest.mark.parametrize("workers", [0, 1])
def test_a_count_the_manifest_does_not_match_fails_the_reading(dataset, tmp_path, capsys, workers):
    # the size check passes (the manifest was edited to the cut size): the count check must catch it
    shard = manifest_paths(dataset, *SPLIT)[0]
    set_manifest_shard(dataset, shard.name, bytes=cut_after_samples(shard, 3))
    want = listed_count(dataset, shard.name)
    message = f"{shard.name} holds 3 samples, its manifest says {want}"
    with pytest.raises(ShardChangedError, match=message):
        list(load_split(dataset, *SPLIT))
    with pytest.raises(ShardChangedError, match=message):
        list(read_split(dataset, *SPLIT))
    assert _run_train(str(shard), tmp_path, workers) == 1  # the cut shard, read first
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    indexed = load_split(dataset, *SPLIT, access="map")
    with pytest.raises(ShardChangedError, match=message):
        [indexed[i] for i in range(len(indexed))]


def test_a_manifest_that_lists_fewer_samples_than_a_shard_holds_is_refused(dataset):
    # with random access, index i would otherwise silently land in a later shard's samples
    shard = manifest_paths(dataset, *SPLIT)[0]
    held = listed_count(dataset, shard.name)
    set_manifest_shard(dataset, shard.name, count=2)
    message = f"{shard.name} holds {held} samples, its manifest says 2"
    with pytest.raises(ShardChangedError, match=message):
        list(load_split(dataset, *SPLIT))
    indexed = load_split(dataset, *SPLIT, access="map")
    with pytest.raises(ShardChangedError, match=message):
        indexed[0]
    with pytest.raises(ShardChangedError, match=message):
        load_split(dataset, *SPLIT, task="material", access="map")


def test_the_probe_refuses_a_count_the_manifest_does_not_match(dataset, tmp_path):
    shard = manifest_paths(dataset, *SPLIT)[0]
    set_manifest_shard(dataset, shard.name, bytes=cut_after_samples(shard, 3))
    result = run_probe(dataset, tmp_path, str(dataset / SPLIT[0] / "train-*.tar"))
    assert result.exit_code == 1
    assert f"{shard.name} holds 3 samples" in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)


def test_a_key_repeated_later_in_a_shard_is_refused(tmp_path):
    # a loose tar (no manifest): the repeated key is still caught; a webdataset-style reader would
    # yield "a" twice
    loose = write_tar(tmp_path / "loose.tar", [("a.txt", b"1"), ("b.txt", b"2"), ("a.txt", b"3")])
    with pytest.raises(ShardChangedError, match="sample key 'a' appears twice in shard"):
        list(shard_pipeline([str(loose)]))


def test_intact_shards_read_whole_again_and_in_part_without_error(dataset):
    shards = manifest_paths(dataset, *SPLIT)
    total = sum(listed_count(dataset, p.name) for p in shards)
    assert sum(1 for _ in read_split(dataset, *SPLIT)) == total
    one = str(shards[0])
    count = listed_count(dataset, shards[0].name)
    # endless over a single shard: the same shard epoch after epoch, each read counted on its own,
    # and the last read stopped early (islice) is not checked against the whole count
    drawn = list(islice(iter(shard_pipeline([one], endless=True)), 3 * count + 1))
    assert len(drawn) == 3 * count + 1
    assert len({s["__key__"] for s in drawn}) == count


def test_a_cut_shard_is_found_by_a_relative_path_and_through_a_symlink(dataset, tmp_path,
                                                                       monkeypatch):
    """The manifest is looked up from the path made absolute ("train-*.tar" given in the
    split-set folder) and, failing that, from where a symlink points."""
    shards = manifest_paths(dataset, *SPLIT)
    cut_after_samples(shards[1], 2)
    links = tmp_path / "links"
    links.mkdir()
    for shard in shards:
        (links / shard.name).symlink_to(shard)
    monkeypatch.chdir(dataset / SPLIT[0])
    for given in ("train-*.tar", f"./{shards[1].name}", str(links)):
        with pytest.raises(ShardChangedError, match=f"{shards[1].name} is [\\d,]+ bytes"):
            shard_pipeline(given)


def test_inspect_refuses_a_count_or_a_repeated_key_the_manifest_does_not_list(dataset, tmp_path):
    shard = manifest_paths(dataset, *SPLIT)[0]
    held = listed_count(dataset, shard.name)
    set_manifest_shard(dataset, shard.name, count=held + 1)
    inspected = CliRunner().invoke(mvitac_command, ["inspect", str(dataset), "--sheet",
                                                    str(tmp_path / "sheet.png")])
    assert inspected.exit_code == 1
    assert f"holds {held} samples, its manifest says {held + 1}" in inspected.output
    set_manifest_shard(dataset, shard.name, count=held)
    first_json = next(m for m in read_tar(shard) if m[0].endswith(".json"))
    rewrite_shard(dataset, shard, lambda m: m + [first_json])  # its json again, at the end
    inspected = CliRunner().invoke(mvitac_command, ["inspect", str(dataset), "--sheet",
                                                    str(tmp_path / "sheet.png")])
    assert inspected.exit_code == 1
    assert f"sample key {first_json[0].partition('.')[0]!r} appears twice" in inspected.output


def test_the_pipelines_pickle_for_workers_started_by_spawn(dataset):
    """macOS starts DataLoader workers by spawn, which pickles the dataset: a lambda in a
    pipeline made every multi-worker run there fail."""
    import pickle

    from mvitac.train.data import train_loader

    urls = [str(p) for p in manifest_paths(dataset, *SPLIT)]
    loader = train_loader(urls, image_size=32, batch_size=4, shuffle_buffer=8, workers=1,
                          grayscale_p=0.5, tactile_channels=3, seed=0)
    # (read_split is for iterating in-process: webdataset's with_length makes its class on the fly)
    for pipeline in (loader.dataset, load_split(dataset, *SPLIT),
                     load_split(dataset, *SPLIT, access="map")):
        pickle.loads(pickle.dumps(pipeline))


def test_the_probe_finds_a_cut_shard_on_a_feature_cache_hit(dataset, tmp_path):
    def probe():
        return run_probe(dataset, tmp_path, str(dataset / SPLIT[0] / "train-*.tar"),
                         "--cache-dir", str(tmp_path / "cache"), "--overwrite")

    assert probe().exit_code == 0  # features cached from the intact shards
    cut_after_samples(manifest_paths(dataset, *SPLIT)[0], 3)
    result = probe()
    assert result.exit_code == 1 and "cut short or changed" in result.output


def test_a_member_twice_in_a_row_is_one_line_in_the_probe(dataset, tmp_path):
    """webdataset's own ValueError for it was a traceback in the probe; mvitac's reader names it."""
    shard = manifest_paths(dataset, *SPLIT)[0]
    first = read_tar(shard)[0][0]
    rewrite_shard(dataset, shard, lambda m: m[:1] + m)  # the first member twice
    result = run_probe(dataset, tmp_path, str(shard))
    assert result.exit_code == 1 and isinstance(result.exception, SystemExit)
    assert f"cannot read shard {shard}: member {first!r} occurs twice" in result.output
