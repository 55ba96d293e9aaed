"""The ``mvitac`` command: synthetic raw data, shard validation and inspection."""

from __future__ import annotations

from pathlib import Path

import click

from ..errors import describe_os_error
from ..shards import schema
from ..shards.manifest import read_manifest
from ..shards.resolve import read_dataset_manifest, resolve_split
from .audit import audit_command
from .errors import one_line_errors
from .options import DatasetFolder, progress_option, quiet_alias
from .publish import publish_command
from .synth import calandra_command, tag_command

OTHER_COMMANDS = {"train": "mvitac-train", "probe": "mvitac-probe", "convert": "mvitac-convert"}


class MvitacGroup(click.Group):
    """Points to the separate commands (mvitac-train, ...) instead of a bare 'No such command'."""

    def resolve_command(self, ctx, args):
        if args and args[0] in OTHER_COMMANDS and args[0] not in self.commands:
            ctx.fail(f"'mvitac {args[0]}' is its own command: run '{OTHER_COMMANDS[args[0]]} "
                     f"{' '.join(args[1:])}'".rstrip() + f" (see '{OTHER_COMMANDS[args[0]]} --help')")
        return super().resolve_command(ctx, args)


@click.group(cls=MvitacGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="mvitac")
def main() -> None:
    """mvitac: visuo-tactile self-supervised learning toolkit.

    This command makes synthetic raw datasets, checks and inspects converted shards, merges probe
    results into the paper's tables and runs the demo. Conversion is 'mvitac-convert', training
    'mvitac-train', linear probing 'mvitac-probe'."""


@main.group("synth")
def synth() -> None:
    """Write synthetic raw datasets in the real raw formats (for tests, demos and benchmarks).

    The data carries structure shared by vision and touch, so that pre-training has something to
    learn and a linear probe can beat chance; the generative rules are in docs/synthetic-*.md."""


synth.add_command(tag_command)
synth.add_command(calandra_command)
main.add_command(audit_command)
main.add_command(publish_command)


@main.command("validate")
@click.argument("directory", type=DatasetFolder())
@progress_option
@quiet_alias
@one_line_errors
def validate_command(directory: Path, progress: bool) -> None:
    """Re-read every shard under DIRECTORY and check it against manifest.json.

    DIRECTORY is OUT/<dataset> (holding manifest.json) or OUT (every dataset inside). Checks
    sha256 and sample counts, that every sample has the manifest's fields, that images decode
    (none over 100 megapixels), that keys and members are unique plain names, that every label is
    null or one of the manifest's, that splits declared disjoint share no episode (video or
    object), that the manifest names nothing outside DIRECTORY and that the wids indexes match
    the manifest. DIRECTORY may be a dataset folder's URL (https://, s3://, gs://,
    hf://datasets/...): every shard is read and checked there.
    Exits with status 1 and names every bad shard or sample."""
    from ..shards.validate import find_datasets, unfinished_conversions, validate_dataset

    remote = isinstance(directory, str)
    datasets = [directory] if remote else find_datasets(directory)
    unfinished = [] if remote else unfinished_conversions(directory)
    for folder in unfinished:
        click.echo(f"{folder}: conversion in progress or interrupted (no {schema.MANIFEST} yet): "
                   "rerun it", err=True)
    if not datasets and not unfinished:
        raise click.ClickException(f"no {schema.MANIFEST} in {directory} or its sub-folders")
    bad = len(unfinished)
    for dataset_dir in datasets:
        problems = validate_dataset(dataset_dir, progress=progress)
        if problems:
            bad += len(problems)
            click.echo(f"{dataset_dir}: {len(problems)} problems", err=True)
            for p in problems:
                click.echo(f"  {p}", err=True)
        else:
            click.echo(f"{dataset_dir}: valid")
    if bad:
        raise SystemExit(1)


def _png_path(ctx, param, value: Path | None) -> Path | None:
    """``--sheet`` must name a .png: any other name could be a file of the dataset (a PNG
    written over manifest.json)."""
    if value is not None and value.suffix.lower() != ".png":
        raise click.BadParameter(f"{value}: give a name ending in .png", param_hint="--sheet")
    return value


@main.command("inspect")
@click.argument("directory", type=DatasetFolder(exists=True))
@click.option("--sheet", type=click.Path(dir_okay=False, path_type=Path), default=None,
              callback=_png_path,
              help="Write the contact sheet PNG here (a .png name) "
                   "[default: contact_sheet_<dataset>.png].")
@click.option("-n", "--samples", type=click.IntRange(min=1), default=16, show_default=True,
              help="Samples on the contact sheet (at most the split's).")
@click.option("--split-set", default=None,
              help="Split set for the sheet, e.g. by_video (or by-video) [default: the first].")
@click.option("--split", default=None, help="Split for the sheet [default: the first].")
@one_line_errors
def inspect_command(directory: Path, sheet: Path | None, samples: int, split_set: str | None,
                    split: str | None) -> None:
    """Print a summary of the shards in DIRECTORY (OUT/<dataset>, or its URL) and write a
    contact sheet.

    The summary lists splits, shard and sample counts and label histograms; the contact sheet
    shows vision and tactile images side by side with their labels, for a person to look at."""
    from ..shards.contact_sheet import contact_sheet
    from ..shards.summary import format_summary

    manifest = read_dataset_manifest(directory)
    first = next(manifest.splits(), None)
    if first is None:
        raise click.ClickException(f"{directory}: the manifest lists no split set")
    split_set = manifest.split_set_name(split_set or first[0], directory)
    chosen = resolve_split(directory, split_set,  # before anything is printed
                           split or sorted(manifest.split_sets[split_set].splits)[0], manifest)
    out = sheet or Path(f"contact_sheet_{manifest.dataset}.png")
    try:
        click.echo(format_summary(directory, manifest))
        contact_sheet(directory, manifest, chosen.split_set, chosen.split, samples, out)
    except OSError as e:
        raise click.ClickException(f"cannot write the contact sheet: {describe_os_error(e)}") from None
    shown = min(samples, chosen.count)
    click.echo(f"\ncontact sheet ({chosen.name}, {shown} samples): {out}")


@main.command("index")
@click.argument("directory", type=click.Path(exists=True, file_okay=False, path_type=Path))
@one_line_errors
def index_command(directory: Path) -> None:
    """Write the files readers use beside the shards of DIRECTORY, from its manifest.json.

    DIRECTORY is OUT/<dataset> (holding manifest.json) or OUT (every dataset inside). Writes a wids
    shard index <split-set>/<split>.wids.json per split (map-style random access), README.md,
    the Hugging Face dataset card (configs, features, licence, citations), and croissant.json,
    its Croissant 1.1 metadata (shards with sha256, splits as record sets, licence, citation).
    Conversion writes them all; this is for folders converted by an older mvitac. No shard is
    read. A folder that a conversion is writing is refused (it writes them itself when it
    finishes)."""
    from ..runtime.lock import hold
    from ..shards.card import write_card
    from ..shards.croissant import write_croissant
    from ..shards.validate import find_datasets
    from ..shards.wids_index import write_wids_indexes

    datasets = find_datasets(directory)
    if not datasets:
        raise click.ClickException(f"no {schema.MANIFEST} in {directory} or its sub-folders")
    for dataset_dir in datasets:
        with hold(dataset_dir, "an index by mvitac index", advice="a conversion in progress writes the "
                  "card and indexes itself when it finishes; run 'mvitac index' after it"):
            manifest = read_manifest(dataset_dir)
            indexes = write_wids_indexes(dataset_dir, manifest)  # the manifest checked every name
            card = write_card(dataset_dir, manifest)
            croissant = write_croissant(dataset_dir, manifest)
        click.echo(f"{dataset_dir}: {len(indexes)} wids indexes, {card.name}, {croissant.name}")


@main.command("report", context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("runs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Write results.md and results.json here, the names the demo gives its tables (the "
                   "markdown is printed either way).")
@click.option("--no-paper", is_flag=True, help="Leave out the paper's published numbers.")
@one_line_errors
def report_command(runs: tuple[Path, ...], out: Path | None, no_paper: bool) -> None:
    """Merge probe results (RUN = a results.json or a folder searched for them) into the shape
    of the paper's Table I (material, hard/soft, rough/smooth) and Table II (grasp)."""
    from ..report.tables import build_report, collect_results, render_markdown, write_tables

    report = build_report(collect_results(list(runs)), paper=not no_paper)
    click.echo(render_markdown(report), nl=False)
    if out is not None:
        md, js = write_tables(report, out)
        click.echo(f"\nwritten: {md}, {js}")


@main.command("demo", context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("out", type=click.Path(file_okay=False, path_type=Path), default="demo-out")
@click.option("--quick", is_flag=True,
              help="The reduced version the tests run (20 pre-training steps, 2 seeds; a few "
                   "minutes). It checks the plumbing, not the science.")
@click.option("--ablation", is_flag=True,
              help="Also pre-train and probe the inter-modal-only (SSVTP-style) and intra-modal-only "
                   "objectives (about three times the pre-training time).")
@one_line_errors
def demo_command(out: Path, quick: bool, ablation: bool) -> None:
    """Run the whole pipeline on synthetic data into OUT (an earlier demo output there is
    replaced):
    synthetic raw data → shards → validation and leakage audit → MViTac pre-training (3 seeds)
    → linear probes (fair and paper protocols) against random init (3 weight seeds) →
    results.md with the paper's table layout, each cell a mean over seeds with its 95 %
    interval and each claim a paired comparison with its verdict; loss curves, contact sheets,
    audit.json. The jobs run single-threaded side by side on the usable cores, so the numbers do
    not depend on the machine; the plan and an estimate of the time print first."""
    from ..demo import FULL, QUICK, run_demo

    run_demo(out, QUICK if quick else FULL, ablation)


if __name__ == "__main__":
    main()
