"""``mvitac-convert calandra RAW_DIR OUT --split mvitac-40|objects``."""

from __future__ import annotations

from pathlib import Path

import click

from mvitac.shards.schema import CALANDRA_PHASES

from ..converters.calandra.convert import convert_calandra
from ..converters.calandra.splits import SPLIT_NAMES
from ..converters.options import ConvertOptions
from ..converters.reporter import Reporter
from .convert_support import common_options


def parse_phases(ctx, param, value: str) -> tuple[str, ...]:
    phases = tuple(p.strip() for p in value.split(",") if p.strip())
    unknown = [p for p in phases if p not in CALANDRA_PHASES]
    if unknown or not phases:
        raise click.BadParameter(f"{', '.join(unknown) or 'none given'}; choose from "
                                 f"{','.join(CALANDRA_PHASES)}")
    if len(set(phases)) != len(phases):
        raise click.BadParameter(f"{value!r} names a phase twice")
    return tuple(p for p in CALANDRA_PHASES if p in phases)


@click.command("calandra", context_settings={"help_option_names": ["-h", "--help"], "show_default": True})
@click.argument("raw_dir", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.argument("out", type=click.Path(file_okay=False, path_type=Path))
@click.option("--split", required=True, type=click.Choice(SPLIT_NAMES),
              help="mvitac-40: MViTac's 40 objects (32 train / 8 test); objects: all 105 objects, "
                   "object-wise. Grasps of objects outside the split are excluded and counted.")
@click.option("--phases", default=",".join(CALANDRA_PHASES), show_default=True,
              callback=parse_phases, help="Comma-separated phases to convert; each becomes its "
              "own splits (train_during, test_during, ...).")
@common_options
def calandra_command(raw_dir: Path, out: Path, split: str, phases: tuple[str, ...],
                     opts: ConvertOptions, reporter: Reporter) -> None:
    """Convert Calandra "Feeling of Success" files (RAW_DIR/*.h5) into shards in OUT/calandra.

    One sample per grasp and phase: vision.jpg (kinectA_rgb), tactile_left.jpg (gelsightA),
    tactile_right.jpg (gelsightB) and a json with object, success, file, index and phase.
    Shards: OUT/calandra/<split>/<train|test>_<phase>-NNNNNN.tar."""
    convert_calandra(raw_dir, out, split=split, phases=phases, opts=opts, reporter=reporter)
