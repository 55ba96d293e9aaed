"""Dataset folders at URLs, against real servers on 127.0.0.1: a converted folder served over
HTTP and uploaded as-is to a local S3-compatible server (moto), read through the manifest with
every shard's size, sha256 and count checked as it streams; changed, cut, missing, slow and
dropped shards, a missing manifest and a missing backend are one-line errors naming the URL.

The samples are grouped and counted by ``tarread.read_shard`` (the checked tar reader every
reader uses) over ``RemoteShardStream``s."""

from __future__ import annotations

import shutil
import sys

import pytest

from mvitac.errors import ManifestError, MissingExtraError, RemoteError, ShardChangedError
from mvitac.shards.remote import filesystem, is_dataset_url
from mvitac.shards.resolve import resolve_split
from remote_servers import http_server, read_keys, s3_server, upload_folder
from shard_helpers import convert_tag, manifest_paths, tar_samples


@pytest.fixture(scope="module")
def converted(tmp_path_factory):
    return convert_tag(tmp_path_factory.mktemp("remote"))


@pytest.fixture
def folder(converted, tmp_path):
    """A copy of the converted TAG folder the test may damage, under ``tmp_path/served``."""
    copy = tmp_path / "served" / "tag"
    shutil.copytree(converted, copy)
    return copy


@pytest.fixture(autouse=True)
def quick_retries(monkeypatch):
    monkeypatch.setenv("MVITAC_RETRY_PAUSE", "0")
    monkeypatch.setenv("MVITAC_RETRIES", "2")
    monkeypatch.setenv("MVITAC_READ_TIMEOUT", "5")


def damage(path, how: str) -> None:
    data = bytearray(path.read_bytes())
    if how == "changed":
        data[600] ^= 1  # inside the first member: still a tar of the same size
    else:
        del data[len(data) // 2:]  # cut short
    path.write_bytes(bytes(data))


def test_a_served_folder_reads_like_the_local_one(folder):
    with http_server(folder.parent) as (base, faults):
        split = resolve_split(f"{base}/tag/", "by-video", "train")
        first = manifest_paths(folder, "by_video", "train")[0]
        assert split.urls[0] == f"{base}/tag/by_video/{first.name}"  # no mangled "http:/"
        expected = tar_samples(manifest_paths(folder, "by_video", "train"))
        assert split.count == len(expected)
        keys = read_keys(list(split.shards), chunk=4096)  # many range requests per shard
        assert sorted(keys) == sorted(expected) and len(keys) == len(set(keys))
        assert any(r[2].startswith("bytes=4096-") for r in faults.requests)
        faults.no_ranges, faults.requests[:] = True, []  # as python -m http.server serves
        assert sorted(read_keys(list(split.shards), chunk=4096)) == sorted(expected)
        assert len([r for r in faults.requests if r[0] == "GET"]) == len(split.shards)


@pytest.mark.parametrize("how, message", [
    ("changed", "has sha256"), ("cut", "bytes, its manifest says")])
def test_a_changed_or_cut_served_shard_is_one_error_naming_the_url(folder, how, message):
    shard = manifest_paths(folder, "by_video", "train")[0]
    damage(shard, how)
    with http_server(folder.parent) as (base, faults):
        split = resolve_split(f"{base}/tag", "by_video", "train")
        with pytest.raises(ShardChangedError, match=message) as caught:
            read_keys(list(split.shards))
        assert str(caught.value).startswith(f"shard {base}/tag/by_video/{shard.name} ")
        if how == "cut":  # refused when opened: before any request for its bytes
            assert not [r for r in faults.requests if r[0] == "GET" and r[1].endswith(shard.name)]


def test_missing_shard_and_missing_manifest(folder):
    shard = manifest_paths(folder, "by_video", "train")[1]
    with http_server(folder.parent) as (base, faults):
        faults.gone.add(f"tag/by_video/{shard.name}")
        split = resolve_split(f"{base}/tag", "by_video", "train")
        with pytest.raises(RemoteError, match="no such file") as caught:
            read_keys(list(split.shards))
        assert f"{base}/tag/by_video/{shard.name}" in str(caught.value)
        with pytest.raises(ManifestError, match=f"no manifest.json at {base}/nowhere"):
            resolve_split(f"{base}/nowhere", "by_video", "train")


def test_a_slow_server_times_out_after_the_retries(folder, monkeypatch):
    monkeypatch.setenv("MVITAC_READ_TIMEOUT", "0.3")
    shard = manifest_paths(folder, "by_video", "train")[0]
    with http_server(folder.parent) as (base, faults):
        faults.slow[f"tag/by_video/{shard.name}"] = 1.5
        split = resolve_split(f"{base}/tag", "by_video", "train")
        with pytest.raises(RemoteError, match="reading failed 3 times .*Timeout") as caught:
            read_keys(list(split.shards[:1]))
        assert str(caught.value).startswith(f"{base}/tag/by_video/{shard.name}: ")
        assert "MVITAC_READ_TIMEOUT" in str(caught.value)


def test_a_dropped_connection_is_retried_and_one_that_keeps_dropping_is_an_error(folder):
    shard = manifest_paths(folder, "by_video", "train")[0]
    rel = f"tag/by_video/{shard.name}"
    with http_server(folder.parent) as (base, faults):
        split = resolve_split(f"{base}/tag", "by_video", "train")
        faults.drops[rel] = 1
        assert sorted(read_keys(list(split.shards[:1]))) == sorted(tar_samples([shard]))
        assert [r[1] for r in faults.requests if r[0] == "GET"].count(rel) == 2
        faults.drops[rel] = 100
        with pytest.raises(RemoteError, match="reading failed 3 times"):
            read_keys(list(split.shards[:1]))


def test_a_server_that_is_not_there(folder):
    with http_server(folder.parent) as (base, _):
        pass  # closed again: nothing listens on that port any more
    with pytest.raises(RemoteError, match="failed 3 times"):
        resolve_split(f"{base}/tag", "by_video", "train")


def test_a_folder_uploaded_as_is_to_s3_reads_and_its_damage_is_caught(folder, monkeypatch):
    with s3_server(monkeypatch) as s3:
        upload_folder(s3, folder, "bucket", "data/tag")
        split = resolve_split("s3://bucket/data/tag", "by_video", "train")
        expected = tar_samples(manifest_paths(folder, "by_video", "train"))
        assert sorted(read_keys(list(split.shards))) == sorted(expected)
        from mvitac.data import load_split

        dataset = load_split("s3://bucket/data/tag", "by_video", "train", transform=lambda i: 0)
        assert sorted(s["key"] for s in dataset) == sorted(expected) and len(dataset) == len(expected)
        first, second = manifest_paths(folder, "by_video", "train")[:2]
        for path, how, message in ((first, "changed", "has sha256"),
                                   (second, "cut", "bytes, its manifest says")):
            damage(path, how)
            s3.upload_file(str(path), "bucket", f"data/tag/by_video/{path.name}")
            with pytest.raises(ShardChangedError, match=message) as caught:
                read_keys([s for s in split.shards if s.url.endswith(path.name)])
            assert f"s3://bucket/data/tag/by_video/{path.name}" in str(caught.value)
        s3.delete_object(Bucket="bucket", Key=f"data/tag/by_video/{first.name}")
        with pytest.raises(RemoteError, match="no such file"):
            read_keys([s for s in split.shards if s.url.endswith(first.name)])


def test_urls_and_backends(monkeypatch):
    assert is_dataset_url("https://host/tag") and is_dataset_url("s3://b/tag")
    assert is_dataset_url("hf://datasets/me/tactile/tag") and is_dataset_url("gs://b/tag")
    assert not is_dataset_url("pipe:curl -s https://host/x.tar") and not is_dataset_url("/data/tag")
    with pytest.raises(RemoteError, match="hf://datasets/<user>/<repo>/<path>"):
        filesystem("hf://me/tactile")
    monkeypatch.setitem(sys.modules, "gcsfs", None)  # as where the [gcs] extra is not installed
    with pytest.raises(MissingExtraError, match=r"needs gcsfs.*pip install 'mvitac\[gcs\]'"):
        filesystem("gs://bucket/tag")


def _local_keys(folder, split_set="by_video", split="train"):
    return sorted(tar_samples(manifest_paths(folder, split_set, split)))


def test_load_split_by_url_reads_every_key_once_with_two_workers(folder):
    from torch.utils.data import DataLoader

    from mvitac.data import load_split

    with http_server(folder.parent) as (base, _):
        dataset = load_split(f"{base}/tag", "by-video", "train", task="material",
                             transform=lambda image: image.shape)
        local = load_split(folder, "by_video", "train", task="material")
        assert len(dataset) == len(local)
        keys = [s["key"] for s in DataLoader(dataset, batch_size=None, num_workers=2)]
        assert sorted(keys) == sorted(s["key"] for s in local) and len(set(keys)) == len(keys)
        with pytest.raises(RemoteError, match="access='map'"):
            load_split(f"{base}/tag", "by_video", "train", access="map")


def test_globs_and_split_set_folders_at_a_url_are_matched_against_the_manifest(folder):
    from mvitac.errors import UnlistedShardError
    from mvitac.shards import resolve_shards

    with http_server(folder.parent) as (base, _):
        names = [p.name for p in manifest_paths(folder, "by_video", "train")]
        shards = resolve_shards(f"{base}/tag/by_video/train-*.tar")
        assert [s.url.rsplit("/", 1)[1] for s in shards.shards] == sorted(names)
        assert shards.count == len(_local_keys(folder)) and all(s.listed for s in shards.shards)
        whole_set = resolve_shards(f"{base}/tag/by_video/")
        assert whole_set.count == sum(len(tar_samples(manifest_paths(folder, "by_video", s)))
                                      for s in ("train", "test"))
        with pytest.raises(UnlistedShardError, match="not listed in"):
            resolve_shards(f"{base}/tag/by_video/train-999999-000000000000.tar")
        with pytest.raises(FileNotFoundError, match="lists no split set 'nope'"):
            resolve_shards(f"{base}/tag/nope/*.tar")


def test_validate_by_url_names_the_damaged_shard(folder):
    from click.testing import CliRunner

    from mvitac.cli.main import main

    with http_server(folder.parent) as (base, _):
        result = CliRunner().invoke(main, ["validate", f"{base}/tag", "--no-progress"])
        assert result.exit_code == 0 and result.output.strip() == f"{base}/tag: valid"
        shard = manifest_paths(folder, "by_video", "test")[0]
        damage(shard, "changed")
        result = CliRunner().invoke(main, ["validate", f"{base}/tag", "--no-progress"])
        assert result.exit_code == 1
        assert f"{base}/tag/by_video/{shard.name}: every reader refuses it: shard " in result.output
        assert "has sha256" in result.output


def test_train_by_url_counts_epochs_from_the_remote_manifest(folder, tmp_path, capsys):
    from mvitac.cli.train import main

    with http_server(folder.parent) as (base, _):
        run = tmp_path / "run"
        assert main([f"{base}/tag/by_video/train-*.tar", "--out", str(run), "--epochs", "1",
                     "--backbone", "tiny", "--init", "random", "--image-size", "32",
                     "--batch-size", "8", "--workers", "2", "--no-progress", "--device",
                     "cpu"]) == 0
    samples = len(_local_keys(folder))
    assert f"{samples} samples (tag), {-(-samples // 8)} steps" in (run / "train.log").read_text()


def test_probe_by_url_reads_the_same_samples_as_the_local_folder(folder, tmp_path):
    from mvitac.probe import ProbeConfig, probe

    def run(root: str, out: str) -> dict:
        return probe(ProbeConfig(
            encoders="random", arch="tiny", train=[f"{root}/official/material_train-*.tar"],
            test=[f"{root}/official/material_test-*.tar"], task="material", modality="tactile",
            out=str(tmp_path / out), image_size=32, seeds=[0], epochs=2, workers=0,
            progress=False, cache_dir=str(tmp_path / f"cache-{out}")))

    local = run(str(folder), "local")
    with http_server(folder.parent) as (base, _):
        remote = run(f"{base}/tag", "remote")
    assert remote["test"]["count"] == local["test"]["count"] > 0
    assert remote["accuracy"]["per_seed"] == local["accuracy"]["per_seed"]
    assert [s["sha256"] for s in remote["test"]["shards"]] == \
        [s["sha256"] for s in local["test"]["shards"]]
