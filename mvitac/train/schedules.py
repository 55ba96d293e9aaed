"""The per-step schedules of a run: the learning rate and the EMA momentum m."""

from __future__ import annotations

import math

from ..errors import ConfigError
from ..model.momentum import MOMENTUM


def lr_at(step: int, total_steps: int, base_lr: float, schedule: str, warmup_steps: int) -> float:
    """Linear warmup over ``warmup_steps``, then constant or cosine decay to 0 at the last step."""
    if step < warmup_steps:
        return base_lr * (step + 1) / warmup_steps
    if schedule == "constant":
        return base_lr
    if schedule != "cosine":
        raise ConfigError(f"unknown lr schedule {schedule!r} (cosine or constant)")
    progress = (step - warmup_steps) / max(total_steps - warmup_steps, 1)
    return base_lr * 0.5 * (1 + math.cos(math.pi * min(progress, 1.0)))


def momentum_at(step: int, total_steps: int, base: float = MOMENTUM, schedule: str = "constant") -> float:
    """m for optimiser step ``step`` (0-based): constant, or BYOL's cosine from ``base`` at step 0
    to 1 at ``total_steps``."""
    if schedule == "constant":
        return base
    if schedule != "cosine":
        raise ConfigError(f"unknown momentum schedule {schedule!r} (constant or cosine)")
    progress = min(step / max(total_steps, 1), 1.0)
    return 1.0 - (1.0 - base) * (math.cos(math.pi * progress) + 1) / 2
