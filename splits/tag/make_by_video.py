"""Make ``splits/tag/by_video.json`` (and ``splits/tag/README.md``) from the official TAG lists.

    python splits/tag/make_by_video.py CATEGORY_FILE [LISTS_DIR]

CATEGORY_FILE is the dataset's ``touch_and_go/category_reference.txt`` (the material names);
LISTS_DIR holds the authors' ``train.txt``, ``test.txt``, ``train_rough.txt``, ``test_rough.txt``
(default: their copies shipped in ``splits/tag/official``). The rule lives in
``converters/tag/by_video.py``; the converter applies the same function to split files whose
videos this file does not cover. Rerunning on the same lists rewrites identical files.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

from mvitac.converters.tag.by_video import (
    RULE,
    SEED,
    TEST_FRACTION,
    assign_videos,
    profile_videos,
    split_document,
)
from mvitac.converters.tag.labels import OFFICIAL_FILES, parse_categories, read_lines

HERE = Path(__file__).resolve().parent
OFFICIAL = HERE / "official"


def make(lists: Path, names: list[str]) -> dict:
    """The split document from the official lists in ``lists`` and the material ``names``."""
    lines, made_from = {}, {}
    for spec in OFFICIAL_FILES:
        path = lists / spec.file
        good, bad = read_lines(path)
        if bad:
            raise SystemExit(f"{bad[0].example()}: malformed line in the official list")
        lines[spec.task] = lines.get(spec.task, []) + good
        made_from[spec.file] = {"lines": len(good),
                                "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
    profiles = profile_videos(lines["material"], lines["rough"])
    side = assign_videos(profiles, test_fraction=TEST_FRACTION, seed=SEED)
    return split_document(profiles, side, names=names, made_from=made_from)


def readme(doc: dict) -> str:
    t = doc["totals"]
    rows = [f"| {c} | {r['name']} | {r['train_videos']} | {r['test_videos']} | "
            f"{r['train_frames']:,} | {r['test_frames']:,} |" for c, r in doc["per_class"].items()]
    return "\n".join([
        "# Touch-and-Go splits",
        "",
        "## `by_video.json`: the leakage-free split",
        "",
        "The official material split (`train.txt` / `test.txt`) is by touch segment: most test "
        "videos also occur in train, so a model can recognise the scene instead of the material. "
        "`by_video.json` assigns each of the "
        f"{t['train']['videos'] + t['test']['videos']} videos of the official lists to `train` or "
        "`test` as a whole. It is made by `make_by_video.py` from the official lists (their sha256 "
        "is recorded in the file) with this rule "
        f"(seed {doc['seed']}, test fraction {doc['test_fraction']}):",
        "",
        *doc["rule_text"].splitlines(),
        "",
        f"Result: train {t['train']['videos']} videos / {t['train']['frames']:,} frames, "
        f"test {t['test']['videos']} videos / {t['test']['frames']:,} frames (distinct frames "
        "named by any official list). Material frames per class:",
        "",
        "| class | name | train videos | test videos | train frames | test frames |",
        "|---:|---|---:|---:|---:|---:|",
        *rows,
        "",
        "Regenerate: `python splits/tag/make_by_video.py touch_and_go/category_reference.txt` "
        "(the lists are the official ones shipped in `official/`; identical output on the same "
        "lists). For videos not in this file (synthetic data, new captures) "
        "`mvitac-convert tag` applies the same rule to the split files it is given and records "
        "that in the manifest.",
        "",
    ])


def main(argv: list[str]) -> None:
    if len(argv) not in (2, 3):
        raise SystemExit(__doc__.split("\n\n")[1])
    names = parse_categories(Path(argv[1]).read_text())
    doc = make(Path(argv[2]) if len(argv) > 2 else OFFICIAL, names)
    (HERE / "by_video.json").write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    (HERE / "README.md").write_text(readme({**doc, "rule_text": RULE}))
    t = doc["totals"]
    print(f"train: {t['train']['videos']} videos, test: {t['test']['videos']} videos")


if __name__ == "__main__":
    main(sys.argv)
