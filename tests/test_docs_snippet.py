"""The plain-webdataset snippet in docs/shards.md runs, without importing mvitac."""

from __future__ import annotations

import re
import sys
from pathlib import Path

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
    exec(compile(code, str(DOC), "exec"), {"SPLIT_DIR": tmp_path / "tag" / "by_video"})
    assert not any(m.startswith("mvitac") for m in set(sys.modules) - before)
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 12  # the train split: two videos of six frames
    key, material, episode, size = lines[0].split()
    assert key.startswith(episode) and material in {"0", "7"} and int(size) > 0
