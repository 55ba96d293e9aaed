"""``mvitac synth tag|calandra``: the click commands over the synthetic dataset writers."""

from __future__ import annotations

from pathlib import Path

import click

from ..synthetic.calandra import COMPRESSIONS, generate_calandra
from ..synthetic.tag import generate_tag
from .errors import one_line_errors


def _parse_size(ctx, param, value: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"{value!r} is not WIDTHxHEIGHT, e.g. 128x96") from None
    if width < 16 or height < 16:
        raise click.BadParameter("width and height must be at least 16 pixels")
    return width, height


@click.command("tag", context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("out", type=click.Path(file_okay=False, path_type=Path))
@click.option("--videos", type=click.IntRange(min=2), default=12, show_default=True,
              help="Number of videos (scenes).")
@click.option("--frames", type=click.IntRange(min=60), default=150, show_default=True,
              help="Frames per video (some streams are a few frames shorter).")
@click.option("--size", callback=_parse_size, default="128x96", show_default=True,
              help="Frame size WIDTHxHEIGHT (the real data is 640x480).")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True)
@click.option("--extract-frames", is_flag=True,
              help="Also write video_frame/ and gelsight_frame/ JPEGs, as the authors' "
                   "extraction script would.")
@one_line_errors
def tag_command(out: Path, videos: int, frames: int, size: tuple[int, int], seed: int,
                extract_frames: bool) -> None:
    """Write a synthetic raw Touch-and-Go tree to OUT/touch_and_go and its official-format split
    files to OUT/tag_splits."""
    width, height = size
    raw, split_dir = generate_tag(out, videos=videos, frames=frames, width=width, height=height,
                                  seed=seed, extract_frames=extract_frames, progress=True)
    click.echo(f"raw Touch-and-Go: {raw}\nsplit files:      {split_dir}")


@click.command("calandra", context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("out", type=click.Path(file_okay=False, path_type=Path))
@click.option("--files", default=3, show_default=True, type=click.IntRange(1, 999),
              help="Number of calandra_corl2017_NNN.h5 files.")
@click.option("--grasps", "grasps_per_file", default=14, show_default=True,
              type=click.IntRange(1, 255), help="Grasps per file (deepdish stores <256 as groups).")
@click.option("--real-size", is_flag=True,
              help="Real image sizes (GelSight 960x1280, Kinect 293x807) instead of small ones.")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0))
@click.option("--compression", type=click.Choice(COMPRESSIONS), default="zlib", show_default=True,
              help="HDF5 compression as deepdish writes it (blosc was deepdish's old default).")
@one_line_errors
def calandra_command(out: Path, files: int, grasps_per_file: int, real_size: bool, seed: int,
                     compression: str) -> None:
    """Write synthetic raw Calandra grasping files into OUT."""
    paths = generate_calandra(out, files=files, grasps_per_file=grasps_per_file,
                              real_size=real_size, seed=seed, compression=compression)
    click.echo(f"wrote {len(paths)} files, {files * grasps_per_file} grasps, into {out}")
