"""Repeats on a noisy machine: interleaved variants, their medians, and one torch thread."""

from __future__ import annotations

import statistics
import time
from typing import Callable


def median(values) -> float:
    return float(statistics.median(values))


def timed(fn: Callable, *args, **kwargs) -> tuple[float, object]:
    start = time.perf_counter()
    value = fn(*args, **kwargs)
    return time.perf_counter() - start, value


def interleaved(variants: dict[str, Callable[[int], object]], repeats: int, *,
                budget_s: float | None = None, min_repeats: int = 3) -> dict[str, list]:
    """Run every variant once per repeat, rotating their order each repeat so that a slow phase of
    a noisy machine does not always hit the same variant. ``fn(repeat)`` returns a measurement
    (seconds, or anything the caller wants); returns ``{name: [measurement per repeat]}``.
    With ``budget_s``, repeats beyond ``min_repeats`` start only while the budget lasts."""
    names = list(variants)
    out: dict[str, list] = {n: [] for n in names}
    start = time.perf_counter()
    for r in range(repeats):
        if budget_s is not None and r >= min_repeats and time.perf_counter() - start > budget_s:
            break
        shift = r % len(names)
        for name in names[shift:] + names[:shift]:
            out[name].append(variants[name](r))
    return out


class one_thread:
    """``with one_thread():`` torch on one intra-op thread (as in a DataLoader worker). On a
    shared 2-core machine two OpenMP threads stall whenever another process takes a core;
    one thread per process makes interleaved comparisons far steadier."""

    def __enter__(self):
        import torch

        self.threads = torch.get_num_threads()
        torch.set_num_threads(1)

    def __exit__(self, *exc):
        import torch

        torch.set_num_threads(self.threads)
