"""Labelled Touch-and-Go-like frame pairs for the loader and probe benchmarks, written twice with
the same JPEG bytes: as per-frame files in folders (the layout the published loaders read) and as
mvitac shards (written with the shard library, independent of the converters).

Pixels come from the synthetic TAG renderer (``mvitac.synthetic.tag_render``), so images have
the content and noise of ``mvitac synth tag`` frames and the labels are learnable.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from mvitac.shards import TarWriter, make_sample, schema
from mvitac.synthetic.tag_plan import DEFAULT_MATERIALS, ROUGH_MATERIALS
from mvitac.synthetic.tag_render import tactile_frame, vision_frame

VISION_DIR, TACTILE_DIR = "video_frame", "gelsight_frame"  # the authors' extracted-frame folders


@dataclass
class FrameSet:
    folders: Path  # <folders>/<video>/{video_frame,gelsight_frame}/<10-digit>.jpg
    shards: list[Path]
    items: list[dict]  # per sample: video, frame, vision/tactile paths, labels
    resized_shards: list[Path] | None = None  # the same frames at a smaller short side

    def paths(self) -> list[tuple[str, str]]:
        return [(it["vision"], it["tactile"]) for it in self.items]


def jpeg(rgb: np.ndarray, quality: int = 95) -> bytes:
    ok, data = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                            [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return data.tobytes()


def video_id(index: int) -> str:
    return f"20220601_{100000 + index:06d}"


def write_frame_set(root: Path, *, samples: int, width: int, height: int, videos: int = 8,
                    shards: int = 4, split: str = "train", seed: int = 0,
                    resized_short_side: int | None = None, progress: bool = False) -> FrameSet:
    """``samples`` labelled pairs spread over ``videos`` videos (one material per video, the
    episode unit), as folders and as ``shards`` shards (samples dealt round robin). With
    ``resized_short_side``, also shards of the frames resized as ``mvitac-convert --resize``
    does (the converter's own resize and JPEG functions)."""
    from mvitac.converters.images import encode_jpeg, resize_short_side

    root = Path(root)
    rng = np.random.default_rng(seed)
    folders = root / "frames"
    shard_paths = [root / "shards" / schema.shard_name(split, i) for i in range(shards)]
    writers = [TarWriter(p).__enter__() for p in shard_paths]
    resized_paths = []
    if resized_short_side:
        resized_paths = [root / f"shards-{resized_short_side}" / schema.shard_name(split, i)
                         for i in range(shards)]
        writers += [TarWriter(p).__enter__() for p in resized_paths]
    items = []
    try:
        for i in tqdm(range(samples), desc=f"bench frames ({split})", disable=not progress,
                      leave=False):
            v = i % videos
            material = DEFAULT_MATERIALS[(v + seed) % len(DEFAULT_MATERIALS)]
            rough = material in ROUGH_MATERIALS
            vision = vision_frame(width, height, material, rough=rough, t=i / 30, rng=rng)
            tactile = tactile_frame(width, height, material, rough=rough,
                                    pressure=float(rng.uniform(0.4, 1.0)), rng=rng)
            data = {schema.VISION: jpeg(vision), schema.TACTILE: jpeg(tactile)}
            vid, frame = video_id(v + 100 * seed), i
            paths = {}
            for field, folder in ((schema.VISION, VISION_DIR), (schema.TACTILE, TACTILE_DIR)):
                path = folders / vid / folder / f"{frame:010d}.jpg"
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_bytes(data[field])
                paths[field] = str(path)
            meta = {"dataset": "tag", "episode": vid, "video_id": vid, "frame": frame,
                    "material": material, "hard_soft": int(material in schema.TAG_SOFT_MATERIALS),
                    "rough_smooth": int(rough)}
            writers[i % shards].write(make_sample(schema.tag_key(vid, frame), data, meta))
            if resized_short_side:
                small = {f: encode_jpeg(resize_short_side(rgb, resized_short_side), 95)
                         for f, rgb in ((schema.VISION, vision), (schema.TACTILE, tactile))}
                writers[shards + i % shards].write(make_sample(schema.tag_key(vid, frame),
                                                               small, meta))
            items.append({"video": vid, "frame": frame, "vision": paths[schema.VISION],
                          "tactile": paths[schema.TACTILE], **meta})
    finally:
        for w in writers:
            w.__exit__(None, None, None)
    return FrameSet(folders, shard_paths, items, resized_paths or None)
