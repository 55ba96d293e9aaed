"""MViTac's networks: per modality a backbone with an intra- and an inter-modal projection head,
and momentum (EMA) copies of all of them.

``MViTac.momentum_pairs`` names every (online, momentum) module pair; ``mvitac.model.momentum`` updates
exactly that list, so no head can be forgotten. The momentum copies start as exact copies, never
require gradients and contain no dropout.
"""

from __future__ import annotations

import copy
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from .backbones import FEATURE_DIM
from .encoders import initial_backbone

PROJECTION_DIM = 128
OBJECTIVES = ("mvitac", "inter", "intra")


class ProjectionHead(nn.Module):
    """Linear → ReLU → Linear, L2-normalised output (the paper's 2-layer MLP, 512 → 128)."""

    def __init__(self, in_dim: int = FEATURE_DIM, out_dim: int = PROJECTION_DIM):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(in_dim, in_dim), nn.ReLU(inplace=True),
                                 nn.Linear(in_dim, out_dim))

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return F.normalize(self.net(features), dim=-1)


class Tower(nn.Module):
    """One modality: a backbone and its two heads. The backbone runs once per call; both heads
    reuse its features."""

    def __init__(self, backbone: nn.Module, projection_dim: int = PROJECTION_DIM):
        super().__init__()
        self.backbone = backbone
        self.intra = ProjectionHead(backbone.out_dim, projection_dim)
        self.inter = ProjectionHead(backbone.out_dim, projection_dim)

    def forward(self, images: torch.Tensor, intra: bool = True, inter: bool = True):
        features = self.backbone(images)
        return (self.intra(features) if intra else None), (self.inter(features) if inter else None)


class Embeddings(NamedTuple):
    """L2-normalised projections of one batch: ``*_q`` online (query view), ``*_k`` momentum (key
    view, no gradient). Heads the objective does not use are None. (A NamedTuple: DDP and
    torch.compile handle its outputs natively.)"""

    vision_intra_q: torch.Tensor | None
    vision_inter_q: torch.Tensor | None
    tactile_intra_q: torch.Tensor | None
    tactile_inter_q: torch.Tensor | None
    vision_intra_k: torch.Tensor | None
    vision_inter_k: torch.Tensor | None
    tactile_intra_k: torch.Tensor | None
    tactile_inter_k: torch.Tensor | None


class MViTac(nn.Module):
    """Vision and tactile towers plus their momentum copies.

    ``objective`` decides which heads are computed: "intra" and "inter" leave the other pair of
    online heads frozen (no gradient, excluded from the optimiser) so that DDP sees no unused
    trainable parameter."""

    def __init__(self, vision_backbone: nn.Module, tactile_backbone: nn.Module,
                 objective: str = "mvitac", projection_dim: int = PROJECTION_DIM):
        super().__init__()
        if objective not in OBJECTIVES:
            raise ValueError(f"unknown objective {objective!r} (choose from {', '.join(OBJECTIVES)})")
        self.uses_intra = objective in ("mvitac", "intra")
        self.uses_inter = objective in ("mvitac", "inter")
        self.vision = Tower(vision_backbone, projection_dim)
        self.tactile = Tower(tactile_backbone, projection_dim)
        self.vision_momentum = copy.deepcopy(self.vision).requires_grad_(False)
        self.tactile_momentum = copy.deepcopy(self.tactile).requires_grad_(False)
        for tower in (self.vision, self.tactile):
            tower.intra.requires_grad_(self.uses_intra)
            tower.inter.requires_grad_(self.uses_inter)

    @property
    def momentum_pairs(self) -> list[tuple[nn.Module, nn.Module]]:
        """Every (online, momentum) pair: both backbones and all four heads."""
        pairs = []
        for online, momentum in ((self.vision, self.vision_momentum),
                                 (self.tactile, self.tactile_momentum)):
            pairs += [(online.backbone, momentum.backbone), (online.intra, momentum.intra),
                      (online.inter, momentum.inter)]
        return pairs

    def forward(self, vision_q: torch.Tensor, vision_k: torch.Tensor, tactile_q: torch.Tensor,
                tactile_k: torch.Tensor) -> Embeddings:
        heads = dict(intra=self.uses_intra, inter=self.uses_inter)
        v_intra_q, v_inter_q = self.vision(vision_q, **heads)
        t_intra_q, t_inter_q = self.tactile(tactile_q, **heads)
        with torch.no_grad():
            v_intra_k, v_inter_k = self.vision_momentum(vision_k, **heads)
            t_intra_k, t_inter_k = self.tactile_momentum(tactile_k, **heads)
        return Embeddings(v_intra_q, v_inter_q, t_intra_q, t_inter_q,
                          v_intra_k, v_inter_k, t_intra_k, t_inter_k)


def build_mvitac(arch: str, init: str, tactile_channels: int, objective: str,
                 projection_dim: int = PROJECTION_DIM) -> MViTac:
    return MViTac(initial_backbone(init, arch, 3, "vision"),
                  initial_backbone(init, arch, tactile_channels, "tactile"),
                  objective=objective, projection_dim=projection_dim)
