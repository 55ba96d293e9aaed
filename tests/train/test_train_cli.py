"""The real ``mvitac-train`` command, in-process, on synthetic TAG and Calandra shards."""

import json

import cv2
import numpy as np
import pytest
import torch

from mvitac.cli.train import main
from mvitac.model.encoders import load_encoders
from mvitac.shards import TarWriter, make_sample, schema
from mvitac.train.checkpoint import load_checkpoint
from shard_helpers import jpeg
from train_helpers import write_shards

pytestmark = pytest.mark.usefixtures("single_thread")

FAST = ["--image-size", "32", "--batch-size", "4", "--workers", "0", "--shuffle-buffer", "8",
        "--init", "random", "--no-progress", "--log-every", "1"]


def test_cli_trains_resnet18_on_tag_shards_and_writes_every_artefact(tmp_path, capsys):
    write_shards(tmp_path / "tag", "tag", samples=16, shards=2)
    run = tmp_path / "run"
    code = main([str(tmp_path / "tag" / "train-{000000..000001}.tar"), "--out", str(run),
                 "--steps", "3", "--checkpoint-every", "2", "--lambda-inter", "0.5", *FAST])
    assert code == 0, capsys.readouterr().err
    assert "trained 3 steps" in capsys.readouterr().out

    state = torch.load(run / "checkpoint.pt", weights_only=True)
    assert state["step"] == 3
    assert {"config", "online", "momentum", "optimizer", "rng"} <= set(state)
    assert state["config"]["objective"]["lambda_inter"] == 0.5
    assert state["config"]["model"]["backbone"] == "resnet18"
    assert any(k.startswith("tactile_momentum.inter.") for k in state["momentum"])
    assert isinstance(state["rng"]["torch"], torch.Tensor)

    vision, tactile, meta = load_encoders(run / "encoders.pt")
    assert (meta["arch"], meta["vision_channels"], meta["tactile_channels"]) == ("resnet18", 3, 3)
    torch.testing.assert_close(tactile.layer1[0].conv1.weight,
                               state["online"]["tactile.backbone.layer1.0.conv1.weight"])

    records = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in records] == [1, 2, 3]
    for r in records:
        assert {"loss", "loss_vv", "loss_tt", "loss_vt", "loss_tv", "lr", "momentum",
                "samples_per_s", "epoch"} <= set(r)
        assert r["loss"] == pytest.approx(r["loss_vv"] + r["loss_tt"]
                                          + 0.5 * (r["loss_vt"] + r["loss_tv"]), rel=1e-5)
    curve = cv2.imread(str(run / "loss_curve.png"))
    assert curve is not None and curve.shape[0] > 100
    assert json.loads((run / "config.json").read_text())["run"]["steps"] == 3


def test_cli_on_calandra_shards_gives_six_channel_tactile_and_resumes(tmp_path, capsys):
    write_shards(tmp_path / "cal", "calandra", samples=12, shards=2)
    run = tmp_path / "run"
    args = [str(tmp_path / "cal"), "--out", str(run), "--backbone", "tiny", "--objective", "inter",
            "--augment-on", "device", *FAST]
    assert main([*args, "--steps", "2"]) == 0
    _, tactile, meta = load_encoders(run / "encoders.pt")
    assert meta["tactile_channels"] == 6 and meta["objective"] == "inter"
    assert tactile.features[0].in_channels == 6
    first = json.loads((run / "config.json").read_text())
    assert first["data"]["grayscale_p"] is None  # auto: off for 6-channel data
    assert first["data"]["augment_on"] == "device"

    moved = tmp_path / "moved"
    (tmp_path / "cal").rename(moved)  # the data moved: give its new place with the resume
    assert main(["--resume", str(run), str(moved), "--steps", "4", "--no-progress"]) == 0
    assert load_checkpoint(run / "checkpoint.pt")["step"] == 4
    records = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in records] == [1, 2, 3, 4]
    assert "loss_vv" not in records[0] and "loss_vt" in records[0]

    capsys.readouterr()
    assert main(["--resume", str(run), "--lr", "0.1"]) == 2
    assert "--lr cannot change when resuming" in capsys.readouterr().err


def one_line_error(capsys):
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1, err
    return err


def test_user_mistakes_are_one_line_errors(tmp_path, capsys, monkeypatch):
    shards = write_shards(tmp_path / "tag", "tag", samples=8, shards=1)
    assert main(["--out", str(tmp_path / "r"), "--steps", "1"]) == 2
    assert "SHARDS" in capsys.readouterr().err
    assert main([str(tmp_path / "none-*.tar"), "--out", str(tmp_path / "r"), "--steps", "1"]) == 1
    assert "no shards match" in one_line_error(capsys)
    assert main([str(shards[0]), "--out", str(tmp_path / "r"), "--steps", "1",
                 "--init", "nowhere.pt"]) == 2
    assert "--init" in capsys.readouterr().err
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "cache"))
    assert main([str(shards[0]), "--out", str(tmp_path / "r"), "--steps", "1",
                 "--image-size", "32", "--workers", "0", "--no-progress"]) == 1  # --init imagenet
    assert "ImageNet weights not found" in one_line_error(capsys)
    bad = tmp_path / "bad.tar"
    bad.write_bytes(b"\0" * 100)
    assert main([str(bad), "--out", str(tmp_path / "r"), "--steps", "1", *FAST]) == 1
    assert "cannot read shard" in one_line_error(capsys)


@pytest.mark.parametrize("workers", ["0", "1"])
def test_undecodable_image_stops_training_with_one_line(tmp_path, capsys, workers):
    good = jpeg(np.zeros((8, 8, 3), np.uint8))
    with TarWriter(tmp_path / "broken.tar") as tw:
        for i in range(4):  # the first sample is fine: the others fail in the stream
            tw.write(make_sample(schema.tag_key("20220601_182052", i),
                                 {schema.VISION: good if i == 0 else b"not a jpeg",
                                  schema.TACTILE: good if i == 0 else b"nor this"},
                                 {"dataset": "tag", "episode": "20220601_182052"}))
    assert main([str(tmp_path / "broken.tar"), "--out", str(tmp_path / "r"), "--steps", "2",
                 "--backbone", "tiny", *FAST, "--workers", workers]) == 1
    error = one_line_error(capsys)
    assert error.startswith("Error: reading the training shards failed: sample "
                            "'20220601_182052-000000000")  # names the sample and its shard
    assert "broken.tar" in error and error.endswith("image bytes do not decode (neither JPEG nor PNG)")


def test_cli_nan_loss_exits_with_one_line(tmp_path, capsys, monkeypatch):
    from mvitac.train import loop

    shards = write_shards(tmp_path / "tag", "tag", samples=8, shards=1)
    real = loop.mvitac_loss
    monkeypatch.setattr(loop, "mvitac_loss", lambda *a, **k: {
        name: value * float("nan") for name, value in real(*a, **k).items()})
    assert main([str(shards[0]), "--out", str(tmp_path / "r"), "--steps", "2",
                 "--backbone", "tiny", *FAST]) == 1
    err = one_line_error(capsys)
    assert "non-finite loss at step 1" in err and "no checkpoint was written yet" in err


def test_test_split_shards_are_refused_unless_allowed(tmp_path, capsys):
    shards = write_shards(tmp_path / "shards", "tag", samples=8, shards=2)
    test_shard = shards[1].with_name(schema.shard_name("material_test", 0))
    shards[1].rename(test_shard)
    args = [str(tmp_path / "shards"), "--out", str(tmp_path / "r"), "--steps", "1",
            "--backbone", "tiny", *FAST]
    assert main(args) == 1
    error = one_line_error(capsys)
    assert "test split" in error and "material_test-000000.tar" in error
    assert main([*args, "--allow-test-shards"]) == 0


def test_resume_refuses_what_it_cannot_continue_with_one_line(tmp_path, capsys):
    tag = write_shards(tmp_path / "tag", "tag", samples=8, shards=1)
    calandra = write_shards(tmp_path / "cal", "calandra", samples=8, shards=1)
    run = tmp_path / "run"
    assert main([str(tag[0]), "--out", str(run), "--steps", "3", "--backbone", "tiny", *FAST]) == 0
    capsys.readouterr()
    saved = load_checkpoint(run / "checkpoint.pt")["step"]
    # fewer steps than done: the weights are step 3's, which must never be called step 1's
    assert main(["--resume", str(run), "--steps", "1"]) == 1
    assert "has done 3 steps already" in one_line_error(capsys)
    assert load_checkpoint(run / "checkpoint.pt")["step"] == saved == 3
    assert json.loads((run / "config.json").read_text())["run"]["steps"] == 3
    # shards of the other dataset: a model that does not fit them
    assert main(["--resume", str(run), str(calandra[0]), "--steps", "4"]) == 1
    assert "has a model these shards do not fit" in one_line_error(capsys)
    good = (run / "checkpoint.pt").read_bytes()
    for damaged, expected in ((b"", "empty or cut short"), (b"hello\n", "damaged or not a torch"),
                              (good[:len(good) // 2], "damaged or not a torch")):
        (run / "checkpoint.pt").write_bytes(damaged)
        assert main(["--resume", str(run), "--steps", "4"]) == 1
        assert expected in one_line_error(capsys)
    torch.save({"format": 1, "meta": {}, "vision": {}, "tactile": {}}, run / "checkpoint.pt")
    assert main(["--resume", str(run), "--steps", "4"]) == 1
    assert "not an mvitac-train checkpoint (an encoders.pt" in one_line_error(capsys)


@pytest.mark.parametrize("option, value, expected", [
    ("--epochs", "nan", "'nan' is not a finite number"), ("--lr", "inf", "'inf' is not a finite"),
    ("--lr", "-1", "not in the range x>0"), ("--momentum", "1.5", "not in the range 0<=x<=1"),
    ("--grayscale-p", "2", "not in the range 0<=x<=1"), ("--image-size", "0", "8<=x<=2048"),
    ("--workers", "-1", "x>=0"), ("--lambda-inter", "-1", "x>=0"), ("--warmup-steps", "-5", "x>=0"),
])
def test_out_of_range_numbers_are_refused_before_anything_runs(tmp_path, capsys, option, value,
                                                               expected):
    """Each was accepted and then a torch traceback, or silently trained (a momentum of 1.5, a
    negative loss weight)."""
    shards = write_shards(tmp_path / "tag", "tag", samples=8, shards=1)
    assert main([str(shards[0]), "--out", str(tmp_path / "r"), "--steps", "1", option, value]) == 2
    assert expected in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("env, expected", [
    ({"RANK": "1"}, "RANK=1, WORLD_SIZE=1, LOCAL_RANK=0 do not describe"),
    ({"RANK": "abc"}, "RANK='abc' is not a number"),
    ({"WORLD_SIZE": "0"}, "WORLD_SIZE=0"),
    ({"WORLD_SIZE": "2", "RANK": "0"}, "WORLD_SIZE=2 without MASTER_ADDR"),
])
def test_a_launch_environment_that_describes_no_process_is_one_line(tmp_path, capsys, monkeypatch,
                                                                   env, expected):
    """RANK=1 left in a shell made a run exit 0 having trained and written nothing; junk values
    were int() tracebacks, WORLD_SIZE=0 a math domain error."""
    for name in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR"):
        monkeypatch.delenv(name, raising=False)
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    shards = write_shards(tmp_path / "tag", "tag", samples=8, shards=1)
    assert main([str(shards[0]), "--out", str(tmp_path / "r"), "--steps", "1", "--backbone", "tiny",
                 *FAST]) == 1
    assert expected in one_line_error(capsys)


def test_shards_of_two_datasets_are_refused_before_training(tmp_path, capsys):
    """The mix was caught only when a sample of the other kind was drawn, possibly hours in."""
    from shard_helpers import convert_calandra, convert_tag

    tag, calandra = convert_tag(tmp_path / "a"), convert_calandra(tmp_path / "b")
    shards = [str(next((tag / "by_video").glob("train-*.tar"))),
              str(next((calandra / "mvitac-40").glob("train_during-*.tar")))]
    assert main([*shards, "--out", str(tmp_path / "r"), "--steps", "1", "--backbone", "tiny",
                 *FAST]) == 1
    assert "the shards come from calandra and tag datasets" in one_line_error(capsys)
    assert not (tmp_path / "r").exists()
