"""``croissant.json``: Croissant 1.1 metadata written by every conversion and by ``mvitac index``,
validated by ``mlcroissant validate`` and read back through mlcroissant (in a subprocess, with
its own cache folder: mlcroissant keys its cache of extracted tars on the contentUrl, which is
relative and so the same for two dataset folders)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from mvitac.cli.main import main as mvitac
from mvitac.shards.croissant import build_croissant
from mvitac.shards.manifest import read_manifest
from shard_helpers import convert_calandra, convert_tag, manifest_paths, tar_samples

MLCROISSANT = Path(sys.executable).parent / "mlcroissant"

READ_BACK = """
import json, sys
import mlcroissant as mlc
dataset = mlc.Dataset(sys.argv[1])
records = [{k.rsplit("/", 1)[-1]: (v.decode() if isinstance(v, bytes) else v.size)
            for k, v in r.items()} for r in dataset.records(sys.argv[2])]
print(json.dumps(records))
"""


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    root = tmp_path_factory.mktemp("croissant")
    convert_tag(root), convert_calandra(root)
    return root / "out"


def run_mlcroissant(args, cache: Path) -> subprocess.CompletedProcess:
    return subprocess.run(args, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "CROISSANT_CACHE": str(cache)})


@pytest.mark.parametrize("dataset, licence, cite", [
    ("tag", "https://creativecommons.org/licenses/by/4.0/", "yang2022touch"),
    ("calandra", "https://creativecommons.org/licenses/by-nc-nd/4.0/", "calandra2017feeling")])
def test_conversion_writes_croissant_that_mlcroissant_validates(out, tmp_path, dataset, licence,
                                                                cite):
    path = out / dataset / "croissant.json"
    result = run_mlcroissant([str(MLCROISSANT), "validate", "--jsonld", str(path)], tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "error(s)" not in result.stderr  # only the datePublished recommendation is left
    doc = json.loads(path.read_text())
    manifest = json.loads((out / dataset / "manifest.json").read_text())
    assert doc["conformsTo"] == "http://mlcommons.org/croissant/1.1"
    assert doc["license"] == licence and cite in doc["citeAs"]
    files = {d["@id"]: d for d in doc["distribution"] if d["@type"] == "cr:FileObject"}
    shards = {f"{s}/{sh['name']}": sh for s, e in manifest["split_sets"].items()
              for info in e["splits"].values() for sh in info["shards"]}
    assert set(files) == set(shards)
    for name, shard in shards.items():
        assert files[name]["contentUrl"] == name  # relative: the folder can move
        assert files[name]["sha256"] == shard["sha256"]
        assert files[name]["contentSize"] == f"{shard['bytes']} B"
    record_sets = {r["@id"]: r for r in doc["recordSet"]}
    for split_set, entry in manifest["split_sets"].items():
        for split in entry["splits"]:
            fields = record_sets[f"{split_set}/{split}/labels"]["field"]
            labels = {f["@id"].rsplit("/", 1)[-1] for f in fields}
            assert labels == {"key", "episode", *manifest["labels"]}
    assert doc == build_croissant(read_manifest(out / dataset))


@pytest.mark.parametrize("dataset, split_set, split", [("tag", "by_video", "test"),
                                                       ("calandra", "mvitac-40", "test_during")])
def test_records_read_back_through_mlcroissant_are_the_shards_samples(out, tmp_path, dataset,
                                                                      split_set, split):
    result = run_mlcroissant([sys.executable, "-c", READ_BACK, str(out / dataset / "croissant.json"),
                              f"{split_set}/{split}"], tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    records = json.loads(result.stdout.splitlines()[-1])
    expected = tar_samples(manifest_paths(out / dataset, split_set, split))
    assert sorted(r["key"] for r in records) == sorted(expected)
    for record in records:
        assert json.loads(record["json"]) == expected[record["key"]]
        images = {k: v for k, v in record.items() if k not in ("key", "json")}
        assert set(images) == ({"vision", "tactile"} if dataset == "tag"
                               else {"vision", "tactile_left", "tactile_right"})
        assert all(size[0] > 0 for size in images.values())


def test_mlcroissant_refuses_a_changed_shard(out, tmp_path):
    folder = tmp_path / "tag"
    subprocess.run(["cp", "-r", str(out / "tag"), str(folder)], check=True)
    shard = manifest_paths(folder, "by_video", "test")[0]
    data = bytearray(shard.read_bytes())
    data[600] ^= 1  # inside the first member's bytes: the tar still reads
    shard.write_bytes(bytes(data))
    result = run_mlcroissant([sys.executable, "-c", READ_BACK, str(folder / "croissant.json"),
                              "by_video/test"], tmp_path / "cache")
    assert result.returncode != 0 and "Hash of downloaded file" in result.stderr


def test_index_writes_croissant_and_validate_spots_a_stale_one(out, tmp_path):
    folder = tmp_path / "tag"
    subprocess.run(["cp", "-r", str(out / "tag"), str(folder)], check=True)
    original = (folder / "croissant.json").read_text()
    (folder / "croissant.json").unlink()  # as a folder converted by an older mvitac
    result = CliRunner().invoke(mvitac, ["index", str(folder)])
    assert result.exit_code == 0 and "croissant.json" in result.output
    assert (folder / "croissant.json").read_text() == original
    (folder / "croissant.json").write_text(original.replace('"Touch and Go', '"Changed', 1))
    result = CliRunner().invoke(mvitac, ["validate", "--no-progress", str(folder)])
    assert result.exit_code == 1 and "croissant.json differs from the manifest" in result.output
    (folder / "croissant.json").write_text(original[: len(original) // 2])  # cut: not json
    result = CliRunner().invoke(mvitac, ["validate", "--no-progress", str(folder)])
    assert result.exit_code == 1 and "croissant.json differs from the manifest" in result.output
