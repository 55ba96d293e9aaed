"""Decoding what the tar reader (``tarread``) hands on: images (their size checked from the
header first), json, and the tactile stacking of the Calandra fingers."""

from __future__ import annotations

import io
import json
import struct
from typing import Sequence

import cv2
import numpy as np
import simplejpeg

from ..errors import BadSampleError, UnsafeFieldError, UnsafeShardError
from . import schema

JPEG_MAGIC = b"\xff\xd8"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
# OpenCV ≥ 4.11 decodes straight to RGB (same pixels as BGR + cvtColor, one pass fewer)
_IMREAD_RGB = getattr(cv2, "IMREAD_COLOR_RGB", None)


def image_problem(data: bytes) -> str | None:
    """Why ``data`` is not an image mvitac decodes, from its header (None if it is): neither JPEG
    nor PNG (the formats of a shard; OpenCV would open a dozen others, each a header to trust), or
    over ``schema.MAX_IMAGE_PIXELS`` (a decompression bomb: a 49 KB PNG can claim 20000×20000)."""
    if data[:2] == JPEG_MAGIC:
        try:
            height, width = simplejpeg.decode_jpeg_header(data)[:2]
        except ValueError:
            return "image bytes do not decode (no readable JPEG header)"
    elif data[:8] == PNG_MAGIC and data[12:16] == b"IHDR" and len(data) >= 24:
        width, height = struct.unpack(">II", data[16:24])
    else:
        return "image bytes do not decode (neither JPEG nor PNG)" if data else "image is empty (0 bytes)"
    if width * height > schema.MAX_IMAGE_PIXELS:
        return (f"image of {width}×{height} pixels is larger than {schema.MAX_IMAGE_PIXELS:,} "
                "(refused undecoded: a decompression bomb?)")
    return None


def decode_image(data: bytes) -> np.ndarray:
    """JPEG/PNG bytes → H×W×3 uint8 RGB, after ``image_problem`` found nothing.

    JPEGs go through simplejpeg: libjpeg-turbo with the settings OpenCV uses, so the same pixels
    (a test compares them), about 10 % faster than ``cv2.imdecode`` on 640×480 frames (measured
    interleaved), and a truncated file is an error, not a gray-filled image. PNGs, and JPEGs
    simplejpeg refuses (CMYK), go through OpenCV."""
    problem = image_problem(data)
    if problem:
        raise UnsafeShardError(problem)
    if data[:2] == JPEG_MAGIC:
        try:
            return simplejpeg.decode_jpeg(data, colorspace="RGB")
        except ValueError:
            pass  # OpenCV decodes what can be decoded, else returns None: an error below
    try:
        image = cv2.imdecode(np.frombuffer(data, np.uint8),
                             _IMREAD_RGB if _IMREAD_RGB is not None else cv2.IMREAD_COLOR)
    except cv2.error:
        image = None
    if image is None:
        raise ValueError("image bytes do not decode")
    return image if _IMREAD_RGB is not None else cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def load_json(data: bytes):
    """A json member's value; ValueError (never RecursionError) for bytes that are not json,
    json nested too deep for Python's parser included."""
    try:
        return json.loads(data)
    except RecursionError:
        raise ValueError("json nested too deep to parse") from None


def sample_meta(data: bytes) -> dict:
    """A sample's json member (``schema.META``) → its object; ValueError for anything else."""
    meta = load_json(data)
    if not isinstance(meta, dict):
        raise ValueError(f"json is a {type(meta).__name__}, not an object")
    return meta


def raw_meta(raw: dict) -> dict:
    """A raw sample's json object; a ``BadSampleError`` naming the sample and shard for anything
    else."""
    try:
        return sample_meta(raw[schema.META])
    except KeyError:
        raise BadSampleError(f"sample {raw['__key__']!r} ({raw.get('__url__')}) has no json") from None
    except ValueError as e:
        raise BadSampleError(f"sample {raw['__key__']!r} ({raw.get('__url__')}): {e}") from None


def decode_field(name: str, data: bytes):
    """Decode one field by its extension, allowing only safe types."""
    ext = name.rsplit(".", 1)[-1].lower()
    if ext in schema.IMAGE_EXTENSIONS:
        return decode_image(data)
    if ext == "json":
        return load_json(data)
    if ext == "cls":
        return int(data.decode().strip())
    if ext == "npy":
        return np.load(io.BytesIO(data), allow_pickle=False)
    if ext == "txt":
        return data.decode()
    raise UnsafeFieldError(f"refusing to decode field {name!r}: only "
                           f"{', '.join(schema.SAFE_EXTENSIONS)} are read (never pickle)")


def decode_sample(sample: dict, fields: Sequence[str] | None = None) -> dict:
    """Decode a raw sample (``{'__key__', 'json': bytes, ...}``, as ``tarread`` reads it). With
    ``fields``, only those are decoded and the others dropped (saves decoding e.g. the vision
    JPEG)."""
    out = {}
    for name, value in sample.items():
        if name.startswith("__"):
            out[name] = value
        elif fields is None or name in fields:
            try:
                out[name] = decode_field(name, value)
            except UnsafeFieldError:
                raise
            except ValueError as e:  # name the sample: a corrupt field must be traceable
                kind = UnsafeShardError if isinstance(e, UnsafeShardError) else BadSampleError
                raise kind(f"sample {sample.get('__key__')!r} "
                           f"({sample.get('__url__', 'unknown shard')}): {name}: {e}") from None
    return out


def stack_tactile(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Left and right GelSight (H×W×3 each) → H×W×6, channel order [L.R, L.G, L.B, R.R, R.G, R.B]."""
    if left.shape != right.shape:
        raise ValueError(f"left and right tactile images differ in shape: {left.shape} vs {right.shape}")
    return np.concatenate([left, right], axis=-1)


def tactile_image(sample: dict) -> np.ndarray:
    """The tactile input of a decoded sample: 3 channels (TAG) or the stacked 6 (Calandra)."""
    if schema.TACTILE in sample:
        return sample[schema.TACTILE]
    if schema.TACTILE_LEFT in sample and schema.TACTILE_RIGHT in sample:
        return stack_tactile(sample[schema.TACTILE_LEFT], sample[schema.TACTILE_RIGHT])
    raise KeyError(f"sample {sample.get('__key__')} has no tactile field")

