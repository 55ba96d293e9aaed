"""Synthetic Touch-and-Go raw data at the real split-line density, for the TAG conversion
benchmark: the density and run length of the real split files, raw trees of realistic length at
three keyframe intervals listing runs at that density, and split files for a fixed-cost run."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

SPLIT_FILES = ("train.txt", "test.txt", "train_rough.txt", "test_rough.txt")
# The official split files, shipped with mvitac.
REFERENCE = Path(__file__).resolve().parents[1] / "splits" / "tag" / "official"
# Measured on the official split files (see real_density, a test keeps them current): listed
# frames / frames up to each video's last listed frame, and the mean length of a run of
# consecutive listed frames.
REAL_DENSITY, REAL_RUN = 0.1025, 26
REAL_LISTED, REAL_SPAN, REAL_RUNS, REAL_VIDEOS = 142_596, 1_390_840, 5_422, 126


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
    """(density, mean run length, where from) of the official split files."""
    frames = listed_frames(reference)
    listed = sum(len(f) for f in frames.values())
    span = sum(max(f) + 1 for f in frames.values())
    runs = sum(1 + sum(1 for a, b in zip(s, s[1:]) if b != a + 1)
               for s in (sorted(f) for f in frames.values()))
    return (listed / span, listed / runs,
            f"measured on the official split files: {listed:,} listed frames of {len(frames)} "
            f"videos over {span:,} frames up to each video's last listed frame, {runs:,} runs")


# --- split files at that density ---------------------------------------------------------------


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



# --- raw trees of realistic length at three keyframe intervals -----------------------------------

# name -> (codec, keyframe interval, B-frames); mp4v is what OpenCV's VideoWriter writes (GOP 12)
ENCODINGS = {"MPEG-4 GOP 12": ("mp4v", 12, 0), "H.264 GOP 30": ("libx264", 30, 0),
             "H.264 GOP 250 (B-frames)": ("libx264", 250, 3)}


def _texture(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """A smooth random image twice the frame size (camera-like: mostly low frequencies)."""
    import cv2

    small = rng.integers(0, 256, (height // 8, width // 8, 3), dtype=np.uint8)
    return cv2.GaussianBlur(cv2.resize(small, (2 * width, 2 * height),
                                       interpolation=cv2.INTER_CUBIC), (0, 0), 3)


def _frames(seed: int, count: int, width: int, height: int):
    """RGB frames panning slowly over a texture."""
    texture = _texture(np.random.default_rng(seed), width, height)
    for t in range(count):
        x, y = (3 * t) % width, (t // 2) % height
        yield np.ascontiguousarray(texture[y:y + height, x:x + width])


def _write_stream(path: Path, encoding: tuple[str, int, int], frames, width: int,
                  height: int) -> None:
    codec, gop, bframes = encoding
    if codec == "mp4v":
        import cv2

        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30, (width, height))
        for rgb in frames:
            writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        writer.release()
        return
    import av

    with av.open(str(path), "w") as container:
        stream = container.add_stream(codec, rate=30)
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        # ultrafast with B-frames put back (fixed pattern): quick to write, real GOP structure
        stream.options = {"preset": "ultrafast", "crf": "23",
                          "x264-params": f"keyint={gop}:min-keyint={gop}:scenecut=0:"
                                         f"bframes={bframes}:b-adapt=0"}
        for rgb in frames:
            for packet in stream.encode(av.VideoFrame.from_ndarray(rgb, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode(None):
            container.mux(packet)


def write_tree(root: Path, encoding: str, *, videos: int, frames: int, width: int, height: int,
               density: float, run: int) -> tuple[Path, Path]:
    """A raw Touch-and-Go tree (``root/touch_and_go``) of ``videos`` videos of ``frames`` frames
    per stream, and split files (``root/tag_splits``) listing runs of ``run`` consecutive frames
    at ``density`` of all frames, every run in a material and a roughness list (one run in four
    on the test side). Same arguments, same frames and lists; the encoding only changes the mp4s."""
    from mvitac.synthetic.tag import CATEGORY_REFERENCE

    raw, splits = root / "touch_and_go", root / "tag_splits"
    (raw / "dataset").mkdir(parents=True)
    splits.mkdir()
    (raw / "category_reference.txt").write_text(CATEGORY_REFERENCE)
    period = round(run / density)
    lines: dict[str, list[str]] = defaultdict(list)
    for v in range(videos):
        video_id = f"20220{v % 9 + 1}{10 + v:02d}_12{v:02d}00"
        folder = raw / "dataset" / video_id
        folder.mkdir()
        for name, seed in (("video.mp4", 2 * v), ("gelsight.mp4", 2 * v + 1)):
            _write_stream(folder / name, ENCODINGS[encoding], _frames(seed, frames, width, height),
                          width, height)
        offset = (v * 97) % period
        for f in range(frames):
            if (f + offset) % period < run:
                side = "test" if ((f + offset) // period) % 4 == 3 else "train"
                ref = f"{video_id}/{f:010d}.jpg"
                lines[f"{side}.txt"].append(f"{ref},{(0, 1, 7, 8)[v % 4]}")
                lines[f"{side}_rough.txt"].append(f"{ref},{v % 2}")
                lines["label.txt"].append(f"{ref},{(0, 1, 7, 8)[v % 4]}")
    (raw / "label.txt").write_text("\n".join(lines.pop("label.txt")))
    for name in SPLIT_FILES:
        (splits / name).write_text("\n".join(lines[name]))
    return raw, splits
