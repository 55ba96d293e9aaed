"""Shard library: round trip, determinism, atomicity, safe reading, stacking, validation."""

from __future__ import annotations

import io
import json
import multiprocessing as mp
import os
import signal
import tarfile

import numpy as np
import pytest

from mvitac.errors import UnsafeFieldError
from mvitac.shards import (
    FragmentStore,
    ShardInfo,
    TarWriter,
    add_split,
    decode_image,
    iter_tar_samples,
    pack_split,
    plan_shards,
    schema,
    shard_pipeline,
    stack_tactile,
    tactile_image,
    write_manifest,
)
from mvitac.shards.tario import Sample, sha256_file
from mvitac.shards.validate import validate_dataset
from shard_helpers import VIDEOS, build, shard_file, tar_fields, video_samples


def shard_hashes(manifest):
    return [s["sha256"] for e in manifest["split_sets"].values() for i in e["splits"].values()
            for s in i["shards"]]


def test_round_trip_bytes_and_labels(tmp_path):
    manifest = build(tmp_path / "tag")
    expected = {s.key: s for v, m in VIDEOS.items() for s in video_samples(v, 6, m)}
    got = {}
    for path in sorted((tmp_path / "tag" / "by_video").glob("*.tar")):
        for sample in iter_tar_samples(path):
            got[sample.key] = sample
    assert set(got) == set(expected)
    for key, sample in got.items():
        assert sample.fields == expected[key].fields  # identical bytes, every field
    train = manifest["split_sets"]["by_video"]["splits"]["train"]
    assert train["count"] == 12 and train["episodes"] == 2 and len(train["shards"]) == 3
    decoded = list(shard_pipeline(str(tmp_path / "tag" / "by_video" / "test-*.tar"),
                                  split_by_node=False))
    assert len(decoded) == 6
    for s in decoded:
        assert s["json"]["material"] == 3 and s["json"]["hard_soft"] == 0
        assert s["json"]["key"] == s["__key__"]
        assert s["vision.jpg"].shape == (16, 16, 3)


def test_deterministic_regardless_of_staging_order(tmp_path):
    a = build(tmp_path / "a" / "tag")
    b = build(tmp_path / "b" / "tag", order=list(reversed(list(VIDEOS))))
    assert shard_hashes(a) == shard_hashes(b)
    c = build(tmp_path / "c" / "tag", seed=1)
    assert shard_hashes(a) != shard_hashes(c)  # the seed changes the spreading


def test_samples_are_spread_across_shards(tmp_path):
    build(tmp_path / "tag", max_count=4)
    shard = shard_file(tmp_path / "tag/by_video", "train-000000")
    first = [s.key.split("-")[0] for s in iter_tar_samples(shard)]
    assert len(set(first)) > 1  # a shard is not one video


def test_tar_members_are_normalised(tmp_path):
    build(tmp_path / "tag")
    with tarfile.open(shard_file(tmp_path / "tag/by_video", "train-000000")) as tar:
        members = tar.getmembers()
    assert all(m.mtime == 0 and m.uid == 0 and m.uname == "" and m.isfile() for m in members)
    names = [m.name for m in members]
    assert names[:3] == sorted(names[:3]) and names[0].endswith(".json")


def test_plan_shards_limits():
    assert [list(r) for r in plan_shards([10] * 5, max_count=2, max_bytes=100)] == [[0, 1], [2, 3], [4]]
    assert [list(r) for r in plan_shards([60, 60, 30, 10], max_count=10, max_bytes=100)] == [[0], [1, 2, 3]]
    assert [list(r) for r in plan_shards([500], max_count=10, max_bytes=100)] == [[0]]


def test_rerun_keeps_unchanged_shards(tmp_path):
    manifest = build(tmp_path / "tag")
    path = shard_file(tmp_path / "tag/by_video", "train-000000")
    before = path.stat().st_mtime_ns
    store = FragmentStore(tmp_path / "tag")
    listed = manifest["split_sets"]["by_video"]["splits"]["train"]["shards"]
    previous = {schema.stem_of(s["name"]): ShardInfo(**s) for s in listed}
    sel = [(v, k) for v in ("20220101_000000", "20220102_000000") for k in store.keys(v)]
    pack_split(store, sel, tmp_path / "tag/by_video", "train", seed=0, max_count=4,
               max_bytes=1 << 30, previous=previous)
    assert path.stat().st_mtime_ns == before


def _write_then_die(path):
    with TarWriter(path) as tw:
        for i, sample in enumerate(video_samples("20220101_000000", 50, 0)):
            tw.write(sample)
            if i == 25:
                os.kill(os.getpid(), signal.SIGKILL)


def test_killed_writer_leaves_no_visible_shard(tmp_path):
    proc = mp.get_context("spawn").Process(target=_write_then_die, args=(tmp_path / "train-000000.tar",))
    proc.start()
    proc.join(60)
    assert proc.exitcode == -signal.SIGKILL
    assert list(tmp_path.glob("*.tar")) == []
    assert len(list(tmp_path.glob(".tmp-*"))) == 1  # the partial file stays hidden


def _tar_with(tmp_path, members: dict[str, bytes]):
    path = tmp_path / "evil-000000.tar"
    with tarfile.open(path, "w") as tar:
        for name, data in members.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    return path


def test_reader_refuses_pickle(tmp_path):
    import pickle

    path = _tar_with(tmp_path, {"a.json": b'{"key": "a"}', "a.pyd": pickle.dumps({"x": 1})})
    with pytest.raises(UnsafeFieldError, match="pyd"):
        list(shard_pipeline(str(path), split_by_node=False))
    with pytest.raises(UnsafeFieldError):  # refused even when not asked for
        list(shard_pipeline(str(path), fields=["json"], split_by_node=False))


def test_stack_tactile_channel_order():
    left = np.zeros((2, 3, 3), np.uint8)
    right = np.zeros((2, 3, 3), np.uint8)
    for c in range(3):
        left[..., c], right[..., c] = 10 + c, 20 + c  # L.R=10, L.G=11, L.B=12, R.R=20, ...
    stacked = stack_tactile(left, right)
    assert stacked.shape == (2, 3, 6)
    assert [int(stacked[0, 0, c]) for c in range(6)] == [10, 11, 12, 20, 21, 22]
    sample = {schema.TACTILE_LEFT: left, schema.TACTILE_RIGHT: right}
    assert np.array_equal(tactile_image(sample), stacked)
    with pytest.raises(ValueError):
        stack_tactile(left, right[:1])


def test_decode_image_is_rgb():
    import cv2

    rgb = np.zeros((8, 8, 3), np.uint8)
    rgb[..., 0] = 250  # pure red in RGB
    data = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))[1].tobytes()
    decoded = decode_image(data)
    assert decoded[0, 0].tolist() == [250, 0, 0]


def _opencv_rgb(data: bytes) -> np.ndarray:
    import cv2

    return cv2.cvtColor(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR),
                        cv2.COLOR_BGR2RGB)


@pytest.mark.parametrize("kind", ["420", "444", "gray", "progressive", "cmyk"])
def test_decode_image_has_opencvs_pixels(kind):
    """The JPEG fast path (and its OpenCV fallback for CMYK) against OpenCV's own decode."""
    import cv2
    from PIL import Image

    rgb = cv2.GaussianBlur(np.random.default_rng(1).integers(0, 256, (48, 64, 3), np.uint8),
                           (5, 5), 1)
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    if kind == "cmyk":
        buffer = io.BytesIO()
        Image.fromarray(rgb).convert("CMYK").save(buffer, format="JPEG", quality=95)
        data = buffer.getvalue()
    else:
        params = {"420": [], "444": [cv2.IMWRITE_JPEG_SAMPLING_FACTOR,
                                     cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444],
                  "gray": [], "progressive": [cv2.IMWRITE_JPEG_PROGRESSIVE, 1]}[kind]
        image = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY) if kind == "gray" else bgr
        data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 95, *params])[1].tobytes()
    decoded = decode_image(data)
    assert decoded.shape == (48, 64, 3) and decoded.dtype == np.uint8
    assert np.array_equal(decoded, _opencv_rgb(data))
    picture = np.repeat(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)[..., None], 3, 2) if kind == "gray" else rgb
    assert np.abs(decoded.astype(int) - picture).mean() < 8  # and it is the picture that went in


def test_decode_image_refuses_a_truncated_jpeg():
    import cv2

    rgb = np.random.default_rng(2).integers(0, 256, (48, 64, 3), np.uint8)
    data = cv2.imencode(".jpg", rgb)[1].tobytes()
    with pytest.raises(ValueError):
        decode_image(data[: len(data) // 2])


def test_validate_passes_on_good_data(tmp_path):
    build(tmp_path / "tag")
    assert validate_dataset(tmp_path / "tag", progress=False) == []


def test_validate_names_corrupted_shard(tmp_path):
    build(tmp_path / "tag")
    path = shard_file(tmp_path / "tag/by_video", "train-000001")
    data = bytearray(path.read_bytes())
    data[700] ^= 0xFF  # inside the first member's data
    path.write_bytes(bytes(data))
    problems = validate_dataset(tmp_path / "tag", progress=False)
    assert any(str(path) in p.where and "sha256" in p.what for p in problems)
    assert all("train-000001" in p.where for p in problems)


def test_validate_names_missing_shard(tmp_path):
    build(tmp_path / "tag")
    path = shard_file(tmp_path / "tag/by_video", "test-000000")
    path.unlink()
    problems = validate_dataset(tmp_path / "tag", progress=False)
    assert any(str(path) == p.where and "missing" in p.what for p in problems)


def test_validate_finds_leaked_episode(tmp_path):
    # the same video on both sides of a split declared disjoint
    build(tmp_path / "tag", train=("20220101_000000", "20220102_000000", "20220103_000000"))
    manifest_path = tmp_path / "tag/manifest.json"
    problems = validate_dataset(tmp_path / "tag", progress=False)
    assert problems == []  # test is empty: nothing shared yet
    store = FragmentStore(tmp_path / "tag")
    manifest = json.loads(manifest_path.read_text())
    sel = [("20220101_000000", k) for k in store.keys("20220101_000000")]
    shards = pack_split(store, sel, tmp_path / "tag/by_video", "test", seed=0, max_count=4,
                        max_bytes=1 << 30)
    add_split(manifest, "by_video", "test", shards, ["20220101_000000"])
    write_manifest(tmp_path / "tag", manifest)
    problems = validate_dataset(tmp_path / "tag", progress=False)
    assert [p.where for p in problems] == ["by_video/train vs test"]
    assert "20220101_000000" in problems[0].what


def test_validate_finds_inconsistent_fields(tmp_path):
    build(tmp_path / "tag")
    manifest_path = tmp_path / "tag/manifest.json"
    manifest = json.loads(manifest_path.read_text())
    manifest["fields"] = ["json", "tactile_left.jpg", "tactile_right.jpg", "vision.jpg"]
    write_manifest(tmp_path / "tag", manifest)
    problems = validate_dataset(tmp_path / "tag", progress=False)
    assert problems and all("fields" in p.what for p in problems if ":" in p.where)


def test_corrupt_image_error_names_sample_and_shard(tmp_path):
    path = _tar_with(tmp_path, {"abc.json": b'{"key": "abc"}', "abc.vision.jpg": b"not a jpeg"})
    with pytest.raises(ValueError, match=r"'abc'.*evil-000000.tar.*vision.jpg"):
        list(shard_pipeline(str(path), split_by_node=False))


def test_ranks_from_the_environment_share_one_shard_and_shuffle_deterministically(tmp_path,
                                                                                   monkeypatch):
    build(tmp_path / "tag", max_count=18)  # the whole train split in one shard
    url = str(shard_file(tmp_path / "tag/by_video", "train-000000"))

    def order(rank, shuffle=12):
        monkeypatch.setenv("RANK", str(rank))
        monkeypatch.setenv("WORLD_SIZE", "2")
        return [s["__key__"] for s in shard_pipeline(url, shuffle_buffer=shuffle, seed=3)]

    rank0, rank1 = order(0), order(1)
    assert len(rank0) == len(rank1) == 6 and not set(rank0) & set(rank1)  # 12 samples, halved
    assert order(0) == rank0 and sorted(rank0) == sorted(order(0, shuffle=0)) != rank0


def test_validate_names_an_unlisted_split_set_folder(tmp_path):
    build(tmp_path / "tag")
    stale = tmp_path / "tag" / "official"
    stale.mkdir()
    (stale / "material_train-000000.tar").write_bytes(b"")
    problems = validate_dataset(tmp_path / "tag", progress=False)
    assert [p.where for p in problems] == [str(stale)]


def test_copied_samples_give_the_bytes_written_ones_do(tmp_path):
    """Packing copies each sample's member block out of its fragment: the shard must be the
    tar that writing the samples member by member gives (same sha256, same offsets), including
    odd sizes (padding), an empty field and long keys."""
    samples = [Sample(f"20220101_000000-{i:010d}", {"json": b"{}" * i, "tactile.jpg": b"t" * (511 + i),
                                                      "vision.jpg": bytes(i * 300 % 1024)})
               for i in range(7)]
    store = FragmentStore(tmp_path / "tag")
    store.write("u", samples)
    with TarWriter(tmp_path / "written.tar") as written:
        for sample in reversed(samples):
            written.write(sample)
    with TarWriter(tmp_path / "copied.tar") as copied:
        for sample in reversed(samples):
            copied.copy_sample(sample.key, *store.read_block("u", sample.key))
    assert copied.sha256 == written.sha256 == sha256_file(tmp_path / "copied.tar")
    assert copied.offsets == written.offsets and copied.nbytes == written.nbytes
    read_back = tar_fields([tmp_path / "copied.tar"])
    assert read_back == {s.key: s.fields for s in samples}
    with TarWriter(tmp_path / "mixed.tar") as mixed, pytest.raises(ValueError, match="one kind"):
        mixed.write(samples[0])
        mixed.copy_sample(samples[1].key, *store.read_block("u", samples[1].key))


@pytest.mark.parametrize("damage", ["flipped byte", "truncated", "index garbage"])
def test_a_damaged_fragment_is_never_reused(tmp_path, damage):
    """Fragments are not fsynced; what a power loss can leave (a tar whose bytes are not the
    ones hashed, a torn index) must be staged again, not packed."""
    store = FragmentStore(tmp_path / "tag")
    store.write("u", list(video_samples("20220101_000000", 6, 0)))
    tar, index = store.tar_path("u"), store.index_path("u")
    assert FragmentStore(tmp_path / "tag").verify("u")
    if damage == "flipped byte":
        data = bytearray(tar.read_bytes())
        data[700] ^= 1
        tar.write_bytes(bytes(data))
    elif damage == "truncated":
        tar.write_bytes(tar.read_bytes()[:2048])
    else:
        index.write_bytes(b"\0" * 64)
    fresh = FragmentStore(tmp_path / "tag")
    assert not fresh.verify("u")
    assert not tar.exists() and not index.exists() and not fresh.done("u")


@pytest.mark.parametrize("when", ["member", "archive end"])
def test_a_full_disk_names_the_tar_and_leaves_nothing(tmp_path, monkeypatch, when):
    import errno

    import mvitac.shards.tario as tario

    real_write = tario._HashingFile.write

    def full(self, data):
        # tarfile ends an archive with two NUL blocks in one write (member padding is shorter)
        if when == "member" or (len(data) == 1024 and not any(data)):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_write(self, data)

    monkeypatch.setattr(tario._HashingFile, "write", full)
    path = tmp_path / "train-000000.tar"
    with pytest.raises(OSError) as error:
        with TarWriter(path) as tw:
            for sample in video_samples("20220101_000000", 3, 0):
                tw.write(sample)
    assert error.value.errno == errno.ENOSPC and error.value.filename == str(path)
    assert list(tmp_path.iterdir()) == []


class _Recorder:
    """An opener whose streams log when they are opened and closed (it keeps every stream, so
    that none is closed by the garbage collector instead)."""

    def __init__(self, fail: set[str] = frozenset()):
        self.log, self.fail, self.streams = [], fail, []

    def __call__(self, url: str):
        if url in self.fail:
            raise OSError(f"cannot open {url}")
        self.log.append(f"open {url}")
        recorder = self

        class Stream(io.BytesIO):
            def close(self):
                recorder.log.append(f"close {url}")
                super().close()

        self.streams.append(Stream(url.encode()))
        return self.streams[-1]


def test_open_ahead_opens_the_next_shard_before_handing_on_this_one():
    from mvitac.shards.pipeline import open_ahead

    opener = _Recorder()
    for shard in open_ahead(({"url": u} for u in "abc"), open_url=opener):
        opener.log.append(f"read {shard['url']} {shard['stream'].read().decode()}")
    assert opener.log == ["open a", "open b", "read a a", "open c", "read b b", "read c c"]


def test_open_ahead_raises_an_opening_error_in_its_turn_and_closes_what_it_opened_ahead():
    from mvitac.shards.pipeline import open_ahead

    opener = _Recorder(fail={"b"})
    shards = open_ahead(({"url": u} for u in "abc"), open_url=opener)
    assert next(shards)["url"] == "a"  # b failed to open already, but a comes first
    with pytest.raises(OSError) as raised:
        next(shards)
    assert raised.value.args[-1] == "b"
    opener = _Recorder()
    shards = open_ahead(({"url": u} for u in "abc"), open_url=opener)
    next(shards)
    shards.close()  # the consumer stops early: b, opened ahead, is closed
    assert opener.log == ["open a", "open b", "close b"]
