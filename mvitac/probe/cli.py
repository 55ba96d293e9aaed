"""``mvitac-probe``: the command line of the probe; it only builds a ProbeConfig."""

from __future__ import annotations

import click

from .config import ProbeConfig, ProbeError
from .tasks import MODALITIES, TASKS


def parse_seeds(ctx, param, value: str) -> list[int]:
    try:
        seeds = [int(s) for s in value.split(",") if s.strip()]
    except ValueError:
        raise click.BadParameter(f"expected comma-separated integers, got {value!r}") from None
    if not seeds:
        raise click.BadParameter("give at least one seed")
    return seeds


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--encoders", required=True,
              help="RUN_DIR/encoders.pt from mvitac-train (or RUN_DIR), or 'random' / 'imagenet' "
                   "(no pre-training).")
@click.option("--train", "train", multiple=True, required=True,
              help="Training shards (paths, folders, globs, brace patterns); repeatable.")
@click.option("--test", "test", multiple=True, required=True, help="Test shards; repeatable.")
@click.option("--task", type=click.Choice(list(TASKS)), required=True)
@click.option("--modality", type=click.Choice(MODALITIES), default="tactile", show_default=True)
@click.option("--out", type=click.Path(file_okay=False), required=True,
              help="Folder for results.json.")
@click.option("--seeds", default="0,1,2", show_default=True, callback=parse_seeds,
              help="Comma-separated classifier seeds; the table reports mean ± std.")
@click.option("--epochs", type=click.IntRange(1), default=60, show_default=True)
@click.option("--lr", type=click.FloatRange(min=0, min_open=True), default=1e-4, show_default=True)
@click.option("--batch-size", type=click.IntRange(1), default=256, show_default=True)
@click.option("--dropout", type=click.FloatRange(0, 1, max_open=True), default=0.2, show_default=True)
@click.option("--image-size", type=click.IntRange(8), default=None,
              help="Center-crop size of the test transform (resize = size·256/224) [default: the "
                   "size the encoders were trained at, recorded in encoders.pt; 224 for random / "
                   "imagenet]. A different size is used, with a warning.")
@click.option("--val-fraction", type=click.FloatRange(0, 1, min_open=True, max_open=True),
              default=None, help="Carve this fraction of train, by episode, as validation and "
                                 "select the epoch on it; without it the final epoch is reported.")
@click.option("--supervised", is_flag=True,
              help="Train ResNet-18(s) end to end with labels (initialised from --encoders).")
@click.option("--method", default=None, help="Row label in the report [default: from the encoders].")
@click.option("--cache-dir", type=click.Path(file_okay=False), default=None,
              help="Feature cache [default: $MVITAC_FEATURE_CACHE or ~/.cache/mvitac/features].")
@click.option("--no-cache", is_flag=True, help="Extract features without reading or writing the cache.")
@click.option("--arch", type=click.Choice(["resnet18", "tiny"]), default="resnet18", show_default=True,
              help="Backbone of --encoders random/imagenet ('tiny' is for tests).")
@click.option("--encoder-seed", type=int, default=0, show_default=True,
              help="Seed of the weights of --encoders random.")
@click.option("--device", default="auto", show_default=True, help="auto, cpu or cuda[:N].")
@click.option("--workers", type=click.IntRange(0), default=2, show_default=True,
              help="DataLoader workers decoding images.")
@click.option("--extract-batch-size", type=click.IntRange(1), default=64, show_default=True)
@click.option("--quiet", is_flag=True, help="No progress bars.")
def main(encoders, train, test, task, modality, out, seeds, epochs, lr, batch_size, dropout,
         image_size, val_fraction, supervised, method, cache_dir, no_cache, arch, encoder_seed,
         device, workers, extract_batch_size, quiet) -> None:
    """Probe frozen encoders on one task: features once (cached), a linear classifier per seed,
    top-1 / per-class / chance on the test set, written to OUT/results.json."""
    from .run import RESULTS, probe

    config = ProbeConfig(
        encoders=encoders, train=list(train), test=list(test), task=task, modality=modality,
        out=out, seeds=seeds, epochs=epochs, lr=lr, batch_size=batch_size, dropout=dropout,
        image_size=image_size, val_fraction=val_fraction, supervised=supervised, method=method,
        cache_dir="" if no_cache else cache_dir, arch=arch, encoder_seed=encoder_seed,
        device=device, workers=workers, extract_batch_size=extract_batch_size, progress=not quiet)
    try:
        results = probe(config)
    except (ProbeError, FileNotFoundError) as exc:  # e.g. shards of an unfinished conversion
        raise click.ClickException(str(exc)) from None
    acc = results["accuracy"]
    click.echo(f"{results['method']} | {modality} | {task}: top-1 {100 * acc['mean']:.1f} "
               f"± {100 * acc['std']:.1f} % over {acc['n']} seed(s); chance "
               f"{100 * results['chance']['rate']:.1f} %; {results['test']['count']} test samples "
               f"({sum(results['test']['excluded'].values())} excluded)")
    click.echo(f"epoch selection: {results['epoch_selection']}")
    click.echo(f"results: {out}/{RESULTS}")


if __name__ == "__main__":
    main()
