"""Helpers for the Calandra converter tests: run the command, read raw files and shards
independently of the converter (plain h5py, plain tarfile + OpenCV)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import h5py
import numpy as np
from click.testing import CliRunner

from mvitac.cli.convert_calandra import calandra_command
from mvitac.shards import schema
from shard_helpers import shard_hashes, tar_fields  # noqa: F401  (shard_hashes: for the tests)

SPLITS_DIR = Path(__file__).resolve().parents[1] / "splits" / "calandra"
PHASES = ("before", "during", "after")


def run(raw: Path, out: Path, *args: str, expect: int = 0):
    result = CliRunner().invoke(calandra_command, [str(raw), str(out), *args])
    assert result.exit_code == expect, (result.output, result.exception)
    return result


def error_line(result) -> str:
    """The one error line of a failed run (progress bars share stderr; no traceback allowed)."""
    assert "Traceback" not in result.output
    lines = [line for line in re.split(r"[\r\n]+", result.stderr) if line.startswith("Error")]
    assert len(lines) == 1, result.stderr
    return lines[0]


def split_file(name: str) -> dict:
    """The published split read straight from the repo's json (not through the converter)."""
    return json.loads((SPLITS_DIR / f"{name}.json").read_text())


def raw_grasps(raw: Path) -> dict[tuple[str, int], dict]:
    """``{(file stem, index): {"object", "success", "group"}}`` of every grasp, from h5py."""
    out = {}
    for path in sorted(raw.glob("*.h5")):
        with h5py.File(path, "r") as f:
            for name in f["data"]:
                g = f["data"][name]
                out[(path.stem, int(name[1:]))] = {
                    "object": g.attrs["object_name"].decode(), "success": int(g.attrs["is_gripping"]),
                    "path": path, "group": name}
    return out


def raw_image(raw_entry: dict, dataset: str) -> np.ndarray:
    with h5py.File(raw_entry["path"], "r") as f:
        return f["data"][raw_entry["group"]][dataset][()]


def decode_rgb(data: bytes) -> np.ndarray:
    return cv2.cvtColor(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR),
                        cv2.COLOR_BGR2RGB)


def shard_samples(folder: Path) -> dict[str, dict[str, dict]]:
    """``{split: {key: {field: bytes}}}`` of every shard in a split-set folder, via tarfile."""
    out: dict[str, dict[str, dict]] = {}
    for tar_path in sorted(folder.glob("*.tar")):
        out.setdefault(schema.SHARD_RE.match(tar_path.name)["split"], {}).update(
            tar_fields([tar_path]))
    return out
