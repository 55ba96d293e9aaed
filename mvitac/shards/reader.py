"""Reading shards: safe decoding, tactile stacking and the WebDataset pipeline.

The pipeline follows open_clip's order: shards (resampled or shuffled) → split by node → split by
worker → samples → shuffle buffer → decode → map → batch, with an epoch length that is the same on
every rank so that distributed training never waits on a rank that ran out of data.
"""

from __future__ import annotations

import contextlib
import functools
import glob
import io
import json
import os
import random
import tarfile
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterable, Iterator, Sequence

import cv2
import numpy as np
import simplejpeg
from braceexpand import braceexpand

from ..errors import UnsafeFieldError
from . import schema
from .urls import is_remote

if TYPE_CHECKING:
    import webdataset as wds


JPEG_MAGIC = b"\xff\xd8"
# A JPEG's header may claim any size (a decompression bomb: 60000×60000 asks for 10 GiB); the
# datasets' images are at most a few megapixels
MAX_IMAGE_PIXELS = 100_000_000
# OpenCV ≥ 4.11 decodes straight to RGB (same pixels as BGR + cvtColor, one pass fewer)
_IMREAD_RGB = getattr(cv2, "IMREAD_COLOR_RGB", None)


def decode_image(data: bytes) -> np.ndarray:
    """JPEG/PNG bytes → H×W×3 uint8 RGB.

    JPEGs go through simplejpeg: libjpeg-turbo with the settings OpenCV uses, so the same pixels
    (a test compares them), about 10 % faster than ``cv2.imdecode`` on 640×480 frames (measured
    interleaved), and a truncated file is an error, not a gray-filled image. PNGs, and any JPEG
    simplejpeg refuses, go through OpenCV."""
    if data[:2] == JPEG_MAGIC:
        try:
            height, width = simplejpeg.decode_jpeg_header(data)[:2]
        except ValueError:
            height = width = 0  # no readable header: OpenCV's turn below
        if height * width > MAX_IMAGE_PIXELS:
            raise ValueError(f"image of {width}×{height} pixels is larger than "
                             f"{MAX_IMAGE_PIXELS:,} (refused: a decompression bomb?)")
        try:
            return simplejpeg.decode_jpeg(data, colorspace="RGB")
        except ValueError:
            pass  # OpenCV decodes what can be decoded, else returns None: an error below
    try:  # OpenCV raises (not returns None) for an empty buffer, among others
        image = cv2.imdecode(np.frombuffer(data, np.uint8),
                             _IMREAD_RGB if _IMREAD_RGB is not None else cv2.IMREAD_COLOR)
    except cv2.error:
        image = None
    if image is None:
        raise ValueError("image bytes do not decode" if data else "image is empty (0 bytes)")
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


def decode_field(name: str, data: bytes):
    """Decode one field by its extension, allowing only safe types."""
    ext = name.rsplit(".", 1)[-1].lower()
    if ext in ("jpg", "jpeg", "png"):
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
    """Decode a raw WebDataset sample (``{'__key__', 'json': bytes, ...}``). With ``fields``, only
    those are decoded and the others dropped (saves decoding e.g. the vision JPEG)."""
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
                raise ValueError(f"sample {sample.get('__key__')!r} "
                                 f"({sample.get('__url__', 'unknown shard')}): {name}: {e}") from e
        else:
            # still refuse unsafe members even when they are not asked for
            if name.rsplit(".", 1)[-1].lower() not in schema.SAFE_EXTENSIONS:
                raise UnsafeFieldError(f"refusing field {name!r} in sample {sample.get('__key__')}")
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


def expand_urls(specs: str | Iterable[str]) -> list[str]:
    """Shard paths, directories (all ``*.tar`` inside), globs, brace patterns or URLs → a list."""
    if isinstance(specs, (str, os.PathLike)):
        specs = [specs]
    urls: list[str] = []
    for spec in specs:
        for item in braceexpand(str(spec)):
            if is_remote(item):
                urls.append(item)
            elif os.path.isdir(item):
                found = sorted(str(p) for p in Path(item).glob("*.tar"))
                hint = None if found else dataset_folder_hint(Path(item))
                if hint:
                    raise FileNotFoundError(hint)
                urls.extend(found)
            elif any(c in item for c in "*?["):
                urls.extend(sorted(glob.glob(item)))
            else:
                urls.append(item)
    if not urls:
        raise FileNotFoundError(f"no shards match {list(specs)!r}")
    return urls


def dataset_folder_hint(folder: Path) -> str | None:
    """The error for a dataset folder (or a folder of datasets) given where shards are expected:
    what is inside and an example of what to pass; None for any other folder."""
    from .manifest import read_manifest

    if not (folder / schema.MANIFEST).is_file():
        inside = sorted(p.name for p in folder.iterdir() if (p / schema.MANIFEST).is_file())
        if not inside:
            return None
        return (f"{folder} holds dataset folders ({', '.join(n + '/' for n in inside)}), not shards; "
                f"pass one split's shards, e.g. '{folder}/{inside[0]}/<split-set>/<split>-*.tar'")

    try:
        sets = read_manifest(folder)["split_sets"]
    except (OSError, ValueError):
        sets = {}
    listed = "; ".join(f"{name}/ ({', '.join(sorted(e.get('splits', {})))})"
                       for name, e in sorted(sets.items()))
    example = next((f"{folder}/{name}/{split}-*.tar" for name, e in sorted(sets.items())
                    for split in sorted(e.get("splits", {})) if "train" in split.split("_")),
                   f"{folder}/<split-set>/<split>-*.tar")
    return (f"{folder} is a dataset folder; its shards are in its split-set folders: "
            f"{listed or 'none listed'}. Pass one split's shards, e.g. '{example}'")


def count_samples(urls: Sequence[str]) -> int | None:
    """Samples in the shards: from their dataset's manifest when it lists them all, else from the
    tar headers (distinct keys); None for remote URLs. An unreadable shard is a ValueError that
    names it."""
    from .resolve import manifest_count

    urls = [str(u) for u in urls]
    known = manifest_count(urls)  # the dataset's manifest vouches for its shards' counts
    if known is not None:
        return known
    if any(is_remote(u) for u in urls):
        return None
    total = 0
    for url in urls:
        try:
            with tarfile.open(url, mode="r:") as tar:
                total += len({name.rsplit("/", 1)[-1].partition(".")[0] for name in tar.getnames()})
        except (OSError, tarfile.TarError) as exc:
            raise ValueError(f"cannot read shard {url}: {exc}") from None
    return total


class _WorkerSeed:
    """The seed of one (rank, DataLoader worker) stream, called inside the worker. The rank is
    fixed when the pipeline is built (in the main process, where torch.distributed is set up)."""

    def __init__(self, rank: int):
        self.rank = rank

    def __call__(self) -> int:
        from torch.utils.data import get_worker_info

        from ..runtime.seeding import derive_seed

        info = get_worker_info()
        return derive_seed("shard-stream", self.rank, info.id if info is not None else 0)


class _SampleShuffle:
    """The sample shuffle buffer, seeded per rank and worker when iteration starts (inside the
    worker): with one seed everywhere, two streams that draw the same shards would emit the same
    samples in the same order, i.e. duplicates within a global batch under DDP."""

    def __init__(self, bufsize: int, initial: int, seed: int, worker_seed: _WorkerSeed):
        self.bufsize, self.initial, self.seed = bufsize, initial, seed
        self.worker_seed = worker_seed

    def __call__(self, src):
        import webdataset as wds

        from ..runtime.seeding import derive_seed

        rng = random.Random(derive_seed("sample-shuffle", self.seed, self.worker_seed()))
        return wds.shuffle(self.bufsize, self.initial, rng=rng)(src)


def open_ahead(shards: Iterable[dict], open_url: Callable | None = None) -> Iterator[dict]:
    """webdataset's ``url_opener``, one shard ahead: shard k+1 is opened before shard k is handed
    on, so that while shard k is read the next one's request is already under way (over HTTP or
    an object store its time to first byte passes meanwhile; a local file is only opened early).
    An opening error is raised in its shard's turn, naming the URL; the shard opened ahead is
    closed when the consumer stops early."""
    if open_url is None:
        from webdataset.gopen import gopen as open_url

    def opened(shard: dict):
        try:
            return dict(shard, stream=open_url(shard["url"])), None
        except Exception as error:  # raised again in this shard's turn, below
            return shard, error

    pending = None
    try:
        for shard in shards:
            current, pending = pending, opened(shard)
            if current is not None:
                yield _handed_on(*current)
        if pending is not None:
            current, pending = pending, None
            yield _handed_on(*current)
    finally:
        if pending is not None and "stream" in pending[0]:
            with contextlib.suppress(OSError):  # a failed download says so when it is read
                pending[0]["stream"].close()


def _handed_on(shard: dict, error: Exception | None) -> dict:
    if error is not None:
        from .generation import instead

        replaced = instead(shard["url"], error)  # gone because the folder was converted again?
        if replaced is not error:
            raise replaced from None
        error.args = (*error.args, shard["url"])
        raise error
    return shard


def shard_pipeline(
    urls: str | Iterable[str],
    *,
    map_fn: Callable[[dict], object] | None = None,
    fields: Sequence[str] | None = None,
    resampled: bool = False,
    shuffle_buffer: int = 0,
    seed: int = 0,
    batch_size: int | None = None,
    collate_fn: Callable | None = None,
    epoch_samples: int | None = None,
    split_by_node: bool = True,
    rank: int | None = None,
) -> wds.DataPipeline:
    """The standard pipeline over ``urls``.

    - ``resampled``: draw shards with replacement forever (training); each rank and worker gets its
      own deterministic seed. Otherwise shards are read once, shuffled when ``shuffle_buffer`` > 0,
      then split by node and by worker (evaluation, feature extraction).
    - ``epoch_samples``: samples per epoch *per rank* (with batching: rounded down to whole
      batches), the same on every rank.
    - ``fields``: decode only these fields; ``map_fn`` runs on each decoded sample.
    - ``rank``: this process's DDP rank, for the per-stream seeds (default: from
      torch.distributed, else ``RANK``).
    """
    import webdataset as wds  # here, not at the top: it imports torch (~0.9 GB peak RSS), which

    # the converters (and their worker processes) never need
    from ..runtime.distributed import rank_and_world

    urls = expand_urls(urls)
    worker_seed = _WorkerSeed(rank if rank is not None else rank_and_world()[0])
    if resampled:
        stages = [wds.ResampledShards(urls, seed=seed, worker_seed=worker_seed, deterministic=True)]
    else:
        stages = [wds.SimpleShardList(urls)]
        if shuffle_buffer:
            stages.append(wds.shuffle(len(urls), initial=len(urls), seed=seed))
        if split_by_node:
            stages.append(wds.split_by_node)
        stages.append(wds.split_by_worker)
    from .intact import StreamSamples, listed_shards

    # = wds.tarfile_to_samples(), opening ahead, checked against the manifest (``intact``)
    stages += [wds.pipelinefilter(open_ahead)(), StreamSamples(listed_shards(urls))]
    if shuffle_buffer:
        stages.append(_SampleShuffle(shuffle_buffer, min(shuffle_buffer, 100), seed, worker_seed))
    # no lambdas in a pipeline: DataLoader workers started by spawn (macOS) get it pickled
    stages.append(wds.map(functools.partial(decode_sample, fields=fields)))
    if map_fn is not None:
        stages.append(wds.map(map_fn))
    if batch_size is not None:
        stages.append(wds.batched(batch_size, collation_fn=collate_fn, partial=not resampled))
    pipeline = wds.DataPipeline(*stages)
    if epoch_samples is not None:
        if batch_size is not None:
            pipeline = pipeline.with_epoch(nbatches=max(epoch_samples // batch_size, 1))
        else:
            pipeline = pipeline.with_epoch(nsamples=epoch_samples)
    return pipeline


def read_split(dataset_dir: Path, split_set: str, split: str, fields: Sequence[str] | None = None):
    """Iterate one split of a converted dataset in manifest order, decoded (no shuffling); its
    ``len()`` is the manifest's count. For PyTorch training or evaluation (tensors, integer
    labels, DDP) use ``mvitac.data.load_split``."""
    from .resolve import resolve_split

    resolved = resolve_split(dataset_dir, split_set, split)
    return shard_pipeline(resolved.urls, fields=fields, split_by_node=False).with_length(
        resolved.count, silent=True)
