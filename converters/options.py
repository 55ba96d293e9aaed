"""Options every converter shares, the click decorator that adds them, and image encoding."""

from __future__ import annotations

import functools
from dataclasses import asdict, dataclass

import click
import cv2
import numpy as np

from mvitac.errors import describe_os_error

GIB = 1 << 30


@dataclass(frozen=True)
class ConvertOptions:
    workers: int = 1
    num_parts: int = 1
    part: int = 0
    strict: bool = False
    resize: int | None = None  # short side in pixels; None keeps native resolution
    quality: int = 95
    seed: int = 0
    max_count: int = 1000
    max_bytes: int = GIB
    keep_staging: bool = False
    allow_empty_splits: bool = False

    def __post_init__(self):
        if self.workers < 1:
            raise click.BadParameter("--workers must be at least 1")
        if self.num_parts < 1 or not 0 <= self.part < self.num_parts:
            raise click.BadParameter(f"--part must be in 0..{self.num_parts - 1} (--num-parts "
                                     f"{self.num_parts})")
        if self.resize is not None and self.resize < 8:
            raise click.BadParameter("--resize is the short side in pixels (e.g. 256)")
        if not 1 <= self.quality <= 100:
            raise click.BadParameter("--quality must be in 1..100")
        if self.max_count < 1 or self.max_bytes < 1:
            raise click.BadParameter("--shard-max-count and --shard-max-bytes must be positive")

    def output_options(self) -> dict:
        """Options that change the shards' bytes (recorded in the manifest, compared on rerun);
        workers and staging only change how the work is done."""
        d = asdict(self)
        for k in ("workers", "keep_staging", "strict", "allow_empty_splits"):
            d.pop(k)
        return d


def common_options(fn):
    """Add the shared converter flags to a click command; it receives them as ``opts``."""

    @click.option("--workers", type=int, default=1, show_default=True,
                  help="Parallel worker processes (one unit of work each: a video or a file).")
    @click.option("--num-parts", type=int, default=1, show_default=True,
                  help="Split the work into this many disjoint parts (for a job array).")
    @click.option("--part", type=int, default=0, show_default=True,
                  help="Which part this run converts (0-based); merge parts with "
                       "'mvitac-convert merge'.")
    @click.option("--strict", is_flag=True,
                  help="Fail on the first bad input instead of counting it as skipped.")
    @click.option("--resize", type=int, default=None, metavar="SHORT_SIDE",
                  help="Resize images so the short side is this many pixels (default: native).")
    @click.option("--quality", type=int, default=95, show_default=True,
                  help="JPEG quality for images that are encoded (passed-through JPEGs are kept).")
    @click.option("--seed", type=int, default=0, show_default=True,
                  help="Seed of the shuffle that spreads samples across shards.")
    @click.option("--shard-max-count", "max_count", type=click.IntRange(min=1), default=1000,
                  show_default=True,
                  help="At most this many samples per shard.")
    @click.option("--shard-max-bytes", "max_bytes", type=click.IntRange(min=1), default=GIB,
                  show_default=True,
                  help="At most this many bytes per shard.")
    @click.option("--keep-staging", is_flag=True,
                  help="Keep the per-unit staging tars after a successful run.")
    @click.option("--allow-empty-splits", is_flag=True,
                  help="Write the dataset even when a split has no sample (e.g. a partial "
                       "download); by default that is an error. A run with no sample at all "
                       "always fails.")
    @functools.wraps(fn)
    def wrapper(*args, workers, num_parts, part, strict, resize, quality, seed, max_count,
                max_bytes, keep_staging, allow_empty_splits, **kwargs):
        opts = ConvertOptions(workers=workers, num_parts=num_parts, part=part, strict=strict,
                              resize=resize, quality=quality, seed=seed, max_count=max_count,
                              max_bytes=max_bytes, keep_staging=keep_staging,
                              allow_empty_splits=allow_empty_splits)
        try:
            return fn(*args, opts=opts, **kwargs)
        except OSError as e:  # not writable, disk full, ...: one line, no traceback
            raise click.ClickException(describe_os_error(e)) from None

    return wrapper


def resize_short_side(image: np.ndarray, short: int | None) -> np.ndarray:
    """Resize so that the shorter side is ``short`` pixels (area interpolation); None = unchanged."""
    if short is None:
        return image
    h, w = image.shape[:2]
    scale = short / min(h, w)
    if scale == 1:
        return image
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA)


def encode_jpeg(rgb: np.ndarray, quality: int) -> bytes:
    """RGB uint8 array → JPEG bytes with the right colours (OpenCV encodes BGR)."""
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()
