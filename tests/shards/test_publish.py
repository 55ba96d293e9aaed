"""``mvitac publish``: a converted folder uploaded to a local S3-compatible server (moto) and
verified; the copy reads back like the local folder; Calandra needs its licence flag; a damaged
upload never gets a manifest; a DEST holding another dataset is refused."""

from __future__ import annotations

import shutil

import pytest
from click.testing import CliRunner

from mvitac.cli.main import main as mvitac
from mvitac.errors import ShardChangedError
from mvitac.shards import publish as publishing
from mvitac.shards.resolve import resolve_split
from remote_servers import read_keys, s3_server
from shard_helpers import convert_calandra, convert_tag, manifest_paths, tar_samples


@pytest.fixture(scope="module")
def converted(tmp_path_factory):
    root = tmp_path_factory.mktemp("publish")
    return convert_tag(root), convert_calandra(root)


@pytest.fixture(autouse=True)
def quick_retries(monkeypatch):
    monkeypatch.setenv("MVITAC_RETRY_PAUSE", "0")


def objects(s3, prefix: str) -> dict[str, int]:
    listing = s3.list_objects_v2(Bucket="bucket", Prefix=prefix + "/").get("Contents", [])
    return {o["Key"][len(prefix) + 1:]: o["Size"] for o in listing}


def local_files(folder) -> dict[str, int]:
    """The folder's files but the writers' lock (``.lock``: no data, and not published)."""
    return {p.relative_to(folder).as_posix(): p.stat().st_size for p in folder.rglob("*")
            if p.is_file() and p.name != ".lock"}


def run(*args):
    result = CliRunner().invoke(mvitac, ["publish", "--no-progress", *map(str, args)])
    return result.exit_code, result.output


def test_publish_uploads_everything_verifies_it_and_the_copy_reads_back(converted, monkeypatch):
    tag, _ = converted
    with s3_server(monkeypatch) as s3:
        code, out = run(tag, "s3://bucket/pub/tag")
        assert code == 0, out
        assert local_files(tag) == objects(s3, "pub/tag")  # the folder as it is
        n = len(local_files(tag))
        assert f"{n} files uploaded" in out and f"{n} files verified against the manifest" in out
        split = resolve_split("s3://bucket/pub/tag", "by_video", "test")
        assert sorted(read_keys(list(split.shards))) == sorted(
            tar_samples(manifest_paths(tag, "by_video", "test")))
        code, out = run(tag, "s3://bucket/pub/tag/")  # again: nothing to upload, all checked
        assert code == 0 and "0 files uploaded (0 bytes)" in out and f"{n} files verified" in out


def test_calandra_needs_its_licence_flag(converted, monkeypatch):
    _, calandra = converted
    with s3_server(monkeypatch) as s3:
        code, out = run(calandra, "s3://bucket/cal")
        assert code == 1 and "CC BY-NC-ND 4.0" in out and "--i-accept-calandra-licence" in out
        assert len(out.strip().splitlines()) == 1 and objects(s3, "cal") == {}
        code, out = run(calandra, "s3://bucket/cal", "--i-accept-calandra-licence")
        assert code == 0, out
        assert objects(s3, "cal") == local_files(calandra)


def test_a_damaged_upload_gets_no_manifest_and_a_rerun_repairs_it(converted, monkeypatch):
    tag, _ = converted
    victim = manifest_paths(tag, "by_video", "train")[0]
    upload = publishing._upload

    def damaging_upload(fs, local, remote, url):
        upload(fs, local, remote, url)
        if local == victim:  # the bytes arrive changed (same size)
            data = bytearray(local.read_bytes())
            data[600] ^= 1
            fs.pipe_file(remote, bytes(data))

    with s3_server(monkeypatch) as s3:
        monkeypatch.setattr(publishing, "_upload", damaging_upload)
        with pytest.raises(ShardChangedError, match=f"by_video/{victim.name} has sha256"):
            publishing.publish(tag, "s3://bucket/pub/tag")
        assert "manifest.json" not in objects(s3, "pub/tag")  # not a dataset: nothing reads it
        monkeypatch.setattr(publishing, "_upload", upload)
        s3.delete_object(Bucket="bucket", Key=f"pub/tag/by_video/{victim.name}")
        result = publishing.publish(tag, "s3://bucket/pub/tag")
        assert result.uploaded == 2 and result.verified == len(local_files(tag))


def test_refusals(converted, tmp_path, monkeypatch):
    tag, calandra = converted
    stale = tmp_path / "tag"
    shutil.copytree(tag, stale)
    (stale / "croissant.json").unlink()  # a folder converted before croissant.json existed
    with s3_server(monkeypatch) as s3:
        assert run(tag, "s3://bucket/a")[0] == 0
        code, out = run(calandra, "s3://bucket/a", "--i-accept-calandra-licence")
        assert code == 1 and "already holds a dataset whose manifest.json differs" in out
        code, out = run(stale, "s3://bucket/b")
        assert code == 1 and "croissant.json is missing or differs" in out and "mvitac index" in out
        assert objects(s3, "b") == {}
    code, out = run(tag, "https://example.org/tag")
    assert code == 1 and "publish to s3://, gs:// or hf://" in out


def test_a_folder_a_writer_holds_is_not_published(converted, monkeypatch):
    from mvitac.errors import FolderBusyError
    from mvitac.runtime.lock import hold
    from mvitac.shards.publish import publish

    tag, _ = converted
    with hold(tag, "a conversion by mvitac-convert tag"):
        with pytest.raises(FolderBusyError, match="a conversion by mvitac-convert tag .*is in progress"):
            publish(tag, "s3://bucket/pub/tag")
