"""Killing a parallel conversion leaves no process behind, and the rerun finishes the job."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mvitac.synthetic.tag import generate_tag

pytestmark = pytest.mark.slow  # real processes killed at several points of 16-video conversions


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    # 16 videos (4 synthesised, each hard-linked under 3 more ids with its list lines repeated):
    # long enough that two workers are still converting a few seconds after they start (the
    # seeking reader converts 4 such videos in about a second)
    raw, splits = generate_tag(tmp_path_factory.mktemp("raw"), seed=3, videos=4, frames=300,
                               width=320, height=240, materials=(0, 1, 7, 8))
    multiply_videos(raw, splits, copies=3)
    return raw, splits


def multiply_videos(raw: Path, splits: Path, copies: int) -> None:
    originals = sorted(p.name for p in (raw / "dataset").iterdir())
    renamed = {}
    for k in range(1, copies + 1):
        for video in originals:
            new = f"{video[:-2]}{(int(video[-2:]) + 13 * k) % 60:02d}"
            assert new not in originals and new not in renamed.values(), new
            renamed[(k, video)] = new
            shutil.copytree(raw / "dataset" / video, raw / "dataset" / new, copy_function=os.link)
    for path in [*(splits / n for n in ("train.txt", "test.txt", "train_rough.txt",
                                        "test_rough.txt")), raw / "label.txt"]:
        lines = path.read_text().splitlines()
        extra = [renamed[(k, line[:15])] + line[15:] for k in range(1, copies + 1)
                 for line in lines if line[:15] in originals]
        path.write_text("\n".join(lines + extra) + "\n")


def group_members(pgid: int) -> list[str]:
    """Live (non-zombie) processes of a process group, as "pid cmdline"."""
    alive = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        state, pgrp = fields[0], int(fields[2])
        if pgrp == pgid and state != "Z":
            cmd = (stat.parent / "cmdline").read_bytes().replace(b"\0", b" ").decode()[:120]
            alive.append(f"{stat.parent.name} {cmd}")
    return alive


def start(tree, out, *args: str) -> subprocess.Popen:
    raw, splits = tree
    return subprocess.Popen(
        [sys.executable, "-c", "from mvitac.cli.convert import main; main()", "tag", str(raw),
         str(out), "--splits", str(splits), "--source", "video", "--workers", "2", *args],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
        preexec_fn=_interruptible)


def _interruptible() -> None:
    """In the child before exec: Ctrl-C interrupts it, as in a terminal, even when these tests run
    as a background job (a non-interactive shell starts those with SIGINT ignored, which the
    converter, rightly, inherits)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def wait_for_workers(proc: subprocess.Popen, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if len(group_members(proc.pid)) >= 3:  # the parent and two workers
            time.sleep(0.3)  # let them get into their videos
            return
        assert proc.poll() is None, "the conversion ended before its workers were seen"
        time.sleep(0.05)
    raise AssertionError("the workers did not start")


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads the process table from /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM, "ctrl-c"])
def test_killed_parallel_run_leaves_no_process_and_reruns(tree, tmp_path, sig):
    out = tmp_path / "out"
    proc = start(tree, out)
    wait_for_workers(proc)
    assert proc.poll() is None, "the conversion finished before it could be killed"
    if sig == "ctrl-c":  # a terminal sends SIGINT to the whole foreground process group
        os.killpg(proc.pid, signal.SIGINT)
    else:
        os.kill(proc.pid, sig)  # the parent only: its workers must notice by themselves
    proc.wait(timeout=10)
    deadline = time.monotonic() + 5
    while group_members(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert group_members(proc.pid) == []
    assert not (out / "tag" / "manifest.json").exists()

    rerun = start(tree, out)
    assert rerun.wait(timeout=300) == 0
    manifest = json.loads((out / "tag" / "manifest.json").read_text())
    assert manifest["split_sets"]["by_video"]["splits"]["train"]["count"] > 0


def shard_hashes(dataset_dir: Path) -> dict:
    manifest = json.loads((dataset_dir / "manifest.json").read_text())
    return {s["name"]: s["sha256"] for e in manifest["split_sets"].values()
            for i in e["splits"].values() for s in i["shards"]}


def test_sigkill_at_several_points_of_a_reconversion(tree, tmp_path):
    """A finished --seed 0 output, reconverted with --seed 1 and killed at several moments: after
    each kill the published generation is the --seed 0 one or the --seed 1 one, whole, and only
    what the killed run had not published yet is unlisted; the next run takes the killed run's
    lock over, and the last rerun equals an uninterrupted --seed 1 run byte for byte."""
    from mvitac.shards.validate import validate_dataset

    fresh = tmp_path / "fresh"
    assert start(tree, fresh, "--seed", "1", "--shard-max-count", "20").wait(timeout=300) == 0
    out = tmp_path / "out"
    assert start(tree, out, "--shard-max-count", "20").wait(timeout=300) == 0
    generations = [shard_hashes(out / "tag"), shard_hashes(fresh / "tag")]
    for delay in (0.8, 1.5, 2.2, 3.0):
        proc = start(tree, out, "--seed", "1", "--shard-max-count", "20")
        time.sleep(delay)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        assert shard_hashes(out / "tag") in generations
        problems = validate_dataset(out / "tag", progress=False)
        assert all("not listed in the manifest" in p.what for p in problems), problems
    assert start(tree, out, "--seed", "1", "--shard-max-count", "20").wait(timeout=300) == 0
    assert shard_hashes(out / "tag") == shard_hashes(fresh / "tag")
    assert validate_dataset(out / "tag", progress=False) == []
