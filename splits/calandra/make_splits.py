"""Derive the published Calandra split files from the per-object counts of the dataset.

    python splits/calandra/make_splits.py --counts object_counts.csv

writes ``mvitac-40.json``, ``objects.json`` and ``README.md`` beside this script. The input csv has
one row per object of the dataset: ``object_name,grasps,success,failure,...`` (counted from the
HDF5 files; ``objects.json`` records the same counts per object). Rerunning it on the same csv
gives byte-identical files.

- ``mvitac-40``: MViTac's object-wise split of 40 objects (32 train, 8 test), names exactly as
  spelled in the data (e.g. ``small_coffe_cup``); the paper reports 6,234 train / 912 test grasps.
- ``objects``: all objects, object-wise. Objects are ranked by grasp count (largest first, name
  breaks ties) and cut into strata of five consecutive objects. Going through the strata from the
  largest objects down, the one object of each stratum that brings the test set's success rate
  closest to the dataset's goes to test. So every size band gives one test object and both sides
  have nearly the same success rate.
  Objects with a single outcome (all grasps succeed or all fail) are marked: a probe cannot learn
  the outcome from them, and a per-object accuracy on them is not informative.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

HERE = Path(__file__).resolve().parent

MVITAC_40 = {
    "train": ["cinnamon", "potato", "aspirin", "red_turtle", "happy_fall_stone", "monster_truck",
              "soft_red_cube", "lime", "ogx_shampoo", "peanut_butter", "chocolate_shake",
              "webcam_box", "rubics_cube", "muffin", "red_bull", "purple_small_plastic_fruit",
              "onion", "soft_blue_hexagon", "plastic_cow", "fox_head", "small_coffe_cup", "lemon",
              "red_apple", "3d_printed_white_ball", "set_small_plastic_men_police_man",
              "dog_toy_ice_cream_cone", "playdoh_container", "bandaid_box",
              "emergency_stop_button_for_sawyer", "plastic_duck", "brown_paper_cup_2_upside",
              "mentos_gum_can"],
    "test": ["international_travel_adapter", "3d_printed_blue_connector", "soft_zebra",
             "fake_flower_in_pot", "metal_can", "french_dip", "metal_cylinder_with_holes",
             "soft_beer_bottle_holder"],
}
MVITAC_40_PUBLISHED_GRASPS = {"train": 6234, "test": 912}
STRATUM = 5
PUBLISHED_TOTALS = {"files": 38, "grasps": 9296, "successes": 5969, "objects": 105}


def read_counts(path: Path) -> dict[str, dict]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return {r["object_name"]: {"grasps": int(r["grasps"]), "successes": int(r["success"]),
                               "failures": int(r["failure"])} for r in rows}


def single_outcome(c: dict) -> str | None:
    if c["failures"] == 0:
        return "success"
    if c["successes"] == 0:
        return "failure"
    return None


def split_counts(assign: dict[str, str], counts: dict[str, dict]) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for name, split in sorted(assign.items()):
        entry = out.setdefault(split, {"objects": 0, "grasps": 0, "successes": 0})
        entry["objects"] += 1
        entry["grasps"] += counts[name]["grasps"]
        entry["successes"] += counts[name]["successes"]
    return dict(sorted(out.items(), key=lambda kv: kv[0] != "train"))


def object_entries(assign: dict[str, str], counts: dict[str, dict]) -> dict[str, dict]:
    return {name: {"split": assign[name], **counts[name], "single_outcome": single_outcome(counts[name])}
            for name in sorted(assign)}


def mvitac_40(counts: dict[str, dict]) -> dict:
    assign = {n: split for split, names in MVITAC_40.items() for n in names}
    missing = sorted(set(assign) - set(counts))
    if missing:
        raise SystemExit(f"objects of the 40-object split not in the counts: {missing}")
    return {
        "name": "mvitac-40",
        "dataset": "calandra",
        "rule": "MViTac's object-wise split of 40 objects (32 train, 8 test); the other objects "
                "of the dataset are not used.",
        "splits": MVITAC_40,
        "published_grasps": MVITAC_40_PUBLISHED_GRASPS,
        "counts": split_counts(assign, counts),
        "objects": object_entries(assign, counts),
    }


def objects_split(counts: dict[str, dict]) -> dict:
    by_size = sorted(counts, key=lambda n: (-counts[n]["grasps"], n))
    overall = sum(c["successes"] for c in counts.values()) / sum(c["grasps"] for c in counts.values())
    assign, test_grasps, test_wins = {}, 0, 0
    for start in range(0, len(by_size), STRATUM):
        stratum = by_size[start:start + STRATUM]

        def gap(name: str) -> tuple[float, str]:
            c = counts[name]
            rate = (test_wins + c["successes"]) / (test_grasps + c["grasps"])
            return abs(rate - overall), name

        chosen = min(stratum, key=gap)
        test_grasps += counts[chosen]["grasps"]
        test_wins += counts[chosen]["successes"]
        for name in stratum:
            assign[name] = "test" if name == chosen else "train"
    splits = {split: sorted(n for n, s in assign.items() if s == split) for split in ("train", "test")}
    return {
        "name": "objects",
        "dataset": "calandra",
        "rule": f"all objects, object-wise: ranked by grasp count, cut into strata of {STRATUM}; "
                "from each stratum, largest first, the object that brings the test set's success "
                "rate closest to the dataset's goes to test. single_outcome marks objects whose "
                "grasps all succeed or all fail.",
        "splits": splits,
        "counts": split_counts(assign, counts),
        "single_outcome": sorted(n for n in counts if single_outcome(counts[n])),
        "objects": object_entries(assign, counts),
    }


def readme(m40: dict, objs: dict, counts: dict[str, dict]) -> str:
    def table(split_file: dict) -> list[str]:
        rows = ["| split | objects | grasps | successes |", "|---|---:|---:|---:|"]
        for split, c in split_file["counts"].items():
            rows.append(f"| {split} | {c['objects']} | {c['grasps']:,} | {c['successes']:,} |")
        return rows

    total = sum(c["grasps"] for c in counts.values())
    overall = sum(c["successes"] for c in counts.values()) / total
    lines = [
        "# Calandra splits",
        "",
        "Generated by `make_splits.py` from the dataset's per-object grasp counts "
        f"({len(counts)} objects, {total:,} grasps). Both splits are object-wise: no object is in "
        "both train and test. Converters write each sample's object name as its `episode`, and "
        "`mvitac validate` checks that train and test share none.",
        "",
        "## `mvitac-40.json`",
        "",
        "MViTac's split of 40 objects (names exactly as spelled in the data). The paper reports "
        f"{m40['published_grasps']['train']:,} train / {m40['published_grasps']['test']:,} test "
        "grasps; the counts below are from the dataset's per-object counts.",
        "",
        *table(m40),
        "",
        "## `objects.json`",
        "",
        "All objects. Rule: rank objects by grasp count (largest first, name breaks ties) and cut "
        f"the ranking into strata of {STRATUM}. Going through the strata from the largest objects "
        "down, send to test the one object of the stratum that brings the test set's success rate "
        "(successes / grasps so far) closest to the whole dataset's "
        f"({overall:.1%}); name breaks ties. Every size band contributes one test object (about a "
        "fifth of the objects) and test and train have nearly the same success rate.",
        "",
        *table(objs),
        "",
        f"Single-outcome objects (all grasps succeed or all fail; `single_outcome` in the file): "
        f"{len(objs['single_outcome'])}: " + ", ".join(f"`{n}`" for n in objs["single_outcome"]) + ".",
        "",
    ]
    return "\n".join(lines)


def write_json(path: Path, data: dict) -> None:
    path.write_text(json.dumps(data, indent=1) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--counts", type=Path, required=True)
    parser.add_argument("--out", type=Path, default=HERE)
    args = parser.parse_args()
    counts = read_counts(args.counts)
    m40, objs = mvitac_40(counts), objects_split(counts)
    write_json(args.out / "mvitac-40.json", m40)
    write_json(args.out / "objects.json", objs)
    (args.out / "README.md").write_text(readme(m40, objs, counts))
    for split_file in (m40, objs):
        print(split_file["name"], json.dumps(split_file["counts"]))


if __name__ == "__main__":
    main()
