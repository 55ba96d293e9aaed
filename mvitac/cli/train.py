"""The ``mvitac-train`` command: builds a ``TrainConfig`` from options and calls ``train``. The
options are generated from the config's fields (``mvitac.train.config``), where each is spelled."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import click
from click.core import ParameterSource

from ..config_fields import cli_fields, flag_of
from ..errors import MvitacError, one_line_message
from ..train.checkpoint import CHECKPOINT, load_checkpoint
from ..train.config import SECTIONS, TrainConfig
from ..train.loop import train
from .errors import one_line_errors
from .options import build, click_options

# field name -> (its config section, its flag) for every command-line field
FIELDS = {f.name: (section, flag_of(f, spec)) for section, kind in SECTIONS.items()
          for f, spec, _ in cli_fields(kind)}
RESUMABLE = {f.name for kind in SECTIONS.values() for f, spec, _ in cli_fields(kind)
             if spec.resumable}


def _config_from_options(o: dict) -> TrainConfig:
    return TrainConfig(**{section: build(kind, o) for section, kind in SECTIONS.items()})


def _resumed_config(ctx: click.Context, run_dir: Path, o: dict) -> TrainConfig:
    path = run_dir / CHECKPOINT
    if not path.is_file():
        raise click.UsageError(f"--resume {run_dir}: no {CHECKPOINT} there")
    try:
        payload = load_checkpoint(path)
    except ValueError as exc:
        raise click.ClickException(str(exc)) from None
    try:
        config = TrainConfig.from_dict(payload["config"])
    except (ValueError, RuntimeError, KeyError, TypeError) as exc:
        raise click.ClickException(f"{path}: cannot read the run's config ({exc!r})") from None
    given = {name for name in FIELDS
             if ctx.get_parameter_source(name) == ParameterSource.COMMANDLINE}
    fixed = sorted(given - RESUMABLE)
    if fixed:
        raise click.UsageError(f"{', '.join(FIELDS[n][1] for n in fixed)} cannot change when "
                               f"resuming (the run's own settings are used); only "
                               f"{', '.join(FIELDS[n][1] for n in sorted(RESUMABLE))} may")
    for name in given:
        value = o[name]
        setattr(getattr(config, FIELDS[name][0]), name, list(value) if name == "shards" else value)
    if "steps" in given:
        config.run.epochs = None
    if "epochs" in given:
        config.run.steps = None
    config.run.out = str(run_dir)
    return config


@click.command(context_settings={"help_option_names": ["-h", "--help"], "show_default": True})
@click.option("--resume", type=click.Path(file_okay=False, exists=True, path_type=Path),
              help="Continue the run in this folder with its own settings.")
@click_options(*SECTIONS.values())
@click.pass_context
@one_line_errors
def command(ctx: click.Context, **options) -> None:
    """Pre-train MViTac encoders on SHARDS (paths, folders, globs, brace patterns or URLs of TAG or
    Calandra shards)."""
    if options["resume"] is not None:
        config = _resumed_config(ctx, options["resume"], options)
    else:
        if not options["shards"]:
            raise click.UsageError("give the SHARDS to train on")
        if options["out"] is None:
            raise click.UsageError("give --out RUN_DIR")
        if options["steps"] is None and options["epochs"] is None:
            raise click.UsageError("give --steps or --epochs")
        config = _config_from_options(options)
    try:
        result = train(config, resume=options["resume"] is not None)
    except MvitacError:
        raise
    except RuntimeError as exc:  # torch.OutOfMemoryError on CUDA is one too
        if "allocate" not in str(exc):
            raise
        raise click.ClickException(f"out of memory ({one_line_message(exc)[:120]}): use a smaller "
                                   "--batch-size or --image-size") from None
    if int(os.environ.get("RANK", 0)) == 0:
        loss = "n/a" if result.final_loss is None else f"{result.final_loss:.4f}"
        click.echo(f"trained {result.steps} steps, final loss {loss}; wrote {result.encoders}")


def main(argv: list[str] | None = None) -> int:
    """Run the command line (``argv`` defaults to sys.argv[1:]); returns the exit code."""
    try:
        command.main(args=argv, prog_name="mvitac-train", standalone_mode=False)
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except click.ClickException as exc:
        exc.show()
        return exc.exit_code
    except click.exceptions.Abort:
        click.echo("Aborted!", err=True)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
