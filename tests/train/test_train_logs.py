"""What a training run writes for the people watching it: metrics.csv beside metrics.jsonl,
TensorBoard events, train.log, and plain log lines on stdout when stdout is not a terminal."""

import csv
import json

import pytest

from mvitac.cli.train import main
from mvitac.shards import TarWriter, make_sample, schema
from mvitac.train.logs import record_line
from mvitac.train.metrics import MetricsLog, csv_columns
from train_helpers import write_shards

pytestmark = pytest.mark.usefixtures("single_thread")

TINY = ["--image-size", "32", "--batch-size", "4", "--workers", "0", "--shuffle-buffer", "8",
        "--init", "random", "--backbone", "tiny", "--log-every", "1", "--device", "cpu"]


def scalars(run_dir, name):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir))
    events.Reload()
    return [(e.step, e.value) for e in events.Scalars(name)]


def test_a_run_writes_csv_events_train_log_and_plain_lines(tmp_path, capsys):
    shards = write_shards(tmp_path / "tag", "tag", samples=16, shards=2)
    run = tmp_path / "run"
    assert main([*map(str, shards), "--out", str(run), "--steps", "3", *TINY]) == 0
    out, err = capsys.readouterr()

    records = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    rows = list(csv.DictReader((run / "metrics.csv").open(newline="")))
    assert [int(r["step"]) for r in rows] == [1, 2, 3]
    for row, record in zip(rows, records):
        assert set(row) == set(record)
        assert float(row["loss"]) == pytest.approx(record["loss"], rel=1e-12)

    assert list(run.glob("events.out.tfevents.*"))
    losses = scalars(run, "loss")
    assert [s for s, _ in losses] == [1, 2, 3]
    assert losses[2][1] == pytest.approx(records[2]["loss"], rel=1e-6)
    assert [s for s, _ in scalars(run, "loss_vt")] == [1, 2, 3]

    log = (run / "train.log").read_text().splitlines()
    assert "started: mvitac" in log[0] and "2 shards, 16 samples" in log[0]
    assert [line.split(" ", 2)[2].split(" loss")[0] for line in log[1:4]] == [
        "step 1/3", "step 2/3", "step 3/3"]
    assert "finished: 3 steps, final loss" in log[4]
    # a batch job's stdout (not a terminal) gets the same lines; no progress bar on stderr
    assert [line for line in out.splitlines() if "step 2/3 loss" in line]
    assert "step/s" not in err and "it/s" not in err


def test_resume_keeps_csv_and_events_up_to_the_checkpoint(tmp_path, capsys):
    shards = write_shards(tmp_path / "tag", "tag", samples=16, shards=2)
    run = tmp_path / "run"
    args = [*map(str, shards), "--out", str(run), *TINY, "--checkpoint-every", "2"]
    assert main([*args, "--steps", "3"]) == 0
    assert main(["--resume", str(run), "--steps", "5", "--no-progress"]) == 0
    rows = list(csv.DictReader((run / "metrics.csv").open(newline="")))
    assert [int(r["step"]) for r in rows] == [1, 2, 3, 4, 5]
    # the interrupted run's step 3 is purged from TensorBoard: one value per step
    assert [s for s, _ in scalars(run, "loss")] == [1, 2, 3, 4, 5]
    log = (run / "train.log").read_text()
    assert "started:" in log and "resumed at step 3" in log and log.count("finished:") == 2


def test_a_failing_run_says_why_in_train_log(tmp_path, capsys):
    with TarWriter(tmp_path / "broken.tar") as tw:  # tars fine, images that do not decode
        for i in range(4):
            tw.write(make_sample(schema.tag_key("20220601_182052", i),
                                 {schema.VISION: b"not a jpeg", schema.TACTILE: b"nor this"},
                                 {"dataset": "tag", "episode": "20220601_182052"}))
    run = tmp_path / "run"
    assert main([str(tmp_path / "broken.tar"), "--out", str(run), "--steps", "2", *TINY]) == 1
    last = (run / "train.log").read_text().splitlines()[-1]
    assert "stopped: " in last and "tactile.jpg: image bytes do not decode" in last


def test_no_tensorboard_writes_no_events(tmp_path, capsys):
    shards = write_shards(tmp_path / "tag", "tag", samples=8, shards=1)
    run = tmp_path / "run"
    assert main([str(shards[0]), "--out", str(run), "--steps", "1", *TINY,
                 "--no-tensorboard"]) == 0
    assert not list(run.glob("events.out.tfevents.*")) and (run / "metrics.csv").is_file()


def test_csv_gains_a_column_that_appears_later(tmp_path):
    log = MetricsLog(tmp_path / "metrics.jsonl")
    log.write({"step": 1, "loss": 2.0, "lr": 0.1})
    log.write({"step": 2, "loss": 1.5, "lr": 0.1, "epoch": 0.5})
    rows = list(csv.DictReader((tmp_path / "metrics.csv").open(newline="")))
    assert list(rows[0]) == ["step", "loss", "lr", "epoch"]
    assert rows[0]["epoch"] == "" and rows[1]["epoch"] == "0.5"
    assert csv_columns([{"zeta": 1, "step": 1}]) == ["step", "zeta"]


def test_record_line_names_every_term():
    line = record_line({"step": 20, "loss": 8.0, "loss_vv": 2.0, "loss_tv": 2.5, "lr": 0.001,
                        "momentum": 0.99, "samples_per_s": 512.34, "samples_seen": 80,
                        "epoch": 0.4}, 100)
    assert line == ("step 20/100 loss 8.0000 (vv 2.0000 tv 2.5000) lr 0.001 m 0.99 "
                    "512.3 samples/s epoch 0.40")
