"""``mvitac-train --config FILE`` and ``--print-config``: a printed config read back is the same
configuration, options given with a file override it, a run folder's config.json is the run's
configuration, and a wrong file is one line naming the key."""

import json

import pytest
import torch

from mvitac.cli.train import main
from mvitac.train import TrainConfig
from mvitac.train.config_file import config_from_mapping, parse_config_text, read_config_file
from train_helpers import write_shards

pytestmark = pytest.mark.usefixtures("single_thread")

TINY = ["--image-size", "32", "--batch-size", "4", "--workers", "0", "--shuffle-buffer", "8",
        "--init", "random", "--backbone", "tiny", "--log-every", "1", "--device", "cpu",
        "--no-tensorboard"]


def printed(capsys, *args) -> str:
    capsys.readouterr()
    assert main([*args, "--print-config"]) == 0
    return capsys.readouterr().out


def one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


def test_printed_config_fed_back_is_the_same_config(tmp_path, capsys):
    text = printed(capsys, "a-{000000..000003}.tar", "b.tar", "--out", str(tmp_path / "r"),
                   "--epochs", "2.5", "--lr", "3e-4", "--no-sync-bn", "--objective", "inter",
                   "--grayscale-p", "0", *TINY)
    assert text.startswith("# mvitac-train configuration")
    path = tmp_path / "cfg.yaml"
    path.write_text(text)
    config = read_config_file(path)
    assert config.data.shards == ["a-{000000..000003}.tar", "b.tar"]
    assert (config.run.epochs, config.run.steps, config.optim.lr) == (2.5, None, 3e-4)
    assert (config.model.sync_bn, config.objective.objective, config.optim.eps) == (False, "inter", 1e-7)
    assert config.optim.betas == (0.9, 0.999) and config.run.tensorboard is False
    assert printed(capsys, "--config", str(path)) == text  # a fixed point
    # the defaults alone print a complete file that reads back as the defaults
    path.write_text(printed(capsys))
    expected = TrainConfig()
    expected.run.out = ""
    assert read_config_file(path) == expected


def test_options_given_with_a_file_override_it(tmp_path, capsys):
    path = tmp_path / "cfg.yaml"
    path.write_text("data:\n  shards: [x.tar]\n  batch_size: 16\nrun:\n  epochs: 3\n"
                    "  out: runs/a\noptim:\n  lr: 1e-3\n")
    assert parse_config_text(path.read_text(), "f")["optim"]["lr"] == "1e-3"  # YAML 1.1
    config = read_config_file(path)
    assert config.optim.lr == 0.001 and config.data.batch_size == 16
    text = printed(capsys, "--config", str(path), "--batch-size", "8", "--steps", "5", "y.tar")
    again = config_from_mapping(parse_config_text(text, "printed"), "printed")
    assert again.data.batch_size == 8 and again.data.shards == ["y.tar"]
    assert (again.run.steps, again.run.epochs, again.run.out) == (5, None, "runs/a")
    assert again.data.image_size == 224  # neither file nor flag: the default


def test_a_run_folders_config_json_is_the_run_configuration(tmp_path, capsys):
    shards = write_shards(tmp_path / "tag", "tag", samples=8, shards=1)
    run = tmp_path / "run"
    assert main([str(shards[0]), "--out", str(run), "--steps", "2", *TINY]) == 0
    saved = run / "config.json"
    checkpoint = torch.load(run / "checkpoint.pt", weights_only=True)
    assert read_config_file(saved) == TrainConfig.from_dict(checkpoint["config"])
    # the same run again, elsewhere: the same configuration but its folder
    assert main(["--config", str(saved), "--out", str(tmp_path / "again")]) == 0
    first, second = (json.loads((d / "config.json").read_text()) for d in (run, tmp_path / "again"))
    assert first["run"].pop("out") != second["run"].pop("out") and first == second
    # without --out it is the run itself, which a new run must not overwrite
    assert main(["--config", str(saved)]) == 1
    assert "already holds a run: continue it with --resume" in one_line(capsys)


@pytest.mark.parametrize("text, message", [
    ("data:\n  batchsize: 8\n  shards: [a.tar]\nwhat: 1\n", "unknown keys data.batchsize, what"),
    ("batch_size: 8\n", "unknown keys batch_size (under data:?)"),
    ("data:\n  batch_size: 1\n", "data.batch_size: 1 is not in the range x>=2"),
    ("data:\n  batch_size: '64'\n", "data.batch_size: '64' is not of type int"),
    ("objective:\n  objective: both\n", "objective.objective: 'both' is not one of mvitac"),
    ("optim:\n  lr: .nan\n", "optim.lr: nan is not a finite number"),
    ("data: [1, 2]\n", "data must hold its fields"),
    ("- a\n- b\n", "holds a list, not the sections data, model"),
    ("data: {shards: [a.tar]\n", "not YAML"),
])
def test_a_wrong_config_file_is_one_line_naming_the_key(tmp_path, capsys, text, message):
    path = tmp_path / "cfg.yaml"
    path.write_text(text)
    assert main(["--config", str(path), "--print-config"]) == 1
    error = one_line(capsys)
    assert message in error and str(path) in error


def test_json_files_and_resume_with_a_file(tmp_path, capsys):
    path = tmp_path / "cfg.json"
    path.write_text(json.dumps({"optim": {"eps": 1e-07}, "run": {"steps": 3}}))
    assert read_config_file(path).optim.eps == 1e-7  # JSON's 1e-07 is YAML 1.1's string
    path.write_text("{not json")
    assert main(["--config", str(path), "--print-config"]) == 1
    assert "not JSON" in one_line(capsys)
    run = tmp_path / "run"
    run.mkdir()
    (run / "checkpoint.pt").write_bytes(b"")
    assert main(["--resume", str(run), "--config", str(path)]) == 2
    assert "--config cannot be given with --resume" in capsys.readouterr().err


def test_a_file_without_shards_asks_for_them(tmp_path, capsys):
    path = tmp_path / "cfg.yaml"
    path.write_text("run:\n  steps: 2\n")
    assert main(["--config", str(path), "--out", str(tmp_path / "r")]) == 2
    assert "give the SHARDS to train on (or set it in the --config file)" in capsys.readouterr().err
