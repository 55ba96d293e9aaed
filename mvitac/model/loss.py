"""The MViTac objective: InfoNCE terms with in-batch negatives, combined as
L = L_vv + L_tt + λ_inter (L_vt + L_tv).

Every term contrasts online queries with momentum keys: the positive of query i is key i, the
other keys of the (global) batch are its negatives. Under DDP the caller passes ``gather``, which
returns the keys of all ranks (no gradient) and the offset of this rank's keys in that list.
"""

from __future__ import annotations

from typing import Callable

import torch
import torch.nn.functional as F

from .network import OBJECTIVES, Embeddings

TEMPERATURE = 0.07

Gather = Callable[[torch.Tensor], tuple[torch.Tensor, int]]


def local_keys(keys: torch.Tensor) -> tuple[torch.Tensor, int]:
    """The single-process ``gather``: the batch's own keys, offset 0."""
    return keys, 0


def info_nce(query: torch.Tensor, keys: torch.Tensor, temperature: float = TEMPERATURE,
             label_offset: int = 0) -> torch.Tensor:
    """Mean over queries of −log softmax(q_i · K / τ)[offset + i] for L2-normalised q and K.
    Computed in float32 whatever the autocast dtype of the embeddings."""
    logits = query.float() @ keys.float().t() / temperature
    labels = torch.arange(query.shape[0], device=query.device) + label_offset
    return F.cross_entropy(logits, labels)


def term_weights(objective: str, lambda_inter: float) -> dict[str, float]:
    """Weight of each term: "mvitac" the paper's sum, "inter" the cross-modal pair only
    (SSVTP-style, weight 1), "intra" the within-modality pair only."""
    if objective not in OBJECTIVES:
        raise ValueError(f"unknown objective {objective!r} (choose from {', '.join(OBJECTIVES)})")
    intra = 1.0 if objective in ("mvitac", "intra") else 0.0
    inter = {"mvitac": lambda_inter, "inter": 1.0, "intra": 0.0}[objective]
    return {"vv": intra, "tt": intra, "vt": inter, "tv": inter}


def mvitac_loss(emb: Embeddings, objective: str = "mvitac", temperature: float = TEMPERATURE,
                lambda_inter: float = 1.0, gather: Gather = local_keys) -> dict[str, torch.Tensor]:
    """``{"loss": total, "vv": ..., "tt": ..., "vt": ..., "tv": ...}`` with only the terms the
    objective uses (a term with weight 0 is not computed)."""
    pairs = {
        "vv": (emb.vision_intra_q, emb.vision_intra_k),    # vision query vs momentum vision key
        "tt": (emb.tactile_intra_q, emb.tactile_intra_k),  # tactile vs momentum tactile
        "vt": (emb.vision_inter_q, emb.tactile_inter_k),   # vision query vs momentum tactile key
        "tv": (emb.tactile_inter_q, emb.vision_inter_k),   # tactile query vs momentum vision key
    }
    weights = {name: w for name, w in term_weights(objective, lambda_inter).items() if w != 0.0}
    terms: dict[str, torch.Tensor] = {}
    for name in weights:
        query, keys = pairs[name]
        all_keys, offset = gather(keys)
        terms[name] = info_nce(query, all_keys, temperature, offset)
    return {"loss": sum(weights[name] * terms[name] for name in terms), **terms}
