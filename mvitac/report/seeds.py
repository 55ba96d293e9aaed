"""Cells over pre-training seeds, and paired comparisons between two rows.

A cell of a row that holds several pre-training seeds (for ``random init``: several weight seeds)
is the mean over those seeds of each seed's accuracy (itself the mean over classifier seeds), with
a 95 % Student-t interval over the seeds. A claim "row A above row B" is a paired comparison: the
difference per seed index (A's i-th seed against B's i-th: the same data, the same probe), its
mean with a 95 % t interval and the sign count k/n. The verdict is **holds** when the interval
lies above 0, **reversed** when it lies below, **not shown** otherwise (or with one seed).
"""

from __future__ import annotations

import math
from typing import Sequence

# Student t quantiles t_{0.975, df} for df = 1..30; beyond, the normal 1.96.
T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179,
        2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064,
        2.060, 2.056, 2.052, 2.048, 2.045, 2.042)
HOLDS, NOT_SHOWN, REVERSED = "holds", "not shown", "reversed"


def t975(df: int) -> float:
    if df < 1:
        raise ValueError("a t interval needs at least two values")
    return T975[df - 1] if df <= len(T975) else 1.96


def mean_ci(values: Sequence[float]) -> tuple[float, float, list[float] | None]:
    """(mean, sample std, [low, high] 95 % t interval of the mean; None for one value)."""
    values = [float(v) for v in values]
    n = len(values)
    mean = sum(values) / n
    if n < 2:
        return mean, 0.0, None
    std = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    half = t975(n - 1) * std / math.sqrt(n)
    return mean, std, [mean - half, mean + half]


def seed_cell(entries: list[dict]) -> dict:
    """A table cell from one entry per pre-training seed (``seed``, ``mean``, ``std``, ``n``
    over classifier seeds, ``source``, ``constant``), percent. One entry: that run's mean ± std
    over classifier seeds, as before; several: the mean over seeds with its interval."""
    entries = sorted(entries, key=lambda e: (e["seed"] is None, str(e["seed"])))
    values = [e["mean"] for e in entries]
    constant = sum(e.get("constant", 0) for e in entries)
    if len(entries) == 1:
        e = entries[0]
        return {"mean": e["mean"], "std": e["std"], "n": e["n"], "spread": e["spread"],
                "source": e["source"], "seeds": values, "seed_ids": [e["seed"]], "ci95": None,
                "constant": constant}
    mean, std, ci = mean_ci(values)
    return {"mean": mean, "std": std, "n": len(entries), "pretrain_seeds": len(entries),
            "spread": f"mean over {len(entries)} pre-training seeds (each the mean of "
                      f"{entries[0]['n']} classifier seed(s)); ci95 is a t interval over them",
            "source": [e["source"] for e in entries], "seeds": values,
            "seed_ids": [e["seed"] for e in entries], "ci95": ci, "constant": constant}


def verdict(ci: list[float] | None) -> str:
    if ci is None:
        return NOT_SHOWN
    if ci[0] > 0:
        return HOLDS
    if ci[1] < 0:
        return REVERSED
    return NOT_SHOWN


def paired(upper: dict, lower: dict) -> dict | None:
    """``upper`` − ``lower`` per seed index (the i-th seed of each, in seed order), in points:
    ``diffs``, ``mean``, ``ci95``, ``wins`` (k of n above), ``n``, ``verdict``. None when
    either cell is missing."""
    if not upper or not lower:
        return None
    n = min(len(upper["seeds"]), len(lower["seeds"]))
    diffs = [a - b for a, b in zip(upper["seeds"][:n], lower["seeds"][:n])]
    mean, _, ci = mean_ci(diffs)
    return {"diffs": diffs, "pairs": [[a, b] for a, b in zip(upper["seed_ids"][:n],
                                                             lower["seed_ids"][:n])],
            "mean": mean, "ci95": ci, "wins": sum(d > 0 for d in diffs), "n": n,
            "verdict": verdict(ci)}


def format_seed_cell(cell: dict) -> str:
    """``56.6 [52.1, 61.0] (3 seeds)``; a ``‡`` when a probe ended on a constant classifier."""
    mark = " ‡" if cell.get("constant") else ""
    low, high = cell["ci95"]
    return f"{cell['mean']:.1f} [{low:.1f}, {high:.1f}] ({cell['n']} seeds){mark}"


def format_claim(comparison: dict) -> str:
    """``+12.3 points [4.1, 20.5], 3/3 seeds: holds``."""
    ci = comparison["ci95"]
    interval = f" [{ci[0]:+.1f}, {ci[1]:+.1f}]" if ci else ""
    return (f"{comparison['mean']:+.1f} points{interval}, {comparison['wins']}/{comparison['n']} "
            f"seeds above: {comparison['verdict']}")
