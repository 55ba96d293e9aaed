"""The audit of the official Touch-and-Go split files alone (no video needed): the videos listed
in both train and test, frames listed on both sides, and the distance in frames from each test
line to the nearest training line of its video. The files are the authors' ``train.txt`` /
``test.txt`` (material, hard/soft) and ``train_rough.txt`` / ``test_rough.txt`` (rough/smooth):
lines ``<video_id>/<10-digit frame>.jpg,<label>``. ``train.txt`` is also the pre-training list, so
``test_rough.txt`` is checked against it too."""

from __future__ import annotations

import re
from pathlib import Path

from . import frames

LIST_PAIRS = (("material", "train.txt", "test.txt"), ("rough", "train_rough.txt", "test_rough.txt"),
              # train.txt is also the pre-training list (pretrain.txt): does it hold rough test frames?
              ("rough_test_in_pretraining", "train.txt", "test_rough.txt"))
LINE = re.compile(r"^\s*([^/,\s]+)/(\d+)\.jpg\s*,\s*(-?\d+)\s*$")


def has_lists(folder: Path) -> bool:
    return all((Path(folder) / name).is_file() for name in LIST_PAIRS[0][1:])


def read_list(path: Path) -> tuple[list[tuple[str, int, int]], int]:
    """((video, frame, label) per line, the number of non-empty lines that do not parse)."""
    entries, bad = [], 0
    for line in Path(path).read_text().splitlines():
        if not line.strip():
            continue
        match = LINE.match(line)
        if match:
            entries.append((match[1], int(match[2]), int(match[3])))
        else:
            bad += 1
    return entries, bad


def audit_pair(train_path: Path, test_path: Path) -> dict:
    train, bad_train = read_list(train_path)
    test, bad_test = read_list(test_path)
    train_videos = {v for v, _, _ in train}
    test_videos = {v for v, _, _ in test}
    shared = sorted(train_videos & test_videos)
    both = {(v, f) for v, f, _ in train} & {(v, f) for v, f, _ in test}
    found = frames.frame_distances(((v, f) for v, f, _ in test), ((v, f) for v, f, _ in train))
    return {"train": train_path.name, "test": test_path.name, "train_lines": len(train),
            "test_lines": len(test), "unparsed_lines": bad_train + bad_test,
            "train_videos": len(train_videos), "test_videos": len(test_videos),
            "shared_groups": shared, "shared_group_count": len(shared),
            "frames_listed_in_both": len(both),
            "frame_distance": frames.summary(found, len(test))}


def audit_tag_lists(folder: Path) -> dict:
    """The audit of a folder holding the official TAG split files."""
    folder = Path(folder)
    pairs = {name: audit_pair(folder / train, folder / test) for name, train, test in LIST_PAIRS
             if (folder / train).is_file() and (folder / test).is_file()}
    return {"dir": str(folder), "pairs": pairs}
