"""Reading a raw Touch-and-Go tree and its split files into one table of frames to convert.

Line-level problems (malformed lines, unknown class ids, repeated lines, unknown video ids,
contradicting labels) are found here, before any video is opened, and counted per line.
"""

from __future__ import annotations

import hashlib
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from mvitac.errors import ConverterError, InputLayoutError
from mvitac.shards import SkipLog
from mvitac.shards.tario import sha256_file

from .frames import TACTILE_FRAMES, TACTILE_VIDEO, VISION_FRAMES, VISION_VIDEO, frame_file
from .labels import (
    INCONCLUSIVE,
    OFFICIAL_FILES,
    SplitLine,
    find_split_files,
    parse_categories,
    read_lines,
    shipped_split_dir,
    split_files_record,
    valid_label,
)

LABELS_FILE, CATEGORY_FILE, DATASET_DIR = "label.txt", "category_reference.txt", "dataset"


@dataclass
class Frame:
    """Everything known about one frame that some split names."""

    video_id: str
    frame: int
    material: int | None = None
    rough: int | None = None
    sources: list[dict] = field(default_factory=list)  # [{"file", "line"}], one per split line


@dataclass
class TagInputs:
    raw_root: Path
    names: list[str]  # material names by class id
    frames: dict[str, Frame]  # frame ref "<video>/<frame>.jpg" -> Frame
    official: dict[str, list[str]]  # split -> frame refs, in file order
    lines: dict[str, list[SplitLine]]  # split -> its well-formed lines (for the by-video rule)
    files: dict[str, dict]  # split file name -> {"lines", "split", "sha256", "skipped": Counter}
    sources: list[dict]
    label_txt: dict  # facts about label.txt: lines, disagreements with the split files
    train_test_overlap: int = 0  # train lines dropped because the test list names the frame too

    def frames_by_video(self) -> dict[str, list[Frame]]:
        grouped: dict[str, list[Frame]] = defaultdict(list)
        for f in self.frames.values():
            grouped[f.video_id].append(f)
        return {v: sorted(fs, key=lambda f: f.frame) for v, fs in sorted(grouped.items())}


def _stat(path: Path) -> str:
    try:
        st = path.stat()
    except FileNotFoundError:
        return "absent"
    return f"{st.st_size}:{st.st_mtime_ns}"


def video_fingerprint(video_dir: Path, frames: list[int]) -> str:
    """A digest of the size and modification time of every file a video's samples come from:
    its two mp4 files and the listed frames' JPEGs in both frame folders (absent ones as such).
    A file rewritten in place (same inode, its folder's mtime unchanged, as ``cv2.imwrite``
    does) changes it; a rewrite of the same size whose mtime is then set back does not (hashing
    every frame and gigabytes of video on each run would)."""
    sha = hashlib.sha256()
    for name in (VISION_VIDEO, TACTILE_VIDEO):
        sha.update(f"{name}:{_stat(video_dir / name)}\n".encode())
    for folder in (VISION_FRAMES, TACTILE_FRAMES):
        if not (video_dir / folder).is_dir():
            sha.update(f"{folder}:absent\n".encode())
            continue
        for frame in frames:
            sha.update(f"{folder}/{frame}:{_stat(video_dir / folder / frame_file(frame))}\n".encode())
    return sha.hexdigest()


def video_fingerprints(inputs: "TagInputs", videos: list[str]) -> dict[str, str]:
    """``video_fingerprint`` of each of ``videos``, from the frames its split lines name."""
    by_video = inputs.frames_by_video()
    return {v: video_fingerprint(Path(inputs.raw_root) / DATASET_DIR / v,
                                 [f.frame for f in by_video[v]]) for v in videos}


def videos_fingerprint(fingerprints: dict[str, str]) -> str:
    """One digest of every video's fingerprint: a rerun notices a video or frame replaced,
    rewritten, added or removed."""
    return hashlib.sha256("".join(f"{v}:{fingerprints[v]}\n" for v in sorted(fingerprints))
                          .encode()).hexdigest()


def check_layout(raw_root: Path, split_dir: Path) -> dict[str, Path]:
    """One-line errors for user mistakes; returns the split files found."""
    raw_root, split_dir = Path(raw_root), Path(split_dir)
    if not raw_root.is_dir():
        raise InputLayoutError(f"RAW_ROOT {raw_root} is not a folder")
    missing = [n for n in (LABELS_FILE, CATEGORY_FILE) if not (raw_root / n).is_file()]
    missing += [f"{DATASET_DIR}/"] if not (raw_root / DATASET_DIR).is_dir() else []
    if missing:
        hint = (f" (did you mean {raw_root / 'touch_and_go'}?)"
                if (raw_root / "touch_and_go").is_dir() else "")
        raise InputLayoutError(f"RAW_ROOT {raw_root} is not a Touch-and-Go folder: missing "
                               f"{', '.join(missing)}{hint}")
    if not split_dir.is_dir():
        raise InputLayoutError(f"--splits {split_dir} is not a folder")
    found, missing_files = find_split_files(split_dir)
    if missing_files:
        raise InputLayoutError(f"--splits {split_dir}: missing official split files "
                               f"{', '.join(missing_files)}")
    return found


def read_inputs(raw_root: Path, split_dir: Path | None, skips: SkipLog) -> TagInputs:
    """``split_dir`` None: the official split files shipped with mvitac."""
    raw_root = Path(raw_root)
    split_paths = check_layout(raw_root, shipped_split_dir() if split_dir is None else split_dir)
    try:
        names = parse_categories((raw_root / CATEGORY_FILE).read_text(errors="replace"))
    except ValueError as e:
        raise ConverterError(str(e)) from None
    known_videos = {p.name for p in (raw_root / DATASET_DIR).iterdir() if p.is_dir()}
    frames: dict[str, Frame] = {}
    official: dict[str, list[str]] = {}
    lines: dict[str, list[SplitLine]] = {}
    files: dict[str, dict] = {}
    sources = [{"raw_root": str(raw_root.resolve())}]
    for spec in OFFICIAL_FILES:
        path = split_paths[spec.split]
        good, bad = read_lines(path)
        stats = files[path.name] = {"split": spec.split, "lines": len(good) + len(bad),
                                    "sha256": sha256_file(path), "skipped": Counter()}
        sources.append({"file": path.name, "split": spec.split, "sha256": stats["sha256"],
                        "lines": stats["lines"]})

        def reject(reason: str, example: str) -> None:
            skips.add(reason, example)
            stats["skipped"][reason] += 1

        for b in bad:
            reject("malformed_line", b.example())
        refs, seen, kept = [], set(), []
        for line in good:
            where = f"{line.file}:{line.line}: {line.frame_ref},{line.label}"
            if not valid_label(spec.task, line.label, len(names)):
                reject("unknown_class", where)
            elif line.frame_ref in seen:
                reject("duplicate_line", where)
            elif line.video_id not in known_videos:
                reject("unknown_video", where)
            else:
                seen.add(line.frame_ref)
                refs.append(line.frame_ref)
                kept.append(line)
        official[spec.split], lines[spec.split] = refs, kept
        for line in kept:
            entry = frames.setdefault(line.frame_ref, Frame(line.video_id, line.frame))
            entry.sources.append({"file": line.file, "line": line.line})
    sources.append(split_files_record(split_dir, {spec.file: files[split_paths[spec.split].name]["sha256"]
                                                  for spec in OFFICIAL_FILES}))
    overlap = _drop_train_test_overlap(frames, official, lines, files, skips)
    _set_labels(frames, lines, official, files, skips)
    label_txt = _labels_from_label_txt(raw_root / LABELS_FILE, frames, len(names), skips)
    sources.append({"file": LABELS_FILE, "sha256": sha256_file(raw_root / LABELS_FILE),
                    "lines": label_txt["lines"]})
    sources.append({"file": CATEGORY_FILE, "sha256": sha256_file(raw_root / CATEGORY_FILE)})
    return TagInputs(raw_root, names, frames, official, lines, files, sources, label_txt, overlap)


def _drop_lines(split, refs, reason, lines, official, files, skips) -> list[SplitLine]:
    """Drop the lines of ``split`` that name a frame of ``refs``, each a ``reason`` skip counted
    for its split file; returns the dropped lines."""
    file = next(name for name, st in files.items() if st["split"] == split)
    dropped = [ln for ln in lines[split] if ln.frame_ref in refs]
    for line in dropped:
        skips.add(reason, f"{line.file}:{line.line}: {line.frame_ref}")
        files[file]["skipped"][reason] += 1
    lines[split] = [ln for ln in lines[split] if ln.frame_ref not in refs]
    official[split] = [r for r in official[split] if r not in refs]
    return dropped


def _drop_train_test_overlap(frames, official, lines, files, skips) -> int:
    """A frame listed on both sides of one task (e.g. in train.txt and test.txt) would leak the
    test set into training: it stays in the test list only, and its train line is counted as
    ``train_test_overlap``. Returns how many train lines were dropped."""
    dropped = 0
    for train, test in (("material_train", "material_test"), ("rough_train", "rough_test")):
        both = set(official[train]) & set(official[test])
        for line in _drop_lines(train, both, "train_test_overlap", lines, official, files, skips):
            frames[line.frame_ref].sources.remove({"file": line.file, "line": line.line})
        dropped += len(both)
    return dropped


def _set_labels(frames, lines, official, files, skips) -> None:
    """Material from the material lists, roughness from the rough lists. A frame whose lists
    contradict each other (e.g. material 3 in train.txt, 5 in test.txt) gets no sample."""
    values: dict[str, dict[str, set[int]]] = defaultdict(lambda: defaultdict(set))
    task_of = {s.split: s.task for s in OFFICIAL_FILES}
    for split, split_lines in lines.items():
        for line in split_lines:
            values[line.frame_ref][task_of[split]].add(line.label)
    contradicted = {ref for ref, tasks in values.items() if any(len(v) > 1 for v in tasks.values())}
    for ref, tasks in values.items():
        if ref not in contradicted:
            frames[ref].material = next(iter(tasks["material"]), None)
            frames[ref].rough = next(iter(tasks["rough"]), None)
    for split in lines:
        _drop_lines(split, contradicted, "conflicting_labels", lines, official, files, skips)
    for ref in contradicted:
        del frames[ref]


def _labels_from_label_txt(path: Path, frames: dict[str, Frame], num_materials: int,
                           skips: SkipLog) -> dict:
    """label.txt gives the material of frames that only the rough lists name; where it disagrees
    with a material list, the list wins (and the disagreement is reported)."""
    good, bad = read_lines(path)
    for b in bad:
        skips.add("malformed_line", b.example())
    filled = disagree = unknown = 0
    for line in good:
        if line.label != INCONCLUSIVE and not 0 <= line.label < num_materials:
            skips.add("unknown_class", f"{line.file}:{line.line}: {line.frame_ref},{line.label}")
            unknown += 1
            continue
        entry = frames.get(line.frame_ref)
        if entry is None or line.label == INCONCLUSIVE:
            continue
        if entry.material is None:
            entry.material = line.label
            filled += 1
        elif entry.material != line.label:
            disagree += 1
    return {"lines": len(good) + len(bad), "malformed": len(bad), "unknown_class": unknown,
            "materials_filled": filled, "disagreements": disagree}
