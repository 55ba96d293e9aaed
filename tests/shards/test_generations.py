"""Published files never change: a reader that started before a re-conversion (a real
``mvitac-convert`` process) reads exactly the generation it started with, or stops with one line
saying the dataset was converted again; never a mix, never a key twice or one missing."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from mvitac.data import load_split
from mvitac.errors import DatasetReconvertedError
from mvitac.shards import read_split

CONVERT = Path(sys.executable).parent / "mvitac-convert"
SPLIT = ("official", "material_train")


@pytest.fixture(scope="module")
def raw(tmp_path_factory):
    from mvitac.synthetic.tag import generate_tag

    return generate_tag(tmp_path_factory.mktemp("raw"), seed=2, videos=2, frames=60, width=64,
                        height=48)


def reconvert(raw, out, *options) -> None:
    """A whole re-conversion in another process, to its end."""
    result = subprocess.run([str(CONVERT), "tag", str(raw[0]), str(out), "--splits", str(raw[1]),
                             "--shard-max-count", "3", "--no-progress", *options],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr


def listed_keys(out) -> set[str]:
    manifest = json.loads((out / "tag" / "manifest.json").read_text())
    info = manifest["split_sets"][SPLIT[0]]["splits"][SPLIT[1]]
    return {key for shard in info["shards"] for key in shard_keys(out, shard["name"])}


def shard_keys(out, name) -> list[str]:
    import tarfile

    with tarfile.open(out / "tag" / SPLIT[0] / name) as tar:
        return sorted({m.name.partition(".")[0] for m in tar})


def read_through(readers, raw, out, *options):
    """Read ``readers()`` to its end, re-converting ``out`` after its second sample: the keys
    read, and the error that stopped it (None if none)."""
    keys, error = [], None
    try:
        for i, key in enumerate(readers()):
            keys.append(key)
            if i == 1:
                reconvert(raw, out, *options)
    except DatasetReconvertedError as e:
        error = str(e)
    return keys, error


@pytest.fixture
def out(tmp_path, raw):
    reconvert(raw, tmp_path)
    return tmp_path


def streams(out):
    return {
        "load_split": lambda: (s["key"] for s in load_split(out / "tag", *SPLIT,
                                                             modalities=("vision",))),
        "read_split": lambda: (s["__key__"] for s in read_split(out / "tag", *SPLIT)),
    }


@pytest.mark.parametrize("reader", ["load_split", "read_split"])
def test_a_reader_stops_in_one_line_when_its_generation_goes(raw, out, reader):
    first = listed_keys(out)
    keys, error = read_through(streams(out)[reader], raw, out, "--seed", "1", "--resize", "32")
    assert error is not None, f"read {len(keys)} of {len(first)} keys and no error"
    assert "\n" not in error and f"{out / 'tag'} was converted again while this read it" in error
    assert len(keys) == len(set(keys)) and set(keys) <= first  # no repeat, nothing of the new
    assert len(keys) < len(first)


@pytest.mark.parametrize("reader", ["load_split", "read_split"])
def test_a_byte_identical_reconversion_does_not_disturb_a_reader(raw, out, reader):
    first = listed_keys(out)
    keys, error = read_through(streams(out)[reader], raw, out)  # same inputs, same options
    assert error is None and len(keys) == len(set(keys)) and set(keys) == first


def test_map_style_access_stops_in_one_line_too(raw, out):
    dataset = load_split(out / "tag", *SPLIT, modalities=("vision",), access="map")
    assert dataset[0]["key"] and dataset[len(dataset) - 1]["key"]
    reconvert(raw, out, "--seed", "1")
    for index in (0, len(dataset) - 1):  # each access opens its shard: gone, whichever it is
        with pytest.raises(DatasetReconvertedError, match="converted again while this read it"):
            dataset[index]
