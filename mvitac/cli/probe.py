"""``mvitac-probe``: the command line of the probe; it only builds a ProbeConfig, whose fields
spell the options (``mvitac.probe.config``)."""

from __future__ import annotations

import click

from ..probe.config import ProbeConfig
from .errors import one_line_errors
from .options import build, click_options, quiet_alias


@click.command(context_settings={"help_option_names": ["-h", "--help"], "show_default": True})
@click_options(ProbeConfig)
@click.option("--no-cache", is_flag=True, help="Extract features without reading or writing the cache.")
@quiet_alias
@one_line_errors
def main(no_cache: bool, **options) -> None:
    """Probe frozen encoders on one task: features once (cached), a linear classifier per seed,
    top-1 / per-class / chance on the test set, written to OUT/results.json."""
    from ..probe.run import RESULTS, probe

    config = build(ProbeConfig, options, **({"cache_dir": ""} if no_cache else {}))
    results = probe(config)
    acc = results["accuracy"]
    click.echo(f"{results['method']} | {config.modality} | {config.task}: top-1 "
               f"{100 * acc['mean']:.1f} ± {100 * acc['std']:.1f} % over {acc['n']} seed(s); "
               f"chance {100 * results['chance']['rate']:.1f} %; {results['test']['count']} test "
               f"samples ({sum(results['test']['excluded'].values())} excluded)")
    click.echo(f"protocol: {results['protocol']}; epoch selection: {results['epoch_selection']}")
    if results.get("constant_classifier_seeds"):
        click.echo(f"warning: the classifier ends predicting one class for every sample in "
                   f"{results['constant_classifier_seeds']} of {acc['n']} seed(s)")
    click.echo(f"results: {config.out}/{RESULTS}")


if __name__ == "__main__":
    main()
