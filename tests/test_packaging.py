"""A built wheel ships both packages and every published split file."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_wheel_contains_packages_and_split_files(tmp_path):
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(tmp_path), str(ROOT)], check=True, capture_output=True)
    (wheel,) = tmp_path.glob("mvitac-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    split_files = [p.relative_to(ROOT / "splits") for p in (ROOT / "splits").rglob("*")
                   if p.suffix in (".json", ".md") and "__pycache__" not in p.parts]
    for rel in split_files:
        assert f"mvitac_splits/{rel.as_posix()}" in names
    for module in ("mvitac/shards/schema.py", "mvitac/cli.py", "converters/engine.py"):
        assert module in names
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
    entry_points = next(n for n in names if n.endswith("entry_points.txt"))
    assert "mvitac = mvitac.cli:main" in zipfile.ZipFile(wheel).read(entry_points).decode()


def test_splits_readme_repeats_the_generated_readmes():
    index = (ROOT / "splits" / "README.md").read_text()
    for folder in ("tag", "calandra"):
        generated = (ROOT / "splits" / folder / "README.md").read_text().rstrip()
        shifted = "\n".join(("#" + l) if l.startswith("#") else l for l in generated.splitlines())
        assert shifted in index, f"splits/README.md is out of date with splits/{folder}/README.md"
