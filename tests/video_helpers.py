"""Small H.264 / MPEG-4 test videos written with PyAV whose every frame shows its own number as
big black and white blocks (robust to compression), and an independent sequential decode.

Nothing here imports the converter."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import av
import numpy as np

BLOCK = 16  # pixels per bit: 64x48 frames carry 4 x 3 = 12 bits (frames 0 ... 4095)


def coded_image(number: int, width: int = 64, height: int = 48, invert: bool = False,
                seed: int = 0) -> np.ndarray:
    """RGB frame whose blocks spell ``number`` in binary (row-major, most significant first);
    a little texture in every block keeps the encoder honest."""
    cols, rows = width // BLOCK, height // BLOCK
    bits = [(number >> (cols * rows - 1 - k)) & 1 for k in range(cols * rows)]
    image = np.zeros((height, width, 3), np.uint8)
    for k, bit in enumerate(bits):
        r, c = divmod(k, cols)
        image[r * BLOCK:(r + 1) * BLOCK, c * BLOCK:(c + 1) * BLOCK] = 220 if bit ^ invert else 30
    noise = np.random.default_rng(seed + number).integers(0, 12, image.shape, dtype=np.uint8)
    return image + noise


def read_number(rgb: np.ndarray, invert: bool = False) -> int:
    height, width = rgb.shape[:2]
    cols, rows = width // BLOCK, height // BLOCK
    number = 0
    for k in range(cols * rows):
        r, c = divmod(k, cols)
        block = rgb[r * BLOCK + 3:(r + 1) * BLOCK - 3, c * BLOCK + 3:(c + 1) * BLOCK - 3]
        number = (number << 1) | int((block.mean() > 125) ^ invert)
    return number


def write_video(path: Path, frames: int, *, codec: str = "libx264", gop: int = 30,
                bframes: int = 0, vfr: bool = False, width: int = 64, height: int = 48,
                invert: bool = False, seed: int = 0, lead_in: int = 0,
                open_gop: bool = False) -> list[int]:
    """Write frames 0 ... frames-1; returns their pts (time base 1/1000). ``vfr``: the gaps
    between frames vary between 20 and 60 ms (a capture that drops frames). ``lead_in``: the
    first frames get negative pts, which the mp4 muxer cuts off with an edit list (decoded as
    references, never shown: frame 0 of the file then shows number ``lead_in``). ``open_gop``
    (x264, with B-frames): B-frames shown before a keyframe refer to the GOP before it."""
    rng = np.random.default_rng(seed)
    gaps = rng.integers(20, 61, frames) if vfr else np.full(frames, 33)
    pts = [int(p) for p in np.concatenate([[0], np.cumsum(gaps[:-1])])]
    pts = [p - pts[lead_in] for p in pts]
    with av.open(str(path), "w") as container:
        stream = container.add_stream(codec, rate=30)
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        stream.time_base = Fraction(1, 1000)
        ctx = stream.codec_context
        ctx.time_base = Fraction(1, 1000)
        ctx.gop_size, ctx.max_b_frames = gop, bframes
        if codec == "libx264":
            stream.options = {"preset": "veryfast", "crf": "20", "tune": "zerolatency"
                              if not bframes else "film",
                              "x264-params": f"keyint={gop}:min-keyint={gop}:scenecut=0:"
                                             f"bframes={bframes}"
                                             + (":open-gop=1" if open_gop else "")}
        else:  # no scene-cut keyframes either: these frames change a lot, GOPs would shrink to 1
            ctx.bit_rate = 400_000
            stream.options = {"sc_threshold": "1000000000"}
        for number, t in enumerate(pts):
            frame = av.VideoFrame.from_ndarray(coded_image(number, width, height, invert, seed),
                                               format="rgb24")
            frame.pts, frame.time_base = t, Fraction(1, 1000)
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode(None):
            container.mux(packet)
    return pts


def decode_sequential(path: Path) -> list[np.ndarray]:
    """Every frame in the order a plain PyAV decode gives them, RGB (the reference)."""
    with av.open(str(path)) as container:
        return [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]


def decode_by_pts(path: Path) -> dict[int, np.ndarray]:
    """Every frame a plain PyAV decode gives, keyed by pts, without corrupt ones."""
    with av.open(str(path)) as container:
        return {f.pts: f.to_ndarray(format="rgb24") for f in container.decode(video=0)
                if not f.is_corrupt}
