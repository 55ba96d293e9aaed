"""A training run folder has one writer: a second run on the same --out is refused in one line;
a killed run's temporary checkpoint is removed by the resume; a save that fails (disk full, I/O
error) is one line naming the file, with the previous checkpoint intact."""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

import mvitac.runtime.durable as durable
from mvitac.cli.train import main
from mvitac.train.checkpoint import load_checkpoint
from train_helpers import write_shards

TRAIN = Path(sys.executable).parent / "mvitac-train"
FAST = ["--image-size", "32", "--batch-size", "4", "--workers", "0", "--shuffle-buffer", "8",
        "--init", "random", "--no-progress", "--log-every", "1", "--backbone", "tiny",
        "--device", "cpu"]

# the trainer, its checkpoint writes slowed down (after the data, before the rename) so that a
# kill lands inside one: the window a SIGKILL during a real checkpoint write hits
SLOW_SAVES = """
import sys, time
from pathlib import Path
import mvitac.runtime.durable as durable
real = durable.torch.save
def slow(payload, f):
    real(payload, f)
    f.flush()
    if Path(f.name).with_name("checkpoint.pt").exists():  # a previous checkpoint is on disk
        print("saving", flush=True)
        time.sleep(float(sys.argv[1]))
durable.torch.save = slow
from mvitac.cli.train import main
sys.exit(main(sys.argv[2:]))
"""


@pytest.fixture
def shards(tmp_path):
    return [str(p) for p in write_shards(tmp_path / "tag", "tag", samples=8, shards=1)]


def trainer(shards, out, *args, slow=None):
    """``mvitac-train SHARDS --out OUT FAST ARGS`` in a process (``out`` None: ARGS only)."""
    given = [*args] if out is None else [*shards, "--out", str(out), *FAST, *args]
    command = ([str(TRAIN)] if slow is None else [sys.executable, "-c", SLOW_SAVES, str(slow)])
    return subprocess.Popen(command + given, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.slow  # two trainer processes
def test_two_runs_started_together_on_one_out(tmp_path, shards):
    out = tmp_path / "run"
    runs = [trainer(shards, out, "--steps", "6", "--seed", str(seed)) for seed in (1, 2)]
    results = [(p.wait(300), *p.communicate()) for p in runs]
    codes = sorted(code for code, _, _ in results)
    assert codes == [0, 1], results
    seed = (1, 2)[[code for code, _, _ in results].index(0)]
    loser_err = next(err for code, _, err in results if code == 1).strip()
    assert len(loser_err.splitlines()) == 1 and "Traceback" not in loser_err
    assert str(out) in loser_err and ("a training run by mvitac-train (pid" in loser_err
                                      or "already holds a run" in loser_err)
    # every file of the folder is the winner's
    import json
    assert json.loads((out / "config.json").read_text())["run"]["seed"] == seed
    assert load_checkpoint(out / "checkpoint.pt")["config"]["run"]["seed"] == seed
    meta = torch.load(out / "encoders.pt", weights_only=True)["meta"]
    assert meta["seed"] == seed and meta["step"] == 6
    steps = [json.loads(line)["step"] for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert steps == list(range(1, 7))  # one run's log, not two interleaved


@pytest.mark.slow  # two trainer processes
def test_a_run_killed_while_saving_a_checkpoint_resumes_and_removes_the_temporary(tmp_path,
                                                                                  shards):
    out = tmp_path / "run"
    proc = trainer(shards, out, "--steps", "8", "--checkpoint-every", "2", slow=30)
    while (line := proc.stdout.readline()) != "saving\n":  # step 4's save, after step 2's
        assert line, proc.stderr.read()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(30)
    temporaries = list(out.glob(".tmp-checkpoint.pt.*"))
    assert len(temporaries) == 1 and temporaries[0].stat().st_size > 0
    assert load_checkpoint(out / "checkpoint.pt")["step"] == 2  # the previous one, intact
    resumed = trainer([], None, "--resume", str(out), "--no-progress", slow=0)
    stdout, stderr = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, stderr
    assert "taking over from a training run by mvitac-train" in stdout
    assert not list(out.glob(".tmp-*"))
    assert load_checkpoint(out / "checkpoint.pt")["step"] == 8


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EIO])
def test_a_failed_save_is_one_line_and_keeps_the_previous_checkpoint(tmp_path, shards, capsys,
                                                                     monkeypatch, code):
    out = tmp_path / "run"
    assert main([*shards, "--out", str(out), "--steps", "2", *FAST]) == 0
    before = (out / "checkpoint.pt").read_bytes()
    capsys.readouterr()

    class FullDisk:
        def __init__(self, path, mode):
            self.file = open(path, mode)

        def write(self, data):
            raise OSError(code, os.strerror(code))

        def __getattr__(self, name):
            return getattr(self.file, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.file.close()

    monkeypatch.setattr(durable, "open", FullDisk, raising=False)
    assert main(["--resume", str(out), "--steps", "4", "--no-progress"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert err == (f"Error: {out / 'checkpoint.pt'}: {os.strerror(code)} while saving the "
                   "checkpoint; the previous checkpoint.pt is intact")
    assert (out / "checkpoint.pt").read_bytes() == before
    assert not list(out.glob(".tmp-*"))


def test_a_held_run_folder_is_refused_at_once(tmp_path, shards, capsys):
    """A run holding the folder is named at once (within the lock's retry), not waited for."""
    from lock_helpers import holding_process

    out = tmp_path / "run"
    with holding_process(out, "a training run by mvitac-train") as proc:
        start = time.monotonic()
        assert main([*shards, "--out", str(out), "--steps", "1", *FAST]) == 1
        assert time.monotonic() - start < 5
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"a training run by mvitac-train (pid {proc.pid}" in err
    assert not (out / "config.json").exists()
