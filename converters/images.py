"""Image work every converter shares: resizing to a short side and JPEG encoding."""

from __future__ import annotations

import cv2
import numpy as np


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
    return encode_jpeg_bgr(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), quality)


def encode_jpeg_bgr(bgr: np.ndarray, quality: int) -> bytes:
    """BGR uint8 array (what video decoders and ``cv2.imdecode`` give) → JPEG bytes."""
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()
