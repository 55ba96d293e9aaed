"""The shard library: schema, deterministic atomic writing, manifest, reading, validation.

Converters, the trainer and the probe all import from here; the schema lives in ``schema``.
"""

from ..errors import ShardChangedError, UnknownSplitError, UnsafeFieldError
from . import schema
from .manifest import SkipLog, add_split, new_manifest, read_manifest, write_card, write_manifest
from .reader import (
    decode_field,
    decode_image,
    decode_sample,
    expand_urls,
    read_split,
    shard_pipeline,
    stack_tactile,
    tactile_image,
)
from .resolve import Shard, Split, resolve_split, resolve_splits, shard_paths
from .tario import Sample, TarWriter, iter_tar_samples, sha256_file
from .writer import FragmentStore, ShardInfo, encode_meta, make_sample, pack_split, plan_shards

__all__ = [
    "schema", "SkipLog", "add_split", "new_manifest", "read_manifest", "shard_paths", "write_card",
    "write_manifest", "UnsafeFieldError", "decode_field", "decode_image", "decode_sample",
    "expand_urls", "read_split", "shard_pipeline", "stack_tactile", "tactile_image", "Sample",
    "TarWriter", "iter_tar_samples", "sha256_file", "FragmentStore", "ShardInfo", "encode_meta",
    "make_sample", "pack_split", "plan_shards", "Shard", "Split", "UnknownSplitError",
    "resolve_split", "resolve_splits", "ShardChangedError",
]
