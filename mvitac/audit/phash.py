"""A perceptual hash for near-duplicate images: the difference hash (dHash) of the grey image,
16 x 16 = 256 bits per image (a two-finger tactile sample concatenates its images' hashes), and
nearest Hamming distances between two sets of hashes.

dHash: shrink to 17 x 16 grey pixels (area average), keep one bit per horizontal neighbour pair
(left brighter than right). Frames a moment apart, a re-encoded or slightly noisier copy differ in
a few bits; different scenes differ in about half of them.
"""

from __future__ import annotations

import cv2
import numpy as np

SIDE = 16
BITS = SIDE * SIDE
POPCOUNT = np.array([bin(i).count("1") for i in range(256)], dtype=np.uint16)


def dhash(image: np.ndarray) -> np.ndarray:
    """256 bits (32 packed bytes) of an H x W x C uint8 image (C = 3: RGB; C = 6: two RGB
    images, hashed one by one and concatenated)."""
    if image.ndim == 3 and image.shape[2] > 3:
        return np.concatenate([dhash(image[..., i:i + 3]) for i in range(0, image.shape[2], 3)])
    grey = image if image.ndim == 2 else cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
    small = cv2.resize(grey, (SIDE + 1, SIDE), interpolation=cv2.INTER_AREA).astype(np.int16)
    return np.packbits(small[:, 1:] < small[:, :-1])


def nearest(test: np.ndarray, train: np.ndarray, chunk: int = 256) -> np.ndarray:
    """For each row of ``test`` (N x bytes), the smallest Hamming distance (bits) to a row of
    ``train`` (M x bytes); a large number where ``train`` is empty."""
    if len(train) == 0:
        return np.full(len(test), np.iinfo(np.int32).max, dtype=np.int64)
    out = np.empty(len(test), dtype=np.int64)
    for start in range(0, len(test), chunk):
        block = np.bitwise_xor(test[start:start + chunk, None, :], train[None, :, :])
        out[start:start + chunk] = POPCOUNT[block].sum(-1).min(1)
    return out
