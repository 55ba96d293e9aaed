"""Options every converter shares. Each field's metadata holds its command-line flag and help,
from which ``cli_support.common_options`` builds the click options (one spelling of each)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields

from .errors import OptionError

GIB = 1 << 30


def _option(default, flag: str, help: str, *, metavar: str | None = None, output: bool = True):
    """A field with its flag; ``output=False``: it changes how the work is done, not the shards."""
    return field(default=default,
                 metadata={"flag": flag, "help": help, "metavar": metavar, "output": output})


@dataclass(frozen=True)
class ConvertOptions:
    workers: int = _option(1, "--workers", "Parallel worker processes (one unit of work each: a "
                           "video or a file).", output=False)
    num_parts: int = _option(1, "--num-parts", "Split the work into this many disjoint parts (for "
                             "a job array).")
    part: int = _option(0, "--part", "Which part this run converts (0-based); merge parts with "
                        "'mvitac-convert merge'.")
    strict: bool = _option(False, "--strict", "Fail on the first bad input instead of counting it "
                           "as skipped.", output=False)
    resize: int | None = _option(None, "--resize", "Resize images so the short side is this many "
                                 "pixels (default: native).", metavar="SHORT_SIDE")
    quality: int = _option(95, "--quality", "JPEG quality for images that are encoded "
                           "(passed-through JPEGs are kept).")
    seed: int = _option(0, "--seed", "Seed of the shuffle that spreads samples across shards.")
    max_count: int = _option(1000, "--shard-max-count", "At most this many samples per shard.")
    max_bytes: int = _option(GIB, "--shard-max-bytes", "At most this many bytes per shard.")
    keep_staging: bool = _option(False, "--keep-staging", "Keep the per-unit staging tars after a "
                                 "successful run.", output=False)
    allow_empty_splits: bool = _option(
        False, "--allow-empty-splits", "Write the dataset even when a split has no sample (e.g. a "
        "partial download); by default that is an error. A run with no sample at all always fails.",
        output=False)

    def __post_init__(self):
        if self.workers < 1:
            raise OptionError("--workers must be at least 1")
        if self.num_parts < 1 or not 0 <= self.part < self.num_parts:
            raise OptionError(f"--part must be in 0..{self.num_parts - 1} (--num-parts "
                              f"{self.num_parts})")
        if self.resize is not None and self.resize < 8:
            raise OptionError("--resize is the short side in pixels (e.g. 256)")
        if not 1 <= self.quality <= 100:
            raise OptionError("--quality must be in 1..100")
        if self.max_count < 1 or self.max_bytes < 1:
            raise OptionError("--shard-max-count and --shard-max-bytes must be positive")

    def output_options(self) -> dict:
        """Options that change the shards' bytes (recorded in the manifest, compared on rerun);
        workers, staging and strictness only change how the work is done."""
        d = asdict(self)
        for f in fields(self):
            if not f.metadata["output"]:
                d.pop(f.name)
        return d
