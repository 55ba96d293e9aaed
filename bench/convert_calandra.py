"""Calandra conversion: grasps/s and peak RSS of ``mvitac-convert calandra`` vs the published
notebook's way (the whole file in memory, a PNG per image) and vs the floor (reading the arrays
plus JPEG encoding), on real-size synthetic files (960×1280 GelSight, 293×807 Kinect).

- converter: ``mvitac-convert calandra RAW OUT --split objects`` (every grasp of the synthetic
  objects; all three phases), through its click entry point in a fresh interpreter.
- baseline: h5py reads every dataset of every grasp into a dict first (what
  ``deepdish.io.load`` does in the notebook), then writes each of the 9 images of every grasp as
  a PNG with OpenCV (and the labels as json).
- floor: per grasp and image, read the array with h5py and JPEG-encode it with the converter's
  encoder (``mvitac.converters.images.encode_jpeg``, quality 95); nothing is written.

Peak RSS is the high-water mark of the measured process. A 250-grasp file (the real files' size,
~6 GB decoded) does not fit this benchmark's time: RSS is measured on two smaller files and
extrapolated linearly to 250 grasps.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from mvitac import __version__

from . import REPO
from .child import MIB, run_child
from .harness import Scratch, bench_main, cached
from .report import Section, Target, fmt
from .timing import interleaved, median

REAL_GRASPS = 250  # grasps in each real file but the last
RSS_TARGET_GB = 1.0
FLOOR_TARGET = 0.8
QUALITY = 95
BUDGET_S = 60.0
PRELOAD = {"converter": ("mvitac.cli.convert",), "baseline": ("cv2", "h5py"),
           "floor": ("h5py", "mvitac.converters.images")}


@dataclass
class CalandraSize:
    grasps: int = 8  # the timed file
    small_grasps: int = 4  # the second file, for the RSS slope
    real_size: bool = True
    repeats: int = 5  # beyond 3 only while BUDGET_S lasts


FULL = CalandraSize()
SMOKE = CalandraSize(grasps=4, small_grasps=2, real_size=False, repeats=1)


def generate(root: Path, size: CalandraSize) -> dict[int, Path]:
    """One raw file per grasp count, written by ``mvitac synth calandra`` in parallel."""
    dirs, procs = {}, []
    for grasps in (size.grasps, size.small_grasps):
        dirs[grasps] = root / f"raw-{grasps}"
        cmd = [sys.executable, "-m", "mvitac.cli.main", "synth", "calandra", str(dirs[grasps]),
               "--files", "1", "--grasps", str(grasps)]
        cmd += ["--real-size"] if size.real_size else []
        procs.append(subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.PIPE, text=True))
    for p in procs:
        _, err = p.communicate()
        if p.returncode:
            raise RuntimeError(f"mvitac synth calandra failed:\n{err[-2000:]}")
    return dirs


# --- the three ways (each in a fresh child process; ``out`` does not exist yet) --------------------


def run_converter(raw: str, out: str) -> dict:
    from mvitac.cli.convert import main

    # one small file holds few objects: a side of the split may be empty
    main(["calandra", raw, out, "--split", "objects", "--allow-empty-splits"],
         standalone_mode=False)
    manifest = json.loads((Path(out) / "calandra" / "manifest.json").read_text())
    splits = [s for e in manifest["split_sets"].values() for s in e["splits"].values()]
    return {"samples": sum(s["count"] for s in splits),
            "bytes": sum(sh["bytes"] for s in splits for sh in s["shards"])}


def _files(raw: str) -> list[Path]:
    return sorted(Path(raw).glob("*.h5"))


def run_baseline(raw: str, out: str) -> dict:
    import cv2
    import h5py

    images = 0
    for path in _files(raw):
        with h5py.File(path, "r") as h5:  # the notebook: the whole file into memory first
            data = {name: {"arrays": {k: ds[()] for k, ds in group.items()},
                           "attrs": {k: group.attrs[k] for k in ("object_name", "is_gripping")}}
                    for name, group in h5["data"].items()}
        for name, grasp in data.items():
            folder = Path(out) / path.stem / name
            folder.mkdir(parents=True)
            for key, array in grasp["arrays"].items():
                cv2.imwrite(str(folder / f"{key}.png"), cv2.cvtColor(array, cv2.COLOR_RGB2BGR))
                images += 1
            attrs = grasp["attrs"]
            (folder / "labels.json").write_text(json.dumps(
                {"object_name": bytes(attrs["object_name"]).decode(),
                 "is_gripping": int(attrs["is_gripping"])}))
    return {"images": images}


def run_floor(raw: str, out: str) -> dict:
    import h5py

    from mvitac.converters.images import encode_jpeg

    images = 0
    for path in _files(raw):
        with h5py.File(path, "r") as h5:
            for group in h5["data"].values():
                for ds in group.values():
                    encode_jpeg(ds[()], QUALITY)  # the converter's encoder: the work it must do
                    images += 1
    return {"images": images}


# --- the benchmark -------------------------------------------------------------------------------


def _measure(kind: str, raw: Path, out: Path):
    fn = {"converter": run_converter, "baseline": run_baseline, "floor": run_floor}[kind]
    shutil.rmtree(out, ignore_errors=True)  # the previous repeat's output, outside the timing
    return run_child(f"bench.convert_calandra:{fn.__name__}", {"raw": str(raw), "out": str(out)},
                     preload=PRELOAD[kind])


def extrapolate(small: tuple[int, int], big: tuple[int, int], grasps: int) -> float:
    """Linear in the grasp count through (grasps, bytes) of two files."""
    (g1, r1), (g2, r2) = small, big
    return r2 + (r2 - r1) / (g2 - g1) * (grasps - g2)


def run(smoke: bool = False, repeats: int | None = None, workdir: str | None = None) -> Section:
    size = SMOKE if smoke else FULL
    repeats = repeats or size.repeats
    started = time.perf_counter()
    kinds = ("converter", "baseline", "floor")
    with Scratch(workdir) as root:
        root = Path(root) / "calandra"
        shutil.rmtree(root, ignore_errors=True)
        root.mkdir(parents=True)
        gen_start = time.perf_counter()
        generated, reused = cached(f"calandra-{size.grasps}-{size.small_grasps}-"
                                   f"{'real' if size.real_size else 'small'}-{__version__}",
                                   lambda d: generate(d, size), root)
        made = ("reused from the cache" if reused else
                f"made in {time.perf_counter() - gen_start:.0f} s")
        raw = {g: generated / f"raw-{g}" for g in (size.grasps, size.small_grasps)}
        file_mib = sum(p.stat().st_size for p in _files(str(raw[size.grasps]))) / MIB
        runs = interleaved({k: (lambda r, k=k: _measure(k, raw[size.grasps], root / f"out-{k}"))
                            for k in kinds}, repeats, budget_s=BUDGET_S)
        small = {k: _measure(k, raw[size.small_grasps], root / f"out-small-{k}")
                 for k in ("converter", "baseline")}
    seconds = {k: median([r.seconds for r in v]) for k, v in runs.items()}
    peak = {k: max(r.peak_rss for r in v) for k, v in runs.items()}
    at_250 = {k: extrapolate((size.small_grasps, small[k].peak_rss), (size.grasps, peak[k]),
                             REAL_GRASPS) for k in small}
    conv = seconds["converter"]
    labels = {"converter": "mvitac-convert calandra",
              "baseline": "notebook baseline (load all, PNG)",
              "floor": "floor (read arrays + JPEG)"}
    rows = []
    for k in kinds:
        rows.append([labels[k], fmt(seconds[k]), fmt(size.grasps / seconds[k]),
                     fmt(seconds[k] / conv), f"{peak[k] / MIB:,.0f}",
                     f"{small[k].peak_rss / MIB:,.0f}" if k in small else "",
                     f"{at_250[k] / 2**30:,.2f}" if k in at_250 else ""])
    samples = runs["converter"][0].value["samples"]
    section = Section(
        "convert_calandra", "Calandra conversion",
        f"synthetic files from `mvitac synth calandra{' --real-size' if size.real_size else ''}`"
        f" ({'GelSight 960×1280, Kinect 293×807' if size.real_size else 'small images'}; "
        f"{made}): the timed file has {size.grasps} grasps "
        f"({file_mib:,.0f} MiB on disk; {samples} samples = grasps × 3 phases, 9 images per "
        f"grasp), the second {size.small_grasps} grasps. Median of {len(runs['floor'])} "
        "interleaved repeats, each in a fresh interpreter; times exclude interpreter start-up.",
        ["variant", "seconds", "grasps/s", "time / converter's",
         f"peak RSS MiB ({size.grasps} grasps)", f"peak RSS MiB ({size.small_grasps} grasps)",
         f"peak RSS GiB at {REAL_GRASPS} grasps (extrapolated)"], rows,
        targets=[Target(f"converter peak RSS, {REAL_GRASPS}-grasp file (extrapolated)",
                        at_250["converter"] / 2**30, RSS_TARGET_GB, unit="GiB",
                        higher_is_better=False),
                 Target("converter vs floor", seconds["floor"] / conv, FLOOR_TARGET)])
    section.notes.append(
        f"peak RSS at {REAL_GRASPS} grasps is extrapolated linearly from the {size.small_grasps}- "
        f"and {size.grasps}-grasp files (a real-size 250-grasp file is ~4 GB and takes ~10 min "
        "to synthesise here); the baseline's grows with the file, the converter's should not.")
    shard_mib = runs["converter"][0].value["bytes"] / MIB
    if seconds["floor"] / conv < FLOOR_TARGET:
        section.notes.append(
            f"beyond the floor's work the converter writes its {shard_mib:,.0f} MiB of JPEGs "
            "twice (a per-file staging fragment, then the shuffled shards, each fsynced and "
            "hashed) and writes the manifest; the floor writes nothing.")
    else:
        section.notes.append(f"the converter writes {shard_mib:,.0f} MiB of shards (twice: "
                             "staging fragment, then shards); the floor writes nothing.")
    if not size.real_size:
        section.notes.append("smoke run: small images, not the real sizes")
    section.seconds = time.perf_counter() - started
    return section


def main() -> None:
    bench_main(run, __doc__)


if __name__ == "__main__":
    main()
