"""A validation split carved from the training samples by episode (TAG video, Calandra object),
so no episode is in both: model selection never looks at the test set, and validation accuracy is
not inflated by near-duplicate frames of a training video."""

from __future__ import annotations

import hashlib
from typing import Sequence

import numpy as np

from ..errors import ProbeError


def carve_validation(episodes: Sequence[str], fraction: float, seed: int = 0) -> np.ndarray:
    """Boolean mask of the validation samples: whole episodes, in a seeded hash order, until at
    least ``fraction`` of the samples are taken. At least one episode stays on each side."""
    if not 0 < fraction < 1:
        raise ProbeError(f"--val-fraction must be between 0 and 1, got {fraction}")
    episodes = np.asarray(list(episodes), dtype=object)
    unique = sorted(set(episodes.tolist()), key=lambda e: hashlib.sha256(f"{seed}:{e}".encode()).hexdigest())
    if len(unique) < 2:
        raise ProbeError(f"--val-fraction needs at least 2 training episodes, got {len(unique)}")
    target, taken, chosen = fraction * len(episodes), 0, set()
    for episode in unique[:-1]:
        if taken >= target:
            break
        chosen.add(episode)
        taken += int(np.sum(episodes == episode))
    return np.array([e in chosen for e in episodes.tolist()], dtype=bool)


def validation_split(episodes: Sequence[str], fraction: float | None
                     ) -> tuple[np.ndarray | None, dict | None]:
    """The validation mask carved from train by episode, and its summary for results.json (None
    for both without ``fraction``)."""
    if not fraction:
        return None, None
    mask = carve_validation(episodes, fraction)
    ids = sorted(set(np.asarray(episodes, object)[mask].tolist()))
    return mask, {"fraction": fraction, "count": int(mask.sum()), "episode_ids": ids}
