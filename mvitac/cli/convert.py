"""``mvitac-convert``: raw datasets → mvitac shards."""

from __future__ import annotations

from pathlib import Path

import click

from ..converters.calandra.convert import merge_extras as calandra_merge_extras
from ..converters.engine import print_summary, skip_log
from ..converters.merge import merge_parts
from .convert_calandra import calandra_command
from .convert_tag import tag_command
from .errors import one_line_errors


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="mvitac")
def main() -> None:
    """Convert raw visuo-tactile datasets into sharded WebDataset tars with published splits.

    Output: OUT/<dataset>/<split-set>/<split>-NNNNNN.tar, OUT/<dataset>/manifest.json and a
    dataset card OUT/<dataset>/README.md. Check the result with 'mvitac validate OUT/<dataset>'.
    """


main.add_command(tag_command)
main.add_command(calandra_command)


@main.command("merge", context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("dataset_dir", type=click.Path(file_okay=False, path_type=Path))
@click.option("--allow-empty-splits", is_flag=True,
              help="Write the merged manifest even when a split has no sample.")
@one_line_errors
def merge_command(dataset_dir: Path, allow_empty_splits: bool) -> None:
    """Merge the part manifests of a job-array conversion (--num-parts N) into manifest.json.

    DATASET_DIR is OUT/<dataset>, where every part wrote manifest.part-III-of-NNN.json."""
    if not dataset_dir.is_dir():
        raise click.ClickException(f"{dataset_dir} is not a folder")
    merged = merge_parts(dataset_dir, {"calandra": calandra_merge_extras}, allow_empty_splits)
    click.echo(f"merged {merged.parts['num_parts']} parts into {dataset_dir / 'manifest.json'}")
    print_summary(merged, skip_log(merged), click.echo)
