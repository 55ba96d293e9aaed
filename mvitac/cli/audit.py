"""``mvitac audit``: the leakage audit of converted datasets and of the official TAG split files
(``mvitac.audit``)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from .errors import one_line_errors


@click.command("audit", context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("paths", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))
@click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also write the audit as json to this file.")
@click.option("--threshold", type=click.IntRange(0, 256), default=12, show_default=True,
              help="Hamming distance (bits of the 256-bit dHash of a tactile image) at or below "
                   "which a training sample is a near-duplicate of a test sample.")
@one_line_errors
def audit_command(paths: tuple[Path, ...], json_path: Path | None, threshold: int) -> None:
    """Measure how much the test splits of PATH leak into its training splits.

    PATH is a converted dataset (OUT/<dataset>, or OUT holding several) or a folder of the
    official Touch-and-Go split files (train.txt, test.txt, train_rough.txt, test_rough.txt).
    Per split set and train/test pair: the groups (TAG videos, Calandra objects) on both sides,
    for TAG the distance in frames from each test frame to the nearest training frame of its
    video, and the fraction of test samples whose tactile image has a near-duplicate in train
    (perceptual hash); for Calandra the phases of each split, with a warning for every split
    holding 'after' frames (they show the outcome). Split files alone give shared videos and
    frame distances from their lines."""
    from ..audit import audit_paths, format_audit
    from ..shards.tario import write_bytes_atomic

    audit = audit_paths(list(paths), threshold)
    click.echo(format_audit(audit))
    if json_path is not None:
        write_bytes_atomic(json_path, (json.dumps(audit, indent=2) + "\n").encode())
        click.echo(f"\nwritten: {json_path}")
