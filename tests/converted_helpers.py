"""Small converted datasets of both kinds, made from synthetic raw data by the real converters
(for the tests of what other projects read: cards, wids indexes, the dataset API)."""

from __future__ import annotations

import json
import tarfile
from pathlib import Path

from click.testing import CliRunner

from mvitac.cli.convert_calandra import calandra_command
from mvitac.cli.convert_tag import tag_command
from mvitac.synthetic.calandra import generate_calandra
from mvitac.synthetic.tag import generate_tag

TAG_SMALL = dict(videos=6, frames=60, width=32, height=24, materials=(0, 1, 7, 8))


def convert_tag(root: Path) -> Path:
    raw, splits = generate_tag(root / "raw_tag", seed=3, **TAG_SMALL)
    result = CliRunner().invoke(tag_command, [str(raw), str(root / "out"), "--splits", str(splits),
                                              "--shard-max-count", "7"])
    assert result.exit_code == 0, result.output
    return root / "out" / "tag"


def convert_calandra(root: Path) -> Path:
    generate_calandra(root / "raw_calandra", files=2, grasps_per_file=12, seed=4)
    result = CliRunner().invoke(calandra_command, [str(root / "raw_calandra"), str(root / "out"),
                                                   "--split", "mvitac-40", "--shard-max-count", "5",
                                                   "--resize", "32"])
    assert result.exit_code == 0, result.output
    return root / "out" / "calandra"


def tar_samples(paths) -> dict[str, dict]:
    """key -> json of every sample in ``paths``, read with plain tarfile (independent of mvitac)."""
    out = {}
    for path in paths:
        with tarfile.open(path) as tar:
            for member in tar:
                key, _, field = member.name.partition(".")
                if field == "json":
                    assert key not in out, f"duplicate key {key}"
                    out[key] = json.loads(tar.extractfile(member).read())
    return out


def manifest_paths(dataset_dir: Path, split_set: str, split: str) -> list[Path]:
    """The shard paths of a split, read from manifest.json directly."""
    manifest = json.loads((dataset_dir / "manifest.json").read_text())
    info = manifest["split_sets"][split_set]["splits"][split]
    return [dataset_dir / split_set / s["name"] for s in info["shards"]]
