"""The shard schema: the single place where layout, keys, fields and label encodings live.

Converters write with these names, the reader and the validator read with them, and
``docs/shards.md`` documents them for projects that do not import mvitac.
"""

from __future__ import annotations

import re
from pathlib import Path

# 2: shard names carry their content's digest (<split>-NNNNNN-<sha256[:12]>.tar), so a published
# name never changes meaning; folders of version 1 (names without it) are still read.
FORMAT_VERSION = 2
READABLE_FORMATS = (1, 2)

# --- fields (tar member suffixes) ---------------------------------------------------------
VISION = "vision.jpg"
TACTILE = "tactile.jpg"  # single GelSight (Touch-and-Go)
TACTILE_LEFT = "tactile_left.jpg"  # GelSight A (Calandra)
TACTILE_RIGHT = "tactile_right.jpg"  # GelSight B (Calandra)
META = "json"  # every label and the provenance of the sample
IMAGE_FIELDS = (VISION, TACTILE, TACTILE_LEFT, TACTILE_RIGHT)

# Extensions the reader decodes. Everything else (pickle, pth, pyd, ...) is refused: shard
# contents are untrusted data.
SAFE_EXTENSIONS = ("jpg", "jpeg", "png", "json", "cls", "npy", "txt")
IMAGE_EXTENSIONS = ("jpg", "jpeg", "png")  # holding JPEG or PNG bytes (by content, not by name)

# What every reader takes in, checked before anything is decoded: an image header may claim any
# size (a 49 KB PNG can claim 20000×20000 pixels) and a member any length; the datasets' images
# are at most a few megapixels and their json a few hundred bytes.
MAX_IMAGE_PIXELS = 100_000_000
MAX_MEMBER_BYTES = 64 << 20  # an image or npy member
MAX_TEXT_BYTES = 1 << 20  # a json, txt or cls member (parsed whole)

# --- json ----------------------------------------------------------------------------
# ``episode`` names the unit that must not cross a train/test boundary: a TAG video id or a
# Calandra object name. The validator checks disjointness on it.
# Every json key of each dataset with its type ("string", "int64", or a list of such records):
# dataset cards declare these so that readers (Hugging Face ``datasets``) never infer a type from
# a first row whose label happens to be null. Converters write exactly these keys.
JSON_TYPES = {
    "tag": {"dataset": "string", "key": "string", "episode": "string", "video_id": "string",
            "frame": "int64", "material": "int64", "material_name": "string", "hard_soft": "int64",
            "rough_smooth": "int64", "sources": [{"file": "string", "line": "int64"}]},
    "calandra": {"dataset": "string", "key": "string", "episode": "string", "object": "string",
                 "success": "int64", "file": "string", "index": "int64", "phase": "string"},
}

# --- labels ---------------------------------------------------------------------------
TAG_NUM_MATERIALS = 20
TAG_SOFT_MATERIALS = frozenset({7, 8, 9, 11, 13})  # the authors' hard/soft rule: these are soft
HARD_SOFT_NAMES = ("hard", "soft")  # 0 = hard, 1 = soft
ROUGH_SMOOTH_NAMES = ("smooth", "rough")  # 0 = smooth, 1 = rough (as in the *_rough.txt files)
GRASP_NAMES = ("failure", "success")  # 1 = is_gripping
CALANDRA_PHASES = ("before", "during", "after")

# --- keys -----------------------------------------------------------------------------
_KEY_RE = re.compile(r"^[A-Za-z0-9_\-]+$")
# A ustar member name holds 100 bytes (longer ones need a '/' to split at): key + "." + field
MAX_KEY = 100 - 1 - max(len(f) for f in (*IMAGE_FIELDS, META))


def check_key(key: str) -> str:
    """Return ``key`` if it is a valid sample key (ASCII letters, digits, ``_`` and ``-``; no dots,
    because WebDataset splits a member name at its first dot into key and field; at most
    ``MAX_KEY`` characters, so that every member name fits a ustar header)."""
    if not _KEY_RE.match(key):
        raise ValueError(f"invalid sample key {key!r}: use ASCII letters, digits, '_' and '-' only")
    if len(key) > MAX_KEY:
        raise ValueError(f"sample key of {len(key)} characters: at most {MAX_KEY} fit a tar "
                         "member name")
    return key


def tag_key(video_id: str, frame: int) -> str:
    """``20220601_182052-0000033833``: video id and the 10-digit frame index of the raw files."""
    return check_key(f"{video_id}-{frame:010d}")


def calandra_key(file_stem: str, index: int, phase: str) -> str:
    """``corl2017_003-000117-during`` from ``calandra_corl2017_003.h5``, grasp ``i117``."""
    stem = file_stem.removeprefix("calandra_")
    return check_key(f"{stem}-{index:06d}-{phase}")


# --- layout ---------------------------------------------------------------------------
MANIFEST = "manifest.json"
CARD = "README.md"
WIDS_INDEX_SUFFIX = ".wids.json"  # <split-set>/<split>.wids.json: the split's wids shard index
DIGEST_CHARS = 12  # of the shard's sha256, in its name
SHARD_RE = re.compile(r"^(?P<split>[A-Za-z0-9_]+)-(?:(?P<part>\d{3})-)?(?P<index>\d{6})"
                      r"(?:-(?P<digest>[0-9a-f]{12}))?\.tar$")  # the digest: format 2 on


def shard_stem(split: str, index: int, part: int | None = None) -> str:
    """``train-000003``; with job-array parts ``train-002-000003`` (part 2): a shard's place."""
    if not re.match(r"^[A-Za-z0-9_]+$", split):
        raise ValueError(f"invalid split name {split!r}")
    middle = "" if part is None else f"{part:03d}-"
    return f"{split}-{middle}{index:06d}"


def shard_name(split: str, index: int, part: int | None = None, sha256: str | None = None) -> str:
    """``train-000003-<sha256[:12]>.tar``: the place and the content, so a file of this name holds
    these bytes and no others (without ``sha256``: a format-1 name, ``train-000003.tar``)."""
    stem = shard_stem(split, index, part)
    return f"{stem}-{sha256[:DIGEST_CHARS]}.tar" if sha256 else f"{stem}.tar"


def stem_of(name: str) -> str | None:
    """The place (``shard_stem``) of a format-2 shard name; None for any other name."""
    m = SHARD_RE.match(name)
    return name.rsplit("-", 1)[0] if m and m["digest"] else None


def shard_set_dir(dataset_dir: Path, split_set: str) -> Path:
    """``<dataset_dir>/<split-set>/`` holds the shards of one split set. Always relative to the
    dataset folder itself, never rebuilt from the dataset's name, so a moved, copied or renamed
    folder reads only its own shards."""
    return Path(dataset_dir) / split_set


def dataset_dir(out: Path, dataset: str) -> Path:
    """``<out>/<dataset>/`` holds ``manifest.json``, ``README.md`` and one folder per split set."""
    return Path(out) / dataset


def wids_index_path(dataset_dir: Path, split_set: str, split: str) -> Path:
    """``<dataset_dir>/<split-set>/<split>.wids.json``: the wids shard index of one split, beside
    its shards (the shard URLs inside are relative to it)."""
    return shard_set_dir(dataset_dir, split_set) / f"{split}{WIDS_INDEX_SUFFIX}"
