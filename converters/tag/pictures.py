"""Decoded video pictures → the JPEG bytes a sample stores.

A JPEG (JFIF) holds full-range BT.601 YCbCr, usually with 4:2:0 chroma: the same planes a 4:2:0
video decoder gives, up to the range. So a BT.601 4:2:0 picture is encoded from its own planes
(a range-expanding lookup, no colour conversion), which is cheaper than converting to BGR and
letting the JPEG encoder convert back, and keeps the chroma samples as decoded instead of
upsampling and averaging them again. Any other picture (another matrix, subsampling or depth)
goes through BGR, where swscale applies its own matrix and range.

A picture whose display matrix turns or mirrors it (a camera held upright) is stored as ffmpeg and
players show it; OpenCV's video reader (the fallback) turns pictures itself but ignores a mirror.
A matrix that is no quarter turn or mirror is left as coded. ``PictureEncoder.display`` counts
what was applied.
"""

from __future__ import annotations

import threading
from collections import Counter

import av
import cv2
import numpy as np
import simplejpeg
from av.sidedata.sidedata import Type as SideData

from ..images import encode_jpeg_bgr, resize_short_side

FROM_PLANES, FROM_BGR = "yuv420 planes", "bgr"

_FULL_RANGE_FORMATS = {"yuvj420p"}
_PLANE_FORMATS = {"yuv420p"} | _FULL_RANGE_FORMATS
# FFmpeg's AVColorSpace tags whose matrix is JPEG's (BT.601): "unspecified" (2), which swscale
# converts as BT.601 too, BT.470BG (5) and SMPTE 170M (6)
_BT601 = {2, 5, 6}
_JPEG_RANGE = 2  # AVCOL_RANGE_JPEG: the picture is full range already

# limited ("MPEG", Y 16–235, C 16–240) → full range, rounded, as JFIF's YCbCr wants it
_LUMA_TO_FULL = np.clip(np.round((np.arange(256) - 16) * 255 / 219), 0, 255).astype(np.uint8)
_CHROMA_TO_FULL = np.clip(np.round((np.arange(256) - 128) * 255 / 224 + 128), 0, 255
                          ).astype(np.uint8)


def _planes(picture: av.VideoFrame) -> list[np.ndarray]:
    """Views of a planar picture's planes, without their row padding."""
    return [np.frombuffer(p, np.uint8).reshape(p.height, p.line_size)[:, :p.width]
            for p in picture.planes]


def full_range_planes(picture: av.VideoFrame) -> list[np.ndarray] | None:
    """Full-range BT.601 Y, Cb, Cr planes of a 4:2:0 picture, or None when it is not one."""
    if picture.format.name not in _PLANE_FORMATS or picture.colorspace not in _BT601:
        return None
    y, u, v = _planes(picture)
    if picture.format.name in _FULL_RANGE_FORMATS or picture.color_range == _JPEG_RANGE:
        return [y, u, v]
    return [cv2.LUT(y, _LUMA_TO_FULL), cv2.LUT(u, _CHROMA_TO_FULL), cv2.LUT(v, _CHROMA_TO_FULL)]


def _resize_planes(planes: list[np.ndarray], short: int | None) -> list[np.ndarray]:
    y, u, v = planes
    y2 = resize_short_side(y, short)
    if y2 is y:
        return planes
    h, w = y2.shape
    chroma = ((w + 1) // 2, (h + 1) // 2)
    return [y2] + [cv2.resize(c, chroma, interpolation=cv2.INTER_AREA) for c in (u, v)]


# How ffmpeg shows a picture whose display matrix has these signs (a, b, c, d: a coded pixel
# (x, y) is shown at (a·x + c·y, b·x + d·y)), as the array operation that does it: quarter turns
# counterclockwise after an optional left-right mirror (np.rot90(np.fliplr(image), k))
_SHOWN_AS = {(1, 0, 0, 1): (0, False), (-1, 0, 0, -1): (2, False),
             (0, -1, 1, 0): (1, False), (0, 1, -1, 0): (3, False),
             (-1, 0, 0, 1): (0, True), (1, 0, 0, -1): (2, True),
             (0, 1, 1, 0): (1, True), (0, -1, -1, 0): (3, True)}


def display_transform(picture: av.VideoFrame) -> tuple[int, bool] | None:
    """(quarter turns, mirror first) that show a picture as its display matrix says; (0, False)
    without one; None for a matrix that is no quarter turn or mirror (left as coded)."""
    matrix = picture.side_data.get(SideData.DISPLAYMATRIX)
    if matrix is None:
        return 0, False
    a, b, _, c, d = (int(x) for x in np.frombuffer(bytes(matrix), np.int32)[:5])
    if any(x not in (0, 1 << 16, -1 << 16) for x in (a, b, c, d)):  # 16.16 fixed point
        return None
    return _SHOWN_AS.get((a >> 16, b >> 16, c >> 16, d >> 16))


def _shown(arrays: list[np.ndarray], transform: tuple[int, bool]) -> list[np.ndarray]:
    turns, mirror = transform
    if not turns and not mirror:
        return arrays
    return [np.ascontiguousarray(np.rot90(np.fliplr(x) if mirror else x, turns)) for x in arrays]


def encode_yuv420(y: np.ndarray, u: np.ndarray, v: np.ndarray, quality: int) -> bytes:
    """Full-range Y, Cb, Cr planes (chroma ceil(w/2) × ceil(h/2)) → JPEG. TurboJPEG reads a 4:2:0
    luma plane rounded up to even width and height (its ``tjPlaneWidth``): an odd-sized Y is
    given a replicated last column/row to read, instead of whatever memory follows it."""
    h, w = y.shape
    if h % 2 or w % 2:
        y = cv2.copyMakeBorder(y, 0, h % 2, 0, w % 2, cv2.BORDER_REPLICATE)[:h, :w]
    return simplejpeg.encode_jpeg_yuv_planes(y, u, v, quality=quality)


class PictureEncoder:
    """Encodes decoded frames (from several threads) and counts which route each took and how
    display matrices were applied (``display``: "turned 90°", "mirrored, turned 270°",
    "matrix not applied (no quarter turn)", …)."""

    def __init__(self, resize: int | None, quality: int):
        self.resize, self.quality = resize, quality
        self.routes: Counter = Counter()
        self.display: Counter = Counter()
        self._lock = threading.Lock()

    def bgr(self, image: np.ndarray, transform: tuple[int, bool] = (0, False)) -> bytes:
        """A BGR array → JPEG, shown by ``transform`` (OpenCV's decoders turn pictures
        themselves: none is passed for theirs)."""
        self._count(self.routes, FROM_BGR)
        image = _shown([resize_short_side(image, self.resize)], transform)[0]
        return encode_jpeg_bgr(image, self.quality)

    def picture(self, picture: av.VideoFrame) -> bytes:
        """A PyAV frame → JPEG, from its planes where it has JPEG's own, as displayed."""
        transform = display_transform(picture)
        if transform is None:
            self._count(self.display, "matrix not applied (no quarter turn)")
            transform = (0, False)
        elif transform != (0, False):
            turns, mirror = transform
            self._count(self.display, ", ".join(["mirrored"] * mirror
                                                + [f"turned {90 * turns}°"] * (turns > 0)))
        planes = full_range_planes(picture)
        if planes is None:
            return self.bgr(picture.to_ndarray(format="bgr24"), transform)
        self._count(self.routes, FROM_PLANES)
        return encode_yuv420(*_shown(_resize_planes(planes, self.resize), transform), self.quality)

    def _count(self, counter: Counter, key: str) -> None:
        with self._lock:
            counter[key] += 1
