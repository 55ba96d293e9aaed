"""Image work every converter shares: resizing to a short side and JPEG encoding."""

from __future__ import annotations

import cv2
import numpy as np
import simplejpeg

# 4:2:0 chroma, as OpenCV and PIL write a quality-95 JPEG (and as the videos store colour anyway)
CHROMA_SUBSAMPLING = "420"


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
    """H×W×3 RGB uint8 array → JPEG bytes."""
    return _encode(rgb, quality, "RGB")


def encode_jpeg_bgr(bgr: np.ndarray, quality: int) -> bytes:
    """H×W×3 BGR uint8 array (what video decoders and ``cv2.imdecode`` give) → JPEG bytes."""
    return _encode(bgr, quality, "BGR")


def _encode(image: np.ndarray, quality: int, colorspace: str) -> bytes:
    # simplejpeg (libjpeg-turbo), not cv2.imencode: measured on 640×480 frames, about 1.6x as
    # fast at quality 95 for 0.05 dB less PSNR and 1 % more bytes (docs/convert-tag.md)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"JPEG encoding takes H×W×3 uint8 images, got {image.dtype} "
                         f"{'×'.join(map(str, image.shape))}")
    return simplejpeg.encode_jpeg(np.ascontiguousarray(image), quality=quality,
                                  colorspace=colorspace, colorsubsampling=CHROMA_SUBSAMPLING)
