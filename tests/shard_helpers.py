"""The tests' one way to make, read and tamper with shards and manifests.

Factories: tiny hand-made datasets (``build``, ``pack_dataset``: the shard library's own writer,
no converter), loose tars (``write_tars``, ``write_tar``) and small converted datasets of both
kinds from synthetic raw data (``convert_tag``, ``convert_calandra``: the real converters).

Readers, independent of mvitac's: one tar reader (``read_tar``, plain ``tarfile``) and one
manifest reader (``manifest_json``, plain ``json``), and what is built on them. ``rewrite_shard``
changes a listed shard and makes its manifest entry match (size, sha256, count), so that only
the change is wrong: the way to build a hostile copy of a dataset.
"""

from __future__ import annotations

import hashlib
import io
import json
import struct
import tarfile
import zlib
from pathlib import Path
from typing import Callable, Sequence

import cv2
import numpy as np
from click.testing import CliRunner

from mvitac.shards import (
    FragmentStore,
    TarWriter,
    add_split,
    make_sample,
    new_manifest,
    pack_split,
    schema,
    write_card,
    write_manifest,
)
from mvitac.shards.croissant import CROISSANT, write_croissant
from mvitac.shards.manifest import read_manifest
from mvitac.shards.model import Manifest
from mvitac.shards.tario import Sample

# --- readers (plain tarfile and json) ----------------------------------------------------------


def shard_file(directory, stem: str) -> Path:
    """The one shard at place ``stem`` (``train-000000``) in ``directory``: format 2 names carry
    the shard's digest after it (``train-000000-<sha256[:12]>.tar``)."""
    found = [p for p in sorted(Path(directory).glob(f"{stem}-*.tar"))
             if schema.stem_of(p.name) == stem]
    assert len(found) == 1, (stem, found)
    return found[0]


def read_tar(path) -> list[tuple[str, bytes]]:
    """Every member of a tar, in order: (name, bytes)."""
    with tarfile.open(path) as tar:
        return [(m.name, tar.extractfile(m).read()) for m in tar]


def tar_fields(paths) -> dict[str, dict[str, bytes]]:
    """``{key: {field: bytes}}`` of every sample in ``paths`` (a key twice is an error)."""
    out: dict[str, dict[str, bytes]] = {}
    for path in paths:
        keys = set()
        for name, data in read_tar(path):
            key, _, field = name.partition(".")
            assert key in keys or key not in out, f"duplicate key {key}"
            keys.add(key)
            out.setdefault(key, {})[field] = data
    return out


def tar_samples(paths) -> dict[str, dict]:
    """key -> json of every sample in ``paths``."""
    return {key: json.loads(fields["json"]) for key, fields in tar_fields(paths).items()}


def manifest_json(folder) -> dict:
    """A dataset folder's manifest.json, as plain json."""
    return json.loads((Path(folder) / "manifest.json").read_text())


def split_info(folder, split_set: str, split: str) -> dict:
    return manifest_json(folder)["split_sets"][split_set]["splits"][split]


def manifest_paths(folder, split_set: str, split: str) -> list[Path]:
    """The shard paths of a split, from manifest.json."""
    return [Path(folder) / split_set / s["name"] for s in split_info(folder, split_set, split)["shards"]]


def count_of(folder, split_set: str, split: str) -> int:
    return split_info(folder, split_set, split)["count"]


def shard_hashes(folder) -> dict[str, str]:
    """``{"<split set>/<shard>": sha256}`` of every shard the manifest lists."""
    return {f"{s}/{sh['name']}": sh["sha256"] for s, e in manifest_json(folder)["split_sets"].items()
            for i in e["splits"].values() for sh in i["shards"]}


# --- writing and tampering -----------------------------------------------------------------------


def write_tar(path, members: Sequence[tuple[str, bytes]], mode: str = "w") -> Path:
    """A ustar tar of raw members (any names, repeats included); ``mode`` "w:gz" compresses it."""
    with tarfile.open(path, mode, format=tarfile.USTAR_FORMAT) as tar:
        for name, data in members:
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    return Path(path)


def match_manifest(folder, shard: Path, **values) -> None:
    """Give the manifest entry of ``shard`` its file's size and sha256, plus ``values`` (a count:
    its split's count follows)."""
    manifest = manifest_json(folder)
    for info in manifest["split_sets"][shard.parent.name]["splits"].values():
        for entry in info["shards"]:
            if entry["name"] == shard.name:
                entry.update({"bytes": shard.stat().st_size,
                              "sha256": hashlib.sha256(shard.read_bytes()).hexdigest(), **values})
                info["count"] = sum(s["count"] for s in info["shards"])
    (Path(folder) / "manifest.json").write_text(json.dumps(manifest, indent=2, sort_keys=True))
    if (Path(folder) / CROISSANT).is_file():  # derived from the manifest: the new sha256 too
        write_croissant(Path(folder), read_manifest(Path(folder)))


def rewrite_shard(folder, shard: Path, change: Callable[[list], list], mode: str = "w") -> Path:
    """Rewrite a listed shard through ``change(members) -> members`` and make the manifest match."""
    write_tar(shard, change(read_tar(shard)), mode)
    match_manifest(folder, shard)
    return shard


def png_bomb(width: int = 20000, height: int = 20000) -> bytes:
    """A 1-bit grey PNG of ``width``×``height`` zero pixels: ~50 KB that decode to 1.2 GB RGB."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    packer, row = zlib.compressobj(9), bytes(1 + (width + 7) // 8)  # filter byte + packed bits
    idat = b"".join(packer.compress(row) for _ in range(height)) + packer.flush()
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 1, 0, 0, 0, 0))
            + chunk(b"IDAT", idat) + chunk(b"IEND", b""))


def jpeg_bomb() -> bytes:
    """A small JPEG whose header claims 60000×60000 pixels (10 GiB decoded)."""
    data = bytearray(jpeg(np.zeros((8, 8, 3), np.uint8)))
    sof = data.index(b"\xff\xc0")
    data[sof + 5:sof + 9] = (60000).to_bytes(2, "big") * 2
    return bytes(data)


# --- factories -------------------------------------------------------------------------------------


def jpeg(rgb_or_value, size: int = 16, quality: int = 95) -> bytes:
    """JPEG bytes of an RGB array (as a converter stores an image: OpenCV, BGR inside), or of a
    ``size``² ramp offset by an int ``value``."""
    if isinstance(rgb_or_value, int):
        ramp = (np.arange(size)[:, None] * 8 + rgb_or_value) % 256
        rgb_or_value = np.repeat(ramp[:, :, None], size, axis=1).repeat(3, axis=2)
    ok, data = cv2.imencode(".jpg", cv2.cvtColor(np.asarray(rgb_or_value, np.uint8), cv2.COLOR_RGB2BGR),
                            [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    return data.tobytes()


def write_tars(directory: Path, split: str, chunks: Sequence[Sequence[Sample]]) -> list[Path]:
    """One tar per chunk of samples (the shard library's writer, no manifest):
    ``directory/<split>-000000.tar``, ``-000001``, ..."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for index, chunk in enumerate(chunks):
        path = directory / schema.shard_name(split, index)
        with TarWriter(path) as writer:
            for sample in chunk:
                writer.write(sample)
        paths.append(path)
    return paths


def video_samples(video: str, frames: int, material: int):
    """Samples of one fake TAG video: vision + tactile JPEGs and a json with labels."""
    for f in range(frames):
        yield make_sample(
            schema.tag_key(video, f),
            {schema.VISION: jpeg(f), schema.TACTILE: jpeg(f + 100)},
            {"dataset": "tag", "episode": video, "video_id": video, "frame": f,
             "material": material, "hard_soft": int(material in schema.TAG_SOFT_MATERIALS)},
        )


def convert_video(payload, skips, tick):
    """Engine convert function: payload = (video id, frames, material, bad_frames)."""
    video, frames, material, bad = payload
    for sample in video_samples(video, frames, material):
        frame = int(sample.key.rsplit("-", 1)[1])
        if frame in bad:
            skips.add("frame past end of video", f"{video}/{frame:010d}.jpg")
        else:
            yield sample
        tick(1)


VIDEOS = {"20220101_000000": 0, "20220102_000000": 7, "20220103_000000": 3}


def pack_dataset(dataset_dir, samples_by_video: dict, splits: dict, *, labels: dict, seed=0,
                 max_count=4, disjoint=None, card=False) -> dict:
    """The one tiny-dataset factory: stage each video's samples, pack the ``by_video`` splits
    ``{split: [video, ...]}``, write the manifest (and the dataset card)."""
    store = FragmentStore(dataset_dir)
    for video, samples in samples_by_video.items():
        store.write(video, samples)
    manifest = new_manifest("tag", options={}, sources=[], fields=["json", "tactile.jpg", "vision.jpg"],
                            labels=labels)
    for split, videos in splits.items():
        sel = [(v, k) for v in videos for k in store.keys(v)]
        shards = pack_split(store, sel, dataset_dir / "by_video", split, seed=seed,
                            max_count=max_count, max_bytes=1 << 30)
        add_split(manifest, "by_video", split, shards, list(videos), disjoint=disjoint)
    if card:
        write_card(dataset_dir, Manifest.from_json(manifest, dataset_dir))
    write_manifest(dataset_dir, manifest)
    return manifest


def build(dataset_dir, order=VIDEOS, max_count=4, seed=0, train=("20220101_000000", "20220102_000000")):
    """Three fake videos (staged in ``order``), a train/test split, a manifest."""
    return pack_dataset(dataset_dir, {v: video_samples(v, 6, VIDEOS[v]) for v in order},
                        {"train": train, "test": [v for v in VIDEOS if v not in train]},
                        labels={"hard_soft": list(schema.HARD_SOFT_NAMES)}, seed=seed,
                        max_count=max_count, disjoint=[["train", "test"]])


TAG_SMALL = dict(videos=6, frames=60, width=32, height=24, materials=(0, 1, 7, 8))


def convert_tag(root: Path, *args: str) -> Path:
    """``mvitac-convert tag`` of a small synthetic TAG into ``root/out`` (7 samples a shard)."""
    from mvitac.cli.convert_tag import tag_command
    from mvitac.synthetic.tag import generate_tag

    raw, splits = generate_tag(root / "raw_tag", seed=3, **TAG_SMALL)
    result = CliRunner().invoke(tag_command, [str(raw), str(root / "out"), "--splits", str(splits),
                                              *(args or ["--shard-max-count", "7"])])
    assert result.exit_code == 0, result.output
    return root / "out" / "tag"


def convert_calandra(root: Path, *args: str) -> Path:
    """``mvitac-convert calandra`` of 2 synthetic files into ``root/out`` (5 samples a shard)."""
    from mvitac.cli.convert_calandra import calandra_command
    from mvitac.synthetic.calandra import generate_calandra

    generate_calandra(root / "raw_calandra", files=2, grasps_per_file=12, seed=4)
    result = CliRunner().invoke(calandra_command, [str(root / "raw_calandra"), str(root / "out"),
                                                   "--split", "mvitac-40", "--resize", "32",
                                                   *(args or ["--shard-max-count", "5"])])
    assert result.exit_code == 0, result.output
    return root / "out" / "calandra"
