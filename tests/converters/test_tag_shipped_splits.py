"""The official TAG split files shipped in splits/tag/official: verbatim, with their licence and
sha256, used by ``mvitac-convert tag`` when no ``--splits`` folder is given, and a given folder
whose files differ from them is named in the output and the manifest."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from mvitac.cli.convert_tag import tag_command
from mvitac.synthetic.tag import generate_tag
from tag_helpers import SHIPPED, SPLIT_OF_FILE, read_list, rename_videos

# Real video ids whose first 200 frames the shipped lists name: material train and test,
# rough train, rough test (found by reading the lists; the counts below are independent).
REAL_IDS = ["20220319_002203", "20220515_135653", "20220516_194658", "20220410_033718"]
FRAMES = 200


def listed_sums() -> dict[str, str]:
    """``{name: sha256}`` from SHA256SUMS (the ``sha256sum`` format: digest, two spaces, name)."""
    pairs = (line.split("  ") for line in (SHIPPED / "SHA256SUMS").read_text().splitlines())
    return {name: digest for digest, name in pairs}


def test_the_shipped_files_are_listed_with_their_sha256_and_licence():
    listed = listed_sums()
    assert sorted(listed) == sorted(SPLIT_OF_FILE)
    for name, digest in listed.items():
        assert hashlib.sha256((SHIPPED / name).read_bytes()).hexdigest() == digest
    licence = (SHIPPED / "LICENSE").read_text()
    assert "Copyright (c) 2022, Fengyu Yang and Andrew Owens" in licence
    assert "Redistributions of source code must retain the above copyright notice" in licence
    # the by_video split was made from exactly these files
    made_from = json.loads((SHIPPED.parent / "by_video.json").read_text())["made_from"]
    assert {name: entry["sha256"] for name, entry in made_from.items()} == listed


def convert(raw, out, *args):
    result = CliRunner().invoke(tag_command, [str(raw), str(out), "--split-set", "official",
                                              *map(str, args)])
    assert result.exit_code == 0, result.output
    return result.output, json.loads((Path(out) / "tag" / "manifest.json").read_text())


def split_record(manifest: dict) -> dict:
    (record,) = [s for s in manifest["sources"] if "split_files" in s]
    return record


@pytest.fixture(scope="module")
def real_ids_tree(tmp_path_factory):
    """A synthetic raw tree whose four videos carry real ids (and 200 frames each)."""
    raw, split_dir = generate_tag(tmp_path_factory.mktemp("raw"), videos=4, frames=FRAMES,
                                  width=32, height=24, seed=2)
    rename_videos(raw, split_dir, dict(zip(sorted(p.name for p in (raw / "dataset").iterdir()),
                                           REAL_IDS)))
    return raw


@pytest.fixture(scope="module")
def shipped_run(real_ids_tree, tmp_path_factory):
    return convert(real_ids_tree, tmp_path_factory.mktemp("out"))


def test_without_splits_the_shipped_lists_are_used_and_said(shipped_run):
    output, manifest = shipped_run
    assert "split files: the official lists shipped with mvitac (splits/tag/official" in output
    assert split_record(manifest) == {"split_files": "shipped", "split_dir": "splits/tag/official",
                                      "differs_from_shipped": []}
    sums = listed_sums()
    assert {k: v for k, v in manifest["options"]["inputs_sha256"].items() if k in sums} == sums
    # every line of the shipped lists that names one of the first 200 frames of these videos is
    # a sample of its split, read independently from the shipped file
    for name, split in SPLIT_OF_FILE.items():
        want = {(v, f) for v, f, _ in read_list(SHIPPED / name) if v in REAL_IDS and f < FRAMES}
        info = manifest["split_sets"]["official"]["splits"][split]
        assert info["count"] == len(want) > 0, name


def test_a_splits_folder_with_the_same_files_says_so(real_ids_tree, tmp_path):
    given = tmp_path / "lists"
    shutil.copytree(SHIPPED, given)
    output, manifest = convert(real_ids_tree, tmp_path / "out", "--splits", given)
    assert f"split files: {given.resolve()} (the same as the shipped official lists)" in output
    assert split_record(manifest) == {"split_files": "given", "split_dir": str(given.resolve()),
                                      "differs_from_shipped": []}


def test_a_splits_folder_that_differs_is_named_in_output_and_manifest(real_ids_tree, shipped_run,
                                                                      tmp_path):
    given = tmp_path / "lists"
    shutil.copytree(SHIPPED, given)
    lines = (given / "test.txt").read_text().split("\n")
    (given / "test.txt").write_text("\n".join(lines[1:]))  # one line fewer
    (given / "train.txt").rename(given / "pretrain.txt")  # the authors' other name, same bytes
    output, manifest = convert(real_ids_tree, tmp_path / "out", "--splits", given)
    assert (f"split files: {given.resolve()}: test.txt differ from the official lists shipped "
            "with mvitac") in output
    assert split_record(manifest) == {"split_files": "given", "split_dir": str(given.resolve()),
                                      "differs_from_shipped": ["test.txt"]}
    (source,) = [s for s in manifest["sources"] if s.get("file") == "test.txt"]
    assert source["sha256"] == hashlib.sha256((given / "test.txt").read_bytes()).hexdigest()
    assert manifest["split_sets"]["official"]["splits"]["material_train"]["count"] == \
        shipped_run[1]["split_sets"]["official"]["splits"]["material_train"]["count"]
