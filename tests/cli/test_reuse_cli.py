"""Helpful one-line errors and one spelling of split-set names on the command line."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from mvitac.cli.convert_tag import tag_command
from mvitac.cli.main import main
from mvitac.cli.probe import main as probe_main
from mvitac.cli.train import main as train_main
from mvitac.synthetic.tag import generate_tag
from shard_helpers import TAG_SMALL, convert_calandra, convert_tag


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli")
    return {"tag": convert_tag(root), "calandra": convert_calandra(root)}


def one_line_error(result) -> str:
    assert result.exit_code != 0 and "Traceback" not in result.output, result.output
    lines = [ln for ln in result.output.splitlines() if ln.startswith("Error")]
    assert len(lines) == 1, result.output
    return lines[0]


def test_mvitac_train_points_to_mvitac_train():
    error = one_line_error(CliRunner().invoke(main, ["train", "OUT/tag/by_video/train-*.tar"]))
    assert "mvitac-train OUT/tag/by_video/train-*.tar" in error


def test_a_dataset_folder_given_to_mvitac_train_lists_its_split_folders(folders, tmp_path, capsys):
    tag = folders["tag"]
    assert train_main([str(tag), "--out", str(tmp_path / "r"), "--steps", "1"]) == 1
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1 and "Traceback" not in error, error
    assert f"{tag} is a dataset folder" in error
    assert "by_video/ (test, train); official/ (material_test, material_train, rough_test, " \
           "rough_train)" in error
    assert f"'{tag}/by_video/train-*.tar'" in error
    assert train_main([str(tag.parent), "--out", str(tmp_path / "r"), "--steps", "1"]) == 1
    error = capsys.readouterr().err.strip()
    assert "holds dataset folders (calandra/, tag/), not shards" in error, error


def test_a_calandra_task_on_tag_shards_names_the_dataset_it_needs(folders, tmp_path):
    tag = folders["tag"]
    result = CliRunner().invoke(probe_main, [
        "--encoders", "random", "--arch", "tiny", "--task", "grasp", "--no-cache",
        "--train", str(tag / "by_video" / "train-*.tar"), "--test", str(tag / "by_video" / "test-*.tar"),
        "--out", str(tmp_path / "o"), "--workers", "0", "--image-size", "32"])
    error = one_line_error(result)
    assert "task grasp needs calandra shards" in error and "holds tag shards (Touch-and-Go)" in error


def test_inspect_accepts_either_spelling_and_lists_the_valid_names(folders, tmp_path):
    for spelling in ("by-video", "by_video"):
        result = CliRunner().invoke(main, ["inspect", str(folders["tag"]), "--split-set", spelling,
                                           "--sheet", str(tmp_path / "s.png"), "-n", "2"])
        assert result.exit_code == 0, result.output
        assert "contact sheet (by_video/" in result.output
    error = one_line_error(CliRunner().invoke(main, ["inspect", str(folders["tag"]), "--split-set",
                                                     "videos", "--sheet", str(tmp_path / "s.png")]))
    assert "no split set 'videos'" in error and "by_video, official" in error


def test_convert_takes_the_folder_spelling(tmp_path):
    raw, splits = generate_tag(tmp_path / "raw", seed=3, **TAG_SMALL)
    result = CliRunner().invoke(tag_command, [str(raw), str(tmp_path / "out"), "--splits",
                                              str(splits), "--split-set", "by_video"])
    assert result.exit_code == 0, result.output
    manifest = json.loads((tmp_path / "out" / "tag" / "manifest.json").read_text())
    assert set(manifest["split_sets"]) == {"by_video"}
