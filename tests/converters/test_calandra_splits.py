"""Published Calandra splits: MViTac's 40 objects and our all-object split, checked against
hand-written expectations (the 40 names and the paper's grasp counts, as the design notes give
them; the dataset's published totals) and against the script that made them."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

from mvitac.shards.published_splits import load_split

REPO = Path(__file__).resolve().parents[2]
# MViTac's 40-object split as the design notes list it (spellings as in the data).
MVITAC_40_TRAIN = [
    "cinnamon", "potato", "aspirin", "red_turtle", "happy_fall_stone", "monster_truck",
    "soft_red_cube", "lime", "ogx_shampoo", "peanut_butter", "chocolate_shake", "webcam_box",
    "rubics_cube", "muffin", "red_bull", "purple_small_plastic_fruit", "onion", "soft_blue_hexagon",
    "plastic_cow", "fox_head", "small_coffe_cup", "lemon", "red_apple", "3d_printed_white_ball",
    "set_small_plastic_men_police_man", "dog_toy_ice_cream_cone", "playdoh_container", "bandaid_box",
    "emergency_stop_button_for_sawyer", "plastic_duck", "brown_paper_cup_2_upside", "mentos_gum_can"]
MVITAC_40_TEST = [
    "international_travel_adapter", "3d_printed_blue_connector", "soft_zebra", "fake_flower_in_pot",
    "metal_can", "french_dip", "metal_cylinder_with_holes", "soft_beer_bottle_holder"]
# The dataset as distributed: 105 objects, 9,296 grasps, 5,969 successes.
OBJECTS, GRASPS, SUCCESSES = 105, 9296, 5969


def counts_from_objects_json() -> dict[str, dict]:
    """Per-object counts as objects.json records them (it lists every object of the dataset)."""
    return load_split("calandra/objects.json")["objects"]


def test_mvitac_40_has_32_train_and_8_test_objects_and_published_counts():
    split = load_split("calandra/mvitac-40.json")
    assert len(split["splits"]["train"]) == 32 and len(split["splits"]["test"]) == 8
    assert not set(split["splits"]["train"]) & set(split["splits"]["test"])
    assert split["published_grasps"] == {"train": 6234, "test": 912}
    assert "small_coffe_cup" in split["splits"]["train"]  # spelled as in the data


def test_mvitac_40_names_are_exactly_those_of_the_design_notes():
    split = load_split("calandra/mvitac-40.json")
    assert split["splits"]["train"] == MVITAC_40_TRAIN
    assert split["splits"]["test"] == MVITAC_40_TEST


def test_mvitac_40_grasp_counts_are_the_papers():
    rows = counts_from_objects_json()
    split = load_split("calandra/mvitac-40.json")
    for name, want in (("train", 6234), ("test", 912)):
        assert sum(rows[o]["grasps"] for o in split["splits"][name]) == want
        assert split["counts"][name]["grasps"] == want
    for name, entry in split["objects"].items():  # the two files agree on every object
        assert {k: entry[k] for k in ("grasps", "successes", "failures")} == \
            {k: rows[name][k] for k in ("grasps", "successes", "failures")}


def test_objects_split_covers_every_object_once_and_is_balanced():
    rows = counts_from_objects_json()
    split = load_split("calandra/objects.json")
    train, test = set(split["splits"]["train"]), set(split["splits"]["test"])
    assert not train & test and train | test == set(rows) and len(rows) == OBJECTS
    assert len(test) == 21  # one per stratum of five
    assert all(r["grasps"] == r["successes"] + r["failures"] for r in rows.values())
    grasps = lambda names: sum(rows[n]["grasps"] for n in names)  # noqa: E731
    wins = lambda names: sum(rows[n]["successes"] for n in names)  # noqa: E731
    assert grasps(train) + grasps(test) == GRASPS and wins(train) + wins(test) == SUCCESSES
    assert 0.1 < grasps(test) / GRASPS < 0.3
    assert abs(wins(test) / grasps(test) - wins(train) / grasps(train)) < 0.05
    single = {n for n, r in rows.items() if r["successes"] == 0 or r["failures"] == 0}
    assert set(split["single_outcome"]) == single
    for name in single:
        assert rows[name]["single_outcome"] == ("success" if rows[name]["failures"] == 0 else "failure")
    assert split["counts"]["test"]["grasps"] == grasps(test)


def test_make_splits_reproduces_the_committed_files(tmp_path):
    """The script, run on the per-object counts the committed files record (written back as the
    csv it reads), rewrites the committed files byte for byte: the rule and the files agree."""
    counts = tmp_path / "object_counts.csv"
    with open(counts, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(["object_name", "grasps", "success", "failure"])
        for name, r in sorted(counts_from_objects_json().items(), key=lambda kv: -kv[1]["grasps"]):
            out.writerow([name, r["grasps"], r["successes"], r["failures"]])
    script = REPO / "splits" / "calandra" / "make_splits.py"
    subprocess.run([sys.executable, str(script), "--counts", str(counts), "--out", str(tmp_path)],
                   check=True, capture_output=True)
    for name in ("mvitac-40.json", "objects.json", "README.md"):
        assert (tmp_path / name).read_bytes() == (script.parent / name).read_bytes(), name
