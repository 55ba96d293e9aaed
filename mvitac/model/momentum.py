"""The momentum (EMA) update of every (online, momentum) module pair (its per-step schedule is
``mvitac.train.schedules.momentum_at``).

θ_k ← m θ_k + (1 − m) θ, once per optimiser step, for the parameters of every pair in
``MViTac.momentum_pairs``. One fused ``torch._foreach_*`` call over all pairs (fast on CUDA, exact
same arithmetic as the per-tensor ``mul_`` + ``add_``). Buffers (BatchNorm statistics) are not
averaged: each momentum module keeps the running statistics of its own forward passes.
"""

from __future__ import annotations

from typing import Iterable

import torch
from torch import nn

MOMENTUM = 0.99


@torch.no_grad()
def update_momentum(pairs: Iterable[tuple[nn.Module, nn.Module]], m: float) -> None:
    """EMA of the momentum module's parameters towards the online module's, for every pair."""
    online, momentum = [], []
    for online_module, momentum_module in pairs:
        o_params = list(online_module.parameters())
        m_params = list(momentum_module.parameters())
        if len(o_params) != len(m_params):
            raise ValueError(f"momentum pair {type(online_module).__name__} has mismatched parameters")
        for o, k in zip(o_params, m_params):
            if o.shape != k.shape:
                raise ValueError(f"momentum pair shapes differ: {tuple(o.shape)} vs {tuple(k.shape)}")
        online += [p.detach() for p in o_params]
        momentum += m_params
    if momentum:
        torch._foreach_mul_(momentum, m)
        torch._foreach_add_(momentum, online, alpha=1.0 - m)
