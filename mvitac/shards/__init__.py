"""The shard library: schema, deterministic atomic writing, the typed manifest, the one checked
reader and pipeline, validation.

Converters, the trainer and the probe all import from here; the schema lives in ``schema``. The
pipeline (``read_split``, ``shard_pipeline``, ``SampleStream``) imports torch, so it is loaded
on first use: converters never need it.
"""

from ..errors import ShardChangedError, UnknownSplitError, UnsafeFieldError, UnsafeShardError
from . import schema
from .manifest import SkipLog, add_split, new_manifest, read_manifest, write_card, write_manifest
from .model import Manifest, ShardInfo
from .reader import decode_field, decode_image, decode_sample, stack_tactile, tactile_image
from .resolve import Shard, ShardSet, Split, expand_urls, resolve_shards, resolve_split, resolve_splits
from .tario import Sample, TarWriter, sha256_file
from .tarread import iter_tar_samples
from .writer import FragmentStore, encode_meta, make_sample, pack_split, plan_shards

_PIPELINE = ("read_split", "shard_pipeline", "SampleStream")

__all__ = [
    "schema", "SkipLog", "add_split", "new_manifest", "read_manifest", "write_card",
    "write_manifest", "Manifest", "ShardInfo", "UnsafeFieldError", "UnsafeShardError",
    "decode_field", "decode_image", "decode_sample", "expand_urls", "stack_tactile",
    "tactile_image", "Sample", "TarWriter", "iter_tar_samples", "sha256_file", "FragmentStore",
    "encode_meta", "make_sample", "pack_split", "plan_shards", "Shard", "ShardSet", "Split",
    "UnknownSplitError", "resolve_shards", "resolve_split", "resolve_splits",
    "ShardChangedError", *_PIPELINE,
]


def __getattr__(name: str):
    if name in _PIPELINE:
        from . import pipeline

        return getattr(pipeline, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
