"""The plain-webdataset snippet in docs/shards.md runs, without importing mvitac."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pytest

from shard_helpers import build

DOC = Path(__file__).resolve().parents[1] / "docs" / "shards.md"


def snippet() -> str:
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    (code,) = [b for b in blocks if b.startswith("# shards-snippet")]
    return code


def test_snippet_reads_shards_without_mvitac(tmp_path, capsys):
    build(tmp_path / "tag")
    code = snippet()
    assert "mvitac" not in code.replace("# shards-snippet", "")
    before = set(sys.modules)
    exec(compile(code, str(DOC), "exec"), {"DATASET_DIR": tmp_path / "tag"})
    assert not any(m.startswith("mvitac") for m in set(sys.modules) - before)
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 12  # the train split: two videos of six frames
    key, material, episode, size = lines[0].split()
    assert key.startswith(episode) and material in {"0", "7"} and int(size) > 0


def test_converter_api_snippet_converts_and_reports(tmp_path, capsys):
    from mvitac.synthetic.tag import generate_tag

    raw, splits = generate_tag(tmp_path / "raw", videos=4, frames=60, width=32, height=24, seed=3)
    layout = DOC.parent / "design" / "code-layout.md"
    blocks = re.findall(r"```python\n(.*?)```", layout.read_text(), flags=re.S)
    (code,) = [b for b in blocks if b.startswith("# converter-api")]
    exec(compile(code, "docs/design/code-layout.md", "exec"),
         {"RAW": raw, "OUT": tmp_path / "out", "SPLITS": splits})
    printed = capsys.readouterr().out
    manifest = json.loads((tmp_path / "out" / "tag" / "manifest.json").read_text())
    train = manifest["split_sets"]["by_video"]["splits"]["train"]["count"]
    assert printed.splitlines()[-1] == f"{train} training samples" and train > 0
    assert "by_video/train" in printed  # the reporter's summary went to print
    assert manifest["options"]["resize"] == 64
    with pytest.raises(SystemExit, match="is not a folder"):
        exec(compile(code, "docs/design/code-layout.md", "exec"),
             {"RAW": tmp_path / "missing", "OUT": tmp_path / "out2", "SPLITS": splits})
