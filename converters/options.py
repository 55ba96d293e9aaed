"""Options every converter shares. Each field is an ``option(…)`` (``mvitac.config_fields``): its
flag and help are spelled here only, and ``cli_support.common_options`` makes the click options
from them, as the trainer's and the probe's commands do from their configs."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from mvitac.config_fields import check_fields, option
from mvitac.errors import OptionError

GIB = 1 << 30


# Fields that change how the work is done, not the shards' bytes (not compared on rerun).
PROCESS_ONLY = ("workers", "strict", "keep_staging", "allow_empty_splits")


MAX_RESIZE = 8192  # far above the largest side of either dataset's raw images (1,280 px)


@dataclass(frozen=True)
class ConvertOptions:
    workers: int = option(1, "Parallel worker processes (one unit of work each: a video or a "
                             "file); a TAG worker's encoder threads use its share of the usable "
                             "cores (cores // workers).", minimum=1)
    num_parts: int = option(1, "Split the work into this many disjoint parts (for a job array).",
                            minimum=1)
    part: int = option(0, "Which part this run converts (0-based); merge parts with "
                          "'mvitac-convert merge'.", minimum=0)
    strict: bool = option(False, "Fail on the first bad input instead of counting it as skipped.")
    resize: int | None = option(None, "Resize images so the short side is this many pixels "
                                      "(default: native).", metavar="SHORT_SIDE",
                                show_default=False, minimum=8, maximum=MAX_RESIZE)
    quality: int = option(95, "JPEG quality for images that are encoded (passed-through JPEGs "
                              "are kept).", minimum=1, maximum=100)
    seed: int = option(0, "Seed of the shuffle that spreads samples across shards.", minimum=0)
    max_count: int = option(1000, "At most this many samples per shard.", flag="--shard-max-count",
                            minimum=1)
    max_bytes: int = option(GIB, "At most this many bytes per shard.", flag="--shard-max-bytes",
                            minimum=1)
    keep_staging: bool = option(False, "Keep the per-unit staging tars after a successful run.")
    allow_empty_splits: bool = option(
        False, "Write the dataset even when a split has no sample (e.g. a partial download); by "
               "default that is an error. A run with no sample at all always fails.")

    def __post_init__(self):
        check_fields(self, OptionError)  # bounds from the metadata above, as on the command line
        if self.part >= self.num_parts:
            raise OptionError(f"--part must be in 0..{self.num_parts - 1} (--num-parts "
                              f"{self.num_parts})")

    def output_options(self) -> dict:
        """Options that change the shards' bytes (recorded in the manifest, compared on rerun);
        workers, staging and strictness only change how the work is done."""
        return {k: v for k, v in asdict(self).items() if k not in PROCESS_ONLY}
