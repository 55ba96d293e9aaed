"""One error hierarchy: every error meant for a user derives from MvitacError and lives in
mvitac.errors; every command turns one into one line in one place (mvitac.cli.errors); option
bounds come from the options' metadata for the command line and for library callers alike."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from mvitac import errors
from mvitac.cli.errors import one_line_errors
from mvitac.errors import ConfigError, MvitacError, OptionError, ProbeError

ROOT = Path(__file__).resolve().parents[2]
# Control flow inside one module: caught where raised, never shown to a user.
INTERNAL = {"BadGrasp", "IndexUnavailable"}


def test_every_error_class_in_the_errors_module_derives_from_mvitac_error():
    classes = [c for _, c in inspect.getmembers(errors, inspect.isclass)
               if issubclass(c, Exception) and c.__module__ == errors.__name__]
    assert len(classes) >= 20
    assert [c.__name__ for c in classes if not issubclass(c, MvitacError)] == []


def test_no_exception_class_is_defined_outside_the_errors_module():
    defined = []
    for folder in (ROOT / "mvitac", ROOT / "converters"):
        for path in folder.rglob("*.py"):
            if path == ROOT / "mvitac" / "errors.py":
                continue
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.ClassDef) and any(
                        getattr(b, "id", getattr(b, "attr", "")).endswith(("Error", "Exception"))
                        for b in node.bases):
                    if not node.name.startswith("_") and node.name not in INTERNAL:
                        defined.append(f"{path.relative_to(ROOT)}: {node.name}")
    assert defined == []


def _run(exc: BaseException):
    @click.command()
    @one_line_errors
    def command():
        raise exc

    return CliRunner().invoke(command, [])


def test_a_user_error_from_a_dataloader_worker_is_its_last_line():
    worker = ProbeError("Caught ProbeError in DataLoader worker process 1.\nOriginal Traceback "
                        "(most recent call last):\n  File \"x.py\", line 3\n"
                        "mvitac.errors.ProbeError: sample 'k' lacks tactile.jpg\n")
    result = _run(worker)
    assert result.exit_code == 1
    assert result.output == "Error: sample 'k' lacks tactile.jpg\n"


def test_option_errors_are_usage_errors_and_os_errors_name_the_path(tmp_path):
    result = _run(OptionError("--resize: 9 is not in the range 8<=x<=8"))
    assert result.exit_code == 2 and "Invalid value: --resize: 9" in result.output
    result = _run(PermissionError(13, "Permission denied", str(tmp_path / "out")))
    assert result.exit_code == 1
    assert result.output.strip() == (f"Error: {tmp_path / 'out'}: Permission denied "
                                     "(check the folder's permissions)")
    assert "Traceback" not in result.output


def test_a_programming_error_is_not_hidden():
    result = _run(KeyError("bug"))
    assert isinstance(result.exception, KeyError)


def test_bounds_are_the_same_for_the_command_line_and_for_code(tmp_path):
    from mvitac.cli.train import main
    from mvitac.train import TrainConfig
    from mvitac.train.loop import _check

    config = TrainConfig()
    config.data.shards = ["x.tar"]
    config.data.batch_size = 1  # one sample has no in-batch negative
    with pytest.raises(ConfigError, match=r"^--batch-size: 1 is not in the range x>=2$"):
        _check(config)
    config.data.batch_size, config.optim.momentum = 2, 1.5
    with pytest.raises(ConfigError, match=r"^--momentum: 1\.5 is not in the range 0<=x<=1$"):
        _check(config)
    config.optim.momentum, config.objective.temperature = 0.99, float("nan")
    with pytest.raises(ConfigError, match="--temperature: nan is not a finite number"):
        _check(config)
    # the command line refuses the same value, before anything runs
    assert main(["x.tar", "--out", str(tmp_path / "r"), "--steps", "1", "--batch-size", "1"]) == 2
    assert not (tmp_path / "r").exists()


def test_probe_and_converter_options_are_checked_for_code_callers():
    from mvitac.converters.options import ConvertOptions
    from mvitac.probe import ProbeConfig, probe

    with pytest.raises(ProbeError, match=r"^--epochs: 0 is not in the range x>=1$"):
        probe(ProbeConfig(encoders="random", train=["a.tar"], test=["b.tar"], task="material",
                          epochs=0))
    with pytest.raises(OptionError, match=r"^--quality: 101 is not in the range 1<=x<=100$"):
        ConvertOptions(quality=101)
