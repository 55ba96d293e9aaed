"""A dataset folder is self-contained: moved, copied or renamed, it reads only its own shards."""

from __future__ import annotations

import shutil

from click.testing import CliRunner

from mvitac.cli.main import main
from mvitac.shards import read_split
from mvitac.shards.validate import validate_dataset
from shard_helpers import build


def keys_and_pixels(dataset_dir, split):
    return sorted((s["__key__"], bytes(s["vision.jpg"])) for s in read_split(dataset_dir, "by_video", split))


def test_renamed_copy_reads_itself_not_its_sibling(tmp_path):
    build(tmp_path / "tag", seed=0)
    expected = {split: keys_and_pixels(tmp_path / "tag", split) for split in ("train", "test")}
    assert len(expected["train"]) == 12 and len(expected["test"]) == 6

    shutil.copytree(tmp_path / "tag", tmp_path / "elsewhere" / "tag_copy")
    shutil.move(tmp_path / "tag", tmp_path / "tag_moved")
    # A different dataset now sits where the original was (e.g. a resized variant).
    build(tmp_path / "tag", order=list(reversed(list(__import__("shard_helpers").VIDEOS))),
          train=("20220103_000000",), seed=5)

    for folder in (tmp_path / "tag_moved", tmp_path / "elsewhere" / "tag_copy"):
        assert validate_dataset(folder, progress=False) == []
        for split in ("train", "test"):
            assert keys_and_pixels(folder, split) == expected[split]
        result = CliRunner().invoke(main, ["validate", "--no-progress", str(folder)])
        assert result.exit_code == 0 and "valid" in result.output, result.output
        # the samples counted must be the folder's own: 12 train + 6 test
        result = CliRunner().invoke(main, ["inspect", str(folder), "--sheet", str(tmp_path / "s.png")])
        assert result.exit_code == 0, result.output
        assert "12" in result.output and "6" in result.output
