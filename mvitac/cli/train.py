"""The ``mvitac-train`` command: builds a ``TrainConfig`` from options and calls ``train``. The
options are generated from the config's fields (``mvitac.train.config``), where each is spelled."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import click
from click.core import ParameterSource

from ..config_fields import check_fields, cli_fields, flag_of
from ..errors import ConfigError, MvitacError, one_line_message
from ..train.checkpoint import CHECKPOINT, load_checkpoint
from ..train.config import SECTIONS, TrainConfig
from ..train.config_file import config_text, read_config_file
from ..train.loop import train
from .errors import one_line_errors
from .options import build, click_options

# field name -> (its config section, its flag) for every command-line field
FIELDS = {f.name: (section, flag_of(f, spec)) for section, kind in SECTIONS.items()
          for f, spec, _ in cli_fields(kind)}
RESUMABLE = {f.name for kind in SECTIONS.values() for f, spec, _ in cli_fields(kind)
             if spec.resumable}


def _given(ctx: click.Context) -> set[str]:
    """The config fields set on the command line (not by default)."""
    return {name for name in FIELDS if ctx.get_parameter_source(name) == ParameterSource.COMMANDLINE}


def _override(config: TrainConfig, o: dict, given: set[str]) -> None:
    """The command line's values over ``config``'s; --steps and --epochs replace each other."""
    for name in given:
        value = o[name]
        setattr(getattr(config, FIELDS[name][0]), name, list(value) if name == "shards" else value)
    if "steps" in given:
        config.run.epochs = None
    if "epochs" in given:
        config.run.steps = None


def _config_from_options(ctx: click.Context, o: dict) -> TrainConfig:
    """Defaults, then the ``--config`` file, then the options given on the command line."""
    if o["config_file"] is None:
        return TrainConfig(**{section: build(kind, o) for section, kind in SECTIONS.items()})
    config = read_config_file(o["config_file"])
    _override(config, o, _given(ctx))
    return config


def _resumed_config(ctx: click.Context, run_dir: Path, o: dict) -> TrainConfig:
    path = run_dir / CHECKPOINT
    if not path.is_file():
        raise click.UsageError(f"--resume {run_dir}: no {CHECKPOINT} there")
    if o["config_file"] is not None:
        raise click.UsageError("--config cannot be given with --resume (the run's own settings "
                               "are used)")
    try:
        payload = load_checkpoint(path)
    except ValueError as exc:
        raise click.ClickException(str(exc)) from None
    try:
        config = TrainConfig.from_dict(payload["config"])
    except (ValueError, RuntimeError, KeyError, TypeError) as exc:
        raise click.ClickException(f"{path}: cannot read the run's config ({exc!r})") from None
    given = _given(ctx)
    fixed = sorted(given - RESUMABLE)
    if fixed:
        raise click.UsageError(f"{', '.join(FIELDS[n][1] for n in fixed)} cannot change when "
                               f"resuming (the run's own settings are used); only "
                               f"{', '.join(FIELDS[n][1] for n in sorted(RESUMABLE))} may")
    _override(config, o, given)
    config.run.out = str(run_dir)
    return config


def _check_complete(config: TrainConfig) -> None:
    from_file = " (or set it in the --config file)"
    if not config.data.shards:
        raise click.UsageError("give the SHARDS to train on" + from_file)
    if not config.run.out:
        raise click.UsageError("give --out RUN_DIR" + from_file)
    if config.run.steps is None and config.run.epochs is None:
        raise click.UsageError("give --steps or --epochs" + from_file)


def _print_config(config: TrainConfig) -> None:
    for section in SECTIONS:  # what --config would refuse is not printed as if it were fine
        check_fields(getattr(config, section), ConfigError)
    click.echo(config_text(config), nl=False)


@click.command(context_settings={"help_option_names": ["-h", "--help"], "show_default": True})
@click.option("--resume", type=click.Path(file_okay=False, exists=True, path_type=Path),
              help="Continue the run in this folder with its own settings.")
@click.option("--config", "config_file", type=click.Path(dir_okay=False, exists=True,
                                                          path_type=Path),
              help="Read the configuration from this YAML or JSON file (what --print-config "
                   "prints; a run folder's config.json too); options given here override it.")
@click.option("--print-config", is_flag=True,
              help="Print the whole configuration (defaults, --config file, options) as YAML "
                   "for --config, and exit without training.")
@click_options(*SECTIONS.values())
@click.pass_context
@one_line_errors
def command(ctx: click.Context, **options) -> None:
    """Pre-train MViTac encoders on SHARDS (paths, folders, globs, brace patterns or URLs of TAG or
    Calandra shards)."""
    if options["resume"] is not None:
        config = _resumed_config(ctx, options["resume"], options)
    else:
        config = _config_from_options(ctx, options)
        if options["out"] is None and not config.run.out:
            config.run.out = ""
    if options["print_config"]:
        _print_config(config)
        return
    _check_complete(config)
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
