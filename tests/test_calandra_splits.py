"""Published Calandra splits: MViTac's 40 objects and our all-object split, checked against the
design notes and the dataset's per-object counts (tests that need them skip when absent)."""

from __future__ import annotations

import csv
import re
import subprocess
import sys
from pathlib import Path

import pytest

from mvitac.shards.published_splits import load_split

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
COUNTS = SHARED / "reference" / "calandra" / "object_counts.csv"
DESIGN = SHARED / "DESIGN.md"
needs_counts = pytest.mark.skipif(not COUNTS.is_file(), reason="reference counts not available")


def csv_rows() -> dict[str, dict]:
    with open(COUNTS, newline="") as f:
        return {r["object_name"]: r for r in csv.DictReader(f)}


def design_names(which: str) -> list[str]:
    """The object names listed after 'train:' / 'test:' in DESIGN.md's 40-object paragraph."""
    text = DESIGN.read_text().split("MViTac's 40-object split", 1)[1].split("(Spellings", 1)[0]
    part = re.search(rf"\b{which}:(.*?)[;.](?:\s|$)", " ".join(text.split())).group(1)
    return [n.strip() for n in part.split(",")]


def test_mvitac_40_has_32_train_and_8_test_objects_and_published_counts():
    split = load_split("calandra/mvitac-40.json")
    assert len(split["splits"]["train"]) == 32 and len(split["splits"]["test"]) == 8
    assert not set(split["splits"]["train"]) & set(split["splits"]["test"])
    assert split["published_grasps"] == {"train": 6234, "test": 912}
    assert "small_coffe_cup" in split["splits"]["train"]  # spelled as in the data


@pytest.mark.skipif(not DESIGN.is_file(), reason="design notes not available")
def test_mvitac_40_names_are_exactly_those_of_the_design_notes():
    split = load_split("calandra/mvitac-40.json")
    assert split["splits"]["train"] == design_names("train")
    assert split["splits"]["test"] == design_names("test")


@needs_counts
def test_mvitac_40_grasp_counts_match_the_dataset():
    rows = csv_rows()
    split = load_split("calandra/mvitac-40.json")
    for name, want in (("train", 6234), ("test", 912)):
        assert sum(int(rows[o]["grasps"]) for o in split["splits"][name]) == want
        assert all(rows[o]["mvitac_40_split"] == name for o in split["splits"][name])
    assert sum(r["mvitac_40_split"] != "" for r in rows.values()) == 40


@needs_counts
def test_objects_split_covers_every_object_once_and_is_balanced():
    rows = csv_rows()
    split = load_split("calandra/objects.json")
    train, test = set(split["splits"]["train"]), set(split["splits"]["test"])
    assert not train & test and train | test == set(rows) and len(rows) == 105
    assert len(test) == 21  # one per stratum of five
    grasps = lambda names: sum(int(rows[n]["grasps"]) for n in names)  # noqa: E731
    wins = lambda names: sum(int(rows[n]["success"]) for n in names)  # noqa: E731
    assert grasps(train) + grasps(test) == 9296 and wins(train) + wins(test) == 5969
    assert 0.1 < grasps(test) / 9296 < 0.3
    assert abs(wins(test) / grasps(test) - wins(train) / grasps(train)) < 0.05
    single = {n for n, r in rows.items() if r["success"] == "0" or r["failure"] == "0"}
    assert set(split["single_outcome"]) == single
    for name in single:
        entry = split["objects"][name]
        assert entry["single_outcome"] == ("success" if rows[name]["failure"] == "0" else "failure")
    assert split["counts"]["test"]["grasps"] == grasps(test)


@needs_counts
def test_make_splits_reproduces_the_committed_files(tmp_path):
    script = REPO / "splits" / "calandra" / "make_splits.py"
    subprocess.run([sys.executable, str(script), "--counts", str(COUNTS), "--out", str(tmp_path)],
                   check=True, capture_output=True)
    for name in ("mvitac-40.json", "objects.json", "README.md"):
        assert (tmp_path / name).read_bytes() == (script.parent / name).read_bytes(), name
