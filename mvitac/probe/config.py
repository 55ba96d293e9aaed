"""The probe's configuration: one dataclass, built by the CLI or by code (the demo)."""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path

from ..config_fields import option
from ..errors import DeviceError, ProbeError
from ..model.backbones import BACKBONES
from ..runtime import distributed
from ..runtime.distributed import DEVICE_HELP, device_spec
from ..shards.tasks import MODALITIES, TASKS

PROTOCOLS = ("fair", "paper")
PAPER_EPOCHS, PAPER_LR = 60, 1e-4  # the paper's appendix
# the fair protocol's defaults (mvitac.probe.fair reads them from here)
DEFAULT_EPOCHS, DEFAULT_LR, DEFAULT_VAL_FRACTION = 100, 1e-3, 0.2
L2_GRID = (1e-4, 1e-3, 1e-2, 1e-1, 1.0)


def default_cache_dir() -> Path:
    """``$MVITAC_FEATURE_CACHE``, else ``$XDG_CACHE_HOME/mvitac/features`` (``~/.cache/...``)."""
    if os.environ.get("MVITAC_FEATURE_CACHE"):
        return Path(os.environ["MVITAC_FEATURE_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "mvitac" / "features"


def parse_floats(value: str, flag: str) -> list[float]:
    """``--l2-grid 0.001,0.1`` → [0.001, 0.1] (non-negative, finite, at least one)."""
    try:
        values = [float(v) for v in value.split(",") if v.strip()]
    except ValueError:
        raise ValueError(f"expected comma-separated numbers, got {value!r}") from None
    if not values or any(not math.isfinite(v) or v < 0 for v in values):
        raise ValueError(f"{flag}: give non-negative finite numbers, got {value!r}")
    return values


def parse_seeds(value: str) -> list[int]:
    """``--seeds 0,1,2`` → [0, 1, 2]."""
    try:
        seeds = [int(s) for s in value.split(",") if s.strip()]
    except ValueError:
        raise ValueError(f"expected comma-separated integers, got {value!r}") from None
    if not seeds:
        raise ValueError("give at least one seed")
    if len(set(seeds)) < len(seeds):  # a repeated seed repeats a run: its std would mean nothing
        raise ValueError(f"seed {next(s for s in seeds if seeds.count(s) > 1)} is given twice")
    return seeds


@dataclass
class ProbeConfig:
    """Each field the command line sets is an ``option(…)``: ``mvitac-probe``'s options are
    generated from these (``--no-cache`` is the command line's ``cache_dir=""``)."""

    encoders: str = option(  # an encoders.pt (or the run folder holding it), "random", "imagenet"
        help="RUN_DIR/encoders.pt from mvitac-train (or RUN_DIR), or 'random' / 'imagenet' "
             "(no pre-training).")
    train: list[str] = option(  # shard specs (paths, dirs, globs, braces)
        help="Training shards (paths, folders, globs, brace patterns); repeatable.", multiple=True)
    test: list[str] = option(help="Test shards; repeatable.", multiple=True)
    task: str = option(choices=list(TASKS))  # material | hard_soft | rough_smooth | grasp
    modality: str = option("tactile", choices=MODALITIES)  # tactile | tactile+vision
    out: str | None = option(  # results.json goes here
        None, "Folder for results.json.", folder=True, required=True)
    overwrite: bool = option(  # an existing results.json is refused before anything runs
        False, "Replace an existing OUT/results.json (without it, one is refused before the "
               "probe starts).")
    seeds: list[int] = option(  # classifier seeds
        help="Comma-separated classifier seeds; the table reports mean ± std.",
        factory=lambda: [0, 1, 2], cli_default="0,1,2", value_type=str, parse=parse_seeds)
    protocol: str = option(  # fair (standardised, chosen on validation) | paper (fixed)
        "fair", "fair: features standardised with training statistics, L2 weight and epoch count "
                "chosen on a validation split carved from train by episode, refit on all of train; "
                "paper: the paper's fixed protocol (raw features, Adam, the final epoch).",
        choices=PROTOCOLS)
    epochs: int | None = option(  # None: the protocol's (paper 60; fair: the longest tried, 100)
        None, "Epochs [default: paper 60; fair: the longest epoch count tried, 100].", minimum=1)
    lr: float | None = option(  # None: paper 1e-4, fair 1e-3
        None, "Adam learning rate [default: paper 1e-4; fair 1e-3].", minimum=0, min_open=True)
    batch_size: int = option(256, minimum=1)
    dropout: float = option(  # paper; the fair protocol's classifier has no dropout
        0.2, "Dropout before the linear layer (paper protocol and --supervised).", minimum=0,
        maximum=1, max_open=True)
    l2_grid: list[float] = option(  # the fair protocol's L2 weights to choose from
        help="Comma-separated L2 weights the fair protocol chooses from on validation.",
        factory=lambda: list(L2_GRID), cli_default=",".join(f"{v:g}" for v in L2_GRID),
        value_type=str, parse=lambda v: parse_floats(v, "--l2-grid"))
    image_size: int | None = option(  # None: the encoders' training size (encoders.pt), else 224
        None, "Center-crop size of the test transform (resize = size·256/224) [default: the size "
              "the encoders were trained at, recorded in encoders.pt; 224 for random / imagenet]. "
              "A different size is used, with a warning.", minimum=8,
              maximum=2048)
    val_fraction: float | None = option(  # validation carved from train by episode
        None, "Carve this fraction of train, by episode, as validation [default: fair 0.2; "
              "paper none: the final epoch is reported, else the best validation epoch].",
        minimum=0, maximum=1, min_open=True, max_open=True)
    supervised: bool = option(
        False, "Train ResNet-18(s) end to end with labels (initialised from --encoders).")
    method: str | None = option(  # derived when None
        None, "Row label in the report [default: from the encoders].")
    cache_dir: str | None = option(  # None: default_cache_dir(); "" disables the cache
        None, "Feature cache [default: $MVITAC_FEATURE_CACHE or ~/.cache/mvitac/features].",
        folder=True)
    arch: str = option(  # for random / imagenet encoders
        "resnet18", "Backbone of --encoders random/imagenet ('tiny' is for tests).",
        choices=BACKBONES)
    encoder_seed: int = option(0, "Seed of the weights of --encoders random.")
    device: str = option("auto", DEVICE_HELP, parse=device_spec)
    workers: int = option(2, "DataLoader workers decoding images.", minimum=0)
    extract_batch_size: int = option(64, minimum=1)
    progress: bool = option(True, "Show progress bars (on stderr).",
                            flag="--progress/--no-progress")

    def to_dict(self) -> dict:
        return asdict(self)

    def resolved(self) -> "ProbeConfig":
        """The protocol's defaults filled in (``--supervised`` takes the paper's)."""
        fair = self.protocol == "fair" and not self.supervised
        return dataclasses.replace(
            self,
            epochs=self.epochs or (DEFAULT_EPOCHS if fair else PAPER_EPOCHS),
            lr=self.lr or (DEFAULT_LR if fair else PAPER_LR),
            val_fraction=self.val_fraction or (DEFAULT_VAL_FRACTION if fair else None))

    def resolved_cache_dir(self) -> Path | None:
        if self.cache_dir == "":
            return None
        return Path(self.cache_dir) if self.cache_dir else default_cache_dir()


def resolve_device(device: str):
    """``--device`` (auto, cpu, cuda or cuda:N) → a torch.device; a ProbeError when unusable."""
    try:
        return distributed.resolve_device(device)
    except DeviceError as exc:
        raise ProbeError(str(exc)) from None
