"""Real ``mvitac-convert`` processes with different options started together, or a little apart,
into one OUT: each run converts or is refused in one line naming the other, and afterwards the
folder validates and every image it lists has the size its manifest's options say."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import tarfile
import time
from pathlib import Path

import pytest
from PIL import Image

pytestmark = pytest.mark.slow  # rounds of pairs of converter processes

CONVERT = Path(sys.executable).parent / "mvitac-convert"
MVITAC = Path(sys.executable).parent / "mvitac"
NATIVE_SHORT_SIDE = 48


@pytest.fixture(scope="module")
def raw(tmp_path_factory):
    from mvitac.synthetic.tag import generate_tag

    return generate_tag(tmp_path_factory.mktemp("raw"), seed=6, videos=2, frames=60, width=64,
                        height=48)


def start(raw, out, *options):
    return subprocess.Popen([str(CONVERT), "tag", str(raw[0]), str(out), "--splits", str(raw[1]),
                             "--shard-max-count", "5", "--no-progress", *options],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def images_disagreeing(dataset: Path) -> tuple[int, int]:
    """(images whose short side is not the manifest's --resize, images listed)."""
    manifest = json.loads((dataset / "manifest.json").read_text())
    want = manifest["options"]["resize"] or NATIVE_SHORT_SIDE
    bad = total = 0
    for set_name, entry in manifest["split_sets"].items():
        for info in entry["splits"].values():
            for shard in info["shards"]:
                with tarfile.open(dataset / set_name / shard["name"]) as tar:
                    for member in tar:
                        if member.name.endswith(".jpg"):
                            total += 1
                            size = Image.open(io.BytesIO(tar.extractfile(member).read())).size
                            bad += min(size) != want
    return bad, total


@pytest.mark.parametrize("delay", [0.0, 0.7])
def test_conversions_with_other_options_into_one_out(raw, tmp_path, delay):
    out = tmp_path / "out"
    for round_ in range(2):
        first = start(raw, out, *(["--resize", "32"] if round_ % 2 == 0 else []))
        time.sleep(delay)
        second = start(raw, out, "--seed", str(round_ + 1),
                       *(["--resize", "32"] if round_ % 2 else []))
        results = [(p.wait(300), *p.communicate()) for p in (first, second)]
        assert any(code == 0 for code, _, _ in results), results
        for code, _, err in results:
            if code != 0:  # refused at once, in one line naming the other run
                assert code == 1 and len(err.strip().splitlines()) == 1, err
                assert "is busy: a conversion by mvitac-convert tag (pid" in err
        validate = subprocess.run([str(MVITAC), "validate", "--no-progress", str(out / "tag")],
                                  capture_output=True, text=True, timeout=300)
        assert validate.returncode == 0, validate.stdout + validate.stderr
        bad, total = images_disagreeing(out / "tag")
        assert bad == 0 and total > 0
