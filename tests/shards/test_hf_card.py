"""The dataset cards are Hugging Face dataset cards: every config of both datasets loads with
``datasets`` (offline) and gives exactly the manifest's splits, counts and samples."""

from __future__ import annotations

import os

os.environ["HF_DATASETS_OFFLINE"] = "1"  # before datasets is imported: it reads them once
os.environ["HF_HUB_OFFLINE"] = "1"

import json
import shutil

import datasets
import pytest
import yaml

from mvitac.shards import make_sample, schema
from shard_helpers import convert_calandra, convert_tag, jpeg, manifest_paths, pack_dataset, tar_samples

# Hand-written: config -> {Hugging Face split: manifest split} (split set in the name).
EXPECTED = {
    "tag": {"by_video": ("by_video", {"train": "train", "test": "test"}),
            "official_material": ("official", {"train": "material_train", "test": "material_test"}),
            "official_rough": ("official", {"train": "rough_train", "test": "rough_test"})},
    "calandra": {f"mvitac-40_{p}": ("mvitac-40", {"train": f"train_{p}", "test": f"test_{p}"})
                 for p in ("before", "during", "after")},
}
DEFAULT = {"tag": "by_video", "calandra": "mvitac-40_during"}


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("reuse")
    return {"tag": convert_tag(root), "calandra": convert_calandra(root)}


def front_matter(folder) -> dict:
    text = (folder / "README.md").read_text()
    assert text.startswith("---\n")
    return yaml.safe_load(text.split("---\n")[1])


def load(folder, config, tmp_path):
    return datasets.load_dataset(str(folder), config, cache_dir=str(tmp_path / "hf-cache"))


@pytest.mark.parametrize("name", ["tag", "calandra"])
def test_every_config_loads_with_the_manifests_splits(folders, name, tmp_path):
    folder = folders[name]
    meta = front_matter(folder)
    assert {c["config_name"] for c in meta["configs"]} == set(EXPECTED[name])
    assert [c["config_name"] for c in meta["configs"] if c.get("default")] == [DEFAULT[name]]
    manifest = json.loads((folder / "manifest.json").read_text())
    for config, (split_set, sides) in EXPECTED[name].items():
        loaded = load(folder, config, tmp_path)
        assert set(loaded) == set(sides)
        keys = {}
        for hf_split, split in sides.items():
            rows = loaded[hf_split]
            assert len(rows) == manifest["split_sets"][split_set]["splits"][split]["count"]
            expected = tar_samples(manifest_paths(folder, split_set, split))
            got = {row["__key__"]: row["json"] for row in rows.select_columns(["__key__", "json"])}
            assert got == expected  # every sample, every json key and value, nulls kept
            keys[hf_split] = set(got)
        assert not keys["train"] & keys["test"], config
        first = loaded["train"][0]
        assert first["vision.jpg"].size[0] > 0  # images decode (PIL)


def null_first_dataset(folder):
    """A TAG-like folder whose first samples all have a null ``rough_smooth`` (seed 1 puts the two
    labelled frames 15th and 24th; made with the shard library
    only: frames of video A have no rough label, the two frames of video B have 0 and 1)."""
    samples = {video: [make_sample(
        schema.tag_key(video, f), {schema.VISION: jpeg(f), schema.TACTILE: jpeg(f + 1)},
        {"dataset": "tag", "episode": video, "video_id": video, "frame": f, "material": 0,
         "material_name": "concrete", "hard_soft": 0, "sources": [],
         "rough_smooth": f if rough else None}) for f in range(frames)]
        for video, frames, rough in (("20220101_000000", 40, None), ("20220102_000000", 2, "frame"))}
    manifest = pack_dataset(folder, samples, {"train": list(samples)},
                            labels={"rough_smooth": ["smooth", "rough"]}, seed=1, max_count=1000,
                            card=True)
    return manifest


def test_null_labels_at_the_start_do_not_break_loading(tmp_path):
    """Type inference from the first rows would see only null; the declared features decide."""
    folder = tmp_path / "tag"
    null_first_dataset(folder)
    first = list(tar_samples(manifest_paths(folder, "by_video", "train")).values())
    assert all(m["rough_smooth"] is None for m in first[:5])  # the case this test is about
    rows = load(folder, "by_video", tmp_path)["train"]
    assert len(rows) == 42
    assert sorted(r["rough_smooth"] for r in rows["json"] if r["rough_smooth"] is not None) == [0, 1]


def test_default_config_and_a_moved_folder(folders, tmp_path):
    moved = tmp_path / "elsewhere" / "renamed"
    shutil.copytree(folders["tag"], moved)
    loaded = datasets.load_dataset(str(moved), cache_dir=str(tmp_path / "hf-cache"))
    manifest = json.loads((moved / "manifest.json").read_text())
    for split in ("train", "test"):
        assert len(loaded[split]) == manifest["split_sets"]["by_video"]["splits"][split]["count"]
        assert all(str(moved) in url for url in loaded[split]["__url__"])


def test_licence_and_citations(folders):
    tag, calandra = (folders[n] for n in ("tag", "calandra"))
    assert front_matter(tag)["license"] == "cc-by-4.0"
    assert front_matter(calandra)["license"] == "cc-by-nc-nd-4.0"
    for folder in (tag, calandra):
        meta = front_matter(folder)
        assert meta["pretty_name"] and meta["task_categories"] and "webdataset" in meta["tags"]
    tag_text, cal_text = ((f / "README.md").read_text() for f in (tag, calandra))
    assert "CC BY 4.0" in tag_text and "@inproceedings{yang2022touch" in tag_text
    assert "CC BY-NC-ND 4.0" in cal_text and "@inproceedings{calandra2017feeling" in cal_text
    assert "Do not publish or share these converted shards" in cal_text
    assert all("@inproceedings{dave2024mvitac" in t for t in (tag_text, cal_text))
