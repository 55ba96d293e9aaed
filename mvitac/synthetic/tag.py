"""Synthetic raw Touch-and-Go in the real raw layout (``mvitac synth tag OUT``).

Writes ``OUT/touch_and_go/`` (label.txt, category_reference.txt, dataset/<id>/video.mp4,
gelsight.mp4, time1.npy, time2.npy and optionally the extracted frame folders) and the official
split files in ``OUT/tag_splits/``. The generative rule is in ``docs/synthetic-tag.md``.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from ..errors import VideoWriteError
from .tag_plan import DEFAULT_MATERIALS, VideoPlan, plan_videos
from .tag_render import (
    FRONTAL_POSE,
    IDEAL_SESSION,
    NEUTRAL_PALETTE,
    draw_palette,
    draw_pose,
    draw_session,
    tactile_frame,
    vision_frame,
)

# The category file exactly as shipped, typos included ("Wood: 3 ", "Metal:4", "Tile'", "Leather'",
# "Ruber").
CATEGORY_REFERENCE = (
    "Inconclusive: -1\nConcrete: 0\nPlastic: 1\nGlass: 2\nWood: 3 \nMetal:4\nBrick: 5\n"
    "Tile': 6\nLeather':7\nSynthetic Fabric: 8\nNatural Fabric: 9\nRuber: 10\nPaper: 11\n"
    "Tree: 12\nGrass: 13\nSoil: 14\nRock: 15\nGravel: 16\nSand: 17\nPlants: 18\nOthers: 19\n"
)
SPLIT_FILES = ("train.txt", "test.txt", "train_rough.txt", "test_rough.txt")
FPS = 30.0
LABEL_NOISE = 0.10  # annotation mistakes per labelled frame (material and rough, each)


def frame_name(frame: int) -> str:
    return f"{frame:010d}.jpg"


def split_line(video_id: str, frame: int, label: int) -> str:
    return f"{video_id}/{frame_name(frame)},{label}"


def write_lines(path: Path, lines: list[str]) -> None:
    """The official format: no header, no trailing newline."""
    path.write_text("\n".join(lines))


def label_lines(plans: list[VideoPlan]) -> list[str]:
    """label.txt: every contact frame, in video and frame order; the ends of a touch are -1."""
    lines = []
    for plan in plans:
        for seg in plan.segments:
            conclusive = seg.labelled_frames()
            for frame in range(seg.contact_start, seg.contact_stop):
                label = seg.labels(frame)[0] if frame in conclusive else -1
                lines.append(split_line(plan.video_id, frame, label))
    return lines


def split_lines(plans: list[VideoPlan], seed: int) -> dict[str, list[str]]:
    """The four official split files, each shuffled as the authors' files are."""
    files: dict[str, list[str]] = {name: [] for name in SPLIT_FILES}
    for plan in plans:
        for seg in plan.segments:
            for frame in seg.labelled_frames():
                material, rough = seg.labels(frame)
                files[f"{seg.material_split}.txt"].append(
                    split_line(plan.video_id, frame, material))
                if plan.rough_split is not None:
                    files[f"{plan.rough_split}_rough.txt"].append(
                        split_line(plan.video_id, frame, rough))
    rng = np.random.default_rng([seed, 1])
    return {name: [lines[i] for i in rng.permutation(len(lines))] for name, lines in files.items()}


def render_video(plan: VideoPlan, width: int, height: int, seed: int, index: int,
                 nuisance: bool = True):
    """Yield (vision RGB or None, tactile RGB or None) per frame index up to the longer stream.
    ``nuisance``: this video's capture conditions and each touch's pose vary (else ideal)."""
    rng = np.random.default_rng([seed, 2, index])
    session = draw_session(np.random.default_rng([seed, 4, index])) if nuisance else IDEAL_SESSION
    poses = {seg.start: draw_pose(np.random.default_rng([seed, 5, index, s])) if nuisance
             else FRONTAL_POSE for s, seg in enumerate(plan.segments)}
    # the camera's colours per touch, from their own stream: independent of the material
    palettes = {seg.start: draw_palette(np.random.default_rng([seed, 7, index, s])) if nuisance
                else NEUTRAL_PALETTE for s, seg in enumerate(plan.segments)}
    for frame in range(max(plan.vision_frames, plan.tactile_frames)):
        seg = plan.segment_at(frame)
        look = dict(session=session, pose=poses[seg.start] if seg else FRONTAL_POSE)
        material = seg.material if seg else None
        rough = bool(seg and seg.rough)
        vision = tactile = None
        if frame < plan.vision_frames:
            t = (frame - seg.start) / FPS if seg else frame / FPS
            vision = vision_frame(width, height, material, rough=rough, t=t, rng=rng,
                                  palette=palettes[seg.start] if seg else NEUTRAL_PALETTE, **look)
        if frame < plan.tactile_frames:
            pressure = seg.pressure(frame) if seg else 0.0
            tactile = tactile_frame(width, height, material, rough=rough, pressure=pressure,
                                    rng=rng, **look)
        yield vision, tactile


def write_video(folder: Path, plan: VideoPlan, width: int, height: int, seed: int,
                index: int, nuisance: bool = True) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    fourcc = cv2.VideoWriter_fourcc(*"mp4v")
    writers = [cv2.VideoWriter(str(folder / name), fourcc, FPS, (width, height))
               for name in ("video.mp4", "gelsight.mp4")]
    if not all(w.isOpened() for w in writers):
        raise VideoWriteError(f"OpenCV cannot write mp4v videos in {folder}")
    try:
        for frames in render_video(plan, width, height, seed, index, nuisance):
            for writer, rgb in zip(writers, frames):
                if rgb is not None:
                    writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    finally:
        for writer in writers:
            writer.release()
    # Capture timestamps (seconds), one per frame of each stream, with a little clock jitter.
    rng = np.random.default_rng([seed, 3, index])
    for name, count in (("time1.npy", plan.vision_frames), ("time2.npy", plan.tactile_frames)):
        base = 1.65e9 + index * 1e4
        times = base + np.arange(count) / FPS + rng.normal(0, 1e-3, count)
        np.save(folder / name, times.astype(np.float64))


def extract_video_frames(video: Path, frame_dir: Path) -> int:
    """What the authors' extraction does: decode every frame and save it as 10-digit JPEGs."""
    frame_dir.mkdir(parents=True, exist_ok=True)
    capture = cv2.VideoCapture(str(video))
    count = 0
    try:
        while True:
            ok, bgr = capture.read()
            if not ok:
                break
            cv2.imwrite(str(frame_dir / frame_name(count)), bgr)
            count += 1
    finally:
        capture.release()
    return count


def generate_tag(out: Path, *, videos: int = 12, frames: int = 150, width: int = 128,
                 height: int = 96, seed: int = 0, extract_frames: bool = False,
                 materials: tuple[int, ...] = DEFAULT_MATERIALS,
                 label_noise: float = LABEL_NOISE, nuisance: bool = True,
                 progress: bool = False) -> tuple[Path, Path]:
    """Write a synthetic raw Touch-and-Go tree; returns (``OUT/touch_and_go``, ``OUT/tag_splits``).

    ``label_noise`` is the rate of annotation mistakes (see ``plan_videos``); ``nuisance=False``
    renders every video under ideal, identical capture conditions (no lighting, pose, depth or
    wear variation).

    Same arguments give the same split files and the same frame pixels (the mp4 bytes depend on
    the encoder build)."""
    out = Path(out)
    raw, split_dir = out / "touch_and_go", out / "tag_splits"
    plans = plan_videos(videos, frames, seed=seed, materials=materials, label_noise=label_noise)
    (raw / "dataset").mkdir(parents=True, exist_ok=True)
    split_dir.mkdir(parents=True, exist_ok=True)
    (raw / "category_reference.txt").write_text(CATEGORY_REFERENCE)
    write_lines(raw / "label.txt", label_lines(plans))
    for name, lines in split_lines(plans, seed).items():
        write_lines(split_dir / name, lines)
    for index, plan in enumerate(tqdm(plans, desc="synthetic TAG", unit="video",
                                      disable=not progress)):
        folder = raw / "dataset" / plan.video_id
        write_video(folder, plan, width, height, seed, index, nuisance)
        if extract_frames:
            extract_video_frames(folder / "video.mp4", folder / "video_frame")
            extract_video_frames(folder / "gelsight.mp4", folder / "gelsight_frame")
    return raw, split_dir
