"""``mvitac audit``: shared groups, frame distances and near-duplicates, found in data with
planted leaks (a test frame listed in train; a test grasp's touch copied into a training grasp)
and computed by hand from small split files."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from mvitac.audit import audit_paths, phash
from mvitac.audit.lists import audit_tag_lists
from mvitac.cli.convert_calandra import calandra_command
from mvitac.cli.convert_tag import tag_command
from mvitac.cli.main import main
from mvitac.synthetic.calandra import generate_calandra
from mvitac.synthetic.tag import generate_tag
from tag_helpers import read_list

TRAIN_OBJECTS = {"red_apple", "aspirin", "plastic_duck", "fox_head", "lime", "plastic_cow"}


def pair(audit, split_set, test):
    info = audit["datasets"][0]["split_sets"][split_set]
    return next(p for p in info["pairs"] if p["test"] == test)


def _tag(root, plant: bool):
    """A TAG tree converted from extracted frames (passed through untouched); with ``plant``, a
    test frame's GelSight JPEG is copied over a training frame's (the planted leak)."""
    raw, splits = generate_tag(root / "raw", seed=1, videos=6, frames=60, width=64, height=48,
                               extract_frames=True)
    if plant:
        (video, frame, _), = read_list(splits / "test.txt")[:1]
        (target, target_frame, _), = read_list(splits / "train.txt")[:1]
        source = raw / "dataset" / video / "gelsight_frame" / f"{frame:010d}.jpg"
        (raw / "dataset" / target / "gelsight_frame" / f"{target_frame:010d}.jpg").write_bytes(
            source.read_bytes())
    result = CliRunner().invoke(tag_command, [str(raw), str(root / "out"), "--splits", str(splits)])
    assert result.exit_code == 0, result.output
    return root / "out" / "tag", splits


@pytest.fixture(scope="module")
def tag(tmp_path_factory):
    return _tag(tmp_path_factory.mktemp("audit_tag"), plant=True)


def test_a_test_frame_copied_into_train_is_found(tag, tmp_path):
    dataset, splits = tag
    audit = audit_paths([dataset])
    material = pair(audit, "official", "material_test")
    assert material["near_duplicates"] == 1 and material["nearest_hamming"]["min"] == 0
    assert material["shared_samples"] == 0  # a copy under another key: only the hash finds it
    clean = pair(audit_paths([_tag(tmp_path, plant=False)[0]]), "official", "material_test")
    assert clean["near_duplicates"] == 0 and clean["nearest_hamming"]["min"] > 0
    train, test = read_list(splits / "train.txt"), read_list(splits / "test.txt")
    by_hand = {v for v, _, _ in train} & {v for v, _, _ in test}
    assert set(material["shared_groups"]) == by_hand and by_hand  # split by touch: videos shared
    assert material["frame_distance"]["in_videos_with_training_frames"] == sum(
        v in by_hand for v, _, _ in test)
    by_video = pair(audit, "by_video", "test")
    assert by_video["shared_groups"] == [] and by_video["shared_samples"] == 0
    assert by_video["frame_distance"]["in_videos_with_training_frames"] == 0
    lists = audit_tag_lists(splits)["pairs"]["material"]
    assert lists["frames_listed_in_both"] == 0 and set(lists["shared_groups"]) == by_hand


@pytest.fixture(scope="module")
def calandra(tmp_path_factory):
    root = tmp_path_factory.mktemp("audit_calandra")
    files = generate_calandra(root / "raw", files=2, grasps_per_file=12, seed=2)
    clean = _convert(root / "raw", root / "clean")
    with h5py.File(files[0], "r+") as h5:  # copy a test grasp's touch into a training grasp
        names = {g: h5["data"][g].attrs["object_name"].decode() for g in h5["data"]}
        source = next(g for g, o in names.items() if o in {"metal_can", "soft_zebra",
                                                          "fake_flower_in_pot"})
        target = next(g for g, o in names.items() if o in TRAIN_OBJECTS)
        for finger in "AB":
            h5["data"][target][f"gelsight{finger}_during"][...] = \
                h5["data"][source][f"gelsight{finger}_during"][...]
    return clean, _convert(root / "raw", root / "planted")


def _convert(raw, out):
    result = CliRunner().invoke(calandra_command, [str(raw), str(out), "--split", "mvitac-40"])
    assert result.exit_code == 0, result.output
    return out / "calandra"


def test_a_test_grasp_copied_into_train_is_found_and_after_is_flagged(calandra):
    clean, planted = calandra
    before = pair(audit_paths([clean]), "mvitac-40", "test_during")
    after = pair(audit_paths([planted]), "mvitac-40", "test_during")
    assert before["shared_groups"] == [] and before["near_duplicates"] == 0
    assert after["near_duplicates"] == 1 and after["nearest_hamming"]["min"] == 0
    info = audit_paths([clean])["datasets"][0]["split_sets"]["mvitac-40"]
    assert info["phases"]["train_during"] == {"during": before["train_count"]}
    assert set(info["phases"]["test_after"]) == {"after"}
    flagged = {w.split(":")[0] for w in info["warnings"]}
    assert flagged == {"mvitac-40/train_after", "mvitac-40/test_after"}


def test_split_files_alone_by_hand(tmp_path):
    lines = {"train.txt": ["A/0000000010.jpg,1", "A/0000000011.jpg,1", "B/0000000005.jpg,2"],
             "test.txt": ["A/0000000011.jpg,1", "A/0000000030.jpg,3", "C/0000000001.jpg,4",
                          "not a line"],
             "train_rough.txt": ["B/0000000005.jpg,0"], "test_rough.txt": ["D/0000000002.jpg,1"]}
    for name, content in lines.items():
        (tmp_path / name).write_text("\n".join(content))
    audit = audit_tag_lists(tmp_path)["pairs"]
    material = audit["material"]
    assert material["shared_groups"] == ["A"] and material["frames_listed_in_both"] == 1
    assert material["unparsed_lines"] == 1 and material["test_lines"] == 3
    d = material["frame_distance"]  # A/11 is in train (0); A/30 is 19 from A/11; C has none
    assert (d["in_videos_with_training_frames"], d["min"], d["max"], d["within_0"]) == (2, 0, 19, 1)
    assert audit["rough"]["shared_group_count"] == 0
    assert audit["rough"]["frame_distance"]["in_videos_with_training_frames"] == 0
    pretraining = audit["rough_test_in_pretraining"]  # D is not in train.txt either
    assert pretraining["shared_groups"] == [] and pretraining["frames_listed_in_both"] == 0


def test_dhash_and_nearest_against_brute_force():
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (6, 24, 32, 3), dtype=np.uint8)
    hashes = np.stack([phash.dhash(i) for i in images])
    assert hashes.shape == (6, phash.BITS // 8)
    noisy = np.clip(images[2].astype(int) + rng.integers(-2, 3, images[2].shape), 0, 255)
    assert phash.nearest(phash.dhash(noisy.astype(np.uint8))[None], hashes[2:3])[0] <= 12
    bits = np.unpackbits(hashes, axis=1).astype(int)
    brute = [min(int(np.abs(bits[i] - bits[j]).sum()) for j in range(3, 6)) for i in range(3)]
    assert phash.nearest(hashes[:3], hashes[3:]).tolist() == brute
    assert phash.dhash(np.concatenate([images[0], images[1]], -1)).tolist() == \
        np.concatenate([hashes[0], hashes[1]]).tolist()


def test_command_prints_writes_json_and_refuses_other_folders(tag, tmp_path):
    dataset, splits = tag
    out = tmp_path / "audit.json"
    result = CliRunner().invoke(main, ["audit", str(dataset), str(splits), "--json", str(out)])
    assert result.exit_code == 0, result.output
    assert "official" in result.output and "split files" in result.output
    written = json.loads(out.read_text())
    assert len(written["datasets"]) == 1 and len(written["lists"]) == 1
    bad = CliRunner().invoke(main, ["audit", str(tmp_path)])
    assert bad.exit_code == 1 and "neither a converted dataset" in bad.output
    assert "Traceback" not in bad.output
