"""``mvitac publish DATASET_DIR DEST``: upload a converted dataset folder and verify the copy."""

from __future__ import annotations

from pathlib import Path

import click
from tqdm import tqdm

from ..shards.publish import CALANDRA_FLAG, publish
from .errors import one_line_errors
from .options import progress_option


@click.command("publish")
@click.argument("dataset_dir", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.argument("dest")
@click.option(CALANDRA_FLAG, "accept_calandra_licence", is_flag=True,
              help="Publish Calandra shards although their licence (CC BY-NC-ND 4.0) limits "
                   "redistribution: you confirm that DEST is a place the licensors allow (e.g. "
                   "a private bucket of your own group, non-commercial).")
@progress_option
@one_line_errors
def publish_command(dataset_dir: Path, dest: str, accept_calandra_licence: bool,
                    progress: bool) -> None:
    """Upload DATASET_DIR (OUT/<dataset>) to DEST and verify the copy against its manifest.

    DEST is s3://BUCKET/PATH, gs://BUCKET/PATH or hf://datasets/USER/REPO[/PATH] (the s3, gcs
    and hf extras of mvitac; credentials and endpoint from the usual environment, e.g.
    AWS_ENDPOINT_URL, HF_TOKEN). The shards, wids indexes, README.md and croissant.json are
    uploaded, every shard read back and checked (size and sha256), and manifest.json uploaded
    last, so that DEST is a dataset folder only once it is complete. A rerun uploads only what is
    missing; a DEST holding another dataset is refused. The card, croissant.json and indexes must
    match the manifest ('mvitac index' writes them)."""
    with tqdm(desc="uploading", unit="B", unit_scale=True, disable=not progress) as bar:
        result = publish(dataset_dir, dest, accept_calandra_licence=accept_calandra_licence,
                         progress=bar.update)
    click.echo(f"{dataset_dir} -> {result.dest}: {result.uploaded} files uploaded "
               f"({result.bytes:,} bytes), {result.kept} already there; {result.verified} files "
               "verified against the manifest")
