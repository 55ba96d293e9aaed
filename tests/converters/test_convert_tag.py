"""``mvitac-convert tag`` on synthetic raw Touch-and-Go, checked against independent readings."""

from __future__ import annotations

import json
import os
import shutil
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

import mvitac.converters.tag.convert as tag_convert
from mvitac.cli.convert_tag import tag_command
from mvitac.converters.merge import merge_parts
from mvitac.converters.options import ConvertOptions
from mvitac.shards.published_splits import load_split
from mvitac.shards.validate import validate_dataset
from mvitac.synthetic.tag import generate_tag
from tag_helpers import (
    SHIPPED_NAMES,
    SMALL,
    SOFT,
    SPLIT_OF_FILE,
    append_lines,
    complete_frames,
    copy_tree,
    decode_all,
    faststart_truncated,
    jpeg_rgb,
    read_list,
    read_shards,
    rename_videos,
)


def convert(raw, split_dir, out, *args):
    result = CliRunner().invoke(tag_command, [str(raw), str(out), "--splits", str(split_dir),
                                              *map(str, args)])
    manifest_path = Path(out) / "tag" / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.is_file() else None
    return result, manifest


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    return generate_tag(tmp_path_factory.mktemp("raw"), seed=5, extract_frames=True, **SMALL)


@pytest.fixture(scope="module")
def lists(tree):
    return {name: read_list(tree[1] / name) for name in SPLIT_OF_FILE}


@pytest.fixture(scope="module")
def from_video(tree, tmp_path_factory):
    out = tmp_path_factory.mktemp("out_video")
    result, manifest = convert(*tree, out, "--source", "video")
    assert result.exit_code == 0, result.output
    return out / "tag", manifest, result.output


@pytest.fixture(scope="module")
def from_frames(tree, tmp_path_factory):
    out = tmp_path_factory.mktemp("out_frames")
    result, manifest = convert(*tree, out)  # auto: the frame folders exist
    assert result.exit_code == 0, result.output
    return out / "tag", manifest


def test_counts_equal_the_lines_and_validate(from_video, lists):
    dataset, manifest, output = from_video
    assert "skipped nothing" in output
    for name, split in SPLIT_OF_FILE.items():
        assert manifest["split_sets"]["official"]["splits"][split]["count"] == len(lists[name])
        assert len(read_shards(dataset, "official", split)) == len(lists[name])
    distinct = {(v, f) for lines in lists.values() for v, f, _ in lines}
    by_video = manifest["split_sets"]["by_video"]["splits"]
    assert by_video["train"]["count"] + by_video["test"]["count"] == len(distinct)
    assert validate_dataset(dataset, progress=False) == []
    assert manifest["split_sets"]["official"]["disjoint"] == [["rough_train", "rough_test"]]
    assert any("not by video" in note for note in manifest["notes"])


def test_frames_are_the_right_frames(tree, from_video, lists):
    raw, _ = tree
    dataset, _, _ = from_video
    samples = read_shards(dataset, "official", "material_test")
    decoded = {}
    for key, fields in sorted(samples.items())[::7]:
        meta = json.loads(fields["json"])
        video, frame = meta["video_id"], meta["frame"]
        assert key == f"{video}-{frame:010d}"
        for field, stream in (("vision.jpg", "video.mp4"), ("tactile.jpg", "gelsight.mp4")):
            path = raw / "dataset" / video / stream
            frames = decoded.setdefault(path, decode_all(path))
            got = jpeg_rgb(fields[field]).astype(int)
            errors = [np.abs(got - other).mean() for other in frames]
            # the closest frame of the whole stream is this one, up to JPEG error
            assert int(np.argmin(errors)) == frame and errors[frame] < 10, (key, field)


def _expected_labels(lists):
    material, rough, sources = {}, {}, defaultdict(list)
    for name, lines in lists.items():
        for number, (v, f, c) in enumerate(lines, start=1):
            (rough if "rough" in name else material)[(v, f)] = c
            sources[(v, f)].append({"file": name, "line": number})
    return material, rough, sources


def test_labels_and_provenance(from_video, lists):
    dataset, _, _ = from_video
    material, rough, sources = _expected_labels(lists)
    for split in SPLIT_OF_FILE.values():
        for key, fields in read_shards(dataset, "official", split).items():
            meta = json.loads(fields["json"])
            frame = (meta["video_id"], meta["frame"])
            assert meta["dataset"] == "tag" and meta["episode"] == meta["video_id"]
            assert meta["key"] == key
            assert meta["material"] == material[frame]  # synthetic: every frame has a material
            assert meta["material_name"] == SHIPPED_NAMES[material[frame]]
            assert meta["hard_soft"] == int(material[frame] in SOFT)
            assert meta["rough_smooth"] == rough.get(frame)
            assert sorted(meta["sources"], key=str) == sorted(sources[frame], key=str)


def test_source_frames_equals_source_video(tree, from_video, from_frames):
    raw, _ = tree
    (video_dir, video_manifest, _), (frames_dir, frames_manifest) = from_video, from_frames
    assert {v["source"] for v in frames_manifest["tag"]["videos"].values()} == {"frames"}
    assert {v["source"] for v in video_manifest["tag"]["videos"].values()} == {"video"}
    for split_set, split in (("official", "material_train"), ("by_video", "test")):
        a = read_shards(video_dir, split_set, split)
        b = read_shards(frames_dir, split_set, split)
        assert a.keys() == b.keys()
        for key in sorted(a)[::11]:
            assert a[key]["json"] == b[key]["json"]
            meta = json.loads(b[key]["json"])
            folder = raw / "dataset" / meta["video_id"]
            name = f"{meta['frame']:010d}.jpg"
            assert b[key]["vision.jpg"] == (folder / "video_frame" / name).read_bytes()
            assert b[key]["tactile.jpg"] == (folder / "gelsight_frame" / name).read_bytes()
            for field in ("vision.jpg", "tactile.jpg"):
                diff = np.abs(jpeg_rgb(a[key][field]).astype(int) - jpeg_rgb(b[key][field]))
                assert diff.mean() < 10


def test_by_video_split_shares_no_video(from_video, lists):
    dataset, manifest, _ = from_video
    assert manifest["tag"]["by_video"]["assignment"] == "computed from the given split files"
    episodes = {}
    for split in ("train", "test"):
        metas = [json.loads(s["json"]) for s in read_shards(dataset, "by_video", split).values()]
        episodes[split] = {m["video_id"] for m in metas}
        assert {m["material"] for m in metas} == set(SMALL["materials"])  # stratified
    assert episodes["train"] and episodes["test"] and not episodes["train"] & episodes["test"]
    assert manifest["split_sets"]["by_video"]["disjoint"] == [["train", "test"]]


def test_published_split_for_real_video_ids(tree, tmp_path):
    raw, split_dir = copy_tree(*tree, tmp_path)
    published = load_split("tag/by_video.json")["videos"]
    real = sorted(v for v, s in published.items() if s == "train")[:3] + \
        sorted(v for v, s in published.items() if s == "test")[:3]
    rename_videos(raw, split_dir, dict(zip(sorted(p.name for p in (raw / "dataset").iterdir()),
                                           real)))
    result, manifest = convert(raw, split_dir, tmp_path / "out", "--split-set", "by-video")
    assert result.exit_code == 0, result.output
    assert manifest["tag"]["by_video"]["assignment"] == "published"
    assert set(manifest["split_sets"]) == {"by_video"}
    for split in ("train", "test"):
        videos = manifest["split_sets"]["by_video"]["splits"][split]["episode_ids"]
        assert videos and all(published[v] == split for v in videos)
    # Only some videos known: the published split still decides, the others are counted out.
    unknown = real[0].replace("2022", "2023", 1)
    rename_videos(raw, split_dir, {real[0]: unknown})
    result, manifest = convert(raw, split_dir, tmp_path / "out2", "--split-set", "by-video")
    assert result.exit_code == 0, result.output
    assert manifest["tag"]["by_video"]["videos_not_covered"] == [unknown]
    frames = {f for lines in (read_list(split_dir / n) for n in SPLIT_OF_FILE)
              for v, f, _ in lines if v == unknown}
    assert manifest["skipped"]["counts"] == {"video_not_in_by_video_split": len(frames)}


def test_deterministic_across_runs_and_workers(tree, from_video, tmp_path):
    _, first, _ = from_video
    result, second = convert(*tree, tmp_path / "out", "--source", "video", "--workers", "2")
    assert result.exit_code == 0, result.output

    def shards(m):
        return {(s, sp): [(x["name"], x["sha256"]) for x in info["shards"]]
                for s, e in m["split_sets"].items() for sp, info in e["splits"].items()}

    assert shards(first) == shards(second)


def _interrupt(tree, out, monkeypatch) -> None:
    """Run a conversion that dies in the middle of its third video."""
    real = tag_convert.read_pairs
    calls = []

    def dies_in_third_video(*args, **kwargs):
        calls.append(1)
        for i, item in enumerate(real(*args, **kwargs)):
            if len(calls) == 3 and i == 2:
                raise RuntimeError("power cut")
            yield item

    monkeypatch.setattr(tag_convert, "read_pairs", dies_in_third_video)
    with pytest.raises(RuntimeError, match="power cut"):
        tag_convert.convert_tag(tree[0], out, tree[1], source="video", opts=ConvertOptions())
    monkeypatch.setattr(tag_convert, "read_pairs", real)


def test_interrupted_run_resumes(tree, from_video, tmp_path, monkeypatch):
    out = tmp_path / "out"
    _interrupt(tree, out, monkeypatch)
    staging = out / "tag" / ".staging"
    assert len(list(staging.glob("*.json"))) == 2  # two complete fragments
    assert len(list(staging.glob("*.tar"))) == 2  # and no partial third
    assert not (out / "tag" / "manifest.json").exists()
    assert sorted((out / "tag").rglob("*.tar")) == sorted(staging.glob("*.tar"))  # no shard yet
    result, manifest = convert(*tree, out, "--source", "video")
    assert result.exit_code == 0 and "resuming: 2 of 6 units already staged" in result.output
    assert manifest["split_sets"] == from_video[1]["split_sets"]  # same shards, same sha256
    again, _ = convert(*tree, out, "--source", "video")
    assert again.exit_code == 0 and "already complete" in again.output


def test_a_rerun_after_the_video_reader_changed_converts_again(tree, tmp_path, monkeypatch):
    """Staged videos and a finished conversion made by an older reader (another VIDEO_READER)
    are not reused: what a video converts to may have changed."""
    out = tmp_path / "out"
    monkeypatch.setattr(tag_convert, "VIDEO_READER", tag_convert.VIDEO_READER - 1)
    _interrupt(tree, out, monkeypatch)
    monkeypatch.undo()
    result, _ = convert(*tree, out, "--source", "video")
    assert result.exit_code == 0, result.output
    assert "resuming" not in result.output  # staged by another reader: other fragments
    monkeypatch.setattr(tag_convert, "VIDEO_READER", tag_convert.VIDEO_READER + 1)
    again, manifest = convert(*tree, out, "--source", "video")
    assert again.exit_code == 0 and "already complete" not in again.output
    assert manifest["options"]["video_reader"] == tag_convert.VIDEO_READER


def test_staged_videos_of_other_options_are_not_reused(tree, tmp_path, monkeypatch):
    out = tmp_path / "out"
    _interrupt(tree, out, monkeypatch)
    result, manifest = convert(*tree, out, "--source", "video", "--quality", 60)
    assert result.exit_code == 0, result.output
    assert "resuming" not in result.output
    fresh, fresh_manifest = convert(*tree, tmp_path / "fresh", "--source", "video",
                                    "--quality", 60)
    assert manifest["split_sets"] == fresh_manifest["split_sets"]


def test_rerun_after_a_video_changed_is_not_complete(tree, lists, tmp_path):
    raw, split_dir = copy_tree(*tree, tmp_path)
    first, _ = convert(raw, split_dir, tmp_path / "out", "--source", "video")
    assert first.exit_code == 0, first.output
    video = sorted(p.name for p in (raw / "dataset").iterdir())[0]
    (raw / "dataset" / video / "gelsight.mp4").unlink()
    again, manifest = convert(raw, split_dir, tmp_path / "out", "--source", "video")
    assert again.exit_code == 0 and "already complete" not in again.output
    assert manifest["skipped"]["counts"] == {"missing_video": len(_distinct_frames(lists, video))}
    # a missing video was not read at all: no note calls it read by the sequential fallback
    assert not any("read sequentially" in note for note in manifest["notes"])


def test_a_frame_rewritten_in_place_is_converted_again(tree, lists, tmp_path):
    """cv2.imwrite rewrites a file in place: same inode, and its folder's mtime stays as it was.
    The rerun must see it (per-file size and mtime), restage that video alone and ship the new
    frame's bytes."""
    raw, split_dir = copy_tree(*tree, tmp_path)
    out = tmp_path / "out"
    first, _ = convert(raw, split_dir, out, "--source", "frames", "--keep-staging")
    assert first.exit_code == 0, first.output
    video, frame, _ = lists["test.txt"][0]
    folder = raw / "dataset" / video / "video_frame"
    path = folder / f"{frame:010d}.jpg"
    inode, folder_times = path.stat().st_ino, folder.stat()
    image = cv2.imread(str(path))
    assert cv2.imwrite(str(path), 255 - image)  # another picture, written over the same file
    os.utime(folder, ns=(folder_times.st_atime_ns, folder_times.st_mtime_ns))
    assert path.stat().st_ino == inode and folder.stat().st_mtime_ns == folder_times.st_mtime_ns
    again, manifest = convert(raw, split_dir, out, "--source", "frames", "--keep-staging")
    assert again.exit_code == 0 and "already complete" not in again.output
    videos = len({v for lines in lists.values() for v, _, _ in lines})
    assert f"resuming: {videos - 1} of {videos} units already staged" in again.output
    sample = read_shards(out / "tag", "official", "material_test")[f"{video}-{frame:010d}"]
    assert sample["vision.jpg"] == path.read_bytes()  # passed through: the new file's bytes
    assert "already complete" in convert(raw, split_dir, out, "--source", "frames")[0].output


def _distinct_frames(lists, video):
    return {f for lines in lists.values() for v, f, _ in lines if v == video}


def test_bad_inputs_are_counted(tree, lists, tmp_path):
    raw, split_dir = copy_tree(*tree, tmp_path)
    videos = sorted(p.name for p in (raw / "dataset").iterdir())
    # 1: tactile shorter; 2 keeps rough_train non-empty (videos 0 and 2 are its only videos)
    gone, garbage, cut, uneven = videos[0], videos[5], videos[3], videos[1]
    (raw / "dataset" / gone / "gelsight.mp4").unlink()
    (raw / "dataset" / garbage / "video.mp4").write_bytes(b"not a video")
    faststart_truncated(raw / "dataset" / cut / "video.mp4", keep=0.5)
    decoded_cut = complete_frames(raw / "dataset" / cut / "video.mp4")
    assert decoded_cut <= len(decode_all(raw / "dataset" / cut / "video.mp4"))
    n_vision = len(decode_all(raw / "dataset" / uneven / "video.mp4"))
    n_tactile = len(decode_all(raw / "dataset" / uneven / "gelsight.mp4"))
    assert n_tactile < n_vision
    append_lines(split_dir / "train.txt", [
        f"{uneven}/{n_tactile:010d}.jpg,0",  # only the vision stream has this frame
        f"{uneven}/{50_000:010d}.jpg,0",  # past the end of both
        "this is not a line",
        f"{uneven}/{n_vision + 1:010d}.jpg,25",  # no class 25
        "20991231_235959/0000000001.jpg,0",  # no such video
        (split_dir / "train.txt").read_text().split("\n")[0],  # the same line twice
    ])
    append_lines(split_dir / "test_rough.txt", [f"{uneven}/0000000003.jpg,2"])  # rough is 0/1
    result, manifest = convert(raw, split_dir, tmp_path / "out", "--source", "video")
    assert result.exit_code == 0, result.output
    truncated = {f for f in _distinct_frames(lists, cut) if f >= decoded_cut}
    expected = {"missing_video": len(_distinct_frames(lists, gone)),
                "unreadable_video": len(_distinct_frames(lists, garbage)),
                "truncated_video": len(truncated),
                "frame_past_shorter_stream": 1, "frame_past_end": 1, "malformed_line": 1,
                "unknown_class": 2, "unknown_video": 1, "duplicate_line": 1}
    assert truncated and manifest["skipped"]["counts"] == expected
    for reason, n in expected.items():
        assert f"skipped {n:>8,}  {reason}" in result.output
    lost = {gone, garbage}
    for name, split in SPLIT_OF_FILE.items():
        kept = [(v, f) for v, f, _ in lists[name] if v not in lost
                and not (v == cut and f >= decoded_cut)]
        assert manifest["split_sets"]["official"]["splits"][split]["count"] == len(kept)
        report = manifest["tag"]["split_files"][name]
        assert report["samples"] == len(kept)
        assert report["lines"] == report["samples"] + sum(report["skipped"].values())
    assert validate_dataset(tmp_path / "out" / "tag", progress=False) == []

    # the same tree from the extracted frames: a deleted and a corrupt JPEG, and the frames the
    # shorter stream lacks, are missing files
    victim = next((v, f) for v, f, _ in lists["train.txt"] if v == videos[4])
    (raw / "dataset" / victim[0] / "gelsight_frame" / f"{victim[1]:010d}.jpg").unlink()
    corrupt = next((v, f) for v, f, _ in lists["train.txt"] if v == videos[5])
    (raw / "dataset" / corrupt[0] / "video_frame" / f"{corrupt[1]:010d}.jpg").write_bytes(b"junk")
    result, manifest = convert(raw, split_dir, tmp_path / "out_frames", "--source", "frames")
    assert result.exit_code == 0, result.output
    counts = manifest["skipped"]["counts"]
    assert counts["missing_frame_file"] == 2 + 1  # past the shorter stream, past the end, deleted
    assert counts["corrupt_frame_file"] == 1 and "missing_video" not in counts

    strict, _ = convert(raw, split_dir, tmp_path / "out_strict", "--strict")
    assert strict.exit_code != 0 and "(--strict)" in strict.output
    assert "Traceback" not in strict.output
    assert not (tmp_path / "out_strict" / "tag" / "manifest.json").exists()


def test_no_sample_or_an_empty_split_fails_and_writes_nothing(tree, tmp_path):
    raw, split_dir = copy_tree(*tree, tmp_path)
    videos = sorted(p.name for p in (raw / "dataset").iterdir())
    for video in (videos[0], videos[2]):  # the only videos of rough_train
        (raw / "dataset" / video / "video.mp4").write_bytes(b"not a video")
    result, manifest = convert(raw, split_dir, tmp_path / "out", "--source", "video")
    assert result.exit_code == 1 and manifest is None and "Traceback" not in result.output
    assert "Error: split official/rough_train has no sample (skipped inputs:" in result.output
    assert "unreadable_video" in result.output and "nothing was written" in result.output
    result, manifest = convert(raw, split_dir, tmp_path / "out", "--source", "video",
                               "--allow-empty-splits")
    assert result.exit_code == 0 and manifest["split_sets"]["official"]["splits"]["rough_train"][
        "count"] == 0

    for video in videos:
        (raw / "dataset" / video / "video.mp4").write_bytes(b"not a video")
    result, manifest = convert(raw, split_dir, tmp_path / "out2", "--source", "video")
    assert result.exit_code == 1 and manifest is None
    assert "Error: the conversion produced no sample (skipped inputs:" in result.output
    assert not list((tmp_path / "out2").rglob("*-000000.tar"))


def test_strict_fails_on_a_finished_output_with_skips(tree, tmp_path):
    raw, split_dir = copy_tree(*tree, tmp_path)
    video = sorted(p.name for p in (raw / "dataset").iterdir())[0]
    append_lines(split_dir / "train.txt", [f"{video}/{50_000:010d}.jpg,0"])  # past the end
    result, manifest = convert(raw, split_dir, tmp_path / "out", "--source", "video")
    assert result.exit_code == 0 and manifest["skipped"]["counts"] == {"frame_past_end": 1}
    again, _ = convert(raw, split_dir, tmp_path / "out", "--source", "video", "--strict")
    assert again.exit_code == 1 and "Traceback" not in again.output
    assert f"frame_past_end: {video}/0000050000.jpg (--strict; 1 skipped inputs in the " \
           "finished conversion)" in again.output


def test_a_failing_by_video_split_fails_before_any_decoding(tree, tmp_path, monkeypatch):
    decoded = []

    def no_split(profiles):
        raise ValueError("class 7 is on one side only")

    def spy(video_dir, *args):
        decoded.append(video_dir)
        yield from ()
    monkeypatch.setattr(tag_convert, "assign_videos", no_split)
    monkeypatch.setattr(tag_convert, "read_pairs", spy)
    result, manifest = convert(*tree, tmp_path / "out", "--source", "video")
    assert result.exit_code == 1 and manifest is None and decoded == []
    assert "by-video split of the given split files: class 7 is on one side only" in result.output


def test_disk_full_is_one_line_and_the_rerun_resumes(tree, from_video, tmp_path, monkeypatch):
    import errno

    import mvitac.shards.tario as tario
    real_write = tario._HashingFile.write
    written = {"n": 0}

    def fills_the_disk(self, data):  # every byte of a tar passes here: a full disk while packing
        if ".staging" not in str(self.raw.name):
            written["n"] += 1
            if written["n"] > 5:
                raise OSError(errno.ENOSPC, "No space left on device")
        return real_write(self, data)
    monkeypatch.setattr(tario._HashingFile, "write", fills_the_disk)
    result, manifest = convert(*tree, tmp_path / "out", "--source", "video")
    assert result.exit_code == 1 and manifest is None
    assert result.output.splitlines()[-1].startswith("Error: ")
    assert "Traceback" not in result.output
    assert "-000000.tar: No space left on device (free some space and rerun" in result.output
    staged = list((tmp_path / "out" / "tag" / ".staging").glob("*.tar"))
    assert len(staged) == 6  # the staged videos stay

    monkeypatch.setattr(tario._HashingFile, "write", real_write)
    again, manifest = convert(*tree, tmp_path / "out", "--source", "video")
    assert again.exit_code == 0 and "resuming: 6 of 6 units already staged" in again.output
    assert manifest["split_sets"] == from_video[1]["split_sets"]


def test_out_below_a_file_is_one_line(tree, tmp_path):
    (tmp_path / "file").write_text("not a folder")
    result, _ = convert(*tree, tmp_path / "file" / "out", "--source", "video")
    assert result.exit_code == 1 and "Traceback" not in result.output
    assert result.output.strip().splitlines()[-1] == (
        f"Error: {tmp_path / 'file' / 'out' / 'tag'}: Not a directory (a part of the "
        "path is a file, not a folder)")


def test_auto_source_takes_what_the_frame_folders_lack_from_the_mp4(tree, lists, from_video,
                                                                    tmp_path):
    raw, split_dir = copy_tree(*tree, tmp_path)
    listed = [(v, f) for v, f, _ in lists["train.txt"]]
    gone, corrupt = listed[3], listed[40]
    (raw / "dataset" / gone[0] / "gelsight_frame" / f"{gone[1]:010d}.jpg").unlink()
    (raw / "dataset" / corrupt[0] / "video_frame" / f"{corrupt[1]:010d}.jpg").write_bytes(b"junk")
    result, manifest = convert(raw, split_dir, tmp_path / "out")  # --source auto
    assert result.exit_code == 0 and "skipped nothing" in result.output, result.output
    ours = read_shards(tmp_path / "out" / "tag", "official", "material_train")
    decoded = read_shards(from_video[0], "official", "material_train")
    assert len(ours) == len(lists["train.txt"])
    for video, frame in (gone, corrupt):  # exactly what --source video makes of them
        key = f"{video}-{frame:010d}"
        assert ours[key]["vision.jpg"] == decoded[key]["vision.jpg"]
        assert ours[key]["tactile.jpg"] == decoded[key]["tactile.jpg"]
        assert frame in manifest["tag"]["videos"][video]["frames_from_video"]
    untouched = f"{listed[5][0]}-{listed[5][1]:010d}"
    name = f"{listed[5][1]:010d}.jpg"
    assert ours[untouched]["vision.jpg"] == (raw / "dataset" / listed[5][0] / "video_frame"
                                             / name).read_bytes()
    assert any("decoded from their mp4 files" in note for note in manifest["notes"])


def test_bom_and_a_frame_on_both_sides(tree, lists, tmp_path):
    raw, split_dir = copy_tree(*tree, tmp_path)
    train = split_dir / "train.txt"
    train.write_bytes(b"\xef\xbb\xbf" + train.read_bytes())  # a UTF-8 byte-order mark
    video, frame, material = lists["test.txt"][0]
    append_lines(train, [f"{video}/{frame:010d}.jpg,{material}"])  # also in test.txt
    result, manifest = convert(raw, split_dir, tmp_path / "out", "--split-set", "official")
    assert result.exit_code == 0, result.output
    assert manifest["skipped"]["counts"] == {"train_test_overlap": 1}
    splits = manifest["split_sets"]["official"]["splits"]
    assert splits["material_train"]["count"] == len(lists["train.txt"])  # the BOM line is kept
    assert splits["material_test"]["count"] == len(lists["test.txt"])
    train_keys = read_shards(tmp_path / "out" / "tag", "official", "material_train")
    first = lists["train.txt"][0]
    assert f"{first[0]}-{first[1]:010d}" in train_keys
    assert f"{video}-{frame:010d}" not in train_keys
    assert any("kept in the test split only" in note for note in manifest["notes"])
    report = manifest["tag"]["split_files"]["train.txt"]
    assert report["lines"] == report["samples"] + sum(report["skipped"].values())


def test_material_from_label_txt_and_null_when_unknown(tree, lists, tmp_path):
    raw, split_dir = copy_tree(*tree, tmp_path)
    rough = {(v, f): c for v, f, c in lists["train_rough.txt"]}
    (a, b) = [(v, f) for v, f, _ in lists["train.txt"] if (v, f) in rough][:2]
    kept = [ln for ln in (split_dir / "train.txt").read_text().split("\n")
            if not ln.startswith((f"{a[0]}/{a[1]:010d}", f"{b[0]}/{b[1]:010d}"))]
    (split_dir / "train.txt").write_text("\n".join(kept))
    labels = [ln for ln in (raw / "label.txt").read_text().split("\n")
              if not ln.startswith(f"{b[0]}/{b[1]:010d}")]
    (raw / "label.txt").write_text("\n".join(labels))
    result, manifest = convert(raw, split_dir, tmp_path / "out", "--split-set", "official")
    assert result.exit_code == 0, result.output
    samples = read_shards(tmp_path / "out" / "tag", "official", "rough_train")
    meta_a = json.loads(samples[f"{a[0]}-{a[1]:010d}"]["json"])
    meta_b = json.loads(samples[f"{b[0]}-{b[1]:010d}"]["json"])
    material = dict(((v, f), c) for v, f, c in lists["train.txt"])
    assert meta_a["material"] == material[a] and meta_a["rough_smooth"] == rough[a]
    assert [s["file"] for s in meta_a["sources"]] == ["train_rough.txt"]
    assert meta_b["material"] is None and meta_b["hard_soft"] is None
    assert meta_b["material_name"] is None and meta_b["rough_smooth"] == rough[b]


def test_user_mistakes_get_one_line_errors(tree, tmp_path):
    raw, split_dir = copy_tree(*tree, tmp_path)
    cases = []
    (raw / "label.txt").rename(raw / "label.bak")
    cases.append((raw, split_dir, "label.txt"))
    cases.append((tmp_path, split_dir, "did you mean"))  # the folder above touch_and_go/
    cases.append((tmp_path / "nowhere", split_dir, "is not a folder"))
    for raw_root, splits, words in cases:
        result, _ = convert(raw_root, splits, tmp_path / "out")
        assert result.exit_code == 2 and words in result.output, result.output
        assert "Traceback" not in result.output
    (raw / "label.bak").rename(raw / "label.txt")
    shutil.rmtree(raw / "dataset")
    result, _ = convert(raw, split_dir, tmp_path / "out")
    assert result.exit_code == 2 and "dataset/" in result.output
    (split_dir / "test_rough.txt").unlink()
    result, _ = convert(tree[0], split_dir, tmp_path / "out")
    assert result.exit_code == 2 and "test_rough.txt" in result.output


def test_parts_merge_into_the_whole(tree, from_video, tmp_path):
    out = tmp_path / "out"
    for part in (0, 1):
        result, _ = convert(*tree, out, "--source", "video", "--num-parts", 2, "--part", part)
        assert result.exit_code == 0, result.output
    merged = merge_parts(out / "tag")
    whole = from_video[1]
    for set_name, entry in whole["split_sets"].items():
        for split, info in entry["splits"].items():
            assert merged.split(set_name, split).count == info["count"]
    names = [s.name for s in merged.split("official", "material_train").shards]
    assert {n.split("-")[1] for n in names} == {"000", "001"}  # material_train-001-000000.tar
    assert validate_dataset(out / "tag", progress=False) == []


def _listed_and_found(dataset_dir: Path) -> tuple[set[str], set[str]]:
    """Shard paths (relative) the manifest lists, and the shard-named tars a glob finds."""
    manifest = json.loads((dataset_dir / "manifest.json").read_text())
    listed = {f"{set_name}/{shard['name']}" for set_name, entry in manifest["split_sets"].items()
              for info in entry["splits"].values() for shard in info["shards"]}
    found = {str(p.relative_to(dataset_dir)) for p in dataset_dir.glob("*/*.tar")}
    return listed, found


def test_a_whole_run_removes_what_earlier_runs_wrote_that_it_does_not_make(tree, tmp_path):
    """A narrower --split-set after 'all', or a whole run after job-array parts, left the earlier
    shards beside the new ones: a glob of a split found them, unchecked, and no manifest listed
    them."""
    out = tmp_path / "out"
    for part in (0, 1):
        result, _ = convert(*tree, out, "--source", "video", "--num-parts", 2, "--part", part)
        assert result.exit_code == 0, result.output
    merge_parts(out / "tag")
    result, manifest = convert(*tree, out, "--source", "video")
    assert result.exit_code == 0, result.output
    listed, found = _listed_and_found(out / "tag")
    assert found == listed and all("-000-" not in n and "-001-" not in n for n in found)
    assert not list((out / "tag").glob("*manifest.part-*"))
    result, manifest = convert(*tree, out, "--source", "video", "--split-set", "official")
    assert result.exit_code == 0, result.output
    assert set(manifest["split_sets"]) == {"official"}
    listed, found = _listed_and_found(out / "tag")
    assert found == listed and not (out / "tag" / "by_video").exists()
    assert validate_dataset(out / "tag", progress=False) == []


def test_a_run_killed_while_packing_a_narrower_choice_recovers_with_either_choice(
        tree, tmp_path, monkeypatch):
    """Killed while packing --split-set official after 'all': the earlier generation (both split
    sets) is still published and valid, and a rerun with the narrower choice or with the
    earlier one ends with exactly what its manifest lists."""
    import mvitac.converters.engine as engine

    out = tmp_path / "out"
    result, before = convert(*tree, out, "--source", "video")
    assert result.exit_code == 0

    def killed(*args, **kwargs):
        raise RuntimeError("power cut")

    monkeypatch.setattr(engine, "pack_splits", killed)
    with pytest.raises(RuntimeError, match="power cut"):
        tag_convert.convert_tag(tree[0], out, tree[1], source="video", split_set="official",
                                opts=ConvertOptions())
    monkeypatch.undo()
    assert json.loads((out / "tag" / "manifest.json").read_text()) == before
    assert validate_dataset(out / "tag", progress=False) == []
    for choice in ("all", "official"):
        result, manifest = convert(*tree, out, "--source", "video", "--split-set", choice)
        assert result.exit_code == 0, result.output
        listed, found = _listed_and_found(out / "tag")
        assert found == listed and validate_dataset(out / "tag", progress=False) == []
    assert set(manifest["split_sets"]) == {"official"}
    assert not (out / "tag" / "by_video").exists()


def test_resize(tree, tmp_path):
    result, manifest = convert(*tree, tmp_path / "out", "--resize", 24, "--split-set", "official")
    assert result.exit_code == 0, result.output
    sample = next(iter(read_shards(tmp_path / "out" / "tag", "official", "rough_test").values()))
    assert jpeg_rgb(sample["vision.jpg"]).shape == (24, 32, 3)
    assert jpeg_rgb(sample["tactile.jpg"]).shape == (24, 32, 3)
    assert manifest["options"]["resize"] == 24
