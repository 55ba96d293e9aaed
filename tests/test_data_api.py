"""``mvitac.data.load_split`` — the dataset API other projects use — and the wids indexes, on both
datasets converted from synthetic raw data; expectations from the manifest and plain tarfile."""

from __future__ import annotations

import json
import shutil

import pytest
import torch
from click.testing import CliRunner
from torch.utils.data import DataLoader

from mvitac.cli.convert_calandra import calandra_command
from mvitac.cli.main import main
from mvitac.converters.merge import merge_parts
from mvitac.data import load_split
from mvitac.errors import UnknownSplitError
from shard_helpers import (
    convert_calandra,
    convert_tag,
    count_of,
    jpeg_bomb,
    manifest_json,
    manifest_paths,
    rewrite_shard,
    tar_samples,
)


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("api")
    return {"tag": convert_tag(root), "calandra": convert_calandra(root)}


def splits_of(folder):
    manifest = manifest_json(folder)
    return [(s, sp, info["count"]) for s, e in manifest["split_sets"].items()
            for sp, info in e["splits"].items()]


def keys_of(loader):
    return [k for batch in loader for k in batch["key"]]


PAIRS = {"tag": [("by_video", "train", "test"), ("official", "rough_train", "rough_test")],
         "calandra": [("mvitac-40", f"train_{p}", f"test_{p}") for p in ("before", "during", "after")]}


@pytest.mark.parametrize("name", ["tag", "calandra"])
def test_every_split_batches_with_the_manifests_count(folders, name):
    folder = folders[name]
    keys = {}
    for split_set, split, count in splits_of(folder):
        ds = load_split(folder, split_set, split)
        assert len(ds) == count
        batches = list(DataLoader(ds, batch_size=8))
        assert sum(len(b["key"]) for b in batches) == count
        assert sorted(k for b in batches for k in b["key"]) == \
            sorted(tar_samples(manifest_paths(folder, split_set, split)))
        first = batches[0]
        channels = 3 if name == "tag" else 6
        assert first["tactile"].shape[:2] == (len(first["key"]), channels)
        assert first["vision"].dtype == torch.float32 and first["vision"].shape[1] == 3
        assert 0 <= float(first["vision"].min()) and float(first["vision"].max()) <= 1
        keys[(split_set, split)] = {k for b in batches for k in b["key"]}
    for split_set, train, test in PAIRS[name]:
        assert keys[(split_set, train)] and not keys[(split_set, train)] & keys[(split_set, test)]


def test_rank_and_world_size_from_the_environment(folders, monkeypatch):
    monkeypatch.setenv("RANK", "1")
    monkeypatch.setenv("WORLD_SIZE", "2")
    folder = folders["tag"]
    shards = manifest_json(folder)["split_sets"]["by_video"]["splits"]["train"]["shards"]
    ds = load_split(folder, "by_video", "train", modalities=["tactile"])
    assert len(ds) == sum(s["count"] for s in shards[1::2])
    assert len(keys_of(DataLoader(ds, batch_size=16))) == len(ds)


def test_task_labels_are_integers_and_null_labels_are_dropped_and_counted(folders):
    folder = folders["tag"]
    metas = tar_samples(manifest_paths(folder, "by_video", "train"))
    null = sum(m["rough_smooth"] is None for m in metas.values())
    assert 0 < null < len(metas)
    ds = load_split(folder, "by-video", "train", task="rough_smooth", modalities=["tactile"])
    assert len(ds) == len(metas) - null and ds.dropped == {"rough_smooth is null": null}
    got = {}
    for batch in DataLoader(ds, batch_size=5):
        assert batch["label"].dtype == torch.int64 and "vision" not in batch
        got.update(zip(batch["key"], batch["label"].tolist()))
    assert got == {k: m["rough_smooth"] for k, m in metas.items() if m["rough_smooth"] is not None}


def test_grasp_reads_the_during_phase_of_calandra(folders):
    folder = folders["calandra"]
    metas = tar_samples(manifest_paths(folder, "mvitac-40", "test_during"))
    ds = load_split(folder, "mvitac-40", "test_during", task="grasp")
    got = {k: int(label) for b in DataLoader(ds, batch_size=4) for k, label in zip(b["key"], b["label"])}
    assert got == {k: m["success"] for k, m in metas.items()}
    with pytest.raises(ValueError, match="reads the during phase only"):
        load_split(folder, "mvitac-40", "train_after", task="grasp")


def test_a_task_of_the_other_dataset_says_which_dataset_it_needs(folders):
    with pytest.raises(ValueError, match=r"task grasp needs calandra shards .*holds tag shards "
                                         r"\(Touch-and-Go\), whose tasks are: material"):
        load_split(folders["tag"], "by_video", "train", task="grasp")
    with pytest.raises(ValueError, match="task material needs tag shards"):
        load_split(folders["calandra"], "mvitac-40", "train_during", task="material")


def test_wrong_names_list_the_valid_ones(folders):
    with pytest.raises(UnknownSplitError, match="no split set 'byvideo'.*by_video, official"):
        load_split(folders["tag"], "byvideo", "train")
    with pytest.raises(UnknownSplitError, match="no split 'training'.*: test, train$"):
        load_split(folders["tag"], "by_video", "training")
    assert len(load_split(folders["calandra"], "mvitac_40", "train_during")) == 12


@pytest.mark.parametrize("workers", [0, 2])
def test_ranks_and_workers_share_a_split_without_duplicates(folders, workers):
    folder = folders["tag"]
    expected = tar_samples(manifest_paths(folder, "official", "material_train"))
    seen = []
    for rank in range(3):
        ds = load_split(folder, "official", "material_train", rank=rank, world_size=3,
                        modalities=["tactile"])
        keys = keys_of(DataLoader(ds, batch_size=4, num_workers=workers))
        assert len(keys) == len(ds) > 0  # len() is this rank's share, from the manifest
        seen += keys
    assert sorted(seen) == sorted(expected)


def test_shuffle_is_seeded_and_loses_nothing(folders):
    folder = folders["tag"]
    def order(seed, epoch=0):
        ds = load_split(folder, "by_video", "train", shuffle=True, seed=seed, modalities=["tactile"])
        ds.set_epoch(epoch)
        return keys_of(DataLoader(ds, batch_size=10))
    plain = keys_of(DataLoader(load_split(folder, "by_video", "train", modalities=["tactile"]),
                               batch_size=10))
    assert order(1) == order(1) and sorted(order(1)) == sorted(plain)
    assert order(1) != plain and order(1) != order(1, epoch=1)


def test_map_style_access_reads_what_the_stream_reads(folders):
    folder = folders["tag"]
    stream = load_split(folder, "by_video", "test", task="material")
    indexed = load_split(folder, "by_video", "test", task="material", access="map")
    assert len(indexed) == len(stream)
    assert [indexed[i]["key"] for i in range(len(indexed))] == keys_of(DataLoader(stream, batch_size=7))
    last = indexed[len(indexed) - 1]
    assert isinstance(last["label"], int) and last["tactile"].shape[0] == 3
    batch = next(iter(DataLoader(indexed, batch_size=6, shuffle=True)))
    assert batch["vision"].shape[0] == 6 and batch["label"].dtype == torch.int64
    # read in place: nothing written into the folder (.lock is the writers' own, mvitac.runtime.lock)
    assert [p.name for p in folder.rglob("*.lock")] == [".lock"]


def test_wids_reads_a_moved_folder_with_its_relative_index(folders, tmp_path):
    import wids

    moved = tmp_path / "copy" / "renamed_tag"
    shutil.copytree(folders["tag"], moved)
    for split_set, split, count in splits_of(moved):
        index_path = moved / split_set / f"{split}.wids.json"
        index = json.loads(index_path.read_text())
        assert index["__kind__"] == "wids-shard-index-v1"
        assert all("/" not in s["url"] for s in index["shardlist"])
        ds = wids.ShardListDataset(str(index_path), transformations=[],
                                   cache_dir=str(tmp_path / "wids-cache"))
        assert len(ds) == count
        keys = [ds[i]["__key__"] for i in range(len(ds))]
        assert keys == list(tar_samples(manifest_paths(moved, split_set, split)))


def test_index_command_rewrites_the_reader_files_of_an_older_folder(folders, tmp_path):
    old = tmp_path / "old"
    shutil.copytree(folders["calandra"], old / "calandra")
    written = {p.relative_to(old): p.read_bytes() for p in (old / "calandra").rglob("*")
               if p.name.endswith(".wids.json") or p.name == "README.md"}
    assert len(written) == 7
    for path in written:
        (old / path).unlink()
    result = CliRunner().invoke(main, ["index", str(old)])
    assert result.exit_code == 0, result.output
    assert "6 wids indexes, README.md" in result.output
    assert {p: (old / p).read_bytes() for p in written} == written


def test_card_and_indexes_follow_the_manifest_and_a_merge(tmp_path, monkeypatch):
    """The manifest is the commit record; the card and indexes are derived from it right after,
    so that they never name shards that no manifest lists (a kill in between leaves them
    describing the previous generation, whose shards are still there, and a rerun rewrites
    them)."""
    import mvitac.converters.publish as publish
    from mvitac.converters.calandra.convert import merge_extras

    seen = []
    real = publish.write_manifest

    def spy(dataset_dir, manifest, name="manifest.json"):
        seen.append((name, (dataset_dir / "README.md").is_file(),
                     len(list(dataset_dir.rglob("*.wids.json")))))
        return real(dataset_dir, manifest, name)

    monkeypatch.setattr(publish, "write_manifest", spy)
    folder = convert_calandra(tmp_path / "whole")
    assert seen == [("manifest.json", False, 0)]  # the commit record comes first
    assert (folder / "README.md").is_file() and len(list(folder.rglob("*.wids.json"))) == 6
    # job-array parts: neither card nor indexes until the merge writes them with merged counts
    seen.clear()
    raw = tmp_path / "whole" / "raw_calandra"
    for part in ("0", "1"):
        result = CliRunner().invoke(calandra_command, [
            str(raw), str(tmp_path / "parts"), "--split", "mvitac-40", "--shard-max-count", "5",
            "--resize", "32", "--num-parts", "2", "--part", part])
        assert result.exit_code == 0, result.output
    merged_dir = tmp_path / "parts" / "calandra"
    assert not (merged_dir / "README.md").exists() and not list(merged_dir.rglob("*.wids.json"))
    merge_parts(merged_dir, {"calandra": merge_extras})
    assert seen[-1] == ("manifest.json", False, 0)
    for split_set, split, count in splits_of(folder):
        index = json.loads((merged_dir / split_set / f"{split}.wids.json").read_text())
        assert sum(s["nsamples"] for s in index["shardlist"]) == count
        assert len(load_split(merged_dir, split_set, split, access="map")) == count


def test_a_transform_per_modality(folders):
    ds = load_split(folders["tag"], "by_video", "test",
                    transform={"vision": lambda image: torch.tensor(image.shape)})
    sample = next(iter(ds))
    assert sample["vision"].tolist() == [24, 32, 3] and sample["tactile"].shape == (3, 24, 32)


def test_validate_flags_a_stale_wids_index(folders, tmp_path):
    from mvitac.shards.validate import validate_dataset

    copy = tmp_path / "tag"
    shutil.copytree(folders["tag"], copy)
    assert validate_dataset(copy, progress=False) == []
    index_path = copy / "by_video" / "test.wids.json"
    index = json.loads(index_path.read_text())
    index["shardlist"][0]["nsamples"] += 1
    index_path.write_text(json.dumps(index))
    problems = validate_dataset(copy, progress=False)
    assert [str(p) for p in problems] == [f"{index_path}: wids index differs from the manifest "
                                          "(run 'mvitac index')"]
    assert CliRunner().invoke(main, ["index", str(copy)]).exit_code == 0
    assert validate_dataset(copy, progress=False) == []


def test_read_split_has_the_manifests_length_and_names_valid_splits(folders):
    from mvitac.shards import read_split

    folder = folders["tag"]
    split = read_split(folder, "by-video", "test")
    assert len(split) == len(list(split)) == count_of(folder, "by_video", "test")
    with pytest.raises(UnknownSplitError, match="no split 'val'.*: test, train$"):
        read_split(folder, "by_video", "val")


def test_map_access_reads_the_manifests_shards_not_urls_from_the_wids_index(folders, tmp_path):
    """A .wids.json is data from whoever made the folder: wids runs a "pipe:" url in it as a
    shell command. Map access takes its shard list from the manifest instead."""
    copy = tmp_path / "tag"
    shutil.copytree(folders["tag"], copy)
    index_path = copy / "by_video" / "train.wids.json"
    index = json.loads(index_path.read_text())
    marker = tmp_path / "ran"
    index["shardlist"][0]["url"] = f"pipe:touch {marker}; cat /dev/null"
    index_path.write_text(json.dumps(index))
    dataset = load_split(copy, "by_video", "train", access="map")
    first_shard = sorted((copy / "by_video").glob("train-*.tar"))[:1]
    assert dataset[0]["key"] == next(iter(tar_samples(first_shard)))
    assert not marker.exists()


@pytest.mark.parametrize("where, name", [("shard", "../../outside.tar"), ("shard", "/etc/passwd"),
                                         ("split", "../../escaped"), ("split set", "a/../..")])
def test_manifest_names_outside_the_folder_are_refused(folders, tmp_path, where, name):
    """Names in a manifest become paths: one that is no plain name inside the folder is refused
    by every reader, by validate, and by index, which would otherwise write outside the folder."""
    from mvitac.errors import UnsafeNameError
    from mvitac.shards.validate import validate_dataset

    copy = tmp_path / "data" / "tag"
    shutil.copytree(folders["tag"], copy)
    manifest = manifest_json(copy)
    sets = manifest["split_sets"]
    if where == "shard":
        sets["by_video"]["splits"]["train"]["shards"][0]["name"] = name
    elif where == "split":
        sets["by_video"]["splits"][name] = sets["by_video"]["splits"].pop("train")
        sets["by_video"]["disjoint"] = [[name if s == "train" else s for s in pair]
                                        for pair in sets["by_video"]["disjoint"]]
    else:
        sets[name] = sets.pop("by_video")
    (copy / "manifest.json").write_text(json.dumps(manifest))
    before = sorted(p for p in tmp_path.rglob("*") if p.is_file())
    problems = validate_dataset(copy, progress=False)
    assert len(problems) == 1 and "not a plain name inside the dataset folder" in str(problems[0])
    result = CliRunner().invoke(main, ["index", str(copy)])
    assert result.exit_code == 1 and "not a plain name inside" in result.output
    assert sorted(p for p in tmp_path.rglob("*") if p.is_file()) == before  # nothing written
    with pytest.raises(UnsafeNameError):
        split_set, split = ("by_video", "train") if where == "shard" else (
            ("by_video", name) if where == "split" else (name, "train"))
        load_split(copy, split_set, split)


def _rewrite_first_train_shard(copy, change) -> None:
    """Rewrite tag/by_video/train's first shard through ``change(members) -> members`` (a list
    of (name, bytes)), its manifest entry made to match, so only the change is wrong."""
    rewrite_shard(copy, manifest_paths(copy, "by_video", "train")[0], change)


def _with_json(members, update):
    first = next(n for n, _ in members if n.endswith(".json"))
    return [(n, json.dumps({**json.loads(d), **update}).encode() if n == first else d)
            for n, d in members]


HOSTILE = {  # what a hostile shard holds, and what validate must say about it
    "material out of range": (lambda m: _with_json(m, {"material": 999}), "outside"),
    "material a string": (lambda m: _with_json(m, {"material": "3"}), "not an integer"),
    "material missing": (lambda m: [(n, json.dumps({k: v for k, v in json.loads(d).items()
                                                    if k != "material"}).encode()
                                     if n.endswith(".json") else d) for n, d in m],
                         "lacks the label 'material'"),
    "a second json member": (lambda m: m[:1] + m[:1] + m[1:], "occurs twice"),
    "a member that is a path": (lambda m: [("../" + m[0][0], m[0][1])] + m[1:], "is a path"),
    "a decompression bomb": (lambda m: [(n, jpeg_bomb() if n == m[1][0] else d) for n, d in m],
                             "60000×60000 pixels is larger than"),
    "json nested too deep": (lambda m: _replace_json(m, b"[" * 100_000 + b"]" * 100_000),
                             "json nested too deep to parse"),
    "json a list": (lambda m: _replace_json(m, b"[1, 2]"), "json is a list, not an object"),
}


def _replace_json(members, data: bytes):
    first = next(n for n, _ in members if n.endswith(".json"))
    return [(n, data if n == first else d) for n, d in members]


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_validate_names_what_a_hostile_shard_holds(folders, tmp_path, case):
    from mvitac.shards.validate import validate_dataset

    copy = tmp_path / "tag"
    shutil.copytree(folders["tag"], copy)
    change, expected = HOSTILE[case]
    _rewrite_first_train_shard(copy, change)
    problems = [str(p) for p in validate_dataset(copy, progress=False)]
    assert problems and all("by_video" in p for p in problems), problems
    assert any(expected in p for p in problems), problems


def test_a_decompression_bomb_is_refused_before_it_is_decoded():
    from mvitac.shards.reader import decode_image

    with pytest.raises(ValueError, match="60000×60000 pixels is larger than"):
        decode_image(jpeg_bomb())


@pytest.mark.parametrize("data", [b"", b"\xff\xd8", b"not an image"], ids=["empty", "jpeg magic only",
                                                                          "text"])
def test_undecodable_image_bytes_are_a_value_error(data):
    """Every reader turns a ValueError into its one-line message; OpenCV's own error on an empty
    buffer was a traceback in inspect, the API and the trainer."""
    from mvitac.shards.reader import decode_image

    with pytest.raises(ValueError, match="empty|do not decode"):
        decode_image(data)


@pytest.mark.parametrize("case", ["json nested too deep", "json a list"])
def test_every_reader_of_labels_names_a_json_that_is_no_object(folders, tmp_path, case):
    """inspect, the API and the probe read every sample's json: one that Python's parser cannot
    take (RecursionError) or that is no object was a traceback in each."""
    from mvitac.cli.probe import main as probe_command

    copy = tmp_path / "tag"
    shutil.copytree(folders["tag"], copy)
    change, expected = HOSTILE[case]
    _rewrite_first_train_shard(copy, change)
    inspected = CliRunner().invoke(main, ["inspect", str(copy), "--sheet", str(tmp_path / "s.png")])
    assert inspected.exit_code == 1 and expected in inspected.output, inspected.output
    with pytest.raises(ValueError, match=expected):
        load_split(copy, "by_video", "train", task="material")
    probed = CliRunner().invoke(probe_command, [
        "--encoders", "random", "--arch", "tiny", "--train", str(copy / "by_video" / "train-*.tar"),
        "--test", str(copy / "by_video" / "test-*.tar"), "--task", "material", "--out",
        str(tmp_path / "probe"), "--seeds", "0", "--epochs", "1", "--workers", "0",
        "--image-size", "32", "--no-cache", "--device", "cpu", "--batch-size", "8"])
    assert probed.exit_code == 1 and expected in probed.output, probed.output
    assert isinstance(probed.exception, SystemExit)  # click's exit, not an uncaught error


def test_a_json_member_that_is_a_link_is_named_by_inspect_and_the_api(folders, tmp_path):
    """A hard link (or device) member has no data of its own: tarfile resolved the link (a
    KeyError for a target not in the archive) or returned None (an AttributeError)."""
    import hashlib
    import io
    import tarfile

    copy = tmp_path / "tag"
    shutil.copytree(folders["tag"], copy)
    manifest = manifest_json(copy)
    entry = manifest["split_sets"]["by_video"]["splits"]["train"]["shards"][0]
    path = copy / "by_video" / entry["name"]
    with tarfile.open(path) as tar:
        members = [(m, tar.extractfile(m).read()) for m in tar]
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w", format=tarfile.USTAR_FORMAT) as tar:
        for i, (member, data) in enumerate(members):
            if member.name.endswith(".json") and i < 4:
                link = tarfile.TarInfo(member.name)
                link.type, link.linkname = tarfile.LNKTYPE, "/etc/passwd"
                tar.addfile(link)
            else:
                tar.addfile(member, io.BytesIO(data))
    path.write_bytes(buffer.getvalue())
    entry["sha256"] = hashlib.sha256(buffer.getvalue()).hexdigest()
    entry["bytes"] = len(buffer.getvalue())
    (copy / "manifest.json").write_text(json.dumps(manifest))
    from mvitac.shards.croissant import write_croissant
    from mvitac.shards.manifest import read_manifest

    write_croissant(copy, read_manifest(copy))  # derived from the manifest: the new sha256 too
    inspected = CliRunner().invoke(main, ["inspect", str(copy), "--sheet", str(tmp_path / "s.png")])
    assert inspected.exit_code == 1 and "is not a regular file" in inspected.output, inspected.output
    with pytest.raises(ValueError, match="is not a regular file"):
        load_split(copy, "by_video", "train", task="material")


MALFORMED_MANIFESTS = {  # what the manifest is made into, and what every reader must say
    "a list": (lambda m: [m], "it is a json list, not an object"),
    "no fields": (lambda m: {k: v for k, v in m.items() if k != "fields"}, "no 'fields' list"),
    "a shard without sha256": (
        lambda m: {**m, "split_sets": {**m["split_sets"], "by_video": {"splits": {"train": {
            "count": 1, "shards": [{"name": "train-000000.tar", "count": 1}]}}}}},
        "by_video/train lists a shard without a name, count and sha256"),
    "no tool_version": (lambda m: {k: v for k, v in m.items() if k != "tool_version"},
                        "no 'tool_version' string"),
    "a split without count": (
        lambda m: {**m, "split_sets": {**m["split_sets"], "by_video": {"splits": {"train": {
            k: v for k, v in m["split_sets"]["by_video"]["splits"]["train"].items()
            if k != "count"}}}}}, "split by_video/train has no 'count'"),
    "disjoint not pairs": (
        lambda m: {**m, "split_sets": {**m["split_sets"], "by_video": {
            **m["split_sets"]["by_video"], "disjoint": "ab"}}}, "no list of split pairs"),
    "label names that are numbers": (lambda m: {**m, "labels": {**m["labels"], "material": [1, 2]}},
                                     "'labels' is not an object of lists of names"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED_MANIFESTS))
def test_a_malformed_manifest_is_one_line_in_every_reader(folders, tmp_path, case):
    """A manifest is data from whoever made the folder: a wrong shape was an AttributeError or
    KeyError traceback in validate, inspect and the API."""
    copy = tmp_path / "tag"
    shutil.copytree(folders["tag"], copy)
    change, expected = MALFORMED_MANIFESTS[case]
    manifest = manifest_json(copy)
    (copy / "manifest.json").write_text(json.dumps(change(manifest)))
    for command in (["validate", str(copy)], ["inspect", str(copy), "--sheet", str(tmp_path / "s.png")]):
        result = CliRunner().invoke(main, command)
        assert result.exit_code == 1 and expected in result.output, result.output
        assert isinstance(result.exception, SystemExit)
    with pytest.raises(ValueError, match=expected):
        load_split(copy, "by_video", "train")
