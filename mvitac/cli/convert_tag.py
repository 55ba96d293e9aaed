"""``mvitac-convert tag``: the click command (mounted by ``mvitac/cli/convert.py``)."""

from __future__ import annotations

from pathlib import Path

import click

from ..converters.options import ConvertOptions
from ..converters.reporter import Reporter
from ..converters.tag.convert import SOURCES, SPLIT_SETS, convert_tag
from .convert_support import common_options


class SplitSetChoice(click.Choice):
    """The folder's spelling (by_video) is the option's; by-video is accepted too."""

    def convert(self, value, param, ctx):
        return super().convert(str(value).replace("-", "_"), param, ctx)


@click.command("tag", context_settings={"help_option_names": ["-h", "--help"], "show_default": True})
@click.argument("raw_root", type=click.Path(path_type=Path))
@click.argument("out", type=click.Path(file_okay=False, path_type=Path))
@click.option("--splits", "split_dir", type=click.Path(path_type=Path), default=None,
              show_default="the official lists shipped with mvitac",
              help="Folder with train.txt, test.txt, train_rough.txt, test_rough.txt in the "
                   "official format; files that differ from the shipped ones are named in the "
                   "output and the manifest.")
@click.option("--source", type=click.Choice(SOURCES), default="auto", show_default=True,
              help="Read video.mp4/gelsight.mp4, or the extracted video_frame/ and "
                   "gelsight_frame/ JPEGs (passed through untouched); auto uses the folders "
                   "where both exist.")
@click.option("--split-set", type=SplitSetChoice(tuple(SPLIT_SETS)), default="all",
              show_default=True,
              help="official (the authors' lists), by_video (leakage-free; by-video works too), "
                   "or all.")
@common_options
def tag_command(raw_root: Path, out: Path, split_dir: Path | None, source: str, split_set: str,
                opts: ConvertOptions, reporter: Reporter) -> None:
    """Convert the raw Touch-and-Go folder RAW_ROOT (touch_and_go/) into shards under OUT/tag/."""
    convert_tag(raw_root, out, split_dir, source=source, split_set=split_set, opts=opts,
                reporter=reporter)
