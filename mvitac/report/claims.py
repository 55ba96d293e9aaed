"""The claims a report prints, each a paired comparison over pre-training seeds
(``mvitac.report.seeds.paired``) with its interval, sign count and verdict:

- MViTac above each baseline row it can be compared with (random init, ImageNet, inter-modal only,
  intra-modal only): same modality, probe protocol, image size and probe split set;
- MViTac tactile+vision above MViTac tactile (the paper's Table I ordering).

Claims are made per probe protocol; the fair protocol's are the verdict, the paper protocol's are
shown for fidelity to the paper's setting.
"""

from __future__ import annotations

from . import provenance
from .seeds import HOLDS, NOT_SHOWN, REVERSED, format_claim, paired

BASELINES = ("random init", "ImageNet", "inter-modal only (SSVTP-style)", "intra-modal only")
# provenance fields in which MViTac and a baseline may differ (they are what the claim compares)
METHOD_FIELDS = {"objective", "init", "steps", "pretrain_seed", "pretrain_splits"}


def comparable(row: dict, other: dict) -> bool:
    """Same modality and provenance except the method's own fields."""
    fields = [f for f in provenance.FIELDS if f not in METHOD_FIELDS]
    return row["modality"] == other["modality"] and all(
        str(row["provenance"].get(f)) == str(other["provenance"].get(f)) for f in fields)


def _claim(upper: dict, lower: dict, task: str, what: str, modality: str) -> dict | None:
    comparison = paired(upper["cells"].get(task), lower["cells"].get(task))
    if comparison is None:
        return None
    return {"claim": what, "upper": upper["method"], "lower": lower["method"], "task": task,
            "modality": modality, "protocol": upper["provenance"].get("protocol"), **comparison}


def claims(rows: list[dict], tasks) -> list[dict]:
    """Every claim the rows of one table support, in row order."""
    ours = [r for r in rows if r["kind"] == "ours"]
    found = []
    for row in (r for r in ours if r["objective_method"] == "MViTac"):
        for other in ours:
            if other["objective_method"] in BASELINES and comparable(row, other):
                found += [_claim(row, other, t, f"MViTac above {other['objective_method']}",
                                 row["modality"]) for t in tasks]
        if row["modality"] == "tactile+vision":
            touch = [r for r in ours if r["objective_method"] == "MViTac"
                     and r["modality"] == "tactile" and r["provenance"] == row["provenance"]]
            if touch:
                found += [_claim(row, touch[0], t, "MViTac tactile+vision above tactile",
                                 "tactile+vision vs tactile") for t in tasks]
    return [c for c in found if c is not None]


def tally(found: list[dict]) -> str:
    """``holds in 2, not shown in 1, reversed in 0 of 3 cells``."""
    counts = {v: sum(c["verdict"] == v for c in found) for v in (HOLDS, NOT_SHOWN, REVERSED)}
    seeds = sorted({c["n"] for c in found})
    over = f" (paired over {'/'.join(map(str, seeds))} seeds)" if seeds else ""
    return (f"holds in {counts[HOLDS]}, not shown in {counts[NOT_SHOWN]}, reversed in "
            f"{counts[REVERSED]} of {len(found)} cells{over}")


def markdown(table: dict) -> list[str]:
    """The claims section of one table."""
    found = table.get("claims") or []
    if not found:
        return []
    lines = ["", "Claims (paired over pre-training seeds: mean difference, 95 % t interval, "
                 "seeds above; holds = interval above 0, reversed = below 0):", ""]
    for c in found:
        column = table["columns"][c["task"]]
        lines.append(f"- [probe {c['protocol']}] {c['claim']} · {c['modality']} · {column}: "
                     f"{format_claim(c)}")
    return lines
