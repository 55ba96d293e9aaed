"""Synthetic Touch-and-Go raw data at the real split-line density, for the TAG conversion
benchmark: the density of the real split files, ``mvitac synth tag`` runs merged into one tree,
split files thinned to that density, and split files for a fixed-cost run."""

from __future__ import annotations

import shutil
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

from .common import REPO

SPLIT_FILES = ("train.txt", "test.txt", "train_rough.txt", "test_rough.txt")
REFERENCE = Path("/work/shared/reference/tag")
# Measured on the real split files (see real_density): listed frames / frames up to each video's
# last listed frame, and the mean length of a run of consecutive listed frames. Used when the
# reference files are not on this machine.
REAL_DENSITY, REAL_RUN = 0.1025, 26


# --- the real density ----------------------------------------------------------------------------


def listed_frames(split_dir: Path) -> dict[str, set[int]]:
    """Frames any split file lists, per video."""
    frames: dict[str, set[int]] = defaultdict(set)
    for name in SPLIT_FILES:
        path = Path(split_dir) / name
        if not path.is_file():
            continue
        for line in path.read_text().split("\n"):
            if line.strip():
                video, frame = line.split(",")[0].split("/")
                frames[video].add(int(frame.split(".")[0]))
    return frames


def real_density(reference: Path = REFERENCE) -> tuple[float, float, str]:
    """(density, mean run length, where from) of the real split files, or the recorded values."""
    frames = listed_frames(reference) if reference.is_dir() else {}
    if not frames:
        return REAL_DENSITY, REAL_RUN, "recorded (reference split files not on this machine)"
    listed = sum(len(f) for f in frames.values())
    span = sum(max(f) + 1 for f in frames.values())
    runs = sum(1 + sum(1 for a, b in zip(s, s[1:]) if b != a + 1)
               for s in (sorted(f) for f in frames.values()))
    return (listed / span, listed / runs,
            f"measured on {reference}: {listed:,} listed frames of {len(frames)} videos over "
            f"{span:,} frames up to each video's last listed frame, {runs:,} runs")


# --- synthetic raw data at that density ----------------------------------------------------------


def generate(root: Path, *, generators: int, frames: int, width: int,
             height: int) -> tuple[Path, Path]:
    """Run ``mvitac synth tag --videos 2`` ``generators`` times in parallel (seeds 0, 1, ...)
    and merge the trees into ``root/touch_and_go`` and ``root/tag_splits``."""
    procs = []
    for seed in range(generators):
        cmd = [sys.executable, "-m", "mvitac.cli", "synth", "tag", str(root / f"gen{seed}"),
               "--videos", "2", "--frames", str(frames),
               "--size", f"{width}x{height}", "--seed", str(seed)]
        procs.append(subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.PIPE, text=True))
    for p in procs:
        _, err = p.communicate()
        if p.returncode:
            raise RuntimeError(f"mvitac synth tag failed:\n{err[-2000:]}")
    raw, splits = root / "touch_and_go", root / "tag_splits"
    (raw / "dataset").mkdir(parents=True)
    splits.mkdir()
    texts: dict[str, list[str]] = defaultdict(list)
    for seed in range(generators):
        gen = root / f"gen{seed}"
        for video in sorted((gen / "touch_and_go" / "dataset").iterdir()):
            target = raw / "dataset" / video.name
            if target.exists():
                raise RuntimeError(f"two generators made video {video.name}")
            video.rename(target)
        for name in SPLIT_FILES:
            texts[name].append((gen / "tag_splits" / name).read_text())
        texts["label.txt"].append((gen / "touch_and_go" / "label.txt").read_text())
        shutil.copy(gen / "touch_and_go" / "category_reference.txt", raw)
        shutil.rmtree(gen)
    join = lambda parts: "\n".join(p for p in parts if p)  # noqa: E731  (no trailing newline)
    (raw / "label.txt").write_text(join(texts.pop("label.txt")))
    for name, parts in texts.items():
        (splits / name).write_text(join(parts))
    return raw, splits


def thin_split_files(split_dir: Path, total_frames: int, density: float, run: int) -> dict:
    """Keep only split lines of frames ``f`` with ``f % period < run`` (runs of consecutive
    frames, like real touches), the period chosen so that the distinct listed frames are
    ``density`` of ``total_frames``. Line order and the no-trailing-newline format are kept."""
    frames = listed_frames(split_dir)

    def kept(period: int) -> int:
        return sum(1 for fs in frames.values() for f in fs if f % period < run)

    period = min(range(run, 20 * run), key=lambda p: abs(kept(p) / total_frames - density))
    for name in SPLIT_FILES:
        path = split_dir / name
        lines = [ln for ln in path.read_text().split("\n") if ln.strip()]
        keep = [ln for ln in lines
                if int(ln.split(",")[0].split("/")[1].split(".")[0]) % period < run]
        path.write_text("\n".join(keep))
    return {"period": period, "listed": kept(period), "density": kept(period) / total_frames}


def video_frame_counts(raw: Path) -> dict[str, tuple[int, int]]:
    import cv2

    counts = {}
    for video in sorted((raw / "dataset").iterdir()):
        n = []
        for name in ("video.mp4", "gelsight.mp4"):
            cap = cv2.VideoCapture(str(video / name))
            n.append(int(cap.get(cv2.CAP_PROP_FRAME_COUNT)))
            cap.release()
        counts[video.name] = (n[0], n[1])
    return counts


def first_frame_only(split_dir: Path, out_dir: Path) -> Path:
    """Split files that list only frame 0 of each video (in train.txt, with a material the video
    has; the other files empty): converting them costs what a run costs besides its frames
    (start-up, worker pool, manifest) plus one frame per video."""
    out_dir.mkdir(parents=True, exist_ok=True)
    firsts: dict[str, str] = {}
    for name in ("train.txt", "test.txt"):
        for line in (split_dir / name).read_text().split("\n"):
            if line.strip():
                firsts.setdefault(line.split("/")[0], line.split(",")[1])
    for name in SPLIT_FILES:
        lines = [f"{v}/{0:010d}.jpg,{label}" for v, label in sorted(firsts.items())]
        (out_dir / name).write_text("\n".join(lines) if name == "train.txt" else "")
    return out_dir
