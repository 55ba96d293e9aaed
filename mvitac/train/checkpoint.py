"""Run checkpoints: state dicts, config, step and RNG states, written atomically and durably
(``runtime.durable``: a failed save leaves the previous checkpoint intact) and loadable with
``torch.load(weights_only=True)`` (RNG states are stored as tensors and ints, never pickled
objects)."""

from __future__ import annotations

import pickle
import random
from pathlib import Path

import numpy as np
import torch

from ..runtime.durable import save_torch

CHECKPOINT = "checkpoint.pt"
CHECKPOINT_FORMAT = 1
MOMENTUM_PREFIXES = ("vision_momentum.", "tactile_momentum.")


def rng_states() -> dict:
    version, python_state, gauss = random.getstate()
    np_kind, np_keys, np_pos, np_has_gauss, np_gauss = np.random.get_state()
    return {
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
        "python": {"version": version, "state": torch.tensor(python_state, dtype=torch.int64),
                   "gauss": gauss},
        "numpy": {"kind": np_kind, "keys": torch.from_numpy(np_keys.astype(np.int64)),
                  "pos": int(np_pos), "has_gauss": int(np_has_gauss), "gauss": float(np_gauss)},
    }


def restore_rng_states(states: dict) -> None:
    torch.set_rng_state(states["torch"])
    if states["cuda"] and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(states["cuda"])
    py = states["python"]
    random.setstate((py["version"], tuple(int(x) for x in py["state"].tolist()), py["gauss"]))
    npy = states["numpy"]
    np.random.set_state((npy["kind"], npy["keys"].numpy().astype(np.uint32), npy["pos"],
                         npy["has_gauss"], npy["gauss"]))


CHECKPOINT_KEYS = {"format", "config", "step", "online", "momentum", "optimizer", "rng"}


def save_checkpoint(path: Path, *, config: dict, step: int, model_state: dict,
                    optimizer_state: dict) -> Path:
    online = {k: v for k, v in model_state.items() if not k.startswith(MOMENTUM_PREFIXES)}
    momentum = {k: v for k, v in model_state.items() if k.startswith(MOMENTUM_PREFIXES)}
    payload = {"format": CHECKPOINT_FORMAT, "config": config, "step": int(step),
               "online": online, "momentum": momentum, "optimizer": optimizer_state,
               "rng": rng_states()}
    return save_torch(payload, Path(path), "checkpoint")


def load_checkpoint(path: Path, map_location="cpu") -> dict:
    """The checkpoint at ``path``; ValueError for a file that is none (damaged, empty, another
    torch file)."""
    try:
        payload = torch.load(Path(path), map_location=map_location, weights_only=True)
    except EOFError:
        raise ValueError(f"{path}: empty or cut short, not a checkpoint") from None
    except (pickle.UnpicklingError, RuntimeError, ValueError, KeyError):  # torch's messages
        # for a file that is no torch file run to pages about weights_only
        raise ValueError(f"{path}: damaged or not a torch file, not a checkpoint") from None
    if (not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT
            or not CHECKPOINT_KEYS <= set(payload)):
        encoders = isinstance(payload, dict) and {"vision", "tactile"} <= set(payload)
        raise ValueError(f"{path}: not an mvitac-train checkpoint" + (
            " (an encoders.pt: a run resumes from its checkpoint.pt)" if encoders else ""))
    return payload


def model_state(payload: dict) -> dict:
    """The full MViTac state dict (online and momentum) of a loaded checkpoint."""
    return {**payload["online"], **payload["momentum"]}
