"""An output path the system refuses (here: below a file, which root cannot write either) is one
error line naming it in every command, not a traceback."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from mvitac.cli.main import main as mvitac_command
from mvitac.cli.probe import main as probe_command
from mvitac.cli.train import command as train_command
from shard_helpers import convert_tag


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return convert_tag(tmp_path_factory.mktemp("oserr"))


def test_an_output_below_a_file_is_one_line_in_every_command(dataset, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    below = blocker / "out"
    shards = str(dataset / "by_video" / "train-*.tar")
    commands = {
        "synth tag": (mvitac_command, ["synth", "tag", str(below), "--videos", "2", "--frames", "60"]),
        "synth calandra": (mvitac_command, ["synth", "calandra", str(below), "--files", "1",
                                            "--grasps", "1"]),
        "demo": (mvitac_command, ["demo", str(below), "--quick"]),
        "train": (train_command, [shards, "--out", str(below), "--steps", "1", "--batch-size", "4",
                                  "--image-size", "32", "--backbone", "tiny", "--init", "random",
                                  "--device", "cpu", "--workers", "0", "--no-progress"]),
        "probe": (probe_command, ["--encoders", "random", "--arch", "tiny", "--train", shards,
                                  "--test", str(dataset / "by_video" / "test-*.tar"), "--task",
                                  "material", "--out", str(below), "--seeds", "0", "--epochs", "1",
                                  "--workers", "0", "--image-size", "32", "--no-cache", "--device",
                                  "cpu", "--batch-size", "8"]),
    }
    for name, (command, args) in commands.items():
        result = CliRunner().invoke(command, args)
        assert result.exit_code == 1, (name, result.output)
        assert isinstance(result.exception, SystemExit), (name, result.exception)
        last = result.output.strip().splitlines()[-1]
        assert last.startswith("Error: ") and "a-file" in last and "Not a directory" in last, (
            name, result.output)
