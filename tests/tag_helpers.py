"""Independent readers and fault injectors for the Touch-and-Go tests.

Nothing here imports the converter: split files are parsed with plain string operations, videos
decoded with plain OpenCV, shards read with plain ``tarfile``, so the tests compare the converter
against a second, simpler reading of the same data.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np

from shard_helpers import manifest_paths, tar_fields

# The authors' official split files, shipped verbatim with mvitac.
SHIPPED = Path(__file__).resolve().parents[1] / "splits" / "tag" / "official"
SPLIT_OF_FILE = {"train.txt": "material_train", "test.txt": "material_test",
                 "train_rough.txt": "rough_train", "test_rough.txt": "rough_test"}
SOFT = {7, 8, 9, 11, 13}  # the authors' rule, written out again on purpose
# The 20 class names of the authors' category file, cleaned, written out again on purpose.
SHIPPED_NAMES = ["concrete", "plastic", "glass", "wood", "metal", "brick", "tile", "leather",
                 "synthetic fabric", "natural fabric", "rubber", "paper", "tree", "grass", "soil",
                 "rock", "gravel", "sand", "plants", "others"]

# Small and fast: 6 videos x 60 frames at 64x48, four materials (two soft, two rough).
SMALL = dict(videos=6, frames=60, width=64, height=48, materials=(0, 1, 7, 8))


def read_list(path: Path) -> list[tuple[str, int, int]]:
    """(video_id, frame, label) per line of an official-format list."""
    out = []
    for line in Path(path).read_text().split("\n"):
        ref, label = line.split(",")
        video, name = ref.split("/")
        out.append((video, int(name[:-4]), int(label)))
    return out


def decode_all(video: Path) -> list[np.ndarray]:
    """Every frame of a video as RGB."""
    capture = cv2.VideoCapture(str(video))
    frames = []
    while True:
        ok, bgr = capture.read()
        if not ok:
            break
        frames.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    capture.release()
    return frames


def jpeg_rgb(data: bytes) -> np.ndarray:
    return cv2.cvtColor(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR),
                        cv2.COLOR_BGR2RGB)


def read_shards(dataset_dir: Path, split_set: str, split: str) -> dict[str, dict[str, bytes]]:
    """``{key: {field: bytes}}`` of one split, read with plain tarfile from the manifest's list."""
    return tar_fields(manifest_paths(dataset_dir, split_set, split))


def copy_tree(raw: Path, split_dir: Path, dest: Path) -> tuple[Path, Path]:
    """A private copy of a generated tree to inject faults into."""
    new_raw, new_splits = dest / "touch_and_go", dest / "tag_splits"
    shutil.copytree(raw, new_raw)
    shutil.copytree(split_dir, new_splits)
    return new_raw, new_splits


def append_lines(path: Path, lines: list[str]) -> None:
    path.write_text(path.read_text() + "\n" + "\n".join(lines))


def rename_videos(raw: Path, split_dir: Path, mapping: dict[str, str]) -> None:
    """Give videos other ids (e.g. real ones) in the folder names and every list."""
    for old, new in mapping.items():
        (raw / "dataset" / old).rename(raw / "dataset" / new)
    for path in [raw / "label.txt", *sorted(split_dir.glob("*.txt"))]:
        text = path.read_text()
        for old, new in mapping.items():
            text = text.replace(f"{old}/", f"{new}/")
        path.write_text(text)


def complete_frames(video: Path) -> int:
    """Frames of a (possibly cut) mp4 whose data is all there, counted from the demuxer's packets
    with PyAV, no decoding: a sequential OpenCV decode also returns the last, partly missing
    packet as a (damaged) picture, which the converter must not pass off as a frame."""
    import av

    with av.open(str(video)) as container:
        return sum(1 for packet in container.demux(video=0)
                   if packet.size and not packet.is_corrupt)


def faststart_truncated(video: Path, keep: float) -> None:
    """Rewrite an OpenCV mp4 with its index (moov) first, then cut off the end of the data: the
    container still promises every frame, but the stream stops early (a broken download)."""
    data = video.read_bytes()
    atoms, i = {}, 0
    while i < len(data):
        size = int.from_bytes(data[i:i + 4], "big")
        atoms[data[i + 4:i + 8]] = data[i:i + size]
        i += size
    moov = bytearray(atoms[b"moov"])
    j = moov.find(b"stco")
    for k in range(int.from_bytes(moov[j + 8:j + 12], "big")):
        p = j + 12 + 4 * k
        moov[p:p + 4] = (int.from_bytes(moov[p:p + 4], "big") + len(moov)).to_bytes(4, "big")
    fixed = atoms[b"ftyp"] + atoms.get(b"free", b"") + bytes(moov) + atoms[b"mdat"]
    video.write_bytes(fixed[:int(len(fixed) * keep)])
