"""`mvitac validate` and `mvitac inspect` as a user runs them."""

from __future__ import annotations

import cv2
from click.testing import CliRunner

from mvitac.cli.main import main
from shard_helpers import build, shard_file


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def test_validate_ok_and_tampered(tmp_path):
    build(tmp_path / "tag")
    result = run("validate", "--no-progress", tmp_path)  # OUT: every dataset inside
    assert result.exit_code == 0, result.output
    assert "valid" in result.output and "validating" not in result.output
    shard = shard_file(tmp_path / "tag" / "by_video", "test-000001")
    data = bytearray(shard.read_bytes())
    data[1500] ^= 1  # inside a member's data
    shard.write_bytes(bytes(data))
    result = run("validate", "--quiet", tmp_path / "tag")  # the old spelling still works
    assert result.output.startswith("warning: --quiet is deprecated: use --no-progress\n")
    assert result.exit_code == 1
    assert shard.name in result.output and "sha256" in result.output


def test_validate_without_manifest_is_one_line(tmp_path):
    result = run("validate", tmp_path)
    assert result.exit_code == 1 and result.output.count("\n") == 1
    assert "manifest.json" in result.output and "Traceback" not in result.output


def test_inspect_summary_and_contact_sheet(tmp_path):
    build(tmp_path / "tag")
    sheet = tmp_path / "sheet.png"
    result = run("inspect", tmp_path / "tag", "--sheet", sheet, "-n", "4")
    assert result.exit_code == 0, result.output
    assert "by_video" in result.output and "train" in result.output
    assert "hard_soft: hard: 6, soft: 6" in result.output  # train = materials 0 and 7
    image = cv2.imread(str(sheet))
    assert image is not None and image.shape[0] > 2 * 128 and image.shape[1] > 2 * 2 * 128
    result = run("inspect", tmp_path / "tag", "--split", "nope", "--sheet", sheet)
    assert result.exit_code == 1 and "no split 'nope'" in result.output


def test_inspect_names_a_missing_shard(tmp_path):
    build(tmp_path / "tag")
    shard = shard_file(tmp_path / "tag" / "by_video", "train-000001")
    shard.unlink()
    result = run("inspect", tmp_path / "tag", "--sheet", tmp_path / "s.png")
    assert result.exit_code == 1 and "Traceback" not in result.output
    assert shard.name in result.output and "mvitac validate" in result.output


def test_inspect_says_so_when_the_sheet_cannot_be_written(tmp_path):
    """The sheet was reported written when OpenCV could not write it (an unknown extension, an
    unwritable folder), and a non-.png name may be a file of the dataset itself."""
    build(tmp_path / "tag")
    manifest = (tmp_path / "tag" / "manifest.json").read_bytes()
    result = run("inspect", tmp_path / "tag", "--sheet", tmp_path / "tag" / "manifest.json")
    assert result.exit_code == 2 and "give a name ending in .png" in result.output
    assert (tmp_path / "tag" / "manifest.json").read_bytes() == manifest
    (tmp_path / "a-file").write_text("")
    result = run("inspect", tmp_path / "tag", "--sheet", tmp_path / "a-file" / "sheet.png")
    assert result.exit_code == 1 and "Traceback" not in result.output
    assert "cannot write the contact sheet" in result.output and "contact sheet (" not in result.output
    result = run("inspect", tmp_path / "tag", "--split-set", "by_video", "--split", "train",
                 "-n", "100000", "--sheet", tmp_path / "s.png")
    assert result.exit_code == 0 and "by_video/train, 12 samples" in result.output
