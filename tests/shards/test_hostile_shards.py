"""Hostile copies of a dataset, their manifests made to match (sizes, counts, sha256): every reader
refuses them alike, in one line, before they cost memory. ``validate`` and ``load_split`` are run
on the worst in child processes under a memory limit, their peak RSS measured: a regression fails
there instead of swapping (the PNG bomb took validate to 2.4 GB and load_split to 7.5 GB; the
compressed 1 GiB json member, load_split to 2.6 GB)."""

from __future__ import annotations

import io
import subprocess
import sys
import tarfile
import textwrap

import cv2
import numpy as np
import pytest

from mvitac.data import load_split
from mvitac.errors import ShardError
from mvitac.shards.validate import validate_dataset
from shard_helpers import (
    build,
    jpeg_bomb,
    manifest_paths,
    match_manifest,
    png_bomb,
    read_tar,
    rewrite_shard,
)

GIB = 1 << 30


def _first(members, field: str, data: bytes):
    """The first ``field`` member replaced by ``data``."""
    name = next(n for n, _ in members if n.endswith("." + field))
    return [(n, data if n == name else d) for n, d in members]


class _Stream(io.RawIOBase):
    """``size`` bytes, streamed (never held in memory)."""

    def __init__(self, size: int):
        self.left = size

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        n = min(len(buffer), self.left)
        buffer[:n], self.left = b"a" * n, self.left - n
        return n


def gzip_with_a_big_json(folder, shard, size: int = GIB) -> None:
    """The shard as a gzip-compressed tar whose first json member is ``size`` bytes."""
    with tarfile.open(shard) as tar:
        members = [(m, tar.extractfile(m).read()) for m in tar]
    with tarfile.open(shard, "w:gz", compresslevel=1, format=tarfile.USTAR_FORMAT) as out:
        for i, (member, data) in enumerate(members):
            if i == 0:
                member.size = size
                out.addfile(member, io.BufferedReader(_Stream(size), 1 << 20))
            else:
                out.addfile(member, io.BytesIO(data))
    match_manifest(folder, shard)


def with_pax_header(members):
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w", format=tarfile.PAX_FORMAT) as tar:
        for name, data in members:
            info = tarfile.TarInfo(name)
            info.size, info.pax_headers = len(data), {"comment": "x" * 100}
            tar.addfile(info, io.BytesIO(data))
    return buffer.getvalue()


HOSTILE = {  # a change to the test split's shard, and what every reader says about it
    "png bomb as vision.jpg": (lambda m: _first(m, "vision.jpg", png_bomb()),
                               "20000×20000 pixels is larger than 100,000,000"),
    "jpeg bomb": (lambda m: _first(m, "vision.jpg", jpeg_bomb()), "60000×60000 pixels"),
    "tiff as vision.jpg": (lambda m: _first(m, "vision.jpg", cv2.imencode(
        ".tiff", np.zeros((8, 8, 3), np.uint8))[1].tobytes()), "neither JPEG nor PNG"),
    "webp as tactile.jpg": (lambda m: _first(m, "tactile.jpg", cv2.imencode(
        ".webp", np.zeros((8, 8, 3), np.uint8))[1].tobytes()), "neither JPEG nor PNG"),
    "a 2 MiB json": (lambda m: _first(m, "json", b" " * (2 << 20)), "over the 1,048,576-byte cap"),
    "a 65 MiB image": (lambda m: _first(m, "vision.jpg", bytes(65 << 20)),
                       "over the 67,108,864-byte cap"),
}


@pytest.fixture
def dataset(tmp_path):
    build(tmp_path / "tag", max_count=1000)  # one shard per split, as a demo-sized conversion
    return tmp_path / "tag"


def refusals(folder) -> tuple[list[str], str]:
    """(validate's problems, load_split's error) for the test split."""
    problems = [str(p) for p in validate_dataset(folder, progress=False)]
    with pytest.raises(ShardError) as error:
        list(load_split(folder, "by_video", "test"))
    return problems, str(error.value)


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_validate_and_the_readers_refuse_a_hostile_shard_alike(dataset, case):
    change, expected = HOSTILE[case]
    shard = manifest_paths(dataset, "by_video", "test")[0]
    rewrite_shard(dataset, shard, change)
    problems, error = refusals(dataset)
    assert len(problems) == 1 and expected in problems[0] and str(shard) in problems[0]
    assert expected in error and "\n" not in error and "\n" not in problems[0]


def test_a_compressed_tar_and_an_extended_header_are_refused(dataset):
    shard = manifest_paths(dataset, "by_video", "test")[0]
    gzip_with_a_big_json(dataset, shard, size=1 << 20)
    problems, error = refusals(dataset)
    assert len(problems) == 1 and "gzip-compressed tar" in problems[0] and "gzip-compressed" in error
    rewrite_shard(dataset, shard, lambda m: m)  # plain again
    shard.write_bytes(with_pax_header(read_tar(shard)))
    match_manifest(dataset, shard)
    problems, error = refusals(dataset)
    assert "is not a regular file" in problems[0] and "is not a regular file" in error


CHILD = textwrap.dedent("""
    import resource, sys
    limit = int(sys.argv[1])
    resource.setrlimit(resource.RLIMIT_AS if sys.argv[2] == "validate" else resource.RLIMIT_DATA,
                       (limit, limit))
    for folder in sys.argv[3:]:
        if sys.argv[2] == "validate":
            from mvitac.shards.validate import validate_dataset
            print(folder, [str(p) for p in validate_dataset(folder, progress=False)])
        else:
            from mvitac.data import load_split
            try:
                for sample in load_split(folder, "by_video", "test"):
                    pass
                print(folder, "read all")
            except Exception as error:
                print(folder, [f"{type(error).__name__}: {error}"])
""")
# the child's peak, measured from outside: a wrapper that waits for it
WRAPPER = ("import resource, subprocess, sys; done = subprocess.run(sys.argv[1:]); "
           "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss // 1024, done.returncode)")


def peak_mb(reader: str, limit: int, folders) -> tuple[int, str]:
    done = subprocess.run([sys.executable, "-c", WRAPPER, sys.executable, "-c", CHILD, str(limit),
                           reader, *map(str, folders)], capture_output=True, text=True, timeout=300)
    *lines, last = done.stdout.strip().splitlines()
    peak, returncode = map(int, last.split())
    assert returncode == 0, done.stderr[-2000:]
    return peak, "\n".join(lines)


def test_bombs_and_big_members_are_refused_within_a_few_hundred_mb(tmp_path):
    """validate under a 1.5 GB address-space limit (it imports no torch); load_split under a
    2 GiB data limit (torch alone maps ~1 GB): both refuse every case, well below either."""
    folders = []
    for case in ("png bomb as vision.jpg", "jpeg bomb", "gzip, a 1 GiB json"):
        folder = tmp_path / case.replace(" ", "_").replace(",", "") / "tag"
        build(folder, max_count=1000)
        shard = manifest_paths(folder, "by_video", "test")[0]
        if case.startswith("gzip"):
            gzip_with_a_big_json(folder, shard)
        else:
            rewrite_shard(folder, shard, HOSTILE[case][0])
        folders.append(folder)
    validate_peak, validated = peak_mb("validate", 1500 << 20, folders)
    read_peak, read = peak_mb("load_split", 2 * GIB, folders)
    for folder, expected in zip(folders, ("20000×20000", "60000×60000", "gzip-compressed")):
        assert expected in next(line for line in validated.splitlines() if line.startswith(str(folder)))
        assert expected in next(line for line in read.splitlines() if line.startswith(str(folder)))
    print(f"peak RSS: validate {validate_peak} MB, load_split {read_peak} MB")
    assert validate_peak < 300 and read_peak < 1200  # torch's own import is ~750 MB of it
