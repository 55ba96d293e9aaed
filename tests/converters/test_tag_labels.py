"""Touch-and-Go label parsing and the by-video split rule; the official lists (splits/tag/official)."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import pytest

from mvitac.converters.tag.by_video import VideoProfile, assign_videos, profile_videos, unstratified_classes
from mvitac.converters.tag.labels import (
    OFFICIAL_FILES,
    SplitLine,
    clean_category_name,
    find_split_files,
    hard_soft,
    parse_categories,
    parse_lines,
    read_lines,
)
from mvitac.synthetic.tag import CATEGORY_REFERENCE
from tag_helpers import SHIPPED, SHIPPED_NAMES, SOFT


def test_categories_with_shipped_typos():
    assert parse_categories(CATEGORY_REFERENCE) == SHIPPED_NAMES


def test_category_variants():
    text = "Inconclusive: -1\r\nConcrete (rough): 0\r\n  Plastic :1  \r\n\"Glass\": 2 (clear)\r\n"
    assert parse_categories(text) == ["concrete", "plastic", "glass"]
    assert clean_category_name(" Tile' ") == "tile" and clean_category_name("Ruber") == "rubber"


@pytest.mark.parametrize("text", ["Concrete 0\n", "Concrete: 0\nPlastic: 2\n",
                                  "Concrete: 0\nStone: 0\n", ""])
def test_bad_category_files_are_refused(text):
    with pytest.raises(ValueError):
        parse_categories(text)


def test_parse_lines():
    text = ("20220601_182052/0000033833.jpg,3\n"
            "\n"
            "20220601_182052/33834.jpg,3\n"  # frame not 10 digits
            "20220601_182052/0000033835.jpg,3 \r\n"  # trailing space and CR are tolerated
            "20220601_182052/0000033836.jpg\n"  # no label
            "20220516_194658/0000000007.jpg,-1")
    good, bad = parse_lines(text, "x.txt")
    assert good == [SplitLine("20220601_182052", 33833, 3, "x.txt", 1),
                    SplitLine("20220601_182052", 33835, 3, "x.txt", 4),
                    SplitLine("20220516_194658", 7, -1, "x.txt", 6)]
    assert [(b.line, b.text) for b in bad] == [(3, "20220601_182052/33834.jpg,3"),
                                               (5, "20220601_182052/0000033836.jpg")]
    assert good[0].frame_ref == "20220601_182052/0000033833.jpg"


def test_hard_soft_rule():
    assert [hard_soft(m) for m in range(20)] == [int(m in SOFT) for m in range(20)]
    assert hard_soft(None) is None


def test_find_split_files(tmp_path):
    (tmp_path / "pretrain.txt").write_text("")  # the authors' other name for train.txt
    (tmp_path / "test.txt").write_text("")
    found, missing = find_split_files(tmp_path)
    assert found == {"material_train": tmp_path / "pretrain.txt",
                     "material_test": tmp_path / "test.txt"}
    assert missing == ["train_rough.txt", "test_rough.txt"]


def _profiles(classes_of: dict[str, dict[int, int]]) -> dict[str, VideoProfile]:
    return {v: VideoProfile(frames={f"{v}/{i}" for i in range(sum(c.values()))},
                            classes=Counter(c)) for v, c in classes_of.items()}


def test_by_video_rule_stratifies_and_is_deterministic():
    classes_of = {f"v{i:02d}": {i % 5: 10, (i * 3) % 7: 5} for i in range(20)}
    profiles = _profiles(classes_of)
    side = assign_videos(profiles)
    assert side == assign_videos(profiles)
    assert set(side) == set(profiles)
    for cls in {c for cs in classes_of.values() for c in cs}:
        sides = {side[v] for v, cs in classes_of.items() if cls in cs}
        assert sides == {"train", "test"}, cls
    test_frames = sum(len(profiles[v].frames) for v, s in side.items() if s == "test")
    assert 0.1 < test_frames / sum(len(p.frames) for p in profiles.values()) < 0.5
    assert side != assign_videos(profiles, seed=1)


def test_by_video_rule_fails_loudly_when_impossible():
    # Three classes, each in two of three videos: no two-sided colouring exists.
    profiles = _profiles({"a": {0: 1, 1: 1}, "b": {0: 1, 2: 1}, "c": {1: 1, 2: 1}})
    with pytest.raises(ValueError, match="both sides"):
        assign_videos(profiles)
    assert unstratified_classes(profiles, {"a": "test", "b": "train", "c": "train"}) == [2]


def test_profile_counts_frames_once():
    lines = [SplitLine("v", 1, 3, "train.txt", 1), SplitLine("v", 2, 3, "train.txt", 2)]
    rough = [SplitLine("v", 2, 1, "train_rough.txt", 1), SplitLine("v", 9, 0, "train_rough.txt", 2)]
    p = profile_videos(lines, rough)["v"]
    assert p.classes == Counter({3: 2}) and len(p.frames) == 3


# --- the official lists, as shipped (splits/tag/official) ------------------------------------


def test_shipped_official_split_files():
    expected = {"train.txt": 91_982, "test.txt": 29_879, "train_rough.txt": 35_119,
                "test_rough.txt": 8_085}
    videos = set()
    for spec in OFFICIAL_FILES:
        good, bad = read_lines(SHIPPED / spec.file)
        assert bad == [] and len(good) == expected[spec.file]
        # an independent count: lines of the file, which has no trailing newline
        assert (SHIPPED / spec.file).read_text().count("\n") + 1 == expected[spec.file]
        videos |= {line.video_id for line in good}
    assert len(videos) == 126
    train = {ln.label for ln in read_lines(SHIPPED / "train.txt")[0]}
    test = {ln.label for ln in read_lines(SHIPPED / "test.txt")[0]}
    assert 9 not in train and {9, 10} & test == set()  # as DESIGN.md says


def test_published_by_video_split_is_reproducible_and_leakage_free():
    import importlib.util
    script = Path(__file__).resolve().parents[2] / "splits" / "tag" / "make_by_video.py"
    spec = importlib.util.spec_from_file_location("make_by_video", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    from mvitac.shards.published_splits import load_split
    published = load_split("tag/by_video.json")
    assert module.make(SHIPPED, SHIPPED_NAMES) == json.loads(json.dumps(published))  # same rule, same file
    side = published["videos"]
    assert len(side) == 126 and set(side.values()) == {"train", "test"}
    # independent check of the stratification, straight from the lists
    videos_of: dict[int, set[str]] = {}
    for name in ("train.txt", "test.txt"):
        for line in (SHIPPED / name).read_text().split("\n"):
            ref, label = line.split(",")
            videos_of.setdefault(int(label), set()).add(ref.split("/")[0])
    for cls, videos in videos_of.items():
        if len(videos) >= 2:
            assert {side[v] for v in videos} == {"train", "test"}, cls
