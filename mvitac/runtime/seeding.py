"""Seeds derived from several numbers, and a block run under a fixed seed.

Every stream of randomness that must differ per (run seed, step, rank, worker, epoch, ...) takes
its seed from ``derive_seed`` instead of an ad-hoc formula such as ``rank * 1000 + worker``:
arithmetic mixing collides (rank 1 / worker 0 and rank 0 / worker 1000 get one stream), and
every call site picks its own constants. A label as the first part keeps two streams with the same
numbers apart (e.g. the training views and the device views of one segment).
"""

from __future__ import annotations

import contextlib
import hashlib


def derive_seed(*parts: int | str) -> int:
    """A 31-bit seed from ``parts``: the first 4 bytes (little-endian) of the sha256 of their
    ``:``-joined text. The same parts give the same seed in every process and Python version;
    it fits every seed argument (``random.Random``, ``torch.manual_seed``, numpy)."""
    digest = hashlib.sha256(":".join(str(p) for p in parts).encode()).digest()
    return int.from_bytes(digest[:4], "little") & 0x7FFFFFFF


@contextlib.contextmanager
def seeded(seed: int, device):
    """Seed torch's RNG (CPU, and the CUDA device in use) for the block, then restore it, so that
    what runs inside is reproducible without changing the caller's random state."""
    import torch

    device = torch.device(device)
    cuda = [device.index if device.index is not None else torch.cuda.current_device()] \
        if device.type == "cuda" else []
    with torch.random.fork_rng(devices=cuda):
        torch.manual_seed(seed)
        yield
