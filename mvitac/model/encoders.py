"""``encoders.pt``: the pre-trained vision and tactile backbones, for the probe and other projects.

A plain dict of state dicts and metadata, loadable with ``torch.load(path, weights_only=True)``::

    {"format": 1, "meta": {"arch": "resnet18", "vision_channels": 3, "tactile_channels": 6,
                           "feature_dim": 512, ...},
     "vision": {<resnet18 state dict without fc>}, "tactile": {...}}

``load_encoders`` is strict: missing or unexpected keys stop with an error that names them (the
published MViTac probe loaded with ``strict=False`` and silently evaluated random weights).
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from ..errors import EncoderLoadError, InitError
from ..runtime.durable import save_torch
from .backbones import build_backbone, imagenet_backbone

ENCODERS_FORMAT = 1
MODALITIES = ("vision", "tactile")
REQUIRED_META = ("arch", "vision_channels", "tactile_channels")


def save_encoders(path: Path, vision: nn.Module, tactile: nn.Module, meta: dict) -> Path:
    """Write both backbones' state dicts atomically and durably. ``meta`` must name ``arch`` and the channel
    counts; anything else json-like (step, objective, image size, ...) is kept as given."""
    missing = [k for k in REQUIRED_META if k not in meta]
    if missing:
        raise ValueError(f"encoders meta lacks {', '.join(missing)}")
    payload = {
        "format": ENCODERS_FORMAT,
        "meta": {**meta, "feature_dim": vision.out_dim},
        "vision": {k: v.detach().cpu() for k, v in vision.state_dict().items()},
        "tactile": {k: v.detach().cpu() for k, v in tactile.state_dict().items()},
    }
    return save_torch(payload, Path(path), "encoders")


def _load_strict(module: nn.Module, state: dict, what: str) -> None:
    expected, given = set(module.state_dict()), set(state)
    missing, unexpected = sorted(expected - given), sorted(given - expected)
    if missing or unexpected:
        raise EncoderLoadError(f"{what}: missing keys {missing[:8]}{' ...' if len(missing) > 8 else ''}"
                               f", unexpected keys {unexpected[:8]}"
                               f"{' ...' if len(unexpected) > 8 else ''}")
    try:
        module.load_state_dict(state, strict=True)
    except RuntimeError as exc:  # shape mismatches
        raise EncoderLoadError(f"{what}: {str(exc).splitlines()[-1].strip()}") from None


def load_encoders(path: Path, map_location: str | torch.device = "cpu"
                  ) -> tuple[nn.Module, nn.Module, dict]:
    """(vision backbone, tactile backbone, meta) from an encoders.pt, both in ``eval()`` mode.
    Raises ``EncoderLoadError`` for anything but an exact match."""
    path = Path(path)
    if not path.is_file():
        raise EncoderLoadError(f"no encoders file at {path}")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # not a torch file, or one that needs unsafe unpickling
        raise EncoderLoadError(f"{path}: not a loadable encoders file ({exc.__class__.__name__})") from None
    if isinstance(payload, dict) and {"online", "momentum", "optimizer"} <= set(payload):
        raise EncoderLoadError(f"{path}: a training checkpoint (checkpoint.pt), not encoders: pass "
                               f"the encoders.pt beside it ({path.parent / 'encoders.pt'})")
    if not isinstance(payload, dict) or payload.get("format") != ENCODERS_FORMAT:
        raise EncoderLoadError(f"{path}: not an mvitac encoders file (format "
                               f"{payload.get('format') if isinstance(payload, dict) else None!r}, "
                               f"expected {ENCODERS_FORMAT})")
    meta = payload.get("meta", {})
    missing = [k for k in REQUIRED_META if k not in meta] + [m for m in MODALITIES if m not in payload]
    if missing:
        raise EncoderLoadError(f"{path}: incomplete encoders file (missing {', '.join(missing)})")
    backbones = []
    for modality in MODALITIES:
        net = build_backbone(meta["arch"], meta[f"{modality}_channels"])
        _load_strict(net, payload[modality], f"{path} [{modality}]")
        backbones.append(net.eval())
    return backbones[0], backbones[1], dict(meta)


def initial_backbone(init: str, arch: str, in_channels: int, modality: str) -> nn.Module:
    """A backbone for ``init`` = "random", "imagenet" or the path of an exported encoders.pt
    (``modality`` = "vision" or "tactile" picks which of its two backbones)."""
    if init == "random":
        return build_backbone(arch, in_channels)
    if init == "imagenet":
        if arch != "resnet18":
            raise InitError(f"--init imagenet needs the resnet18 backbone, not {arch!r}")
        return imagenet_backbone(in_channels)
    vision, tactile, meta = load_encoders(init)
    backbone = vision if modality == "vision" else tactile
    channels = meta[f"{modality}_channels"]
    if meta["arch"] != arch or channels != in_channels:
        raise InitError(f"{init}: its {modality} backbone is {meta['arch']} with {channels} "
                        f"channels, this run needs {arch} with {in_channels}")
    return backbone.train()  # load_encoders hands out eval-mode backbones (for probing)
