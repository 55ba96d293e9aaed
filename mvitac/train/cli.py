"""The ``mvitac-train`` command: builds a ``TrainConfig`` from options and calls ``train``."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import click
from click.core import ParameterSource

from ..encoders import EncoderLoadError
from ..model import BACKBONES, OBJECTIVES, InitError
from .checkpoint import CHECKPOINT, load_checkpoint
from .config import DataConfig, ModelConfig, ObjectiveConfig, OptimConfig, RunConfig, TrainConfig
from .data import DataError
from .loop import ConfigError, NonFiniteLossError, train

# What may be given with --resume: SHARDS (for data that moved: same shards, new place) and options
# that leave the model and objective alone. --steps/--epochs extend a run (the lr/momentum schedules
# stretch to the new end); --workers, --checkpoint-every and --device keep the data but change its
# random order, so an exact continuation keeps them (docs/training.md).
RESUMABLE = {"shards", "steps", "epochs", "workers", "device", "compile", "log_every",
             "checkpoint_every", "progress"}
USER_ERRORS = (ConfigError, InitError, EncoderLoadError, DataError, NonFiniteLossError,
               FileNotFoundError)


def _config_from_options(o: dict) -> TrainConfig:
    return TrainConfig(
        data=DataConfig(shards=list(o["shards"]), image_size=o["image_size"],
                        batch_size=o["batch_size"], shuffle_buffer=o["shuffle_buffer"],
                        workers=o["workers"], grayscale_p=o["grayscale_p"],
                        augment_on=o["augment_on"], allow_test_shards=o["allow_test_shards"]),
        model=ModelConfig(backbone=o["backbone"], init=o["init"], sync_bn=o["sync_bn"]),
        objective=ObjectiveConfig(objective=o["objective"], lambda_inter=o["lambda_inter"],
                                  temperature=o["temperature"]),
        optim=OptimConfig(lr=o["lr"], weight_decay=o["weight_decay"], schedule=o["schedule"],
                          warmup_steps=o["warmup_steps"], momentum=o["momentum"],
                          momentum_schedule=o["momentum_schedule"]),
        run=RunConfig(out=str(o["out"]), steps=o["steps"], epochs=o["epochs"],
                      checkpoint_every=o["checkpoint_every"], log_every=o["log_every"],
                      seed=o["seed"], device=o["device"], compile=o["compile"], amp=o["amp"],
                      progress=o["progress"]),
    )


def _resumed_config(ctx: click.Context, run_dir: Path, o: dict) -> TrainConfig:
    path = run_dir / CHECKPOINT
    if not path.is_file():
        raise click.UsageError(f"--resume {run_dir}: no {CHECKPOINT} there")
    try:
        config = TrainConfig.from_dict(load_checkpoint(path)["config"])
    except (ValueError, RuntimeError, KeyError) as exc:
        raise click.ClickException(f"{path}: cannot read the run's config ({exc})") from None
    given = {name for name in o if ctx.get_parameter_source(name) == ParameterSource.COMMANDLINE}
    fixed = sorted(given - RESUMABLE - {"resume"})
    if fixed:
        raise click.UsageError(f"{', '.join(_flag(n) for n in fixed)} cannot change when resuming "
                               f"(the run's own settings are used); only "
                               f"{', '.join(_flag(n) for n in sorted(RESUMABLE))} may")
    run = config.run
    for name in given & RESUMABLE:
        if name == "workers":
            config.data.workers = o[name]
        elif name == "shards":
            config.data.shards = list(o[name])
        else:
            setattr(run, name, o[name])
    if "steps" in given:
        run.epochs = None
    if "epochs" in given:
        run.steps = None
    run.out = str(run_dir)
    return config


def _flag(name: str) -> str:
    return "SHARDS" if name == "shards" else "--" + name.replace("_", "-")


def _check_init(value: str) -> str:
    if value in ("imagenet", "random") or os.path.isfile(value):
        return value
    raise click.BadParameter(f"{value!r} is neither imagenet, random nor an encoders.pt file",
                             param_hint="--init")


@click.command(context_settings={"help_option_names": ["-h", "--help"], "show_default": True})
@click.argument("shards", nargs=-1)
@click.option("--out", type=click.Path(file_okay=False, path_type=Path),
              help="Run folder: checkpoint.pt, encoders.pt, metrics.jsonl, loss_curve.png.")
@click.option("--resume", type=click.Path(file_okay=False, exists=True, path_type=Path),
              help="Continue the run in this folder with its own settings.")
@click.option("--steps", type=int, help="Total optimiser steps (or give --epochs).")
@click.option("--epochs", type=float, help="Passes over the shards' samples (local shards only).")
@click.option("--batch-size", default=256, help="Samples per step and rank.")
@click.option("--image-size", default=224, help="Crop size; the resize before it scales as 256/224.")
@click.option("--workers", default=4, help="DataLoader workers per rank.")
@click.option("--shuffle-buffer", default=1000, help="Samples in the shuffle buffer.")
@click.option("--allow-test-shards", is_flag=True,
              help="Train even on shards of a test split (e.g. test-000000.tar); refused by "
                   "default because the probe would then evaluate on pre-training data.")
@click.option("--grayscale-p", type=float, default=None,
              help="Grayscale probability [default: 0.2, 0 for 6-channel grasp data].")
@click.option("--augment-on", type=click.Choice(["auto", "workers", "device"]), default="auto",
              help="Make the random views per sample in the DataLoader workers (torchvision), or "
                   "batched on the device; auto: device on CUDA, workers on CPU.")
@click.option("--objective", type=click.Choice(OBJECTIVES), default="mvitac",
              help="mvitac: L_vv + L_tt + λ(L_vt + L_tv); inter: L_vt + L_tv; intra: L_vv + L_tt.")
@click.option("--lambda-inter", default=1.0, help="Weight of the inter-modal terms.")
@click.option("--temperature", default=0.07, help="InfoNCE temperature τ.")
@click.option("--backbone", type=click.Choice(BACKBONES), default="resnet18",
              help="resnet18 (the paper's); tiny is a small CNN for tests.")
@click.option("--init", "init", default="imagenet", callback=lambda c, p, v: _check_init(v),
              help="imagenet | random | PATH of an encoders.pt.")
@click.option("--sync-bn/--no-sync-bn", default=None,
              help="SyncBatchNorm across ranks [default: on when more than one rank runs on "
                   "CUDA; off, with a warning, on CPU/gloo].")
@click.option("--lr", default=1e-3, help="Peak learning rate (Adam).")
@click.option("--weight-decay", default=0.0)
@click.option("--schedule", type=click.Choice(["cosine", "constant"]), default="cosine",
              help="Learning-rate schedule after warmup.")
@click.option("--warmup-steps", default=0)
@click.option("--momentum", default=0.99, help="EMA momentum m of the key encoders.")
@click.option("--momentum-schedule", type=click.Choice(["constant", "cosine"]), default="constant",
              help="cosine: m rises to 1 at the last step.")
@click.option("--checkpoint-every", default=500, help="Steps between checkpoints.")
@click.option("--log-every", default=10, help="Steps between metrics.jsonl records.")
@click.option("--seed", default=0)
@click.option("--device", type=click.Choice(["auto", "cpu", "cuda"]), default="auto")
@click.option("--compile/--no-compile", default=False, help="torch.compile the model.")
@click.option("--amp", type=click.Choice(["auto", "bf16", "off"]), default="auto",
              help="auto: bf16 autocast on CUDA, off on CPU.")
@click.option("--progress/--no-progress", default=True, help="Show the progress bar.")
@click.pass_context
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
    except USER_ERRORS as exc:
        raise click.ClickException(_one_line(exc)) from None
    if int(os.environ.get("RANK", 0)) == 0:
        loss = "n/a" if result.final_loss is None else f"{result.final_loss:.4f}"
        click.echo(f"trained {result.steps} steps, final loss {loss}; wrote {result.encoders}")


def _one_line(exc: Exception) -> str:
    # errors raised in a DataLoader worker arrive wrapped with the worker's traceback
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    if not lines:
        return exc.__class__.__name__
    prefix = f"{exc.__class__.__module__}.{exc.__class__.__name__}: "
    return lines[-1].removeprefix(prefix)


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
