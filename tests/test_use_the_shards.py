"""Every snippet of docs/use-the-shards.md runs on both datasets converted from synthetic raw
data, in the demo's shard layout (one shard per split: fewer shards than DataLoader workers) and
in many small shards, with ``num_workers`` 0 and 2, and prints what the manifest says it should."""

from __future__ import annotations

import os

os.environ["HF_DATASETS_OFFLINE"] = "1"  # before datasets is imported anywhere
os.environ["HF_HUB_OFFLINE"] = "1"

import json
import re
import subprocess
import sys
from contextlib import redirect_stdout
from io import StringIO
from pathlib import Path

import pytest

from shard_helpers import convert_calandra, convert_tag, count_of, manifest_paths, tar_samples

DOC = Path(__file__).resolve().parents[1] / "docs" / "use-the-shards.md"
WITHOUT_MVITAC = ("use-webdataset", "use-hf", "use-wids", "use-croissant")


def snippets() -> dict[str, tuple[str, str]]:
    blocks = re.findall(r"```(python|bash)\n# (use-[a-z-]+)\n(.*?)```", DOC.read_text(), flags=re.S)
    return {name: (lang, code) for lang, name, code in blocks}


@pytest.fixture(scope="module", params=["demo", "small"])
def out(request, tmp_path_factory):
    root = tmp_path_factory.mktemp(f"use-{request.param}")
    max_count = "1000" if request.param == "demo" else "7"  # 1000: the converters' default
    convert_tag(root, "--shard-max-count", max_count)
    convert_calandra(root, "--shard-max-count", max_count)
    return root / "out"


def count(out, dataset, split_set, split):
    return count_of(out / dataset, split_set, split)


def run_python(name, out, tmp_path, monkeypatch, workers: int = 2) -> list[str]:
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    monkeypatch.setenv("HF_DATASETS_CACHE", str(tmp_path / "hf" / "datasets"))
    import datasets.config

    monkeypatch.setattr(datasets.config, "HF_DATASETS_CACHE", tmp_path / "hf" / "datasets")
    lang, code = snippets()[name]
    assert lang == "python"
    code = code.replace("num_workers=2", f"num_workers={workers}")
    before = set(sys.modules)
    buffer = StringIO()
    with redirect_stdout(buffer):
        exec(compile(code, f"{DOC}:{name}", "exec"), {"OUT": out, "WIDS_CACHE": tmp_path / "wids"})
    if name in WITHOUT_MVITAC:
        assert not re.search(r"^\s*(import|from) mvitac", code, flags=re.M)
        assert not any(m.startswith("mvitac") for m in set(sys.modules) - before)
    return buffer.getvalue().splitlines()


def test_the_page_has_every_way(out):
    assert set(snippets()) == {"use-pytorch", "use-pytorch-map", "use-webdataset", "use-hf",
                               "use-wids", "use-croissant", "use-tar"}


@pytest.mark.parametrize("workers", [0, 2])
def test_pytorch(out, tmp_path, monkeypatch, workers):
    lines = run_python("use-pytorch", out, tmp_path, monkeypatch, workers)
    metas = tar_samples(manifest_paths(out / "tag", "by_video", "train"))
    null = sum(m["rough_smooth"] is None for m in metas.values())
    assert lines[0] == f"samples {len(metas) - null} dropped {{'rough_smooth is null': {null}}}"
    assert lines[1] == "batch ['key', 'label', 'vision', 'tactile'] (3, 24, 32)"
    assert lines[2] == f"grasp {count(out, 'calandra', 'mvitac-40', 'test_during')} 6"


@pytest.mark.parametrize("workers", [0, 2])
def test_pytorch_map(out, tmp_path, monkeypatch, workers):
    lines = run_python("use-pytorch-map", out, tmp_path, monkeypatch, workers)
    assert lines[0] == f"map {count(out, 'tag', 'by_video', 'test')} True"
    labels = json.loads(lines[1].removeprefix("labels "))
    assert len(labels) == 4 and set(labels) <= {0, 1, 7, 8}


def test_webdataset(out, tmp_path, monkeypatch):
    n = count(out, "tag", "by_video", "train")
    assert run_python("use-webdataset", out, tmp_path, monkeypatch) == [f"webdataset {n} manifest {n}"]


def test_hugging_face(out, tmp_path, monkeypatch):
    lines = run_python("use-hf", out, tmp_path, monkeypatch)
    train, test = (count(out, "tag", "by_video", s) for s in ("train", "test"))
    assert lines[0] == f"hf {train} {test} ['dataset', 'episode', 'frame'] (32, 24)"
    during = {s: count(out, "calandra", "mvitac-40", f"{s}_during") for s in ("train", "test")}
    assert lines[1] == f"hf-grasp {during}"


def test_wids(out, tmp_path, monkeypatch):
    lines = run_python("use-wids", out, tmp_path, monkeypatch)
    assert lines == [f"wids {count(out, 'tag', 'by_video', 'train')} True "
                     "['.json', '.tactile.jpg', '.vision.jpg']"]


def test_tar(out, tmp_path):
    lang, code = snippets()["use-tar"]
    assert lang == "bash"
    result = subprocess.run(["bash", "-euo", "pipefail", "-c", code], capture_output=True, text=True,
                            env={**os.environ, "OUT": str(out), "SCRATCH": str(tmp_path)})
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    first = manifest_paths(out / "tag", "by_video", "train")[0]
    key = next(iter(tar_samples([first])))
    assert lines[:3] == [f"{key}.json", f"{key}.tactile.jpg", f"{key}.vision.jpg"]
    assert lines[3] == str(len(tar_samples([first])))


def test_croissant(out, tmp_path):
    # in a process of its own: mlcroissant reads CROISSANT_CACHE when it is imported
    lang, code = snippets()["use-croissant"]
    assert lang == "python" and not re.search(r"^\s*(import|from) mvitac", code, flags=re.M)
    program = f"from pathlib import Path\nOUT = Path({str(out)!r})\n{code}"
    result = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True,
                            env={**os.environ, "CROISSANT_CACHE": str(tmp_path / "croissant")})
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.splitlines() == [f"croissant {count(out, 'tag', 'by_video', 'test')} True "
                                          "(32, 24)"]
